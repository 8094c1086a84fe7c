//! Echo candidates in each microphone's own response, for microphones spread over the room
//! where no beamformer applies ([`super::labelling`] tells which echo is which wall).
//!
//! Per channel ([`pick_echoes`]):
//! 1. the envelope: the magnitude of the analytic signal (the spectrum's negative frequencies
//!    removed), which peaks where a reflected pulse is, whatever its phase;
//! 2. the direct sound: the earliest envelope maximum at least `direct_min_level` of the
//!    channel's largest, its time refined by a parabola through its neighbours;
//! 3. echoes: the envelope's local maxima from `guard_s` after the direct sound to `window_s`
//!    after it, at least `separation_s` apart (greedy, strongest first), above
//!    `min_level` of the direct sound and `mad_factor` × the MAD above the median level of the
//!    window (the diffuse tail and the noise); each with its parabolic sub-sample time and its
//!    level relative to the direct sound times `t / t_direct` (1/r spreading undone, so a perfect
//!    reflector scores about 1). At most `max_echoes` per channel, strongest first.
//!
//! Times here are from sample 0; [`refer_to_emission`] moves every channel by one common
//! offset (the median of each channel's direct arrival minus its known source distance / c),
//! which removes a latency the recording chain shares without bending the geometry.

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;

/// Tunables of per-channel echo picking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EchoParams {
    /// A direct-sound candidate's level relative to the channel's largest (default 0.5).
    pub direct_min_level: f64,
    /// Echoes closer than this to the direct sound are inside its pulse, seconds (default
    /// 0.5 ms).
    pub guard_s: f64,
    /// How long after the direct sound echoes are sought, seconds (default 80 ms: the
    /// first-order echoes of a 12 m room).
    pub window_s: f64,
    /// Two echoes of one channel are at least this far apart, seconds (default 0.2 ms).
    pub separation_s: f64,
    /// An echo's level relative to the direct sound, spreading undone (default 0.05).
    pub min_level: f64,
    /// Multiple of the window's MAD above its median level an echo must reach (default 3).
    pub mad_factor: f64,
    /// At most this many echoes per channel, strongest first (default 80).
    pub max_echoes: usize,
}

impl Default for EchoParams {
    fn default() -> Self {
        Self {
            direct_min_level: 0.5,
            guard_s: 0.5e-3,
            window_s: 80.0e-3,
            separation_s: 0.2e-3,
            min_level: 0.05,
            mad_factor: 3.0,
            max_echoes: 80,
        }
    }
}

/// One echo in one channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Echo {
    /// Seconds (from sample 0 until [`refer_to_emission`], then from the emission).
    pub time_s: f64,
    /// Level relative to the direct sound, times `t / t_direct`.
    pub level: f64,
}

/// A channel's direct sound and its echoes, in order of time.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelEchoes {
    pub direct_s: f64,
    pub echoes: Vec<Echo>,
}

/// The magnitude of the analytic signal of `x`.
pub fn envelope(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    if n == 0 {
        return Vec::new();
    }
    let mut planner = FftPlanner::<f64>::new();
    let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
    planner.plan_fft_forward(n).process(&mut buf);
    // Keep DC (and Nyquist for even n) once, double the positive frequencies, drop the rest.
    let half = n.div_ceil(2);
    for (k, v) in buf.iter_mut().enumerate().skip(1) {
        if k < half {
            *v *= 2.0;
        } else if !(n.is_multiple_of(2) && k == n / 2) {
            *v = Complex::new(0.0, 0.0);
        }
    }
    planner.plan_fft_inverse(n).process(&mut buf);
    let scale = 1.0 / n as f64;
    buf.iter().map(|v| v.norm() * scale).collect()
}

/// The vertex of the parabola through `(i−1, i, i+1)`, as a fractional index.
fn parabolic(y: &[f64], i: usize) -> f64 {
    if i == 0 || i + 1 >= y.len() {
        return i as f64;
    }
    let (a, b, c) = (y[i - 1], y[i], y[i + 1]);
    let den = a - 2.0 * b + c;
    if den.abs() < 1e-300 { i as f64 } else { i as f64 + (0.5 * (a - c) / den).clamp(-0.5, 0.5) }
}

fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mid = values.len() / 2;
    *values.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// The direct sound and echoes of one channel (module docs); `None` for a silent channel.
pub fn pick_echoes(x: &[f64], sample_rate_hz: u32, params: &EchoParams) -> Option<ChannelEchoes> {
    let fs = f64::from(sample_rate_hz);
    let env = envelope(x);
    let peak = env.iter().copied().fold(0.0, f64::max);
    if !(peak > 0.0 && peak.is_finite()) {
        return None;
    }
    let is_max =
        |i: usize| i > 0 && i + 1 < env.len() && env[i] >= env[i - 1] && env[i] > env[i + 1];
    let first = (1..env.len()).find(|&i| env[i] >= params.direct_min_level * peak && is_max(i))?;
    // The maximum of the pulse the first crossing belongs to.
    let direct = (first..env.len().min(first + (params.guard_s * fs) as usize + 1))
        .max_by(|&a, &b| env[a].total_cmp(&env[b]))
        .unwrap_or(first);
    let direct_level = env[direct];
    let direct_s = parabolic(&env, direct) / fs;
    let lo = direct + (params.guard_s * fs).ceil() as usize;
    let hi = (direct + (params.window_s * fs) as usize).min(env.len().saturating_sub(1));
    if lo >= hi {
        return Some(ChannelEchoes { direct_s, echoes: Vec::new() });
    }
    let mut levels: Vec<f64> = env[lo..hi].to_vec();
    let med = median(&mut levels);
    let mut deviations: Vec<f64> = env[lo..hi].iter().map(|v| (v - med).abs()).collect();
    let mad = median(&mut deviations);
    let floor = med + params.mad_factor * mad;
    let mut maxima: Vec<(usize, f64)> = (lo..hi)
        .filter(|&i| is_max(i) && env[i] > floor)
        .map(|i| {
            let t = parabolic(&env, i) / fs;
            (i, env[i] / direct_level * t / direct_s.max(1e-9))
        })
        .filter(|&(_, level)| level >= params.min_level)
        .collect();
    maxima.sort_by(|a, b| b.1.total_cmp(&a.1));
    let gap = (params.separation_s * fs).round() as usize;
    let mut kept: Vec<(usize, f64)> = Vec::new();
    for (i, level) in maxima {
        if kept.len() >= params.max_echoes {
            break;
        }
        if kept.iter().all(|&(j, _)| i.abs_diff(j) >= gap) {
            kept.push((i, level));
        }
    }
    let mut echoes: Vec<Echo> = kept
        .into_iter()
        .map(|(i, level)| Echo { time_s: parabolic(&env, i) / fs, level })
        .collect();
    echoes.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    Some(ChannelEchoes { direct_s, echoes })
}

/// Moves every channel's times to the emission (module docs) when `direct_path`, else keeps
/// sample 0 as the emission. Returns the common offset taken off, seconds.
pub fn refer_to_emission(
    channels: &mut [ChannelEchoes],
    direct_distances_m: &[f64],
    speed_of_sound_mps: f64,
    direct_path: bool,
) -> f64 {
    let mut offsets: Vec<f64> = channels
        .iter()
        .zip(direct_distances_m)
        .map(|(ch, d)| ch.direct_s - d / speed_of_sound_mps)
        .collect();
    let offset = if direct_path { median(&mut offsets) } else { 0.0 };
    for ch in channels.iter_mut() {
        ch.direct_s -= offset;
        for e in &mut ch.echoes {
            e.time_s -= offset;
        }
    }
    offset
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pulse (a windowed 4 kHz burst) at `at_s` of `amplitude`.
    fn add_pulse(x: &mut [f64], fs: f64, at_s: f64, amplitude: f64) {
        for (i, v) in x.iter_mut().enumerate() {
            let t = i as f64 / fs - at_s;
            if t.abs() < 0.5e-3 {
                let w = 0.5 * (1.0 + (std::f64::consts::PI * t / 0.5e-3).cos());
                *v += amplitude * w * (2.0 * std::f64::consts::PI * 4000.0 * t).cos();
            }
        }
    }

    #[test]
    fn the_direct_sound_and_echoes_are_found_at_their_times() {
        let fs = 48_000.0;
        let mut x = vec![0.0; 4800];
        add_pulse(&mut x, fs, 0.005_01, 1.0);
        add_pulse(&mut x, fs, 0.012_37, 0.4);
        add_pulse(&mut x, fs, 0.031_115, 0.2);
        let found = pick_echoes(&x, 48_000, &EchoParams::default()).expect("not silent");
        assert!((found.direct_s - 0.005_01).abs() < 1.0 / fs, "{}", found.direct_s);
        let times: Vec<f64> = found.echoes.iter().map(|e| e.time_s).collect();
        assert_eq!(times.len(), 2, "{times:?}");
        assert!((times[0] - 0.012_37).abs() < 0.5 / fs, "{times:?}");
        assert!((times[1] - 0.031_115).abs() < 0.5 / fs, "{times:?}");
        // Spreading undone: 0.4 × 12.37 / 5.01.
        assert!((found.echoes[0].level - 0.4 * 12.37 / 5.01).abs() < 0.05, "{:?}", found.echoes);
    }

    #[test]
    fn a_silent_channel_has_no_direct_sound() {
        assert!(pick_echoes(&[0.0; 100], 48_000, &EchoParams::default()).is_none());
    }

    #[test]
    fn one_common_latency_is_taken_off() {
        let mut channels = vec![
            ChannelEchoes { direct_s: 0.011, echoes: vec![Echo { time_s: 0.02, level: 1.0 }] },
            ChannelEchoes { direct_s: 0.016, echoes: vec![] },
            ChannelEchoes { direct_s: 0.0135, echoes: vec![] },
        ];
        let c = 340.0;
        let distances = [3.4, 5.1, 3.74];
        let offset = refer_to_emission(&mut channels, &distances, c, true);
        assert!((offset - 0.001).abs() < 1e-12, "{offset}");
        assert!((channels[0].echoes[0].time_s - 0.019).abs() < 1e-12);
    }
}
