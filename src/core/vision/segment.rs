//! Graph-based segmentation (Felzenszwalb & Huttenlocher's minimum-spanning-forest method) of an
//! equirectangular image on colour and surface normals, as the planes stage needs it (layout
//! paper §3.3, audio-visual paper §3.5): pixels are nodes, their 8 neighbours (wrapping in
//! azimuth) the edges, and an edge's dissimilarity adds the colour difference, the angle between
//! the two surface normals and the distance of each point from the other's tangent plane
//! (relative to its range), so that a box face in front of a parallel wall still separates.
//!
//! Also here: 3D points from a range map and normals from neighbouring points, which the planes
//! stage reuses. Not here: the plane fits ([`super::planes`]).

use image::{Rgb, RgbImage};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::align::Axis;
use super::equirect::{Equirect, Rays};

/// Tunables of [`segment`]. Dissimilarities are unitless: colour in [0, 1] per channel,
/// angles in radians, off-plane distances as a fraction of the range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentParams {
    /// Felzenszwalb's k: a component of `n` pixels absorbs an edge up to `k / n` above its
    /// internal difference. Larger k gives larger segments (dissimilarity units).
    pub k: f64,
    /// Components smaller than this are merged into a neighbour at the end, pixels.
    pub min_size_px: usize,
    /// Gaussian smoothing of the colour before differencing, pixels (0 = none).
    pub colour_sigma_px: f64,
    /// Weight of the Euclidean RGB distance (RGB in [0, 1]).
    pub colour_weight: f64,
    /// Weight of the angle between the two normals, per radian.
    pub normal_weight: f64,
    /// Weight of the off-plane distance, per unit of `distance / range`.
    pub depth_weight: f64,
    /// Dissimilarity added between a pixel with a normal and one without.
    pub missing_penalty: f64,
    /// Neighbouring points farther apart than this fraction of the range are not used for a
    /// normal (a depth jump, not a surface).
    pub normal_max_step: f64,
    /// Shortest span of the tangents a normal is computed from, pixels (longer averages out
    /// more depth noise; see [`normals_from_points`]).
    pub normal_step_px: usize,
    /// Shortest length of those tangents on the surface, metres (near surfaces are sampled
    /// densely, so a fixed pixel span leaves their normals noisier; 0 = off, since a longer
    /// span also merges small faces).
    pub normal_chord_m: f64,
    /// Radius of the window over which normals are then averaged (neighbours whose point lies
    /// within `normal_max_step` × range only), pixels; 0 = none. Averaging suppresses depth
    /// noise at the cost of a band this wide along creases.
    pub normal_smooth_px: usize,
    /// Edges are ordered by a counting sort into this many weight bins below the 99th
    /// percentile weight (0 = an exact sort).
    pub sort_buckets: usize,
}

impl Default for SegmentParams {
    fn default() -> Self {
        Self {
            k: 1.5,
            min_size_px: 150,
            colour_sigma_px: 0.8,
            colour_weight: 1.0,
            normal_weight: 1.0,
            depth_weight: 10.0,
            missing_penalty: 0.5,
            normal_max_step: 0.1,
            normal_step_px: 3,
            normal_chord_m: 0.0,
            normal_smooth_px: 0,
            sort_buckets: 1 << 16,
        }
    }
}

/// Why a segmentation could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentError {
    #[error("image is {width}×{height}; segmentation needs at least 4×2 pixels")]
    ImageSize { width: usize, height: usize },
    #[error("range map holds {len} values, expected {expected}")]
    RangeSize { len: usize, expected: usize },
}

/// A label per pixel.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Segmentation {
    pub width: usize,
    pub height: usize,
    /// Row-major, labels `0..count` in raster order of first appearance.
    pub labels: Vec<u32>,
    /// Pixels per label.
    pub sizes: Vec<usize>,
    /// Per pixel, the axis of the image's frame its surface normal is nearest (`None` without a
    /// normal; empty when not known). The planes stage bounds a plane by the points that face
    /// along it.
    pub normal_axes: Vec<Option<Axis>>,
}

impl Segmentation {
    /// Number of segments.
    pub fn count(&self) -> usize {
        self.sizes.len()
    }
}

/// 3D points (in the image's frame, metres) of a range map: `range · ray(u, v)`; `None` where the
/// range is not finite and positive.
///
/// ```
/// use avrecon::core::vision::{equirect::Equirect, segment::points_from_range};
/// let image = Equirect::new(8, 4);
/// let mut range = vec![2.0f32; 32];
/// range[0] = f32::NAN;
/// let points = points_from_range(image, &range);
/// assert!(points[0].is_none());
/// assert!((points[1].expect("valid").norm() - 2.0).abs() < 1e-6);
/// ```
pub fn points_from_range(image: Equirect, range_m: &[f32]) -> Vec<Option<Vector3<f64>>> {
    let rays = Rays::new(image);
    (0..image.width * image.height)
        .into_par_iter()
        .map(|i| {
            let r = f64::from(*range_m.get(i)?);
            (r.is_finite() && r > 0.0).then(|| rays.ray(i % image.width, i / image.width) * r)
        })
        .collect()
}

/// Unit surface normals from neighbouring points, facing the camera (`n · p < 0`). Each of the
/// two tangents (along u, wrapping, and along v) spans at least `step_px` rows and at least
/// `chord_m` at the point's range (along u near the poles proportionally more columns, since
/// rows shrink there), forward or backward:
/// the side kept is the straighter one (its middle points nearest the chord, relative to the
/// chord's length), so a crease or depth jump within the span does not bend the normal; a chord
/// longer than `max_step` × range is not used. Longer steps average out more depth noise.
pub fn normals_from_points(
    image: Equirect,
    points: &[Option<Vector3<f64>>],
    step_px: usize,
    chord_m: f64,
    max_step: f64,
) -> Vec<Option<Vector3<f64>>> {
    let (w, h) = (image.width as i64, image.height as i64);
    let s = step_px.clamp(1, (image.width / 4).max(1)) as i64;
    let sin_polar: Vec<f64> = (0..image.height).map(|v| image.polar(v as f64).sin()).collect();
    let at = |u: i64, v: i64| -> Option<Vector3<f64>> {
        if v < 0 || v >= h {
            return None;
        }
        points.get((v * w + u.rem_euclid(w)) as usize).copied().flatten()
    };
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (u, v) = (i % w, i / w);
            let p = at(u, v)?;
            let limit = max_step * p.norm();
            // The chord from p to the point `s` steps along (du, dv), with its bend: the largest
            // distance of the points in between from the chord, over its length.
            // At least `chord_m` long on a surface facing the camera. Rows shrink toward the
            // poles: within 30° of them the u step grows as 1 / sin θ so the span stays about
            // half of what it is at the horizon.
            let pixel_m = p.norm() * std::f64::consts::PI / h as f64;
            let sv = ((chord_m / pixel_m).ceil() as i64).clamp(s, (h / 8).max(s));
            let sin = sin_polar[v as usize].max(1e-3);
            let su = if sin < 0.5 { (0.5 * sv as f64 / sin).ceil() as i64 } else { sv }
                .clamp(sv, (w / 8).max(sv));
            let chord = |du: i64, dv: i64| -> Option<(Vector3<f64>, f64)> {
                let n = if du != 0 { su } else { sv };
                let q = at(u + n * du, v + n * dv)?;
                let t = q - p;
                let length = t.norm();
                if length.is_nan() || length <= 0.0 || length > limit {
                    return None;
                }
                let dir = t / length;
                let mut bend: f64 = 0.0;
                // Up to four points in between.
                for j in 1..n.min(5) {
                    let k = j * n / n.min(5);
                    let m = at(u + k * du, v + k * dv)? - p;
                    bend = bend.max((m - dir * m.dot(&dir)).norm() / length);
                }
                Some((t, bend))
            };
            let straighter =
                |a: Option<(Vector3<f64>, f64)>, b: Option<(Vector3<f64>, f64)>| match (a, b) {
                    (Some(x), Some(y)) => Some(if x.1 <= y.1 { x.0 } else { y.0 }),
                    (x, y) => x.or(y).map(|c| c.0),
                };
            let tu = straighter(chord(1, 0), chord(-1, 0))?;
            let tv = straighter(chord(0, 1), chord(0, -1))?;
            let n = tu.cross(&tv);
            let norm = n.norm();
            if norm.is_nan() || norm <= 0.0 {
                return None;
            }
            let n = n / norm;
            Some(if n.dot(&p) > 0.0 { -n } else { n })
        })
        .collect()
}

/// Averages each normal with those of the pixels within `radius_px` (wrapping in azimuth) whose
/// points lie within `max_step` × range of its own, so a depth jump does not mix surfaces.
pub fn smooth_normals(
    image: Equirect,
    points: &[Option<Vector3<f64>>],
    normals: &[Option<Vector3<f64>>],
    radius_px: usize,
    max_step: f64,
) -> Vec<Option<Vector3<f64>>> {
    if radius_px == 0 {
        return normals.to_vec();
    }
    let (w, h) = (image.width as i64, image.height as i64);
    let r = radius_px as i64;
    (0..(w * h) as usize)
        .into_par_iter()
        .map(|i| {
            let p = points.get(i).copied().flatten()?;
            normals.get(i).copied().flatten()?;
            let limit = max_step * p.norm();
            let (u, v) = (i as i64 % w, i as i64 / w);
            let mut sum = Vector3::zeros();
            for dv in -r..=r {
                let vv = v + dv;
                if vv < 0 || vv >= h {
                    continue;
                }
                for du in -r..=r {
                    let j = (vv * w + (u + du).rem_euclid(w)) as usize;
                    if let (Some(q), Some(n)) = (points[j], normals[j])
                        && (q - p).norm() <= limit
                    {
                        sum += n;
                    }
                }
            }
            let norm = sum.norm();
            (norm > 0.0).then(|| sum / norm)
        })
        .collect()
}

/// Separable Gaussian blur of an interleaved image, wrapping in u and clamping in v.
fn blur(image: Equirect, pixels: &[f32], channels: usize, sigma: f64) -> Vec<f32> {
    if sigma.is_nan() || sigma <= 0.0 {
        return pixels.to_vec();
    }
    let radius = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f32> = (-radius..=radius)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let total: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
    let (w, h) = (image.width as i64, image.height as i64);
    // The pixels each tap reads, per column (wrapping) and per row (clamped).
    let taps = |n: i64, at: &dyn Fn(i64) -> i64| -> Vec<usize> {
        (0..n)
            .flat_map(|x| (-radius..=radius).map(move |o| (x, o)))
            .map(|(x, o)| at(x + o) as usize)
            .collect()
    };
    let columns = taps(w, &|u| u.rem_euclid(w));
    let rows = taps(h, &|v| v.clamp(0, h - 1));
    let span = kernel.len();
    let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0.0f32; src.len()];
        out.par_chunks_mut(image.width * channels).enumerate().for_each(|(v, row)| {
            for u in 0..image.width {
                for c in 0..channels {
                    let mut sum = 0.0;
                    for (j, k) in kernel.iter().enumerate() {
                        let (uu, vv) = if horizontal {
                            (columns[u * span + j], v)
                        } else {
                            (u, rows[v * span + j])
                        };
                        sum += k * src[(vv * image.width + uu) * channels + c];
                    }
                    row[u * channels + c] = sum;
                }
            }
        });
        out
    };
    pass(&pass(pixels, true), false)
}

/// Segments an equirectangular image given as interleaved RGB `f32` in [0, 1] and its range map
/// (metres from the camera, NaN where unknown, same size), by Felzenszwalb's method on the
/// dissimilarity of the module docs.
///
/// ```
/// use avrecon::core::vision::{equirect::Equirect, segment::{segment, SegmentParams}};
/// // Upper half red, lower half blue, no range known: two segments.
/// let image = Equirect::new(32, 16);
/// let rgb: Vec<f32> = (0..32 * 16)
///     .flat_map(|i| if i < 32 * 8 { [1.0, 0.0, 0.0] } else { [0.0, 0.0, 1.0] })
///     .collect();
/// let range = vec![f32::NAN; 32 * 16];
/// let params =
///     SegmentParams { k: 0.3, min_size_px: 10, colour_sigma_px: 0.0, ..SegmentParams::default() };
/// let s = segment(image, &rgb, &range, &params).expect("sizes match");
/// assert_eq!(s.count(), 2);
/// ```
///
/// # Errors
/// [`SegmentError::ImageSize`] for a tiny image or an RGB buffer of the wrong size,
/// [`SegmentError::RangeSize`] for a range map of the wrong size.
pub fn segment(
    image: Equirect,
    rgb: &[f32],
    range_m: &[f32],
    params: &SegmentParams,
) -> Result<Segmentation, SegmentError> {
    let (w, h) = (image.width, image.height);
    if w < 4 || h < 2 || rgb.len() != w * h * 3 {
        return Err(SegmentError::ImageSize { width: w, height: h });
    }
    if range_m.len() != w * h {
        return Err(SegmentError::RangeSize { len: range_m.len(), expected: w * h });
    }
    let colour = blur(image, rgb, 3, params.colour_sigma_px);
    let points = points_from_range(image, range_m);
    let normals = smooth_normals(
        image,
        &points,
        &normals_from_points(
            image,
            &points,
            params.normal_step_px,
            params.normal_chord_m,
            params.normal_max_step,
        ),
        params.normal_smooth_px,
        params.normal_max_step,
    );

    let weight = |a: usize, b: usize| -> f32 {
        let (ca, cb) = (&colour[a * 3..a * 3 + 3], &colour[b * 3..b * 3 + 3]);
        let dc = ((ca[0] - cb[0]).powi(2) + (ca[1] - cb[1]).powi(2) + (ca[2] - cb[2]).powi(2))
            .sqrt() as f64;
        let mut total = params.colour_weight * dc;
        match (normals[a], normals[b], points[a], points[b]) {
            (Some(na), Some(nb), Some(pa), Some(pb)) => {
                let angle = na.dot(&nb).clamp(-1.0, 1.0).acos();
                let step = pb - pa;
                let off = (na.dot(&step).abs() / pa.norm()).max(nb.dot(&step).abs() / pb.norm());
                total += params.normal_weight * angle + params.depth_weight * off;
            }
            (None, None, _, _) => {}
            _ => total += params.missing_penalty,
        }
        total as f32
    };
    // 8-connectivity: right, down, down-right, down-left (wrapping in u).
    let edges: Vec<(f32, u32, u32)> = (0..h)
        .into_par_iter()
        .flat_map_iter(|v| {
            let mut row = Vec::with_capacity(4 * w);
            for u in 0..w {
                let a = v * w + u;
                let right = v * w + (u + 1) % w;
                row.push((weight(a, right), a as u32, right as u32));
                if v + 1 < h {
                    for b in
                        [(v + 1) * w + u, (v + 1) * w + (u + 1) % w, (v + 1) * w + (u + w - 1) % w]
                    {
                        row.push((weight(a, b), a as u32, b as u32));
                    }
                }
            }
            row
        })
        .collect();
    // The weights are all there is to know now: free the points, normals and colours (half
    // the stage's memory) before the sort doubles the edges'.
    let normal_axes: Vec<Option<Axis>> = normals
        .par_iter()
        .map(|n| {
            let n = n.as_ref()?;
            (0..3).max_by(|&i, &j| n[i].abs().total_cmp(&n[j].abs())).and_then(Axis::from_index)
        })
        .collect();
    drop((colour, points, normals));
    let edges = bucket_sort(edges, params.sort_buckets);

    let n = w * h;
    let mut forest = Forest::new(n);
    let k = params.k.max(0.0);
    // The edges not merged here, in order: the only ones the small-segment pass can merge (an
    // edge within one segment stays within one).
    let mut unmerged = Vec::new();
    for (e, &(wt, a, b)) in edges.iter().enumerate() {
        let (ra, rb) = (forest.root(a), forest.root(b));
        if ra == rb {
            continue;
        }
        let threshold = forest.threshold(ra, k).min(forest.threshold(rb, k));
        if f64::from(wt) <= threshold {
            // Edges arrive in increasing order, so this edge is the largest of the new MST.
            forest.merge(ra, rb, wt);
        } else {
            unmerged.push(e);
        }
    }
    let min_size = params.min_size_px;
    for e in unmerged {
        let (_, a, b) = edges[e];
        let (ra, rb) = (forest.root(a), forest.root(b));
        if ra != rb && (forest.size(ra) < min_size || forest.size(rb) < min_size) {
            forest.merge(ra, rb, 0.0);
        }
    }
    let mut label_of_root = vec![u32::MAX; n];
    let mut labels = vec![0u32; n];
    let mut sizes = Vec::new();
    for (i, label) in labels.iter_mut().enumerate() {
        let root = forest.root(i as u32) as usize;
        if label_of_root[root] == u32::MAX {
            label_of_root[root] = sizes.len() as u32;
            sizes.push(0);
        }
        *label = label_of_root[root];
        sizes[*label as usize] += 1;
    }
    Ok(Segmentation { width: w, height: h, labels, sizes, normal_axes })
}

/// The segments being grown: a disjoint-set forest over the pixels (union by size, path
/// halving) whose roots hold their segment's size and internal difference (the largest weight
/// of its minimum spanning tree), side by side so that looking at a segment touches one place.
struct Forest {
    nodes: Vec<Node>,
}

#[derive(Clone, Copy)]
struct Node {
    parent: u32,
    size: u32,
    internal: f32,
}

impl Forest {
    fn new(n: usize) -> Self {
        Self { nodes: (0..n as u32).map(|i| Node { parent: i, size: 1, internal: 0.0 }).collect() }
    }

    fn root(&mut self, mut i: u32) -> u32 {
        loop {
            let parent = self.nodes[i as usize].parent;
            if parent == i {
                return i;
            }
            let grandparent = self.nodes[parent as usize].parent;
            self.nodes[i as usize].parent = grandparent;
            i = grandparent;
        }
    }

    /// Pixels in the segment of root `r`.
    fn size(&self, r: u32) -> usize {
        self.nodes[r as usize].size as usize
    }

    /// Felzenszwalb's `Int(C) + k / |C|` of the segment of root `r`.
    fn threshold(&self, r: u32, k: f64) -> f64 {
        let node = self.nodes[r as usize];
        f64::from(node.internal) + k / f64::from(node.size)
    }

    /// Join the segments of the distinct roots `a` and `b`; `internal` is the new segment's.
    fn merge(&mut self, a: u32, b: u32, internal: f32) {
        let (na, nb) = (self.nodes[a as usize], self.nodes[b as usize]);
        let (root, child) = if na.size >= nb.size { (a, b) } else { (b, a) };
        self.nodes[child as usize].parent = root;
        self.nodes[root as usize] = Node { parent: root, size: na.size + nb.size, internal };
    }
}

/// Orders edges by weight: a counting sort into `buckets` equal-width bins over [0, the 99th
/// percentile weight] (ties within a bin keep their order), then an exact sort of the few edges
/// above it. Felzenszwalb's method only needs the order, and this is linear in the number of
/// edges. `buckets == 0` sorts everything exactly.
fn bucket_sort(mut edges: Vec<(f32, u32, u32)>, buckets: usize) -> Vec<(f32, u32, u32)> {
    if buckets == 0 || edges.len() < 2 {
        edges.par_sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        return edges;
    }
    let mut weights: Vec<f32> = edges.iter().map(|e| e.0).collect();
    let at = (weights.len() - 1) * 99 / 100;
    let (_, &mut top, _) = weights.select_nth_unstable_by(at, f32::total_cmp);
    drop(weights);
    if !(top.is_finite() && top > 0.0) {
        edges.par_sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        return edges;
    }
    let scale = buckets as f32 / top;
    let bin = |w: f32| ((w.max(0.0) * scale) as usize).min(buckets - 1);
    // Below the percentile (a NaN weight is not: it goes last with the exact sort).
    let low = |w: f32| w < top;
    let mut start = vec![0usize; buckets + 1];
    for e in edges.iter().filter(|e| low(e.0)) {
        start[bin(e.0) + 1] += 1;
    }
    for k in 0..buckets {
        start[k + 1] += start[k];
    }
    // Each thread fills the bins of one run of about equal edge count, in its own slice of the
    // output, scanning every edge in order (so a bin keeps the edges' order).
    let parts = rayon::current_num_threads().max(1);
    let total = start[buckets];
    let mut cuts = vec![0usize];
    for p in 1..parts {
        let bin_at = start.partition_point(|&s| s < total * p / parts).min(buckets);
        cuts.push(bin_at.max(cuts[p - 1]));
    }
    cuts.push(buckets);
    let mut out = vec![(0.0f32, 0u32, 0u32); total];
    let mut runs = Vec::with_capacity(parts);
    let mut rest = &mut out[..];
    for run in cuts.windows(2) {
        let (head, tail) = rest.split_at_mut(start[run[1]] - start[run[0]]);
        runs.push((run[0]..run[1], head));
        rest = tail;
    }
    runs.into_par_iter().for_each(|(bins, slice)| {
        let mut next: Vec<usize> =
            start[bins.clone()].iter().map(|&s| s - start[bins.start]).collect();
        for e in edges.iter().filter(|e| low(e.0)) {
            let b = bin(e.0);
            if bins.contains(&b) {
                slice[next[b - bins.start]] = *e;
                next[b - bins.start] += 1;
            }
        }
    });
    let mut high: Vec<_> = edges.into_iter().filter(|e| !low(e.0)).collect();
    high.par_sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    out.extend(high);
    out
}

/// The segmentation artifact: a pseudo-random colour per label.
pub fn segmentation_image(segmentation: &Segmentation) -> RgbImage {
    let colour = |label: u32| {
        let mut x = u64::from(label).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x5bd1_e995;
        x ^= x >> 29;
        x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
        let bytes = x.to_le_bytes();
        Rgb([bytes[1] / 2 + 100, bytes[3] / 2 + 80, bytes[5] / 2 + 60])
    };
    RgbImage::from_fn(segmentation.width as u32, segmentation.height as u32, |u, v| {
        let i = v as usize * segmentation.width + u as usize;
        colour(segmentation.labels[i])
    })
}

/// A box room with a box in it, rendered analytically (range, colour and the true surface of
/// every pixel), for the segmentation, plane and cuboid tests.
#[cfg(test)]
pub(crate) mod test_scene {
    use super::*;

    /// Room `[-2.0, 2.4] × [-1.6, 3.0] × [-1.4, 1.3]` m, camera at the origin (room frame).
    pub const ROOM_MIN: [f64; 3] = [-2.0, -1.6, -1.4];
    pub const ROOM_MAX: [f64; 3] = [2.4, 3.0, 1.3];
    /// A box standing on the floor.
    pub const BOX_MIN: [f64; 3] = [0.5, 1.2, -1.4];
    pub const BOX_MAX: [f64; 3] = [1.3, 1.9, -0.7];

    pub struct Scene {
        pub image: Equirect,
        pub rgb: Vec<f32>,
        pub range_m: Vec<f32>,
        /// 0–5 room faces (−x, +x, −y, +y, −z, +z), 6–11 the box's faces in the same order.
        pub surface: Vec<u8>,
    }

    /// Distance along unit `d` from the origin to the first surface, and its id.
    pub fn cast(d: &Vector3<f64>) -> (f64, u8) {
        let (mut t_room, mut room_face) = (f64::INFINITY, 0u8);
        for i in 0..3 {
            if d[i].abs() > 1e-12 {
                let (bound, face) =
                    if d[i] > 0.0 { (ROOM_MAX[i], 2 * i + 1) } else { (ROOM_MIN[i], 2 * i) };
                let t = bound / d[i];
                if t < t_room {
                    t_room = t;
                    room_face = face as u8;
                }
            }
        }
        // Slab test for the box, seen from outside.
        let (mut near, mut far, mut near_face) = (f64::NEG_INFINITY, f64::INFINITY, 0u8);
        for i in 0..3 {
            if d[i].abs() < 1e-12 {
                if BOX_MIN[i] > 0.0 || BOX_MAX[i] < 0.0 {
                    near = f64::INFINITY;
                }
                continue;
            }
            let (t1, t2) = (BOX_MIN[i] / d[i], BOX_MAX[i] / d[i]);
            let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
            if lo > near {
                near = lo;
                // Entering through the min face when moving in +d.
                near_face = if d[i] > 0.0 { 2 * i as u8 } else { 2 * i as u8 + 1 };
            }
            far = far.min(hi);
        }
        if near <= far && near > 0.0 && near < t_room {
            (near, 6 + near_face)
        } else {
            (t_room, room_face)
        }
    }

    /// Renders the scene: walls light grey, the box orange, both with a faint texture; range
    /// with deterministic uniform noise of amplitude `noise_m`.
    pub fn render(width: usize, noise_m: f64) -> Scene {
        let image = Equirect::new(width, width / 2);
        let n = image.width * image.height;
        let (mut rgb, mut range_m, mut surface) =
            (Vec::with_capacity(3 * n), Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let d = image.ray((i % width) as f64, (i / width) as f64);
            let (t, id) = cast(&d);
            let p = d * t;
            // Deterministic pseudo-random values in [-1, 1].
            let hash = |salt: u64| {
                let x = (i as u64 ^ salt).wrapping_mul(0x9e37_79b9_7f4a_7c15);
                let x = (x ^ (x >> 31)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
                2.0 * ((x >> 11) as f64 / (1u64 << 53) as f64) - 1.0
            };
            // Fine texture: a faint stripe along the surface and pixel noise.
            let stripe = 0.02 * (p.x * 9.0 + p.y * 7.0 + p.z * 5.0).sin();
            let shade = stripe + 0.02 * hash(1);
            let c = if id >= 6 { [0.9, 0.5, 0.2] } else { [0.8, 0.8, 0.78] };
            rgb.extend(c.map(|x| (x + shade) as f32));
            range_m.push((t + noise_m * hash(2)) as f32);
            surface.push(id);
        }
        Scene { image, rgb, range_m, surface }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normals_of_a_plane_face_the_camera() {
        let image = Equirect::new(64, 32);
        // The floor z = -1.5 everywhere below the horizon.
        let range: Vec<f32> = (0..64 * 32)
            .map(|i| {
                let d = image.ray((i % 64) as f64, (i / 64) as f64);
                if d.z < -0.1 { (-1.5 / d.z) as f32 } else { f32::NAN }
            })
            .collect();
        let points = points_from_range(image, &range);
        let normals = normals_from_points(image, &points, 1, 0.0, 0.5);
        let mut checked = 0;
        for n in normals.iter().flatten() {
            assert!((n - Vector3::z()).norm() < 1e-6, "{n:?}");
            checked += 1;
        }
        assert!(checked > 500);
    }

    #[test]
    fn segments_follow_the_faces_of_a_box_room() {
        check_box_room_segments(0.0, 0.9, 0.9);
    }

    #[test]
    fn segments_follow_the_faces_with_centimetre_depth_noise() {
        // Noise splits the floor and ceiling into pieces (the planes stage merges them again),
        // and the box's narrow top and side may join; the large segments stay on one face.
        check_box_room_segments(0.01, 0.0, 0.7);
    }

    fn check_box_room_segments(noise_m: f64, min_cover: f64, min_small_purity: f64) {
        let scene = test_scene::render(512, noise_m);
        let params = SegmentParams::default();
        let s = segment(scene.image, &scene.rgb, &scene.range_m, &params).expect("sizes");
        if let Some(dir) = std::env::var_os("AVRECON_TEST_ARTIFACTS") {
            let name = format!("box_room_segmentation_noise_{:.0}mm.png", noise_m * 1e3);
            let path = std::path::Path::new(&dir).join(name);
            segmentation_image(&s).save(&path).expect("artifact written");
        }
        // Per true surface: the share of its pixels in its majority label; per label: purity.
        let mut worst_cover: f64 = 1.0;
        for id in 0..12u8 {
            let pixels: Vec<usize> =
                (0..s.labels.len()).filter(|&i| scene.surface[i] == id).collect();
            if pixels.len() < 300 {
                continue;
            }
            let mut counts = std::collections::HashMap::new();
            for &i in &pixels {
                *counts.entry(s.labels[i]).or_insert(0usize) += 1;
            }
            let best = counts.values().copied().max().unwrap_or(0);
            let cover = best as f64 / pixels.len() as f64;
            eprintln!("surface {id}: {} px, majority label covers {:.3}", pixels.len(), cover);
            worst_cover = worst_cover.min(cover);
        }
        // Large segments (≥ 1 % of the image) must be nearly pure; small ones, at the far
        // creases where a pixel spans both faces, mostly.
        let (mut worst_purity, mut worst_small): (f64, f64) = (1.0, 1.0);
        for label in 0..s.count() as u32 {
            let size = s.sizes[label as usize];
            if size < 300 {
                continue;
            }
            let mut counts = [0usize; 12];
            for i in (0..s.labels.len()).filter(|&i| s.labels[i] == label) {
                counts[scene.surface[i] as usize] += 1;
            }
            let best = counts.iter().copied().max().unwrap_or(0);
            if (best as f64) < 0.97 * s.sizes[label as usize] as f64 {
                eprintln!("label {label}: surfaces {counts:?}");
            }
            let purity = best as f64 / size as f64;
            if size * 100 >= s.labels.len() {
                worst_purity = worst_purity.min(purity);
            } else {
                worst_small = worst_small.min(purity);
            }
        }
        eprintln!(
            "{} segments; worst cover {worst_cover:.3}, worst purity {worst_purity:.3} (large), \
             {worst_small:.3} (small)",
            s.count()
        );
        assert!(worst_cover >= min_cover, "a face is split: {worst_cover}");
        assert!(worst_purity > 0.97, "a segment spans faces: {worst_purity}");
        assert!(worst_small >= min_small_purity, "a small segment spans faces: {worst_small}");
    }

    #[test]
    fn bucket_sort_is_a_permutation_ordered_to_a_bucket() {
        // Seeded pseudo-random weights with a long tail.
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let edges: Vec<(f32, u32, u32)> = (0..20_000u32)
            .map(|i| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let r = (x >> 40) as f32 / (1u64 << 24) as f32;
                (r * r * r * 10.0, i, i + 1)
            })
            .collect();
        let buckets = 256;
        let sorted = bucket_sort(edges.clone(), buckets);
        let mut exact = edges.clone();
        exact.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut ids: Vec<u32> = sorted.iter().map(|e| e.1).collect();
        ids.sort_unstable();
        assert_eq!(ids, (0..20_000).collect::<Vec<_>>());
        // Below the 99th percentile, out of order by less than one bucket; above it, exact.
        let top = exact[(exact.len() - 1) * 99 / 100].0;
        let width = top / buckets as f32;
        for pair in sorted.windows(2) {
            assert!(pair[1].0 >= pair[0].0 - width * 1.0001, "{pair:?}");
        }
        let tail: Vec<f32> = sorted.iter().map(|e| e.0).filter(|&w| w >= top).collect();
        assert!(tail.windows(2).all(|p| p[1] >= p[0]));
    }

    #[test]
    fn wrong_sizes_are_errors() {
        let image = Equirect::new(8, 4);
        let rgb = vec![0.0; 8 * 4 * 3];
        let params = SegmentParams::default();
        assert!(matches!(
            segment(image, &rgb, &[1.0; 5], &params),
            Err(SegmentError::RangeSize { .. })
        ));
        assert!(matches!(
            segment(image, &rgb[..9], &[1.0; 32], &params),
            Err(SegmentError::ImageSize { .. })
        ));
    }
}
