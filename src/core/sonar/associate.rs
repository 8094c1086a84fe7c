//! Which features of two or more sonar views are the same 3D point (paper §IV.B, for any number
//! of views).
//!
//! For a feature of view `a`, its elevation arc is sampled, mapped to the world and projected
//! into view `b`; the samples outside `b`'s aperture are dropped. A feature of `b` is a candidate
//! when it lies within σ (metres, in `b`'s range × arc-length image plane) of that projected
//! curve and the two arcs, each bounded by its aperture, pass within σ of each other; the arc–arc
//! distance is the candidate's score. Correspondences are then built so that no feature is used
//! twice:
//!
//! 1. with three or more views, each candidate pair is triangulated and extended by the nearest
//!    feature of every other view that sees the point within σ; tracks whose every member fits
//!    within σ are accepted greedily, longest and best-fitting first, a track that lost members to
//!    an accepted one being re-fitted and re-queued;
//! 2. the features left are paired: from two views with an optimal assignment (Hungarian
//!    method) that maximises the number of pairs, then minimises their summed score; from three
//!    or more, best-scoring candidate first across all view pairs at once.
//!
//! The 3D measurement of a correspondence lives in [`super::triangulate`].

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet};

use nalgebra::Point3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::features::Feature;
use super::geometry::{SonarGeometry, Spherical};
use super::triangulate::{
    ArcObservation, TriangulationParams, closest_approach, triangulate_arcs, wrap_angle,
};
use crate::core::geometry::Pose;

/// One view: its sensor geometry, its pose and the features found in its image.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewObservation {
    pub geometry: SonarGeometry,
    pub pose: Pose,
    pub features: Vec<Feature>,
}

/// Features of different views that are one 3D point: `(view, feature)` index pairs, sorted by
/// view, at most one per view, at least two.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Correspondence {
    pub views: Vec<(usize, usize)>,
}

/// How the association threshold σ is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "rule")]
pub enum Sigma {
    /// A fixed distance, metres.
    Metres { value: f64 },
    /// `cells` resolution cells `sqrt(Δr² + (r Δθ)²)` of the feature (the larger of the two
    /// features' cells for a pair). The default, 2 cells: on the simulated prism with noise
    /// on, the arcs of a top corner's true pair pass within 0.5 cells of each other (a bottom
    /// corner's, blurred by the seabed, within 1.3; a crude speckled triangle's within 1.5),
    /// while two of the four wrong pairs 3 cells let through passed at 2.5 and 3 (the other two
    /// came of broken outline segments). Poses known to worse than a few millimetres need more.
    ResolutionCells { cells: f64 },
    /// The paper's rule (§V): the largest distance between two features of a view when both are
    /// given the same elevation, i.e. the object's extent (at least one resolution cell).
    PaperExtent,
}

/// Tunables of [`associate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AssociationParams {
    pub sigma: Sigma,
    /// Samples of an elevation arc when it is projected into another view (2 to 4096).
    pub arc_samples: usize,
    /// Used for the pair and track fits.
    pub triangulation: TriangulationParams,
    /// Pairs are only made when unambiguous: a candidate is kept when every other candidate that
    /// shares one of its features scores at least this much worse (score = arc distance / σ,
    /// 0..1). `None`: every candidate goes to the optimal assignment. Off by default: on exact
    /// projections of nearby vertices (top and bottom of one prism edge) it drops true pairs the
    /// assignment gets right; `Some(0.5)` gave no wrong pair on the simulated prism scenes.
    pub ambiguity_margin: Option<f64>,
    /// With three or more views, a pair (two-view correspondence) is dropped when its point
    /// falls inside the fan of a view that did not confirm it.
    pub pairs_must_be_unseen_elsewhere: bool,
}

impl Default for AssociationParams {
    fn default() -> Self {
        Self {
            sigma: Sigma::ResolutionCells { cells: 2.0 },
            arc_samples: 64,
            triangulation: TriangulationParams::default(),
            ambiguity_margin: None,
            pairs_must_be_unseen_elsewhere: false,
        }
    }
}

/// Why views cannot be associated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssociationError {
    #[error("association needs at least 2 views, got {0}")]
    TooFewViews(usize),
    #[error("view {view}: {reason}")]
    InvalidView { view: usize, reason: &'static str },
}

/// A feature of view `b` that may be the same point as a feature of view `a`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub a: (usize, usize),
    pub b: (usize, usize),
    /// Distance of `b`'s feature to the projected arc of `a`'s feature, metres.
    pub image_distance_m: f64,
    /// Closest approach of the two bounded arcs, metres.
    pub arc_distance_m: f64,
    /// The threshold this pair was held to, metres.
    pub sigma_m: f64,
}

/// Correspondences between the features of `views` (two or more, poses known).
///
/// The result is sorted by each correspondence's first member; no `(view, feature)` appears
/// twice.
///
/// # Errors
/// [`AssociationError::TooFewViews`] for fewer than two views, [`AssociationError::InvalidView`]
/// for a view whose geometry or pose cannot be used (non-finite pose, empty range window,
/// aperture outside (0, π), no beams).
///
/// ```
/// use avrecon::core::geometry::Pose;
/// use avrecon::core::sonar::associate::{associate, AssociationParams, ViewObservation};
/// use avrecon::core::sonar::features::Feature;
/// use avrecon::core::sonar::{SonarGeometry, Spherical};
/// use nalgebra::Point3;
/// let g = SonarGeometry::uniform(0.5, 5.0, 1000, 128, 0.52, 0.24);
/// let points = [Point3::new(0.05, 1.5, 0.0), Point3::new(-0.05, 1.45, 0.03)];
/// let poses = [Pose::identity(), Pose::from_ypr_deg([0.0, 0.0, 0.2], [0.0, 0.0, 90.0]).unwrap()];
/// let views: Vec<ViewObservation> = poses.iter().map(|pose| {
///     let features = points.iter().rev().map(|p| {
///         let s = Spherical::from_point(&pose.to_sensor(p));
///         Feature::from_polar(&g, s.range_m, s.azimuth_rad)
///     }).collect();
///     ViewObservation { geometry: g.clone(), pose: *pose, features }
/// }).collect();
/// let found = associate(&views, &AssociationParams::default()).unwrap();
/// assert_eq!(found.len(), 2);
/// assert!(found.iter().all(|c| c.views[0].1 == c.views[1].1));
/// ```
pub fn associate(
    views: &[ViewObservation],
    params: &AssociationParams,
) -> Result<Vec<Correspondence>, AssociationError> {
    let ctx = Context::new(views, params)?;
    let mut used: Vec<Vec<bool>> = views.iter().map(|v| vec![false; v.features.len()]).collect();
    let mut out = Vec::new();
    let pairs: Vec<(usize, usize)> =
        (0..views.len()).flat_map(|a| (a + 1..views.len()).map(move |b| (a, b))).collect();
    let candidates: Vec<Vec<Candidate>> =
        pairs.iter().map(|&(a, b)| ctx.pair_candidates(a, b)).collect();

    if views.len() >= 3 {
        for track in ctx.select_tracks(&candidates, &mut used) {
            out.push(Correspondence { views: track });
        }
    }
    let live: Vec<Candidate> = candidates
        .iter()
        .flat_map(|cands| match params.ambiguity_margin {
            Some(margin) => unambiguous(cands, &used, margin),
            None => cands.clone(),
        })
        .filter(|c| {
            !(views.len() >= 3
                && params.pairs_must_be_unseen_elsewhere
                && ctx.seen_elsewhere(c.a, c.b))
        })
        .collect();
    let found =
        if views.len() >= 3 { best_pairs_first(&live, &used) } else { assign_pairs(&live, &used) };
    for (a, b) in found {
        used[a.0][a.1] = true;
        used[b.0][b.1] = true;
        out.push(Correspondence { views: vec![a, b] });
    }
    out.sort_by(|x, y| x.views.cmp(&y.views));
    Ok(out)
}

/// Candidates between the features of views `a` and `b` (in that order).
///
/// # Errors
/// As [`associate`]; also [`AssociationError::InvalidView`] when `a` or `b` is out of range or
/// `a == b`.
pub fn pair_candidates(
    views: &[ViewObservation],
    a: usize,
    b: usize,
    params: &AssociationParams,
) -> Result<Vec<Candidate>, AssociationError> {
    if a >= views.len() || b >= views.len() || a == b {
        return Err(AssociationError::InvalidView {
            view: a.max(b),
            reason: "no such pair of views",
        });
    }
    Ok(Context::new(views, params)?.pair_candidates(a, b))
}

struct Context<'a> {
    views: &'a [ViewObservation],
    params: &'a AssociationParams,
    arcs: Vec<Vec<ArcObservation>>,
    /// σ of each feature, metres.
    sigmas: Vec<Vec<f64>>,
}

impl<'a> Context<'a> {
    fn new(
        views: &'a [ViewObservation],
        params: &'a AssociationParams,
    ) -> Result<Self, AssociationError> {
        if views.len() < 2 {
            return Err(AssociationError::TooFewViews(views.len()));
        }
        for (view, v) in views.iter().enumerate() {
            validate(v).map_err(|reason| AssociationError::InvalidView { view, reason })?;
        }
        let arcs: Vec<Vec<ArcObservation>> = views
            .iter()
            .map(|v| {
                v.features.iter().map(|f| ArcObservation::new(&v.geometry, &v.pose, f)).collect()
            })
            .collect();
        let sigmas = views
            .iter()
            .zip(&arcs)
            .map(|(v, arcs)| {
                let extent = extent_m(&v.features);
                arcs.iter()
                    .map(|o| match params.sigma {
                        Sigma::Metres { value } => value.abs(),
                        Sigma::ResolutionCells { cells } => cells.abs() * o.cell_m(),
                        Sigma::PaperExtent => extent.max(o.cell_m()),
                    })
                    .collect()
            })
            .collect();
        Ok(Self { views, params, arcs, sigmas })
    }

    fn pair_candidates(&self, a: usize, b: usize) -> Vec<Candidate> {
        let samples = self.params.arc_samples.clamp(2, 4096);
        let tri = &self.params.triangulation;
        (0..self.arcs[a].len())
            .into_par_iter()
            .flat_map_iter(|i| {
                let arc = &self.arcs[a][i];
                let sigma_i = self.sigmas[a][i];
                let max_sigma_b = self.sigmas[b].iter().copied().fold(0.0, f64::max);
                let curves = projected_arc(
                    arc,
                    &self.views[b].pose,
                    &self.views[b].geometry,
                    samples,
                    sigma_i.max(max_sigma_b),
                );
                (0..self.arcs[b].len()).filter_map(move |j| {
                    let other = &self.arcs[b][j];
                    let sigma_m = sigma_i.max(self.sigmas[b][j]);
                    let image_distance_m =
                        distance_to_curves(other.range_m, other.azimuth_rad, &curves);
                    if image_distance_m > sigma_m {
                        return None;
                    }
                    let approach = closest_approach(arc, other, tri.arc_samples);
                    (approach.distance_m <= sigma_m).then_some(Candidate {
                        a: (a, i),
                        b: (b, j),
                        image_distance_m,
                        arc_distance_m: approach.distance_m,
                        sigma_m,
                    })
                })
            })
            .collect()
    }

    /// Fits `members`, dropping the worst-fitting one while any misses its σ; `None` when fewer
    /// than `min_len` survive.
    fn fit_track(&self, mut members: Vec<(usize, usize)>, min_len: usize) -> Option<Track> {
        loop {
            if members.len() < min_len.max(2) {
                return None;
            }
            let arcs: Vec<ArcObservation> = members.iter().map(|&(v, f)| self.arcs[v][f]).collect();
            let point = triangulate_arcs(&arcs, &self.params.triangulation).ok()?;
            let ratios: Vec<f64> = members
                .iter()
                .zip(&point.view_residuals_m)
                .map(|(&(v, f), r)| r / self.sigmas[v][f].max(1e-12))
                .collect();
            let (worst, ratio) = ratios
                .iter()
                .copied()
                .enumerate()
                .max_by(|x, y| x.1.total_cmp(&y.1))
                .unwrap_or((0, f64::INFINITY));
            if ratio <= 1.0 {
                members.sort_unstable();
                let score =
                    (ratios.iter().map(|r| r * r).sum::<f64>() / ratios.len() as f64).sqrt();
                return Some(Track { members, score, position: point.position_m });
            }
            members.remove(worst);
        }
    }

    /// Tracks of three or more views, accepted greedily; marks their features used.
    fn select_tracks(
        &self,
        candidates: &[Vec<Candidate>],
        used: &mut [Vec<bool>],
    ) -> Vec<Vec<(usize, usize)>> {
        let seeds: Vec<&Candidate> = candidates.iter().flatten().collect();
        let grown: Vec<Track> = seeds
            .par_iter()
            .filter_map(|c| {
                let pair = self.fit_track(vec![c.a, c.b], 2)?;
                let mut members = pair.members.clone();
                for view in (0..self.views.len()).filter(|&v| v != c.a.0 && v != c.b.0) {
                    if let Some(f) = self.nearest_feature(view, &pair.position) {
                        members.push((view, f));
                    }
                }
                self.fit_track(members, 3)
            })
            .collect();
        let mut seen = HashSet::new();
        let grown: Vec<Track> =
            grown.into_iter().filter(|t| seen.insert(t.members.clone())).collect();
        let mut heap: BinaryHeap<Track> = match self.params.ambiguity_margin {
            Some(margin) => grown
                .iter()
                .filter(|t| {
                    grown.iter().all(|o| {
                        o.members == t.members
                            || o.members.len() < t.members.len()
                            || !o.members.iter().any(|m| t.members.contains(m))
                            || o.score >= t.score + margin.max(0.0)
                    })
                })
                .cloned()
                .collect(),
            None => grown.into_iter().collect(),
        };
        let mut accepted = Vec::new();
        while let Some(track) = heap.pop() {
            let free: Vec<(usize, usize)> =
                track.members.iter().copied().filter(|&(v, f)| !used[v][f]).collect();
            if free.len() == track.members.len() {
                for &(v, f) in &free {
                    used[v][f] = true;
                }
                accepted.push(track.members);
            } else if let Some(t) = self.fit_track(free, 3)
                && seen.insert(t.members.clone())
            {
                heap.push(t);
            }
        }
        accepted
    }

    /// Whether the point of pair `(a, b)` lies inside the fan (range window, beams, aperture) of
    /// another view, which should then have seen it.
    fn seen_elsewhere(&self, a: (usize, usize), b: (usize, usize)) -> bool {
        let arcs = [self.arcs[a.0][a.1], self.arcs[b.0][b.1]];
        let Ok(point) = triangulate_arcs(&arcs, &self.params.triangulation) else {
            return false;
        };
        (0..self.views.len()).filter(|&v| v != a.0 && v != b.0).any(|v| {
            let view = &self.views[v];
            view.geometry.contains(&view.pose.to_sensor(&point.position_m))
        })
    }

    /// The feature of `view` nearest (image plane) to where `p` projects, if within its σ and the
    /// point lies inside the view's aperture (with σ of slack).
    fn nearest_feature(&self, view: usize, p: &Point3<f64>) -> Option<usize> {
        let v = &self.views[view];
        let s = Spherical::from_point(&v.pose.to_sensor(p));
        self.arcs[view]
            .iter()
            .enumerate()
            .filter(|(f, o)| {
                s.elevation_rad.abs() <= o.half_aperture_rad + self.sigmas[view][*f] / o.range_m
            })
            .map(|(f, o)| (f, o.image_distance_m(p)))
            .filter(|&(f, d)| d <= self.sigmas[view][f])
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .map(|(f, _)| f)
    }
}

/// A hypothesis: members, RMS residual in units of σ, fitted position.
#[derive(Debug, Clone)]
struct Track {
    members: Vec<(usize, usize)>,
    score: f64,
    position: Point3<f64>,
}

impl PartialEq for Track {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Track {}
impl PartialOrd for Track {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Track {
    /// Greater = better: more members, then a lower score, then the smaller member list.
    fn cmp(&self, other: &Self) -> Ordering {
        self.members
            .len()
            .cmp(&other.members.len())
            .then_with(|| other.score.total_cmp(&self.score))
            .then_with(|| other.members.cmp(&self.members))
    }
}

fn validate(v: &ViewObservation) -> Result<(), &'static str> {
    let g = &v.geometry;
    if !v
        .pose
        .position_m()
        .iter()
        .chain(v.pose.world_from_sensor.rotation.coords.iter())
        .all(|x| x.is_finite())
    {
        return Err("pose is not finite");
    }
    if !(g.range_min_m.is_finite()
        && g.range_max_m.is_finite()
        && g.range_min_m >= 0.0
        && g.range_max_m > g.range_min_m)
    {
        return Err("range window is empty or not finite");
    }
    if !(g.elevation_fov_rad > 0.0 && g.elevation_fov_rad < std::f64::consts::PI) {
        return Err("elevation aperture must lie in (0, π)");
    }
    if g.rows == 0 || g.beams() == 0 || !g.beam_azimuths_rad.iter().all(|a| a.is_finite()) {
        return Err("sensor has no rows or no (finite) beams");
    }
    if !v
        .features
        .iter()
        .all(|f| f.range_m.is_finite() && f.azimuth_rad.is_finite() && f.range_m > 0.0)
    {
        return Err("a feature has a non-finite or non-positive range or azimuth");
    }
    Ok(())
}

/// Paper's σ: the largest distance between two features of a view placed at elevation 0.
fn extent_m(features: &[Feature]) -> f64 {
    let pts: Vec<Point3<f64>> = features
        .iter()
        .map(|f| {
            Spherical { range_m: f.range_m, azimuth_rad: f.azimuth_rad, elevation_rad: 0.0 }
                .to_point()
        })
        .collect();
    let mut best = 0.0f64;
    for i in 0..pts.len() {
        for j in i + 1..pts.len() {
            best = best.max((pts[i] - pts[j]).norm());
        }
    }
    best
}

/// The elevation arc of `arc` projected into a view at `pose`: `(range, azimuth)` polylines of the
/// samples that fall inside that view's aperture (with `slack_m` of tolerance at range r).
fn projected_arc(
    arc: &ArcObservation,
    pose: &Pose,
    geometry: &SonarGeometry,
    samples: usize,
    slack_m: f64,
) -> Vec<Vec<(f64, f64)>> {
    let half = geometry.elevation_fov_rad / 2.0;
    let mut curves: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut open = false;
    for k in 0..samples {
        let phi =
            -arc.half_aperture_rad + 2.0 * arc.half_aperture_rad * k as f64 / (samples - 1) as f64;
        let s = Spherical::from_point(&pose.to_sensor(&arc.point_at(phi)));
        let inside = s.range_m > 0.0 && s.elevation_rad.abs() <= half + slack_m / s.range_m;
        if inside {
            if !open {
                curves.push(Vec::new());
                open = true;
            }
            if let Some(c) = curves.last_mut() {
                c.push((s.range_m, s.azimuth_rad));
            }
        } else {
            open = false;
        }
    }
    curves
}

/// Distance, metres, from the image point `(range, azimuth)` to the polylines, measuring azimuth
/// differences as arc length at `range`.
fn distance_to_curves(range_m: f64, azimuth_rad: f64, curves: &[Vec<(f64, f64)>]) -> f64 {
    let local = |&(r, a): &(f64, f64)| (r - range_m, range_m * wrap_angle(a - azimuth_rad));
    let mut best = f64::INFINITY;
    for curve in curves {
        let pts: Vec<(f64, f64)> = curve.iter().map(local).collect();
        if let [only] = pts.as_slice() {
            best = best.min(only.0.hypot(only.1));
        }
        for w in pts.windows(2) {
            let (p, q) = (w[0], w[1]);
            let (dx, dy) = (q.0 - p.0, q.1 - p.1);
            let len2 = dx * dx + dy * dy;
            let t = if len2 > 0.0 { (-(p.0 * dx + p.1 * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
            best = best.min((p.0 + t * dx).hypot(p.1 + t * dy));
        }
    }
    best
}

/// The candidates among unused features whose every rival (another unused candidate sharing
/// feature `a` or `b`) scores at least `margin` worse.
fn unambiguous(candidates: &[Candidate], used: &[Vec<bool>], margin: f64) -> Vec<Candidate> {
    let live: Vec<&Candidate> =
        candidates.iter().filter(|c| !used[c.a.0][c.a.1] && !used[c.b.0][c.b.1]).collect();
    let score = |c: &Candidate| (c.arc_distance_m / c.sigma_m.max(1e-12)).min(1.0);
    live.iter()
        .filter(|c| {
            live.iter().all(|o| {
                std::ptr::eq(**c, *o)
                    || (o.a != c.a && o.b != c.b)
                    || score(o) >= score(c) + margin.max(0.0)
            })
        })
        .map(|c| **c)
        .collect()
}

/// Pairs among the unused features of three or more views, the best-scoring candidate
/// (`arc_distance / σ`) first, across all view pairs at once: a feature's true partner may be in
/// any other view, and an assignment made view pair by view pair gave the feature to the first
/// pair processed (a top corner of one view to the bottom corner in the same beam of the next).
fn best_pairs_first(
    candidates: &[Candidate],
    used: &[Vec<bool>],
) -> Vec<((usize, usize), (usize, usize))> {
    let score = |c: &Candidate| (c.arc_distance_m / c.sigma_m.max(1e-12)).min(1.0);
    let mut order: Vec<&Candidate> = candidates.iter().collect();
    order.sort_by(|x, y| score(x).total_cmp(&score(y)));
    let mut taken: HashSet<(usize, usize)> = HashSet::new();
    let mut out = Vec::new();
    for c in order {
        let free = |f: (usize, usize)| !used[f.0][f.1] && !taken.contains(&f);
        if free(c.a) && free(c.b) {
            taken.insert(c.a);
            taken.insert(c.b);
            out.push((c.a, c.b));
        }
    }
    out
}

/// Optimal pairs among the unused features of one view pair: as many pairs as possible, then the
/// least summed score (`arc_distance / σ`).
fn assign_pairs(
    candidates: &[Candidate],
    used: &[Vec<bool>],
) -> Vec<((usize, usize), (usize, usize))> {
    let live: Vec<&Candidate> =
        candidates.iter().filter(|c| !used[c.a.0][c.a.1] && !used[c.b.0][c.b.1]).collect();
    if live.is_empty() {
        return Vec::new();
    }
    let mut rows: Vec<(usize, usize)> = live.iter().map(|c| c.a).collect();
    let mut cols: Vec<(usize, usize)> = live.iter().map(|c| c.b).collect();
    rows.sort_unstable();
    rows.dedup();
    cols.sort_unstable();
    cols.dedup();
    let n = rows.len().max(cols.len());
    // A pair costs its score (≤ 1) minus 2, so any pair beats leaving both features unmatched.
    let mut cost = vec![vec![0.0; n]; n];
    for c in &live {
        if let (Ok(i), Ok(j)) = (rows.binary_search(&c.a), cols.binary_search(&c.b)) {
            let score = (c.arc_distance_m / c.sigma_m.max(1e-12)).min(1.0);
            cost[i][j] = f64::min(cost[i][j], score - 2.0);
        }
    }
    let assignment = hungarian(&cost);
    let mut out = Vec::new();
    for (i, &j) in assignment.iter().enumerate() {
        if i < rows.len() && j < cols.len() && cost[i][j] < 0.0 {
            out.push((rows[i], cols[j]));
        }
    }
    out
}

/// Minimum-cost perfect assignment of a square cost matrix (Hungarian method with potentials,
/// O(n³)); returns the column of each row.
fn hungarian(cost: &[Vec<f64>]) -> Vec<usize> {
    let n = cost.len();
    // 1-based internally; column 0 is a virtual start.
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; n + 1];
    let mut row_of_col = vec![0usize; n + 1];
    let mut way = vec![0usize; n + 1];
    for i in 1..=n {
        row_of_col[0] = i;
        let mut j0 = 0;
        let mut min_v = vec![f64::INFINITY; n + 1];
        let mut done = vec![false; n + 1];
        loop {
            done[j0] = true;
            let i0 = row_of_col[j0];
            let (mut delta, mut j1) = (f64::INFINITY, 0);
            for j in 1..=n {
                if done[j] {
                    continue;
                }
                let reduced = cost[i0 - 1][j - 1] - u[i0] - v[j];
                if reduced < min_v[j] {
                    min_v[j] = reduced;
                    way[j] = j0;
                }
                if min_v[j] < delta {
                    delta = min_v[j];
                    j1 = j;
                }
            }
            for j in 0..=n {
                if done[j] {
                    u[row_of_col[j]] += delta;
                    v[j] -= delta;
                } else {
                    min_v[j] -= delta;
                }
            }
            j0 = j1;
            if row_of_col[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            row_of_col[j0] = row_of_col[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut col_of_row = vec![0; n];
    for j in 1..=n {
        if row_of_col[j] > 0 {
            col_of_row[row_of_col[j] - 1] = j - 1;
        }
    }
    col_of_row
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sonar::triangulate::look_at;

    fn geometry() -> SonarGeometry {
        SonarGeometry::uniform(0.5, 5.0, 1000, 128, 30f64.to_radians(), 14f64.to_radians())
    }

    /// The paper's prism (triangle side 110 mm, height 220 mm… scaled to 150 mm so that the whole
    /// prism fits in the 14° aperture from every test view), standing on z = 0 at the origin.
    fn prism() -> Vec<Point3<f64>> {
        let (side, height) = (0.11, 0.15);
        let r = side / 3f64.sqrt();
        let mut out = Vec::new();
        for z in [-height / 2.0, height / 2.0] {
            for k in 0..3 {
                let a = 2.0 * std::f64::consts::PI * k as f64 / 3.0 + 0.3;
                out.push(Point3::new(r * a.cos(), r * a.sin(), z));
            }
        }
        out
    }

    fn poses() -> Vec<Pose> {
        let o = Point3::origin();
        vec![
            look_at([0.0, -1.3, 0.45], o, 0.0),
            look_at([1.2, -0.3, 0.7], o, 60.0),
            look_at([-1.0, 0.9, 0.4], o, -45.0),
        ]
    }

    /// Views of `points` with features at their exact projections, in a shuffled order so that
    /// feature index never equals point index by accident; returns the views and, per view, the
    /// point each feature shows (`None` for a decoy).
    fn views_of(
        points: &[Point3<f64>],
        poses: &[Pose],
    ) -> (Vec<ViewObservation>, Vec<Vec<Option<usize>>>) {
        let g = geometry();
        let mut views = Vec::new();
        let mut truth = Vec::new();
        for (v, pose) in poses.iter().enumerate() {
            let mut labelled: Vec<(Feature, Option<usize>)> = points
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    let s = Spherical::from_point(&pose.to_sensor(p));
                    assert!(g.contains(&pose.to_sensor(p)), "point {k} not in view {v}");
                    (Feature::from_polar(&g, s.range_m, s.azimuth_rad), Some(k))
                })
                .collect();
            let shift = (v + 2) % labelled.len().max(1);
            labelled.rotate_left(shift);
            labelled.reverse();
            views.push(ViewObservation {
                geometry: g.clone(),
                pose: *pose,
                features: labelled.iter().map(|l| l.0).collect(),
            });
            truth.push(labelled.iter().map(|l| l.1).collect());
        }
        (views, truth)
    }

    fn assert_valid(out: &[Correspondence], truth: &[Vec<Option<usize>>]) {
        let mut seen = HashSet::new();
        for c in out {
            assert!(c.views.len() >= 2);
            let mut last_view = None;
            for &(v, f) in &c.views {
                assert!(seen.insert((v, f)), "feature ({v}, {f}) used twice: {out:?}");
                assert!(last_view.is_none_or(|l| l < v), "views not sorted or repeated: {c:?}");
                last_view = Some(v);
            }
            let labels: HashSet<Option<usize>> =
                c.views.iter().map(|&(v, f)| truth[v][f]).collect();
            assert_eq!(labels.len(), 1, "wrong correspondence {c:?}: {labels:?}");
            assert!(!labels.contains(&None), "decoy used: {c:?}");
        }
    }

    #[test]
    fn two_views_of_the_prism_are_associated_without_error() {
        let pts = prism();
        for (a, b) in [(0, 1), (0, 2), (1, 2)] {
            let poses = [poses()[a], poses()[b]];
            let (views, truth) = views_of(&pts, &poses);
            let out = associate(&views, &AssociationParams::default()).expect("valid views");
            assert_valid(&out, &truth);
            assert_eq!(out.len(), pts.len(), "views {a},{b}: {out:?}");
        }
    }

    #[test]
    fn three_views_give_full_tracks() {
        let pts = prism();
        let (views, truth) = views_of(&pts, &poses());
        let out = associate(&views, &AssociationParams::default()).expect("valid views");
        assert_valid(&out, &truth);
        assert_eq!(out.len(), pts.len(), "{out:?}");
        assert!(out.iter().all(|c| c.views.len() == 3), "{out:?}");
    }

    /// Adds to view `view` a feature lying `offset_m` off the projected arc of point `k` of view 0
    /// (in range), so that it competes with the true match.
    fn add_decoy(
        views: &mut [ViewObservation],
        truth: &mut [Vec<Option<usize>>],
        pts: &[Point3<f64>],
        view: usize,
        k: usize,
        offset_m: f64,
    ) {
        let s = Spherical::from_point(&views[view].pose.to_sensor(&pts[k]));
        let g = views[view].geometry.clone();
        views[view]
            .features
            .insert(1, Feature::from_polar(&g, s.range_m + offset_m, s.azimuth_rad + 0.004));
        truth[view].insert(1, None);
    }

    #[test]
    fn a_decoy_is_not_taken_in_two_or_three_views() {
        let pts = prism();
        for n in [2, 3] {
            let (mut views, mut truth) = views_of(&pts, &poses()[..n]);
            add_decoy(&mut views, &mut truth, &pts, 1, 2, 0.006);
            // The decoy must really compete: it is a candidate of some view-0 feature.
            let cands =
                pair_candidates(&views, 0, 1, &AssociationParams::default()).expect("valid");
            assert!(cands.iter().any(|c| c.b == (1, 1)), "decoy is no candidate: {cands:?}");
            let out = associate(&views, &AssociationParams::default()).expect("valid views");
            assert_valid(&out, &truth);
            assert_eq!(out.len(), pts.len(), "{n} views: {out:?}");
        }
    }

    #[test]
    fn quantised_features_still_associate_correctly() {
        let pts = prism();
        for n in [2, 3] {
            let (mut views, truth) = views_of(&pts, &poses()[..n]);
            for v in &mut views {
                let g = v.geometry.clone();
                for f in &mut v.features {
                    *f = Feature::from_pixel(&g, f.row.round(), f.col.round());
                }
            }
            let out = associate(&views, &AssociationParams::default()).expect("valid views");
            assert_valid(&out, &truth);
            assert_eq!(out.len(), pts.len(), "{n} views: {out:?}");
        }
    }

    #[test]
    fn a_dense_cloud_never_reuses_a_feature() {
        // 25 points in a 0.2 m cube: many arcs cross, but every feature is used at most once and
        // the three-view tracks are right.
        let g = geometry();
        let ps = poses();
        let mut pts = Vec::new();
        let mut k = 0u64;
        while pts.len() < 25 {
            k += 1;
            let u = |s: u64| ((k * 2_654_435_761 + s * 97_531) % 10_007) as f64 / 10_007.0 - 0.5;
            let p = Point3::new(0.2 * u(1), 0.2 * u(2), 0.15 * u(3));
            if ps.iter().all(|q| g.contains(&q.to_sensor(&p))) {
                pts.push(p);
            }
        }
        let (views, truth) = views_of(&pts, &ps);
        let out = associate(&views, &AssociationParams::default()).expect("valid views");
        assert_valid(&out, &truth);
        assert!(out.len() >= 23, "{} of 25 found", out.len());
    }

    #[test]
    fn the_paper_sigma_rule_still_associates_the_prism() {
        let pts = prism();
        let params =
            AssociationParams { sigma: Sigma::PaperExtent, ..AssociationParams::default() };
        for n in [2, 3] {
            let (views, truth) = views_of(&pts, &poses()[..n]);
            let out = associate(&views, &params).expect("valid views");
            assert_valid(&out, &truth);
            assert_eq!(out.len(), pts.len(), "{n} views: {out:?}");
        }
    }

    #[test]
    fn a_feature_that_could_go_two_ways_is_left_unpaired() {
        // Two views; view 1 also shows a twin of point 0 placed on point 0's elevation arc of
        // view 0, so feature 0 of view 0 fits both equally: with the ambiguity rule it stays
        // unpaired, without it the assignment must guess.
        let pts = prism();
        let poses = poses();
        let (mut views, mut truth) = views_of(&pts[3..], &poses[..2]);
        let a = truth[0].iter().position(|l| *l == Some(0)).expect("point 0 in view 0");
        let arc = ArcObservation::new(&views[0].geometry, &views[0].pose, &views[0].features[a]);
        let s = Spherical::from_point(&views[0].pose.to_sensor(&pts[3]));
        let twin = arc.point_at(s.elevation_rad - 4f64.to_radians());
        let t = Spherical::from_point(&views[1].pose.to_sensor(&twin));
        let decoy = Feature::from_polar(&views[1].geometry, t.range_m, t.azimuth_rad);
        views[1].features.push(decoy);
        truth[1].push(None);
        let strict_params =
            AssociationParams { ambiguity_margin: Some(0.5), ..AssociationParams::default() };
        let strict = associate(&views, &strict_params).expect("valid views");
        assert_valid(&strict, &truth);
        assert!(strict.iter().all(|c| !c.views.contains(&(0, a))), "{strict:?}");
        assert_eq!(strict.len(), 2, "the other two points are still paired: {strict:?}");
        assert_eq!(associate(&views, &AssociationParams::default()).expect("valid").len(), 3);
    }

    #[test]
    fn a_pair_that_a_third_view_should_have_seen_is_dropped() {
        // Point 0 is missing from view 2 although it lies in its fan: its pair from views 0 and
        // 1 is unconfirmed and dropped; the other points form full tracks.
        let pts = prism();
        let (mut views, mut truth) = views_of(&pts[3..], &poses());
        let k = truth[2].iter().position(|l| *l == Some(0)).expect("point 0 in view 2");
        views[2].features.remove(k);
        truth[2].remove(k);
        let strict = AssociationParams {
            pairs_must_be_unseen_elsewhere: true,
            ..AssociationParams::default()
        };
        let out = associate(&views, &strict).expect("valid views");
        assert_valid(&out, &truth);
        assert_eq!(out.len(), 2, "{out:?}");
        assert!(out.iter().all(|c| c.views.len() == 3), "{out:?}");
        let out = associate(&views, &AssociationParams::default()).expect("valid views");
        assert_valid(&out, &truth);
        assert_eq!(out.len(), 3, "{out:?}");
    }

    #[test]
    fn hungarian_matches_brute_force() {
        let mut seed = 11u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (seed >> 33) as f64 / 2f64.powi(31)
        };
        for n in 1..=6 {
            for _ in 0..20 {
                let cost: Vec<Vec<f64>> =
                    (0..n).map(|_| (0..n).map(|_| next() - 0.5).collect()).collect();
                let got = hungarian(&cost);
                let total: f64 = got.iter().enumerate().map(|(i, &j)| cost[i][j]).sum();
                let mut perm: Vec<usize> = (0..n).collect();
                let mut best = f64::INFINITY;
                permutations(&mut perm, 0, &mut |p| {
                    best = best.min(p.iter().enumerate().map(|(i, &j)| cost[i][j]).sum());
                });
                assert!((total - best).abs() < 1e-9, "n={n}: {total} vs {best}");
                let mut cols = got.clone();
                cols.sort_unstable();
                assert_eq!(cols, (0..n).collect::<Vec<_>>());
            }
        }
    }

    fn permutations(p: &mut Vec<usize>, k: usize, f: &mut impl FnMut(&[usize])) {
        if k == p.len() {
            f(p);
            return;
        }
        for i in k..p.len() {
            p.swap(k, i);
            permutations(p, k + 1, f);
            p.swap(k, i);
        }
    }

    #[test]
    fn bad_inputs_are_refused() {
        let (views, _) = views_of(&prism(), &poses()[..2]);
        assert_eq!(
            associate(&views[..1], &AssociationParams::default()),
            Err(AssociationError::TooFewViews(1))
        );
        let mut bad = views.clone();
        bad[1].geometry.elevation_fov_rad = 0.0;
        assert!(matches!(
            associate(&bad, &AssociationParams::default()),
            Err(AssociationError::InvalidView { view: 1, .. })
        ));
        let mut bad = views;
        bad[0].features[0].range_m = f64::NAN;
        assert!(matches!(
            associate(&bad, &AssociationParams::default()),
            Err(AssociationError::InvalidView { view: 0, .. })
        ));
    }
}
