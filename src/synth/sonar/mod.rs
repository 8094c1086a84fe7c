//! Seeded simulator of a forward-looking imaging sonar ("acoustic camera", ARIS/DIDSON): renders
//! polar frames of primitives and meshes seen from one or more views, and the sonar job manifest
//! (SPEC §3) and truth (SPEC §5) that go with them. It returns bytes; writing them into a folder
//! is the CLI's business (`avrecon synth sonar --scene S.json --out DIR`), as is any measurement.
//!
//! # Imaging model (paper §II)
//! For each beam (image column) the renderer casts `azimuth_rays × elevation_rays` sub-rays
//! from the sonar origin, spread evenly (with seeded stratified jitter) over the beam width in
//! azimuth and over the whole elevation aperture. Each sub-ray stops at its first surface —
//! whatever lies behind it gets nothing, which makes the acoustic shadow. The echo of a hit at
//! range `r` and incidence `α` (between the ray and the surface normal) is
//!
//! `w · ρ · ((1 − k_s) cos^n α + k_s cos^m α) · (1 m / r)^4 · 10^(−2 a r / 10)`
//!
//! with `w = 1 / (azimuth_rays · elevation_rays)`, reflectivity `ρ`, the diffuse and specular
//! terms of [`RenderParams`] (ray density supplies one more `cos α`, so `n = 1` is Lambert's law
//! for backscatter), two-way spherical spreading and two-way absorption `a` dB/m. It is added
//! to the pixel of the hit's range bin in that beam, so hits at the same range and beam but
//! different elevations sum into one pixel (elevation collapse, paper Fig. 4). The frame is
//! then multiplied by `10^((source_level_db + gain_db) / 10)`, by unit-mean gamma speckle with
//! `speckle_looks` looks (each pixel its own draw), gets additive Rayleigh background noise of
//! mean `background_level`, is clamped to `[0, 1]` and quantised to `bit_depth` bits.
//! All intensities are linear; dB means `10 log10` of intensity.
//!
//! Randomness is a xoshiro256++ generator seeded by SplitMix64 (`noise.rs`, no dependency),
//! with one stream per (view, beam) for the ray jitter and one per view for the noise, so the
//! same scene and seed give the same bytes on any number of threads.
//!
//! # Scene format (JSON, unknown fields refused by name)
//! ```json
//! {
//!   "name": "optional label",
//!   "sensor": { "range_min_m": 1.0, "range_max_m": 2.0, "rows": 512, "beams": 128,
//!               "azimuth_fov_deg": 32.0, "elevation_fov_deg": 14.0,
//!               "beam_azimuths_deg": null, "beam_width_deg": null,
//!               "absorption_db_per_m": 1.8, "spherical_spreading": true,
//!               "source_level_db": 0.0, "gain_db": 30.0, "bit_depth": 16 },
//!   "objects": [
//!     { "type": "prism", "position_m": [1.5, 1.5, 0.0], "yaw_deg": 0.0,
//!       "side_m": 0.110, "height_m": 0.220, "reflectivity": 1.0 },
//!     { "type": "cube", "position_m": [x, y, z], "size_m": 0.2, "rotation": { "ypr_deg": [30, 0, 0] } },
//!     { "type": "tetrahedron", "position_m": [x, y, z], "edge_m": 0.25 },
//!     { "type": "seabed", "z_m": 0.0, "extent": { "min_m": [0, 0], "max_m": [3, 3] }, "reflectivity": 0.8 },
//!     { "type": "mesh", "vertices_m": [[x, y, z], …], "triangles": [[0, 1, 2], …],
//!       "position_m": [x, y, z], "rotation": { "quaternion_wxyz": [1, 0, 0, 0] } }
//!   ],
//!   "turntable": { "centre_m": [1.5, 1.5] },
//!   "views": [ { "pose": { "position_m": [0.67, 0.67, 0.79], "rotation": { "ypr_deg": [-45, -30, 0] } },
//!                "turntable_yaw_deg": 0.0 } ],
//!   "noise": { "seed": 1, "speckle": true, "speckle_looks": 4.0, "background_level": 0.03 },
//!   "render": { "elevation_rays": 512, "azimuth_rays": 3, "jitter": true,
//!               "diffuse_exponent": 1.0, "specular_weight": 0.3, "specular_exponent": 40.0 },
//!   "truth": { "points": "vertices", "objects": null }
//! }
//! ```
//! - `sensor` (see [`SensorParams`]): the first six fields are required; uniform beams follow
//!   SPEC §3 unless `beam_azimuths_deg` gives one azimuth per beam.
//! - Solids stand on the point `position_m` (centre of their base face) and turn about it; the
//!   prism has only a yaw (one corner along +x at yaw 0), cube and tetrahedron an optional
//!   `rotation`, the mesh is placed by `rotation` then `position_m`. Reflectivity defaults to 1
//!   (seabed 0.8). Surfaces are two-sided.
//! - Views are sonar poses `world_from_sensor` in SPEC §1 form (sonar frame +y boresight, +x
//!   right, +z up). `turntable_yaw_deg` turns every object but the seabed about the vertical
//!   axis through `turntable.centre_m` (default: the mean x, y of the solids' corners), as in
//!   the paper's experiment. The manifest then gives, for that frame, the equivalent sonar pose
//!   in the frame of the unturned target (turning the target by ψ = turning the sonar by −ψ),
//!   which is also the frame of the truth.
//! - `noise`, `render` and `truth` are optional ([`NoiseParams`], [`RenderParams`],
//!   [`TruthSpec`]); noise-free is `"noise": { "speckle": false, "background_level": 0 }`.
//!
//! # Output
//! [`render`] returns a [`SonarCapture`]; [`files`] turns it into `frame_{k}.png` (grey, 8 or
//! 16 bit, row = range bin with row 0 nearest, column = beam with column 0 the most negative
//! azimuth), `manifest.json` (a sonar job manifest, SPEC §3, whose `truth` is the truth) and
//! `truth.json`: `{"points_m": [[x, y, z], …], "edges": [[i, j], …], "objects": [{"object",
//! "type", "points"}], "views": [{"frame", "points": [{"row", "col", "range_m",
//! "azimuth_deg", "elevation_deg", "in_fan", "visible"}]}]}` — the corners a measurement should
//! recover, the object edges between them, and where each lands in each frame (fractional row
//! and column per [`SonarGeometry`]; `visible` when no surface lies between the sonar and the
//! point, so that a feature can be its image).

mod raycast;
mod scene;
mod shapes;

use nalgebra::Vector3;
use rayon::prelude::*;
use serde_json::{Value, json};

pub use scene::{
    CubeSpec, ExtentSpec, MAX_PIXELS_PER_FRAME, MAX_RAYS_PER_FRAME, MAX_TRIANGLES, MAX_VIEWS,
    MeshSpec, NoiseParams, ObjectSpec, PoseSpec, PrismSpec, RenderParams, RotationSpec, SeabedSpec,
    SensorParams, SonarScene, TetrahedronSpec, TruthPoints, TruthSpec, TurntableSpec, ViewSpec,
};

use crate::core::geometry::{Pose, pose::rotation_from_ypr_deg};
use crate::core::sonar::{PolarImage, SonarGeometry, Spherical};
use crate::synth::rng::Rng;
use raycast::{Tracer, Triangle};
use shapes::Shape;

/// Why a scene cannot be rendered or a capture cannot be encoded.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// Not JSON, wrong types, missing or unknown fields (serde names the field).
    #[error("sonar scene: {0}")]
    Parse(#[from] serde_json::Error),
    /// A value that parses but cannot be used; `field` is a JSON pointer into the scene.
    #[error("sonar scene field {field}: {message}")]
    Invalid { field: String, message: String },
    /// An output file could not be produced.
    #[error("cannot encode {name}: {message}")]
    Encode { name: String, message: String },
}

/// A rendered capture: frames, their geometry and the job files' JSON.
#[derive(Debug, Clone, PartialEq)]
pub struct SonarCapture {
    pub geometry: SonarGeometry,
    /// One frame per view, values `k / (2^bit_depth − 1)` exactly as the PNG stores them.
    pub frames: Vec<PolarImage>,
    /// 8 or 16.
    pub bit_depth: u8,
    /// Per frame, the sonar pose in the truth frame (the target unturned), as in the manifest.
    pub world_from_sonar: Vec<Pose>,
    /// The sonar job manifest (SPEC §3).
    pub manifest: Value,
    /// The truth (SPEC §5; see the module doc).
    pub truth: Value,
}

/// Key of the random stream of the sub-ray jitter.
const STREAM_JITTER: u64 = 1;
/// Key of the random stream of the speckle and background noise.
const STREAM_NOISE: u64 = 2;

/// Render every view of `scene`.
///
/// # Errors
/// [`SynthError::Invalid`] naming the JSON pointer of the first unusable value.
///
/// # Example
/// ```
/// use avrecon::synth::sonar::{render, SonarScene};
/// let scene = SonarScene::from_json(r#"{
///   "sensor": { "range_min_m": 1.0, "range_max_m": 2.0, "rows": 128, "beams": 32,
///               "azimuth_fov_deg": 30.0, "elevation_fov_deg": 14.0 },
///   "objects": [ { "type": "prism", "position_m": [0.0, 1.4, -0.3] },
///                { "type": "seabed", "z_m": -0.3 } ],
///   "views": [ { "pose": { "position_m": [0, 0, 0.2], "rotation": { "ypr_deg": [0, -20, 0] } } },
///              { "pose": { "position_m": [0, 0, 0.2], "rotation": { "ypr_deg": [0, -25, 0] } },
///                "turntable_yaw_deg": 30 } ]
/// }"#).expect("valid scene");
/// let capture = render(&scene).expect("renders");
/// assert_eq!(capture.frames.len(), 2);
/// assert_eq!((capture.frames[0].rows, capture.frames[0].cols), (128, 32));
/// assert_eq!(capture.manifest["kind"], "sonar");
/// ```
pub fn render(scene: &SonarScene) -> Result<SonarCapture, SynthError> {
    scene.validate()?;
    let geometry = scene.sensor.geometry();
    let shapes: Vec<Shape> = scene
        .objects
        .iter()
        .enumerate()
        .map(|(i, o)| shapes::build(i, o))
        .collect::<Result<_, _>>()?;
    let centre = turntable_centre(scene, &shapes);
    let widths = beam_widths_rad(&geometry, scene.sensor.beam_width_deg);

    let mut frames = Vec::with_capacity(scene.views.len());
    let mut world_from_sonar = Vec::with_capacity(scene.views.len());
    let mut views = Vec::with_capacity(scene.views.len());
    for (k, view) in scene.views.iter().enumerate() {
        let field = format!("/views/{k}/pose");
        let invalid = |e: crate::core::geometry::PoseError| SynthError::Invalid {
            field: field.clone(),
            message: e.to_string(),
        };
        let pose = view.pose.pose().map_err(invalid)?;
        let tracer = tracer_for(&shapes, view.turntable_yaw_deg, centre);
        let echo = echo_intensity(scene, &geometry, &widths, &tracer, &pose, k);
        frames.push(finish_frame(scene, &geometry, &echo, k));
        let equivalent = scene::after_target_turn(&view.pose, view.turntable_yaw_deg, centre);
        world_from_sonar.push(equivalent.pose().map_err(invalid)?);
        views.push(json!({ "frame": k, "pose": equivalent }));
    }

    let unturned = tracer_for(&shapes, 0.0, centre);
    let truth = truth_json(scene, &shapes, &geometry, &world_from_sonar, &unturned);
    let s = &scene.sensor;
    let mut manifest = json!({
        "kind": "sonar",
        "sensor": {
            "range_min_m": s.range_min_m,
            "range_max_m": s.range_max_m,
            "azimuth_fov_deg": s.azimuth_fov_deg,
            "elevation_fov_deg": s.elevation_fov_deg,
            "beam_azimuths_deg": s.beam_azimuths_deg,
        },
        "views": views,
        "truth": truth,
        "options": {},
    });
    if let Some(name) = &scene.name {
        manifest["name"] = json!(name);
    }
    Ok(SonarCapture {
        geometry,
        frames,
        bit_depth: scene.sensor.bit_depth,
        world_from_sonar,
        manifest,
        truth,
    })
}

/// The files of a capture: `frame_0.png`, `frame_1.png`, …, `manifest.json`, `truth.json`.
///
/// # Errors
/// [`SynthError::Encode`] when a frame's size or bit depth is inconsistent or PNG encoding fails.
pub fn files(capture: &SonarCapture) -> Result<Vec<(String, Vec<u8>)>, SynthError> {
    let mut out = Vec::with_capacity(capture.frames.len() + 2);
    for (k, frame) in capture.frames.iter().enumerate() {
        let name = format!("frame_{k}.png");
        let bytes = encode_png(frame, capture.bit_depth)
            .map_err(|message| SynthError::Encode { name: name.clone(), message })?;
        out.push((name, bytes));
    }
    for (name, value) in [("manifest.json", &capture.manifest), ("truth.json", &capture.truth)] {
        let mut bytes = serde_json::to_vec_pretty(value)
            .map_err(|e| SynthError::Encode { name: name.to_string(), message: e.to_string() })?;
        bytes.push(b'\n');
        out.push((name.to_string(), bytes));
    }
    Ok(out)
}

fn encode_png(frame: &PolarImage, bit_depth: u8) -> Result<Vec<u8>, String> {
    if frame.data.len() != frame.rows * frame.cols {
        return Err(format!("{} values for {} × {}", frame.data.len(), frame.rows, frame.cols));
    }
    let too_big = |_| format!("{} × {} is too large for PNG", frame.rows, frame.cols);
    let (w, h) =
        (u32::try_from(frame.cols).map_err(too_big)?, u32::try_from(frame.rows).map_err(too_big)?);
    let image = match bit_depth {
        16 => {
            let px =
                frame.data.iter().map(|&v| (f64::from(v).clamp(0.0, 1.0) * 65535.0).round() as u16);
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, px.collect())
                .map(image::DynamicImage::ImageLuma16)
        }
        8 => {
            let px =
                frame.data.iter().map(|&v| (f64::from(v).clamp(0.0, 1.0) * 255.0).round() as u8);
            image::ImageBuffer::<image::Luma<u8>, _>::from_raw(w, h, px.collect())
                .map(image::DynamicImage::ImageLuma8)
        }
        other => return Err(format!("bit depth {other} (8 or 16 only)")),
    }
    .ok_or_else(|| "image buffer size mismatch".to_string())?;
    let mut bytes = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    Ok(bytes)
}

/// The turntable axis (world x, y): as given, else the mean of the solids' corner centroids.
fn turntable_centre(scene: &SonarScene, shapes: &[Shape]) -> [f64; 2] {
    if let Some(t) = &scene.turntable {
        return t.centre_m;
    }
    let centroids: Vec<Vector3<f64>> = shapes
        .iter()
        .filter_map(|s| match s {
            Shape::Solid(s) if !s.vertices.is_empty() => Some(
                s.vertices.iter().map(|v| v.coords).sum::<Vector3<f64>>() / s.vertices.len() as f64,
            ),
            _ => None,
        })
        .collect();
    if centroids.is_empty() {
        return [0.0, 0.0];
    }
    let c = centroids.iter().sum::<Vector3<f64>>() / centroids.len() as f64;
    [c.x, c.y]
}

/// Width in azimuth of each beam: as given, else the local spacing of the beam centres.
fn beam_widths_rad(geometry: &SonarGeometry, beam_width_deg: Option<f64>) -> Vec<f64> {
    let az = &geometry.beam_azimuths_rad;
    let n = az.len();
    (0..n)
        .map(|j| match beam_width_deg {
            Some(w) => w.to_radians(),
            None if n == 1 => 0.5f64.to_radians(),
            None if j == 0 => az[1] - az[0],
            None if j == n - 1 => az[n - 1] - az[n - 2],
            None => (az[j + 1] - az[j - 1]) / 2.0,
        })
        .collect()
}

/// The scene's surfaces for one view, with the target turned by `yaw_deg` about `centre`.
fn tracer_for(shapes: &[Shape], yaw_deg: f64, centre: [f64; 2]) -> Tracer {
    let turn = rotation_from_ypr_deg([yaw_deg, 0.0, 0.0]);
    let c = Vector3::new(centre[0], centre[1], 0.0);
    let mut triangles = Vec::new();
    let mut seabeds = Vec::new();
    for shape in shapes {
        match shape {
            Shape::Seabed(s) => seabeds.push(*s),
            Shape::Solid(s) => {
                let v: Vec<_> = s.vertices.iter().map(|p| c + turn * (p.coords - c)).collect();
                triangles.extend(s.triangles.iter().filter_map(|t| {
                    let [a, b, d] = t.map(|i| nalgebra::Point3::from(v[i]));
                    Triangle::new(a, b, d, s.reflectivity)
                }));
            }
        }
    }
    Tracer::new(triangles, seabeds)
}

/// Noise-free echo intensity of one view before gain, row-major `rows × beams`.
fn echo_intensity(
    scene: &SonarScene,
    geometry: &SonarGeometry,
    widths: &[f64],
    tracer: &Tracer,
    pose: &Pose,
    view: usize,
) -> Vec<f64> {
    let (rows, beams) = (geometry.rows, geometry.beams());
    let r = &scene.render;
    let s = &scene.sensor;
    let (n_az, n_el) = (r.azimuth_rays, r.elevation_rays);
    let weight = 1.0 / (n_az * n_el) as f64;
    let (r_min, r_max, step) =
        (geometry.range_min_m, geometry.range_max_m, geometry.range_step_m());
    let fov_el = geometry.elevation_fov_rad;
    let rotation = pose.rotation();
    let origin = pose.position_m();
    let absorption_db_per_m = 2.0 * s.absorption_db_per_m;
    let echo = |t: f64, cos: f64, reflectivity: f64| {
        let shade = (1.0 - r.specular_weight) * cos.powf(r.diffuse_exponent)
            + r.specular_weight * cos.powf(r.specular_exponent);
        let spreading = if s.spherical_spreading { t.powi(-4) } else { 1.0 };
        reflectivity * shade * spreading * 10f64.powf(-absorption_db_per_m * t / 10.0)
    };
    let columns: Vec<Vec<f64>> = (0..beams)
        .into_par_iter()
        .map(|j| {
            let mut rng = Rng::stream(scene.noise.seed, &[STREAM_JITTER, view as u64, j as u64]);
            let mut column = vec![0.0; rows];
            let (azimuth, width) = (geometry.beam_azimuths_rad[j], widths[j]);
            for a in 0..n_az {
                for e in 0..n_el {
                    let (ja, je) =
                        if r.jitter { (rng.uniform(), rng.uniform()) } else { (0.5, 0.5) };
                    let dir_in_sonar = Spherical {
                        range_m: 1.0,
                        azimuth_rad: azimuth + width * ((a as f64 + ja) / n_az as f64 - 0.5),
                        elevation_rad: fov_el * ((e as f64 + je) / n_el as f64 - 0.5),
                    }
                    .to_point()
                    .coords;
                    let dir = rotation * dir_in_sonar;
                    let Some(hit) = tracer.first_hit(&origin, &dir, r_max) else { continue };
                    if hit.t < r_min {
                        continue;
                    }
                    let row = ((hit.t - r_min) / step) as usize;
                    if let Some(px) = column.get_mut(row) {
                        *px += weight * echo(hit.t, hit.cos_incidence, hit.reflectivity);
                    }
                }
            }
            column
        })
        .collect();
    let mut out = vec![0.0; rows * beams];
    for (j, column) in columns.iter().enumerate() {
        for (i, v) in column.iter().enumerate() {
            out[i * beams + j] = *v;
        }
    }
    out
}

/// Gain, speckle, background noise, clamping and quantisation of one view.
fn finish_frame(
    scene: &SonarScene,
    geometry: &SonarGeometry,
    echo: &[f64],
    view: usize,
) -> PolarImage {
    let s = &scene.sensor;
    let n = &scene.noise;
    let gain = 10f64.powf((s.source_level_db + s.gain_db) / 10.0);
    let levels = f64::from((1u32 << s.bit_depth) - 1);
    let mut rng = Rng::stream(n.seed, &[STREAM_NOISE, view as u64]);
    let data = echo
        .iter()
        .map(|&e| {
            let mut v = gain * e;
            if n.speckle {
                v *= rng.speckle(n.speckle_looks);
            }
            if n.background_level > 0.0 {
                v += rng.rayleigh_with_mean(n.background_level);
            }
            ((v.clamp(0.0, 1.0) * levels).round() / levels) as f32
        })
        .collect();
    PolarImage { rows: geometry.rows, cols: geometry.beams(), data }
}

/// A surface nearer than this to a truth point along the ray from the sonar does not hide it
/// (the point's own faces meet the ray there), metres.
const LINE_OF_SIGHT_TOLERANCE_M: f64 = 1e-3;

/// Whether the ray from `origin` to `point` reaches it before any surface of `tracer`.
fn in_line_of_sight(tracer: &Tracer, origin: &Vector3<f64>, point: &Vector3<f64>) -> bool {
    let to = point - origin;
    let distance = to.norm();
    distance > 0.0
        && tracer
            .first_hit(origin, &(to / distance), distance)
            .is_none_or(|hit| hit.t >= distance - LINE_OF_SIGHT_TOLERANCE_M)
}

/// Truth points, edges and their projection into every frame (module doc).
fn truth_json(
    scene: &SonarScene,
    shapes: &[Shape],
    geometry: &SonarGeometry,
    world_from_sonar: &[Pose],
    unturned: &Tracer,
) -> Value {
    let selected: Vec<usize> =
        scene.truth.objects.clone().unwrap_or_else(|| (0..shapes.len()).collect());
    let mut points: Vec<nalgebra::Point3<f64>> = Vec::new();
    let mut edges: Vec<[usize; 2]> = Vec::new();
    let mut objects = Vec::new();
    for i in selected {
        let Some(Shape::Solid(solid)) = shapes.get(i) else { continue };
        let keep: Vec<usize> = match scene.truth.points {
            TruthPoints::Vertices => (0..solid.vertices.len()).collect(),
            TruthPoints::TopVertices => solid.top_vertices(),
        };
        let base = points.len();
        let new_index = |v: usize| keep.iter().position(|&k| k == v).map(|p| base + p);
        edges.extend(solid.edges.iter().filter_map(|e| Some([new_index(e[0])?, new_index(e[1])?])));
        points.extend(keep.iter().map(|&v| solid.vertices[v]));
        objects.push(json!({ "object": i, "type": solid.kind, "points": (base..points.len()).collect::<Vec<_>>() }));
    }
    let views: Vec<Value> = world_from_sonar
        .iter()
        .enumerate()
        .map(|(k, pose)| {
            let seen: Vec<Value> = points
                .iter()
                .map(|p| {
                    let p_in_sonar = pose.to_sensor(p);
                    let sph = Spherical::from_point(&p_in_sonar);
                    json!({
                        "row": geometry.row_of_range(sph.range_m),
                        "col": geometry.col_of_azimuth(sph.azimuth_rad),
                        "range_m": sph.range_m,
                        "azimuth_deg": sph.azimuth_rad.to_degrees(),
                        "elevation_deg": sph.elevation_rad.to_degrees(),
                        "in_fan": geometry.contains(&p_in_sonar),
                        "visible": in_line_of_sight(unturned, &pose.position_m(), &p.coords),
                    })
                })
                .collect();
            json!({ "frame": k, "points": seen })
        })
        .collect();
    json!({
        "points_m": points.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
        "edges": edges,
        "objects": objects,
        "views": views,
    })
}

#[cfg(test)]
mod tests;
