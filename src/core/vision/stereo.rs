//! Dense vertical disparity of an aligned vertical stereo pair of equirectangular images
//! (issue 5 point 3, the layout paper §3.3): the two images' columns are the same azimuth, so a
//! scene point moves only along its column, and the search is one-dimensional.
//!
//! Method: window matching on zero-mean normalised cross-correlation (ZNCC) of the luminance,
//! winner-take-all over the disparities a point at least `min_range_m` away can have in each
//! row, then
//! - a **bidirectional** (top→bottom and bottom→top) consistency check — occlusions;
//! - a **uniqueness** ratio between the best and the best non-adjacent cost, a minimum ZNCC
//!   and a minimum window contrast — ambiguous and textureless pixels;
//! - the **ordering constraint** along each column (the column is an epipolar half-plane, so
//!   matched rows must keep their order) — isolated mismatches;
//! - the 5° around each pole cropped (depth diverges at the epipoles);
//! - **sub-pixel** refinement: a parabola through the ZNCC at the best and its two neighbours,
//!   then optionally a few Gauss–Newton (ESM) steps of the continuous row shift that minimises
//!   the mean-removed SSD of the windows, which removes the parabola's pixel locking.
//!
//! The ZNCC of every (pixel, disparity) is computed from exact integer box sums of the
//! luminance centred on mid-grey (running sums over the window, once per disparity; their
//! combination in f32), streaming over the disparities with a few numbers of state per pixel
//! (best, its neighbours, best non-adjacent), in tiles of columns run in parallel with rayon
//! and, within a tile, in bands of rows searched over all their disparities in turn (so a
//! band's state stays in cache); nothing of size pixels × disparities is ever stored. The
//! per-pixel updates and the refinement's window sums run eight lanes at a time on
//! `wide::f32x8` (safe portable vectors: the compiler left the equivalent scalar loops
//! scalar).
//!
//! Sign (SPEC §1): the stored disparity is `d = v_bottom − v_top` in rows, i.e. `θ_b − θ_t`
//! divided by `π/H`; it is ≤ 0 for a bottom camera below the top one (a point is seen nearer
//! the zenith from below). [`DisparityMap::disparity_rad`] converts to the angle that
//! `equirect::range_from_disparity` takes.
//!
//! Not here: rectification/alignment (the pair must already share its rotation), depth
//! (`depth.rs`), and colour (matching runs on luminance).

use std::ops::{Add, Mul, Sub};

use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use wide::{f32x8, i32x8};

use crate::core::vision::equirect::Equirect;

mod sgm;
pub use sgm::SgmParams;

/// How the pair is matched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StereoMethod {
    /// Semi-global matching of census costs (module `sgm`): not yet the default, see
    /// `docs/room.md` ("Stereo matchers") for what it measured on the Blender family.
    Sgm,
    /// Winner-take-all window matching on ZNCC (this module's docs): the default.
    Zncc,
}

/// Tunables of the matcher. Rows and columns are pixels of the input images.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StereoParams {
    /// The matcher (default [`StereoMethod::Zncc`]).
    pub method: StereoMethod,
    /// Semi-global matching's own tunables (with `method: sgm`).
    pub sgm: SgmParams,
    /// Nearest range to search for (m): sets the largest disparity of each row.
    pub min_range_m: f64,
    /// Upper bound on the disparity searched (rows), on top of `min_range_m`; `None` = none.
    pub max_disparity_rows: Option<usize>,
    /// Half width of the matching window (columns); the window is `2·r + 1` wide, r ≤ 15.
    pub window_radius_u: usize,
    /// Half height of the matching window (rows), r ≤ 15.
    pub window_radius_v: usize,
    /// A pixel is ambiguous when `(1 − zncc_best) > ratio · (1 − zncc_second)`, the second
    /// being the best disparity not adjacent to the winner; in `(0, 1]`.
    pub uniqueness_ratio: f32,
    /// Lowest ZNCC of an accepted match, in `[-1, 1]`.
    pub min_zncc: f32,
    /// Lowest standard deviation of the top window (8-bit grey levels) to try matching at all.
    pub min_texture_dn: f32,
    /// Largest difference (rows) between the top→bottom and bottom→top winners.
    pub lr_tolerance_rows: usize,
    /// Rows above and below a pixel checked for ordering violations (0 = no ordering check).
    pub ordering_radius_rows: usize,
    /// Polar caps left unmatched around the zenith and the nadir (degrees).
    pub pole_crop_deg: f64,
    /// Gauss–Newton steps of the continuous sub-pixel refinement after the parabola (0 = none).
    pub refine_iterations: usize,
    /// Columns per parallel tile (≥ 1); a performance knob only.
    pub tile_columns: usize,
}

impl Default for StereoParams {
    fn default() -> Self {
        Self {
            method: StereoMethod::Zncc,
            sgm: SgmParams::default(),
            min_range_m: 0.5,
            max_disparity_rows: None,
            window_radius_u: 4,
            window_radius_v: 4,
            uniqueness_ratio: 0.8,
            min_zncc: 0.5,
            min_texture_dn: 1.5,
            lr_tolerance_rows: 1,
            ordering_radius_rows: 4,
            pole_crop_deg: 5.0,
            refine_iterations: 2,
            tile_columns: 64,
        }
    }
}

/// What happened to a pixel. Only [`PixelStatus::Valid`] pixels carry a trustworthy disparity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PixelStatus {
    Valid,
    /// Within `pole_crop_deg` of a pole (or too close to the image edge for the window).
    Cropped,
    /// The top window has too little contrast to match.
    Textureless,
    /// The best ZNCC is below `min_zncc`.
    LowScore,
    /// Another, non-adjacent disparity matches almost as well (uniqueness ratio).
    Ambiguous,
    /// The bottom→top match disagrees (bidirectional check): occluded in the bottom view.
    Occluded,
    /// The match crosses most of its column neighbours' matches (ordering constraint).
    Unordered,
    /// The match lies in a small island of similar disparities (semi-global matching's speckle
    /// filter): the random matches of noise.
    Speckle,
    /// The disparity is below the least the pair measures reliably ([`DisparityMap::drop_below`]):
    /// a range that far is not a measurement at this baseline and resolution.
    TooFar,
}

/// Dense disparity of the top image with validity and confidence, row-major `width × height`.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityMap {
    pub width: usize,
    pub height: usize,
    /// `v_bottom − v_top` (rows, ≤ 0) of the best match, sub-pixel; NaN where cropped. Kept for
    /// every matched pixel, valid or not (the status says whether to trust it).
    pub disparity_rows: Vec<f32>,
    pub status: Vec<PixelStatus>,
    /// In `[0, 1]`: best ZNCC (≥ 0) × distinctiveness `1 − (1 − zncc₁)/(1 − zncc₂)`, zero
    /// where cropped or textureless.
    pub confidence: Vec<f32>,
    /// ZNCC of the best integer disparity; NaN where cropped.
    pub score: Vec<f32>,
    /// Largest disparity searched in any row (rows, as a positive count).
    pub max_disparity_rows: usize,
}

impl DisparityMap {
    pub fn is_valid(&self, index: usize) -> bool {
        self.status[index] == PixelStatus::Valid
    }

    /// Disparity of a pixel as the polar angle difference `θ_b − θ_t` (radians).
    pub fn disparity_rad(&self, index: usize) -> f64 {
        self.disparity_rows[index] as f64 * std::f64::consts::PI / self.height as f64
    }

    /// Marks valid pixels whose disparity is smaller than `min_rows` (in magnitude) as
    /// [`PixelStatus::TooFar`]: with a disparity noise of σ rows, a range whose disparity is
    /// below `σ / f` has a noise above the fraction `f` of itself.
    pub fn drop_below(&mut self, min_rows: f32) {
        for (s, d) in self.status.iter_mut().zip(&self.disparity_rows) {
            if *s == PixelStatus::Valid && d.abs() < min_rows {
                *s = PixelStatus::TooFar;
            }
        }
    }

    /// Share of the pixels outside the polar caps that are valid.
    pub fn valid_fraction(&self) -> f64 {
        let uncropped = self.status.iter().filter(|&&s| s != PixelStatus::Cropped).count();
        let valid = self.status.iter().filter(|&&s| s == PixelStatus::Valid).count();
        valid as f64 / uncropped.max(1) as f64
    }
}

/// Why a pair cannot be matched.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StereoError {
    #[error("the images differ in size: {top:?} and {bottom:?}")]
    SizeMismatch { top: (usize, usize), bottom: (usize, usize) },
    #[error("image size {0}×{1}: need width = 2 × height and height ≥ 16")]
    BadSize(usize, usize),
    #[error("baseline_m must be a positive number, got {0}")]
    BadBaseline(f64),
    #[error("params.{field}: {message}")]
    BadParams { field: &'static str, message: &'static str },
}

/// The middle of the luminance range, subtracted before the products of the search.
const LUMA_MID: i64 = 510;

/// Luminance scaled to `0..=1020` (4 × 8-bit, Rec. 601 weights): the matcher's integer input.
pub fn luma(image: &RgbImage) -> Vec<u16> {
    image
        .pixels()
        .map(|p| ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32) >> 6) as u16)
        .collect()
}

/// Largest disparity (rows, positive) a point at least `min_range_m` from the top camera can have
/// in row `v` of an image `height` rows tall, for a bottom camera `baseline_m` below.
///
/// ```
/// use avrecon::core::vision::stereo::max_disparity_rows_at;
/// // At the horizon about B / r radians: 0.2 / 0.5 = 0.38 rad ≈ 125 rows of 1024.
/// let k = max_disparity_rows_at(1024, 512, 0.2, 0.5);
/// assert!((k - 124.5).abs() < 1.0, "{k}");
/// // Near the poles the search is much shorter.
/// assert!(max_disparity_rows_at(1024, 30, 0.2, 0.5) < 20.0);
/// ```
pub fn max_disparity_rows_at(height: usize, v: usize, baseline_m: f64, min_range_m: f64) -> f64 {
    let image = Equirect::new(2 * height, height);
    let theta = image.polar(v as f64);
    let r = min_range_m.max(1e-6);
    // Polar angle of the nearest point along this ray, seen from the bottom camera.
    let theta_b = (r * theta.sin()).atan2(r * theta.cos() + baseline_m);
    ((theta - theta_b) / (std::f64::consts::PI / height as f64)).max(0.0)
}

/// Match an aligned pair of RGB images: see [`match_vertical_luma`].
///
/// ```
/// use avrecon::core::vision::stereo::{match_vertical, StereoParams};
/// use image::RgbImage;
/// // A random texture, and the same texture 3 rows higher in the bottom image.
/// let (w, h) = (64u32, 32u32);
/// let value = |u: u32, v: u32| ((u * 7919 + v * 104_729) % 251) as u8;
/// let top = RgbImage::from_fn(w, h, |u, v| image::Rgb([value(u, v); 3]));
/// let bottom = RgbImage::from_fn(w, h, |u, v| image::Rgb([value(u, (v + 3).min(h - 1)); 3]));
/// let params = StereoParams { min_range_m: 0.1, ..StereoParams::default() };
/// let map = match_vertical(&top, &bottom, 0.2, &params).unwrap();
/// let i = 16 * 64 + 20;
/// assert!(map.is_valid(i));
/// assert!((map.disparity_rows[i] + 3.0).abs() < 0.05);
/// ```
///
/// # Errors
/// As [`match_vertical_luma`].
pub fn match_vertical(
    top: &RgbImage,
    bottom: &RgbImage,
    baseline_m: f64,
    params: &StereoParams,
) -> Result<DisparityMap, StereoError> {
    let (tw, th) = (top.width() as usize, top.height() as usize);
    let (bw, bh) = (bottom.width() as usize, bottom.height() as usize);
    if (tw, th) != (bw, bh) {
        return Err(StereoError::SizeMismatch { top: (tw, th), bottom: (bw, bh) });
    }
    match_vertical_luma(tw, th, &luma(top), &luma(bottom), baseline_m, params)
}

/// Match an aligned pair given as luminance (`0..=1020`, see [`luma`]), row-major.
///
/// # Errors
/// [`StereoError::BadSize`] unless `width = 2·height`, `height ≥ 16` and the buffers have
/// `width·height` values; [`StereoError::BadBaseline`]; [`StereoError::BadParams`] for
/// out-of-range parameters.
pub fn match_vertical_luma(
    width: usize,
    height: usize,
    top: &[u16],
    bottom: &[u16],
    baseline_m: f64,
    params: &StereoParams,
) -> Result<DisparityMap, StereoError> {
    let prepared = Prepared::new(width, height, top, bottom, baseline_m, params)?;
    match params.method {
        StereoMethod::Sgm => Ok(prepared.sgm()),
        StereoMethod::Zncc => {
            let raw = prepared.raw_matches();
            Ok(prepared.finish(&raw))
        }
    }
}

fn check_params(p: &StereoParams) -> Result<(), StereoError> {
    let bad = |field, message| Err(StereoError::BadParams { field, message });
    if !(p.min_range_m > 0.0 && p.min_range_m.is_finite()) {
        return bad("min_range_m", "must be a positive number");
    }
    if p.window_radius_u > 15 || p.window_radius_v > 15 {
        return bad("window_radius_u", "window radii must be at most 15");
    }
    if !(p.uniqueness_ratio > 0.0 && p.uniqueness_ratio <= 1.0) {
        return bad("uniqueness_ratio", "must be within (0, 1]");
    }
    if !(-1.0..=1.0).contains(&p.min_zncc) {
        return bad("min_zncc", "must be within [-1, 1]");
    }
    if !(p.min_texture_dn >= 0.0 && p.min_texture_dn.is_finite()) {
        return bad("min_texture_dn", "must be a non-negative number");
    }
    if !(0.0..90.0).contains(&p.pole_crop_deg) {
        return bad("pole_crop_deg", "must be within [0, 90)");
    }
    if p.tile_columns == 0 {
        return bad("tile_columns", "must be at least 1");
    }
    if p.refine_iterations > 20 {
        return bad("refine_iterations", "must be at most 20");
    }
    sgm::check(&p.sgm)
}

// ---------------------------------------------------------------------------------------------
// Preparation: window statistics and the search range of each row

struct Prepared<'a> {
    width: usize,
    height: usize,
    params: StereoParams,
    top: &'a [u16],
    bottom: &'a [u16],
    /// Pixels per window.
    n: i64,
    /// Window sums of the luminance, and `1/sqrt(n Σx² − (Σx)²)` (0 for a flat window); only
    /// rows `row_lo..row_hi` are filled.
    top_sum: Vec<i32>,
    top_inv: Vec<f32>,
    top_sigma_dn: Vec<f32>,
    bottom_sum: Vec<i32>,
    bottom_inv: Vec<f32>,
    /// Largest disparity searched per row (rows).
    kmax: Vec<usize>,
    /// Luminance and half its vertical gradient (a quarter of the central difference) as f32,
    /// for the sub-pixel refinement (empty when it is off), each row padded on both sides with
    /// the `window_radius_u` columns it wraps to, so that every window row is one slice
    /// ([`Prepared::window_row`]).
    top_f: Vec<f32>,
    top_grad: Vec<f32>,
    bottom_f: Vec<f32>,
    bottom_grad: Vec<f32>,
    /// Rows matched: outside the polar caps and a window away from the image edge.
    row_lo: usize,
    row_hi: usize,
}

/// Window sum, `1/sqrt(n Σx² − (Σx)²)` and standard deviation (8-bit grey levels) of a pixel.
type StatPixel = (i32, f32, f32);

/// Window statistics of a whole image (rows outside the computed band are zero).
struct WindowStats {
    sum: Vec<i32>,
    inv: Vec<f32>,
    sigma_dn: Vec<f32>,
}

fn window_stats(
    width: usize,
    height: usize,
    pixels: &[u16],
    (rw, rh): (usize, usize),
    rows: (usize, usize),
) -> WindowStats {
    let n = ((2 * rw + 1) * (2 * rh + 1)) as i64;
    let mut sum = vec![0i32; width * height];
    let mut inv = vec![0f32; width * height];
    let mut sigma = vec![0f32; width * height];
    let out: Vec<(usize, Vec<StatPixel>)> = (rows.0..rows.1)
        .into_par_iter()
        .map(|v| {
            // Column sums of the window's rows, then a running sum across (wrapping) columns.
            let mut col = vec![(0i64, 0i64); width];
            for vv in v - rh..=v + rh {
                for (u, c) in col.iter_mut().enumerate() {
                    let x = pixels[vv * width + u] as i64;
                    c.0 += x;
                    c.1 += x * x;
                }
            }
            // Columns wrap around azimuth; a window column is never more than a width away.
            let wide = width as isize;
            let at = |u: isize| {
                let u = if u < 0 {
                    u + wide
                } else if u >= wide {
                    u - wide
                } else {
                    u
                };
                col[u as usize]
            };
            let (mut s1, mut s2) = (0i64, 0i64);
            for du in -(rw as isize)..=rw as isize {
                s1 += at(du).0;
                s2 += at(du).1;
            }
            let mut row = Vec::with_capacity(width);
            for u in 0..width as isize {
                let var_n2 = n * s2 - s1 * s1;
                let (i, s) = if var_n2 > 0 {
                    let vf = var_n2 as f64;
                    (1.0 / vf.sqrt(), vf.sqrt() / n as f64 / 4.0)
                } else {
                    (0.0, 0.0)
                };
                row.push((s1 as i32, i as f32, s as f32));
                s1 += at(u + rw as isize + 1).0 - at(u - rw as isize).0;
                s2 += at(u + rw as isize + 1).1 - at(u - rw as isize).1;
            }
            (v, row)
        })
        .collect();
    for (v, row) in out {
        for (u, (s, i, sd)) in row.into_iter().enumerate() {
            sum[v * width + u] = s;
            inv[v * width + u] = i;
            sigma[v * width + u] = sd;
        }
    }
    WindowStats { sum, inv, sigma_dn: sigma }
}

/// Winner-take-all results per pixel before any check, whole image.
pub(crate) struct Raw {
    /// Best integer disparity (rows, positive = upward in the bottom image); -1 = none.
    pub(crate) best_k: Vec<i32>,
    pub(crate) best: Vec<f32>,
    /// ZNCC at `best_k − 1` and `best_k + 1` (−∞ when outside the searched range).
    pub(crate) left: Vec<f32>,
    pub(crate) right: Vec<f32>,
    /// Best ZNCC at a disparity not adjacent to `best_k` (−∞ when none).
    pub(crate) second: Vec<f32>,
    /// Best disparity of each bottom pixel over the top pixels below it; -1 = none.
    pub(crate) bottom_best_k: Vec<i32>,
}

/// The search results of one tile of `tw` columns from `u0`, both `height × stride` (the
/// columns rounded up to whole vectors, see [`Prepared::match_tile`]): the top pixels' tracks
/// and the bottom pixels' best `(zncc, k)`.
struct TileMatch {
    u0: usize,
    tw: usize,
    stride: usize,
    tracks: Tracks,
    bottoms: Bottoms,
}

/// The [`Track`]s of a tile as a structure of arrays, so that a row of them updates eight
/// lanes at a time with vector selects instead of branches ([`Tracks::push`]). Disparities
/// are kept as f32 (exact: far below 2²⁴) so that all lanes share the float comparison masks.
struct Tracks {
    best: Vec<f32>,
    best_k: Vec<f32>,
    left: Vec<f32>,
    right: Vec<f32>,
    second: Vec<f32>,
    prev: Vec<f32>,
}

/// The bottom pixels' best ZNCC and its disparity, as a structure of arrays.
struct Bottoms {
    best: Vec<f32>,
    best_k: Vec<f32>,
}

impl Tracks {
    fn new(n: usize) -> Self {
        Self {
            best: vec![NONE; n],
            best_k: vec![-1.0; n],
            left: vec![NONE; n],
            right: vec![NONE; n],
            second: vec![NONE; n],
            prev: vec![NONE; n],
        }
    }

    /// [`Track::push`] of disparity `k` (all lanes) for the tracks `i..i + CHUNK`, their
    /// ZNCCs in `z` (never NaN), without branches: each lane takes what the branch it would
    /// have taken computes.
    #[inline(always)]
    fn push(&mut self, i: usize, kf: f32x8, z: f32x8) {
        let none = f32x8::splat(NONE);
        let r = i..i + CHUNK;
        let mut best = load(&self.best[r.clone()]);
        let mut best_k = load(&self.best_k[r.clone()]);
        let mut left = load(&self.left[r.clone()]);
        let mut right = load(&self.right[r.clone()]);
        let mut second = load(&self.second[r.clone()]);
        let prev = load(&self.prev[r.clone()]);
        let better = z.simd_gt(best);
        let after = best_k + f32x8::ONE;
        let next = after.simd_eq(kf);
        // A new winner: the old one joins `second` unless adjacent to k, when its own left
        // neighbour (k − 2) does (with no old winner, best = left = −∞ and nothing changes).
        let joining = after.simd_lt(kf).select(best, left);
        second = second.fast_max(better.select(joining, next.select(none, z)));
        right = better.select(none, next.select(z, right));
        left = better.select(prev, left);
        best = better.select(z, best);
        best_k = better.select(kf, best_k);
        store(&mut self.best[r.clone()], best);
        store(&mut self.best_k[r.clone()], best_k);
        store(&mut self.left[r.clone()], left);
        store(&mut self.right[r.clone()], right);
        store(&mut self.second[r.clone()], second);
        store(&mut self.prev[r], z);
    }
}

impl Bottoms {
    fn new(n: usize) -> Self {
        Self { best: vec![NONE; n], best_k: vec![-1.0; n] }
    }

    /// The bottom pixels `i..i + CHUNK` take disparity `k` (all lanes) where `z` beats their
    /// best.
    #[inline(always)]
    fn push(&mut self, i: usize, kf: f32x8, z: f32x8) {
        let r = i..i + CHUNK;
        let (best, best_k) = (load(&self.best[r.clone()]), load(&self.best_k[r.clone()]));
        let better = z.simd_gt(best);
        store(&mut self.best[r.clone()], better.select(z, best));
        store(&mut self.best_k[r], better.select(kf, best_k));
    }
}

/// Lanes of the row updates' vectors.
const CHUNK: usize = 8;

/// A chunk of [`CHUNK`] values as a vector.
#[inline(always)]
fn load(src: &[f32]) -> f32x8 {
    f32x8::new(src.try_into().expect("a whole chunk"))
}

/// The disparities the search tracked as f32 (whole numbers, −1 for none), as i32.
fn to_disparities(dst: &mut [i32], src: &[f32]) {
    for (k, &kf) in dst.iter_mut().zip(src) {
        *k = kf as i32;
    }
}

/// Write a vector to a chunk of [`CHUNK`] values.
#[inline(always)]
fn store(dst: &mut [f32], lanes: f32x8) {
    let dst: &mut [f32; CHUNK] = dst.try_into().expect("a whole chunk");
    *dst = lanes.to_array();
}

/// Per-pixel streaming state of the winner-take-all search, one pixel at a time: the reference
/// that [`Tracks::push`] (what the search runs) is tested against.
#[cfg(test)]
#[derive(Clone, Copy)]
struct Track {
    best: f32,
    best_k: i32,
    left: f32,
    right: f32,
    second: f32,
    prev: f32,
}

const NONE: f32 = f32::NEG_INFINITY;

#[cfg(test)]
impl Track {
    const EMPTY: Track =
        Track { best: NONE, best_k: -1, left: NONE, right: NONE, second: NONE, prev: NONE };

    /// Feed the ZNCC `z` of disparity `k`; disparities arrive in order 0, 1, 2, ….
    #[inline]
    fn push(&mut self, k: i32, z: f32) {
        if z > self.best {
            if self.best_k >= 0 {
                if self.best_k + 1 < k {
                    // The old winner is the best of all before k and not adjacent to k.
                    self.second = self.second.max(self.best);
                } else {
                    // The old winner is adjacent to k: its own left neighbour (k − 2) joins.
                    self.second = self.second.max(self.left);
                }
            }
            self.left = self.prev;
            self.best = z;
            self.best_k = k;
            self.right = NONE;
        } else if k == self.best_k + 1 {
            self.right = z;
        } else {
            self.second = self.second.max(z);
        }
        self.prev = z;
    }
}

/// Rows per band of the search (see [`Prepared::match_tile`]): a performance knob only.
const SEARCH_BAND_ROWS: usize = 64;

/// A refinement step smaller than this (rows) ends the iterations early.
const REFINE_CONVERGED_ROWS: f32 = 0.02;

/// The refinement's sums over a window of `b`, `g`, `t·g`, `b·g`, `g²` (see [`accumulate`]):
/// the columns of whole [`CHUNK`]s in vector lanes, the rest one by one.
struct WindowSums {
    lanes: [f32x8; 5],
    rest: [f32; 5],
}

impl WindowSums {
    fn new() -> Self {
        Self { lanes: [f32x8::ZERO; 5], rest: [0.0; 5] }
    }

    /// Add one window row: the top row `t` and its gradient `tg`, the bottom rows `p0`, `p1`
    /// around the shifted row and their gradients `g0`, `g1`, all of the window's width.
    #[inline]
    fn add_row(&mut self, f: f32, rows: [&[f32]; 6]) {
        let [t, tg, p0, p1, g0, g1] = rows;
        let n = t.len();
        let whole = n - n % CHUNK;
        let fv = f32x8::splat(f);
        for c in (0..whole).step_by(CHUNK) {
            let at = |row: &[f32]| load(&row[c..c + CHUNK]);
            accumulate(&mut self.lanes, fv, [at(t), at(tg), at(p0), at(p1), at(g0), at(g1)]);
        }
        for x in whole..n {
            accumulate(&mut self.rest, f, [t[x], tg[x], p0[x], p1[x], g0[x], g1[x]]);
        }
    }

    /// The five totals.
    fn totals(&self) -> [f32; 5] {
        std::array::from_fn(|i| self.lanes[i].reduce_add() + self.rest[i])
    }
}

/// Add one column (scalars) or chunk of columns (vectors) of a window row to the sums of `b`,
/// `g`, `t·g`, `b·g`, `g²`, where `b = p0 + (p1 − p0) f` is the bottom row interpolated at
/// fraction `f` and `g = tg + g0 + (g1 − g0) f` the mean of both images' vertical gradients
/// (the planes hold half of each image's gradient, so the mean needs no halving).
#[inline(always)]
fn accumulate<T>(acc: &mut [T; 5], f: T, [t, tg, p0, p1, g0, g1]: [T; 6])
where
    T: Copy + Add<Output = T> + Sub<Output = T> + Mul<Output = T>,
{
    let bv = p0 + (p1 - p0) * f;
    let g = tg + g0 + (g1 - g0) * f;
    acc[0] = acc[0] + bv;
    acc[1] = acc[1] + g;
    acc[2] = acc[2] + t * g;
    acc[3] = acc[3] + bv * g;
    acc[4] = acc[4] + g * g;
}

impl<'a> Prepared<'a> {
    fn new(
        width: usize,
        height: usize,
        top: &'a [u16],
        bottom: &'a [u16],
        baseline_m: f64,
        params: &StereoParams,
    ) -> Result<Self, StereoError> {
        if height < 16
            || width != 2 * height
            || top.len() != width * height
            || bottom.len() != top.len()
        {
            return Err(StereoError::BadSize(width, height));
        }
        if !(baseline_m > 0.0 && baseline_m.is_finite()) {
            return Err(StereoError::BadBaseline(baseline_m));
        }
        check_params(params)?;
        let (rw, rh) = (params.window_radius_u, params.window_radius_v);
        let image = Equirect::new(width, height);
        let crop = params.pole_crop_deg.to_radians();
        let uncropped = |v: usize| {
            let theta = image.polar(v as f64);
            theta >= crop && theta <= std::f64::consts::PI - crop
        };
        let row_lo = (rh..height).find(|&v| uncropped(v)).unwrap_or(height);
        let row_hi = (row_lo..height.saturating_sub(rh))
            .take_while(|&v| uncropped(v))
            .last()
            .map_or(row_lo, |v| v + 1);
        let cap = params.max_disparity_rows.unwrap_or(usize::MAX);
        let kmax = (0..height)
            .map(|v| {
                let k = max_disparity_rows_at(height, v, baseline_m, params.min_range_m).ceil()
                    as usize
                    + 1;
                k.min(cap).min(v.saturating_sub(rh))
            })
            .collect();
        // Statistics at every row a window fits in (matches land on rows ≥ rh).
        let stat_rows = (rh.min(height), height.saturating_sub(rh));
        let top_stats = window_stats(width, height, top, (rw, rh), stat_rows);
        let bottom_stats = window_stats(width, height, bottom, (rw, rh), stat_rows);
        let planes = |img: &[u16]| -> (Vec<f32>, Vec<f32>) {
            if params.refine_iterations == 0 {
                return (Vec::new(), Vec::new());
            }
            let f: Vec<f32> = img.iter().map(|&x| x as f32).collect();
            let g: Vec<f32> = (0..height)
                .flat_map(|v| {
                    let (up, down) = (v.saturating_sub(1) * width, (v + 1).min(height - 1) * width);
                    let (up, down) = (&f[up..up + width], &f[down..down + width]);
                    up.iter().zip(down).map(|(&a, &b)| 0.25 * (b - a))
                })
                .collect();
            let padded = |plane: &[f32]| -> Vec<f32> {
                (0..height)
                    .flat_map(|v| {
                        (0..width + 2 * rw)
                            .map(move |x| plane[v * width + (x + width - rw) % width])
                    })
                    .collect()
            };
            (padded(&f), padded(&g))
        };
        let ((top_f, top_grad), (bottom_f, bottom_grad)) = (planes(top), planes(bottom));
        Ok(Self {
            width,
            height,
            params: *params,
            top,
            bottom,
            n: ((2 * rw + 1) * (2 * rh + 1)) as i64,
            top_sum: top_stats.sum,
            top_inv: top_stats.inv,
            top_sigma_dn: top_stats.sigma_dn,
            bottom_sum: bottom_stats.sum,
            bottom_inv: bottom_stats.inv,
            kmax,
            top_f,
            top_grad,
            bottom_f,
            bottom_grad,
            row_lo,
            row_hi,
        })
    }

    /// The streaming winner-take-all search over all tiles of columns.
    pub(crate) fn raw_matches(&self) -> Raw {
        let (w, h) = (self.width, self.height);
        let tile = self.params.tile_columns.min(w);
        let starts: Vec<usize> = (0..w).step_by(tile).collect();
        let tiles: Vec<TileMatch> = starts
            .into_par_iter()
            .map(|u0| {
                let tw = tile.min(w - u0);
                let stride = tw.next_multiple_of(CHUNK);
                let (tracks, bottoms) = self.match_tile(u0, stride);
                TileMatch { u0, tw, stride, tracks, bottoms }
            })
            .collect();
        let mut raw = Raw {
            best_k: vec![-1; w * h],
            best: vec![NONE; w * h],
            left: vec![NONE; w * h],
            right: vec![NONE; w * h],
            second: vec![NONE; w * h],
            bottom_best_k: vec![-1; w * h],
        };
        for TileMatch { u0, tw, stride, tracks, bottoms } in tiles {
            for v in 0..h {
                let (dst, src) = (v * w + u0..v * w + u0 + tw, v * stride..v * stride + tw);
                to_disparities(&mut raw.best_k[dst.clone()], &tracks.best_k[src.clone()]);
                raw.best[dst.clone()].copy_from_slice(&tracks.best[src.clone()]);
                raw.left[dst.clone()].copy_from_slice(&tracks.left[src.clone()]);
                raw.right[dst.clone()].copy_from_slice(&tracks.right[src.clone()]);
                raw.second[dst.clone()].copy_from_slice(&tracks.second[src.clone()]);
                to_disparities(&mut raw.bottom_best_k[dst], &bottoms.best_k[src]);
            }
        }
        raw
    }

    /// One tile of `tw` columns starting at `u0` (wrapping around azimuth), a whole number of
    /// [`CHUNK`]s: the top pixels' tracks and the bottom pixels' best `(zncc, k)`, both
    /// `h × tw`. (A tile that ends the image is widened to whole chunks with the columns after
    /// it, whose results the caller drops.)
    fn match_tile(&self, u0: usize, tw: usize) -> (Tracks, Bottoms) {
        let (w, h) = (self.width, self.height);
        let (rw, rh) = (self.params.window_radius_u, self.params.window_radius_v);
        let span = tw + 2 * rw;
        let column = |x: usize| (u0 + w + x - rw) % w;
        // The tile's columns with their horizontal halo, centred on mid-grey (ZNCC does not
        // change with an offset, and centred values keep the products and sums small).
        let columns: Vec<usize> = (0..span).map(column).collect();
        let gather = |img: &[u16]| -> Vec<i16> {
            let mut out = vec![0i16; h * span];
            for (v, row) in out.chunks_exact_mut(span).enumerate() {
                for (o, &c) in row.iter_mut().zip(&columns) {
                    *o = img[v * w + c] as i16 - LUMA_MID as i16;
                }
            }
            out
        };
        let (t_img, b_img) = (gather(self.top), gather(self.bottom));
        // The tile's own columns (without the halo), and a plane's values at the tile's pixels
        // (`h × tw`, row-major).
        let own = &columns[rw..rw + tw];
        let local = |src: &[f32]| -> Vec<f32> {
            (0..h).flat_map(|v| own.iter().map(move |&c| src[v * w + c])).collect()
        };
        // The window sums of the centred values, as f32 (exact: below 2²⁴).
        let offset = (self.n * LUMA_MID) as i32;
        let centred = |src: &[i32]| -> Vec<f32> {
            (0..h)
                .flat_map(|v| own.iter().map(move |&c| (src[v * w + c] - offset) as f32))
                .collect()
        };
        let (t_sum, b_sum) = (centred(&self.top_sum), centred(&self.bottom_sum));
        let (t_inv, b_inv) = (local(&self.top_inv), local(&self.bottom_inv));
        let mut tracks = Tracks::new(h * tw);
        let mut bottoms = Bottoms::new(h * tw);
        let mut hsum = vec![0i32; h * tw];
        let mut products = vec![0i32; span];
        let mut col = vec![0i32; tw];
        let nf = self.n as f32;
        // Bands of rows, each searched over all its disparities before the next: a band's
        // tracks stay in cache across the disparities. The bottom pixels still receive their
        // disparities in increasing order (a bottom row `v − k` meets later bands at larger k),
        // so the result is the same as one pass over all rows.
        for v0 in (self.row_lo..self.row_hi).step_by(SEARCH_BAND_ROWS) {
            let v1 = (v0 + SEARCH_BAND_ROWS).min(self.row_hi);
            let k_top = (v0..v1).map(|v| self.kmax[v]).max().unwrap_or(0);
            for k in 0..=k_top {
                let kf = f32x8::splat(k as f32);
                // Rows of the band whose search reaches k.
                let (Some(a), Some(b)) =
                    ((v0..v1).find(|&v| self.kmax[v] >= k), (v0..v1).rfind(|&v| self.kmax[v] >= k))
                else {
                    break;
                };
                // Horizontal window sums of the products for the rows the windows touch.
                for r in a - rh..=b + rh {
                    let (tr, br) = (
                        &t_img[r * span..(r + 1) * span],
                        &b_img[(r - k) * span..(r - k + 1) * span],
                    );
                    for ((p, &t), &bb) in products.iter_mut().zip(tr).zip(br) {
                        *p = t as i32 * bb as i32;
                    }
                    let mut s: i32 = products[..2 * rw + 1].iter().sum();
                    let out = &mut hsum[r * tw..(r + 1) * tw];
                    out[0] = s;
                    for x in 1..tw {
                        s += products[x + 2 * rw] - products[x - 1];
                        out[x] = s;
                    }
                }
                col.iter_mut().for_each(|c| *c = 0);
                for r in a - rh..=a + rh {
                    for (c, &s) in col.iter_mut().zip(&hsum[r * tw..(r + 1) * tw]) {
                        *c += s;
                    }
                }
                for v in a..=b {
                    if v > a {
                        let (add, sub) = ((v + rh) * tw, (v - rh - 1) * tw);
                        for ((c, &plus), &minus) in
                            col.iter_mut().zip(&hsum[add..add + tw]).zip(&hsum[sub..sub + tw])
                        {
                            *c += plus - minus;
                        }
                    }
                    if self.kmax[v] < k {
                        continue;
                    }
                    let vb = v - k;
                    let (row, row_b) = (v * tw..(v + 1) * tw, vb * tw..(vb + 1) * tw);
                    // ZNCC of the row: `(n Σtb − Σt Σb) / sqrt(var_t var_b)` of the centred
                    // values; the box sums are exact integers, their combination f32.
                    for x in (0..tw).step_by(CHUNK) {
                        let (i, ib) = (row.start + x, row_b.start + x);
                        let c: [i32; CHUNK] = col[x..x + CHUNK].try_into().expect("a chunk");
                        let c = f32x8::from_i32x8(i32x8::new(c));
                        let (ts, bs) = (load(&t_sum[i..i + CHUNK]), load(&b_sum[ib..ib + CHUNK]));
                        let (ti, bi) = (load(&t_inv[i..i + CHUNK]), load(&b_inv[ib..ib + CHUNK]));
                        let z = (c * nf - ts * bs) * (ti * bi);
                        tracks.push(i, kf, z);
                        bottoms.push(ib, kf, z);
                    }
                }
            }
        }
        (tracks, bottoms)
    }

    // -----------------------------------------------------------------------------------------
    // Checks and sub-pixel refinement

    fn finish(&self, raw: &Raw) -> DisparityMap {
        let (w, h) = (self.width, self.height);
        let p = &self.params;
        let mut disparity = vec![f32::NAN; w * h];
        let mut status = vec![PixelStatus::Cropped; w * h];
        let mut confidence = vec![0f32; w * h];
        let mut score = vec![f32::NAN; w * h];
        disparity
            .par_chunks_mut(w)
            .zip(status.par_chunks_mut(w))
            .zip(confidence.par_chunks_mut(w))
            .zip(score.par_chunks_mut(w))
            .enumerate()
            .for_each(|(v, (((d_row, s_row), c_row), z_row))| {
                if v < self.row_lo || v >= self.row_hi {
                    return;
                }
                for u in 0..w {
                    let i = v * w + u;
                    let k = raw.best_k[i];
                    if k < 0 {
                        continue;
                    }
                    let best = raw.best[i];
                    z_row[u] = best;
                    let (l, r) = (raw.left[i], raw.right[i]);
                    let mut kf = k as f32;
                    if l > NONE && r > NONE {
                        let denom = l + r - 2.0 * best;
                        if denom < 0.0 {
                            kf += (0.5 * (l - r) / denom).clamp(-0.5, 0.5);
                        }
                    }
                    let c1 = 1.0 - best;
                    let c2 = 1.0 - raw.second[i];
                    let distinct = if c2.is_finite() && c2 > 0.0 {
                        (1.0 - c1 / c2).clamp(0.0, 1.0)
                    } else {
                        1.0
                    };
                    let texture = self.top_sigma_dn[i];
                    let lr_ok = {
                        let vb = v as i32 - k;
                        vb >= 0 && {
                            let kb = raw.bottom_best_k[vb as usize * w + u];
                            kb >= 0 && (kb - k).unsigned_abs() as usize <= p.lr_tolerance_rows
                        }
                    };
                    s_row[u] = if texture < p.min_texture_dn {
                        PixelStatus::Textureless
                    } else if best < p.min_zncc {
                        PixelStatus::LowScore
                    } else if c1 > p.uniqueness_ratio * c2 {
                        PixelStatus::Ambiguous
                    } else if !lr_ok {
                        PixelStatus::Occluded
                    } else {
                        PixelStatus::Valid
                    };
                    if s_row[u] == PixelStatus::Valid && p.refine_iterations > 0 {
                        kf = self.refine(u, v, kf, k as f32);
                    }
                    c_row[u] = if s_row[u] == PixelStatus::Textureless {
                        0.0
                    } else {
                        best.max(0.0) * distinct
                    };
                    d_row[u] = -kf;
                }
            });
        if p.ordering_radius_rows > 0 {
            let unordered = self.ordering_violations(&disparity, &status);
            for i in unordered {
                status[i] = PixelStatus::Unordered;
            }
        }
        self.map(disparity, status, confidence, score)
    }

    /// The disparity map of this pair from its per-pixel fields.
    fn map(
        &self,
        disparity_rows: Vec<f32>,
        status: Vec<PixelStatus>,
        confidence: Vec<f32>,
        score: Vec<f32>,
    ) -> DisparityMap {
        let max_disparity_rows =
            (self.row_lo..self.row_hi).map(|v| self.kmax[v]).max().unwrap_or(0);
        DisparityMap {
            width: self.width,
            height: self.height,
            disparity_rows,
            status,
            confidence,
            score,
            max_disparity_rows,
        }
    }

    /// The `2·rw + 1` values of row `row` of a refinement plane (padded, see
    /// [`Prepared::top_f`]) centred on column `u`.
    #[inline]
    fn window_row<'p>(&self, plane: &'p [f32], row: usize, u: usize) -> &'p [f32] {
        let rw = self.params.window_radius_u;
        let start = row * (self.width + 2 * rw) + u;
        &plane[start..start + 2 * rw + 1]
    }

    /// Gauss–Newton (ESM) steps on the continuous shift `s` (bottom row = top row − s) that
    /// minimise the mean-removed SSD of the windows, with the average of both images' vertical
    /// gradients as the Jacobian; stays within one row of the integer winner `k`.
    fn refine(&self, u: usize, v: usize, start: f32, k: f32) -> f32 {
        let (w, h) = (self.width, self.height);
        let rh = self.params.window_radius_v;
        if v < rh + 1 || v + rh + 1 >= h {
            return start;
        }
        let n = self.n as f32;
        let (top, tgrad, bottom, bgrad) =
            (&self.top_f, &self.top_grad, &self.bottom_f, &self.bottom_grad);
        // The top window's sum: the search's exact box sum (below 2²⁴, so exact in f32).
        let sum_t = self.top_sum[v * w + u] as f32;
        let mut s = start;
        for _ in 0..self.params.refine_iterations {
            let y_first = (v - rh) as f32 - s;
            if y_first < 1.0 || y_first + (2 * rh) as f32 + 3.0 > h as f32 {
                return start;
            }
            // Sums of b, g, t·g, b·g, g² over the window (t's sum is fixed).
            let mut sums = WindowSums::new();
            for vt in v - rh..=v + rh {
                // y ≥ 1 (checked above), so truncation is the floor (no libm call).
                let y = vt as f32 - s;
                let r0 = y as usize;
                let f = y - r0 as f32;
                let row = |plane, r| self.window_row(plane, r, u);
                let (tv, tg) = (row(top, vt), row(tgrad, vt));
                let (p0, p1) = (row(bottom, r0), row(bottom, r0 + 1));
                let (g0, g1) = (row(bgrad, r0), row(bgrad, r0 + 1));
                sums.add_row(f, [tv, tg, p0, p1, g0, g1]);
            }
            let acc = sums.totals();
            let num = (acc[2] - sum_t * acc[1] / n) - (acc[3] - acc[0] * acc[1] / n);
            let den = acc[4] - acc[1] * acc[1] / n;
            if den <= 1e-3 {
                return start;
            }
            let step = -num / den;
            s = (s + step).clamp(k - 1.0, k + 1.0);
            if step.abs() < REFINE_CONVERGED_ROWS {
                break;
            }
        }
        s
    }

    /// Valid pixels whose matched bottom row crosses (by more than a row) those of at least a
    /// third of the valid pixels within `ordering_radius_rows` in the same column (and at least
    /// two of them).
    fn ordering_violations(&self, disparity: &[f32], status: &[PixelStatus]) -> Vec<usize> {
        let (w, h) = (self.width, self.height);
        let radius = self.params.ordering_radius_rows;
        (0..h)
            .into_par_iter()
            .flat_map_iter(|v| {
                (0..w).filter_map(move |u| {
                    let i = v * w + u;
                    if status[i] != PixelStatus::Valid {
                        return None;
                    }
                    let vb = v as f32 + disparity[i];
                    let (mut neighbours, mut crossings) = (0usize, 0usize);
                    for vv in v.saturating_sub(radius)..(v + radius + 1).min(h) {
                        let j = vv * w + u;
                        if vv == v || status[j] != PixelStatus::Valid {
                            continue;
                        }
                        neighbours += 1;
                        let vbj = vv as f32 + disparity[j];
                        let crossed = if vv > v { vbj < vb - 1.0 } else { vbj > vb + 1.0 };
                        crossings += usize::from(crossed);
                    }
                    (crossings >= 2 && 3 * crossings >= neighbours).then_some(i)
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::rng::Rng;

    /// Obviously-correct winner-take-all: ZNCC from its definition, in f64, for every pixel and
    /// disparity the fast search considers.
    fn reference(p: &Prepared) -> (Vec<i32>, Vec<f64>, Vec<i32>) {
        let (w, h) = (p.width, p.height);
        let (rw, rh) = (p.params.window_radius_u as isize, p.params.window_radius_v as isize);
        let at =
            |img: &[u16], u: isize, v: usize| img[v * w + u.rem_euclid(w as isize) as usize] as f64;
        let zncc = |u: usize, v: usize, k: usize| {
            let mut pairs = vec![];
            for dv in -rh..=rh {
                for du in -rw..=rw {
                    let vt = (v as isize + dv) as usize;
                    pairs.push((
                        at(p.top, u as isize + du, vt),
                        at(p.bottom, u as isize + du, vt - k),
                    ));
                }
            }
            let n = pairs.len() as f64;
            let (mt, mb) = pairs.iter().fold((0.0, 0.0), |a, q| (a.0 + q.0 / n, a.1 + q.1 / n));
            let cov: f64 = pairs.iter().map(|q| (q.0 - mt) * (q.1 - mb)).sum();
            let vt: f64 = pairs.iter().map(|q| (q.0 - mt).powi(2)).sum();
            let vb: f64 = pairs.iter().map(|q| (q.1 - mb).powi(2)).sum();
            if vt > 0.0 && vb > 0.0 { cov / (vt * vb).sqrt() } else { 0.0 }
        };
        let mut best_k = vec![-1; w * h];
        let mut best = vec![f64::NEG_INFINITY; w * h];
        let mut bottom_best = vec![(f64::NEG_INFINITY, -1); w * h];
        for v in p.row_lo..p.row_hi {
            for u in 0..w {
                for k in 0..=p.kmax[v] {
                    let z = zncc(u, v, k);
                    let i = v * w + u;
                    if z > best[i] {
                        best[i] = z;
                        best_k[i] = k as i32;
                    }
                    let ib = (v - k) * w + u;
                    if z > bottom_best[ib].0 {
                        bottom_best[ib] = (z, k as i32);
                    }
                }
            }
        }
        (best_k, best, bottom_best.iter().map(|b| b.1).collect())
    }

    fn noise_image(w: usize, h: usize, seed: u64) -> Vec<u16> {
        let mut rng = Rng::stream(seed, &[]);
        // Smooth-ish random texture: sum of a coarse and a fine random field.
        let coarse: Vec<f64> = (0..w * h / 16 + w).map(|_| rng.uniform()).collect();
        (0..w * h)
            .map(|i| {
                let (u, v) = (i % w, i / w);
                let c = coarse[(v / 4) * (w / 4) + u / 4];
                ((c * 600.0 + rng.uniform() * 400.0) as u16).min(1020)
            })
            .collect()
    }

    #[test]
    fn streaming_search_matches_brute_force() {
        let (w, h) = (48, 24);
        let top = noise_image(w, h, 11);
        // Bottom: the top shifted up by a varying amount plus independent noise.
        let mut rng = Rng::stream(12, &[]);
        let bottom: Vec<u16> = (0..w * h)
            .map(|i| {
                let (u, v) = (i % w, i / w);
                let shift = 2 + (u / 12);
                let src = (v + shift).min(h - 1);
                (top[src * w + u] as f64 + 20.0 * rng.normal()).clamp(0.0, 1020.0) as u16
            })
            .collect();
        let params = StereoParams {
            min_range_m: 0.3,
            window_radius_u: 2,
            window_radius_v: 2,
            tile_columns: 5,
            ..StereoParams::default()
        };
        let p = Prepared::new(w, h, &top, &bottom, 0.2, &params).expect("valid");
        let raw = p.raw_matches();
        let (best_k, best, bottom_k) = reference(&p);
        let (mut compared, mut agree_top) = (0, 0);
        for i in 0..w * h {
            if best_k[i] < 0 {
                assert_eq!(raw.best_k[i], -1, "pixel {i}");
                continue;
            }
            assert!(
                (raw.best[i] as f64 - best[i]).abs() < 1e-4,
                "pixel {i}: {} vs {}",
                raw.best[i],
                best[i]
            );
            compared += 1;
            agree_top += usize::from(raw.best_k[i] == best_k[i]);
        }
        assert!(compared > 500, "{compared}");
        // The same winners, up to float ties.
        assert!(agree_top as f64 > 0.99 * compared as f64, "{agree_top} of {compared}");
        let agree = (0..w * h).filter(|&i| bottom_k[i] == raw.bottom_best_k[i]).count();
        assert!(agree as f64 > 0.99 * (w * h) as f64, "{agree}");
        let map = p.finish(&raw);
        assert!(map.valid_fraction() > 0.5, "{}", map.valid_fraction());
    }

    #[test]
    fn branch_free_rows_match_the_scalar_track() {
        let mut rng = Rng::stream(5, &[]);
        let (lanes, disparities) = (24, 40);
        let mut tracks = Tracks::new(lanes);
        let mut scalar = vec![Track::EMPTY; lanes];
        let mut bottoms = Bottoms::new(lanes);
        for k in 0..disparities {
            // Coarse values so that ties and adjacent winners occur.
            let z: Vec<f32> =
                (0..lanes).map(|_| (rng.uniform() * 8.0).floor() as f32 / 8.0).collect();
            for i in (0..lanes).step_by(CHUNK) {
                let zc = load(&z[i..i + CHUNK]);
                tracks.push(i, f32x8::splat(k as f32), zc);
                bottoms.push(i, f32x8::splat(k as f32), zc);
            }
            for (t, &zx) in scalar.iter_mut().zip(&z) {
                t.push(k, zx);
            }
        }
        for (x, t) in scalar.iter().enumerate() {
            let got = (tracks.best[x], tracks.best_k[x] as i32, tracks.left[x], tracks.right[x]);
            assert_eq!(got, (t.best, t.best_k, t.left, t.right), "lane {x}");
            assert_eq!((tracks.second[x], tracks.prev[x]), (t.second, t.prev), "lane {x}");
            assert_eq!((bottoms.best[x], bottoms.best_k[x] as i32), (t.best, t.best_k), "lane {x}");
        }
    }

    #[test]
    fn track_keeps_the_best_non_adjacent_second() {
        let costs = [0.1, 0.5, 0.2, 0.9, 0.95, 0.3, 0.85, 0.1];
        let mut t = Track::EMPTY;
        for (k, &z) in costs.iter().enumerate() {
            t.push(k as i32, z);
        }
        assert_eq!(t.best_k, 4);
        assert_eq!((t.left, t.right), (0.9, 0.3));
        // Excluding k = 3, 4, 5: the best is 0.85 at k = 6.
        assert_eq!(t.second, 0.85);
        let mut t = Track::EMPTY;
        for (k, &z) in [0.2, 0.6, 0.7, 0.8].iter().enumerate() {
            t.push(k as i32, z);
        }
        assert_eq!((t.best_k, t.second), (3, 0.6));
    }

    /// A smooth analytic texture (sums of sinusoids) and the same texture moved up by `shift`
    /// rows, as luminance.
    fn shifted_pair(w: usize, h: usize, shift: f64) -> (Vec<u16>, Vec<u16>) {
        let f = |u: f64, v: f64| {
            510.0
                + 150.0 * (0.45 * u + 0.8 * v).sin()
                + 120.0 * (0.9 * v - 0.3 * u + 1.0).sin()
                + 80.0 * (1.7 * v + 0.6 * u).cos()
                + 60.0 * (2.6 * v - 1.1 * u).sin()
        };
        let image = |dv: f64| -> Vec<u16> {
            (0..w * h).map(|i| f((i % w) as f64, (i / w) as f64 + dv).round() as u16).collect()
        };
        (image(0.0), image(shift))
    }

    #[test]
    fn refinement_recovers_a_sub_pixel_shift_better_than_the_parabola() {
        let (w, h, shift) = (128, 64, 2.3);
        let (top, bottom) = shifted_pair(w, h, shift);
        let error = |refine_iterations| {
            let params = StereoParams { min_range_m: 0.3, refine_iterations, ..Default::default() };
            let map = match_vertical_luma(w, h, &top, &bottom, 0.2, &params).expect("matches");
            let mut e: Vec<f32> = (0..w * h)
                .filter(|&i| map.is_valid(i))
                .map(|i| (map.disparity_rows[i] + shift as f32).abs())
                .collect();
            assert!(e.len() > w * h / 2, "valid {}", e.len());
            e.sort_by(f32::total_cmp);
            e[e.len() / 2]
        };
        let (parabola, refined) = (error(0), error(2));
        assert!(parabola < 0.25, "parabola {parabola}");
        assert!(refined < 0.03 && refined < 0.5 * parabola, "{refined} vs {parabola}");
    }

    #[test]
    fn ordering_check_flags_a_crossing_match_only() {
        // One column of consistent matches (disparity −3) with an outlier at row 20 whose
        // bottom row (20 − 9 = 11) falls above its neighbours' (≈ 14..17).
        let (w, h) = (80, 40);
        let img = vec![0u16; w * h];
        let params = StereoParams { ordering_radius_rows: 4, ..Default::default() };
        let p = Prepared::new(w, h, &img, &img, 0.2, &params).expect("valid");
        let mut disparity = vec![-3.0f32; w * h];
        let status = vec![PixelStatus::Valid; w * h];
        disparity[20 * w + 5] = -9.0;
        let flagged = p.ordering_violations(&disparity, &status);
        assert_eq!(flagged, vec![20 * w + 5]);
        // A slanted surface (disparity changing by 0.2 rows per row) keeps its order.
        let slanted: Vec<f32> = (0..w * h).map(|i| -3.0 - 0.2 * (i / w) as f32).collect();
        assert!(p.ordering_violations(&slanted, &status).is_empty());
    }

    #[test]
    fn bad_inputs_are_refused() {
        let img = vec![0u16; 64 * 32];
        let p = StereoParams::default();
        assert!(matches!(
            match_vertical_luma(64, 31, &img, &img, 0.2, &p),
            Err(StereoError::BadSize(..))
        ));
        assert!(matches!(
            match_vertical_luma(64, 32, &img, &img, -1.0, &p),
            Err(StereoError::BadBaseline(_))
        ));
        let bad = StereoParams { uniqueness_ratio: 0.0, ..p };
        assert!(matches!(
            match_vertical_luma(64, 32, &img, &img, 0.2, &bad),
            Err(StereoError::BadParams { .. })
        ));
        // A flat pair: everything cropped or textureless, nothing valid, no panic.
        let map = match_vertical_luma(64, 32, &img, &img, 0.2, &p).expect("runs");
        assert_eq!(map.valid_fraction(), 0.0);
        assert!(
            map.status.iter().all(|s| matches!(s, PixelStatus::Cropped | PixelStatus::Textureless))
        );
    }
}
