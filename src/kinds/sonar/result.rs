//! The sonar result JSON (SPEC §4 sonar result): every view's features, the correspondences
//! across views, the triangulated points, and the evaluation against the truth when the
//! manifest carried one.

use serde_json::{Value, json};

use super::p3;
use crate::core::sonar::associate::Correspondence;
use crate::core::sonar::features::Features;
use crate::core::sonar::triangulate::TriangulatedPoint;

pub(super) fn result_json(
    features: &[Features],
    correspondences: &[Correspondence],
    points: &[TriangulatedPoint],
    evaluation: Option<Value>,
) -> Value {
    let features: Vec<Value> = features
        .iter()
        .enumerate()
        .flat_map(|(view, f)| {
            f.features.iter().enumerate().map(move |(id, x)| {
                json!({"view": view, "id": id, "row": x.row, "col": x.col, "range_m": x.range_m, "azimuth_deg": x.azimuth_rad.to_degrees()})
            })
        })
        .collect();
    let correspondences: Vec<Value> =
        correspondences.iter().map(|c| json!({"views": c.views})).collect();
    let points: Vec<Value> = points
        .iter()
        .zip(correspondences.iter())
        .map(|(p, c)| {
            json!({
                "position_m": p3(&p.position_m),
                "views": c["views"].as_array().map(|v| v.iter().filter_map(|x| x.get(0).cloned()).collect::<Vec<_>>()),
                "elevations_deg": p.elevations_rad.iter().map(|e| e.to_degrees()).collect::<Vec<_>>(),
                "residual_m": p.residual_m,
                "initial_m": p3(&p.initial_m),
                "arc_distance_m": p.arc_distance_m,
            })
        })
        .collect();
    json!({"features": features, "correspondences": correspondences, "points": points, "evaluation": evaluation})
}
