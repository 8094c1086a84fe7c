//! Object labels and material attributes of the block world (layout paper eq. 7, issue 5
//! point 6): the seam where a learned classifier can later replace these rules.
//!
//! What lives here: the label index table of `elements`, the 16-bit material mask, and
//! [`label_plane`] / [`label_cuboid`] / [`materials_from_evidence`], which today are rules on
//! geometry in the metric aligned room frame (a boundary on −z is the floor, +z the ceiling,
//! x/y walls; objects by height, size and wall contact) and on image and stereo evidence
//! ([`FaceEvidence`]: a region with few valid disparities, or with hardly any local contrast —
//! [`texture_map`] — is `flat`, i.e. featureless, else `textured`). A classifier replaces these
//! functions and keeps their signatures. Not here: geometry itself (`cuboids`).

use image::RgbImage;
use nalgebra::Vector3;
use rayon::prelude::*;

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
    /// A face region whose valid-disparity fraction is below this is `flat` (featureless)...
    pub featureless_fraction: f64,
    /// ...and so is one whose median local contrast ([`texture_map`]) is below this, grey levels
    /// (default 2.0: sensor noise of 1 grey level gives about 0.35);
    /// its confidence is scaled down by the ratio — a matcher can lock onto the light fall-off
    /// across a plain wall.
    pub featureless_texture: f64,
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
            featureless_texture: 2.0,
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

/// What the pixels that see a face say about it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaceEvidence {
    /// Fraction with a valid disparity.
    pub valid_fraction: f64,
    /// Median local contrast ([`texture_map`]), grey levels.
    pub texture: f64,
}

impl FaceEvidence {
    /// Whether the face looks featureless (too few matches or too little contrast).
    pub fn featureless(&self, params: &LabelParams) -> bool {
        self.valid_fraction < params.featureless_fraction
            || self.texture < params.featureless_texture
    }

    /// Factor on a face's confidence for its contrast: 1 when textured, the ratio to
    /// [`LabelParams::featureless_texture`] below it.
    pub fn contrast_factor(&self, params: &LabelParams) -> f64 {
        (self.texture / params.featureless_texture.max(1e-9)).clamp(0.0, 1.0)
    }
}

/// Material attributes from a face's evidence: `flat` when it looks featureless, else
/// `textured`.
pub fn materials_from_evidence(evidence: &FaceEvidence, params: &LabelParams) -> Vec<&'static str> {
    if evidence.featureless(params) { vec!["flat"] } else { vec!["textured"] }
}

/// Local contrast per pixel of an equirectangular image: the standard deviation of the
/// luminance (smoothed by a 3 × 3 box) in a square window around it, 2 pixels in radius per 512
/// of image width (at least 2) — about 1.4° — wrapping in azimuth and clamped at the poles. The
/// box takes sensor noise of σ = 1 grey level down to about 0.35; a smooth light fall-off across
/// a plain wall changes little within the window, texture a lot.
pub fn texture_map(image: &RgbImage) -> Vec<f32> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    if w == 0 || h == 0 {
        return Vec::new();
    }
    let luma: Vec<f64> = image
        .pixels()
        .map(|p| 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]))
        .collect();
    let wrap = |u: isize| u.rem_euclid(w as isize) as usize;
    let clamp = |v: isize| v.clamp(0, h as isize - 1) as usize;
    // Each pass fills its rows in parallel; every value is summed in the same order as one
    // pass would.
    let mut smooth = vec![0f64; w * h];
    smooth.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let v = v as isize;
        for (u, out) in row.iter_mut().enumerate() {
            let mut sum = 0.0;
            for dv in -1..=1 {
                for du in -1..=1 {
                    sum += luma[clamp(v + dv) * w + wrap(u as isize + du)];
                }
            }
            *out = sum / 9.0;
        }
    });
    // Window sums by rows then columns, of the values and their squares.
    let r = (2 * w / 512).max(2) as isize;
    let n = ((2 * r + 1) * (2 * r + 1)) as f64;
    let mut rows = vec![(0f64, 0f64); w * h];
    rows.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        for (u, out) in row.iter_mut().enumerate() {
            let (mut s1, mut s2) = (0.0, 0.0);
            for du in -r..=r {
                let x = smooth[v * w + wrap(u as isize + du)];
                s1 += x;
                s2 += x * x;
            }
            *out = (s1, s2);
        }
    });
    let mut out = vec![0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let v = v as isize;
        for (u, out) in row.iter_mut().enumerate() {
            let (mut s1, mut s2) = (0.0, 0.0);
            for dv in -r..=r {
                let (a, b) = rows[clamp(v + dv) * w + u];
                s1 += a;
                s2 += b;
            }
            let mean = s1 / n;
            *out = (s2 / n - mean * mean).max(0.0).sqrt() as f32;
        }
    });
    out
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
        let seen = |valid_fraction, texture| FaceEvidence { valid_fraction, texture };
        assert_eq!(materials_from_evidence(&seen(0.1, 10.0), &p), vec!["flat"]);
        assert_eq!(materials_from_evidence(&seen(0.9, 0.6), &p), vec!["flat"]);
        assert_eq!(materials_from_evidence(&seen(0.9, 10.0), &p), vec!["textured"]);
    }

    #[test]
    fn texture_sees_edges_not_noise_or_gradients() {
        // A smooth ramp of 0.2 grey levels per pixel with ±1 noise, and a checkerboard.
        let mut seed = 1u32;
        let mut noise = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 24) as f32 / 128.0 - 1.0
        };
        let ramp = RgbImage::from_fn(64, 32, |u, _| {
            let g = (100.0 + 0.2 * u as f32 + noise()).round() as u8;
            image::Rgb([g, g, g])
        });
        let board = RgbImage::from_fn(64, 32, |u, v| {
            let g = if (u / 4 + v / 4) % 2 == 0 { 90 } else { 130 };
            image::Rgb([g, g, g])
        });
        let mean = |t: Vec<f32>| t.iter().sum::<f32>() / t.len() as f32;
        let (plain, textured) = (mean(texture_map(&ramp)), mean(texture_map(&board)));
        assert!(plain < 1.0, "plain {plain}");
        assert!(textured > 5.0, "textured {textured}");
    }
}
