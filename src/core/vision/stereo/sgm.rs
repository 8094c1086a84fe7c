//! Semi-global matching (Hirschmüller, "Stereo processing by semiglobal matching and mutual
//! information", PAMI 2008) of a vertical equirectangular pair: `StereoParams::method` `sgm`.
//!
//! A column of the top image is an epipolar line: a scene point seen in top row `v` is seen in
//! bottom row `v − k`, `k ≥ 0`. The matcher works column by column on the transposed images
//! (a column's rows contiguous):
//!
//! - **cost**: the Hamming distance of 5 × 5 census transforms (robust to the two cameras'
//!   gain and offset), summed over a `(2·window_radius_u + 1) × (2·window_radius_v + 1)` block,
//!   which averages out per-pixel render and sensor noise;
//! - **aggregation** along three paths, as OpenCV's `SGBM_3WAY`: down and up the column, and
//!   across from the previous column (azimuth wraps, so every tile of columns starts a few
//!   columns early to warm the path up); the usual penalties `P1` for a change of one row and
//!   `P2` for a jump;
//! - **winner-take-all** per top pixel over the summed paths, sub-pixel by a parabola through
//!   the sum at the winner and its neighbours (then, as for the window matcher, the
//!   Gauss–Newton refinement of [`super::Prepared::refine`]);
//! - **checks**: uniqueness (every disparity more than one row from the winner must cost at
//!   least `1 + uniqueness` times as much), the bottom image's own winner over the same sums
//!   (left–right consistency, occlusions), the top window's contrast (textureless), and a
//!   speckle filter: connected regions of similar disparity smaller than `speckle_px` pixels
//!   are dropped (random matches of noise form small islands; surfaces form large ones).
//!
//! Nothing of size pixels × disparities is stored: a tile keeps the block costs of a few
//! columns and one column of each path.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{DisparityMap, PixelStatus, Prepared, StereoError};

/// Tunables of semi-global matching (costs in census bits summed over the block).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SgmParams {
    /// Penalty for a disparity change of one row between neighbours along a path, per block
    /// pixel (default 8; multiplied by the block's pixel count; a census cost is 0–24 a pixel).
    pub p1_per_px: f32,
    /// Penalty for a larger jump, per block pixel (default 24).
    pub p2_per_px: f32,
    /// Every disparity more than one row from the winner must cost at least `1 + uniqueness`
    /// times the winner's sum (default 0.05).
    pub uniqueness: f32,
    /// Connected regions of similar disparity smaller than this are dropped, pixels
    /// (default 100, 0 = no filter)...
    pub speckle_px: usize,
    /// ...where neighbours are connected when their disparities differ by at most this many
    /// rows (default 1).
    pub speckle_range_rows: f32,
    /// Columns each tile's across-path starts before its first column (default 24).
    pub warm_up_columns: usize,
}

impl Default for SgmParams {
    fn default() -> Self {
        Self {
            p1_per_px: 8.0,
            p2_per_px: 24.0,
            uniqueness: 0.05,
            speckle_px: 100,
            speckle_range_rows: 1.0,
            warm_up_columns: 24,
        }
    }
}

pub(super) fn check(p: &SgmParams) -> Result<(), StereoError> {
    let bad = |field, message| Err(StereoError::BadParams { field, message });
    if !(p.p1_per_px >= 0.0 && p.p2_per_px >= p.p1_per_px && p.p2_per_px <= 24.0) {
        return bad("sgm.p2_per_px", "need 0 ≤ p1_per_px ≤ p2_per_px ≤ 24");
    }
    if !(p.uniqueness >= 0.0 && p.uniqueness <= 1.0) {
        return bad("sgm.uniqueness", "must be within [0, 1]");
    }
    if !(p.speckle_range_rows >= 0.0 && p.speckle_range_rows.is_finite()) {
        return bad("sgm.speckle_range_rows", "must be a non-negative number");
    }
    Ok(())
}

/// Bits of the 5 × 5 census (the centre is not compared with itself).
const CENSUS_BITS: u32 = 24;

/// 5 × 5 census of an image given transposed (`t[u * h + v]`), wrapping in azimuth (u) and
/// clamping at the poles (v): bit set where a neighbour is darker than the centre.
fn census(t: &[u16], w: usize, h: usize) -> Vec<u32> {
    let mut out = vec![0u32; w * h];
    out.par_chunks_mut(h).enumerate().for_each(|(u, col)| {
        let cols: [&[u16]; 5] = std::array::from_fn(|j| {
            let uu = (u + w + j - 2) % w;
            &t[uu * h..(uu + 1) * h]
        });
        for (v, c) in col.iter_mut().enumerate() {
            let centre = cols[2][v];
            let mut bits = 0u32;
            for (j, column) in cols.iter().enumerate() {
                for dv in 0..5 {
                    if j == 2 && dv == 2 {
                        continue;
                    }
                    let vv = (v + dv).saturating_sub(2).min(h - 1);
                    bits = (bits << 1) | u32::from(column[vv] < centre);
                }
            }
            *c = bits;
        }
    });
    out
}

/// What the search keeps per top pixel.
#[derive(Clone, Copy)]
struct Winner {
    k: i32,
    /// Summed cost at the winner and at its two neighbours (`u32::MAX` where there is none),
    /// and the least sum more than one row away.
    best: u32,
    left: u32,
    right: u32,
    second: u32,
}

const NO_WINNER: Winner =
    Winner { k: -1, best: u32::MAX, left: u32::MAX, right: u32::MAX, second: u32::MAX };

/// The tiles' results: per top pixel the winner, per bottom pixel its own winner's disparity,
/// both transposed (`u * h + v`).
struct Search {
    top: Vec<Winner>,
    bottom_k: Vec<i32>,
}

/// The paths' sentinel beside a row's disparities: larger than any cost, and small enough
/// that adding a penalty cannot overflow.
const SENTINEL: u16 = 30_000;

impl Prepared<'_> {
    /// Semi-global matching of the prepared pair (module docs), then the same sub-pixel step
    /// and status as the window matcher.
    pub(super) fn sgm(&self) -> DisparityMap {
        let (w, h) = (self.width, self.height);
        let transpose = |img: &[u16]| -> Vec<u16> {
            let mut t = vec![0u16; w * h];
            for v in 0..h {
                for u in 0..w {
                    t[u * h + v] = img[v * w + u];
                }
            }
            t
        };
        let (top_t, bottom_t) = (transpose(self.top), transpose(self.bottom));
        let (ct, cb) = (census(&top_t, w, h), census(&bottom_t, w, h));
        drop((top_t, bottom_t));
        let search = self.sgm_search(&ct, &cb);
        self.sgm_finish(&search)
    }

    fn sgm_search(&self, ct: &[u32], cb: &[u32]) -> Search {
        let (w, h) = (self.width, self.height);
        let threads = rayon::current_num_threads().max(1);
        let tiles = (2 * threads).min(w);
        let tile = w.div_ceil(tiles);
        let starts: Vec<usize> = (0..w).step_by(tile).collect();
        let parts: Vec<(usize, Vec<Winner>, Vec<i32>)> = starts
            .into_par_iter()
            .map(|u0| {
                let n = tile.min(w - u0);
                let (top, bottom) = self.sgm_tile(ct, cb, u0, n);
                (u0, top, bottom)
            })
            .collect();
        let mut search = Search { top: vec![NO_WINNER; w * h], bottom_k: vec![-1; w * h] };
        for (u0, top, bottom) in parts {
            let n = top.len() / h;
            search.top[u0 * h..(u0 + n) * h].copy_from_slice(&top);
            search.bottom_k[u0 * h..(u0 + n) * h].copy_from_slice(&bottom);
        }
        search
    }

    /// Columns `u0 .. u0 + n` (after the warm-up columns before `u0`, wrapping).
    fn sgm_tile(&self, ct: &[u32], cb: &[u32], u0: usize, n: usize) -> (Vec<Winner>, Vec<i32>) {
        let (w, h) = (self.width, self.height);
        let p = &self.params;
        let (rw, rh) = (p.window_radius_u, p.window_radius_v);
        let block = ((2 * rw + 1) * (2 * rh + 1)) as f32;
        let p1 = (p.sgm.p1_per_px * block).round() as u16;
        let p2 = (p.sgm.p2_per_px * block).round().max(p1 as f32) as u16;
        // Disparities 0..d in every row; the rows' own ranges are enforced by the cost.
        let d = (self.row_lo..self.row_hi).map(|v| self.kmax[v] + 1).max().unwrap_or(1);
        let stride = d + 2; // a sentinel on each side of a row's disparities
        let warm = if n == w { 0 } else { p.sgm.warm_up_columns.min(w - n) };
        let span = 2 * rw + 1;
        // Row-window sums of the census cost of the last `span` columns (a ring), and their
        // running sum: the block cost of the current column (at most 24 × the block's pixels,
        // so exact in u16 for every window the parameters allow).
        let mut ring: Vec<Vec<u16>> = vec![vec![0u16; h * d]; span];
        let mut cost = vec![0u16; h * d];
        let mut scratch = (vec![0u16; h * d], vec![0u16; d]);
        let mut across = vec![0u16; h * stride];
        let mut across_next = vec![0u16; h * stride];
        let mut down = vec![0u16; h * stride];
        let mut up_row = vec![0u16; stride];
        let mut up_prev = vec![0u16; stride];
        let mut sum = vec![0u16; h * d];
        let mut top = vec![NO_WINNER; n * h];
        let mut bottom = vec![-1i32; n * h];
        let mut bottom_best = vec![u32::MAX; h];
        let column_of =
            |offset: isize| -> usize { (u0 as isize + offset).rem_euclid(w as isize) as usize };
        let first = -(warm as isize);
        // Fill the ring with the columns before the first one's block centre.
        for (j, slot) in ring.iter_mut().take(span - 1).enumerate() {
            let u = column_of(first - rw as isize + j as isize);
            self.row_window_cost(ct, cb, u, d, slot, &mut scratch);
            for (c, &x) in cost.iter_mut().zip(slot.iter()) {
                *c += x;
            }
        }
        let mut fresh = true;
        for (step, offset) in (first..n as isize).enumerate() {
            // The block's newest column enters the ring (and the block cost), the oldest leaves.
            let newest = column_of(offset + rw as isize);
            let slot = (step + span - 1) % span;
            if step > 0 {
                for (c, &x) in cost.iter_mut().zip(&ring[slot]) {
                    *c -= x;
                }
            }
            self.row_window_cost(ct, cb, newest, d, &mut ring[slot], &mut scratch);
            for (c, &x) in cost.iter_mut().zip(&ring[slot]) {
                *c += x;
            }
            // Across path from the previous column.
            for v in 0..h {
                let c = &cost[v * d..(v + 1) * d];
                let out = &mut across_next[v * stride..(v + 1) * stride];
                if fresh {
                    out[1..=d].copy_from_slice(c);
                } else {
                    let prev = &across[v * stride..(v + 1) * stride];
                    path_step(prev, c, out, d, p1, p2);
                }
                out[0] = SENTINEL;
                out[d + 1] = SENTINEL;
            }
            std::mem::swap(&mut across, &mut across_next);
            fresh = false;
            if offset < 0 {
                continue;
            }
            let local = offset as usize;
            // Down the column, then up it, summing the three paths and choosing winners.
            for v in 0..h {
                let c = &cost[v * d..(v + 1) * d];
                let (before, rest) = down.split_at_mut(v * stride);
                let out = &mut rest[..stride];
                if v == 0 {
                    out[1..=d].copy_from_slice(c);
                } else {
                    path_step(&before[(v - 1) * stride..], c, out, d, p1, p2);
                }
                out[0] = SENTINEL;
                out[d + 1] = SENTINEL;
                let a = &across[v * stride + 1..v * stride + 1 + d];
                let s = &mut sum[v * d..(v + 1) * d];
                for ((s, &x), &y) in s.iter_mut().zip(a).zip(&out[1..=d]) {
                    *s = x.saturating_add(y);
                }
            }
            bottom_best.iter_mut().for_each(|b| *b = u32::MAX);
            let column_bottom = &mut bottom[local * h..(local + 1) * h];
            for v in (0..h).rev() {
                let c = &cost[v * d..(v + 1) * d];
                if v == h - 1 {
                    up_row[1..=d].copy_from_slice(c);
                } else {
                    path_step(&up_prev, c, &mut up_row, d, p1, p2);
                }
                up_row[0] = SENTINEL;
                up_row[d + 1] = SENTINEL;
                let s = &mut sum[v * d..(v + 1) * d];
                for (s, &x) in s.iter_mut().zip(&up_row[1..=d]) {
                    *s = s.saturating_add(x);
                }
                std::mem::swap(&mut up_row, &mut up_prev);
                if v < self.row_lo || v >= self.row_hi {
                    continue;
                }
                let kmax = self.kmax[v].min(d - 1);
                top[local * h + v] = winner(&s[..=kmax]);
                // The bottom pixel v − k's own winner over the same sums.
                for (k, &x) in s[..=kmax.min(v)].iter().enumerate() {
                    let b = v - k;
                    if (x as u32) < bottom_best[b] {
                        bottom_best[b] = x as u32;
                        column_bottom[b] = k as i32;
                    }
                }
            }
        }
        (top, bottom)
    }

    /// For column `u`: per row the census Hamming cost of every disparity `0..d`, summed over
    /// the block's rows (`2·window_radius_v + 1`); a disparity that leaves the image or the
    /// row's search range costs every bit (it never wins: the winner is taken within the
    /// range). `scratch`: `h·d` and `d` values.
    fn row_window_cost(
        &self,
        ct: &[u32],
        cb: &[u32],
        u: usize,
        d: usize,
        out: &mut [u16],
        (pixel, running): &mut (Vec<u16>, Vec<u16>),
    ) {
        let h = self.height;
        let rh = self.params.window_radius_v;
        let (top, bottom) = (&ct[u * h..(u + 1) * h], &cb[u * h..(u + 1) * h]);
        // Per-pixel costs row by row, then the running sum over the window's rows.
        for v in 0..h {
            let row = &mut pixel[v * d..(v + 1) * d];
            let t = top[v];
            let reach = self.kmax[v].min(v).min(d - 1);
            for (k, x) in row[..=reach].iter_mut().enumerate() {
                *x = (t ^ bottom[v - k]).count_ones() as u16;
            }
            row[reach + 1..].iter_mut().for_each(|x| *x = CENSUS_BITS as u16);
        }
        running.iter_mut().for_each(|x| *x = 0);
        let clamp = |v: isize| v.clamp(0, h as isize - 1) as usize;
        for dv in -(rh as isize)..=(rh as isize) {
            let r = clamp(dv);
            for (s, &x) in running.iter_mut().zip(&pixel[r * d..(r + 1) * d]) {
                *s += x;
            }
        }
        for v in 0..h {
            out[v * d..(v + 1) * d].copy_from_slice(running);
            let (leaving, entering) =
                (clamp(v as isize - rh as isize), clamp((v + rh + 1) as isize));
            let (a, b) = (leaving * d, entering * d);
            for k in 0..d {
                running[k] = running[k] + pixel[b + k] - pixel[a + k];
            }
        }
    }

    /// Sub-pixel disparity, checks and status from the search (module docs).
    fn sgm_finish(&self, search: &Search) -> DisparityMap {
        let (w, h) = (self.width, self.height);
        let p = &self.params;
        let mut disparity = vec![f32::NAN; w * h];
        let mut status = vec![PixelStatus::Cropped; w * h];
        let mut confidence = vec![0f32; w * h];
        let score = vec![f32::NAN; w * h];
        let uniqueness = 1.0 + p.sgm.uniqueness as f64;
        disparity
            .par_chunks_mut(w)
            .zip(status.par_chunks_mut(w))
            .zip(confidence.par_chunks_mut(w))
            .enumerate()
            .for_each(|(v, ((d_row, s_row), c_row))| {
                if v < self.row_lo || v >= self.row_hi {
                    return;
                }
                for u in 0..w {
                    let win = search.top[u * h + v];
                    if win.k < 0 {
                        continue;
                    }
                    let mut kf = win.k as f32;
                    if win.left != u32::MAX && win.right != u32::MAX {
                        let (l, b, r) = (win.left as f32, win.best as f32, win.right as f32);
                        let denom = l + r - 2.0 * b;
                        if denom > 0.0 {
                            kf += (0.5 * (l - r) / denom).clamp(-0.5, 0.5);
                        }
                    }
                    let distinct = if win.second == u32::MAX {
                        1.0
                    } else {
                        (1.0 - win.best as f64 / win.second.max(1) as f64).clamp(0.0, 1.0)
                    };
                    let lr_ok = {
                        let vb = v as i32 - win.k;
                        vb >= 0 && {
                            let kb = search.bottom_k[u * h + vb as usize];
                            kb >= 0 && (kb - win.k).unsigned_abs() as usize <= p.lr_tolerance_rows
                        }
                    };
                    let texture = self.top_sigma_dn[v * w + u];
                    s_row[u] = if texture < p.min_texture_dn {
                        PixelStatus::Textureless
                    } else if (win.second as f64) < uniqueness * win.best as f64 {
                        PixelStatus::Ambiguous
                    } else if !lr_ok {
                        PixelStatus::Occluded
                    } else {
                        PixelStatus::Valid
                    };
                    if s_row[u] == PixelStatus::Valid && p.refine_iterations > 0 {
                        kf = self.refine(u, v, kf, win.k as f32);
                    }
                    c_row[u] = if s_row[u] == PixelStatus::Textureless {
                        0.0
                    } else {
                        (20.0 * distinct).min(1.0) as f32
                    };
                    d_row[u] = -kf;
                }
            });
        if p.sgm.speckle_px > 0 {
            drop_speckles(
                w,
                h,
                &disparity,
                &mut status,
                p.sgm.speckle_px,
                p.sgm.speckle_range_rows,
            );
        }
        self.map(disparity, status, confidence, score)
    }
}

/// One step of a path: `out[k] = c[k] + min(prev[k], prev[k ± 1] + p1, min(prev) + p2) −
/// min(prev)`, rows padded with a sentinel at index 0 and `d + 1` (`prev`, `out`: `d + 2`
/// values; `c`: `d`).
#[inline]
fn path_step(prev: &[u16], c: &[u16], out: &mut [u16], d: usize, p1: u16, p2: u16) {
    let prev = &prev[..d + 2];
    let least = prev[1..=d].iter().copied().min().unwrap_or(0);
    let jump = least.saturating_add(p2);
    let out = &mut out[1..=d];
    let (lo, mid, hi) = (&prev[..d], &prev[1..=d], &prev[2..d + 2]);
    for ((((o, &c), &a), &m), &b) in out.iter_mut().zip(&c[..d]).zip(lo).zip(mid).zip(hi) {
        let best = m.min(a.saturating_add(p1)).min(b.saturating_add(p1)).min(jump);
        *o = c.saturating_add(best - least);
    }
}

/// The winner of a row's summed costs, its neighbours' sums, and the least sum more than one
/// disparity away.
fn winner(s: &[u16]) -> Winner {
    let Some((k, &best)) = s.iter().enumerate().min_by_key(|&(_, &x)| x) else {
        return NO_WINNER;
    };
    let at = |j: Option<usize>| j.and_then(|j| s.get(j)).map_or(u32::MAX, |&x| x as u32);
    let second = s
        .iter()
        .enumerate()
        .filter(|&(j, _)| j + 1 < k || j > k + 1)
        .map(|(_, &x)| x as u32)
        .min()
        .unwrap_or(u32::MAX);
    Winner {
        k: k as i32,
        best: best as u32,
        left: at(k.checked_sub(1)),
        right: at(Some(k + 1)),
        second,
    }
}

/// Marks valid pixels in connected regions (4-neighbours, azimuth wrapping; neighbours whose
/// disparities differ by at most `range` rows) of fewer than `min_px` pixels as speckle.
fn drop_speckles(
    w: usize,
    h: usize,
    disparity: &[f32],
    status: &mut [PixelStatus],
    min_px: usize,
    range: f32,
) {
    let mut label = vec![u32::MAX; w * h];
    let mut stack = Vec::new();
    let mut region = Vec::new();
    for start in 0..w * h {
        if status[start] != PixelStatus::Valid || label[start] != u32::MAX {
            continue;
        }
        label[start] = start as u32;
        stack.push(start);
        region.clear();
        while let Some(i) = stack.pop() {
            region.push(i);
            let (u, v) = (i % w, i / w);
            let neighbours = [
                Some(v * w + (u + 1) % w),
                Some(v * w + (u + w - 1) % w),
                (v > 0).then(|| i - w),
                (v + 1 < h).then(|| i + w),
            ];
            for j in neighbours.into_iter().flatten() {
                if label[j] == u32::MAX
                    && status[j] == PixelStatus::Valid
                    && (disparity[j] - disparity[i]).abs() <= range
                {
                    label[j] = start as u32;
                    stack.push(j);
                }
            }
        }
        if region.len() < min_px {
            for &i in &region {
                status[i] = PixelStatus::Speckle;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_step_follows_the_recurrence() {
        let (d, p1, p2) = (4, 3, 10);
        let prev = [9999, 5, 1, 8, 20, 9999];
        let c = [2, 2, 2, 2];
        let mut out = [0u16; 6];
        path_step(&prev, &c, &mut out, d, p1, p2);
        // min(prev) = 1: k0 min(5, 1+3) = 4 → 2+3; k1 1 → 2; k2 min(8, 4) → 2+3; k3 min(20, 11, 11) → 2+10.
        assert_eq!(&out[1..=4], &[5, 2, 5, 12]);
    }

    #[test]
    fn winner_keeps_the_neighbours_and_the_best_non_adjacent() {
        let w = winner(&[9, 7, 3, 4, 8, 5]);
        assert_eq!((w.k, w.best, w.left, w.right, w.second), (2, 3, 7, 4, 5));
    }

    #[test]
    fn small_islands_are_speckle() {
        let (w, h) = (8, 4);
        let mut disparity = vec![-2.0f32; w * h];
        disparity[9] = -9.0; // one pixel off the surface
        let mut status = vec![PixelStatus::Valid; w * h];
        drop_speckles(w, h, &disparity, &mut status, 3, 1.0);
        assert_eq!(status[9], PixelStatus::Speckle);
        assert_eq!(status.iter().filter(|&&s| s == PixelStatus::Valid).count(), w * h - 1);
    }
}
