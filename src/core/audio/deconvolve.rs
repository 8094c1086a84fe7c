//! Swept-sine measurement: the exponential sweep (Farina, AES 108th convention, 2000), its
//! inverse filter, and the deconvolution that turns a recording of the sweep into impulse
//! responses whose sample 0 is the emission time (the first sample of the sweep).
//!
//! Two methods, both applied by FFT convolution of every channel (two real channels per complex
//! FFT):
//! - [`DeconvolutionMethod::Farina`]: convolve with the time-reversed sweep weighted by the
//!   exponential envelope `exp(−t/L)`, `L = T / ln(f2/f1)`, which undoes the sweep's pink
//!   (−3 dB/octave) spectrum, then drop the first `N − 1` samples (`N` = sweep length). Harmonic
//!   distortion products land before time zero and are discarded with them. It needs the sweep's
//!   band `[f1, f2]`; the response is band-limited to it.
//! - [`DeconvolutionMethod::Regularised`]: divide spectra, `H = Y·X* / (|X|² + ε·max|X|²)`, for
//!   any excitation given as samples (no band needed).
//!
//! [`fft_convolve`] (linear convolution of many channels with one kernel) lives here too; the
//! synthesiser uses it to render recordings. Reading WAV files and choosing a method from a
//! manifest live elsewhere.

use std::f64::consts::PI;
use std::sync::Arc;

use rayon::prelude::*;
use rustfft::{Fft, FftPlanner, num_complex::Complex};

use super::rir::{Rir, RirError, check_channels};

/// Longest sweep [`exponential_sweep`] renders, in seconds.
pub const MAX_SWEEP_S: f64 = 120.0;

/// An exponential (logarithmic) sine sweep `A · sin(2π f1 L (e^{t/L} − 1))`, `L = T / ln(f2/f1)`,
/// with half-Hann fades at both ends.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SweepParams {
    /// Start frequency f1 (Hz), > 0.
    pub start_hz: f64,
    /// End frequency f2 (Hz), above f1 and at most the Nyquist frequency.
    pub end_hz: f64,
    /// Length T (s), at most [`MAX_SWEEP_S`].
    pub duration_s: f64,
    /// Peak amplitude (full scale 1).
    pub amplitude: f64,
    /// Fade-in length (s).
    pub fade_in_s: f64,
    /// Fade-out length (s).
    pub fade_out_s: f64,
}

impl Default for SweepParams {
    fn default() -> Self {
        Self {
            start_hz: 20.0,
            end_hz: 20_000.0,
            duration_s: 2.0,
            amplitude: 0.5,
            fade_in_s: 0.02,
            fade_out_s: 0.005,
        }
    }
}

/// How a recording is turned into impulse responses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DeconvolutionMethod {
    /// Farina's inverse filter for an exponential sweep from `start_hz` to `end_hz`.
    Farina { start_hz: f64, end_hz: f64 },
    /// Regularised spectral division; `epsilon` is relative to the sweep's peak power spectrum.
    Regularised { epsilon: f64 },
}

/// Tunables of [`deconvolve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeconvolveParams {
    pub method: DeconvolutionMethod,
    /// Samples per output channel; `None` = recording length − sweep length + 1, the part of
    /// the recording after the sweep has ended.
    pub output_len: Option<usize>,
}

impl Default for DeconvolveParams {
    fn default() -> Self {
        let sweep = SweepParams::default();
        Self {
            method: DeconvolutionMethod::Farina { start_hz: sweep.start_hz, end_hz: sweep.end_hz },
            output_len: None,
        }
    }
}

/// Why a sweep cannot be rendered or a recording deconvolved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeconvolveError {
    #[error("sample rate must be positive")]
    SampleRate,
    #[error("sweep band {start_hz}–{end_hz} Hz must satisfy 0 < start < end ≤ {nyquist_hz} Hz")]
    Band { start_hz: f64, end_hz: f64, nyquist_hz: f64 },
    #[error("sweep duration {0} s must be positive and at most {MAX_SWEEP_S} s")]
    Duration(f64),
    #[error("fades ({fade_in_s} s + {fade_out_s} s) must be ≥ 0 and fit in the sweep")]
    Fades { fade_in_s: f64, fade_out_s: f64 },
    #[error("amplitude {0} must be a finite number")]
    Amplitude(f64),
    #[error("the sweep has {0} samples; at least 2 are needed")]
    ShortSweep(usize),
    #[error("the sweep is silent or not finite")]
    BadSweep,
    #[error("the sweep ({sweep} samples) is longer than the recording ({recording} samples)")]
    SweepLongerThanRecording { sweep: usize, recording: usize },
    #[error("{requested} output samples asked for, at most {available} exist")]
    OutputLen { requested: usize, available: usize },
    #[error("regularisation {0} must be a finite number > 0")]
    Regularisation(f64),
    #[error("recording: {0}")]
    Recording(#[from] RirError),
}

/// Renders the exponential sweep of `params` at `sample_rate_hz` (`round(T·fs)` samples).
///
/// # Errors
/// [`DeconvolveError`] naming the parameter that is out of range.
///
/// # Example
/// ```
/// use avrecon::core::audio::deconvolve::{SweepParams, exponential_sweep};
/// let sweep = exponential_sweep(&SweepParams { duration_s: 0.5, ..SweepParams::default() }, 48_000)?;
/// assert_eq!(sweep.len(), 24_000);
/// assert!(sweep.iter().all(|v| v.abs() <= 0.5));
/// # Ok::<(), avrecon::core::audio::deconvolve::DeconvolveError>(())
/// ```
pub fn exponential_sweep(
    params: &SweepParams,
    sample_rate_hz: u32,
) -> Result<Vec<f64>, DeconvolveError> {
    let fs = rate(sample_rate_hz)?;
    check_band(params.start_hz, params.end_hz, fs)?;
    let t_s = params.duration_s;
    if !(t_s > 0.0 && t_s <= MAX_SWEEP_S) {
        return Err(DeconvolveError::Duration(t_s));
    }
    let (fade_in_s, fade_out_s) = (params.fade_in_s, params.fade_out_s);
    if !(fade_in_s >= 0.0 && fade_out_s >= 0.0 && fade_in_s + fade_out_s <= t_s) {
        return Err(DeconvolveError::Fades { fade_in_s, fade_out_s });
    }
    if !params.amplitude.is_finite() {
        return Err(DeconvolveError::Amplitude(params.amplitude));
    }
    let n = (t_s * fs).round() as usize;
    if n < 2 {
        return Err(DeconvolveError::ShortSweep(n));
    }
    let rate_s = t_s / (params.end_hz / params.start_hz).ln();
    let fade = |t: f64, len: f64| if t < len { 0.5 * (1.0 - (PI * t / len).cos()) } else { 1.0 };
    Ok((0..n)
        .map(|i| {
            let t = i as f64 / fs;
            let phase = 2.0 * PI * params.start_hz * rate_s * ((t / rate_s).exp_m1());
            let envelope = fade(t, fade_in_s) * fade((n - 1 - i) as f64 / fs, fade_out_s);
            params.amplitude * envelope * phase.sin()
        })
        .collect())
}

/// Farina's inverse filter of an exponential `sweep` from `start_hz` to `end_hz`: the sweep
/// reversed in time and weighted by `exp(−t/L)`, scaled so that `sweep ⊛ inverse` has unit gain
/// at the band's geometric centre. Its peak lies at lag `sweep.len() − 1`.
///
/// # Errors
/// [`DeconvolveError::Band`], [`DeconvolveError::ShortSweep`] or [`DeconvolveError::BadSweep`].
pub fn farina_inverse_filter(
    sweep: &[f64],
    sample_rate_hz: u32,
    start_hz: f64,
    end_hz: f64,
) -> Result<Vec<f64>, DeconvolveError> {
    let fs = rate(sample_rate_hz)?;
    check_band(start_hz, end_hz, fs)?;
    check_sweep(sweep)?;
    let n = sweep.len();
    let rate_s = (n as f64 / fs) / (end_hz / start_hz).ln();
    let mut inverse: Vec<f64> =
        (0..n).map(|i| sweep[n - 1 - i] * (-(i as f64) / (fs * rate_s)).exp()).collect();
    // Gain of sweep ⊛ inverse at the centre frequency, with the N − 1 delay taken out.
    let omega = 2.0 * PI * (start_hz * end_hz).sqrt() / fs;
    let dtft = |x: &[f64]| {
        x.iter().enumerate().fold(Complex::new(0.0, 0.0), |acc, (i, &v)| {
            acc + Complex::from_polar(v, -omega * i as f64)
        })
    };
    let gain = (dtft(sweep) * dtft(&inverse)).norm();
    if !(gain.is_finite() && gain > 0.0) {
        return Err(DeconvolveError::BadSweep);
    }
    inverse.iter_mut().for_each(|v| *v /= gain);
    Ok(inverse)
}

/// Impulse responses from a multichannel `recording` of `sweep` (both at `sample_rate_hz`),
/// aligned so that sample 0 is the moment the sweep's first sample was emitted.
///
/// # Errors
/// [`DeconvolveError::Recording`] for ragged or non-finite channels,
/// [`DeconvolveError::SweepLongerThanRecording`], [`DeconvolveError::OutputLen`], and the
/// parameter errors of the chosen method.
///
/// # Example
/// ```
/// use avrecon::core::audio::deconvolve::*;
/// let fs = 16_000;
/// let sweep = exponential_sweep(&SweepParams { start_hz: 50.0, end_hz: 7_000.0,
///     duration_s: 0.5, ..SweepParams::default() }, fs)?;
/// // A room that only delays by 100 samples and halves the level.
/// let mut room = vec![0.0; 400];
/// room[100] = 0.5;
/// let recording = fft_convolve(&[room], &sweep);
/// let params = DeconvolveParams {
///     method: DeconvolutionMethod::Farina { start_hz: 50.0, end_hz: 7_000.0 },
///     output_len: Some(400),
/// };
/// let rir = deconvolve(&recording, &sweep, fs, &params)?;
/// let peak = (0..400).max_by(|&a, &b| rir.channels[0][a].total_cmp(&rir.channels[0][b]));
/// assert_eq!(peak, Some(100));
/// # Ok::<(), DeconvolveError>(())
/// ```
pub fn deconvolve(
    recording: &[Vec<f64>],
    sweep: &[f64],
    sample_rate_hz: u32,
    params: &DeconvolveParams,
) -> Result<Rir, DeconvolveError> {
    let fs = rate(sample_rate_hz)?;
    check_channels(recording)?;
    check_sweep(sweep)?;
    let recording_len = recording.first().map_or(0, Vec::len);
    let sweep_len = sweep.len();
    if sweep_len > recording_len {
        return Err(DeconvolveError::SweepLongerThanRecording {
            sweep: sweep_len,
            recording: recording_len,
        });
    }
    let out_len = params.output_len.unwrap_or(recording_len - sweep_len + 1);
    if out_len > recording_len {
        return Err(DeconvolveError::OutputLen { requested: out_len, available: recording_len });
    }
    let channels = match params.method {
        DeconvolutionMethod::Farina { start_hz, end_hz } => {
            check_band(start_hz, end_hz, fs)?;
            let inverse = farina_inverse_filter(sweep, sample_rate_hz, start_hz, end_hz)?;
            let fft_len = (recording_len + sweep_len - 1).next_power_of_two();
            let kernel = spectrum(&inverse, fft_len);
            filter_channels(recording, &kernel, sweep_len - 1, out_len)
        }
        DeconvolutionMethod::Regularised { epsilon } => {
            if !(epsilon.is_finite() && epsilon > 0.0) {
                return Err(DeconvolveError::Regularisation(epsilon));
            }
            let fft_len = (recording_len + sweep_len).next_power_of_two();
            let mut kernel = spectrum(sweep, fft_len);
            let peak = kernel.iter().map(|c| c.norm_sqr()).fold(0.0, f64::max);
            let floor = epsilon * peak;
            kernel.iter_mut().for_each(|c| *c = c.conj() / (c.norm_sqr() + floor));
            filter_channels(recording, &kernel, 0, out_len)
        }
    };
    Ok(Rir { sample_rate_hz, channels })
}

/// Full linear convolution (`len + kernel.len() − 1` samples) of every signal with `kernel`, by
/// FFT, two signals per transform. An empty kernel or signal gives empty outputs.
///
/// # Example
/// ```
/// use avrecon::core::audio::deconvolve::fft_convolve;
/// let y = fft_convolve(&[vec![1.0, 2.0], vec![0.0, 1.0]], &[1.0, -1.0, 0.5]);
/// let expected = [[1.0, 1.0, -1.5, 1.0], [0.0, 1.0, -1.0, 0.5]];
/// for (got, want) in y.iter().zip(expected) {
///     assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12));
/// }
/// ```
pub fn fft_convolve(signals: &[Vec<f64>], kernel: &[f64]) -> Vec<Vec<f64>> {
    let longest = signals.iter().map(Vec::len).max().unwrap_or(0);
    if kernel.is_empty() || longest == 0 {
        return vec![Vec::new(); signals.len()];
    }
    let fft_len = (longest + kernel.len() - 1).next_power_of_two();
    let spectrum = spectrum(kernel, fft_len);
    let mut out = filter_channels(signals, &spectrum, 0, longest + kernel.len() - 1);
    for (o, s) in out.iter_mut().zip(signals) {
        o.truncate(if s.is_empty() { 0 } else { s.len() + kernel.len() - 1 });
    }
    out
}

fn rate(sample_rate_hz: u32) -> Result<f64, DeconvolveError> {
    if sample_rate_hz == 0 {
        Err(DeconvolveError::SampleRate)
    } else {
        Ok(f64::from(sample_rate_hz))
    }
}

fn check_band(start_hz: f64, end_hz: f64, fs: f64) -> Result<(), DeconvolveError> {
    let nyquist_hz = fs / 2.0;
    if start_hz > 0.0 && end_hz > start_hz && end_hz <= nyquist_hz {
        Ok(())
    } else {
        Err(DeconvolveError::Band { start_hz, end_hz, nyquist_hz })
    }
}

fn check_sweep(sweep: &[f64]) -> Result<(), DeconvolveError> {
    if sweep.len() < 2 {
        return Err(DeconvolveError::ShortSweep(sweep.len()));
    }
    if sweep.iter().any(|v| !v.is_finite()) || sweep.iter().all(|&v| v == 0.0) {
        return Err(DeconvolveError::BadSweep);
    }
    Ok(())
}

/// FFT of `x` zero-padded to `fft_len` (≥ `x.len()`).
fn spectrum(x: &[f64], fft_len: usize) -> Vec<Complex<f64>> {
    let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
    buf.resize(fft_len, Complex::new(0.0, 0.0));
    FftPlanner::new().plan_fft_forward(fft_len).process(&mut buf);
    buf
}

/// Circularly filters every signal (zero-padded to the kernel's length) with the spectrum of a
/// real kernel and returns samples `skip .. skip + len` of each result. Two real signals share
/// one complex transform: since the kernel is real, the real and imaginary parts of the output
/// are the two filtered signals.
fn filter_channels(
    signals: &[Vec<f64>],
    kernel: &[Complex<f64>],
    skip: usize,
    len: usize,
) -> Vec<Vec<f64>> {
    let fft_len = kernel.len();
    let mut planner = FftPlanner::new();
    let forward: Arc<dyn Fft<f64>> = planner.plan_fft_forward(fft_len);
    let inverse: Arc<dyn Fft<f64>> = planner.plan_fft_inverse(fft_len);
    let scale = 1.0 / fft_len as f64;
    let take = |buf: &[Complex<f64>], part: fn(&Complex<f64>) -> f64| -> Vec<f64> {
        (skip..skip + len).map(|i| buf.get(i).map_or(0.0, part) * scale).collect()
    };
    signals
        .par_chunks(2)
        .flat_map_iter(|pair| {
            let mut buf = vec![Complex::new(0.0, 0.0); fft_len];
            for (i, &v) in pair[0].iter().take(fft_len).enumerate() {
                buf[i].re = v;
            }
            if let Some(second) = pair.get(1) {
                for (i, &v) in second.iter().take(fft_len).enumerate() {
                    buf[i].im = v;
                }
            }
            forward.process(&mut buf);
            buf.iter_mut().zip(kernel).for_each(|(b, k)| *b *= k);
            inverse.process(&mut buf);
            let mut out = vec![take(&buf, |c| c.re)];
            if pair.len() == 2 {
                out.push(take(&buf, |c| c.im));
            }
            out
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const FS: u32 = 48_000;

    /// A reproducible sequence in [-1, 1) for reference comparisons.
    fn noise(len: usize, seed: u64) -> Vec<f64> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }

    fn direct_convolution(a: &[f64], b: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; a.len() + b.len() - 1];
        for (i, &x) in a.iter().enumerate() {
            for (j, &h) in b.iter().enumerate() {
                y[i + j] += x * h;
            }
        }
        y
    }

    /// A sparse "room": Hann-windowed sinc pulses at fractional delays.
    fn sparse_rir(len: usize, pulses: &[(f64, f64)]) -> Vec<f64> {
        let mut h = vec![0.0; len];
        for &(at, gain) in pulses {
            for (i, v) in h.iter_mut().enumerate() {
                let x = i as f64 - at;
                if x.abs() < 32.0 {
                    let sinc = if x == 0.0 { 1.0 } else { (PI * 0.9 * x).sin() / (PI * 0.9 * x) };
                    *v += gain * 0.9 * sinc * 0.5 * (1.0 + (PI * x / 32.0).cos());
                }
            }
        }
        h
    }

    fn band_error(estimate: &[f64], truth: &[f64], lo_hz: f64, hi_hz: f64) -> f64 {
        let n = (estimate.len().max(truth.len()) * 2).next_power_of_two();
        let (e, t) = (spectrum(estimate, n), spectrum(truth, n));
        let (mut err, mut norm) = (0.0, 0.0);
        for k in 0..n / 2 {
            let f = k as f64 * f64::from(FS) / n as f64;
            if (lo_hz..=hi_hz).contains(&f) {
                err += (e[k] - t[k]).norm_sqr();
                norm += t[k].norm_sqr();
            }
        }
        (err / norm).sqrt()
    }

    fn local_peaks(h: &[f64], fraction: f64) -> Vec<usize> {
        let top = h.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        (1..h.len() - 1)
            .filter(|&i| {
                h[i].abs() >= fraction * top
                    && h[i].abs() > h[i - 1].abs()
                    && h[i].abs() >= h[i + 1].abs()
            })
            .collect()
    }

    #[test]
    fn fft_convolution_matches_direct_sums_for_odd_counts_and_lengths() {
        let kernel = noise(37, 1);
        let signals = vec![noise(100, 2), noise(61, 3), noise(1, 4)];
        let fast = fft_convolve(&signals, &kernel);
        for (f, s) in fast.iter().zip(&signals) {
            let slow = direct_convolution(s, &kernel);
            assert_eq!(f.len(), slow.len());
            let err = f.iter().zip(&slow).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-12, "max error {err}");
        }
        assert_eq!(fft_convolve(&signals, &[]), vec![Vec::<f64>::new(); 3]);
    }

    #[test]
    fn sweep_times_inverse_is_flat_over_the_band_and_peaks_at_n_minus_one() {
        let p = SweepParams::default();
        let sweep = exponential_sweep(&p, FS).expect("sweep");
        let inverse = farina_inverse_filter(&sweep, FS, p.start_hz, p.end_hz).expect("inverse");
        let pulse = &fft_convolve(std::slice::from_ref(&sweep), &inverse)[0];
        let peak = (0..pulse.len()).max_by(|&a, &b| pulse[a].abs().total_cmp(&pulse[b].abs()));
        assert_eq!(peak, Some(sweep.len() - 1));
        // Magnitude within ±0.5 dB from two octaves above f1 to a third below f2: without the
        // envelope it would tilt by 30 dB across the band.
        let n = pulse.len().next_power_of_two();
        let s = spectrum(pulse, n);
        for (k, bin) in s.iter().enumerate().take(n / 2).skip(1) {
            let f = k as f64 * f64::from(FS) / n as f64;
            if (4.0 * p.start_hz..=p.end_hz / 1.26).contains(&f) {
                let db = 20.0 * bin.norm().log10();
                assert!(db.abs() < 0.5, "{f:.0} Hz at {db:.2} dB");
            }
        }
    }

    #[test]
    fn both_methods_recover_a_sparse_room_from_its_recording() {
        let p = SweepParams { duration_s: 1.0, ..SweepParams::default() };
        let sweep = exponential_sweep(&p, FS).expect("sweep");
        let pulses = [(200.3, 1.0), (517.8, -0.6), (1033.45, 0.4), (2500.0, 0.25)];
        let truth = vec![sparse_rir(4800, &pulses), sparse_rir(4800, &pulses[1..])];
        let recording = fft_convolve(&truth, &sweep);
        for method in [
            DeconvolutionMethod::Farina { start_hz: p.start_hz, end_hz: p.end_hz },
            DeconvolutionMethod::Regularised { epsilon: 1e-8 },
        ] {
            let params = DeconvolveParams { method, output_len: None };
            let rir = deconvolve(&recording, &sweep, FS, &params).expect("deconvolve");
            assert_eq!(rir.len(), 4800);
            for (est, tru) in rir.channels.iter().zip(&truth) {
                assert_eq!(local_peaks(est, 0.2), local_peaks(tru, 0.2), "{method:?}");
                let err = band_error(est, tru, 4.0 * p.start_hz, p.end_hz / 1.26);
                let tolerance = match method {
                    DeconvolutionMethod::Farina { .. } => 0.01,
                    DeconvolutionMethod::Regularised { .. } => 1e-4,
                };
                assert!(err < tolerance, "{method:?}: in-band error {err:.2e}");
            }
        }
    }

    #[test]
    fn bad_inputs_are_refused_by_name() {
        let sweep =
            exponential_sweep(&SweepParams { duration_s: 0.1, ..SweepParams::default() }, FS)
                .expect("sweep");
        let d = DeconvolveParams::default();
        let short = vec![vec![0.0; 100]];
        assert!(matches!(
            deconvolve(&short, &sweep, FS, &d),
            Err(DeconvolveError::SweepLongerThanRecording { sweep: 4800, recording: 100 })
        ));
        let nan = vec![vec![f64::NAN; 6000]];
        assert!(matches!(deconvolve(&nan, &sweep, FS, &d), Err(DeconvolveError::Recording(_))));
        let ok = vec![vec![0.0; 6000]];
        let long = DeconvolveParams { output_len: Some(6001), ..d };
        assert!(matches!(
            deconvolve(&ok, &sweep, FS, &long),
            Err(DeconvolveError::OutputLen { .. })
        ));
        let band = DeconvolveParams {
            method: DeconvolutionMethod::Farina { start_hz: 20.0, end_hz: 30_000.0 },
            ..d
        };
        assert!(matches!(deconvolve(&ok, &sweep, FS, &band), Err(DeconvolveError::Band { .. })));
        let reg =
            DeconvolveParams { method: DeconvolutionMethod::Regularised { epsilon: 0.0 }, ..d };
        assert!(matches!(
            deconvolve(&ok, &sweep, FS, &reg),
            Err(DeconvolveError::Regularisation(_))
        ));
        assert!(matches!(deconvolve(&ok, &[0.0; 10], FS, &d), Err(DeconvolveError::BadSweep)));
        let bad = |p: SweepParams| exponential_sweep(&p, FS).is_err();
        let p = SweepParams::default();
        assert!(bad(SweepParams { start_hz: 0.0, ..p }));
        assert!(bad(SweepParams { end_hz: 24_001.0, ..p }));
        assert!(bad(SweepParams { duration_s: f64::INFINITY, ..p }));
        assert!(bad(SweepParams { fade_in_s: 1.5, fade_out_s: 1.0, ..p }));
        assert!(bad(SweepParams { amplitude: f64::NAN, ..p }));
    }
}
