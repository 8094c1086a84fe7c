//! From vertical disparity to metric depth (SPEC §1, issue 5 points 3 and 7): the range map of
//! the top camera, its artifacts (16-bit millimetre PNG, colour-mapped disparity PNG, coloured
//! point cloud as binary PLY) and the 3D position of a top-image pixel (`array_pixel`,
//! `source_pixel` of SPEC §3).
//!
//! Ranges come from `equirect::range_from_disparity` only; points are in the top camera's frame
//! (`p_in_top = range · ray(u, v)`), metres. Invalid pixels are NaN in [`DepthMap::range_m`],
//! 0 in the millimetre PNG and black in the disparity PNG. Encoding goes to bytes in memory;
//! writing files is the caller's business.

use std::io::Cursor;

use image::{ImageBuffer, Luma, Rgb, RgbImage};
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::core::vision::equirect::{Equirect, Rays, range_from_disparity};
use crate::core::vision::stereo::DisparityMap;

/// Range from the top camera per pixel (m), row-major `width × height`; NaN where unknown.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    pub range_m: Vec<f32>,
}

/// A point of the cloud, in the top camera's frame, with the top image's colour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudPoint {
    pub p_in_top_m: [f32; 3],
    pub rgb: [u8; 3],
}

/// Why depth cannot be produced or encoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthError {
    #[error("the colour image is {got:?}, the depth map {want:?}")]
    SizeMismatch { got: (usize, usize), want: (usize, usize) },
    #[error("pixel ({0}, {1}) is outside the image")]
    OutsideImage(f64, f64),
    #[error("no valid depth within {radius} pixels of ({u}, {v})")]
    NoDepth { u: f64, v: f64, radius: usize },
    #[error("encoding failed: {0}")]
    Encode(String),
}

/// Range (m) of the top pixel in (fractional) row `v_top` whose match is `disparity_rows`
/// rows away in the bottom image (`v_bottom − v_top`, ≤ 0), for an image `height` rows tall.
/// `None` when the rays do not meet in front of the cameras.
///
/// ```
/// use avrecon::core::vision::depth::range_from_rows;
/// use avrecon::core::vision::equirect::{stereo_polar_angles, Equirect};
/// use nalgebra::Vector3;
/// let image = Equirect::new(1024, 512);
/// let p = Vector3::new(0.5, 2.5, -0.8);
/// let (top, bottom) = stereo_polar_angles(&p, 0.2).unwrap();
/// let (v_top, v_bottom) = (image.row(top), image.row(bottom));
/// let r = range_from_rows(512, v_top, v_bottom - v_top, 0.2).unwrap();
/// assert!((r - p.norm()).abs() < 1e-9);
/// ```
pub fn range_from_rows(
    height: usize,
    v_top: f64,
    disparity_rows: f64,
    baseline_m: f64,
) -> Option<f64> {
    let image = Equirect::new(2 * height, height);
    let row_rad = std::f64::consts::PI / height as f64;
    range_from_disparity(image.polar(v_top), disparity_rows * row_rad, baseline_m)
}

/// The range map of the valid pixels of a disparity map.
///
/// ```
/// use avrecon::core::vision::depth::range_map;
/// use avrecon::core::vision::stereo::{DisparityMap, PixelStatus};
/// let (w, h) = (32, 16);
/// let map = DisparityMap {
///     width: w,
///     height: h,
///     disparity_rows: vec![-0.5; w * h],
///     status: vec![PixelStatus::Valid; w * h],
///     confidence: vec![1.0; w * h],
///     score: vec![1.0; w * h],
///     max_disparity_rows: 4,
/// };
/// let depth = range_map(&map, 0.2);
/// // Half a row of 11.25° at the horizon: about B / 0.098 rad ≈ 2 m.
/// let r = depth.range_m[7 * w + 3];
/// assert!((r - 2.04).abs() < 0.05, "{r}");
/// ```
pub fn range_map(disparity: &DisparityMap, baseline_m: f64) -> DepthMap {
    let (w, h) = (disparity.width, disparity.height);
    let range_m = (0..w * h)
        .into_par_iter()
        .map(|i| {
            if !disparity.is_valid(i) {
                return f32::NAN;
            }
            let v = (i / w) as f64;
            range_from_rows(h, v, disparity.disparity_rows[i] as f64, baseline_m)
                .map_or(f32::NAN, |r| r as f32)
        })
        .collect();
    DepthMap { width: w, height: h, range_m }
}

impl DepthMap {
    fn image(&self) -> Equirect {
        Equirect::new(self.width, self.height)
    }

    /// The point of pixel `(u, v)` in the top camera's frame, if its range is known.
    pub fn point_in_top(&self, u: usize, v: usize) -> Option<Vector3<f64>> {
        let r = *self.range_m.get(v * self.width + u)?;
        (u < self.width && r.is_finite()).then(|| self.image().ray(u as f64, v as f64) * r as f64)
    }

    /// The 3D position (top camera frame, m) seen at a (fractional) pixel of the top image: the
    /// median of the valid ranges within `radius` pixels (a `(2r+1)²` square around the nearest
    /// pixel, wrapping in azimuth) along the ray through `(u, v)`. This is how `array_pixel` and
    /// `source_pixel` become positions.
    ///
    /// ```
    /// use avrecon::core::vision::depth::DepthMap;
    /// let mut depth = DepthMap { width: 64, height: 32, range_m: vec![2.0; 64 * 32] };
    /// depth.range_m[16 * 64 + 32] = 9.0; // an outlier is voted out by the median
    /// let p = depth.pixel_position(32.0, 16.0, 1).unwrap();
    /// assert!((p.norm() - 2.0).abs() < 1e-6);
    /// ```
    ///
    /// # Errors
    /// [`DepthError::OutsideImage`] for a pixel outside the image or not finite,
    /// [`DepthError::NoDepth`] when no pixel of the neighbourhood has a valid range.
    pub fn pixel_position(
        &self,
        u: f64,
        v: f64,
        radius: usize,
    ) -> Result<Vector3<f64>, DepthError> {
        let inside = u.is_finite()
            && v.is_finite()
            && (-0.5..self.width as f64 - 0.5).contains(&u)
            && (-0.5..self.height as f64 - 0.5).contains(&v);
        if !inside {
            return Err(DepthError::OutsideImage(u, v));
        }
        let (uc, vc) = (u.round() as isize, v.round() as isize);
        let r = radius as isize;
        let mut ranges: Vec<f32> = Vec::with_capacity((2 * radius + 1).pow(2));
        for vv in (vc - r).max(0)..=(vc + r).min(self.height as isize - 1) {
            for du in -r..=r {
                let uu = (uc + du).rem_euclid(self.width as isize) as usize;
                let range = self.range_m[vv as usize * self.width + uu];
                if range.is_finite() {
                    ranges.push(range);
                }
            }
        }
        if ranges.is_empty() {
            return Err(DepthError::NoDepth { u, v, radius });
        }
        ranges.sort_by(f32::total_cmp);
        let m = ranges.len() / 2;
        let median = if ranges.len() % 2 == 1 {
            ranges[m] as f64
        } else {
            0.5 * (ranges[m - 1] + ranges[m]) as f64
        };
        Ok(self.image().ray(u, v) * median)
    }

    /// Every `stride`-th pixel (in both directions) with a valid range as a coloured point in
    /// the top camera's frame.
    ///
    /// # Errors
    /// [`DepthError::SizeMismatch`] when `top` is not the depth map's size.
    pub fn point_cloud(
        &self,
        top: &RgbImage,
        stride: usize,
    ) -> Result<Vec<CloudPoint>, DepthError> {
        let got = (top.width() as usize, top.height() as usize);
        if got != (self.width, self.height) {
            return Err(DepthError::SizeMismatch { got, want: (self.width, self.height) });
        }
        let (stride, rays) = (stride.max(1), Rays::new(self.image()));
        let rows: Vec<usize> = (0..self.height).step_by(stride).collect();
        Ok(rows
            .into_par_iter()
            .flat_map_iter(|v| {
                let rays = &rays;
                (0..self.width).step_by(stride).filter_map(move |u| {
                    let r = self.range_m[v * self.width + u];
                    r.is_finite().then(|| {
                        let p = rays.ray(u, v) * f64::from(r);
                        CloudPoint {
                            p_in_top_m: [p.x as f32, p.y as f32, p.z as f32],
                            rgb: top.get_pixel(u as u32, v as u32).0,
                        }
                    })
                })
            })
            .collect())
    }

    /// 16-bit greyscale PNG of the range in millimetres (0 = invalid, saturating at 65.535 m).
    ///
    /// # Errors
    /// [`DepthError::Encode`] if the PNG encoder fails (it does not for a consistent map).
    pub fn encode_range_png_mm(&self) -> Result<Vec<u8>, DepthError> {
        let mm: Vec<u16> = self
            .range_m
            .iter()
            .map(|&r| {
                if r.is_finite() && r > 0.0 {
                    (r * 1000.0).round().clamp(1.0, 65535.0) as u16
                } else {
                    0
                }
            })
            .collect();
        let img: ImageBuffer<Luma<u16>, Vec<u16>> =
            ImageBuffer::from_raw(self.width as u32, self.height as u32, mm)
                .ok_or_else(|| DepthError::Encode("range buffer size".into()))?;
        let mut bytes = Vec::new();
        img.write_to(&mut Cursor::new(&mut bytes), image::ImageFormat::Png)
            .map_err(|e| DepthError::Encode(e.to_string()))?;
        Ok(bytes)
    }
}

/// Stops of the viridis colour map at 0, 1/8, …, 1 (perceptually uniform, colour-blind safe).
const VIRIDIS: [[u8; 3]; 9] = [
    [0x44, 0x01, 0x54],
    [0x48, 0x28, 0x78],
    [0x3e, 0x49, 0x89],
    [0x31, 0x68, 0x8e],
    [0x26, 0x82, 0x8e],
    [0x1f, 0x9e, 0x89],
    [0x35, 0xb7, 0x79],
    [0x6e, 0xce, 0x58],
    [0xfd, 0xe7, 0x25],
];

/// Viridis colour of `t ∈ [0, 1]` (clamped), linear between the stops.
pub fn viridis(t: f64) -> [u8; 3] {
    let x = t.clamp(0.0, 1.0) * 8.0;
    let i = (x.floor() as usize).min(7);
    let f = x - i as f64;
    std::array::from_fn(|c| {
        let (a, b) = (VIRIDIS[i][c] as f64, VIRIDIS[i + 1][c] as f64);
        (a + (b - a) * f).round() as u8
    })
}

/// Colour-mapped disparity: `|d|` from 0 (far, dark violet) to the 99th percentile of the
/// valid pixels' `|d|` (near, yellow; nearer pixels saturate) on viridis, so the room's own
/// depth range fills the map; pixels that are not valid are black.
///
/// # Errors
/// [`DepthError::Encode`] if the PNG encoder fails.
pub fn encode_disparity_png(disparity: &DisparityMap) -> Result<Vec<u8>, DepthError> {
    let mut magnitudes: Vec<f32> = (0..disparity.status.len())
        .filter(|&i| disparity.is_valid(i))
        .map(|i| disparity.disparity_rows[i].abs())
        .collect();
    let at = magnitudes.len() * 99 / 100;
    let scale = (at < magnitudes.len())
        .then(|| *magnitudes.select_nth_unstable_by(at, f32::total_cmp).1)
        .map_or(disparity.max_disparity_rows as f64, |d| d as f64)
        .max(1e-3);
    let img = RgbImage::from_fn(disparity.width as u32, disparity.height as u32, |u, v| {
        let i = v as usize * disparity.width + u as usize;
        if disparity.is_valid(i) {
            Rgb(viridis(-disparity.disparity_rows[i] as f64 / scale))
        } else {
            Rgb([0, 0, 0])
        }
    });
    let mut bytes = Vec::new();
    img.write_to(&mut Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| DepthError::Encode(e.to_string()))?;
    Ok(bytes)
}

/// Binary little-endian PLY of a point cloud (`x y z` float, `red green blue` uchar).
pub fn encode_ply(points: &[CloudPoint]) -> Vec<u8> {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment avrecon point cloud, top camera frame, metres\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        points.len()
    );
    let mut bytes = header.into_bytes();
    bytes.reserve(points.len() * 15);
    for p in points {
        for c in p.p_in_top_m {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
        bytes.extend_from_slice(&p.rgb);
    }
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::vision::equirect::stereo_polar_angles;
    use crate::synth::rng::Rng;

    #[test]
    fn projected_points_round_trip_through_disparity() {
        // Points in the top camera's frame → both cameras' rows → disparity → range → point.
        let (h, baseline) = (750, 0.25);
        let image = Equirect::new(2 * h, h);
        let mut rng = Rng::stream(5, &[]);
        for _ in 0..2000 {
            let p = Vector3::new(
                rng.uniform() * 8.0 - 4.0,
                rng.uniform() * 8.0 - 4.0,
                rng.uniform() * 4.0 - 2.0,
            );
            let Some((top, bottom)) = stereo_polar_angles(&p, baseline) else { continue };
            if !(0.1..std::f64::consts::PI - 0.1).contains(&top) {
                continue;
            }
            let (u, v_top) = image.pixel(&p).expect("non-zero");
            let d_rows = image.row(bottom) - v_top;
            assert!(d_rows < 0.0, "a lower bottom camera sees the point higher");
            let r = range_from_rows(h, v_top, d_rows, baseline).expect("rays meet");
            assert!((r - p.norm()).abs() < 1e-9 * p.norm().max(1.0), "{p}: {r}");
            let back = image.ray(u, v_top) * r;
            assert!((back - p).norm() < 1e-8);
        }
    }

    #[test]
    fn pixel_position_reads_a_plane_back() {
        // A wall at y = 2.5 m in front of the camera: every pixel looking at it gets its range.
        let image = Equirect::new(256, 128);
        let range_m = (0..256 * 128)
            .map(|i| {
                let d = image.ray((i % 256) as f64, (i / 256) as f64);
                if d.y > 0.3 { (2.5 / d.y) as f32 } else { f32::NAN }
            })
            .collect();
        let depth = DepthMap { width: 256, height: 128, range_m };
        let p = depth.pixel_position(140.0, 70.0, 2).expect("on the wall");
        assert!((p.y - 2.5).abs() < 0.02, "{p}");
        let q = image.ray(140.0, 70.0) * (2.5 / image.ray(140.0, 70.0).y);
        assert!((p - q).norm() < 0.03);
        assert!(matches!(depth.pixel_position(0.0, 64.0, 2), Err(DepthError::NoDepth { .. })));
        assert!(matches!(depth.pixel_position(300.0, 64.0, 2), Err(DepthError::OutsideImage(..))));
        assert!(matches!(
            depth.pixel_position(f64::NAN, 64.0, 2),
            Err(DepthError::OutsideImage(..))
        ));
    }

    #[test]
    fn artifacts_encode_and_decode() {
        let (w, h) = (32, 16);
        let mut depth = DepthMap {
            width: w,
            height: h,
            range_m: (0..w * h).map(|i| 0.5 + i as f32 * 0.01).collect(),
        };
        depth.range_m[3] = f32::NAN;
        let png = depth.encode_range_png_mm().expect("encodes");
        let back = image::load_from_memory(&png).expect("decodes").into_luma16();
        assert_eq!(back.get_pixel(3, 0).0[0], 0);
        assert_eq!(back.get_pixel(5, 2).0[0], ((0.5 + 69.0 * 0.01f32) * 1000.0).round() as u16);
        let top = RgbImage::from_pixel(w as u32, h as u32, Rgb([10, 20, 30]));
        let cloud = depth.point_cloud(&top, 1).expect("same size");
        assert_eq!(cloud.len(), w * h - 1);
        let ply = encode_ply(&cloud);
        let header_end = ply.windows(11).position(|s| s == b"end_header\n").expect("header") + 11;
        assert_eq!(ply.len() - header_end, cloud.len() * 15);
        assert!(depth.point_cloud(&RgbImage::new(4, 2), 1).is_err());
        assert_eq!(viridis(0.0), [0x44, 0x01, 0x54]);
        assert_eq!(viridis(1.0), [0xfd, 0xe7, 0x25]);
    }

    // -----------------------------------------------------------------------------------------
    // End to end on a rendered room: renderer truth → matcher → range.

    use crate::core::vision::stereo::{PixelStatus, StereoParams, match_vertical};
    use crate::synth::room_vision::{
        HitSurface, Material, StereoRender, demo_scene, render_stereo_pair,
    };
    use std::sync::OnceLock;

    const BASELINE_M: f64 = 0.2;

    struct Fixture {
        pair: StereoRender,
        map: DisparityMap,
        depth: DepthMap,
    }

    /// The demo room at 768×384 (the smallest size at which the issue's 5 cm hold per pixel
    /// with a 0.2 m baseline), rendered and matched once for all tests below.
    fn fixture() -> &'static Fixture {
        static FIXTURE: OnceLock<Fixture> = OnceLock::new();
        FIXTURE.get_or_init(|| {
            let pair = render_stereo_pair(&demo_scene(768, BASELINE_M)).expect("renders");
            let map = match_vertical(&pair.top, &pair.bottom, BASELINE_M, &StereoParams::default())
                .expect("matches");
            let depth = range_map(&map, BASELINE_M);
            Fixture { pair, map, depth }
        })
    }

    fn quantile(mut xs: Vec<f64>, q: f64) -> f64 {
        xs.sort_by(f64::total_cmp);
        xs[((xs.len() - 1) as f64 * q).round() as usize]
    }

    fn uncropped(f: &Fixture) -> impl Iterator<Item = usize> + '_ {
        (0..f.map.status.len()).filter(|&i| f.map.status[i] != PixelStatus::Cropped)
    }

    #[test]
    fn textured_walls_are_within_the_issue_tolerances() {
        let f = fixture();
        let t = &f.pair.truth;
        let walls: Vec<usize> = uncropped(f)
            .filter(|&i| t.material[i] == Material::Textured)
            .filter(|&i| matches!(t.surface[i], HitSurface::Room(side) if side.axis() < 2))
            .collect();
        let valid: Vec<usize> = walls.iter().copied().filter(|&i| f.map.is_valid(i)).collect();
        let share = valid.len() as f64 / walls.len() as f64;
        assert!(share > 0.9, "valid share of textured walls {share:.3}");
        let (near, far): (Vec<usize>, Vec<usize>) =
            valid.iter().partition(|&&i| t.range_m[i] <= 4.0);
        let err = |i: usize| (f.depth.range_m[i] - t.range_m[i]).abs() as f64;
        let near_err: Vec<f64> = near.iter().map(|&i| err(i)).collect();
        let (median, p90) = (quantile(near_err.clone(), 0.5), quantile(near_err, 0.9));
        assert!(median < 0.05 && p90 < 0.05, "≤ 4 m: median {median:.4} m, p90 {p90:.4} m");
        if far.len() > 100 {
            let rel: Vec<f64> = far.iter().map(|&i| err(i) / t.range_m[i] as f64).collect();
            let (median, p90) = (quantile(rel.clone(), 0.5), quantile(rel, 0.9));
            assert!(median < 0.02 && p90 < 0.02, "> 4 m: median {median:.4}, p90 {p90:.4}");
        }
        // Sanity of the whole map: most of the image outside the polar caps is matched.
        assert!(f.map.valid_fraction() > 0.75, "{}", f.map.valid_fraction());
    }

    #[test]
    fn bidirectional_check_rejects_pixels_occluded_in_the_bottom_view() {
        // The band of wall behind the cabinet's top rear edge is seen only by the top camera.
        let f = fixture();
        let t = &f.pair.truth;
        let textured: Vec<usize> =
            uncropped(f).filter(|&i| t.material[i] == Material::Textured).collect();
        let (hidden, seen): (Vec<usize>, Vec<usize>) =
            textured.iter().partition(|&&i| !t.visible_from_bottom[i]);
        assert!(hidden.len() > 200, "occluded pixels in the scene: {}", hidden.len());
        let rejected = |px: &[usize]| {
            px.iter().filter(|&&i| !f.map.is_valid(i)).count() as f64 / px.len() as f64
        };
        let (hidden_rejected, seen_rejected) = (rejected(&hidden), rejected(&seen));
        assert!(hidden_rejected > 0.5, "occluded pixels rejected: {hidden_rejected:.3}");
        assert!(seen_rejected < 0.15, "visible pixels rejected: {seen_rejected:.3}");
        // The bidirectional check is what singles them out: `Occluded` is far more common
        // among them than among visible pixels.
        let occluded = |px: &[usize]| {
            px.iter().filter(|&&i| f.map.status[i] == PixelStatus::Occluded).count() as f64
                / px.len() as f64
        };
        let (hidden_occluded, seen_occluded) = (occluded(&hidden), occluded(&seen));
        assert!(
            hidden_occluded > 10.0 * seen_occluded,
            "{hidden_occluded:.3} vs {seen_occluded:.4}"
        );
    }

    #[test]
    fn featureless_wall_is_mostly_invalid_with_low_confidence() {
        let f = fixture();
        let t = &f.pair.truth;
        let mean_conf = |m: Material| {
            let px: Vec<usize> = uncropped(f).filter(|&i| t.material[i] == m).collect();
            let valid = px.iter().filter(|&&i| f.map.is_valid(i)).count() as f64 / px.len() as f64;
            (px.iter().map(|&i| f.map.confidence[i] as f64).sum::<f64>() / px.len() as f64, valid)
        };
        let (featureless_conf, featureless_valid) = mean_conf(Material::Featureless);
        let (textured_conf, _) = mean_conf(Material::Textured);
        assert!(featureless_valid < 0.3, "featureless valid share {featureless_valid:.3}");
        assert!(
            featureless_conf < 0.5 * textured_conf,
            "{featureless_conf:.3} vs {textured_conf:.3}"
        );
    }

    #[test]
    fn glass_shows_the_depth_of_what_lies_behind_it() {
        // The paper's failure mode: stereo on glass returns the wall behind, confidently.
        let f = fixture();
        let t = &f.pair.truth;
        let glass: Vec<usize> = uncropped(f)
            .filter(|&i| t.material[i] == Material::Glass && f.map.is_valid(i))
            .collect();
        assert!(glass.len() > 1000, "{}", glass.len());
        let rel = |i: usize, want: f32| ((f.depth.range_m[i] - want) / want).abs() as f64;
        let behind = quantile(glass.iter().map(|&i| rel(i, t.apparent_range_m[i])).collect(), 0.5);
        let surface = quantile(glass.iter().map(|&i| rel(i, t.range_m[i])).collect(), 0.5);
        assert!(behind < 0.03, "median error against what is behind the glass: {behind:.3}");
        assert!(surface > 0.2, "median error against the glass itself: {surface:.3}");
    }

    #[test]
    fn mirror_shows_the_depth_of_the_reflection() {
        let f = fixture();
        let t = &f.pair.truth;
        let mirror: Vec<usize> = uncropped(f)
            .filter(|&i| t.material[i] == Material::Mirror && f.map.is_valid(i))
            .collect();
        assert!(mirror.len() > 200, "{}", mirror.len());
        let rel = |i: usize, want: f32| ((f.depth.range_m[i] - want) / want).abs() as f64;
        let virtual_image =
            quantile(mirror.iter().map(|&i| rel(i, t.apparent_range_m[i])).collect(), 0.5);
        let surface = quantile(mirror.iter().map(|&i| rel(i, t.range_m[i])).collect(), 0.5);
        assert!(virtual_image < 0.15 && surface > 0.5, "{virtual_image:.3} vs {surface:.3}");
    }
}
