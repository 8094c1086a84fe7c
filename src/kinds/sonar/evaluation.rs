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

#[cfg(test)]
mod evaluation_tests {
    use super::*;

    fn point(x: f64, y: f64, z: f64) -> TriangulatedPoint {
        TriangulatedPoint {
            position_m: Point3::new(x, y, z),
            initial_m: Point3::new(x, y, z),
            arc_distance_m: 0.0,
            elevations_rad: vec![0.0, 0.0],
            view_residuals_m: vec![0.0, 0.0],
            residual_m: 0.0,
            iterations: 0,
        }
    }

    /// Three corners of a triangle, 0.1 m sides along x and y.
    fn truth() -> Truth {
        Truth {
            points_m: vec![[1.0, 0.0, 0.5], [1.1, 0.0, 0.5], [1.0, 0.1, 0.5]],
            ..Truth::default()
        }
    }

    fn close(v: &Value, want: f64) -> bool {
        v.as_f64().is_some_and(|v| (v - want).abs() < 1e-12)
    }

    #[test]
    fn a_point_5_mm_off_is_5_mm_off() {
        let points = [point(1.0, 0.0, 0.505), point(1.1, 0.0, 0.5), point(1.0, 0.1, 0.5)];
        let e = evaluate(&truth(), &points);
        assert_eq!((&e["matched"], &e["missed"], &e["extra"]), (&json!(3), &json!(0), &json!(0)));
        assert!(close(&e["points"][0]["error_m"], 0.005), "{e}");
        assert!(close(&e["points"][1]["error_m"], 0.0) && close(&e["points"][2]["error_m"], 0.0));
        // RMSE over three points, one 5 mm off: 5 / √3 mm.
        assert!(close(&e["rmse_m"], 0.005 / 3.0_f64.sqrt()), "{e}");
        assert_eq!(e["points"][0]["truth_m"], json!([1.0, 0.0, 0.5]));
        assert_eq!(e["points"][0]["estimate_m"], json!([1.0, 0.0, 0.505]));
    }

    #[test]
    fn a_missed_vertex_and_a_spurious_point() {
        // The third corner not measured; a point 0.3 m away from everything (a ghost pair).
        let points = [point(1.103, 0.004, 0.5), point(1.4, 0.3, 0.2), point(1.0, 0.0, 0.5)];
        let e = evaluate(&truth(), &points);
        assert_eq!((&e["matched"], &e["missed"], &e["extra"]), (&json!(2), &json!(1), &json!(1)));
        assert_eq!((&e["points"][0]["point"], &e["points"][1]["point"]), (&json!(2), &json!(0)));
        assert!(close(&e["points"][0]["error_m"], 0.0), "{e}");
        assert!(close(&e["points"][1]["error_m"], 0.005), "3-4-5 mm: {e}");
        assert_eq!(e["points"][2]["point"], Value::Null);
        assert_eq!(e["points"][2]["error_m"], Value::Null);
        // RMSE over the two matched only: √((0² + 5²) / 2) mm.
        assert!(close(&e["rmse_m"], 0.005 / 2.0_f64.sqrt()), "{e}");
    }

    #[test]
    fn an_estimate_past_the_radius_measures_nothing_and_one_estimate_serves_one_corner() {
        // 31 mm from the first corner: beyond the 30 mm radius.
        let e = evaluate(&truth(), &[point(1.0, -0.031, 0.5)]);
        assert_eq!((&e["matched"], &e["missed"], &e["extra"]), (&json!(0), &json!(3), &json!(1)));
        assert_eq!(e["rmse_m"], Value::Null);
        // 2 mm from the first corner, 98 mm from the second: only the first is measured.
        let e = evaluate(&truth(), &[point(1.002, 0.0, 0.5)]);
        assert_eq!((&e["matched"], &e["missed"]), (&json!(1), &json!(2)));
        assert!(close(&e["points"][0]["error_m"], 0.002), "{e}");
        // Two estimates near one corner: the closer is its match, the other is extra.
        let e = evaluate(&truth(), &[point(1.0, 0.0, 0.51), point(1.0, 0.0, 0.502)]);
        assert_eq!(e["points"][0]["point"], json!(1));
        assert_eq!((&e["matched"], &e["extra"]), (&json!(1), &json!(1)));
        // No estimate at all.
        let e = evaluate(&truth(), &[]);
        assert_eq!((&e["matched"], &e["missed"], &e["extra"]), (&json!(0), &json!(3), &json!(0)));
    }
}
