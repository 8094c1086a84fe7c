//! The sonar result JSON (SPEC §4 sonar result): what each view held (`views`: its features and
//! region of interest, and why nothing was found when nothing was), every view's features, the
//! correspondences across views, the triangulated points, and the evaluation against the truth
//! when the manifest carried one.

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
    let views: Vec<Value> =
        features.iter().enumerate().map(|(view, f)| view_json(view, f)).collect();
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
    json!({"views": views, "features": features, "correspondences": correspondences, "points": points, "evaluation": evaluation})
}

/// One view's summary: how many features, the share of the fan its region of interest covers,
/// the ROI's threshold, and — when it has no feature — why, read off that region: none at all
/// (nothing stood out of the background), most of the fan (the region grew over the speckle:
/// no target brighter than the background), or a region whose outline had no corner.
fn view_json(view: usize, f: &Features) -> Value {
    let inside = f.roi_mask.iter().filter(|&&m| m).count();
    let roi_fraction =
        if f.roi_mask.is_empty() { 0.0 } else { inside as f64 / f.roi_mask.len() as f64 };
    let reason = match (f.features.len(), inside) {
        (n, _) if n > 0 => None,
        (_, 0) => Some("no-region: nothing in the frame stands out of the background"),
        _ if roi_fraction > 0.5 => Some(
            "region-is-speckle: the region of interest grew over most of the fan; no target is brighter than the background",
        ),
        _ => Some(
            "no-corner: a region stands out, but its outline has no corner to use as a feature",
        ),
    };
    json!({"view": view, "features": f.features.len(), "roi_fraction": roi_fraction,
           "roi_threshold": f.roi_threshold, "no_feature_reason": reason})
}
