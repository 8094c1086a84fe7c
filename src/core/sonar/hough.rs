//! Progressive probabilistic Hough transform (Kiryati et al., paper ref. [22]; the progressive form
//! of Matas et al.) turning an edge map into line segments. imageproc only has the standard
//! transform, which yields infinite lines; feature extraction needs segment endpoints.
//!
//! Edge pixels vote in random (seeded) order. When the bin a pixel voted for reaches the vote
//! threshold, the line is walked both ways from that pixel inside a narrow corridor, tolerating
//! gaps up to `max_gap_px`; the pixels found are fitted by total least squares (using their
//! sub-pixel positions), the walk is repeated along the fitted line, and the line is refitted on
//! the middle of its run. A run at least `min_length_px` long becomes a segment: its pixels leave
//! the map and their votes the accumulator. Shorter runs leave everything as it was.
//!
//! Pixel coordinates are `(row, col)` with integer values at pixel centres. What lives elsewhere:
//! edge detection and turning segments into features ([`super::features`]).

use serde::{Deserialize, Serialize};

/// A sub-pixel image position: `row` down, `col` right, integers at pixel centres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PixelPoint {
    pub row: f64,
    pub col: f64,
}

impl PixelPoint {
    pub fn new(row: f64, col: f64) -> Self {
        Self { row, col }
    }

    /// Euclidean distance in pixels.
    pub fn distance(&self, other: &PixelPoint) -> f64 {
        (self.row - other.row).hypot(self.col - other.col)
    }
}

/// Edge pixels of a `rows × cols` image, each with the sub-pixel position of the edge through it.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeMap {
    pub rows: usize,
    pub cols: usize,
    /// Row-major; `Some(position)` for an edge pixel, `None` elsewhere.
    pub points: Vec<Option<PixelPoint>>,
}

impl EdgeMap {
    /// An empty map.
    pub fn new(rows: usize, cols: usize) -> Self {
        Self { rows, cols, points: vec![None; rows * cols] }
    }

    /// A map whose edge pixels are the `true` entries of a row-major mask, at their pixel centres.
    ///
    /// # Panics
    /// When `mask.len() != rows * cols`.
    pub fn from_mask(rows: usize, cols: usize, mask: &[bool]) -> Self {
        assert_eq!(mask.len(), rows * cols, "mask size does not match {rows}×{cols}");
        let points = mask
            .iter()
            .enumerate()
            .map(|(i, &on)| on.then(|| PixelPoint::new((i / cols) as f64, (i % cols) as f64)))
            .collect();
        Self { rows, cols, points }
    }

    /// Marks pixel `(row, col)` as an edge whose sub-pixel position is `at`; ignored outside.
    pub fn set(&mut self, row: usize, col: usize, at: PixelPoint) {
        if row < self.rows && col < self.cols {
            self.points[row * self.cols + col] = Some(at);
        }
    }

    pub fn is_edge(&self, row: usize, col: usize) -> bool {
        row < self.rows && col < self.cols && self.points[row * self.cols + col].is_some()
    }

    /// Number of edge pixels.
    pub fn count(&self) -> usize {
        self.points.iter().filter(|p| p.is_some()).count()
    }
}

/// Tunables of [`probabilistic_hough`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HoughParams {
    /// Number of line-normal angle bins over [0, π) (180 = 1° bins).
    pub angle_bins: usize,
    /// Width of a distance (ρ) bin, pixels.
    pub rho_step_px: f64,
    /// Votes a (θ, ρ) bin needs before its line is walked.
    pub vote_threshold: u32,
    /// Shortest segment kept, pixels.
    pub min_length_px: f64,
    /// Longest run of missing pixels bridged while walking a line, pixels. Speckle breaks a
    /// straight outline for a few pixels now and then; at 2 px the two pieces ended 4 px apart,
    /// each end a feature of no vertex that the association could pair with a true corner.
    pub max_gap_px: usize,
    /// Half-width of the corridor around the line in which edge pixels count as on it, pixels.
    pub corridor_px: f64,
    /// The final line fit leaves out this much of each end (at most a quarter of the length),
    /// where a rounded corner or the start of a crossing line bends the edge, pixels.
    pub end_trim_px: f64,
    /// Seed of the random voting order (the result is deterministic for a given seed).
    pub seed: u64,
}

impl Default for HoughParams {
    fn default() -> Self {
        Self {
            angle_bins: 180,
            rho_step_px: 1.0,
            vote_threshold: 10,
            min_length_px: 6.0,
            max_gap_px: 4,
            corridor_px: 1.0,
            end_trim_px: 3.0,
            seed: 0x50_4e_41_52,
        }
    }
}

/// A line segment between two sub-pixel endpoints lying on the total-least-squares line of its
/// pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub start: PixelPoint,
    pub end: PixelPoint,
    /// Edge pixels that support the segment.
    pub pixels: usize,
}

impl Segment {
    pub fn length_px(&self) -> f64 {
        self.start.distance(&self.end)
    }

    /// Unit direction `(d_row, d_col)` from `start` to `end` (`(0, 0)` for a point).
    pub fn direction(&self) -> (f64, f64) {
        let (dr, dc) = (self.end.row - self.start.row, self.end.col - self.start.col);
        let n = dr.hypot(dc);
        if n > 0.0 { (dr / n, dc / n) } else { (0.0, 0.0) }
    }
}

/// Line segments of an edge map by the progressive probabilistic Hough transform.
///
/// Deterministic for a given `params.seed`. Segments are returned in the order they were found
/// (strong, long lines tend to come first). Out-of-range parameters are clamped: 1 to 1440 angle
/// bins, a ρ step of at least 0.25 px (else 1 px), a vote threshold of at least 2, a corridor of
/// at most 5 px.
///
/// ```
/// use avrecon::core::sonar::hough::{probabilistic_hough, EdgeMap, HoughParams, PixelPoint};
/// let mut edges = EdgeMap::new(20, 40);
/// for col in 5..35 {
///     edges.set(10, col, PixelPoint::new(10.0, col as f64));
/// }
/// let segments = probabilistic_hough(&edges, &HoughParams::default());
/// assert_eq!(segments.len(), 1);
/// assert!((segments[0].length_px() - 29.0).abs() < 1e-9);
/// ```
pub fn probabilistic_hough(edges: &EdgeMap, params: &HoughParams) -> Vec<Segment> {
    probabilistic_hough_with_support(edges, params).into_iter().map(|(s, _)| s).collect()
}

/// As [`probabilistic_hough`], with each segment's supporting edge positions (the pixels it
/// took, at their sub-pixel positions).
pub fn probabilistic_hough_with_support(
    edges: &EdgeMap,
    params: &HoughParams,
) -> Vec<(Segment, Vec<PixelPoint>)> {
    let (rows, cols) = (edges.rows, edges.cols);
    if rows == 0 || cols == 0 || edges.points.len() != rows * cols {
        return Vec::new();
    }
    let accumulator = Accumulator::new(rows, cols, params);
    let mut state = HoughState {
        edges,
        params,
        acc: accumulator,
        // 0 = consumed or not an edge, 1 = remaining, 2 = remaining and has voted.
        status: edges.points.iter().map(|p| u8::from(p.is_some())).collect(),
    };
    let mut order: Vec<usize> = (0..rows * cols).filter(|&i| state.status[i] != 0).collect();
    SplitMix64::new(params.seed).shuffle(&mut order);
    let threshold = params.vote_threshold.max(2);

    let mut segments = Vec::new();
    for &seed in &order {
        if state.status[seed] == 0 {
            continue;
        }
        let (votes, angle_bin) = state.acc.vote(seed % cols, seed / cols, 1);
        state.status[seed] = 2;
        if votes < threshold {
            continue;
        }
        if let Some(found) = state.extract_line(seed, angle_bin) {
            segments.push(found);
        }
    }
    segments
}

/// The (θ, ρ) vote counts. θ is the angle of the line normal in the `(x = col, y = row)` plane.
struct Accumulator {
    cos: Vec<f64>,
    sin: Vec<f64>,
    rho_step: f64,
    rho_offset: usize,
    rho_bins: usize,
    counts: Vec<u32>,
}

impl Accumulator {
    fn new(rows: usize, cols: usize, params: &HoughParams) -> Self {
        let n_theta = params.angle_bins.clamp(1, 1440);
        let rho_step = if params.rho_step_px.is_finite() && params.rho_step_px >= 0.25 {
            params.rho_step_px
        } else {
            1.0
        };
        let diagonal = ((rows * rows + cols * cols) as f64).sqrt();
        let rho_offset = (diagonal / rho_step).ceil() as usize + 1;
        let rho_bins = 2 * rho_offset + 1;
        let thetas = (0..n_theta).map(|k| k as f64 * std::f64::consts::PI / n_theta as f64);
        let (cos, sin) = thetas.map(|t| (t.cos(), t.sin())).unzip();
        Self { cos, sin, rho_step, rho_offset, rho_bins, counts: vec![0; n_theta * rho_bins] }
    }

    /// Adds (`sign = 1`) or removes (`sign = -1`) the votes of pixel `(x, y)`; returns the largest
    /// count among the bins touched and its angle bin.
    fn vote(&mut self, x: usize, y: usize, sign: i32) -> (u32, usize) {
        let (mut best, mut best_k) = (0, 0);
        for k in 0..self.cos.len() {
            let rho = x as f64 * self.cos[k] + y as f64 * self.sin[k];
            let bin = ((rho / self.rho_step).round() as isize + self.rho_offset as isize) as usize;
            let cell = &mut self.counts[k * self.rho_bins + bin.min(self.rho_bins - 1)];
            *cell = if sign > 0 { *cell + 1 } else { cell.saturating_sub(1) };
            if *cell > best {
                best = *cell;
                best_k = k;
            }
        }
        (best, best_k)
    }
}

struct HoughState<'a> {
    edges: &'a EdgeMap,
    params: &'a HoughParams,
    acc: Accumulator,
    status: Vec<u8>,
}

impl HoughState<'_> {
    /// Walks and refits the line of angle bin `angle_bin` through pixel `seed`; when it is long
    /// enough, removes its pixels and their votes and returns it.
    fn extract_line(
        &mut self,
        seed: usize,
        angle_bin: usize,
    ) -> Option<(Segment, Vec<PixelPoint>)> {
        let cols = self.edges.cols;
        let anchor = ((seed % cols) as f64, (seed / cols) as f64);
        // Direction along the line: perpendicular to the normal (cos θ, sin θ).
        let dir = (-self.acc.sin[angle_bin], self.acc.cos[angle_bin]);
        let first = self.walk(anchor, dir);
        // Refit on the pixels found and walk again along the better line.
        let primary = |hits: &[Hit]| {
            hits.iter().filter(|h| h.kind == HitKind::Primary).copied().collect::<Vec<_>>()
        };
        let (centre, fitted) = fit_line(self.positions(&primary(&first)))?;
        let second = self.walk(centre, fitted);
        let hits = if primary(&second).len() >= primary(&first).len() { second } else { first };
        let own = primary(&hits);
        let (centre, dir) = fit_line(self.positions(&own))?;
        let along =
            |c: (f64, f64), d: (f64, f64), p: (f64, f64)| (p.0 - c.0) * d.0 + (p.1 - c.1) * d.1;
        let ts: Vec<f64> = self.positions(&own).map(|p| along(centre, dir, p)).collect();
        let (t_min, t_max) = min_max(ts.iter().copied());
        // Refit on the middle of the run, leaving out its ends.
        let trim = self.params.end_trim_px.max(0.0).min((t_max - t_min) / 4.0);
        let middle: Vec<Hit> = own
            .iter()
            .zip(&ts)
            .filter(|(_, t)| **t >= t_min + trim && **t <= t_max - trim)
            .map(|(h, _)| *h)
            .collect();
        let (centre, dir) = fit_line(self.positions(&middle)).unwrap_or((centre, dir));
        // The extent: the line's own pixels, plus pixels just past its ends that an earlier line
        // took (the shared corner of two lines).
        let (s_min, s_max) = min_max(own.iter().map(|h| h.step));
        let reach = self.params.corridor_px.clamp(0.0, 5.0).ceil() + 1.0;
        let shared_end = |h: &&Hit| {
            h.kind == HitKind::Shared
                && ((h.step < s_min && h.step >= s_min - reach)
                    || (h.step > s_max && h.step <= s_max + reach))
        };
        let extent: Vec<Hit> = own.iter().chain(hits.iter().filter(shared_end)).copied().collect();
        let (t_min, t_max) = min_max(self.positions(&extent).map(|p| along(centre, dir, p)));
        let at = |t: f64| PixelPoint::new(centre.1 + t * dir.1, centre.0 + t * dir.0);
        let segment = Segment { start: at(t_min), end: at(t_max), pixels: own.len() };
        if segment.length_px() < self.params.min_length_px {
            return None;
        }
        // Remove the line's own pixels, and the other corridor pixels away from its ends (a
        // thick edge must not give a second, parallel segment, but the end of a crossing line
        // must stay for that line).
        for h in &hits {
            let interior = h.step >= s_min + reach && h.step <= s_max - reach;
            if h.kind == HitKind::Primary || (h.kind == HitKind::Corridor && interior) {
                if self.status[h.pixel] == 2 {
                    self.acc.vote(h.pixel % cols, h.pixel / cols, -1);
                }
                self.status[h.pixel] = 0;
            }
        }
        let support = self.positions(&own).map(|(x, y)| PixelPoint::new(y, x)).collect();
        Some((segment, support))
    }

    /// Sub-pixel positions `(x, y)` of the given hits.
    fn positions<'b>(&'b self, hits: &'b [Hit]) -> impl Iterator<Item = (f64, f64)> + 'b {
        let cols = self.edges.cols;
        hits.iter().map(move |h| match self.edges.points[h.pixel] {
            Some(p) => (p.col, p.row),
            None => ((h.pixel % cols) as f64, (h.pixel / cols) as f64),
        })
    }

    /// Edge pixels along the line through `origin` (x, y) with unit direction `dir`, walked both
    /// ways until a gap longer than `max_gap_px` or the image border. At each step the remaining
    /// pixel nearest the line (and any within half a pixel of it) is primary, the other remaining
    /// corridor pixels only keep the walk going, and so do pixels taken by earlier lines.
    fn walk(&self, origin: (f64, f64), dir: (f64, f64)) -> Vec<Hit> {
        let (rows, cols) = (self.edges.rows as isize, self.edges.cols as isize);
        let major = dir.0.abs().max(dir.1.abs());
        if major < 1e-12 {
            return Vec::new();
        }
        // One step moves one pixel along the major axis; the corridor is scanned along the minor
        // one.
        let step = (dir.0 / major, dir.1 / major);
        let x_major = dir.0.abs() >= dir.1.abs();
        let corridor = self.params.corridor_px.clamp(0.0, 5.0);
        let reach = corridor.ceil() as isize;
        let mut hits: Vec<Hit> = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for sense in [1.0, -1.0] {
            let mut gap = 0;
            for k in 0.. {
                if k == 0 && sense < 0.0 {
                    continue;
                }
                let t = sense * k as f64;
                let (x, y) = (origin.0 + t * step.0, origin.1 + t * step.1);
                let (xi, yi) = (x.round() as isize, y.round() as isize);
                if xi < 0 || yi < 0 || xi >= cols || yi >= rows {
                    break;
                }
                let mut here: Vec<(usize, f64, bool)> = Vec::new();
                for o in -reach..=reach {
                    let (px, py) = if x_major { (xi, yi + o) } else { (xi + o, yi) };
                    if px < 0 || py < 0 || px >= cols || py >= rows {
                        continue;
                    }
                    // Perpendicular distance of the pixel centre to the line.
                    let off =
                        ((px as f64 - origin.0) * dir.1 - (py as f64 - origin.1) * dir.0).abs();
                    let i = py as usize * self.edges.cols + px as usize;
                    if off <= corridor + 1e-9 && self.edges.points[i].is_some() {
                        here.push((i, off, self.status[i] != 0));
                    }
                }
                let nearest =
                    here.iter().filter(|h| h.2).map(|h| h.1).fold(f64::INFINITY, f64::min);
                for &(pixel, off, live) in &here {
                    if seen.insert(pixel) {
                        let kind = if !live {
                            HitKind::Shared
                        } else if off <= nearest + 1e-9 || off <= 0.5 {
                            HitKind::Primary
                        } else {
                            HitKind::Corridor
                        };
                        hits.push(Hit { pixel, step: t, kind });
                    }
                }
                if here.is_empty() {
                    gap += 1;
                    if gap > self.params.max_gap_px {
                        break;
                    }
                } else {
                    gap = 0;
                }
            }
        }
        hits
    }
}

/// An edge pixel met while walking a line.
#[derive(Debug, Clone, Copy)]
struct Hit {
    pixel: usize,
    /// Steps from the walk's origin (signed).
    step: f64,
    kind: HitKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum HitKind {
    /// Remaining, and nearest the line at its step: the line's own pixel.
    Primary,
    /// Remaining, inside the corridor but not nearest.
    Corridor,
    /// Taken by an earlier line.
    Shared,
}

fn min_max(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)))
}

/// Total-least-squares line `(centre, unit direction)` of points `(x, y)`; `None` for fewer than
/// two distinct points.
fn fit_line(points: impl Iterator<Item = (f64, f64)>) -> Option<((f64, f64), (f64, f64))> {
    let pts: Vec<(f64, f64)> = points.collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let (mx, my) = pts.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let (dx, dy) = (p.0 - mx, p.1 - my);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    if sxx + syy < 1e-18 {
        return None;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some(((mx, my), (angle.cos(), angle.sin())))
}

/// SplitMix64: a tiny seeded generator for the voting order (no `rand` dependency).
struct SplitMix64(u64);

impl SplitMix64 {
    fn new(seed: u64) -> Self {
        Self(seed)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Fisher–Yates shuffle.
    fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = (self.next_u64() % (i as u64 + 1)) as usize;
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Draws a 1-pixel line from `a` to `b` (row, col) by sampling densely and rounding.
    fn draw(edges: &mut EdgeMap, a: (f64, f64), b: (f64, f64)) {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()) * 4.0).ceil() as usize + 1;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (r, c) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            let (ri, ci) = (r.round(), c.round());
            if ri >= 0.0 && ci >= 0.0 {
                edges.set(ri as usize, ci as usize, PixelPoint::new(ri, ci));
            }
        }
    }

    fn polygon(rows: usize, cols: usize, vertices: &[(f64, f64)]) -> EdgeMap {
        let mut edges = EdgeMap::new(rows, cols);
        for k in 0..vertices.len() {
            draw(&mut edges, vertices[k], vertices[(k + 1) % vertices.len()]);
        }
        edges
    }

    /// Whether some segment joins `a` and `b` (either way round) with endpoints within `tol` px.
    fn has_segment(segments: &[Segment], a: (f64, f64), b: (f64, f64), tol: f64) -> bool {
        let (a, b) = (PixelPoint::new(a.0, a.1), PixelPoint::new(b.0, b.1));
        segments.iter().any(|s| {
            (s.start.distance(&a) <= tol && s.end.distance(&b) <= tol)
                || (s.start.distance(&b) <= tol && s.end.distance(&a) <= tol)
        })
    }

    #[test]
    fn rectangle_gives_its_four_sides() {
        let v = [(10.0, 12.0), (10.0, 52.0), (38.0, 52.0), (38.0, 12.0)];
        let edges = polygon(50, 64, &v);
        for seed in 0..5 {
            let params = HoughParams { seed, ..HoughParams::default() };
            let segments = probabilistic_hough(&edges, &params);
            assert_eq!(segments.len(), 4, "seed {seed}: {segments:?}");
            for k in 0..4 {
                assert!(
                    has_segment(&segments, v[k], v[(k + 1) % 4], 1.5),
                    "seed {seed} side {k}: {segments:?}"
                );
            }
        }
    }

    #[test]
    fn triangle_gives_its_three_sides() {
        let v = [(8.0, 10.0), (45.0, 20.0), (20.0, 58.0)];
        let edges = polygon(56, 64, &v);
        for seed in 0..5 {
            let params = HoughParams { seed, ..HoughParams::default() };
            let segments = probabilistic_hough(&edges, &params);
            assert_eq!(segments.len(), 3, "seed {seed}: {segments:?}");
            for k in 0..3 {
                assert!(
                    has_segment(&segments, v[k], v[(k + 1) % 3], 2.0),
                    "seed {seed} side {k}: {segments:?}"
                );
            }
        }
    }

    #[test]
    fn gaps_up_to_the_limit_are_bridged_and_longer_ones_split() {
        let mut edges = EdgeMap::new(20, 60);
        for col in (2..25).chain(27..40).chain(45..58) {
            edges.set(9, col, PixelPoint::new(9.0, col as f64));
        }
        let segments = probabilistic_hough(&edges, &HoughParams::default());
        assert_eq!(segments.len(), 2, "{segments:?}");
        assert!(has_segment(&segments, (9.0, 2.0), (9.0, 39.0), 1e-9));
        assert!(has_segment(&segments, (9.0, 45.0), (9.0, 57.0), 1e-9));
    }

    #[test]
    fn sparse_noise_gives_no_segment() {
        let mut edges = EdgeMap::new(60, 60);
        let mut rng = SplitMix64::new(7);
        for _ in 0..40 {
            let (r, c) = ((rng.next_u64() % 60) as usize, (rng.next_u64() % 60) as usize);
            edges.set(r, c, PixelPoint::new(r as f64, c as f64));
        }
        assert!(probabilistic_hough(&edges, &HoughParams::default()).is_empty());
    }

    #[test]
    fn subpixel_positions_move_the_fitted_line() {
        let mut edges = EdgeMap::new(20, 40);
        for col in 5..35 {
            edges.set(10, col, PixelPoint::new(10.3, col as f64));
        }
        let segments = probabilistic_hough(&edges, &HoughParams::default());
        assert_eq!(segments.len(), 1);
        assert!((segments[0].start.row - 10.3).abs() < 1e-9 && (segments[0].end.row - 10.3) < 1e-9);
    }

    /// Slow reference: every remaining pixel votes into a fresh accumulator, the strongest bin's
    /// line takes all remaining pixels in its corridor, the longest gap-free run of them becomes a
    /// segment; repeat until no bin reaches the threshold.
    fn exhaustive_hough(edges: &EdgeMap, params: &HoughParams) -> Vec<Segment> {
        let (rows, cols) = (edges.rows, edges.cols);
        let mut remaining: Vec<bool> = edges.points.iter().map(Option::is_some).collect();
        let n = params.angle_bins;
        let mut out = Vec::new();
        loop {
            let mut best = (0u32, 0usize, 0isize);
            let mut counts = std::collections::HashMap::new();
            for i in (0..rows * cols).filter(|&i| remaining[i]) {
                for k in 0..n {
                    let th = k as f64 * std::f64::consts::PI / n as f64;
                    let rho = ((i % cols) as f64 * th.cos() + (i / cols) as f64 * th.sin()).round();
                    let c = counts.entry((k, rho as isize)).or_insert(0u32);
                    *c += 1;
                    if *c > best.0 || (*c == best.0 && (k, rho as isize) < (best.1, best.2)) {
                        best = (*c, k, rho as isize);
                    }
                }
            }
            if best.0 < params.vote_threshold {
                return out;
            }
            // The bin's line, refitted once on the pixels near it; then every remaining pixel
            // within a pixel of the refitted line.
            let th = best.1 as f64 * std::f64::consts::PI / n as f64;
            let xy = |i: usize| ((i % cols) as f64, (i / cols) as f64);
            let near_bin = (0..rows * cols).filter(|&i| remaining[i]).filter(|&i| {
                let (x, y) = xy(i);
                (x * th.cos() + y * th.sin() - best.2 as f64).abs() <= 1.5
            });
            let Some((c0, d0)) = fit_line(near_bin.map(xy)) else { return out };
            let (nx, ny) = (-d0.1, d0.0);
            let mut on: Vec<(f64, usize)> = (0..rows * cols)
                .filter(|&i| remaining[i])
                .filter(|&i| {
                    let (x, y) = xy(i);
                    ((x - c0.0) * nx + (y - c0.1) * ny).abs() <= 1.0
                })
                .map(|i| ((xy(i).0 - c0.0) * d0.0 + (xy(i).1 - c0.1) * d0.1, i))
                .collect();
            on.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut runs: Vec<Vec<usize>> = vec![vec![]];
            for w in 0..on.len() {
                if w > 0 && on[w].0 - on[w - 1].0 > params.max_gap_px as f64 + 1.0 {
                    runs.push(vec![]);
                }
                if let Some(run) = runs.last_mut() {
                    run.push(on[w].1);
                }
            }
            let run = runs.into_iter().max_by_key(Vec::len).unwrap_or_default();
            if run.is_empty() {
                return out;
            }
            for &i in &run {
                remaining[i] = false;
            }
            let pts = run.iter().map(|&i| ((i % cols) as f64, (i / cols) as f64));
            let Some((c, d)) = fit_line(pts.clone()) else { continue };
            let ts: Vec<f64> = pts.map(|p| (p.0 - c.0) * d.0 + (p.1 - c.1) * d.1).collect();
            let t0 = ts.iter().copied().fold(f64::INFINITY, f64::min);
            let t1 = ts.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let at = |t: f64| PixelPoint::new(c.1 + t * d.1, c.0 + t * d.0);
            let s = Segment { start: at(t0), end: at(t1), pixels: run.len() };
            if s.length_px() >= params.min_length_px {
                out.push(s);
            }
        }
    }

    #[test]
    fn agrees_with_the_exhaustive_reference_on_random_segments() {
        let mut rng = SplitMix64::new(42);
        let mut uniform =
            move |lo: f64, hi: f64| lo + (hi - lo) * (rng.next_u64() as f64 / 2f64.powi(64));
        for case in 0..6 {
            // Three segments that do not touch: one per horizontal band of the image.
            let mut edges = EdgeMap::new(48, 48);
            let mut truth = Vec::new();
            for band in 0..3 {
                let r0 = 3.0 + 15.0 * band as f64;
                let a = (uniform(r0, r0 + 10.0), uniform(2.0, 12.0));
                let b = (uniform(r0, r0 + 10.0), uniform(32.0, 45.0));
                draw(&mut edges, a, b);
                truth.push((a, b));
            }
            let reference = exhaustive_hough(&edges, &HoughParams::default());
            assert_eq!(reference.len(), 3, "case {case}: reference {reference:?}");
            for seed in 0..4 {
                let params = HoughParams { seed, ..HoughParams::default() };
                let fast = probabilistic_hough(&edges, &params);
                assert_eq!(fast.len(), reference.len(), "case {case} seed {seed}: {fast:?}");
                for r in &reference {
                    let near = |s: &Segment| {
                        (s.start.distance(&r.start) < 1.0 && s.end.distance(&r.end) < 1.0)
                            || (s.start.distance(&r.end) < 1.0 && s.end.distance(&r.start) < 1.0)
                    };
                    assert!(
                        fast.iter().any(near),
                        "case {case} seed {seed}: {r:?} not in {fast:?}"
                    );
                }
                for (a, b) in &truth {
                    assert!(has_segment(&fast, *a, *b, 1.5), "case {case}: truth {a:?}-{b:?}");
                }
            }
        }
    }
}
