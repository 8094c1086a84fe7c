//! Zero-phase high-pass filtering of impulse responses (paper §3.3: the responses are high-passed
//! at 1 kHz before beamforming, because a compact array has little directivity below that).
//!
//! The filter is a digital Butterworth high-pass (bilinear transform, cascaded second-order
//! sections) run forward and then backward over the signal, like `filtfilt`: the phase cancels,
//! so peaks stay on their sample, and the magnitude is the square of one pass, i.e. twice the
//! order. With the default two poles per pass the overall response falls at 80 dB/decade
//! (4th order overall). The per-pass cutoff is moved down so the *combined* response is −3 dB at
//! [`HighPassParams::cutoff_hz`].
//!
//! Edges: before each pass the signal is extended at both ends by an odd (point-symmetric)
//! reflection about its end samples and the filter starts from the steady state it would have
//! reached on a constant input equal to the first sample, so a response that does not start at
//! zero makes no start-up transient; the extension is dropped afterwards. What does not live
//! here: band-pass or low-pass filters, resampling.

use rayon::prelude::*;

use super::rir::{Rir, RirError, check_channels};

/// Tunables of [`ZeroPhaseHighPass`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HighPassParams {
    /// Frequency (Hz) where the forward–backward response is −3 dB.
    pub cutoff_hz: f64,
    /// Butterworth poles per pass, 1..=8; the overall order is twice this.
    pub order_per_pass: usize,
    /// Length of the odd reflection added at each end, in periods of the cutoff frequency
    /// (clamped to the signal length minus one).
    pub edge_pad_periods: f64,
}

impl Default for HighPassParams {
    fn default() -> Self {
        Self { cutoff_hz: 1000.0, order_per_pass: 2, edge_pad_periods: 3.0 }
    }
}

/// Why a filter cannot be designed or applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error(
        "cutoff {cutoff_hz} Hz must lie strictly between 0 and the Nyquist frequency {nyquist_hz} Hz"
    )]
    Cutoff { cutoff_hz: f64, nyquist_hz: f64 },
    #[error("order per pass {0} must be between 1 and 8")]
    Order(usize),
    #[error("edge padding {0} periods must be a finite number ≥ 0")]
    EdgePad(f64),
    #[error("sample rate must be positive")]
    SampleRate,
    #[error(transparent)]
    Input(#[from] RirError),
}

/// One second-order section in transposed direct form II, `a0 = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Section {
    b: [f64; 3],
    a: [f64; 2],
}

impl Section {
    /// Gain at DC, used for the steady-state start.
    fn dc_gain(&self) -> f64 {
        (self.b[0] + self.b[1] + self.b[2]) / (1.0 + self.a[0] + self.a[1])
    }

    /// Runs the section in place from the steady state of a constant input `x[0]`.
    fn run(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let y0 = self.dc_gain() * x0;
        let mut z2 = b2 * x0 - a2 * y0;
        let mut z1 = b1 * x0 - a1 * y0 + z2;
        for v in x.iter_mut() {
            let input = *v;
            let y = b0 * input + z1;
            z1 = b1 * input - a1 * y + z2;
            z2 = b2 * input - a2 * y;
            *v = y;
        }
    }

    /// Complex response at `omega` rad/sample, as (re, im).
    fn response(&self, omega: f64) -> (f64, f64) {
        let eval = |c: [f64; 3]| {
            let re = c[0] + c[1] * omega.cos() + c[2] * (2.0 * omega).cos();
            let im = -c[1] * omega.sin() - c[2] * (2.0 * omega).sin();
            (re, im)
        };
        let (nr, ni) = eval(self.b);
        let (dr, di) = eval([1.0, self.a[0], self.a[1]]);
        let d = dr * dr + di * di;
        ((nr * dr + ni * di) / d, (ni * dr - nr * di) / d)
    }
}

/// A designed forward–backward Butterworth high-pass for one sample rate.
#[derive(Debug, Clone, PartialEq)]
pub struct ZeroPhaseHighPass {
    sections: Vec<Section>,
    pad_samples: usize,
    sample_rate_hz: u32,
}

impl ZeroPhaseHighPass {
    /// Designs the filter.
    ///
    /// # Errors
    /// [`FilterError`] for a cutoff outside `(0, fs/2)`, an order outside 1..=8, a negative or
    /// non-finite padding, or a zero sample rate.
    ///
    /// # Example
    /// ```
    /// use avrecon::core::audio::filter::{HighPassParams, ZeroPhaseHighPass};
    /// let hp = ZeroPhaseHighPass::design(&HighPassParams::default(), 48_000)?;
    /// assert!((hp.gain_db(1000.0) + 3.0103).abs() < 1e-6);
    /// assert!(hp.gain_db(100.0) < -70.0);
    /// // A pulse keeps its peak sample.
    /// let mut x = vec![0.0; 400];
    /// x[200] = 1.0;
    /// let y = hp.apply(&x);
    /// let peak = (0..y.len()).max_by(|&i, &j| y[i].abs().total_cmp(&y[j].abs()));
    /// assert_eq!(peak, Some(200));
    /// # Ok::<(), avrecon::core::audio::filter::FilterError>(())
    /// ```
    pub fn design(params: &HighPassParams, sample_rate_hz: u32) -> Result<Self, FilterError> {
        if sample_rate_hz == 0 {
            return Err(FilterError::SampleRate);
        }
        let fs = f64::from(sample_rate_hz);
        let nyquist_hz = fs / 2.0;
        let cutoff_hz = params.cutoff_hz;
        if !(cutoff_hz > 0.0 && cutoff_hz < nyquist_hz) {
            return Err(FilterError::Cutoff { cutoff_hz, nyquist_hz });
        }
        let n = params.order_per_pass;
        if !(1..=8).contains(&n) {
            return Err(FilterError::Order(n));
        }
        if !(params.edge_pad_periods.is_finite() && params.edge_pad_periods >= 0.0) {
            return Err(FilterError::EdgePad(params.edge_pad_periods));
        }
        // Pre-warped cutoff of one pass, so that |H|⁴ = 1/2 at `cutoff_hz`.
        let warped = (std::f64::consts::PI * cutoff_hz / fs).tan();
        let k = warped * (std::f64::consts::SQRT_2 - 1.0).powf(1.0 / (2.0 * n as f64));
        let mut sections = Vec::with_capacity(n.div_ceil(2));
        for pair in 0..n / 2 {
            let theta = std::f64::consts::PI * (2 * pair + 1) as f64 / (2 * n) as f64;
            let k_over_q = 2.0 * theta.sin() * k;
            let norm = 1.0 / (1.0 + k_over_q + k * k);
            sections.push(Section {
                b: [norm, -2.0 * norm, norm],
                a: [2.0 * (k * k - 1.0) * norm, (1.0 - k_over_q + k * k) * norm],
            });
        }
        if n % 2 == 1 {
            let norm = 1.0 / (1.0 + k);
            sections.push(Section { b: [norm, -norm, 0.0], a: [(k - 1.0) * norm, 0.0] });
        }
        let pad_samples = (params.edge_pad_periods * fs / cutoff_hz).ceil() as usize;
        Ok(Self { sections, pad_samples, sample_rate_hz })
    }

    /// Magnitude of the forward–backward response at `frequency_hz`, in dB (the square of one
    /// pass).
    pub fn gain_db(&self, frequency_hz: f64) -> f64 {
        let omega = 2.0 * std::f64::consts::PI * frequency_hz / f64::from(self.sample_rate_hz);
        let power: f64 = self
            .sections
            .iter()
            .map(|s| {
                let (re, im) = s.response(omega);
                re * re + im * im
            })
            .product();
        // One pass has power `power`; two passes multiply the magnitude by itself.
        20.0 * power.log10()
    }

    /// Filters one signal forward and backward; the output is as long as the input.
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        if n == 0 {
            return Vec::new();
        }
        let pad = self.pad_samples.min(n - 1);
        let mut ext = Vec::with_capacity(n + 2 * pad);
        let (first, last) = (x[0], x[n - 1]);
        ext.extend((1..=pad).rev().map(|i| 2.0 * first - x[i]));
        ext.extend_from_slice(x);
        ext.extend((1..=pad).map(|i| 2.0 * last - x[n - 1 - i]));
        for s in &self.sections {
            s.run(&mut ext);
        }
        ext.reverse();
        for s in &self.sections {
            s.run(&mut ext);
        }
        ext.reverse();
        ext.drain(..pad);
        ext.truncate(n);
        ext
    }
}

/// High-passes every channel of `rir` (in parallel) with a zero-phase Butterworth filter.
///
/// # Errors
/// [`FilterError`] from the design, or [`FilterError::Input`] for ragged or non-finite channels.
pub fn high_pass_zero_phase(rir: &Rir, params: &HighPassParams) -> Result<Rir, FilterError> {
    check_channels(&rir.channels)?;
    let hp = ZeroPhaseHighPass::design(params, rir.sample_rate_hz)?;
    let channels = rir.channels.par_iter().map(|c| hp.apply(c)).collect();
    Ok(Rir { sample_rate_hz: rir.sample_rate_hz, channels })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const FS: u32 = 48_000;

    fn default_hp() -> ZeroPhaseHighPass {
        ZeroPhaseHighPass::design(&HighPassParams::default(), FS).expect("valid design")
    }

    /// A Hann-windowed sinc pulse centred on sample `at`, band-limited to 0.8 × Nyquist.
    fn pulse(len: usize, at: usize) -> Vec<f64> {
        let half = 32.0;
        (0..len)
            .map(|i| {
                let x = i as f64 - at as f64;
                if x.abs() >= half {
                    return 0.0;
                }
                let sinc = if x == 0.0 { 1.0 } else { (PI * 0.8 * x).sin() / (PI * 0.8 * x) };
                0.8 * sinc * 0.5 * (1.0 + (PI * x / half).cos())
            })
            .collect()
    }

    fn argmax_abs(y: &[f64]) -> usize {
        (0..y.len()).max_by(|&i, &j| y[i].abs().total_cmp(&y[j].abs())).unwrap_or(0)
    }

    fn sine(len: usize, f_hz: f64, phase: f64) -> Vec<f64> {
        (0..len).map(|i| (2.0 * PI * f_hz * i as f64 / f64::from(FS) + phase).sin()).collect()
    }

    fn rms(x: &[f64]) -> f64 {
        (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
    }

    #[test]
    fn band_limited_pulse_keeps_its_peak_sample_and_symmetry() {
        let hp = default_hp();
        for at in [3, 40, 777, 1995] {
            let y = hp.apply(&pulse(2000, at));
            assert_eq!(argmax_abs(&y), at, "pulse at {at}");
            if (100..1900).contains(&at) {
                // Zero phase: the output is even about the pulse.
                for k in 1..60 {
                    assert!((y[at + k] - y[at - k]).abs() < 1e-9, "asymmetry at {at}±{k}");
                }
            }
        }
    }

    #[test]
    fn stop_band_pass_band_and_cutoff_measured_on_sines() {
        let hp = default_hp();
        let len = 48_000;
        let mid = 12_000..36_000;
        let gain = |f: f64| {
            let y = hp.apply(&sine(len, f, 0.3));
            20.0 * (rms(&y[mid.clone()]) / rms(&sine(len, f, 0.3)[mid.clone()])).log10()
        };
        let g100 = gain(100.0);
        let g1k = gain(1000.0);
        let g4k = gain(4000.0);
        assert!(g100 <= -30.0, "100 Hz only {g100:.1} dB down");
        assert!(g4k.abs() <= 1.0, "4 kHz changed by {g4k:.2} dB");
        assert!((g1k + 3.01).abs() < 0.1, "1 kHz at {g1k:.2} dB");
        // The designed response is what the time-domain filter does.
        for (f, g) in [(1000.0, g1k), (4000.0, g4k)] {
            assert!((hp.gain_db(f) - g).abs() < 0.02, "{f} Hz: {g} vs design");
        }
    }

    #[test]
    fn offsets_and_trends_at_the_edges_make_no_start_up_transient() {
        // An offset, a slow trend and a 4 kHz tone that crosses zero at both ends: the tone
        // passes unchanged and the offset and trend go, right up to the first and last samples.
        let hp = default_hp();
        let tone = sine(4801, 4000.0, 0.0);
        let x: Vec<f64> = tone.iter().enumerate().map(|(i, t)| 0.3 + 1e-4 * i as f64 + t).collect();
        let y = hp.apply(&x);
        let edge = |z: &[f64]| {
            (0..48).chain(4753..4801).map(|i| (z[i] - tone[i]).abs()).fold(0.0, f64::max)
        };
        let edge_error = edge(&y);
        assert!(edge_error < 0.01, "edge error {edge_error}");
        // From rest and without the extension, the offset makes a transient.
        let mut naive = x.clone();
        for s in &hp.sections {
            run_from_rest(s, &mut naive);
        }
        naive.reverse();
        for s in &hp.sections {
            run_from_rest(s, &mut naive);
        }
        naive.reverse();
        let naive_error = edge(&naive);
        assert!(naive_error > 0.1, "naive {naive_error} vs {edge_error}");
    }

    fn run_from_rest(s: &Section, x: &mut [f64]) {
        let (mut z1, mut z2) = (0.0, 0.0);
        for v in x.iter_mut() {
            let input = *v;
            let y = s.b[0] * input + z1;
            z1 = s.b[1] * input - s.a[0] * y + z2;
            z2 = s.b[2] * input - s.a[1] * y;
            *v = y;
        }
    }

    #[test]
    fn odd_orders_design_and_bad_parameters_are_refused() {
        for order in 1..=8 {
            let p = HighPassParams { order_per_pass: order, ..HighPassParams::default() };
            let hp = ZeroPhaseHighPass::design(&p, FS).expect("valid");
            // Reference: the analog Butterworth magnitude on the bilinear-warped axis.
            let warp = |f: f64| (PI * f / f64::from(FS)).tan();
            let per_pass_cutoff = warp(1000.0) * (2f64.sqrt() - 1.0).powf(0.5 / order as f64);
            for f in [100.0, 700.0, 1000.0, 3000.0, 15_000.0] {
                let ratio = (per_pass_cutoff / warp(f)).powi(2 * order as i32);
                let expected = -20.0 * (1.0 + ratio).log10();
                assert!((hp.gain_db(f) - expected).abs() < 1e-9, "order {order} at {f} Hz");
            }
            assert!((hp.gain_db(1000.0) + 3.0103).abs() < 1e-4, "order {order}");
        }
        let bad = |p: HighPassParams, fs: u32| ZeroPhaseHighPass::design(&p, fs).is_err();
        let d = HighPassParams::default();
        assert!(bad(HighPassParams { cutoff_hz: 24_000.0, ..d }, FS));
        assert!(bad(HighPassParams { cutoff_hz: f64::NAN, ..d }, FS));
        assert!(bad(HighPassParams { order_per_pass: 0, ..d }, FS));
        assert!(bad(HighPassParams { edge_pad_periods: -1.0, ..d }, FS));
        assert!(bad(d, 0));
        let rir = Rir { sample_rate_hz: FS, channels: vec![vec![0.0, f64::NAN]] };
        assert!(matches!(high_pass_zero_phase(&rir, &d), Err(FilterError::Input(_))));
        let short = Rir { sample_rate_hz: FS, channels: vec![vec![1.0], vec![2.0]] };
        assert_eq!(high_pass_zero_phase(&short, &d).map(|r| r.len()), Ok(1));
    }
}
