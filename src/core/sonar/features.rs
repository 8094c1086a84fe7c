//! Feature points of a polar sonar image (paper §IV.A) and the overlay drawn for the
//! `features_view{k}.png` artifact.
//!
//! Steps: region of interest (ROI) = the connected regions of the smoothed image that stand out
//! of their own range row's background ([`RoiThreshold::Background`]), holes filled, grown into
//! the dimmer pixels connected to it (the edge region); the seabed's front predicted from the
//! view's pose ([`super::seabed`]) or found in the image, and the seabed's return past it
//! subtracted when a region starts on it; Canny edges of the image (smoothed as much
//! as its speckle needs) kept where their bright side lies in the edge region, so that steps
//! inside it (faces adding up in the same range bins) are edges and the seabed's or background's
//! are not, each moved to its sub-pixel position along the gradient; edges near the border of
//! the fan (first/last beams and rows) dropped; segments by our probabilistic Hough transform
//! ([`super::hough`]), those along the seabed's near edge dropped; segment endpoints merged
//! into features, a corner where two segments meet (or where one ends on another) placed at the
//! intersection of their lines refitted away from the blurred corner — fitted and crossed in the
//! fan plane (metres), where the image of a straight 3D edge is straight, not in range × azimuth
//! pixels, where it bows toward the sonar — corner angles measured in metres rather than pixels;
//! features near the fan border dropped.
//!
//! Pixel coordinates are `(row, col)` with integers at pixel centres, as [`SonarGeometry`]
//! expects. Association and 3D measurement live in [`super::associate`] and
//! [`super::triangulate`].

use image::{ImageBuffer, Luma, Rgb, RgbImage};
use serde::{Deserialize, Serialize};

use super::geometry::{PolarImage, SonarGeometry};
use super::hough::{EdgeMap, HoughParams, PixelPoint, Segment, probabilistic_hough_with_support};
use super::seabed::{SeabedFrontParams, beam_rises, fit_front};

/// Smallest image side the extractor accepts, pixels.
pub const MIN_SIDE_PX: usize = 8;

/// Upper bound of [`FeatureParams::max_features`] (association is quadratic in it, its optimal
/// assignment cubic).
pub const MAX_FEATURES: usize = 1024;

/// A feature point of one view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    /// Sub-pixel row (range bin), integer at a bin centre.
    pub row: f64,
    /// Sub-pixel column (beam), integer at a beam centre.
    pub col: f64,
    pub range_m: f64,
    pub azimuth_rad: f64,
}

impl Feature {
    /// The feature at range and azimuth `(range_m, azimuth_rad)`, with its pixel position.
    pub fn from_polar(geometry: &SonarGeometry, range_m: f64, azimuth_rad: f64) -> Self {
        Self {
            row: geometry.row_of_range(range_m),
            col: geometry.col_of_azimuth(azimuth_rad),
            range_m,
            azimuth_rad,
        }
    }

    /// The feature at pixel `(row, col)`, with its range and azimuth.
    pub fn from_pixel(geometry: &SonarGeometry, row: f64, col: f64) -> Self {
        Self {
            row,
            col,
            range_m: geometry.range_of_row(row),
            azimuth_rad: geometry.azimuth_of_col(col),
        }
    }
}

/// How the ROI threshold is chosen, on the smoothed image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "rule")]
pub enum RoiThreshold {
    /// Per range row, above that row's own background (the default): the row's `level`
    /// percentile (0..1) over the beams plus `spreads` × its spread (the `spread_high` minus
    /// the `spread_low` percentile), and never below `fraction` × the `percentile` value of
    /// the rest of the frame (the other rows). A forward-looking sonar's background changes
    /// with range (gain, time-varied gain, spreading, the seabed's return past its front) but
    /// hardly across the beams of one range, so each row is judged against its own speckle: a
    /// rolled view whose near rows are lit by water or seabed clutter does not raise the
    /// threshold of the far rows, nor do the far rows' dark pixels let the ROI grow over the
    /// near rows' speckle. The floor keeps a frame of speckle only (every row its own
    /// background) from yielding regions. The default percentiles (25th; 5th to 25th) read the
    /// background off the darker beams, so a target may cover up to three quarters of a row
    /// without raising its threshold; the darker side's spread understates that of speckle's
    /// long bright tail, which the 4 spreads allow for. A row more than three quarters covered
    /// by one target or by the seabed judges it against itself (its level is the target's)
    /// and leaves it out: the seabed's band seen square across the fan, but also an object
    /// filling the fan's width.
    Background {
        level: f64,
        spread_low: f64,
        spread_high: f64,
        spreads: f64,
        percentile: f64,
        fraction: f64,
    },
    /// The larger of Otsu's threshold and `fraction` × the `percentile` value (0..1) of the
    /// smoothed image: half the peak puts the ROI border at the half-height of an edge. One
    /// threshold for the whole frame: where the background brightens with range or with the
    /// seabed, the ROI grows over its speckle.
    Auto { percentile: f64, fraction: f64 },
    /// Otsu's threshold alone.
    Otsu,
    /// A fixed intensity in [0, 1].
    Absolute { value: f32 },
}

/// Tunables of [`extract_features`]. Pixel units throughout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureParams {
    /// Gaussian σ of the smoothing applied before the ROI threshold, pixels.
    pub roi_smoothing_sigma_px: f32,
    /// Gaussian σ of the smoothing applied before edge detection (Canny adds its own σ = 1.4),
    /// pixels. `None`: chosen from the speckle contrast `c` (std / mean) inside the ROI as
    /// `0.5 + c`, clamped to [0.5, 2]: a clean frame keeps its sharp corners, a speckled one is
    /// smoothed enough that its texture yields no segments.
    pub edge_smoothing_sigma_px: Option<f32>,
    pub roi_threshold: RoiThreshold,
    /// The smoothed image's peak must reach this intensity for any ROI to exist (an image of
    /// noise only yields no features).
    pub roi_min_peak: f32,
    /// At most this many bright components are kept, largest first.
    pub roi_max_components: usize,
    /// Components smaller than this are dropped, pixels.
    pub roi_min_area_px: usize,
    /// Components smaller than this fraction of the largest one are dropped.
    pub roi_min_relative_area: f64,
    /// Dilation of the edge region (see `edge_region_fraction`) within which Canny edges are
    /// kept, so the true intensity edge at its border stays inside, pixels (at most 32).
    pub roi_margin_px: usize,
    /// When a band of the ROI spans half the beams or more and the seabed's front is seen beside
    /// it (or it fills the fan), it is the seabed, lit as brightly as the object by a sonar
    /// looking steeply down: subtract the seabed's return (see [`seabed_background`]) and take
    /// the ROI again. Needs `seabed_band_px` > 0. A large object in open water is left alone: no
    /// front continues past its sides.
    pub subtract_lit_seabed: bool,
    /// Edges are searched on the unmasked image, and kept where their bright side lies in the
    /// edge region: the pixels at least this fraction of the ROI threshold connected to the ROI
    /// (1 = the ROI itself). Steps inside the region (two faces adding up in the same range bins)
    /// are edges too; the edge of the seabed or of a dark background never is.
    pub edge_region_fraction: f64,
    /// Canny hysteresis thresholds as fractions of the gradient of a full-contrast step edge
    /// (0 → peak of the ROI).
    pub canny_low: f32,
    pub canny_high: f32,
    /// Edge pixels closer than this to the first/last row or beam are dropped, pixels.
    pub fan_margin_px: usize,
    /// Features closer than this to the first/last row or beam are dropped, pixels.
    pub feature_margin_px: f64,
    pub hough: HoughParams,
    /// Endpoints closer than this are one feature; so are two endpoints both within this of
    /// the intersection of their segments' lines, pixels.
    pub merge_radius_px: f64,
    /// Two segment ends that both lie within this of the crossing of their lines (at an angle of
    /// at least `min_corner_angle_deg`) are one corner, pixels: an inner edge fades out a few
    /// blur widths before it meets the outline.
    pub corner_reach_px: f64,
    /// Segments meeting at a smaller angle are not intersected to place a corner, degrees,
    /// measured in metres (range × arc length at the ROI's mean range), not in pixels: a range
    /// bin is often a third of a beam wide, so a sharp corner can look blunt in pixels.
    pub min_corner_angle_deg: f64,
    /// A corner is refined by refitting its lines on the edge points farther from it than this
    /// many blur σ (image smoothing and Canny's σ = 1.4 combined) divided by the sine of the
    /// corner angle, where the blur no longer rounds the corner.
    pub corner_clearance_sigmas: f64,
    /// At most this many features per view (and never more than [`MAX_FEATURES`]), those supported
    /// by the longest segments kept.
    pub max_features: usize,
    /// Fit and cross the lines of a corner in the fan plane (metres, `r cos θ` × `r sin θ`)
    /// rather than in pixels: a straight 3D edge is curved in range × azimuth (nearer in its
    /// middle than the chord through its ends, by half a range bin for a 110 mm edge at 1.35 m),
    /// so lines fitted in pixels cross early; in the fan plane it is straight to within its
    /// elevation's `1 / cos φ` stretch.
    pub fan_plane_corners: bool,
    /// Segments lying within this many rows of the seabed's near edge (both ends and middle)
    /// are the seabed's, and dropped; features within it are dropped unless two segments cross
    /// there at a corner (0: off; see BENCHMARKS.md for what 2–3 rows do to the prism's
    /// accuracy). A downward-looking sonar sees the seabed begin at a range that varies slowly
    /// across the beams; where that step crosses an object's image, the outline's contrast
    /// changes and its segments break there, and their ends become corners of nothing; a true
    /// corner of the object may lie on the front too. The near edge is found in the beams
    /// beside the object (see [`seabed_front`]).
    pub seabed_band_px: f64,
    /// The edge points a corner's lines are fitted to are first moved onto the strongest
    /// intensity step within 1.5 px across their segment, found on the image blurred only this
    /// much (σ, pixels) and averaged along the segment (see [`relocate_on_profile`]); `None`
    /// keeps Canny's positions. Canny's wider blur merges steps a pixel or two apart — a face
    /// seen nearly edge-on beside a bright one — into one edge between them.
    pub edge_profile_sigma_px: Option<f32>,
    /// With the view's pose known (see [`extract_features_seen_from`]), the seabed's front is
    /// predicted from it and fitted to the rises along the beams (see
    /// [`super::seabed::fit_front`]) before the front is looked for in the image alone; the
    /// seabed's return is subtracted only when a region of the ROI starts on that front (see
    /// `subtract_lit_seabed`). `None`: the image alone, as without a pose. The image alone finds
    /// the front only beside an object and as a slowly varying curve across the beams; a rolled
    /// view's seabed enters the fan from one side, along a front the pose predicts.
    pub seabed_from_pose: Option<SeabedFrontParams>,
}

impl Default for FeatureParams {
    fn default() -> Self {
        Self {
            roi_smoothing_sigma_px: 1.5,
            edge_smoothing_sigma_px: None,
            roi_threshold: RoiThreshold::Background {
                level: 0.25,
                spread_low: 0.05,
                spread_high: 0.25,
                spreads: 4.0,
                percentile: 0.999,
                fraction: 0.5,
            },
            roi_min_peak: 0.05,
            roi_max_components: 8,
            roi_min_area_px: 16,
            roi_min_relative_area: 0.05,
            roi_margin_px: 3,
            subtract_lit_seabed: true,
            edge_region_fraction: 0.6,
            canny_low: 0.15,
            canny_high: 0.35,
            fan_margin_px: 2,
            feature_margin_px: 4.0,
            hough: HoughParams::default(),
            merge_radius_px: 4.0,
            corner_reach_px: 4.0,
            min_corner_angle_deg: 20.0,
            corner_clearance_sigmas: 2.5,
            fan_plane_corners: true,
            max_features: 64,
            seabed_band_px: 3.0,
            edge_profile_sigma_px: Some(0.5),
            seabed_from_pose: Some(SeabedFrontParams::default()),
        }
    }
}

/// Everything [`extract_features`] found in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    pub rows: usize,
    pub cols: usize,
    pub features: Vec<Feature>,
    pub segments: Vec<Segment>,
    /// Pairs of feature indices joined by a segment: the outline edges between features.
    pub edges: Vec<[usize; 2]>,
    /// Row-major ROI mask.
    pub roi_mask: Vec<bool>,
    /// Row-major Canny edges that survived the fan mask.
    pub edge_mask: Vec<bool>,
    /// Intensity threshold that defined the ROI (on the smoothed image): the median over the
    /// range rows of `roi_row_thresholds`.
    pub roi_threshold: f32,
    /// The threshold of each range row (see [`RoiThreshold`]).
    pub roi_row_thresholds: Vec<f32>,
    /// Row of the seabed's front in every beam (NaN where a beam never meets it), when one was
    /// predicted from the pose or found in the image.
    pub seabed_front: Option<Vec<f64>>,
}

/// Why an image cannot be searched for features.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    #[error(
        "image is {rows}×{cols} but the sensor geometry has {geometry_rows} rows × \
         {geometry_cols} beams"
    )]
    SizeMismatch { rows: usize, cols: usize, geometry_rows: usize, geometry_cols: usize },
    #[error("image data holds {len} values, not rows × cols = {expected}")]
    DataLength { len: usize, expected: usize },
    #[error("image is {rows}×{cols}; both sides must be at least {MIN_SIDE_PX} pixels")]
    TooSmall { rows: usize, cols: usize },
}

/// Feature points of a polar image (paper §IV.A, with sub-pixel edges and corners).
///
/// Non-finite intensities count as 0 and intensities are clamped to [0, 1]. An image without a
/// bright region yields no features (not an error).
///
/// # Errors
/// [`FeatureError`] when the image does not match `geometry`, its data length is wrong, or it is
/// smaller than [`MIN_SIDE_PX`] on a side.
///
/// ```
/// use avrecon::core::sonar::features::{extract_features, FeatureParams};
/// use avrecon::core::sonar::{PolarImage, SonarGeometry};
/// let geometry = SonarGeometry::uniform(0.5, 3.0, 120, 96, 0.52, 0.24);
/// let mut image = PolarImage::zeros(120, 96);
/// for row in 40..80 {
///     for col in 30..70 {
///         image.set(row, col, 0.8);
///     }
/// }
/// let found = extract_features(&image, &geometry, &FeatureParams::default()).unwrap();
/// assert_eq!(found.features.len(), 4);
/// ```
pub fn extract_features(
    image: &PolarImage,
    geometry: &SonarGeometry,
    params: &FeatureParams,
) -> Result<Features, FeatureError> {
    extract_features_seen_from(image, geometry, None, params)
}

/// [`extract_features`] of a view whose orientation `world_from_sonar` (world +z up) is known:
/// the seabed's front is then predicted from it (see [`FeatureParams::seabed_from_pose`]).
///
/// # Errors
/// As [`extract_features`].
///
/// ```
/// use avrecon::core::geometry::pose::rotation_from_ypr_deg;
/// use avrecon::core::sonar::features::{extract_features_seen_from, FeatureParams};
/// use avrecon::core::sonar::{PolarImage, SonarGeometry};
/// let geometry = SonarGeometry::uniform(0.5, 3.0, 120, 96, 0.52, 0.24);
/// let mut image = PolarImage::zeros(120, 96);
/// for row in 40..80 {
///     for col in 30..70 {
///         image.set(row, col, 0.8);
///     }
/// }
/// // Looking 30° up: no seabed can enter the fan, so none is predicted.
/// let up = rotation_from_ypr_deg([0.0, 30.0, 20.0]);
/// let found =
///     extract_features_seen_from(&image, &geometry, Some(&up), &FeatureParams::default())
///         .unwrap();
/// assert_eq!(found.features.len(), 4);
/// assert!(found.seabed_front.is_none());
/// ```
pub fn extract_features_seen_from(
    image: &PolarImage,
    geometry: &SonarGeometry,
    world_from_sonar: Option<&nalgebra::Rotation3<f64>>,
    params: &FeatureParams,
) -> Result<Features, FeatureError> {
    let (rows, cols) = (image.rows, image.cols);
    if rows != geometry.rows || cols != geometry.beams() {
        return Err(FeatureError::SizeMismatch {
            rows,
            cols,
            geometry_rows: geometry.rows,
            geometry_cols: geometry.beams(),
        });
    }
    if image.data.len() != rows * cols {
        return Err(FeatureError::DataLength { len: image.data.len(), expected: rows * cols });
    }
    if rows < MIN_SIDE_PX || cols < MIN_SIDE_PX {
        return Err(FeatureError::TooSmall { rows, cols });
    }
    let mut clean: Vec<f32> =
        image.data.iter().map(|&v| if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 }).collect();
    let mut smoothed = gaussian(rows, cols, clean.clone(), params.roi_smoothing_sigma_px);
    let (mut roi_mask, mut roi_rows, mut levels) =
        region_of_interest(rows, cols, &smoothed, params);
    let mut front = None;
    let predicted = match (world_from_sonar, &params.seabed_from_pose) {
        (Some(rotation), Some(p)) if params.seabed_band_px > 0.0 => {
            fit_front(geometry, rotation, &beam_rises(rows, cols, &smoothed), p)
                .map(|f| (f.rows, p.tolerance_px))
        }
        _ => None,
    };
    if let Some((rows_of_front, tolerance_px)) = predicted {
        // Only a region that starts on the front is the seabed's band (an object standing on
        // the seabed starts nearer); its return is then subtracted, the object's left.
        if params.subtract_lit_seabed
            && starts_on_front(rows, cols, &roi_mask, &rows_of_front, 2.0 * tolerance_px)
        {
            let background = seabed_background(rows, cols, &smoothed, &rows_of_front);
            for ((v, s), b) in clean.iter_mut().zip(smoothed.iter_mut()).zip(&background) {
                *v = (*v - b).max(0.0);
                *s = (*s - b).max(0.0);
            }
            (roi_mask, roi_rows, levels) = region_of_interest(rows, cols, &smoothed, params);
        }
        front = Some(rows_of_front);
    } else if params.seabed_band_px > 0.0 {
        let (objects, bands) = without_seabed_bands(rows, cols, &roi_mask);
        // A band is the seabed's only when the seabed's front is seen beside it too: a large
        // object in open water spans many beams as well, but no front continues past its sides.
        // A band across the whole fan leaves nothing beside it to look at.
        let beside = |f: &SeabedFront| {
            let outside = |c: &usize| {
                bands.iter().all(|&(lo, hi)| c + BESIDE_BAND_GAP < lo || *c > hi + BESIDE_BAND_GAP)
            };
            let free = (0..cols).filter(outside).count();
            f.beams.iter().filter(|c| outside(c)).count() >= MIN_BEAMS_BESIDE_BAND.min(free)
        };
        let found = seabed_front(rows, cols, &smoothed, &objects).filter(beside);
        if let Some(f) = found.as_ref().filter(|_| params.subtract_lit_seabed && !bands.is_empty())
        {
            let background = seabed_background(rows, cols, &smoothed, &f.rows);
            for ((v, s), b) in clean.iter_mut().zip(smoothed.iter_mut()).zip(&background) {
                *v = (*v - b).max(0.0);
                *s = (*s - b).max(0.0);
            }
            (roi_mask, roi_rows, levels) = region_of_interest(rows, cols, &smoothed, params);
        }
        front = found.map(|f| f.rows);
    }
    let roi_threshold = quantile(&roi_rows, 0.5);
    let mut found = Features {
        rows,
        cols,
        features: Vec::new(),
        segments: Vec::new(),
        edges: Vec::new(),
        edge_mask: vec![false; rows * cols],
        roi_mask,
        roi_threshold,
        roi_row_thresholds: roi_rows.clone(),
        seabed_front: front.clone(),
    };
    if !found.roi_mask.iter().any(|&m| m) {
        return Ok(found);
    }

    let edge_sigma = match params.edge_smoothing_sigma_px {
        Some(sigma) => sigma.max(0.0),
        None => (0.5 + speckle_contrast(rows, cols, &clean, &found.roi_mask)).clamp(0.5, 2.0),
    };
    let profile_image = params
        .edge_profile_sigma_px
        .filter(|s| s.is_finite() && *s >= 0.0)
        .map(|s| gaussian(rows, cols, clean.clone(), s));
    let for_edges = gaussian(rows, cols, clean, edge_sigma);
    let fraction = params.edge_region_fraction.clamp(0.0, 1.0) as f32;
    // The edge region's threshold lies that fraction of the way from the row's background to its
    // ROI threshold (the background is 0 but for [`RoiThreshold::Background`]).
    let region_rows: Vec<f32> =
        roi_rows.iter().zip(&levels).map(|(t, l)| l + (t - l).max(0.0) * fraction).collect();
    let region = edge_region(rows, cols, &smoothed, &found.roi_mask, &region_rows);
    let edges = subpixel_edges(rows, cols, &for_edges, &levels, &found.roi_mask, &region, params);
    found.edge_mask = edges.points.iter().map(Option::is_some).collect();
    // A segment along the seabed's front is the seabed's edge, not the object's: where it meets
    // the outline is where the object hides the seabed, a corner of nothing.
    let (segments, support): (Vec<Segment>, Vec<Vec<PixelPoint>>) =
        probabilistic_hough_with_support(&edges, &params.hough)
            .into_iter()
            .filter(|(seg, _)| {
                front.as_deref().is_none_or(|front| !along_front(seg, front, params.seabed_band_px))
            })
            .unzip();
    // Each edge point where corner lines are fitted to it: moved onto its step when a profile
    // image is given (once per segment, though a segment may end in two corners).
    let fitted: Vec<Vec<PixelPoint>> = match profile_image.as_deref() {
        Some(data) => {
            let profile = Profile { rows, cols, data };
            segments
                .iter()
                .zip(&support)
                .map(|(seg, points)| {
                    let dir = seg.direction();
                    points.iter().map(|p| relocate_on_profile(&profile, p, dir)).collect()
                })
                .collect()
        }
        None => support.clone(),
    };
    found.segments = segments;
    let blur_px = edge_sigma.hypot(CANNY_SIGMA);
    let lines = Lines {
        segments: &found.segments,
        support: &support,
        fitted: &fitted,
        blur_px: f64::from(blur_px),
        aspect: metric_aspect(geometry, &found.roi_mask, cols),
        geometry: params.fan_plane_corners.then_some(geometry),
    };
    let (points, edges) = merge_endpoints(rows, cols, &lines, front.as_deref(), params);
    found.features =
        points.into_iter().map(|p| Feature::from_pixel(geometry, p.row, p.col)).collect();
    found.edges = edges;
    Ok(found)
}

/// Beams beside every band of the ROI (see [`without_seabed_bands`]), more than
/// [`BESIDE_BAND_GAP`] beams from it, whose own rise must lie on the seabed's front for the band
/// to count as the seabed (all of them when there are fewer).
const MIN_BEAMS_BESIDE_BAND: usize = 3;
/// Beams next to a band that the blur of its own near edge reaches (see [`MIN_BEAMS_BESIDE_BAND`]).
const BESIDE_BAND_GAP: usize = 4;

/// Where the seabed begins (see [`seabed_front`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SeabedFront {
    /// Row of the near edge in every beam, interpolated where it is hidden.
    pub rows: Vec<f64>,
    /// The beams that show the rise themselves, within 2 rows of the fit.
    pub beams: Vec<usize>,
}

/// The seabed's near edge, when the image shows one: in every beam whose
/// pixels lie outside the (dilated) `object` region over a window, the row of the largest
/// rise of the mean intensity over 6 rows; beams where that rise is weak (below half the mean
/// after it, or 3 standard deviations of the pixels before it) give none. A quadratic in the
/// beam index, fitted to the rows within 60 of their median and refitted to those within 10, 4
/// and 2 of the fit, interpolates under the object. `None` when fewer than a third of the beams
/// show the rise or stay within those windows.
pub fn seabed_front(
    rows: usize,
    cols: usize,
    smoothed: &[f32],
    object: &[bool],
) -> Option<SeabedFront> {
    const W: usize = 6;
    let blocked = dilate(rows, cols, object, 3);
    let mut found: Vec<(f64, f64)> = Vec::new();
    for c in 0..cols {
        let value = |r: usize| f64::from(smoothed[r * cols + c]);
        let mut best: Option<(f64, usize, f64)> = None;
        for r in W..rows.saturating_sub(W) {
            if (r - W..r + W).any(|k| blocked[k * cols + c]) {
                continue;
            }
            let before = (r - W..r).map(value).sum::<f64>() / W as f64;
            let after = (r..r + W).map(value).sum::<f64>() / W as f64;
            let rise = after - before;
            if best.is_none_or(|(b, _, _)| rise > b) {
                best = Some((rise, r, after));
            }
        }
        let Some((rise, r, after)) = best else { continue };
        let before: Vec<f64> = (r.saturating_sub(4 * W)..r).map(value).collect();
        let mean = before.iter().sum::<f64>() / before.len().max(1) as f64;
        let sd = (before.iter().map(|v| (v - mean).powi(2)).sum::<f64>()
            / before.len().max(1) as f64)
            .sqrt();
        if rise > 0.0 && rise >= 0.5 * after && rise >= 3.0 * sd {
            // The step's middle lies half a pixel before the first row of the higher mean.
            found.push((c as f64, r as f64 - 0.5));
        }
    }
    if found.len() * 3 < cols {
        return None;
    }
    // From the median row, refitted with a shrinking window, so that junk rows (the far end
    // of the object's shadow, say) are shed before they can pull a fit.
    let mut rows_found: Vec<f64> = found.iter().map(|&(_, r)| r).collect();
    rows_found.sort_by(f64::total_cmp);
    let mut q = [rows_found[rows_found.len() / 2], 0.0, 0.0];
    let at = |q: &[f64; 3], c: f64| q[0] + q[1] * c + q[2] * c * c;
    for window in [60.0, 10.0, 4.0, 2.0] {
        let kept: Vec<(f64, f64)> =
            found.iter().copied().filter(|&(c, r)| (r - at(&q, c)).abs() <= window).collect();
        if kept.len() * 3 < cols {
            return None;
        }
        q = fit_quadratic(&kept)?;
    }
    let beams = found
        .iter()
        .filter(|&&(c, r)| (r - at(&q, c)).abs() <= 2.0)
        .map(|&(c, _)| c as usize)
        .collect();
    Some(SeabedFront { rows: (0..cols).map(|c| at(&q, c as f64)).collect(), beams })
}

/// Whether both ends and the middle of `segment` lie within `band_px` rows of the seabed's
/// near edge `front` (rows per beam).
fn along_front(segment: &Segment, front: &[f64], band_px: f64) -> bool {
    let mid = PixelPoint::new(
        0.5 * (segment.start.row + segment.end.row),
        0.5 * (segment.start.col + segment.end.col),
    );
    [segment.start, mid, segment.end].iter().all(|p| {
        let c = (p.col.round().max(0.0) as usize).min(front.len().saturating_sub(1));
        front.get(c).is_some_and(|r| (p.row - r).abs() <= band_px)
    })
}

/// Least-squares `r = a + b c + d c²` through `(c, r)` pairs; `None` for fewer than 3 or a
/// singular system.
fn fit_quadratic(points: &[(f64, f64)]) -> Option<[f64; 3]> {
    if points.len() < 3 {
        return None;
    }
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = nalgebra::Vector3::<f64>::zeros();
    for &(c, r) in points {
        let x = nalgebra::Vector3::new(1.0, c, c * c);
        ata += x * x.transpose();
        atb += x * r;
    }
    let q = ata.lu().solve(&atb)?;
    Some([q[0], q[1], q[2]])
}

/// Gaussian blur of a row-major `rows × cols` image (no blur for σ ≤ 0 or non-finite σ).
fn gaussian(rows: usize, cols: usize, data: Vec<f32>, sigma: f32) -> Vec<f32> {
    if !(sigma.is_finite() && sigma > 0.0) {
        return data;
    }
    match ImageBuffer::<Luma<f32>, Vec<f32>>::from_raw(cols as u32, rows as u32, data) {
        Some(img) => imageproc::filter::gaussian_blur_f32(&img, sigma.min(20.0)).into_raw(),
        None => vec![0.0; rows * cols],
    }
}

/// The ROI without its components that span half the beams or more, and the beam span of each
/// of those: such a band may be the seabed's near range, lit as brightly as an object when the
/// sonar looks steeply down, where an object covers a few beams.
fn without_seabed_bands(
    rows: usize,
    cols: usize,
    roi: &[bool],
) -> (Vec<bool>, Vec<(usize, usize)>) {
    let mut objects = roi.to_vec();
    let mut bands = Vec::new();
    for c in components(rows, cols, roi) {
        let (lo, hi) =
            c.iter().fold((cols, 0), |(lo, hi), &i| (lo.min(i % cols), hi.max(i % cols)));
        if 2 * (hi + 1 - lo) >= cols {
            bands.push((lo, hi));
            for i in c {
                objects[i] = false;
            }
        }
    }
    (objects, bands)
}

/// The seabed's return under every pixel: in each beam it depends on how far past the beam's
/// front (`front`, rows per beam; NaN in a beam that never meets the seabed, whose return is
/// none) the range lies, so at each such offset it is the median over the beams (an object's
/// few beams do not move it).
fn seabed_background(rows: usize, cols: usize, smoothed: &[f32], front: &[f64]) -> Vec<f32> {
    let span = rows as f64;
    let start: Vec<Option<isize>> = front
        .iter()
        .map(|r| r.is_finite().then(|| r.clamp(-span, 2.0 * span).round() as isize))
        .collect();
    let offsets = |r: usize, c: usize| start[c].map(|s| r as isize - s);
    let (lo, hi) = (0..cols).fold((isize::MAX, isize::MIN), |(lo, hi), c| match start[c] {
        Some(s) => (lo.min(-s), hi.max(rows as isize - 1 - s)),
        None => (lo, hi),
    });
    if lo > hi {
        return vec![0.0; rows * cols];
    }
    let profile: Vec<f32> = (lo..=hi)
        .map(|k| {
            let at: Vec<f32> = (0..cols)
                .filter_map(|c| {
                    let r = start[c]? + k;
                    (0..rows as isize).contains(&r).then(|| smoothed[r as usize * cols + c])
                })
                .collect();
            if at.is_empty() { 0.0 } else { quantile(&at, 0.5) }
        })
        .collect();
    (0..rows * cols)
        .map(|i| offsets(i / cols, i % cols).map_or(0.0, |k| profile[(k - lo) as usize]))
        .collect()
}

/// Whether a component of the ROI starts on the seabed's `front` (rows per beam): in at least
/// half of its beams, and at least [`MIN_BEAMS_BESIDE_BAND`] (all when it has fewer), its
/// nearest pixel lies within `tolerance_px` rows of the front.
fn starts_on_front(
    rows: usize,
    cols: usize,
    roi: &[bool],
    front: &[f64],
    tolerance_px: f64,
) -> bool {
    components(rows, cols, roi).iter().any(|c| {
        let mut first = vec![usize::MAX; cols];
        for &i in c {
            first[i % cols] = first[i % cols].min(i / cols);
        }
        let spanned: Vec<usize> = (0..cols).filter(|&k| first[k] != usize::MAX).collect();
        let on =
            spanned.iter().filter(|&&k| (first[k] as f64 - front[k]).abs() <= tolerance_px).count();
        2 * on >= spanned.len() && on >= MIN_BEAMS_BESIDE_BAND.min(spanned.len())
    })
}

/// Width of a beam over the depth of a range bin at the ROI's mean range: how much longer a
/// pixel step across beams is, in metres, than one along range (1 when unknown).
fn metric_aspect(geometry: &SonarGeometry, roi: &[bool], cols: usize) -> f64 {
    let (sum, n) = roi
        .iter()
        .enumerate()
        .filter(|(_, m)| **m)
        .fold((0.0, 0usize), |(s, n), (i, _)| (s + (i / cols) as f64, n + 1));
    if n == 0 || cols < 2 {
        return 1.0;
    }
    let range_m = geometry.range_of_row(sum / n as f64);
    let beam_rad = (geometry.azimuth_of_col((cols - 1) as f64) - geometry.azimuth_of_col(0.0))
        .abs()
        / (cols - 1) as f64;
    let aspect = range_m * beam_rad / geometry.range_step_m();
    if aspect.is_finite() && aspect > 0.0 { aspect } else { 1.0 }
}

/// The ROI grown into the pixels of `smoothed` at least their row's `thresholds` that connect
/// to it, holes filled: where an edge's bright side must lie.
fn edge_region(
    rows: usize,
    cols: usize,
    smoothed: &[f32],
    roi: &[bool],
    thresholds: &[f32],
) -> Vec<bool> {
    let mut region = roi.to_vec();
    let bright: Vec<bool> = smoothed
        .iter()
        .zip(roi)
        .enumerate()
        .map(|(i, (&v, &m))| {
            let t = thresholds.get(i / cols).copied().unwrap_or(0.0);
            m || (t > 0.0 && v >= t)
        })
        .collect();
    for c in components(rows, cols, &bright) {
        if c.iter().any(|&i| roi[i]) {
            for i in c {
                region[i] = true;
            }
        }
    }
    fill_holes(rows, cols, &mut region);
    region
}

/// The ROI mask, its threshold per range row and each row's background level (0 but for
/// [`RoiThreshold::Background`]): bright components of the smoothed image, holes filled.
fn region_of_interest(
    rows: usize,
    cols: usize,
    smoothed: &[f32],
    params: &FeatureParams,
) -> (Vec<bool>, Vec<f32>, Vec<f32>) {
    let peak = smoothed.iter().copied().fold(0.0f32, f32::max);
    let (thresholds, levels) = match params.roi_threshold {
        RoiThreshold::Background {
            level,
            spread_low,
            spread_high,
            spreads,
            percentile,
            fraction,
        } => {
            let rule = BackgroundRule {
                level,
                spread: (spread_low, spread_high),
                spreads,
                percentile,
                fraction,
            };
            row_background_thresholds(rows, cols, smoothed, &rule)
        }
        RoiThreshold::Auto { percentile, fraction } => {
            let t = otsu(smoothed)
                .max(fraction.clamp(0.0, 1.0) as f32 * quantile(smoothed, percentile));
            (vec![t; rows], vec![0.0; rows])
        }
        RoiThreshold::Otsu => (vec![otsu(smoothed); rows], vec![0.0; rows]),
        RoiThreshold::Absolute { value } => (vec![value; rows], vec![0.0; rows]),
    };
    let usable = thresholds.iter().all(|t| t.is_finite() && *t > 0.0);
    if peak < params.roi_min_peak || !usable {
        return (vec![false; rows * cols], thresholds, levels);
    }
    let bright: Vec<bool> =
        smoothed.iter().enumerate().map(|(i, &v)| v >= thresholds[i / cols]).collect();
    let mut components = components(rows, cols, &bright);
    components.sort_by_key(|c| std::cmp::Reverse(c.len()));
    let largest = components.first().map_or(0, Vec::len) as f64;
    let mut mask = vec![false; rows * cols];
    for c in components.iter().take(params.roi_max_components).filter(|c| {
        c.len() >= params.roi_min_area_px
            && c.len() as f64 >= params.roi_min_relative_area * largest
    }) {
        for &i in c {
            mask[i] = true;
        }
    }
    fill_holes(rows, cols, &mut mask);
    (mask, thresholds, levels)
}

/// The percentiles of [`RoiThreshold::Background`].
struct BackgroundRule {
    level: f64,
    spread: (f64, f64),
    spreads: f64,
    percentile: f64,
    fraction: f64,
}

/// Per range row of `smoothed`, the threshold of [`RoiThreshold::Background`] (the row's
/// level plus `spreads` spreads, at least `fraction` × the `percentile` value of the other
/// rows' pixels) and the level.
fn row_background_thresholds(
    rows: usize,
    cols: usize,
    smoothed: &[f32],
    rule: &BackgroundRule,
) -> (Vec<f32>, Vec<f32>) {
    // The brightest pixels of the frame, with their rows: the `percentile` value of the
    // frame without row r is the k-th of them not in row r.
    let rest = (rows - 1) * cols;
    let k = (((1.0 - rule.percentile.clamp(0.0, 1.0)) * (rest.max(1) - 1) as f64).round() as usize)
        .min(rest.saturating_sub(1));
    let mut order: Vec<usize> = (0..rows * cols).collect();
    let top = (k + cols + 1).min(order.len());
    if top < order.len() {
        order.select_nth_unstable_by(top, |&a, &b| smoothed[b].total_cmp(&smoothed[a]));
        order.truncate(top);
    }
    order.sort_by(|&a, &b| smoothed[b].total_cmp(&smoothed[a]));
    let fraction = rule.fraction.clamp(0.0, 1.0) as f32;
    (0..rows)
        .map(|r| {
            let row = &smoothed[r * cols..(r + 1) * cols];
            let level = quantile(row, rule.level);
            let spread = (quantile(row, rule.spread.1) - quantile(row, rule.spread.0)).max(0.0);
            let floor =
                order.iter().filter(|&&i| i / cols != r).nth(k).map_or(0.0, |&i| smoothed[i]);
            ((level + rule.spreads.max(0.0) as f32 * spread).max(fraction * floor), level)
        })
        .unzip()
}

/// Standard deviation over mean of the raw intensities inside the ROI, its border (2 px) left out.
fn speckle_contrast(rows: usize, cols: usize, raw: &[f32], roi: &[bool]) -> f32 {
    let outside: Vec<bool> = roi.iter().map(|m| !m).collect();
    let near_border = dilate(rows, cols, &outside, 2);
    let inner: Vec<f64> =
        raw.iter().zip(&near_border).filter(|(_, b)| !**b).map(|(v, _)| f64::from(*v)).collect();
    if inner.len() < 16 {
        return 0.0;
    }
    let n = inner.len() as f64;
    let mean = inner.iter().sum::<f64>() / n;
    let var = inner.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    if mean > 0.0 { (var.sqrt() / mean) as f32 } else { 0.0 }
}

/// Value at quantile `q` (0..1) of `values`.
fn quantile(values: &[f32], q: f64) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    let k = ((q.clamp(0.0, 1.0) * (v.len() - 1) as f64).round() as usize).min(v.len() - 1);
    *v.select_nth_unstable_by(k, f32::total_cmp).1
}

/// Otsu's threshold over a 256-bin histogram of `[0, max]`.
fn otsu(values: &[f32]) -> f32 {
    let max = values.iter().copied().fold(0.0f32, f32::max);
    if max <= 0.0 {
        return 0.0;
    }
    let mut hist = [0f64; 256];
    for &v in values {
        hist[((v / max * 255.0) as usize).min(255)] += 1.0;
    }
    let total: f64 = hist.iter().sum();
    let sum_all: f64 = hist.iter().enumerate().map(|(i, h)| i as f64 * h).sum();
    let (mut w0, mut sum0, mut best, mut best_k) = (0.0, 0.0, -1.0, 0);
    for (k, h) in hist.iter().enumerate() {
        w0 += h;
        sum0 += k as f64 * h;
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0, (sum_all - sum0) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best {
            best = between;
            best_k = k;
        }
    }
    (best_k as f32 + 1.0) / 256.0 * max
}

/// 8-connected components of the `true` pixels, as lists of row-major indices.
fn components(rows: usize, cols: usize, on: &[bool]) -> Vec<Vec<usize>> {
    let mut seen = vec![false; rows * cols];
    let mut out = Vec::new();
    for start in 0..rows * cols {
        if !on[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        let (mut stack, mut members) = (vec![start], Vec::new());
        while let Some(i) = stack.pop() {
            members.push(i);
            for j in neighbours(rows, cols, i, true) {
                if on[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        out.push(members);
    }
    out
}

/// Indices of the 8- (or 4-) neighbours of pixel `i`.
fn neighbours(rows: usize, cols: usize, i: usize, eight: bool) -> impl Iterator<Item = usize> {
    let (r, c) = ((i / cols) as isize, (i % cols) as isize);
    let offsets: &[(isize, isize)] = if eight {
        &[(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    } else {
        &[(-1, 0), (0, -1), (0, 1), (1, 0)]
    };
    offsets.iter().filter_map(move |&(dr, dc)| {
        let (rr, cc) = (r + dr, c + dc);
        (rr >= 0 && cc >= 0 && rr < rows as isize && cc < cols as isize)
            .then(|| rr as usize * cols + cc as usize)
    })
}

/// Sets the pixels not reachable from the image border through unmasked pixels (holes).
fn fill_holes(rows: usize, cols: usize, mask: &mut [bool]) {
    let mut outside = vec![false; rows * cols];
    let mut stack: Vec<usize> = (0..rows * cols)
        .filter(|&i| {
            let (r, c) = (i / cols, i % cols);
            (r == 0 || c == 0 || r + 1 == rows || c + 1 == cols) && !mask[i]
        })
        .collect();
    for &i in &stack {
        outside[i] = true;
    }
    while let Some(i) = stack.pop() {
        for j in neighbours(rows, cols, i, false) {
            if !mask[j] && !outside[j] {
                outside[j] = true;
                stack.push(j);
            }
        }
    }
    for (m, o) in mask.iter_mut().zip(&outside) {
        *m = !*o;
    }
}

/// Square dilation of a mask by `k` pixels.
fn dilate(rows: usize, cols: usize, mask: &[bool], k: usize) -> Vec<bool> {
    let mut horizontal = vec![false; rows * cols];
    for r in 0..rows {
        for c in (0..cols).filter(|&c| mask[r * cols + c]) {
            for cc in c.saturating_sub(k)..(c + k + 1).min(cols) {
                horizontal[r * cols + cc] = true;
            }
        }
    }
    let mut out = vec![false; rows * cols];
    for r in 0..rows {
        for c in (0..cols).filter(|&c| horizontal[r * cols + c]) {
            for rr in r.saturating_sub(k)..(r + k + 1).min(rows) {
                out[rr * cols + c] = true;
            }
        }
    }
    out
}

/// Gradient of a full-contrast (0 → 255) step after Canny's σ = 1.4 blur, in Sobel units.
const CANNY_FULL_STEP: f32 = 8.0 * 255.0 / (2.506_628 * 1.4);
/// σ of the blur inside imageproc's Canny.
const CANNY_SIGMA: f32 = 1.4;

/// Canny edges of the image, above each row's background `levels`, near the edge region whose
/// bright side lies in it, moved to sub-pixel positions and cleared near the fan border.
fn subpixel_edges(
    rows: usize,
    cols: usize,
    image: &[f32],
    levels: &[f32],
    roi: &[bool],
    region: &[bool],
    params: &FeatureParams,
) -> EdgeMap {
    let margin = params.roi_margin_px.min(32);
    let keep = dilate(rows, cols, region, margin);
    // Contrast above the background: a full step is from the row's level to the ROI's peak.
    let smoothed: Vec<f32> = image
        .iter()
        .enumerate()
        .map(|(i, &v)| (v - levels.get(i / cols).copied().unwrap_or(0.0)).max(0.0))
        .collect();
    let peak = quantile(
        &smoothed.iter().zip(roi).filter(|(_, m)| **m).map(|(v, _)| *v).collect::<Vec<_>>(),
        0.99,
    )
    .max(1e-6);
    let scaled: Vec<f32> = smoothed.iter().map(|&v| (v / peak * 255.0).clamp(0.0, 255.0)).collect();
    let gray: Vec<u8> = scaled.iter().map(|&v| v.round() as u8).collect();
    let mut map = EdgeMap::new(rows, cols);
    let Some(gray) = image::GrayImage::from_raw(cols as u32, rows as u32, gray) else {
        return map;
    };
    let low = params.canny_low.max(0.0) * CANNY_FULL_STEP;
    let high = params.canny_high.max(params.canny_low).max(0.0) * CANNY_FULL_STEP;
    let canny = imageproc::edges::canny(&gray, low, high);

    // Gradient magnitude of the same blur, in floating point, for the sub-pixel step.
    let blurred = gaussian(rows, cols, scaled, CANNY_SIGMA);
    let at = |r: isize, c: isize| {
        blurred
            [r.clamp(0, rows as isize - 1) as usize * cols + c.clamp(0, cols as isize - 1) as usize]
    };
    let grad = |r: usize, c: usize| {
        let (r, c) = (r as isize, c as isize);
        (0.5 * (at(r + 1, c) - at(r - 1, c)), 0.5 * (at(r, c + 1) - at(r, c - 1)))
    };
    let magnitude: Vec<f32> = (0..rows * cols)
        .map(|i| {
            let (gr, gc) = grad(i / cols, i % cols);
            gr.hypot(gc)
        })
        .collect();
    let sample = |r: f64, c: f64| bilinear(rows, cols, &magnitude, r, c);

    let m = params.fan_margin_px;
    for r in m..rows.saturating_sub(m) {
        for c in m..cols.saturating_sub(m) {
            if canny.get_pixel(c as u32, r as u32)[0] == 0 || !keep[r * cols + c] {
                continue;
            }
            let (gr, gc) = grad(r, c);
            let norm = gr.hypot(gc);
            // The bright side (up the gradient) must reach the edge region within the margin.
            let bright_side = norm > 0.0
                && (0..=margin.max(1)).any(|k| {
                    let t = k as f32 / norm;
                    let (rr, cc) = (r as f32 + t * gr, c as f32 + t * gc);
                    let (ri, ci) = (rr.round() as isize, cc.round() as isize);
                    ri >= 0
                        && ci >= 0
                        && (ri as usize) < rows
                        && (ci as usize) < cols
                        && region[ri as usize * cols + ci as usize]
                });
            if !bright_side {
                continue;
            }
            let mut offset = 0.0;
            if norm > 0.0 {
                let (nr, nc) = (f64::from(gr / norm), f64::from(gc / norm));
                let (rf, cf) = (r as f64, c as f64);
                let (minus, centre, plus) = (
                    sample(rf - nr, cf - nc),
                    f64::from(magnitude[r * cols + c]),
                    sample(rf + nr, cf + nc),
                );
                let curvature = minus - 2.0 * centre + plus;
                if curvature < 0.0 {
                    offset = (0.5 * (minus - plus) / curvature).clamp(-0.5, 0.5);
                }
                map.set(r, c, PixelPoint::new(rf + offset * nr, cf + offset * nc));
            } else {
                map.set(r, c, PixelPoint::new(r as f64, c as f64));
            }
        }
    }
    map
}

fn bilinear(rows: usize, cols: usize, data: &[f32], r: f64, c: f64) -> f64 {
    let r = r.clamp(0.0, (rows - 1) as f64);
    let c = c.clamp(0.0, (cols - 1) as f64);
    let (r0, c0) = (r.floor() as usize, c.floor() as usize);
    let (r1, c1) = ((r0 + 1).min(rows - 1), (c0 + 1).min(cols - 1));
    let (tr, tc) = (r - r0 as f64, c - c0 as f64);
    let v = |rr: usize, cc: usize| f64::from(data[rr * cols + cc]);
    (1.0 - tr) * ((1.0 - tc) * v(r0, c0) + tc * v(r0, c1))
        + tr * ((1.0 - tc) * v(r1, c0) + tc * v(r1, c1))
}

/// Segments with their supporting edge points, and the blur σ of the image they came from.
struct Lines<'a> {
    segments: &'a [Segment],
    support: &'a [Vec<PixelPoint>],
    /// `support`, point for point, where a corner's lines are fitted to it (see
    /// [`relocate_on_profile`]; the same points when no profile image is used).
    fitted: &'a [Vec<PixelPoint>],
    blur_px: f64,
    /// Metres across a beam per metre along a range bin (see [`metric_aspect`]): corner angles
    /// are measured after stretching columns by it.
    aspect: f64,
    /// The image's geometry, to fit corner lines in the fan plane (see [`fan_point`]); `None`
    /// fits them in pixels.
    geometry: Option<&'a SonarGeometry>,
}

/// A row-major image to sample intensity profiles on.
#[derive(Clone, Copy)]
struct Profile<'a> {
    rows: usize,
    cols: usize,
    data: &'a [f32],
}

/// Half-length of the stretch of a segment, either side of an edge point, its intensity profile is
/// averaged over, pixels.
const PROFILE_HALF_LENGTH_PX: i32 = 3;
/// How far across its segment an edge point may move onto a step, pixels.
const PROFILE_MAX_SHIFT_PX: f64 = 1.5;
/// Step of the profile samples across the segment, pixels.
const PROFILE_STEP_PX: f64 = 0.25;

/// `p` moved across its segment (unit direction `dir`, pixels) onto the strongest intensity step
/// there. The profile across the segment is sampled every [`PROFILE_STEP_PX`] over
/// ±([`PROFILE_MAX_SHIFT_PX`] + 1) px and averaged over ±[`PROFILE_HALF_LENGTH_PX`] px along it;
/// its fall (bright to dark, the side decided by the whole window) splits into lobes — where it
/// exceeds a third of its peak, widened down both flanks to the minima beside — and the lobe of
/// most mass whose centroid lies within [`PROFILE_MAX_SHIFT_PX`] gives the new position: the
/// centroid of the fall is where an area-sampled step lies, whatever blur spreads it. `p`
/// itself when no lobe qualifies.
fn relocate_on_profile(profile: &Profile, p: &PixelPoint, dir: (f64, f64)) -> PixelPoint {
    let normal = (-dir.1, dir.0);
    let reach = PROFILE_MAX_SHIFT_PX + 1.0;
    let n = (2.0 * reach / PROFILE_STEP_PX).round() as usize + 1;
    let t_of = |j: usize| -reach + j as f64 * PROFILE_STEP_PX;
    let values: Vec<f64> = (0..n)
        .map(|j| {
            let t = t_of(j);
            let sum: f64 = (-PROFILE_HALF_LENGTH_PX..=PROFILE_HALF_LENGTH_PX)
                .map(|u| {
                    let u = f64::from(u);
                    bilinear(
                        profile.rows,
                        profile.cols,
                        profile.data,
                        p.row + t * normal.0 + u * dir.0,
                        p.col + t * normal.1 + u * dir.1,
                    )
                })
                .sum();
            sum / f64::from(2 * PROFILE_HALF_LENGTH_PX + 1)
        })
        .collect();
    // The fall between consecutive samples, at their midpoints, oriented bright to dark.
    let mut fall: Vec<f64> = values.windows(2).map(|w| w[0] - w[1]).collect();
    if fall.iter().sum::<f64>() < 0.0 {
        fall.iter_mut().for_each(|f| *f = -*f);
    }
    let peak = fall.iter().copied().fold(0.0f64, f64::max);
    if peak <= 0.0 {
        return *p;
    }
    let mut best: Option<(f64, f64)> = None; // (mass, centroid)
    let mut j = 0;
    while j < fall.len() {
        if fall[j] <= peak / 3.0 {
            j += 1;
            continue;
        }
        // The core above a third of the peak, widened down its flanks to the minima either side:
        // the whole fall of one step, however the samples straddle it.
        let (mut lo, mut hi) = (j, j);
        while hi + 1 < fall.len() && fall[hi + 1] > peak / 3.0 {
            hi += 1;
        }
        j = hi + 1;
        while lo > 0 && fall[lo - 1] > 0.0 && fall[lo - 1] <= fall[lo] {
            lo -= 1;
        }
        while hi + 1 < fall.len() && fall[hi + 1] > 0.0 && fall[hi + 1] <= fall[hi] {
            hi += 1;
        }
        let (mut mass, mut moment) = (0.0, 0.0);
        for (k, f) in fall.iter().enumerate().take(hi + 1).skip(lo) {
            mass += f;
            moment += f * (t_of(k) + 0.5 * PROFILE_STEP_PX);
        }
        let centroid = moment / mass;
        if centroid.abs() <= PROFILE_MAX_SHIFT_PX && best.is_none_or(|(m, _)| mass > m) {
            best = Some((mass, centroid));
        }
    }
    best.map_or(*p, |(_, t)| PixelPoint::new(p.row + t * normal.0, p.col + t * normal.1))
}

/// The point of the fan plane (metres, `row` = `r cos θ` along the boresight, `col` = `r sin θ`
/// across it) where pixel `p` lies. A straight 3D edge images as a curve in range × azimuth: its
/// range along it is convex (nearer in the middle than the chord through its ends), by up to
/// `L² / (8 r)` — half a range bin for the paper's 110 mm edges at 1.35 m — so lines fitted in
/// pixels cross early. In the fan plane the same edge is straight up to the `1 / cos φ` stretch of
/// its elevation φ (within 0.8 % at ±7°, and nearly constant along an edge).
fn fan_point(geometry: &SonarGeometry, p: &PixelPoint) -> PixelPoint {
    let (r, theta) = (geometry.range_of_row(p.row), geometry.azimuth_of_col(p.col));
    PixelPoint::new(r * theta.cos(), r * theta.sin())
}

/// The pixel at fan-plane point `q` (inverse of [`fan_point`]).
fn fan_pixel(geometry: &SonarGeometry, q: &PixelPoint) -> PixelPoint {
    let (r, theta) = (q.row.hypot(q.col), q.col.atan2(q.row));
    PixelPoint::new(geometry.row_of_range(r), geometry.col_of_azimuth(theta))
}

/// Sine of the angle between pixel directions `a` and `b` `(d_row, d_col)` once columns are
/// stretched `aspect` times (metric image plane).
fn metric_sin(a: (f64, f64), b: (f64, f64), aspect: f64) -> f64 {
    let (a, b) = ((a.0, a.1 * aspect), (b.0, b.1 * aspect));
    let n = a.0.hypot(a.1) * b.0.hypot(b.1);
    if n > 0.0 { (a.0 * b.1 - a.1 * b.0).abs() / n } else { 0.0 }
}

/// A line through `point` with unit direction `(d_row, d_col)`.
type Line = (PixelPoint, (f64, f64));

/// Merges segment endpoints into features; returns their positions and the feature pairs joined
/// by a segment.
fn merge_endpoints(
    rows: usize,
    cols: usize,
    lines: &Lines,
    seabed_front: Option<&[f64]>,
    params: &FeatureParams,
) -> (Vec<PixelPoint>, Vec<[usize; 2]>) {
    let segments = lines.segments;
    let ends: Vec<(usize, PixelPoint)> =
        segments.iter().enumerate().flat_map(|(s, seg)| [(s, seg.start), (s, seg.end)]).collect();
    let min_sin = params.min_corner_angle_deg.to_radians().sin().abs();
    let radius = params.merge_radius_px.max(0.0);
    let reach = params.corner_reach_px.max(radius);
    let line_of = |s: usize| -> Line { (segments[s].start, segments[s].direction()) };
    let mut parent: Vec<usize> = (0..ends.len()).collect();
    for i in 0..ends.len() {
        for j in i + 1..ends.len() {
            let ((si, pi), (sj, pj)) = (ends[i], ends[j]);
            if si == sj {
                continue;
            }
            let close = pi.distance(&pj) <= radius
                || intersection(&[line_of(si), line_of(sj)], min_sin, lines.aspect)
                    .is_some_and(|x| x.distance(&pi) <= reach && x.distance(&pj) <= reach);
            if close {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    // Clusters of endpoints: the endpoints, and the summed length of their segments.
    let mut clusters: Vec<(Vec<usize>, f64)> = Vec::new();
    let mut cluster_of = vec![usize::MAX; ends.len()];
    let mut root_cluster = std::collections::HashMap::new();
    for i in 0..ends.len() {
        let root = find(&mut parent, i);
        let k = *root_cluster.entry(root).or_insert_with(|| {
            clusters.push((Vec::new(), 0.0));
            clusters.len() - 1
        });
        cluster_of[i] = k;
        clusters[k].0.push(i);
        clusters[k].1 += segments[ends[i].0].length_px();
    }
    let margin = params.feature_margin_px.max(0.0);
    let on_seabed_front = |p: &PixelPoint| {
        seabed_front.is_some_and(|front| {
            let c = (p.col.round().max(0.0) as usize).min(cols - 1);
            (p.row - front[c]).abs() <= params.seabed_band_px
        })
    };
    let inside = |p: &PixelPoint| {
        p.row >= margin
            && p.col >= margin
            && p.row <= (rows - 1) as f64 - margin
            && p.col <= (cols - 1) as f64 - margin
    };
    let mut kept: Vec<(PixelPoint, f64, usize)> = Vec::new();
    for (k, (members, support)) in clusters.iter().enumerate() {
        let n = members.len() as f64;
        let mean = members.iter().fold(PixelPoint::new(0.0, 0.0), |acc, &i| {
            PixelPoint::new(acc.row + ends[i].1.row / n, acc.col + ends[i].1.col / n)
        });
        let mut segs: Vec<usize> = members.iter().map(|&i| ends[i].0).collect();
        if let [only] = members.as_slice() {
            // A lone end on another segment (an inner edge ending on the outline): a corner too.
            segs.extend(crossed_segment(lines, ends[*only], min_sin, reach));
        }
        let at = refine_corner(lines, &segs, min_sin, params.corner_clearance_sigmas)
            .filter(|x| x.distance(&mean) <= 2.0 * reach);
        let p = at.unwrap_or(mean);
        // On the seabed's front only a corner is kept: a lone end there is where the front broke
        // the outline's segment, a corner of the object may sit on the front too.
        if inside(&p) && !(at.is_none() && on_seabed_front(&p)) {
            kept.push((p, *support, k));
        }
    }
    kept.sort_by(|a, b| b.1.total_cmp(&a.1));
    kept.truncate(params.max_features.min(MAX_FEATURES));
    let mut feature_of_cluster = vec![usize::MAX; clusters.len()];
    for (f, (_, _, k)) in kept.iter().enumerate() {
        feature_of_cluster[*k] = f;
    }
    let mut edges = Vec::new();
    for s in 0..segments.len() {
        let (a, b) =
            (feature_of_cluster[cluster_of[2 * s]], feature_of_cluster[cluster_of[2 * s + 1]]);
        if a != usize::MAX && b != usize::MAX && a != b {
            let e = [a.min(b), a.max(b)];
            if !edges.contains(&e) {
                edges.push(e);
            }
        }
    }
    (kept.into_iter().map(|(p, _, _)| p).collect(), edges)
}

/// The segment, other than `end`'s own, whose line `end`'s segment crosses (at an angle whose
/// metric sine reaches `min_sin`) within `reach` of `end` and between its two ends; the nearest
/// such crossing.
fn crossed_segment(
    lines: &Lines,
    end: (usize, PixelPoint),
    min_sin: f64,
    reach: f64,
) -> Option<usize> {
    let (own, at) = end;
    let line_of = |s: usize| -> Line { (lines.segments[s].start, lines.segments[s].direction()) };
    (0..lines.segments.len())
        .filter(|&t| t != own)
        .filter_map(|t| {
            let x = intersection(&[line_of(own), line_of(t)], min_sin, lines.aspect)?;
            let seg = &lines.segments[t];
            let (d, len) = (seg.direction(), seg.length_px());
            let along = (x.row - seg.start.row) * d.0 + (x.col - seg.start.col) * d.1;
            let d_end = x.distance(&at);
            (d_end <= reach && along >= 0.0 && along <= len).then_some((t, d_end))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(t, _)| t)
}

/// The corner where segments `segs` meet: the intersection of their lines, each line refitted on
/// its edge points away from the corner (and from its far end) where the blur bends the edge.
/// `None` when no two of them cross at an angle whose sine reaches `min_sin`.
fn refine_corner(
    lines: &Lines,
    segs: &[usize],
    min_sin: f64,
    clearance_sigmas: f64,
) -> Option<PixelPoint> {
    let base: Vec<Line> =
        segs.iter().map(|&s| (lines.segments[s].start, lines.segments[s].direction())).collect();
    let mut corner = intersection(&base, min_sin, lines.aspect)?;
    // Lines are fitted and crossed in the fan plane when the geometry is known (see
    // [`fan_point`]), else in pixels; which points are fitted is decided in pixels, where the
    // blur acts.
    let to_plane = |p: &PixelPoint| lines.geometry.map_or(*p, |g| fan_point(g, p));
    let from_plane = |q: &PixelPoint| lines.geometry.map_or(*q, |g| fan_pixel(g, q));
    let plane_aspect = if lines.geometry.is_some() { 1.0 } else { lines.aspect };
    let base_plane: Vec<Line> = segs
        .iter()
        .map(|&s| {
            let (a, b) = (to_plane(&lines.segments[s].start), to_plane(&lines.segments[s].end));
            let (dr, dc) = (b.row - a.row, b.col - a.col);
            let n = dr.hypot(dc);
            (a, if n > 0.0 { (dr / n, dc / n) } else { (0.0, 0.0) })
        })
        .collect();
    for _ in 0..3 {
        let refitted: Vec<Line> = segs
            .iter()
            .zip(&base)
            .zip(&base_plane)
            .map(|((&s, line), plane_line)| {
                // The sharpest angle (in pixels, where the blur acts) this line makes with the
                // others it forms a corner with sets how far the blur reaches.
                let sin = base
                    .iter()
                    .filter(|o| metric_sin(line.1, o.1, lines.aspect) >= min_sin)
                    .map(|o| (line.1.0 * o.1.1 - line.1.1 * o.1.0).abs())
                    .fold(1.0f64, f64::min)
                    .max(0.05);
                let seg = &lines.segments[s];
                let clear = (clearance_sigmas.max(0.0) * lines.blur_px / sin)
                    .min(seg.length_px() / 2.0 - 1.5);
                let far = if seg.start.distance(&corner) > seg.end.distance(&corner) {
                    seg.start
                } else {
                    seg.end
                };
                let pts: Vec<PixelPoint> = lines.support[s]
                    .iter()
                    .zip(&lines.fitted[s])
                    .filter(|(p, _)| {
                        p.distance(&corner) > clear && p.distance(&far) > clear.min(3.0)
                    })
                    .map(|(_, q)| to_plane(q))
                    .collect();
                fit_points(&pts.iter().collect::<Vec<_>>()).unwrap_or(*plane_line)
            })
            .collect();
        corner = from_plane(&intersection(&refitted, min_sin, plane_aspect)?);
    }
    Some(corner)
}

/// Total-least-squares line of at least three points.
fn fit_points(points: &[&PixelPoint]) -> Option<Line> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let (mr, mc) = points.iter().fold((0.0, 0.0), |(a, b), p| (a + p.row / n, b + p.col / n));
    let (mut srr, mut scc, mut src) = (0.0, 0.0, 0.0);
    for p in points {
        let (dr, dc) = (p.row - mr, p.col - mc);
        srr += dr * dr;
        scc += dc * dc;
        src += dr * dc;
    }
    if srr + scc < 1e-12 {
        return None;
    }
    let angle = 0.5 * (2.0 * src).atan2(srr - scc);
    Some((PixelPoint::new(mr, mc), (angle.cos(), angle.sin())))
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// Least-squares intersection of lines, if at least two of them cross at an angle whose sine is
/// at least `min_sin` once columns are stretched `aspect` times.
fn intersection(lines: &[Line], min_sin: f64, aspect: f64) -> Option<PixelPoint> {
    let crossing = (0..lines.len()).any(|i| {
        (i + 1..lines.len()).any(|j| metric_sin(lines[i].1, lines[j].1, aspect) >= min_sin)
    });
    if !crossing {
        return None;
    }
    // Minimise Σ (n_k · (x − p_k))² with n_k the unit normal of line k.
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (p, d) in lines {
        let (nr, nc) = (-d.1, d.0);
        let proj = nr * p.row + nc * p.col;
        a11 += nr * nr;
        a12 += nr * nc;
        a22 += nc * nc;
        b1 += nr * proj;
        b2 += nc * proj;
    }
    let det = a11 * a22 - a12 * a12;
    if det.abs() < 1e-12 {
        return None;
    }
    Some(PixelPoint::new((a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det))
}

/// The overlay of the `features_view{k}.png` artifact: the frame in grey, enlarged `scale` times
/// (clamped to 1..=8), with the ROI outline in yellow, Canny edges in blue, segments in green,
/// the seabed's front (when one was predicted or found) in magenta and features as red circles.
/// Row 0 (nearest range) is at the top.
///
/// `found` should come from [`extract_features`] on the same image; masks of another size are not
/// drawn.
pub fn draw_features(image: &PolarImage, found: &Features, scale: u32) -> RgbImage {
    let s = scale.clamp(1, 8) as usize;
    let (rows, cols) = (image.rows, image.cols);
    let same = found.rows == rows && found.cols == cols && image.data.len() == rows * cols;
    let mask_at = |m: &Vec<bool>, i: usize| same && m.len() == rows * cols && m[i];
    let roi_border = |i: usize| {
        mask_at(&found.roi_mask, i)
            && (neighbours(rows, cols, i, false).count() < 4
                || neighbours(rows, cols, i, false).any(|j| !found.roi_mask[j]))
    };
    let mut out = RgbImage::new((cols * s) as u32, (rows * s) as u32);
    for i in 0..rows * cols {
        let v = image.data.get(i).copied().filter(|v| v.is_finite()).unwrap_or(0.0);
        let g = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        let colour = if roi_border(i) {
            Rgb([255, 220, 0])
        } else if mask_at(&found.edge_mask, i) {
            Rgb([60, 140, 255])
        } else {
            Rgb([g, g, g])
        };
        let (r, c) = (i / cols, i % cols);
        for dy in 0..s {
            for dx in 0..s {
                out.put_pixel((c * s + dx) as u32, (r * s + dy) as u32, colour);
            }
        }
    }
    let to_canvas =
        |p: &PixelPoint| (((p.col + 0.5) * s as f64) as f32, ((p.row + 0.5) * s as f64) as f32);
    if let Some(front) = found.seabed_front.as_ref().filter(|f| same && f.len() == cols) {
        let inside = |r: f64| r.is_finite() && r >= 0.0 && r <= (rows - 1) as f64;
        for (c, pair) in front.windows(2).enumerate() {
            if inside(pair[0]) && inside(pair[1]) {
                let a = to_canvas(&PixelPoint::new(pair[0], c as f64));
                let b = to_canvas(&PixelPoint::new(pair[1], (c + 1) as f64));
                imageproc::drawing::draw_line_segment_mut(&mut out, a, b, Rgb([255, 0, 255]));
            }
        }
    }
    for seg in &found.segments {
        let (a, b) = (to_canvas(&seg.start), to_canvas(&seg.end));
        imageproc::drawing::draw_line_segment_mut(&mut out, a, b, Rgb([0, 230, 0]));
    }
    for f in &found.features {
        let (x, y) = to_canvas(&PixelPoint::new(f.row, f.col));
        let centre = (x.round() as i32, y.round() as i32);
        imageproc::drawing::draw_hollow_circle_mut(
            &mut out,
            centre,
            3 * s as i32,
            Rgb([255, 0, 0]),
        );
        imageproc::drawing::draw_filled_circle_mut(
            &mut out,
            centre,
            (s as i32 / 2).max(0),
            Rgb([255, 0, 0]),
        );
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn geometry(rows: usize, cols: usize) -> SonarGeometry {
        SonarGeometry::uniform(0.5, 3.0, rows, cols, 30f64.to_radians(), 14f64.to_radians())
    }

    #[test]
    fn only_a_segment_lying_along_the_seabed_front_is_the_fronts() {
        // A front rising from row 100 by a row every 4 beams; a band of 3 rows.
        let front: Vec<f64> = (0..128).map(|c| 100.0 + c as f64 / 4.0).collect();
        let seg = |(r0, c0): (f64, f64), (r1, c1): (f64, f64)| Segment {
            start: PixelPoint::new(r0, c0),
            end: PixelPoint::new(r1, c1),
            pixels: 10,
        };
        assert!(along_front(&seg((101.0, 0.0), (114.5, 60.0)), &front, 3.0));
        // An outline edge ending on the front, one crossing it, one beside it.
        assert!(!along_front(&seg((60.0, 40.0), (110.0, 40.0)), &front, 3.0));
        assert!(!along_front(&seg((90.0, 30.0), (130.0, 50.0)), &front, 3.0));
        assert!(!along_front(&seg((105.0, 0.0), (119.0, 60.0)), &front, 3.0));
        // Ends past the last beam are judged by it, not refused.
        assert!(along_front(&seg((131.0, 120.0), (133.0, 140.0)), &front, 3.0));
    }

    #[test]
    fn the_seabed_front_is_found_beside_an_object_and_not_in_open_water() {
        // A seabed from row 120 + (c − 64)² / 200 on, an object over beams 50..80 from row 60
        // to 200 hiding it there, and the shadow behind the object dark to row 300.
        let (rows, cols) = (400, 128);
        let front = |c: usize| 120.0 + ((c as f64 - 64.0).powi(2)) / 200.0;
        let mut data = vec![0.0f32; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                let object = (50..80).contains(&c) && (60..200).contains(&r);
                let shadow = (50..80).contains(&c) && (200..300).contains(&r);
                data[r * cols + c] = if object {
                    0.8
                } else if !shadow && r as f64 >= front(c) {
                    0.2
                } else {
                    0.0
                };
            }
        }
        let smoothed = gaussian(rows, cols, data.clone(), 1.5);
        let object: Vec<bool> = data.iter().map(|&v| v > 0.5).collect();
        let found = seabed_front(rows, cols, &smoothed, &object).expect("a seabed");
        for c in [0, 30, 64, 100, 127] {
            let row = found.rows[c];
            assert!((row - (front(c).ceil() - 0.5)).abs() < 0.75, "beam {c}: {row}");
        }
        assert!(found.beams.len() >= 90 && found.beams.iter().all(|c| !(50..80).contains(c)));
        // The same object in open water: no front (the object's own top is blocked).
        let open: Vec<f32> = data.iter().map(|&v| if v > 0.5 { v } else { 0.0 }).collect();
        let smoothed = gaussian(rows, cols, open, 1.5);
        assert!(seabed_front(rows, cols, &smoothed, &object).is_none());
    }

    #[test]
    fn a_seabed_lit_as_brightly_as_the_object_yields_no_features() {
        // A rectangle in open water, and beyond it a seabed whose near edge (row 150 +
        // (c − 64)² / 200) is as bright as the rectangle in the middle beams, fading with range
        // and towards the sides of the fan (where its front is farther): a sonar looking steeply
        // down. Its bright band spans most beams and the front continues beside it, so it is
        // the seabed: subtracted, not taken for an object.
        let (rows, cols) = (400, 128);
        let v = [(60.5, 40.25), (60.5, 70.75), (110.0, 70.75), (110.0, 40.25)];
        let mut img = polygon_image(rows, cols, &v, 0.7);
        for r in 0..rows {
            for c in 0..cols {
                let x = (c as f64 - 64.0) / 64.0;
                let past = r as f64 - (150.0 + 64.0 * 64.0 * x * x / 200.0);
                if past >= 0.0 {
                    img.set(r, c, (0.7 * (1.0 - 0.8 * x * x) * (-past / 40.0).exp()) as f32);
                }
            }
        }
        // One threshold for the whole frame (the image-only seabed test is for it: a row's own
        // background leaves out a band across the fan, see below).
        let global = FeatureParams { roi_threshold: auto_threshold(), ..FeatureParams::default() };
        let geometry = geometry(rows, cols);
        let found = extract_features(&img, &geometry, &global).expect("valid image");
        assert_eq!(found.features.len(), 4, "{:?}", found.features);
        for p in v {
            assert!(nearest(&found.features, p) < 1.0, "{p:?}: {:?}", found.features);
        }
        let beyond_front = |found: &Features| {
            (0..rows * cols).filter(|&i| found.roi_mask[i] && i / cols >= 150).count()
        };
        assert_eq!(beyond_front(&found), 0);
        // Left in, the seabed's band is one more bright region of the ROI.
        let kept = FeatureParams { subtract_lit_seabed: false, ..global };
        assert!(
            beyond_front(&extract_features(&img, &geometry, &kept).expect("valid image")) > 1000
        );
    }

    /// The single threshold of the whole frame, as before [`RoiThreshold::Background`].
    fn auto_threshold() -> RoiThreshold {
        RoiThreshold::Auto { percentile: 0.999, fraction: 0.5 }
    }

    #[test]
    fn an_object_across_most_of_the_fan_in_open_water_is_not_the_seabed() {
        // 105 of 128 beams: a band by its width, but no seabed front continues beside it. (Its
        // corners are fitted in pixels: edges of constant range over 0.4 rad are arcs in the fan
        // plane, no straight 3D edge.)
        // With one threshold for the frame: judged by its own rows' background (the default),
        // an object covering more than three quarters of its rows is their background.
        let v = [(60.5, 10.25), (60.5, 115.75), (110.0, 115.75), (110.0, 10.25)];
        let img = polygon_image(400, 128, &v, 0.7);
        let params = FeatureParams {
            fan_plane_corners: false,
            roi_threshold: auto_threshold(),
            ..FeatureParams::default()
        };
        let found = extract_features(&img, &geometry(400, 128), &params).expect("valid image");
        assert_eq!(found.features.len(), 4, "{:?}", found.features);
        for p in v {
            assert!(nearest(&found.features, p) < 1.0, "{p:?}: {:?}", found.features);
        }
    }

    #[test]
    fn the_seabed_front_predicted_from_a_rolled_pose_is_subtracted_and_drawn() {
        // A sonar pitched 35° down and rolled 60° over a flat seabed 0.6 m below: the seabed's
        // band (0.5, 30 rows deep) enters the fan along a slanted front; a rectangle (0.8)
        // stands nearer than the front. With the pose its front is fitted, the band subtracted,
        // and only the rectangle's corners remain; left in, the band is one more region.
        let (rows, cols) = (400, 128);
        let g = geometry(rows, cols);
        let rotation = crate::core::geometry::pose::rotation_from_ypr_deg([0.0, -35.0, 60.0]);
        let up = nalgebra::Vector3::z();
        let front = super::super::seabed::front_rows(&g, &rotation, &up, 0.6);
        // The front runs from row 149 in the first beam to row 42 in the last.
        assert!(front.iter().all(|r| r.is_finite() && (40.0..150.0).contains(r)), "{front:?}");
        let far = front[5..26].iter().copied().fold(f64::INFINITY, f64::min).floor() - 12.0;
        let v = [(far - 50.5, 5.25), (far - 50.5, 25.75), (far, 25.75), (far, 5.25)];
        let mut img = polygon_image(rows, cols, &v, 0.8);
        for r in 0..rows {
            for (c, f) in front.iter().enumerate() {
                let past = r as f64 - f;
                if (0.0..30.0).contains(&past) {
                    img.set(r, c, img.get(r, c).max(0.5));
                }
            }
        }
        let band = |f: &Features| {
            (0..rows * cols)
                .filter(|&i| f.roi_mask[i] && (i / cols) as f64 >= front[i % cols] + 3.0)
                .count()
        };
        let params = pixel_params();
        let found = extract_features_seen_from(&img, &g, Some(&rotation), &params).expect("valid");
        let fitted = found.seabed_front.as_ref().expect("a front");
        for (c, (a, b)) in fitted.iter().zip(&front).enumerate() {
            if b.is_finite() && (0.0..rows as f64).contains(b) {
                assert!((a - b).abs() < 2.0, "beam {c}: {a:.1} for {b:.1}");
            }
        }
        assert_eq!(band(&found), 0);
        assert_eq!(found.features.len(), 4, "{:?}", found.features);
        for p in v {
            assert!(nearest(&found.features, p) < 1.0, "{p:?}: {:?}", found.features);
        }
        let overlay = draw_features(&img, &found, 1);
        assert!(overlay.pixels().filter(|p| p.0 == [255, 0, 255]).count() > 60, "magenta front");
        let kept = FeatureParams { subtract_lit_seabed: false, ..params };
        let found = extract_features_seen_from(&img, &g, Some(&rotation), &kept).expect("valid");
        assert!(band(&found) > 1000, "{}", band(&found));
    }

    #[test]
    fn a_background_brightening_with_range_is_judged_row_by_row() {
        // A triangle (0.9) over speckle whose mean rises from 0.05 in the near rows to 0.5 in
        // the far ones (gain and a log display): one threshold for the frame (half the peak)
        // lets the ROI grow over the far rows' speckle; each row's own background does not.
        let (rows, cols) = (300, 96);
        let v = [(60.3, 20.6), (112.7, 34.2), (75.1, 70.4)];
        let tri = polygon_image(rows, cols, &v, 0.9);
        let g = geometry(rows, cols);
        let mut old_shares = Vec::new();
        for seed in 1..=3 {
            let mut img = tri.clone();
            for r in 0..rows {
                let background = 0.05 + 0.45 * r as f32 / (rows - 1) as f32;
                for c in 0..cols {
                    let i = r * cols + c;
                    img.data[i] = img.data[i].max(background);
                }
            }
            speckle(&mut img, 0.0, seed);
            let global = FeatureParams { roi_threshold: auto_threshold(), ..pixel_params() };
            let old = extract_features(&img, &g, &global).expect("valid image");
            let roi_share = |f: &Features| {
                f.roi_mask.iter().filter(|&&m| m).count() as f64 / (rows * cols) as f64
            };
            old_shares.push(roi_share(&old));
            let found = extract_features(&img, &g, &pixel_params()).expect("valid image");
            assert!(roi_share(&found) < 0.05, "seed {seed}: {:.3}", roi_share(&found));
            assert!(found.roi_row_thresholds[250] > found.roi_row_thresholds[20]);
            for p in v {
                let d = nearest(&found.features, p);
                assert!(d < 2.5, "seed {seed}: {p:?} missed by {d:.2}: {:?}", found.features);
            }
        }
        assert!(old_shares.iter().any(|s| *s > 0.1), "{old_shares:?}");
    }

    /// A filled polygon, anti-aliased by 8×8 supersampling, intensity `value` on black.
    /// Vertices are `(row, col)` in pixel-centre coordinates.
    pub(crate) fn polygon_image(
        rows: usize,
        cols: usize,
        vertices: &[(f64, f64)],
        value: f32,
    ) -> PolarImage {
        let mut img = PolarImage::zeros(rows, cols);
        let inside = |r: f64, c: f64| {
            let n = vertices.len();
            let mut sign = 0.0;
            for k in 0..n {
                let (a, b) = (vertices[k], vertices[(k + 1) % n]);
                let cross = (b.0 - a.0) * (c - a.1) - (b.1 - a.1) * (r - a.0);
                if sign == 0.0 {
                    sign = cross.signum();
                } else if cross * sign < 0.0 {
                    return false;
                }
            }
            true
        };
        for r in 0..rows {
            for c in 0..cols {
                let mut hits = 0;
                for i in 0..8 {
                    for j in 0..8 {
                        let (rr, cc) = (
                            r as f64 - 0.5 + (i as f64 + 0.5) / 8.0,
                            c as f64 - 0.5 + (j as f64 + 0.5) / 8.0,
                        );
                        hits += usize::from(inside(rr, cc));
                    }
                }
                img.set(r, c, value * hits as f32 / 64.0);
            }
        }
        img
    }

    /// A filled polygon whose sides are straight in the fan plane of `geometry` (as the image of a
    /// flat face near elevation 0 is), vertices `(row, col)` in pixels, anti-aliased by 8×8
    /// supersampling, intensity `value` on black.
    pub(crate) fn fan_polygon_image(
        geometry: &SonarGeometry,
        vertices: &[(f64, f64)],
        value: f32,
    ) -> PolarImage {
        let v: Vec<PixelPoint> =
            vertices.iter().map(|&(r, c)| fan_point(geometry, &PixelPoint::new(r, c))).collect();
        let mut img = PolarImage::zeros(geometry.rows, geometry.beams());
        for r in 0..geometry.rows {
            for c in 0..geometry.beams() {
                let mut hits = 0;
                for i in 0..8 {
                    for j in 0..8 {
                        let px = PixelPoint::new(
                            r as f64 - 0.5 + (f64::from(i) + 0.5) / 8.0,
                            c as f64 - 0.5 + (f64::from(j) + 0.5) / 8.0,
                        );
                        let q = fan_point(geometry, &px);
                        let side = |k: usize| {
                            let (a, b) = (&v[k], &v[(k + 1) % v.len()]);
                            ((b.row - a.row) * (q.col - a.col) - (b.col - a.col) * (q.row - a.row))
                                .signum()
                        };
                        let first = side(0);
                        hits += usize::from((1..v.len()).all(|k| side(k) == first));
                    }
                }
                img.set(r, c, value * hits as f32 / 64.0);
            }
        }
        img
    }

    /// Parameters for polygons drawn straight in pixels ([`polygon_image`]): their corners are
    /// fitted in pixels, not in the fan plane where such sides would be curved.
    fn pixel_params() -> FeatureParams {
        FeatureParams { fan_plane_corners: false, ..FeatureParams::default() }
    }

    fn nearest(features: &[Feature], p: (f64, f64)) -> f64 {
        features.iter().map(|f| (f.row - p.0).hypot(f.col - p.1)).fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn triangle_vertices_are_found_to_a_pixel() {
        let v = [(30.3, 20.6), (82.7, 34.2), (45.1, 70.4)];
        let g = geometry(120, 96);
        let img = polygon_image(120, 96, &v, 0.9);
        let found = extract_features(&img, &g, &pixel_params()).expect("valid image");
        assert_eq!(found.features.len(), 3, "{:?}", found.features);
        for p in v {
            let d = nearest(&found.features, p);
            assert!(d < 1.0, "vertex {p:?} missed by {d:.2} px: {:?}", found.features);
        }
        assert_eq!(found.edges.len(), 3, "{:?}", found.edges);
        for f in &found.features {
            assert!((f.range_m - g.range_of_row(f.row)).abs() < 1e-12);
            assert!((f.azimuth_rad - g.azimuth_of_col(f.col)).abs() < 1e-12);
        }
    }

    /// Multiplies every pixel by Rayleigh speckle of mean 1 and adds Rayleigh background of mean
    /// `background` (seeded, deterministic).
    pub(crate) fn speckle(img: &mut PolarImage, background: f32, seed: u64) {
        let mut state = seed;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((state >> 11) as f64 + 0.5) / 2f64.powi(53)
        };
        let mut rayleigh = move |mean: f64| {
            mean * (2.0 / std::f64::consts::PI).sqrt() * (-2.0 * uniform().ln()).sqrt()
        };
        for v in &mut img.data {
            *v = (f64::from(*v) * rayleigh(1.0) + rayleigh(f64::from(background))).min(1.0) as f32;
        }
    }

    #[test]
    fn speckled_triangle_vertices_are_still_found() {
        let v = [(30.3, 20.6), (82.7, 34.2), (45.1, 70.4)];
        let g = geometry(120, 96);
        let mut worst = 0.0f64;
        for seed in 1..=5 {
            let mut img = polygon_image(120, 96, &v, 0.6);
            speckle(&mut img, 0.05, seed);
            let params = pixel_params();
            let found = extract_features(&img, &g, &params).expect("valid image");
            for p in v {
                let d = nearest(&found.features, p);
                worst = worst.max(d);
                assert!(
                    d < 2.0,
                    "seed {seed}: vertex {p:?} missed by {d:.2} px: {:?}",
                    found.features
                );
            }
            assert!(found.features.len() <= 4, "seed {seed}: {:?}", found.features);
        }
        eprintln!("speckled triangle: worst vertex error {worst:.2} px");
    }

    #[test]
    fn rectangle_corners_are_found_and_nothing_else() {
        let v = [(20.5, 15.25), (20.5, 60.75), (70.0, 60.75), (70.0, 15.25)];
        let img = polygon_image(100, 80, &v, 0.7);
        let found = extract_features(&img, &geometry(100, 80), &FeatureParams::default())
            .expect("valid image");
        assert_eq!(found.features.len(), 4, "{:?}", found.features);
        for p in v {
            assert!(nearest(&found.features, p) < 1.0, "{p:?}: {:?}", found.features);
        }
    }

    #[test]
    fn the_fan_border_never_yields_features() {
        // A quadrilateral cut by the first beams and by the far end of the range window, and a
        // triangle cut by the last beam: only the corners inside the fan are features.
        let cut = [(40.2, -10.0), (40.2, 30.3), (130.0, 30.3), (130.0, -10.0)];
        let img_a = polygon_image(110, 90, &cut, 0.8);
        let wedge = polygon_image(110, 90, &[(10.0, 60.4), (30.0, 100.0), (50.0, 60.4)], 0.8);
        let mut img = img_a.clone();
        for (d, w) in img.data.iter_mut().zip(&wedge.data) {
            *d = d.max(*w);
        }
        let params = FeatureParams::default();
        let found = extract_features(&img, &geometry(110, 90), &params).expect("valid image");
        let m = params.feature_margin_px;
        for f in &found.features {
            assert!(
                f.row >= m && f.col >= m && f.row <= 109.0 - m && f.col <= 89.0 - m,
                "feature on the fan border: {f:?}"
            );
        }
        // The inner corner of the cut quadrilateral and the wedge's inner vertices survive.
        for p in [(40.2, 30.3), (10.0, 60.4), (50.0, 60.4)] {
            assert!(nearest(&found.features, p) < 1.5, "{p:?}: {:?}", found.features);
        }
        assert!(found.features.len() <= 3, "{:?}", found.features);
        // Edges reach the fan margin but not into it.
        for (i, _) in found.edge_mask.iter().enumerate().filter(|(_, e)| **e) {
            let (r, c) = (i / 90, i % 90);
            assert!(r >= params.fan_margin_px && c >= params.fan_margin_px);
            assert!(r < 110 - params.fan_margin_px && c < 90 - params.fan_margin_px);
        }
    }

    #[test]
    fn a_dark_or_noisy_frame_yields_nothing_and_bad_sizes_are_refused() {
        let g = geometry(64, 48);
        let dark = PolarImage::zeros(64, 48);
        let found = extract_features(&dark, &g, &FeatureParams::default()).expect("valid");
        assert!(found.features.is_empty());
        let mut junk = PolarImage::zeros(64, 48);
        for (i, v) in junk.data.iter_mut().enumerate() {
            *v = if i % 7 == 0 { f32::NAN } else { ((i * 37 % 101) as f32 / 101.0) * 0.03 };
        }
        let found = extract_features(&junk, &g, &FeatureParams::default()).expect("valid");
        assert!(found.features.is_empty(), "{:?}", found.features);
        let wrong = PolarImage::zeros(63, 48);
        assert!(matches!(
            extract_features(&wrong, &g, &FeatureParams::default()),
            Err(FeatureError::SizeMismatch { .. })
        ));
        let tiny = PolarImage::zeros(4, 4);
        assert!(matches!(
            extract_features(&tiny, &geometry(4, 4), &FeatureParams::default()),
            Err(FeatureError::TooSmall { .. })
        ));
    }

    /// A 40 × 30 image whose columns hold `value(col)`.
    fn columns(value: impl Fn(usize) -> f32) -> (usize, usize, Vec<f32>) {
        let (rows, cols) = (40, 30);
        (rows, cols, (0..rows * cols).map(|i| value(i % cols)).collect())
    }

    #[test]
    fn an_edge_point_moves_onto_the_area_sampled_step_across_its_segment() {
        // Bright up to col 10.3 (pixel c spans c ± 0.5): pixel 10 is 80 % bright.
        let (rows, cols, data) = columns(|c| match c {
            0..=9 => 1.0,
            10 => 0.8 * 1.0 + 0.2 * 0.1,
            _ => 0.1,
        });
        let profile = Profile { rows, cols, data: &data };
        for start in [9.6, 10.3, 11.2] {
            let moved = relocate_on_profile(&profile, &PixelPoint::new(20.0, start), (1.0, 0.0));
            assert!((moved.col - 10.3).abs() < 0.02, "from {start}: {moved:?}");
            assert!((moved.row - 20.0).abs() < 1e-9);
        }
    }

    #[test]
    fn of_two_steps_within_reach_the_strongest_is_taken() {
        // A bright face, a dim one two beams wide (a face seen nearly edge-on), then nothing:
        // steps at 9.5 (1 → 0.3) and 11.5 (0.3 → 0). Canny's blur puts one edge between them.
        let (rows, cols, data) = columns(|c| match c {
            0..=9 => 1.0,
            10 | 11 => 0.3,
            _ => 0.0,
        });
        let profile = Profile { rows, cols, data: &data };
        let moved = relocate_on_profile(&profile, &PixelPoint::new(20.0, 10.3), (1.0, 0.0));
        assert!((moved.col - 9.5).abs() < 0.02, "{moved:?}");
        // A flat image leaves the point where it was.
        let (rows, cols, flat) = columns(|_| 0.5);
        let profile = Profile { rows, cols, data: &flat };
        let p = PixelPoint::new(20.0, 10.3);
        assert_eq!(relocate_on_profile(&profile, &p, (1.0, 0.0)), p);
    }

    #[test]
    fn an_inner_brightness_step_ending_on_the_outline_is_a_corner() {
        // A dim face with a bright one over its upper part (two faces adding up in the same
        // range bins): the outline is straight through the end of the step, which only the step
        // reveals.
        let outline = [(20.0, 20.3), (90.0, 20.3), (90.0, 70.6), (20.0, 70.6)];
        let bright = [(20.0, 20.3), (60.4, 20.3), (30.2, 70.6), (20.0, 70.6)];
        let (g, dim, top) = (geometry(120, 96), polygon_image(120, 96, &outline, 0.35), {
            polygon_image(120, 96, &bright, 0.55)
        });
        let mut img = dim.clone();
        for (d, t) in img.data.iter_mut().zip(&top.data) {
            *d += *t;
        }
        let found = extract_features(&img, &g, &pixel_params()).expect("valid image");
        let d = nearest(&found.features, (60.4, 20.3));
        eprintln!("inner corner missed by {d:.2} px: {:?}", found.features);
        assert!(d < 1.0, "inner corner missed by {d:.2} px: {:?}", found.features);
        // With the edge region shrunk to the ROI (the old behaviour) the dim face is lost: its
        // far corner is not found.
        let old = FeatureParams { edge_region_fraction: 1.0, ..pixel_params() };
        let found = extract_features(&img, &g, &old).expect("valid image");
        assert!(nearest(&found.features, (90.0, 20.3)) > 3.0, "{:?}", found.features);
    }

    #[test]
    fn a_corner_blunt_in_pixels_but_sharp_in_metres_is_found() {
        // ARIS-like cells: 2 mm range bins, 0.25° beams at 1.5 m (6.5 mm): the outline turns by
        // 15° in pixels at (200, 40) but by ~42° in metres.
        let g = SonarGeometry::uniform(1.0, 2.0, 512, 128, 32f64.to_radians(), 14f64.to_radians());
        let v = [(100.0, 40.0), (200.0, 40.0), (300.0, 67.0), (300.0, 90.0), (100.0, 90.0)];
        let img = polygon_image(512, 128, &v, 0.8);
        let found = extract_features(&img, &g, &pixel_params()).expect("valid image");
        let d = nearest(&found.features, (200.0, 40.0));
        assert!(d < 1.5, "blunt-in-pixels corner missed by {d:.2} px: {:?}", found.features);
        // Measured in pixels (aspect 1: a geometry whose range bins are as wide as its beams),
        // the same 15° turn is no corner.
        let square = SonarGeometry::uniform(1.0, 2.0, 512, 128, 0.166, 0.24);
        let found = extract_features(&img, &square, &pixel_params()).expect("valid");
        assert!(nearest(&found.features, (200.0, 40.0)) > 3.0, "{:?}", found.features);
    }

    #[test]
    fn corners_of_a_blurred_polygon_are_unbiased() {
        // Each vertex within 0.3 px although the blur (σ = 1.5 px) rounds every corner.
        let v = [(30.3, 20.6), (82.7, 34.2), (75.4, 80.1), (35.1, 70.4)];
        let g = geometry(120, 110);
        let sharp = polygon_image(120, 110, &v, 0.8);
        let img = PolarImage { data: gaussian(120, 110, sharp.data, 1.5), ..sharp };
        let found = extract_features(&img, &g, &pixel_params()).expect("valid image");
        assert_eq!(found.features.len(), 4, "{:?}", found.features);
        for p in v {
            let d = nearest(&found.features, p);
            eprintln!("blurred polygon: vertex {p:?} off by {d:.3} px");
            assert!(d < 0.3, "vertex {p:?} off by {d:.3} px: {:?}", found.features);
        }
    }

    #[test]
    fn corners_of_straight_edges_curved_by_the_polar_image_are_unbiased() {
        // A triangle with straight 110–120 mm sides in the fan plane at 1.24–1.36 m (what a flat
        // 3D face at elevation 0 images as), drawn in range × azimuth pixels of an ARIS-like
        // geometry (2 mm bins, 0.25° beams): its sides bow toward the sonar by up to 0.6 bin.
        let g = SonarGeometry::uniform(1.1, 1.5, 205, 64, 16f64.to_radians(), 14f64.to_radians());
        let in_plane = [(1.24, -0.03), (1.31, 0.06), (1.36, -0.04)];
        let corners: Vec<PixelPoint> =
            in_plane.iter().map(|&(y, x)| fan_pixel(&g, &PixelPoint::new(y, x))).collect();
        let px: Vec<(f64, f64)> = corners.iter().map(|p| (p.row, p.col)).collect();
        let img = fan_polygon_image(&g, &px, 0.8);
        let worst = |params: &FeatureParams| {
            let found = extract_features(&img, &g, params).expect("valid image");
            assert_eq!(found.features.len(), 3, "{:?}", found.features);
            corners.iter().map(|p| nearest(&found.features, (p.row, p.col))).fold(0.0, f64::max)
        };
        let in_fan_plane = worst(&FeatureParams::default());
        let in_pixels = worst(&FeatureParams { fan_plane_corners: false, ..Default::default() });
        eprintln!(
            "curved sides: worst corner {in_fan_plane:.3} px (lines in pixels: {in_pixels:.3})"
        );
        // Tolerance: 0.4 px (0.8 mm in range) for lines fitted in the fan plane; lines fitted in
        // pixels miss by more (1.3 px).
        assert!(in_fan_plane < 0.4, "worst corner off by {in_fan_plane:.3} px");
        assert!(in_pixels > in_fan_plane, "{in_pixels:.3} vs {in_fan_plane:.3}");
    }

    #[test]
    fn the_overlay_marks_features_segments_and_roi() {
        let v = [(30.3, 20.6), (82.7, 34.2), (45.1, 70.4)];
        let img = polygon_image(120, 96, &v, 0.9);
        let found = extract_features(&img, &geometry(120, 96), &FeatureParams::default())
            .expect("valid image");
        let overlay = draw_features(&img, &found, 2);
        assert_eq!(overlay.dimensions(), (192, 240));
        let count = |rgb: [u8; 3]| overlay.pixels().filter(|p| p.0 == rgb).count();
        assert!(count([255, 0, 0]) > 20, "feature markers");
        assert!(count([0, 230, 0]) > 100, "segments");
        assert!(count([255, 220, 0]) > 100, "ROI outline");
        let f = found.features[0];
        let px = overlay.get_pixel(((f.col + 0.5) * 2.0) as u32, ((f.row + 0.5) * 2.0) as u32);
        assert_eq!(px.0, [255, 0, 0]);
    }
}
