//! Peak picking on the direction–time energy map (paper §3.4, without its hand-set angular
//! windows): an adaptive threshold, non-maximum suppression over (azimuth, elevation, time),
//! sub-grid refinement, the direct sound found and removed, and amplitudes normalised to it.
//!
//! Steps of [`pick_peaks`]:
//! 1. [`find_peaks`]: cells that are the maximum of their 3×3×3 grid neighbourhood (azimuth
//!    wraps), above `floor_db` below the map's maximum and above the local median + `mad_factor`
//!    × MAD of the level `√E` over `threshold_window_s` of the same direction's series; then a
//!    greedy suppression, strongest first, of candidates within `nms_angle_rad` (great-circle)
//!    and `nms_time_s` of a kept one; azimuth, elevation and time refined by a parabola through
//!    the log-energy of the neighbours along each axis.
//! 2. [`refine_arrivals`] (optional): the arrival time and level from the beamformer steered at
//!    full sample rate toward the peak (envelope maximum, parabolic sub-sample).
//! 3. [`separate_direct`]: the direct sound is the earliest peak whose level is at least
//!    `direct_min_level` of the strongest; earlier peaks are dropped; times are referred to the
//!    emission ([`TimeZero`]); each later peak's `amplitude` is its level over the direct's,
//!    times `toa / toa_direct` when `compensate_spreading` (undoing 1/r spreading, so a perfect
//!    reflector scores about 1); peaks under `min_amplitude` (the paper's 0.5) are dropped.
//!
//! On a planar array's map (`elevation_mirrored`) only elevations ≥ 0 are picked and peaks off
//! the array plane are marked `elevation_ambiguous` (the sign is resolved in `reflectors`).
//!
//! Not here: beamforming (`beamformer`), geometry (`reflectors`).

use std::f64::consts::PI;

use rayon::prelude::*;

use super::beamformer::{BeamformError, Beamformer, EnergyMap, direction_vector};
use super::reflectors::emission_time_from_direct_s;

/// Tunables of peak picking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakParams {
    /// Span of the local median/MAD threshold, seconds (default 10 ms).
    pub threshold_window_s: f64,
    /// Multiple of the MAD above the local median a peak's level must reach (default 3).
    pub mad_factor: f64,
    /// Energy floor below the map's maximum, dB (default −30).
    pub floor_db: f64,
    /// Suppression radius in angle, radians (default 15°).
    pub nms_angle_rad: f64,
    /// Suppression radius in time, seconds (default 0.75 ms).
    pub nms_time_s: f64,
    /// At most this many peaks are kept in each `peak_slice_s` of the analysed response,
    /// strongest first (default 64), so a longer window keeps the same early echoes.
    pub max_peaks: usize,
    /// See `max_peaks`, seconds (default 25 ms).
    pub peak_slice_s: f64,
    /// A direct-sound candidate's level relative to the strongest peak (default 0.3).
    pub direct_min_level: f64,
    /// Normalised amplitude below which a reflection is dropped (default 0.5, the paper's).
    pub min_amplitude: f64,
    /// Multiply amplitudes by `toa / toa_direct` (default true).
    pub compensate_spreading: bool,
    /// Half-width of the search for the envelope maximum around a peak's frame time, seconds
    /// (default 0.5 ms).
    pub refine_search_s: f64,
    /// After refinement, a peak within this time of a stronger one whose energy is at most
    /// `sidelobe_margin` × the stronger one's leakage into its direction
    /// ([`Beamformer::leakage`]) is a sidelobe and dropped, seconds (default 0.5 ms).
    pub sidelobe_time_s: f64,
    /// See `sidelobe_time_s` (default 2, i.e. 3 dB).
    pub sidelobe_margin: f64,
}

impl Default for PeakParams {
    fn default() -> Self {
        Self {
            threshold_window_s: 10.0e-3,
            mad_factor: 3.0,
            floor_db: -30.0,
            nms_angle_rad: 15.0_f64.to_radians(),
            nms_time_s: 0.75e-3,
            max_peaks: 64,
            peak_slice_s: 25.0e-3,
            direct_min_level: 0.3,
            min_amplitude: 0.5,
            compensate_spreading: true,
            refine_search_s: 0.5e-3,
            sidelobe_time_s: 0.5e-3,
            sidelobe_margin: 2.0,
        }
    }
}

/// Where time zero is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeZero {
    /// The loudspeaker emitted at this time, seconds from sample 0 (0 for SPEC's `emission`).
    Emission { emission_s: f64 },
    /// SPEC's `direct_path`: the emission is the direct sound's arrival minus the known
    /// source–array-centre distance over the speed of sound.
    DirectPath { source_distance_m: f64, speed_of_sound_mps: f64 },
}

/// One picked arrival.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Arrival at the array centre, seconds from sample 0 of the responses.
    pub arrival_s: f64,
    /// Time of arrival from the emission, seconds (set by [`separate_direct`]; else
    /// `arrival_s`).
    pub toa_s: f64,
    /// Radians, array frame (see `beamformer`).
    pub azimuth_rad: f64,
    /// Radians; `≥ 0` when `elevation_ambiguous` could also be its negative.
    pub elevation_rad: f64,
    /// A planar array cannot tell `el` from `−el`.
    pub elevation_ambiguous: bool,
    /// Map energy at the peak (interpolated).
    pub energy: f64,
    /// Linear level: `√energy`, or the steered envelope maximum after [`refine_arrivals`].
    pub level: f64,
    /// Level relative to the direct sound (see module docs); 1 for the direct sound.
    pub amplitude: f64,
}

/// The direct sound and the reflections that passed.
#[derive(Debug, Clone, PartialEq)]
pub struct PeakSet {
    pub direct: Peak,
    /// Reflections in order of arrival.
    pub reflections: Vec<Peak>,
    /// The emission time used, seconds from sample 0.
    pub emission_s: f64,
}

/// What can go wrong picking peaks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PeakError {
    #[error("the energy map is empty")]
    EmptyMap,
    #[error("no peak stands out of the energy map; no direct sound")]
    NoDirectSound,
    #[error("invalid parameter {name}: {why}")]
    BadParam { name: &'static str, why: String },
    #[error(transparent)]
    Beamform(#[from] BeamformError),
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

/// Vertex offset of a parabola through `(−1, l), (0, c), (1, r)`, clamped to ±½, and the
/// value there.
fn parabola(l: f64, c: f64, r: f64) -> (f64, f64) {
    let den = l - 2.0 * c + r;
    if den >= 0.0 {
        return (0.0, c);
    }
    let x = (0.5 * (l - r) / den).clamp(-0.5, 0.5);
    (x, c - 0.25 * (l - r) * x)
}

fn angle_between(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0).acos()
}

fn check(name: &'static str, ok: bool, why: &str) -> Result<(), PeakError> {
    if ok { Ok(()) } else { Err(PeakError::BadParam { name, why: why.to_owned() }) }
}

/// Candidate peaks of the map, after threshold and suppression, in order of arrival; `toa_s`
/// equals `arrival_s` and `amplitude` is 1 until [`separate_direct`].
///
/// # Errors
/// [`PeakError::EmptyMap`], or [`PeakError::BadParam`] for a non-positive radius or window.
pub fn find_peaks(map: &EnergyMap, params: &PeakParams) -> Result<Vec<Peak>, PeakError> {
    let (n_el, n_az, n_t) = (map.n_elevations(), map.n_azimuths(), map.n_frames());
    if n_el == 0 || n_az == 0 || n_t == 0 {
        return Err(PeakError::EmptyMap);
    }
    check("nms_angle_rad", params.nms_angle_rad > 0.0, "must be positive")?;
    check("nms_time_s", params.nms_time_s > 0.0, "must be positive")?;
    check("threshold_window_s", params.threshold_window_s > 0.0, "must be positive")?;
    check("peak_slice_s", params.peak_slice_s > 0.0, "must be positive")?;
    let max = map.energy().iter().copied().fold(0.0_f32, f32::max);
    if max.is_nan() || max <= 0.0 {
        return Err(PeakError::EmptyMap);
    }
    let floor = f64::from(max) * 10f64.powf(params.floor_db / 10.0);
    let hop_s = if n_t > 1 { map.frame_times_s[1] - map.frame_times_s[0] } else { 1.0 };
    let half_window = ((0.5 * params.threshold_window_s / hop_s).round() as usize).max(1);
    let el_step = if n_el > 1 { map.elevations_rad[1] - map.elevations_rad[0] } else { PI };
    let rows: Vec<usize> = (0..n_el)
        .filter(|&el| !map.elevation_mirrored || map.elevations_rad[el] >= -1e-9)
        .collect();

    // Local maxima over the 3×3×3 neighbourhood, passing both thresholds.
    let mut candidates: Vec<(usize, usize, usize, f64)> = rows
        .par_iter()
        .flat_map_iter(|&el| {
            let mut found = Vec::new();
            for az in 0..n_az {
                let series = map.series(el, az);
                for (t, &e) in series.iter().enumerate() {
                    let e = f64::from(e);
                    if e < floor || !is_local_max(map, el, az, t) {
                        continue;
                    }
                    let lo = t.saturating_sub(half_window);
                    let hi = (t + half_window + 1).min(n_t);
                    let mut levels: Vec<f64> =
                        series[lo..hi].iter().map(|v| f64::from(*v).max(0.0).sqrt()).collect();
                    let med = median(&mut levels);
                    let mut dev: Vec<f64> = levels.iter().map(|v| (v - med).abs()).collect();
                    let mad = median(&mut dev);
                    if e.sqrt() > med + params.mad_factor * mad {
                        found.push((el, az, t, e));
                    }
                }
            }
            found
        })
        .collect();
    candidates.sort_by(|a, b| b.3.total_cmp(&a.3));

    let slice_of = |t: usize| {
        ((map.frame_times_s[t] - map.frame_times_s[0]) / params.peak_slice_s).floor() as usize
    };
    let mut per_slice = vec![0_usize; slice_of(n_t - 1) + 1];
    let mut kept: Vec<(usize, usize, usize, f64)> = Vec::new();
    for c in candidates {
        if per_slice[slice_of(c.2)] >= params.max_peaks {
            continue;
        }
        let u = direction_vector(map.azimuths_rad[c.1], map.elevations_rad[c.0]);
        let t = map.frame_times_s[c.2];
        let suppressed = kept.iter().any(|k| {
            let v = direction_vector(map.azimuths_rad[k.1], map.elevations_rad[k.0]);
            (map.frame_times_s[k.2] - t).abs() <= params.nms_time_s
                && angle_between(u, v) <= params.nms_angle_rad
        });
        if !suppressed {
            per_slice[slice_of(c.2)] += 1;
            kept.push(c);
        }
    }

    let ln = |v: f32| f64::from(v).max(f64::MIN_POSITIVE).ln();
    let az_step = 2.0 * PI / n_az as f64;
    let mut peaks: Vec<Peak> = kept
        .into_iter()
        .map(|(el, az, t, e)| {
            let c = ln(map.at(el, az, t));
            let (daz, vaz) = parabola(
                ln(map.at(el, (az + n_az - 1) % n_az, t)),
                c,
                ln(map.at(el, (az + 1) % n_az, t)),
            );
            let (del, vel) = if el > 0 && el + 1 < n_el {
                parabola(ln(map.at(el - 1, az, t)), c, ln(map.at(el + 1, az, t)))
            } else {
                (0.0, c)
            };
            let (dt, vt) = if t > 0 && t + 1 < n_t {
                parabola(ln(map.at(el, az, t - 1)), c, ln(map.at(el, az, t + 1)))
            } else {
                (0.0, c)
            };
            let energy = (vaz + vel + vt - 2.0 * c).exp().max(e);
            let elevation = (map.elevations_rad[el] + del * el_step).clamp(-PI / 2.0, PI / 2.0);
            let elevation = if map.elevation_mirrored { elevation.abs() } else { elevation };
            let arrival = map.frame_times_s[t] + dt * hop_s;
            Peak {
                arrival_s: arrival,
                toa_s: arrival,
                azimuth_rad: (map.azimuths_rad[az] + daz * az_step).rem_euclid(2.0 * PI),
                elevation_rad: elevation,
                elevation_ambiguous: map.elevation_mirrored && elevation > 0.5 * el_step,
                energy,
                level: energy.sqrt(),
                amplitude: 1.0,
            }
        })
        .collect();
    peaks.sort_by(|a, b| a.arrival_s.total_cmp(&b.arrival_s));
    Ok(peaks)
}

fn is_local_max(map: &EnergyMap, el: usize, az: usize, t: usize) -> bool {
    let (n_el, n_az, n_t) = (map.n_elevations(), map.n_azimuths(), map.n_frames());
    let e = map.at(el, az, t);
    for de in -1_i64..=1 {
        let e2 = el as i64 + de;
        if e2 < 0 || e2 >= n_el as i64 {
            continue;
        }
        for da in -1_i64..=1 {
            let a2 = (az as i64 + da).rem_euclid(n_az as i64) as usize;
            for dt in -1_i64..=1 {
                let t2 = t as i64 + dt;
                if t2 < 0 || t2 >= n_t as i64 || (de, da, dt) == (0, 0, 0) {
                    continue;
                }
                if map.at(e2 as usize, a2, t2 as usize) > e {
                    return false;
                }
            }
        }
    }
    true
}

/// Refine each peak with [`Beamformer::refine_arrival`]: direction, `arrival_s` (and
/// `toa_s`, set equal to it) and `level` from the beamformer at full time resolution, searching
/// `refine_search_s` around the map time. Peaks that converge onto a stronger one (within the
/// suppression radii) are merged into it, and sidelobes of stronger peaks are dropped (see
/// `sidelobe_time_s`).
///
/// # Errors
/// Those of [`Beamformer::refine_arrival`].
pub fn refine_arrivals(
    peaks: &mut Vec<Peak>,
    beamformer: &Beamformer,
    rirs: &[Vec<f64>],
    params: &PeakParams,
) -> Result<(), PeakError> {
    let half_step = 0.5 * beamformer.params().refine_step_rad;
    let refined: Vec<Result<_, BeamformError>> = peaks
        .par_iter()
        .map(|p| {
            beamformer.refine_arrival(
                rirs,
                p.azimuth_rad,
                p.elevation_rad,
                p.arrival_s,
                params.refine_search_s,
            )
        })
        .collect();
    for (peak, r) in peaks.iter_mut().zip(refined) {
        let a = r?;
        if a.level > 0.0 {
            peak.azimuth_rad = a.azimuth_rad;
            peak.elevation_rad = a.elevation_rad;
            peak.elevation_ambiguous = beamformer.is_planar() && a.elevation_rad > half_step;
            peak.arrival_s = a.arrival_s;
            peak.toa_s = a.arrival_s;
            peak.level = a.level;
        }
    }
    // Strongest first: merge duplicates, drop sidelobes.
    peaks.sort_by(|a, b| b.level.total_cmp(&a.level));
    let mut kept: Vec<Peak> = Vec::with_capacity(peaks.len());
    for p in peaks.iter() {
        let u = direction_vector(p.azimuth_rad, p.elevation_rad);
        let explained = kept.iter().any(|k| {
            let dt = (k.arrival_s - p.arrival_s).abs();
            let v = direction_vector(k.azimuth_rad, k.elevation_rad);
            let duplicate = dt <= params.nms_time_s && angle_between(u, v) <= params.nms_angle_rad;
            let sidelobe = dt <= params.sidelobe_time_s
                && p.energy
                    <= params.sidelobe_margin
                        * k.energy
                        * beamformer.leakage(
                            (p.azimuth_rad, p.elevation_rad),
                            (k.azimuth_rad, k.elevation_rad),
                        );
            duplicate || sidelobe
        });
        if !explained {
            kept.push(*p);
        }
    }
    kept.sort_by(|a, b| a.arrival_s.total_cmp(&b.arrival_s));
    *peaks = kept;
    Ok(())
}

/// Find the direct sound, refer times to the emission and normalise amplitudes (module docs).
///
/// # Errors
/// [`PeakError::NoDirectSound`] without peaks, [`PeakError::BadParam`] for a non-positive
/// distance or speed of sound.
pub fn separate_direct(
    mut peaks: Vec<Peak>,
    time_zero: TimeZero,
    params: &PeakParams,
) -> Result<PeakSet, PeakError> {
    peaks.sort_by(|a, b| a.arrival_s.total_cmp(&b.arrival_s));
    let strongest = peaks.iter().map(|p| p.level).fold(0.0, f64::max);
    let direct_index = peaks
        .iter()
        .position(|p| p.level >= params.direct_min_level * strongest && p.level > 0.0)
        .ok_or(PeakError::NoDirectSound)?;
    let direct = peaks[direct_index];
    let emission_s = match time_zero {
        TimeZero::Emission { emission_s } => emission_s,
        TimeZero::DirectPath { source_distance_m, speed_of_sound_mps } => {
            check(
                "source_distance_m",
                source_distance_m.is_finite() && source_distance_m >= 0.0,
                "must be ≥ 0",
            )?;
            check("speed_of_sound_mps", speed_of_sound_mps > 0.0, "must be positive")?;
            emission_time_from_direct_s(direct.arrival_s, source_distance_m, speed_of_sound_mps)
        }
    };
    let direct_toa = direct.arrival_s - emission_s;
    let normalise = |p: Peak| {
        let toa = p.arrival_s - emission_s;
        let mut amplitude = p.level / direct.level;
        if params.compensate_spreading && direct_toa > 0.0 {
            amplitude *= toa / direct_toa;
        }
        Peak { toa_s: toa, amplitude, ..p }
    };
    let reflections = peaks
        .into_iter()
        .skip(direct_index + 1)
        .map(normalise)
        .filter(|p| p.amplitude >= params.min_amplitude)
        .collect();
    Ok(PeakSet { direct: normalise(direct), reflections, emission_s })
}

/// [`find_peaks`], then [`refine_arrivals`] when a beamformer and its responses are given,
/// then [`separate_direct`].
///
/// # Errors
/// Those of the three steps.
pub fn pick_peaks(
    map: &EnergyMap,
    refine: Option<(&Beamformer, &[Vec<f64>])>,
    time_zero: TimeZero,
    params: &PeakParams,
) -> Result<PeakSet, PeakError> {
    let mut peaks = find_peaks(map, params)?;
    if let Some((beamformer, rirs)) = refine {
        refine_arrivals(&mut peaks, beamformer, rirs, params)?;
    }
    separate_direct(peaks, time_zero, params)
}

#[cfg(test)]
mod tests {
    use super::super::beamformer::test_support::*;
    use super::super::beamformer::{Beamformer, BeamformerParams};
    use super::*;

    const FS: u32 = 48_000;
    const C: f64 = 343.0;

    fn az_error_deg(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(2.0 * PI);
        d.min(2.0 * PI - d).to_degrees()
    }

    /// Direct sound + three echoes `(az°, el°, arrival s, amplitude)`, seeded noise.
    fn scene() -> [(f64, f64, f64, f64); 4] {
        [
            (180.0, -5.0, 0.003, 1.0),
            (60.0, 25.0, 0.0071, 0.5),
            (250.0, 10.0, 0.0113, 0.4),
            (320.0, 55.0, 0.0158, 0.35),
        ]
    }

    fn rirs(mics: &[[f64; 3]]) -> Vec<Vec<f64>> {
        let waves: Vec<(f64, f64, f64, f64)> = scene()
            .iter()
            .map(|&(az, el, t, a)| (az.to_radians(), el.to_radians(), t, a))
            .collect();
        plane_wave_rirs(mics, FS, C, 1900, &waves, 0.002, 7)
    }

    #[test]
    fn three_echoes_are_recovered() {
        let mics = dual_circle_48();
        let bf = Beamformer::new(&mics, FS, C, &BeamformerParams::default()).expect("bf");
        let rirs = rirs(&mics);
        let map = bf.energy_map(&rirs).expect("map");
        let params = PeakParams::default();
        let set =
            pick_peaks(&map, Some((&bf, &rirs)), TimeZero::Emission { emission_s: 0.0 }, &params)
                .expect("peaks");
        let truth = scene();
        assert!((set.direct.toa_s - truth[0].2).abs() < 0.05e-3);
        assert!(az_error_deg(set.direct.azimuth_rad, truth[0].0.to_radians()) < 2.0);
        assert_eq!(set.reflections.len(), 3, "{:#?}", set.reflections);
        for (p, &(az, el, t, a)) in set.reflections.iter().zip(&truth[1..]) {
            let toa_err_ms = (p.toa_s - t).abs() * 1e3;
            let az_err = az_error_deg(p.azimuth_rad, az.to_radians());
            let el_err = (p.elevation_rad - el.abs().to_radians()).abs().to_degrees();
            assert!(toa_err_ms < 0.05, "toa off by {toa_err_ms} ms");
            assert!(az_err < 2.0, "azimuth off by {az_err}°");
            assert!(el_err < 2.0, "elevation off by {el_err}°");
            assert!(p.elevation_ambiguous);
            // Spreading-compensated amplitude: level ratio × toa ratio.
            let expected = a * t / truth[0].2;
            assert!(
                (p.amplitude / expected - 1.0).abs() < 0.1,
                "amplitude {} vs {expected}",
                p.amplitude
            );
        }
    }

    #[test]
    fn amplitude_threshold_and_direct_path_time_zero() {
        let mics = dual_circle_48();
        let bf = Beamformer::new(&mics, FS, C, &BeamformerParams::default()).expect("bf");
        let rirs = rirs(&mics);
        let map = bf.energy_map(&rirs).expect("map");
        // Without spreading compensation the three echoes score 0.5, 0.4, 0.35.
        let params = PeakParams {
            compensate_spreading: false,
            min_amplitude: 0.45,
            ..PeakParams::default()
        };
        // The direct sound came 1.2 m: the emission is 3 ms − 1.2/343 s (latency negative here,
        // which only shifts times).
        let tz = TimeZero::DirectPath { source_distance_m: 1.2, speed_of_sound_mps: C };
        let set = pick_peaks(&map, Some((&bf, &rirs)), tz, &params).expect("peaks");
        assert_eq!(set.reflections.len(), 1);
        assert!((set.reflections[0].amplitude - 0.5).abs() < 0.05);
        assert!((set.direct.toa_s - 1.2 / C).abs() < 0.05e-3);
        let expected = 0.0071 - 0.003 + 1.2 / C;
        assert!((set.reflections[0].toa_s - expected).abs() < 0.05e-3);
    }

    #[test]
    fn no_direct_sound_in_an_empty_list() {
        let err = separate_direct(
            Vec::new(),
            TimeZero::Emission { emission_s: 0.0 },
            &PeakParams::default(),
        );
        assert_eq!(err.expect_err("refused"), PeakError::NoDirectSound);
    }
}
