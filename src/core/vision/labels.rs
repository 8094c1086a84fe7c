//! Object labels and material attributes of the block world (layout paper eq. 7, issue 5
//! point 6): the seam where a learned classifier can later replace these rules.
//!
//! What lives here: the label index table of `elements`, the 16-bit material mask, and
//! [`label_plane`] / [`label_cuboid`] / [`materials_from_evidence`], which today are rules on
//! geometry in the metric aligned room frame (a boundary on −z is the floor, +z the ceiling,
//! x/y walls; objects by height, size and wall contact) and on stereo evidence (a region with
//! few valid disparities is `flat`, i.e. featureless, else `textured`). A classifier replaces
//! these three functions and keeps their signatures. Not here: geometry itself (`cuboids`).

use nalgebra::Vector3;

use super::align::Axis;

/// Label index table of `elements` (the 8th entry of each row).
pub const LABELS: [&str; 9] =
    ["unknown", "wall", "floor", "ceiling", "object", "table", "cabinet", "shelf", "sofa"];

/// Material attribute names in bit order of the 16-bit mask (bit 0 = wood).
pub const MATERIALS: [&str; 11] = [
    "wood", "painted", "paper", "glass", "brick", "metal", "flat", "plastic", "textured", "glossy",
    "shiny",
];

/// Tunables of the labelling rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelParams {
    /// A face region whose valid-disparity fraction is below this is `flat` (featureless).
    pub featureless_fraction: f64,
    /// An object within this distance of a wall touches it, metres (default 0.15).
    pub wall_contact_m: f64,
    /// Top heights above the floor of a table, metres (default 0.55–0.95).
    pub table_top_m: (f64, f64),
    /// An object at least this tall touching a wall is a shelf, metres (default 1.3).
    pub shelf_height_m: f64,
    /// Top heights above the floor of a sofa seat/back, metres (default 0.3–0.55).
    pub sofa_top_m: (f64, f64),
}

impl Default for LabelParams {
    fn default() -> Self {
        Self {
            featureless_fraction: 0.35,
            wall_contact_m: 0.15,
            table_top_m: (0.55, 0.95),
            shelf_height_m: 1.3,
            sofa_top_m: (0.3, 0.55),
        }
    }
}

/// Index of a label in [`LABELS`] (0 for an unknown name).
pub fn label_index(label: &str) -> u32 {
    LABELS.iter().position(|l| *l == label).unwrap_or(0) as u32
}

/// The 16-bit material mask of a list of material names (unknown names set no bit).
pub fn material_mask(materials: &[&str]) -> u32 {
    materials
        .iter()
        .filter_map(|m| MATERIALS.iter().position(|n| n == m))
        .fold(0, |mask, bit| mask | (1 << bit))
}

/// Label of a plane: boundaries by side, object faces `object`.
pub fn label_plane(axis: Axis, side: f64, boundary: bool) -> &'static str {
    match (boundary, axis) {
        (false, _) => "object",
        (true, Axis::Z) if side < 0.0 => "floor",
        (true, Axis::Z) => "ceiling",
        (true, _) => "wall",
    }
}

/// Label of an object cuboid from its extent in the room box (floor at `room_min_m.z`).
pub fn label_cuboid(
    min_m: &Vector3<f64>,
    max_m: &Vector3<f64>,
    room_min_m: &Vector3<f64>,
    room_max_m: &Vector3<f64>,
    params: &LabelParams,
) -> &'static str {
    let on_floor = (min_m.z - room_min_m.z).abs() < params.wall_contact_m;
    let top = max_m.z - room_min_m.z;
    let touches_wall = (0..2).any(|a| {
        (min_m[a] - room_min_m[a]).abs() < params.wall_contact_m
            || (room_max_m[a] - max_m[a]).abs() < params.wall_contact_m
    });
    if !on_floor {
        return "object";
    }
    if top >= params.shelf_height_m && touches_wall {
        "shelf"
    } else if (params.table_top_m.0..=params.table_top_m.1).contains(&top) && !touches_wall {
        "table"
    } else if (params.sofa_top_m.0..params.sofa_top_m.1).contains(&top) {
        "sofa"
    } else if touches_wall {
        "cabinet"
    } else {
        "object"
    }
}

/// Material attributes from stereo evidence: the fraction of a face's pixels with a valid
/// disparity.
pub fn materials_from_evidence(valid_fraction: f64, params: &LabelParams) -> Vec<&'static str> {
    if valid_fraction < params.featureless_fraction { vec!["flat"] } else { vec!["textured"] }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_name_the_obvious_cases() {
        assert_eq!(label_plane(Axis::Z, -1.0, true), "floor");
        assert_eq!(label_plane(Axis::Z, 1.0, true), "ceiling");
        assert_eq!(label_plane(Axis::X, 1.0, true), "wall");
        let (lo, hi) = (Vector3::new(-2.0, -2.0, -1.5), Vector3::new(2.0, 2.0, 1.3));
        let p = LabelParams::default();
        let table = label_cuboid(
            &Vector3::new(0.0, 0.0, -1.5),
            &Vector3::new(1.0, 0.8, -0.75),
            &lo,
            &hi,
            &p,
        );
        assert_eq!(table, "table");
        let shelf = label_cuboid(
            &Vector3::new(-2.0, 0.0, -1.5),
            &Vector3::new(-1.6, 1.0, 0.3),
            &lo,
            &hi,
            &p,
        );
        assert_eq!(shelf, "shelf");
        assert_eq!(material_mask(&["flat", "textured"]), (1 << 6) | (1 << 8));
        assert_eq!(label_index("floor"), 2);
        assert_eq!(materials_from_evidence(0.1, &p), vec!["flat"]);
    }
}
