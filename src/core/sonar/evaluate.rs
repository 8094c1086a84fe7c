//! A measurement judged against known truth (synthetic scenes): each truth point matched to its
//! nearest estimate (the job's `evaluation` block), and each correspondence judged by which
//! truth point its features are images of (the accuracy bench, `tests/bench/sonar_accuracy.rs`).
//! Pure; the truth comes from the caller (the simulator's `truth.json`).

use nalgebra::Point3;

use super::associate::Correspondence;
use super::features::Feature;

/// Each truth point's nearest estimate within `within_m`, each estimate used once, closest pairs
/// first: per truth point `Some((estimate index, distance in metres))`, or `None` when no free
/// estimate lies that close (an estimate farther away measures something else).
///
/// ```
/// use avrecon::core::sonar::evaluate::match_nearest;
/// use nalgebra::Point3;
/// let truth = [Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0)];
/// let found = [Point3::new(1.0, 0.01, 0.0)];
/// assert_eq!(match_nearest(&truth, &found, 0.05), vec![None, Some((0, 0.01))]);
/// assert_eq!(match_nearest(&truth, &found, 0.005), vec![None, None]);
/// ```
pub fn match_nearest(
    truth: &[Point3<f64>],
    estimates: &[Point3<f64>],
    within_m: f64,
) -> Vec<Option<(usize, f64)>> {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::with_capacity(truth.len() * estimates.len());
    for (t, tp) in truth.iter().enumerate() {
        for (e, p) in estimates.iter().enumerate() {
            let d = (p - tp).norm();
            if d <= within_m {
                pairs.push((d, t, e));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut matched, mut used) = (vec![None; truth.len()], vec![false; estimates.len()]);
    for (d, t, e) in pairs {
        if matched[t].is_none() && !used[e] {
            matched[t] = Some((e, d));
            used[e] = true;
        }
    }
    matched
}

/// The truth point each feature of a view is the image of: the nearest of `projections`
/// (`(row, col)` of every truth point in that view, pixels) within `radius_px`, else `None`.
pub fn label_features(
    features: &[Feature],
    projections: &[(f64, f64)],
    radius_px: f64,
) -> Vec<Option<usize>> {
    features
        .iter()
        .map(|f| {
            projections
                .iter()
                .enumerate()
                .map(|(t, &(row, col))| (t, (f.row - row).hypot(f.col - col)))
                .filter(|&(_, d)| d <= radius_px)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(t, _)| t)
        })
        .collect()
}

/// [`label_features`] for every view: `projections[view]` holds each truth point's `(row, col)`
/// there, `None` where the view has no image of it (hidden behind a face, outside the fan).
pub fn label_views(
    features: &[&[Feature]],
    projections: &[Vec<Option<(f64, f64)>>],
    radius_px: f64,
) -> Vec<Vec<Option<usize>>> {
    features
        .iter()
        .zip(projections)
        .map(|(f, p)| {
            // No image: so far away that no feature takes its label.
            let at: Vec<(f64, f64)> =
                p.iter().map(|x| x.unwrap_or((f64::INFINITY, f64::INFINITY))).collect();
            label_features(f, &at, radius_px)
        })
        .collect()
}

/// What a correspondence is, judged by its features' labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Every feature is the image of this truth point.
    Right(usize),
    /// Features of two truth points, or of one and of none.
    Wrong,
    /// No feature is the image of any truth point (a junction of the seabed and the like).
    Spurious,
}

/// [`correspondence_truth`], with a wrong correspondence told from a spurious one.
pub fn judge(c: &Correspondence, labels: &[Vec<Option<usize>>]) -> Verdict {
    match correspondence_truth(c, labels) {
        Some(t) => Verdict::Right(t),
        None if c.views.iter().all(|&member| label_of(labels, member).is_none()) => {
            Verdict::Spurious
        }
        None => Verdict::Wrong,
    }
}

/// The truth point a correspondence measures: `Some(t)` when every one of its features is
/// labelled `t` (`labels[view][feature]`, from [`label_features`]), `None` when any feature has
/// no label, another label, or names a feature that does not exist (a wrong correspondence).
pub fn correspondence_truth(c: &Correspondence, labels: &[Vec<Option<usize>>]) -> Option<usize> {
    let mut found = None;
    for &(view, feature) in &c.views {
        let label = label_of(labels, (view, feature))?;
        if found.is_some_and(|t| t != label) {
            return None;
        }
        found = Some(label);
    }
    found
}

/// The label of feature `(view, feature)`; `None` also for a feature that does not exist.
fn label_of(labels: &[Vec<Option<usize>>], (view, feature): (usize, usize)) -> Option<usize> {
    labels.get(view).and_then(|l| l.get(feature)).copied().flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(row: f64, col: f64) -> Feature {
        Feature { row, col, range_m: 0.0, azimuth_rad: 0.0 }
    }

    #[test]
    fn features_take_the_nearest_projection_within_the_radius() {
        let projections = [(10.0, 10.0), (14.0, 10.0), (50.0, 50.0)];
        let labels =
            label_features(&[at(11.0, 10.0), at(13.5, 10.5), at(30.0, 30.0)], &projections, 6.0);
        assert_eq!(labels, vec![Some(0), Some(1), None]);
    }

    #[test]
    fn a_correspondence_is_right_only_when_all_its_features_agree() {
        let labels = vec![vec![Some(0), Some(1)], vec![Some(1), None], vec![Some(0)]];
        let c = |views: &[(usize, usize)]| Correspondence { views: views.to_vec() };
        assert_eq!(correspondence_truth(&c(&[(0, 1), (1, 0)]), &labels), Some(1));
        assert_eq!(correspondence_truth(&c(&[(0, 0), (1, 0)]), &labels), None);
        assert_eq!(correspondence_truth(&c(&[(0, 0), (1, 1)]), &labels), None);
        assert_eq!(correspondence_truth(&c(&[(0, 0), (2, 0)]), &labels), Some(0));
        assert_eq!(correspondence_truth(&c(&[(0, 0), (2, 5)]), &labels), None);
    }

    #[test]
    fn a_hidden_point_labels_nothing_and_junk_pairs_are_spurious_not_wrong() {
        let features = [vec![at(10.0, 10.0), at(40.0, 40.0)], vec![at(20.0, 20.0)]];
        let slices: Vec<&[Feature]> = features.iter().map(Vec::as_slice).collect();
        let projections = vec![vec![Some((10.5, 10.0)), None], vec![Some((20.0, 21.0)), None]];
        let labels = label_views(&slices, &projections, 6.0);
        assert_eq!(labels, vec![vec![Some(0), None], vec![Some(0)]]);
        let c = |views: &[(usize, usize)]| Correspondence { views: views.to_vec() };
        assert_eq!(judge(&c(&[(0, 0), (1, 0)]), &labels), Verdict::Right(0));
        assert_eq!(judge(&c(&[(0, 1), (1, 0)]), &labels), Verdict::Wrong);
        let junk = vec![vec![None, None], vec![None]];
        assert_eq!(judge(&c(&[(0, 1), (1, 0)]), &junk), Verdict::Spurious);
    }

    #[test]
    fn nearest_matching_takes_the_closest_pairs_first() {
        let truth = [Point3::new(0.0, 0.0, 0.0), Point3::new(0.1, 0.0, 0.0)];
        let found = [Point3::new(0.06, 0.0, 0.0), Point3::new(0.09, 0.0, 0.0)];
        let m = match_nearest(&truth, &found, 1.0);
        assert_eq!(m[1].map(|x| x.0), Some(1));
        assert_eq!(m[0].map(|x| x.0), Some(0));
        assert!(match_nearest(&truth, &[], 1.0).iter().all(Option::is_none));
        assert_eq!(match_nearest(&truth, &found, 0.02)[0], None, "0.06 m is beyond 0.02 m");
    }
}
