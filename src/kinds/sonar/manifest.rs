//! The `sonar` manifest (SPEC §3 "Sonar job") and its checks against the uploaded frames:
//! polar images by their headers, ARIS recordings by their file and frame headers.

use serde::Deserialize;

use crate::core::formats::image_header::ImageKind;
use crate::core::geometry::Pose;
use crate::core::sonar::aris;
use crate::jobs::pipeline::{Upload, UploadedPart};
use crate::kinds::validate::{Errors, check_number, parse_typed, read_image_header};
use crate::problem::Problem;
use crate::spec::{PoseSpec, Truth};

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SonarManifest {
    pub kind: String,
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub sensor: SensorSpec,
    pub views: Vec<ViewSpec>,
    #[serde(default)]
    pub truth: Option<Truth>,
    #[serde(default)]
    pub options: SonarOptions,
}

/// The sensor block. For polar images the range window and field of view are required; for
/// `.aris` input they come from the file and may be omitted.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    #[serde(default)]
    pub range_min_m: Option<f64>,
    #[serde(default)]
    pub range_max_m: Option<f64>,
    #[serde(default)]
    pub azimuth_fov_deg: Option<f64>,
    #[serde(default)]
    pub elevation_fov_deg: Option<f64>,
    #[serde(default)]
    pub beam_azimuths_deg: Option<Vec<f64>>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSpec {
    /// Index of the `frame` part this view reads.
    pub frame: usize,
    /// For an `.aris` frame part: which ping of the recording.
    #[serde(default)]
    pub aris_frame_index: Option<u32>,
    pub pose: PoseSpec,
}

/// Tunables of a sonar job; an unknown field is refused by name.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SonarOptions {
    /// The association threshold σ in metres: how far apart the elevation arcs of one point
    /// seen from two views may pass. Default: 2 resolution cells of the feature (about 12 mm at
    /// 1.35 m for an ARIS Explorer 3000), right for poses known to a few millimetres; poses
    /// known less well need more, at the risk of pairing features of different points.
    #[serde(default)]
    pub sigma_m: Option<f64>,
}

/// The largest [`SonarOptions::sigma_m`] accepted, metres.
pub const MAX_SIGMA_M: f64 = 1.0;

/// What validation learnt about each uploaded frame part.
enum FrameFile {
    Image { width: u32, height: u32 },
    Aris { frames: usize },
}

/// Parse and check a sonar upload.
///
/// # Errors
/// A 422 problem naming every part or JSON pointer at fault.
pub fn validate(upload: &Upload<'_>) -> Result<SonarManifest, Problem> {
    let manifest: SonarManifest = parse_typed(upload.manifest)?;
    let mut errors = Errors::default();
    for part in upload.parts.iter().filter(|p| p.part != "frame") {
        errors.add(part.part.clone(), "sonar jobs take only frame parts");
    }
    let frames: Vec<&UploadedPart> = upload.parts_named("frame").collect();
    if frames.is_empty() {
        errors.add("frame", "no frame was uploaded");
    }
    let files: Vec<Option<FrameFile>> =
        frames.iter().map(|part| inspect_frame(part, upload, &mut errors)).collect();
    if manifest.views.len() < 2 {
        errors.add(
            "/views",
            format!("at least 2 views are needed for 3D; got {}", manifest.views.len()),
        );
    }
    if let Some(sigma) = manifest.options.sigma_m {
        check_number(
            &mut errors,
            "/options/sigma_m",
            sigma,
            |v| v > 0.0 && v <= MAX_SIGMA_M,
            "metres, > 0 and ≤ 1",
        );
    }
    let images = files.iter().any(|f| matches!(f, Some(FrameFile::Image { .. })));
    if images {
        check_sensor(&manifest.sensor, &files, &mut errors);
    }
    let mut poses: Vec<(usize, Pose)> = Vec::new();
    let mut used = vec![false; frames.len()];
    for (i, view) in manifest.views.iter().enumerate() {
        let at = format!("/views/{i}");
        match view.pose.to_pose(&format!("{at}/pose")) {
            Ok(pose) => poses.push((i, pose)),
            Err(e) => errors.push(e),
        }
        let Some(file) = files.get(view.frame) else {
            errors.add(
                format!("{at}/frame"),
                format!(
                    "frame {} does not exist: {} frame parts were uploaded",
                    view.frame,
                    frames.len()
                ),
            );
            continue;
        };
        used[view.frame] = true;
        match (file, view.aris_frame_index) {
            (Some(FrameFile::Aris { frames: n }), Some(k)) if k as usize >= *n => errors.add(
                format!("{at}/aris_frame_index"),
                format!("frame index {k} is out of range: the recording holds {n} frames"),
            ),
            (Some(FrameFile::Aris { .. }), None) => errors.add(
                format!("{at}/aris_frame_index"),
                "an .aris frame part needs aris_frame_index",
            ),
            (Some(FrameFile::Image { .. }), Some(_)) => errors.add(
                format!("{at}/aris_frame_index"),
                "aris_frame_index applies only to .aris recordings; this frame is an image",
            ),
            _ => {}
        }
    }
    for (a, pa) in &poses {
        for (b, pb) in poses.iter().filter(|(b, _)| b > a) {
            let same_place = (pa.position_m() - pb.position_m()).norm() < 1e-6;
            let same_turn = pa.rotation().angle_to(&pb.rotation()) < 1e-6;
            if same_place && same_turn {
                errors.add(
                    format!("/views/{b}/pose"),
                    format!("view {b} has the same pose as view {a}: no parallax"),
                );
            }
        }
    }
    for (k, used) in used.iter().enumerate() {
        if !used && files.get(k).is_some_and(Option::is_some) {
            errors.add(format!("frame[{k}]"), "this frame is not used by any view");
        }
    }
    errors.finish()?;
    Ok(manifest)
}

fn inspect_frame(
    part: &UploadedPart,
    upload: &Upload<'_>,
    errors: &mut Errors,
) -> Option<FrameFile> {
    let label = format!("frame[{}]", part.index);
    if part.media_type == crate::core::formats::ARIS_MEDIA_TYPE {
        let bytes = match std::fs::read(&part.path) {
            Ok(b) => b,
            Err(e) => {
                errors.add(label, format!("cannot read the upload: {e}"));
                return None;
            }
        };
        return match aris::ArisRecording::parse(&bytes) {
            Ok(rec) => Some(FrameFile::Aris { frames: rec.frame_count() }),
            Err(e) => {
                errors.add(label, e.to_string());
                None
            }
        };
    }
    match read_image_header(part, upload.limits.max_image_pixels) {
        Ok(h) if h.kind == ImageKind::Jpeg => {
            errors.add(label, "sonar frames must be PNG or TIFF (lossless), not JPEG");
            None
        }
        Ok(h) if h.channels != 1 => {
            errors.add(
                label,
                format!("a polar sonar image must be grey; this one has {} channels", h.channels),
            );
            None
        }
        Ok(h) if !matches!(h.bits_per_channel, 8 | 16) => {
            errors.add(label, format!("{}-bit samples; use 8 or 16 bit", h.bits_per_channel));
            None
        }
        Ok(h) => Some(FrameFile::Image { width: h.width, height: h.height }),
        Err(e) => {
            errors.add(
                label,
                format!("{e}; a frame is a PNG/TIFF polar image or an .aris recording"),
            );
            None
        }
    }
}

fn check_sensor(sensor: &SensorSpec, files: &[Option<FrameFile>], errors: &mut Errors) {
    let (min, max) = (sensor.range_min_m, sensor.range_max_m);
    match (min, max) {
        (Some(lo), Some(hi)) => {
            check_number(errors, "/sensor/range_min_m", lo, |v| v >= 0.0, "metres, ≥ 0");
            if !(hi.is_finite() && hi > lo) {
                errors.add(
                    "/sensor/range_max_m",
                    format!("{hi} must be greater than range_min_m ({lo})"),
                );
            }
        }
        _ => {
            errors.add("/sensor", "range_min_m and range_max_m are required for polar image frames")
        }
    }
    match sensor.elevation_fov_deg {
        Some(e) => check_number(
            errors,
            "/sensor/elevation_fov_deg",
            e,
            |v| v > 0.0 && v < 90.0,
            "degrees, > 0 and < 90",
        ),
        None => errors.add("/sensor/elevation_fov_deg", "required for polar image frames"),
    }
    match (&sensor.beam_azimuths_deg, sensor.azimuth_fov_deg) {
        (Some(azimuths), _) => {
            if azimuths
                .windows(2)
                .any(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
                || azimuths.iter().any(|a| !a.is_finite() || a.abs() >= 90.0)
            {
                errors.add(
                    "/sensor/beam_azimuths_deg",
                    "beam azimuths must be finite, within ±90° and strictly increasing",
                );
            }
            for (k, file) in files.iter().enumerate() {
                if let Some(FrameFile::Image { width, .. }) = file
                    && *width as usize != azimuths.len()
                {
                    errors.add(
                        format!("frame[{k}]"),
                        format!(
                            "the image has {width} beams (columns) but beam_azimuths_deg lists {}",
                            azimuths.len()
                        ),
                    );
                }
            }
        }
        (None, Some(fov)) => check_number(
            errors,
            "/sensor/azimuth_fov_deg",
            fov,
            |v| v > 0.0 && v < 180.0,
            "degrees, > 0 and < 180",
        ),
        (None, None) => errors.add(
            "/sensor/azimuth_fov_deg",
            "required for polar image frames (or beam_azimuths_deg)",
        ),
    }
    let sizes: Vec<(usize, u32, u32)> = files
        .iter()
        .enumerate()
        .filter_map(|(k, f)| match f {
            Some(FrameFile::Image { width, height }) => Some((k, *width, *height)),
            _ => None,
        })
        .collect();
    if let Some((_, w0, h0)) = sizes.first().copied() {
        for (k, w, h) in sizes.iter().skip(1) {
            if (*w, *h) != (w0, h0) {
                errors.add(format!("frame[{k}]"), format!("{w}×{h} differs from frame[0] at {w0}×{h0}; all image frames share one sensor block"));
            }
        }
        if w0 < 2 || h0 < 2 {
            errors.add("frame[0]", "a polar image needs at least 2 beams and 2 range bins");
        }
    }
}
