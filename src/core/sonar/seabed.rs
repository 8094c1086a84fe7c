//! Where the seabed enters a view's fan, predicted from the view's pose: a plane below the
//! sonar (world +z up), tilted at most a few degrees, at a height fitted to the intensity rises
//! along the beams. The feature extractor ([`super::features`]) uses the front to tell the
//! seabed's band from an object; the front found from the image alone (no pose) lives there.
//!
//! In the sonar frame a beam of azimuth θ looks along `d(θ, φ) = (cos φ sin θ, cos φ cos θ,
//! sin φ)` for every elevation `|φ| ≤ aperture / 2`. A plane with unit normal `n` (sonar frame)
//! a height `h` below the sonar is met along `d` at range `h / (−n · d)` when `−n · d > 0`, so
//! the beam's first seabed return lies at `h / max_φ(−n · d)`: its lower aperture edge when the
//! sonar is level, but any elevation once it rolls.

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::geometry::SonarGeometry;

/// Tunables of [`fit_front`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SeabedFrontParams {
    /// Largest tilt of the seabed from the world's horizontal tried, degrees (at most 45). More
    /// fits sloping seabeds, and lets an object's near edge pass for a front more easily.
    pub max_tilt_deg: f64,
    /// At least this many beams must show an intensity rise on the fitted front for it to count.
    /// Fewer admits an object's near edge (a handful of beams) as the seabed's.
    pub min_beams: usize,
    /// And at least this fraction of the beams in which the fitted front lies inside the frame
    /// must show it: a real front rises in most of them (but where an object hides it), while
    /// a plane fitted to a few chance rises (streaks, speckle, an object's edge) crosses many
    /// beams that show nothing there. Less admits such chance fronts; more loses a front
    /// largely hidden by objects.
    pub min_beam_fraction: f64,
    /// A beam's rise lies on the front when it is within this many range bins of it. The front
    /// is blurred by the pulse and by the vertical beam pattern's fall at the aperture's edge.
    pub tolerance_px: f64,
}

impl Default for SeabedFrontParams {
    fn default() -> Self {
        Self { max_tilt_deg: 15.0, min_beams: 6, min_beam_fraction: 1.0 / 3.0, tolerance_px: 3.0 }
    }
}

/// A seabed front fitted by [`fit_front`].
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedFront {
    /// Row of the first seabed return in every beam (fractional, possibly outside the frame);
    /// NaN where the beam never meets the plane.
    pub rows: Vec<f64>,
    /// The beams whose own rise lies on it.
    pub beams: Vec<usize>,
    /// Height of the sonar above the plane, metres, along its normal.
    pub height_m: f64,
    /// The plane's upward unit normal, world frame.
    pub normal_in_world: Vector3<f64>,
}

/// Per beam of `geometry`, `max_φ(−n · d(θ, φ))` over the aperture for the unit normal
/// `n_in_sonar` (see the module doc); the beam meets the plane only where it is positive.
pub fn downward_reach(geometry: &SonarGeometry, n_in_sonar: &Vector3<f64>) -> Vec<f64> {
    let half = geometry.elevation_fov_rad / 2.0;
    geometry
        .beam_azimuths_rad
        .iter()
        .map(|&theta| {
            let a = -(n_in_sonar.x * theta.sin() + n_in_sonar.y * theta.cos());
            let b = -n_in_sonar.z;
            let value = |phi: f64| a * phi.cos() + b * phi.sin();
            let best = b.atan2(a).clamp(-half, half);
            value(best).max(value(-half)).max(value(half))
        })
        .collect()
}

/// Per beam, the row of the first return of the plane with unit normal `normal_in_world` lying
/// `height_m` below a sonar rotated `world_from_sonar`; NaN where the beam never meets it.
///
/// ```
/// use avrecon::core::geometry::pose::rotation_from_ypr_deg;
/// use avrecon::core::sonar::SonarGeometry;
/// use avrecon::core::sonar::seabed::front_rows;
/// use nalgebra::Vector3;
/// // Pitched 30° down over a flat seabed 1 m below: the middle beam's lower aperture edge
/// // (7° below the boresight) meets it first, at 1 / sin 37°.
/// let g = SonarGeometry::uniform(0.5, 3.0, 500, 3, 0.5, 14f64.to_radians());
/// let rows = front_rows(&g, &rotation_from_ypr_deg([0.0, -30.0, 0.0]), &Vector3::z(), 1.0);
/// assert!((rows[1] - g.row_of_range(1.0 / 37f64.to_radians().sin())).abs() < 1e-9);
/// // Looking up, no beam meets it.
/// let up = front_rows(&g, &rotation_from_ypr_deg([0.0, 30.0, 0.0]), &Vector3::z(), 1.0);
/// assert!(up.iter().all(|r| r.is_nan()));
/// ```
pub fn front_rows(
    geometry: &SonarGeometry,
    world_from_sonar: &Rotation3<f64>,
    normal_in_world: &Vector3<f64>,
    height_m: f64,
) -> Vec<f64> {
    let n = world_from_sonar.inverse() * normal_in_world;
    downward_reach(geometry, &n)
        .into_iter()
        .map(|g| if g > 1e-6 { geometry.row_of_range(height_m / g) } else { f64::NAN })
        .collect()
}

/// Rows of the mean-intensity rises along each beam of `smoothed` (row-major `rows × cols`):
/// local maxima of the mean over the next 6 rows minus that over the previous 6, at least 3
/// standard deviations of the 24 rows before; the 3 strongest per beam, at the step's middle.
pub fn beam_rises(rows: usize, cols: usize, smoothed: &[f32]) -> Vec<Vec<f64>> {
    const W: usize = 6;
    (0..cols)
        .map(|c| {
            let mut prefix = vec![0.0f64; rows + 1];
            let mut prefix_sq = vec![0.0f64; rows + 1];
            for r in 0..rows {
                let v = f64::from(smoothed[r * cols + c]);
                prefix[r + 1] = prefix[r] + v;
                prefix_sq[r + 1] = prefix_sq[r] + v * v;
            }
            let mean = |a: usize, b: usize| (prefix[b] - prefix[a]) / (b - a) as f64;
            let rise: Vec<f64> = (0..rows)
                .map(|r| if r < W || r + W > rows { 0.0 } else { mean(r, r + W) - mean(r - W, r) })
                .collect();
            let mut found: Vec<(f64, f64)> = (W..(rows + 1).saturating_sub(W))
                .filter(|&r| {
                    let around = r.saturating_sub(W)..(r + W + 1).min(rows);
                    rise[r] > 0.0 && around.into_iter().all(|k| rise[k] <= rise[r])
                })
                .filter(|&r| {
                    let a = r.saturating_sub(4 * W);
                    let m = mean(a, r);
                    let var = ((prefix_sq[r] - prefix_sq[a]) / (r - a) as f64 - m * m).max(0.0);
                    rise[r] >= 3.0 * var.sqrt()
                })
                .map(|r| (rise[r], r as f64 - 0.5))
                .collect();
            found.sort_by(|a, b| b.0.total_cmp(&a.0));
            found.into_iter().take(3).map(|(_, r)| r).collect()
        })
        .collect()
}

/// A seabed plane tried by [`fit_front`]: how well it agrees (beams, −residual), the slopes of
/// its normal (`n ∝ (−sx, −sy, 1)` in the world) and its height below the sonar, metres.
struct Hypothesis {
    key: (usize, f64),
    slopes: (f64, f64),
    height_m: f64,
}

/// How well a front explains the rises: beams with a rise within the tolerance, and the summed
/// squared row distance of the nearest such rise.
fn agreement(front: &[f64], rises: &[Vec<f64>], tolerance_px: f64) -> (usize, f64, Vec<usize>) {
    let mut beams = Vec::new();
    let mut residual = 0.0;
    for (c, (row, candidates)) in front.iter().zip(rises).enumerate() {
        let nearest = candidates.iter().map(|r| (r - row).abs()).fold(f64::INFINITY, f64::min);
        if nearest <= tolerance_px {
            beams.push(c);
            residual += nearest * nearest;
        }
    }
    (beams.len(), residual, beams)
}

/// The seabed front of a view rotated `world_from_sonar` that best explains the rises along its
/// beams (see [`beam_rises`]): over the plane normals tilted at most `max_tilt_deg` from the
/// world's +z (a grid of about 2.6°, then of 0.5° around the best), the height that puts the
/// front on the most beams' rises (each strongest rise tried as the one that fixes it), refined
/// by least squares on those beams. `None` when fewer than `min_beams` beams agree, or fewer
/// than `min_beam_fraction` of those the front crosses inside the frame.
pub fn fit_front(
    geometry: &SonarGeometry,
    world_from_sonar: &Rotation3<f64>,
    rises: &[Vec<f64>],
    params: &SeabedFrontParams,
) -> Option<PredictedFront> {
    let max_slope = params.max_tilt_deg.clamp(0.0, 45.0).to_radians().tan();
    let sonar_from_world = world_from_sonar.inverse();
    let tolerance = params.tolerance_px.max(0.0);
    let step_m = geometry.range_step_m();
    let mut best: Option<Hypothesis> = None;
    let consider = |sx: f64, sy: f64, best: &mut Option<Hypothesis>| {
        if sx.hypot(sy) > max_slope + 1e-12 {
            return;
        }
        let n = sonar_from_world * Vector3::new(-sx, -sy, 1.0).normalize();
        let reach = downward_reach(geometry, &n);
        let front_of = |h: f64| -> Vec<f64> {
            reach
                .iter()
                .map(|&g| if g > 1e-6 { geometry.row_of_range(h / g) } else { f64::NAN })
                .collect()
        };
        for (c, candidates) in rises.iter().enumerate() {
            let (Some(&row), g) = (candidates.first(), reach[c]) else { continue };
            if g <= 1e-6 {
                continue;
            }
            let h = geometry.range_of_row(row) * g;
            let (count, residual, beams) = agreement(&front_of(h), rises, tolerance);
            if count < 2 {
                continue;
            }
            // Least squares on the agreeing beams' nearest rises: range ≈ h / g.
            let (mut num, mut den) = (0.0, 0.0);
            for &b in &beams {
                let predicted = geometry.row_of_range(h / reach[b]);
                let nearest = rises[b]
                    .iter()
                    .copied()
                    .min_by(|x, y| (x - predicted).abs().total_cmp(&(y - predicted).abs()))
                    .unwrap_or(predicted);
                num += geometry.range_of_row(nearest) / reach[b];
                den += 1.0 / (reach[b] * reach[b]);
            }
            let h_fit = if den > 0.0 { num / den } else { h };
            let (fit_count, fit_residual, _) = agreement(&front_of(h_fit), rises, tolerance);
            let (key, h) = if (fit_count, -fit_residual) >= (count, -residual) {
                ((fit_count, -fit_residual), h_fit)
            } else {
                ((count, -residual), h)
            };
            if best.as_ref().is_none_or(|b| key > b.key) {
                *best = Some(Hypothesis { key, slopes: (sx, sy), height_m: h });
            }
        }
    };
    let coarse = (max_slope / 6.0).max(1e-3);
    let k = (max_slope / coarse).round() as i32;
    for i in -k..=k {
        for j in -k..=k {
            consider(f64::from(i) * coarse, f64::from(j) * coarse, &mut best);
        }
    }
    let (sx0, sy0) = best.as_ref()?.slopes;
    let fine = coarse / 5.0;
    for i in -5..=5 {
        for j in -5..=5 {
            consider(sx0 + f64::from(i) * fine, sy0 + f64::from(j) * fine, &mut best);
        }
    }
    let Hypothesis { key: (count, _), slopes: (sx, sy), height_m } = best?;
    if count < params.min_beams.max(1) || !(height_m.is_finite() && height_m > step_m) {
        return None;
    }
    let normal_in_world = Vector3::new(-sx, -sy, 1.0).normalize();
    let rows = front_rows(geometry, world_from_sonar, &normal_in_world, height_m);
    let (_, _, beams) = agreement(&rows, rises, tolerance);
    let crossing = rows.iter().filter(|r| (0.0..geometry.rows as f64).contains(*r)).count();
    let needed = (params.min_beam_fraction.clamp(0.0, 1.0) * crossing as f64).ceil() as usize;
    (beams.len() >= params.min_beams.max(1).max(needed)).then_some(PredictedFront {
        rows,
        beams,
        height_m,
        normal_in_world,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::pose::rotation_from_ypr_deg;

    fn aris() -> SonarGeometry {
        SonarGeometry::uniform(0.5, 3.0, 500, 96, 30f64.to_radians(), 14f64.to_radians())
    }

    /// Brute-force first return: the smallest range at which any elevation of the beam meets
    /// the plane, by sampling the aperture finely.
    fn first_return_m(
        g: &SonarGeometry,
        world_from_sonar: &Rotation3<f64>,
        n: &Vector3<f64>,
        h: f64,
        theta: f64,
    ) -> Option<f64> {
        let half = g.elevation_fov_rad / 2.0;
        (0..=20_000)
            .filter_map(|k| {
                let phi = -half + 2.0 * half * f64::from(k) / 20_000.0;
                let d = Vector3::new(phi.cos() * theta.sin(), phi.cos() * theta.cos(), phi.sin());
                let down = -(world_from_sonar * d).dot(n);
                (down > 1e-9).then(|| h / down)
            })
            .min_by(f64::total_cmp)
    }

    #[test]
    fn the_predicted_front_is_the_first_return_of_every_beam_for_any_roll_and_tilt() {
        let g = aris();
        for (ypr, tilt) in [
            ([0.0, -30.0, 0.0], [0.0, 0.0]),
            ([40.0, -50.0, 70.0], [0.1, -0.05]),
            ([200.0, -20.0, -85.0], [-0.2, 0.1]),
        ] {
            let r = rotation_from_ypr_deg(ypr);
            let n = Vector3::new(tilt[0], tilt[1], 1.0).normalize();
            let rows = front_rows(&g, &r, &n, 0.8);
            for (c, &theta) in g.beam_azimuths_rad.iter().enumerate() {
                match first_return_m(&g, &r, &n, 0.8, theta) {
                    Some(range) => {
                        let expected = g.row_of_range(range);
                        assert!((rows[c] - expected).abs() < 0.05, "{ypr:?} beam {c}");
                    }
                    None => assert!(rows[c].is_nan(), "{ypr:?} beam {c}: {}", rows[c]),
                }
            }
        }
    }

    /// A frame dark before the front of `n`, `h` and lit after it, with an object's bright
    /// rectangle nearer than the front over beams 40..52.
    fn seabed_frame(g: &SonarGeometry, r: &Rotation3<f64>, n: &Vector3<f64>, h: f64) -> Vec<f32> {
        let front = front_rows(g, r, n, h);
        let (rows, cols) = (g.rows, g.beams());
        let mut data = vec![0.02f32; rows * cols];
        for row in 0..rows {
            for c in 0..cols {
                if (row as f64) >= front[c] && row as f64 <= front[c] + 80.0 {
                    data[row * cols + c] = 0.3;
                }
                if (40..52).contains(&c) && (100..160).contains(&row) {
                    data[row * cols + c] = 0.8;
                }
            }
        }
        data
    }

    #[test]
    fn the_fitted_front_recovers_height_and_tilt_and_needs_enough_beams() {
        let g = aris();
        let r = rotation_from_ypr_deg([30.0, -40.0, 50.0]);
        let n = Vector3::new(0.12, -0.05, 1.0).normalize();
        let data = seabed_frame(&g, &r, &n, 0.9);
        let rises = beam_rises(g.rows, g.beams(), &data);
        let found = fit_front(&g, &r, &rises, &SeabedFrontParams::default()).expect("a front");
        let truth = front_rows(&g, &r, &n, 0.9);
        let worst = found
            .rows
            .iter()
            .zip(&truth)
            .filter(|(_, t)| (0.0..g.rows as f64).contains(*t))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1.5, "worst front row off by {worst:.2}");
        assert!(found.beams.len() >= 30, "{:?}", found.beams);
        // Only the object: its near edge spans 12 beams but no plane below the sonar puts its
        // front there across them, or too few beams agree once more are required.
        let mut object = vec![0.02f32; g.rows * g.beams()];
        for row in 100..160 {
            for c in 40..52 {
                object[row * g.beams() + c] = 0.8;
            }
        }
        let rises = beam_rises(g.rows, g.beams(), &object);
        let strict = SeabedFrontParams { min_beams: 13, ..SeabedFrontParams::default() };
        assert!(fit_front(&g, &r, &rises, &strict).is_none());
        // A dark frame has no front.
        let rises = beam_rises(g.rows, g.beams(), &vec![0.02; g.rows * g.beams()]);
        assert!(fit_front(&g, &r, &rises, &SeabedFrontParams::default()).is_none());
    }
}
