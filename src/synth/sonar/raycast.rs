//! First-hit ray casting against triangles (through a bounding-volume hierarchy with median
//! splits) and horizontal seabed planes. Knows nothing of sonar images; it answers "where and
//! at what incidence does this ray first meet a surface".

use nalgebra::{Point3, Vector3};

use super::shapes::Seabed;

/// Hits closer than this to the ray origin are ignored (metres).
const T_MIN_M: f64 = 1e-9;
/// Triangles per BVH leaf.
const LEAF_SIZE: usize = 4;
/// Traversal stack depth; median splits give depth ≤ log2(n / LEAF_SIZE) + 1.
const STACK_DEPTH: usize = 64;

/// A triangle ready for intersection tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triangle {
    v0: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    normal: Vector3<f64>,
    reflectivity: f64,
}

impl Triangle {
    /// `None` for a degenerate (zero-area) triangle, which no ray can hit.
    pub fn new(a: Point3<f64>, b: Point3<f64>, c: Point3<f64>, reflectivity: f64) -> Option<Self> {
        let (e1, e2) = (b - a, c - a);
        let normal = e1.cross(&e2).try_normalize(1e-18)?;
        Some(Self { v0: a.coords, e1, e2, normal, reflectivity })
    }

    fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let (b, c) = (self.v0 + self.e1, self.v0 + self.e2);
        (self.v0.inf(&b).inf(&c), self.v0.sup(&b).sup(&c))
    }

    /// Möller–Trumbore: distance along a unit ray, two-sided.
    fn intersect(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<f64> {
        let p = dir.cross(&self.e2);
        let det = self.e1.dot(&p);
        if det.abs() < 1e-18 {
            return None;
        }
        let inv = 1.0 / det;
        let s = origin - self.v0;
        let u = s.dot(&p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let q = s.cross(&self.e1);
        let v = dir.dot(&q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        let t = self.e2.dot(&q) * inv;
        (t > T_MIN_M).then_some(t)
    }
}

/// Where a ray first meets a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance from the origin, metres.
    pub t: f64,
    /// `|cos α|` between the ray and the surface normal.
    pub cos_incidence: f64,
    pub reflectivity: f64,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    min: Vector3<f64>,
    max: Vector3<f64>,
    /// Leaf: first triangle; inner: unused (left child is the next node).
    start: usize,
    /// Leaf: triangle count; inner: 0.
    count: usize,
    /// Inner: index of the right child.
    right: usize,
}

/// Triangles in a BVH plus seabed planes.
#[derive(Debug, Clone)]
pub struct Tracer {
    triangles: Vec<Triangle>,
    nodes: Vec<Node>,
    seabeds: Vec<Seabed>,
}

impl Tracer {
    pub fn new(triangles: Vec<Triangle>, seabeds: Vec<Seabed>) -> Self {
        let mut order: Vec<usize> = (0..triangles.len()).collect();
        let centroids: Vec<Vector3<f64>> =
            triangles.iter().map(|t| t.v0 + (t.e1 + t.e2) / 3.0).collect();
        let mut nodes = Vec::with_capacity(2 * triangles.len() / LEAF_SIZE + 1);
        if !triangles.is_empty() {
            build(&mut nodes, &triangles, &centroids, &mut order, 0);
        }
        let triangles = order.iter().map(|&i| triangles[i]).collect();
        Self { triangles, nodes, seabeds }
    }

    /// The first surface along the unit direction `dir` from `origin`, closer than `t_max`.
    pub fn first_hit(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, t_max: f64) -> Option<Hit> {
        let mut best: Option<(f64, Vector3<f64>, f64)> = None;
        let mut limit = t_max;
        for s in &self.seabeds {
            if dir.z == 0.0 {
                continue;
            }
            let t = (s.z_m - origin.z) / dir.z;
            if t <= T_MIN_M || t >= limit {
                continue;
            }
            if let Some((lo, hi)) = s.extent {
                let (x, y) = (origin.x + t * dir.x, origin.y + t * dir.y);
                if x < lo[0] || x > hi[0] || y < lo[1] || y > hi[1] {
                    continue;
                }
            }
            limit = t;
            best = Some((t, Vector3::z(), s.reflectivity));
        }
        if !self.nodes.is_empty() {
            let inv = dir.map(|d| 1.0 / d);
            let mut stack = [0usize; STACK_DEPTH];
            let mut depth = 1;
            while depth > 0 {
                depth -= 1;
                let node = &self.nodes[stack[depth]];
                let node_index = stack[depth];
                if !slab(&node.min, &node.max, origin, &inv, limit) {
                    continue;
                }
                if node.count > 0 {
                    for tri in &self.triangles[node.start..node.start + node.count] {
                        if let Some(t) = tri.intersect(origin, dir)
                            && t < limit
                        {
                            limit = t;
                            best = Some((t, tri.normal, tri.reflectivity));
                        }
                    }
                } else if depth + 2 <= STACK_DEPTH {
                    stack[depth] = node.right;
                    stack[depth + 1] = node_index + 1;
                    depth += 2;
                }
            }
        }
        best.map(|(t, n, reflectivity)| Hit { t, cos_incidence: n.dot(dir).abs(), reflectivity })
    }

    /// Reference: every triangle tested, no hierarchy.
    #[cfg(test)]
    fn first_hit_brute(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t_max: f64,
    ) -> Option<f64> {
        let planes = Tracer { triangles: vec![], nodes: vec![], seabeds: self.seabeds.clone() };
        let seabed = planes.first_hit(origin, dir, t_max).map(|h| h.t);
        self.triangles
            .iter()
            .filter_map(|t| t.intersect(origin, dir))
            .chain(seabed)
            .filter(|&t| t < t_max)
            .min_by(f64::total_cmp)
    }
}

fn build(
    nodes: &mut Vec<Node>,
    triangles: &[Triangle],
    centroids: &[Vector3<f64>],
    order: &mut [usize],
    start: usize,
) -> usize {
    let (mut min, mut max) = triangles[order[0]].bounds();
    let (mut cmin, mut cmax) = (centroids[order[0]], centroids[order[0]]);
    for &i in order.iter() {
        let (lo, hi) = triangles[i].bounds();
        min = min.inf(&lo);
        max = max.sup(&hi);
        cmin = cmin.inf(&centroids[i]);
        cmax = cmax.sup(&centroids[i]);
    }
    let me = nodes.len();
    nodes.push(Node { min, max, start, count: order.len(), right: 0 });
    let spread = cmax - cmin;
    let axis = spread.imax();
    if order.len() <= LEAF_SIZE || spread[axis] <= 0.0 {
        return me;
    }
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| centroids[a][axis].total_cmp(&centroids[b][axis]));
    let (left, right) = order.split_at_mut(mid);
    build(nodes, triangles, centroids, left, start);
    let right_index = build(nodes, triangles, centroids, right, start + mid);
    nodes[me].count = 0;
    nodes[me].right = right_index;
    me
}

/// Whether the ray meets the box before `t_max` (slab test; NaN from 0·∞ is ignored by
/// `f64::max`/`min`).
fn slab(
    min: &Vector3<f64>,
    max: &Vector3<f64>,
    origin: &Vector3<f64>,
    inv: &Vector3<f64>,
    t_max: f64,
) -> bool {
    let (mut t0, mut t1) = (0.0f64, t_max);
    for a in 0..3 {
        let ta = (min[a] - origin[a]) * inv[a];
        let tb = (max[a] - origin[a]) * inv[a];
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    t0 <= t1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::rng::Rng;

    #[test]
    fn bvh_agrees_with_brute_force_on_random_triangles() {
        let mut rng = Rng::stream(11, &[]);
        let mut u = move || rng.uniform();
        let mut tris = Vec::new();
        for _ in 0..500 {
            let c = Vector3::new(u() * 4.0 - 2.0, u() * 4.0, u() * 2.0 - 1.0);
            let corner = |u: &mut dyn FnMut() -> f64| {
                Point3::from(c + Vector3::new(u() - 0.5, u() - 0.5, u() - 0.5) * 0.3)
            };
            let (a, b, d) = (corner(&mut u), corner(&mut u), corner(&mut u));
            tris.extend(Triangle::new(a, b, d, 1.0));
        }
        let seabed =
            Seabed { z_m: -0.9, extent: Some(([-1.0, 0.0], [1.0, 3.0])), reflectivity: 0.3 };
        let tracer = Tracer::new(tris, vec![seabed]);
        let mut hits = 0;
        for _ in 0..5000 {
            let origin = Vector3::new(u() - 0.5, -0.5, u() - 0.5);
            let dir = Vector3::new(u() - 0.5, 1.0, u() - 0.5).normalize();
            let fast = tracer.first_hit(&origin, &dir, 6.0).map(|h| h.t);
            let slow = tracer.first_hit_brute(&origin, &dir, 6.0);
            match (fast, slow) {
                (Some(a), Some(b)) => assert!((a - b).abs() < 1e-12, "{a} vs {b}"),
                (None, None) => {}
                other => panic!("{other:?}"),
            }
            hits += usize::from(fast.is_some());
        }
        assert!(hits > 1000 && hits < 5000, "{hits} hits: the test should see hits and misses");
    }

    #[test]
    fn incidence_is_the_angle_to_the_normal_and_limits_are_respected() {
        let t = Triangle::new(
            Point3::new(-1.0, 2.0, -1.0),
            Point3::new(1.0, 2.0, -1.0),
            Point3::new(0.0, 2.0, 1.0),
            0.7,
        );
        let tracer = Tracer::new(t.into_iter().collect(), vec![]);
        let dir = Vector3::new(0.0, 1.0, 1.0).normalize();
        let hit = tracer.first_hit(&Vector3::new(0.0, 0.0, -2.0), &dir, 10.0).expect("hit");
        assert!((hit.t - 2.0 * 2f64.sqrt()).abs() < 1e-12);
        assert!((hit.cos_incidence - 0.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(hit.reflectivity, 0.7);
        assert!(tracer.first_hit(&Vector3::new(0.0, 0.0, -2.0), &dir, 2.8).is_none());
        assert!(tracer.first_hit(&Vector3::new(0.0, 3.0, 0.0), &Vector3::y(), 10.0).is_none());
    }
}
