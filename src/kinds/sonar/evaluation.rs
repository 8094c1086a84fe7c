//! A sonar result against a synthetic scene's truth: each truth point matched to its nearest
//! estimate, the errors and the RMSE, and how many were missed or extra.

use nalgebra::Point3;
use serde_json::{Value, json};

use super::p3;
use crate::core::sonar::evaluate::match_nearest;
use crate::core::sonar::triangulate::TriangulatedPoint;
use crate::spec::Truth;

/// An estimate farther than this from a truth point does not measure it, metres: about the
/// paper's worst vertex error (27 mm), a quarter of the prism's 110 mm side.
pub const EVALUATION_RADIUS_M: f64 = 0.03;

/// Each truth point matched to its nearest estimate within [`EVALUATION_RADIUS_M`] (each
/// estimate used once, closest pairs first): error per point, RMSE over the matched, and how
/// many were missed or extra.
pub(super) fn evaluate(truth: &Truth, points: &[TriangulatedPoint]) -> Value {
    let truth_points: Vec<Point3<f64>> = truth.points_m.iter().map(|p| Point3::from(*p)).collect();
    let estimates: Vec<Point3<f64>> = points.iter().map(|p| p.position_m).collect();
    let truth_used = match_nearest(&truth_points, &estimates, EVALUATION_RADIUS_M);
    let rows: Vec<Value> = truth
        .points_m
        .iter()
        .zip(&truth_used)
        .enumerate()
        .map(|(t, (tp, m))| match m {
            Some((e, d)) => json!({"truth": t, "truth_m": tp, "point": e, "estimate_m": p3(&points[*e].position_m), "error_m": d}),
            None => json!({"truth": t, "truth_m": tp, "point": null, "estimate_m": null, "error_m": null}),
        })
        .collect();
    let errors: Vec<f64> = truth_used.iter().flatten().map(|(_, d)| *d).collect();
    let rmse = (!errors.is_empty())
        .then(|| (errors.iter().map(|d| d * d).sum::<f64>() / errors.len() as f64).sqrt());
    json!({
        "points": rows,
        "rmse_m": rmse,
        "matched": errors.len(),
        "missed": truth.points_m.len() - errors.len(),
        "extra": points.len() - errors.len(),
    })
}
