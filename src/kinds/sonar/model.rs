//! The sonar model (SPEC §4 glTF naming): a marker per triangulated point (`point:{i}`), the
//! object's edges between them (`edges:object`), each view's frustum (`sensor:view{k}`), and the
//! truth points when the manifest carried them (`truth:point:{i}`).

use nalgebra::Point3;
use serde_json::json;

use super::p3;
use crate::core::export::glb::{NodeId, Rgba, SceneBuilder, Shape};
use crate::core::sonar::Spherical;
use crate::core::sonar::associate::Correspondence;
use crate::core::sonar::features::Features;
use crate::core::sonar::measure::SonarView;
use crate::core::sonar::triangulate::TriangulatedPoint;
use crate::spec::Truth;

pub(super) fn model(
    views: &[SonarView],
    features: &[Features],
    correspondences: &[Correspondence],
    points: &[TriangulatedPoint],
    truth: Option<&Truth>,
) -> Result<Vec<u8>, String> {
    let err = |e: crate::core::export::glb::GlbError| e.to_string();
    let mut scene = SceneBuilder::new();
    let point_colour = Rgba::from_srgb_hex(0xE8_4A_27);
    for (i, p) in points.iter().enumerate() {
        let extras = json!({"position_m": p3(&p.position_m), "residual_m": p.residual_m,
                            "elevations_deg": p.elevations_rad.iter().map(|e| e.to_degrees()).collect::<Vec<_>>(),
                            "views": correspondences[i].views});
        scene
            .add(
                NodeId::ROOT,
                &format!("point:{i}"),
                Shape::Marker { centre_m: p3(&p.position_m), size_m: 0.008 },
                point_colour,
                extras,
            )
            .map_err(err)?;
    }
    // Object edges: two features joined by a segment in one view whose correspondences both
    // became points.
    let mut edges: Vec<[usize; 2]> = Vec::new();
    for (view, f) in features.iter().enumerate() {
        for [a, b] in &f.edges {
            let find = |feature: usize| {
                correspondences.iter().position(|c| c.views.contains(&(view, feature)))
            };
            if let (Some(pa), Some(pb)) = (find(*a), find(*b)) {
                let edge = [pa.min(pb), pa.max(pb)];
                if pa != pb && !edges.contains(&edge) {
                    edges.push(edge);
                }
            }
        }
    }
    if !edges.is_empty() {
        let segments: Vec<[[f64; 3]; 2]> = edges
            .iter()
            .map(|[a, b]| [p3(&points[*a].position_m), p3(&points[*b].position_m)])
            .collect();
        scene
            .add(
                NodeId::ROOT,
                "edges:object",
                Shape::Lines { segments_m: segments },
                Rgba::from_srgb_hex(0xF2_C1_4E),
                json!({"edges": edges}),
            )
            .map_err(err)?;
    }
    for (k, v) in views.iter().enumerate() {
        let g = &v.geometry;
        let (az0, az1) = g.azimuth_limits_rad();
        let half = g.elevation_fov_rad / 2.0;
        let corner = |az: f64, el: f64| {
            p3(&v.pose.to_world(
                &Spherical { range_m: g.range_max_m, azimuth_rad: az, elevation_rad: el }
                    .to_point(),
            ))
        };
        let corners =
            [corner(az0, -half), corner(az1, -half), corner(az1, half), corner(az0, half)];
        let extras = json!({"view": k, "position_m": p3(&Point3::from(v.pose.position_m())), "range_min_m": g.range_min_m, "range_max_m": g.range_max_m,
                            "azimuth_fov_deg": (az1 - az0).to_degrees(), "elevation_fov_deg": g.elevation_fov_rad.to_degrees()});
        scene
            .add(
                NodeId::ROOT,
                &format!("sensor:view{k}"),
                Shape::frustum(p3(&Point3::from(v.pose.position_m())), corners),
                Rgba::from_srgb_hex(0x3A_7B_D5),
                extras,
            )
            .map_err(err)?;
    }
    if let Some(t) = truth {
        for (i, p) in t.points_m.iter().enumerate() {
            scene
                .add(
                    NodeId::ROOT,
                    &format!("truth:point:{i}"),
                    Shape::Marker { centre_m: *p, size_m: 0.006 },
                    Rgba::from_srgb_hex(0x2E_B8_5C).with_alpha(0.6),
                    json!({"truth_m": p}),
                )
                .map_err(err)?;
        }
    }
    scene.to_glb().map_err(err)
}
