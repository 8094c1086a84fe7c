//! The sonar scene file: serde types, their defaults and their validation. The format is
//! described in the parent module's doc; here live only the types and the checks that every
//! number is usable before anything is rendered. Nothing here casts rays or draws pixels.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::SynthError;
use crate::core::geometry::pose::rotation_from_ypr_deg;
use crate::core::sonar::SonarGeometry;
pub use crate::spec::{PoseSpec, RotationSpec};

/// Largest image a scene may ask for (rows × beams), so a typo cannot exhaust memory.
pub const MAX_PIXELS_PER_FRAME: usize = 1 << 24;
/// Largest number of sub-rays per frame (beams × azimuth rays × elevation rays).
pub const MAX_RAYS_PER_FRAME: usize = 1 << 27;
/// Largest number of views in one scene.
pub const MAX_VIEWS: usize = 64;
/// Largest number of mesh triangles over all objects.
pub const MAX_TRIANGLES: usize = 1 << 21;

/// A whole synthetic sonar scene: sensor, objects, views, noise, rendering and truth options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SonarScene {
    /// Free label, copied into the manifest's `name`.
    #[serde(default)]
    pub name: Option<String>,
    pub sensor: SensorParams,
    pub objects: Vec<ObjectSpec>,
    pub views: Vec<ViewSpec>,
    /// The vertical axis the target turns about in views with `turntable_yaw_deg`.
    #[serde(default)]
    pub turntable: Option<TurntableSpec>,
    #[serde(default)]
    pub noise: NoiseParams,
    #[serde(default)]
    pub render: RenderParams,
    #[serde(default)]
    pub truth: TruthSpec,
}

/// The sonar head: imaging geometry, propagation losses, gain and output bit depth.
///
/// `Default` is an ARIS Explorer 3000 (paper Table I) over 0.5–5 m with 512 range bins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorParams {
    /// Near edge of the first range bin, metres.
    pub range_min_m: f64,
    /// Far edge of the last range bin, metres.
    pub range_max_m: f64,
    /// Number of range bins (image rows).
    pub rows: usize,
    /// Number of beams (image columns).
    pub beams: usize,
    /// Azimuth field of view between the first and the last beam centre, degrees.
    pub azimuth_fov_deg: f64,
    /// Full elevation aperture, degrees (symmetric about the x–y plane of the sonar).
    pub elevation_fov_deg: f64,
    /// One azimuth per beam, degrees, strictly increasing; overrides the uniform spacing.
    #[serde(default)]
    pub beam_azimuths_deg: Option<Vec<f64>>,
    /// Width of one beam in azimuth, degrees; default: the spacing of neighbouring beams.
    #[serde(default)]
    pub beam_width_deg: Option<f64>,
    /// One-way absorption of sound in water, dB per metre (applied twice: out and back).
    #[serde(default = "default_absorption_db_per_m")]
    pub absorption_db_per_m: f64,
    /// Two-way spherical spreading: intensity falls as `(1 m / r)^4`. Off: no spreading loss
    /// (as after a perfect time-varying gain).
    #[serde(default = "default_true")]
    pub spherical_spreading: bool,
    /// Transmitted intensity relative to the unit the gain is calibrated for, dB.
    #[serde(default)]
    pub source_level_db: f64,
    /// Receiver gain applied to the echo intensity before noise and clamping, dB.
    #[serde(default = "default_gain_db")]
    pub gain_db: f64,
    /// Bits per pixel of the output frames: 8 or 16.
    #[serde(default = "default_bit_depth")]
    pub bit_depth: u8,
}

fn default_absorption_db_per_m() -> f64 {
    // Fresh water near 20 °C at 3 MHz: about 0.2 dB/m per MHz² (pure-water viscous term).
    1.8
}
fn default_true() -> bool {
    true
}
fn default_gain_db() -> f64 {
    30.0
}
fn default_bit_depth() -> u8 {
    16
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            range_min_m: 0.5,
            range_max_m: 5.0,
            rows: 512,
            beams: 128,
            azimuth_fov_deg: 32.0,
            elevation_fov_deg: 14.0,
            beam_azimuths_deg: None,
            beam_width_deg: None,
            absorption_db_per_m: default_absorption_db_per_m(),
            spherical_spreading: true,
            source_level_db: 0.0,
            gain_db: default_gain_db(),
            bit_depth: default_bit_depth(),
        }
    }
}

impl SensorParams {
    /// The imaging geometry of the frames (uniform beams unless `beam_azimuths_deg` is given).
    pub fn geometry(&self) -> SonarGeometry {
        let mut g = SonarGeometry::uniform(
            self.range_min_m,
            self.range_max_m,
            self.rows,
            self.beams,
            self.azimuth_fov_deg.to_radians(),
            self.elevation_fov_deg.to_radians(),
        );
        if let Some(az) = &self.beam_azimuths_deg {
            g.beam_azimuths_rad = az.iter().map(|a| a.to_radians()).collect();
        }
        g
    }
}

/// The same sonar seen from the target's frame after the target turned by `yaw_deg` about the
/// vertical axis through `centre_m`: turning the target by ψ equals turning the sonar by −ψ
/// about that axis. Keeps the spelling of the rotation (ypr stays ypr); a rotation given in
/// neither or both spellings is left as it is (its pose is refused where it is read).
pub fn after_target_turn(pose: &PoseSpec, yaw_deg: f64, centre_m: [f64; 2]) -> PoseSpec {
    let back = rotation_from_ypr_deg([-yaw_deg, 0.0, 0.0]);
    let c = Vector3::new(centre_m[0], centre_m[1], 0.0);
    let p = c + back * (Vector3::from(pose.position_m) - c);
    let rotation = match (pose.rotation.ypr_deg, pose.rotation.quaternion_wxyz) {
        (Some([y, pi, r]), None) => RotationSpec::from_ypr_deg([y - yaw_deg, pi, r]),
        (None, Some([w, x, y, z])) => {
            let q = nalgebra::Quaternion::new(w, x, y, z);
            let turned = UnitQuaternion::from_rotation_matrix(&back).into_inner() * q;
            RotationSpec::from_quaternion_wxyz([turned.w, turned.i, turned.j, turned.k])
        }
        _ => pose.rotation,
    };
    PoseSpec { position_m: [p.x, p.y, p.z], rotation }
}

/// One frame to render: where the sonar is and how far the target is turned.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSpec {
    /// Sonar pose in the world (tank) frame.
    pub pose: PoseSpec,
    /// Yaw of the target on the turntable for this view, degrees (counter-clockwise seen from
    /// above). Every object but the seabed turns.
    #[serde(default)]
    pub turntable_yaw_deg: f64,
}

/// The turntable axis: the vertical line through `centre_m` (world x, y).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurntableSpec {
    pub centre_m: [f64; 2],
}

/// The objects of a scene, tagged by `"type"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ObjectSpec {
    Prism(PrismSpec),
    Cube(CubeSpec),
    Tetrahedron(TetrahedronSpec),
    Seabed(SeabedSpec),
    Mesh(MeshSpec),
}

/// Upright prism on an equilateral triangle (the paper's target: side 110 mm, height 220 mm).
/// At yaw 0 one corner points along +x.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrismSpec {
    /// Centre of the bottom triangle, metres.
    pub position_m: [f64; 3],
    /// Turn about the vertical axis through `position_m`, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    #[serde(default = "default_prism_side_m")]
    pub side_m: f64,
    #[serde(default = "default_prism_height_m")]
    pub height_m: f64,
    /// Backscatter strength, 1 = the reference; default 1.
    #[serde(default)]
    pub reflectivity: Option<f64>,
}

fn default_prism_side_m() -> f64 {
    0.110
}
fn default_prism_height_m() -> f64 {
    0.220
}

/// Cube of edge `size_m`; `position_m` is the centre of its bottom face before `rotation`,
/// which turns it about that point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CubeSpec {
    pub position_m: [f64; 3],
    pub size_m: f64,
    #[serde(default)]
    pub rotation: Option<RotationSpec>,
    #[serde(default)]
    pub reflectivity: Option<f64>,
}

/// Regular tetrahedron of edge `edge_m` standing on a face; `position_m` is the centre of that
/// face before `rotation`, which turns it about that point. One base corner points along +x.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TetrahedronSpec {
    pub position_m: [f64; 3],
    pub edge_m: f64,
    #[serde(default)]
    pub rotation: Option<RotationSpec>,
    #[serde(default)]
    pub reflectivity: Option<f64>,
}

/// The horizontal plane `z = z_m`, unbounded or limited to an x–y rectangle. Never turns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeabedSpec {
    pub z_m: f64,
    #[serde(default)]
    pub extent: Option<ExtentSpec>,
    /// Default 0.8: sediment returns a little less than the targets.
    #[serde(default)]
    pub reflectivity: Option<f64>,
}

/// An axis-aligned rectangle in world x, y.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtentSpec {
    pub min_m: [f64; 2],
    pub max_m: [f64; 2],
}

/// Triangle mesh in its own frame, placed by `rotation` then `position_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSpec {
    pub vertices_m: Vec<[f64; 3]>,
    /// Vertex indices, three per triangle.
    pub triangles: Vec<[usize; 3]>,
    #[serde(default)]
    pub position_m: Option<[f64; 3]>,
    #[serde(default)]
    pub rotation: Option<RotationSpec>,
    #[serde(default)]
    pub reflectivity: Option<f64>,
}

/// Speckle and background noise, seeded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseParams {
    /// Seed of every random number of the render (ray jitter and noise).
    pub seed: u64,
    /// Multiply each pixel's echo by unit-mean gamma speckle.
    pub speckle: bool,
    /// Number of looks L of the gamma speckle (shape L, mean 1, std 1/√L); 1 = exponential,
    /// fully developed speckle. Must be > 0.
    pub speckle_looks: f64,
    /// Mean of the additive Rayleigh background noise, in output units (0–1 of full scale).
    pub background_level: f64,
}

impl Default for NoiseParams {
    fn default() -> Self {
        Self { seed: 1, speckle: true, speckle_looks: 4.0, background_level: 0.03 }
    }
}

/// How finely each beam is sampled and how surfaces return sound.
///
/// A sub-ray hitting a surface at incidence angle α (between the ray and the surface normal)
/// returns `reflectivity · ((1 − specular_weight) · cos^diffuse_exponent α + specular_weight ·
/// cos^specular_exponent α)`. Rays are spread uniformly in angle, so the number of rays landing
/// on a patch already carries one factor cos α (its projected area); `diffuse_exponent = 1`
/// therefore gives Lambert's law for backscatter (∝ cos²α per unit area).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderParams {
    /// Sub-rays across the elevation aperture, per azimuth sub-ray.
    pub elevation_rays: usize,
    /// Sub-rays across one beam's width.
    pub azimuth_rays: usize,
    /// Stratified jitter of the sub-rays within their cells (seeded); off: cell centres.
    pub jitter: bool,
    /// Exponent of the diffuse term (dimensionless).
    pub diffuse_exponent: f64,
    /// Share of the specular term, 0–1.
    pub specular_weight: f64,
    /// Exponent of the specular term; larger is a narrower glint around normal incidence.
    pub specular_exponent: f64,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            elevation_rays: 512,
            azimuth_rays: 3,
            jitter: true,
            diffuse_exponent: 1.0,
            specular_weight: 0.3,
            specular_exponent: 40.0,
        }
    }
}

/// Which points `truth.json` reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TruthSpec {
    pub points: TruthPoints,
    /// Indices into `objects` to report; default every object that has corners.
    pub objects: Option<Vec<usize>>,
}

impl Default for TruthSpec {
    fn default() -> Self {
        Self { points: TruthPoints::Vertices, objects: None }
    }
}

/// `vertices`: every corner; `top_vertices`: the corners at each object's greatest height
/// (for the prism, the three of the paper's Table II).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TruthPoints {
    Vertices,
    TopVertices,
}

impl SonarScene {
    /// Parse and validate a scene file.
    ///
    /// # Errors
    /// [`SynthError::Parse`] for malformed JSON, unknown fields (named in the message) or wrong
    /// types; [`SynthError::Invalid`] naming the JSON pointer of an unusable value.
    pub fn from_json(text: &str) -> Result<Self, SynthError> {
        let scene: SonarScene = serde_json::from_str(text)?;
        scene.validate()?;
        Ok(scene)
    }

    /// Check every value before rendering.
    ///
    /// # Errors
    /// [`SynthError::Invalid`] with the JSON pointer of the first bad field.
    pub fn validate(&self) -> Result<(), SynthError> {
        self.validate_sensor()?;
        self.validate_objects()?;
        if self.views.is_empty() || self.views.len() > MAX_VIEWS {
            return Err(invalid("/views", format!("need 1 to {MAX_VIEWS} views")));
        }
        for (k, v) in self.views.iter().enumerate() {
            v.pose.pose().map_err(|e| invalid(&format!("/views/{k}/pose"), e.to_string()))?;
            finite(&format!("/views/{k}/turntable_yaw_deg"), v.turntable_yaw_deg)?;
        }
        if let Some(t) = &self.turntable {
            for (i, c) in t.centre_m.iter().enumerate() {
                finite(&format!("/turntable/centre_m/{i}"), *c)?;
            }
        }
        let n = &self.noise;
        if !(n.speckle_looks.is_finite() && n.speckle_looks > 0.0) {
            return Err(invalid("/noise/speckle_looks", "must be a number > 0".into()));
        }
        if !(n.background_level.is_finite() && n.background_level >= 0.0) {
            return Err(invalid("/noise/background_level", "must be a number ≥ 0".into()));
        }
        self.validate_render()?;
        if let Some(list) = &self.truth.objects {
            for (i, &o) in list.iter().enumerate() {
                if o >= self.objects.len() {
                    return Err(invalid(
                        &format!("/truth/objects/{i}"),
                        format!("object {o} does not exist ({} objects)", self.objects.len()),
                    ));
                }
            }
        }
        Ok(())
    }

    fn validate_sensor(&self) -> Result<(), SynthError> {
        let s = &self.sensor;
        finite("/sensor/range_min_m", s.range_min_m)?;
        finite("/sensor/range_max_m", s.range_max_m)?;
        if s.range_min_m < 0.0 {
            return Err(invalid("/sensor/range_min_m", "must be ≥ 0".into()));
        }
        if s.range_max_m <= s.range_min_m {
            return Err(invalid("/sensor/range_max_m", "must exceed range_min_m".into()));
        }
        if s.rows == 0 || s.beams == 0 || s.rows.saturating_mul(s.beams) > MAX_PIXELS_PER_FRAME {
            return Err(invalid(
                "/sensor/rows",
                format!("rows and beams must be ≥ 1 with rows × beams ≤ {MAX_PIXELS_PER_FRAME}"),
            ));
        }
        if !(s.azimuth_fov_deg.is_finite() && s.azimuth_fov_deg > 0.0 && s.azimuth_fov_deg < 180.0)
        {
            return Err(invalid("/sensor/azimuth_fov_deg", "must lie in (0, 180)".into()));
        }
        let e = s.elevation_fov_deg;
        if !(e.is_finite() && e > 0.0 && e < 180.0) {
            return Err(invalid("/sensor/elevation_fov_deg", "must lie in (0, 180)".into()));
        }
        if let Some(az) = &s.beam_azimuths_deg {
            if az.len() != s.beams {
                return Err(invalid(
                    "/sensor/beam_azimuths_deg",
                    format!("has {} entries for {} beams", az.len(), s.beams),
                ));
            }
            for (j, a) in az.iter().enumerate() {
                if !(a.is_finite() && a.abs() < 90.0) {
                    return Err(invalid(
                        &format!("/sensor/beam_azimuths_deg/{j}"),
                        "must lie in (−90, 90)".into(),
                    ));
                }
                if j > 0 && *a <= az[j - 1] {
                    return Err(invalid(
                        &format!("/sensor/beam_azimuths_deg/{j}"),
                        "beam azimuths must increase strictly".into(),
                    ));
                }
            }
        }
        if let Some(w) = s.beam_width_deg
            && !(w.is_finite() && w > 0.0 && w < 90.0)
        {
            return Err(invalid("/sensor/beam_width_deg", "must lie in (0, 90)".into()));
        }
        if !(s.absorption_db_per_m.is_finite() && s.absorption_db_per_m >= 0.0) {
            return Err(invalid("/sensor/absorption_db_per_m", "must be a number ≥ 0".into()));
        }
        finite("/sensor/source_level_db", s.source_level_db)?;
        finite("/sensor/gain_db", s.gain_db)?;
        if s.bit_depth != 8 && s.bit_depth != 16 {
            return Err(invalid("/sensor/bit_depth", "must be 8 or 16".into()));
        }
        Ok(())
    }

    fn validate_objects(&self) -> Result<(), SynthError> {
        let mut triangles = 0usize;
        for (i, o) in self.objects.iter().enumerate() {
            let at = |f: &str| format!("/objects/{i}/{f}");
            let (position, rotation, reflectivity) = match o {
                ObjectSpec::Prism(p) => {
                    positive(&at("side_m"), p.side_m)?;
                    positive(&at("height_m"), p.height_m)?;
                    finite(&at("yaw_deg"), p.yaw_deg)?;
                    (Some(p.position_m), None, p.reflectivity)
                }
                ObjectSpec::Cube(c) => {
                    positive(&at("size_m"), c.size_m)?;
                    (Some(c.position_m), c.rotation, c.reflectivity)
                }
                ObjectSpec::Tetrahedron(t) => {
                    positive(&at("edge_m"), t.edge_m)?;
                    (Some(t.position_m), t.rotation, t.reflectivity)
                }
                ObjectSpec::Seabed(s) => {
                    finite(&at("z_m"), s.z_m)?;
                    if let Some(e) = &s.extent {
                        for k in 0..2 {
                            finite(&at(&format!("extent/min_m/{k}")), e.min_m[k])?;
                            finite(&at(&format!("extent/max_m/{k}")), e.max_m[k])?;
                            if e.max_m[k] <= e.min_m[k] {
                                return Err(invalid(
                                    &at(&format!("extent/max_m/{k}")),
                                    "must exceed min_m".into(),
                                ));
                            }
                        }
                    }
                    (None, None, s.reflectivity)
                }
                ObjectSpec::Mesh(m) => {
                    if m.triangles.is_empty() {
                        return Err(invalid(&at("triangles"), "needs at least one".into()));
                    }
                    triangles = triangles.saturating_add(m.triangles.len());
                    for (k, v) in m.vertices_m.iter().enumerate() {
                        for (c, x) in v.iter().enumerate() {
                            finite(&at(&format!("vertices_m/{k}/{c}")), *x)?;
                        }
                    }
                    for (k, t) in m.triangles.iter().enumerate() {
                        for (c, &idx) in t.iter().enumerate() {
                            if idx >= m.vertices_m.len() {
                                return Err(invalid(
                                    &at(&format!("triangles/{k}/{c}")),
                                    format!(
                                        "vertex {idx} does not exist ({} vertices)",
                                        m.vertices_m.len()
                                    ),
                                ));
                            }
                        }
                    }
                    (m.position_m, m.rotation, m.reflectivity)
                }
            };
            if let Some(p) = position {
                for (c, x) in p.iter().enumerate() {
                    finite(&at(&format!("position_m/{c}")), *x)?;
                }
            }
            if let Some(r) = rotation {
                r.rotation().map_err(|e| invalid(&at("rotation"), e.to_string()))?;
            }
            if let Some(r) = reflectivity
                && !(r.is_finite() && r >= 0.0)
            {
                return Err(invalid(&at("reflectivity"), "must be a number ≥ 0".into()));
            }
        }
        if triangles > MAX_TRIANGLES {
            return Err(invalid("/objects", format!("more than {MAX_TRIANGLES} mesh triangles")));
        }
        Ok(())
    }

    fn validate_render(&self) -> Result<(), SynthError> {
        let r = &self.render;
        if r.elevation_rays == 0 || r.azimuth_rays == 0 {
            return Err(invalid("/render/elevation_rays", "sub-ray counts must be ≥ 1".into()));
        }
        let rays =
            self.sensor.beams.saturating_mul(r.elevation_rays).saturating_mul(r.azimuth_rays);
        if rays > MAX_RAYS_PER_FRAME {
            return Err(invalid(
                "/render/elevation_rays",
                format!("beams × elevation_rays × azimuth_rays exceeds {MAX_RAYS_PER_FRAME}"),
            ));
        }
        for (name, v) in
            [("diffuse_exponent", r.diffuse_exponent), ("specular_exponent", r.specular_exponent)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(&format!("/render/{name}"), "must be a number ≥ 0".into()));
            }
        }
        if !(r.specular_weight.is_finite() && (0.0..=1.0).contains(&r.specular_weight)) {
            return Err(invalid("/render/specular_weight", "must lie in [0, 1]".into()));
        }
        Ok(())
    }
}

fn invalid(field: &str, message: String) -> SynthError {
    SynthError::Invalid { field: field.to_string(), message }
}

fn finite(field: &str, v: f64) -> Result<(), SynthError> {
    if v.is_finite() { Ok(()) } else { Err(invalid(field, "must be a finite number".into())) }
}

fn positive(field: &str, v: f64) -> Result<(), SynthError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, "must be a number > 0".into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn minimal() -> serde_json::Value {
        serde_json::json!({
            "sensor": { "range_min_m": 1.0, "range_max_m": 2.0, "rows": 64, "beams": 16,
                        "azimuth_fov_deg": 30.0, "elevation_fov_deg": 14.0 },
            "objects": [ { "type": "prism", "position_m": [0.0, 1.5, -0.5] } ],
            "views": [ { "pose": { "position_m": [0, 0, 0], "rotation": { "ypr_deg": [0, 0, 0] } } } ]
        })
    }

    #[test]
    fn minimal_scene_parses_with_defaults() {
        let s = SonarScene::from_json(&minimal().to_string()).expect("valid");
        assert_eq!(s.noise, NoiseParams::default());
        assert_eq!(s.render, RenderParams::default());
        assert_eq!(s.sensor.bit_depth, 16);
        match &s.objects[0] {
            ObjectSpec::Prism(p) => assert_eq!((p.side_m, p.height_m), (0.110, 0.220)),
            other => panic!("parsed as {other:?}"),
        }
    }

    #[test]
    fn unknown_fields_are_refused_by_name_at_every_level() {
        let mut top = minimal();
        top["lighting"] = serde_json::json!(1);
        let mut sensor = minimal();
        sensor["sensor"]["frequency_hz"] = serde_json::json!(3e6);
        let mut object = minimal();
        object["objects"][0]["colour"] = serde_json::json!("red");
        let mut noise = minimal();
        noise["noise"] = serde_json::json!({ "seeed": 3 });
        for (scene, name) in
            [(top, "lighting"), (sensor, "frequency_hz"), (object, "colour"), (noise, "seeed")]
        {
            let err = SonarScene::from_json(&scene.to_string()).expect_err("unknown field");
            assert!(matches!(err, SynthError::Parse(_)), "{err:?}");
            assert!(err.to_string().contains(&format!("unknown field `{name}`")), "{err}");
        }
    }

    #[test]
    fn bad_values_name_their_json_pointer() {
        type Edit = fn(&mut serde_json::Value);
        let cases: Vec<(Edit, &str)> = vec![
            (|s| s["sensor"]["range_max_m"] = 0.5.into(), "/sensor/range_max_m"),
            (|s| s["sensor"]["bit_depth"] = 12.into(), "/sensor/bit_depth"),
            (
                |s| s["sensor"]["beam_azimuths_deg"] = serde_json::json!([0.0]),
                "/sensor/beam_azimuths_deg",
            ),
            (|s| s["objects"][0]["side_m"] = (-1.0).into(), "/objects/0/side_m"),
            (
                |s| {
                    s["objects"] = serde_json::json!([{ "type": "mesh",
                        "vertices_m": [[0,0,0],[1,0,0],[0,1,0]], "triangles": [[0,1,3]] }])
                },
                "/objects/0/triangles/0/2",
            ),
            (
                |s| {
                    s["views"][0]["pose"]["rotation"] =
                        serde_json::json!({"quaternion_wxyz": [0,0,0,0]})
                },
                "/views/0/pose",
            ),
            (|s| s["views"] = serde_json::json!([]), "/views"),
            (|s| s["noise"] = serde_json::json!({"speckle_looks": 0.0}), "/noise/speckle_looks"),
            (|s| s["truth"] = serde_json::json!({"objects": [4]}), "/truth/objects/0"),
        ];
        for (edit, field) in cases {
            let mut s = minimal();
            edit(&mut s);
            match SonarScene::from_json(&s.to_string()) {
                Err(SynthError::Invalid { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }

    #[test]
    fn turning_the_target_equals_turning_the_sonar_back() {
        let pose = PoseSpec {
            position_m: [0.3, -1.0, 0.8],
            rotation: RotationSpec::from_ypr_deg([-40.0, -25.0, 3.0]),
        };
        let q = pose.pose().expect("pose").world_from_sensor.rotation.into_inner();
        let as_quat =
            PoseSpec { rotation: RotationSpec::from_quaternion_wxyz([q.w, q.i, q.j, q.k]), ..pose };
        let (psi, c) = (35.0, [0.5, 0.2]);
        let turn = rotation_from_ypr_deg([psi, 0.0, 0.0]);
        let cv = Vector3::new(c[0], c[1], 0.0);
        // A target point and its position after the turn.
        let p = nalgebra::Point3::new(0.55, 0.25, 0.1);
        let p_turned = nalgebra::Point3::from(cv + turn * (p.coords - cv));
        let seen = pose.pose().expect("pose").to_sensor(&p_turned);
        for spec in [pose, as_quat] {
            let eq = after_target_turn(&spec, psi, c).pose().expect("pose");
            assert!((eq.to_sensor(&p) - seen).norm() < 1e-12);
        }
    }
}
