//! Seeded random numbers for the simulators (sonar frames, room impulse responses): a xoshiro256++ generator seeded through SplitMix64
//! (own code, no dependency), with the few distributions the renderer needs — uniform, normal
//! (Box–Muller), unit-mean gamma speckle (Marsaglia–Tsang) and Rayleigh. Independent streams
//! are derived from `(seed, stream key…)`, so results never depend on thread scheduling.

/// xoshiro256++ state.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
}

fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// The stream named by `key` under `seed`; different keys give unrelated sequences.
    pub fn stream(seed: u64, key: &[u64]) -> Self {
        let mut state = seed;
        let mut mixed = splitmix64(&mut state);
        for &k in key {
            let mut st = mixed ^ k.wrapping_mul(0xD6E8_FEB8_6659_FD93);
            mixed = splitmix64(&mut st);
        }
        let mut st = mixed;
        let s =
            [splitmix64(&mut st), splitmix64(&mut st), splitmix64(&mut st), splitmix64(&mut st)];
        Self { s }
    }

    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `(0, 1]`, safe to take the logarithm of.
    pub fn uniform_open(&mut self) -> f64 {
        1.0 - self.uniform()
    }

    /// Standard normal (Box–Muller; the second value is dropped to keep the state simple).
    pub fn normal(&mut self) -> f64 {
        let r = (-2.0 * self.uniform_open().ln()).sqrt();
        r * (std::f64::consts::TAU * self.uniform()).cos()
    }

    /// Gamma with shape `looks` and scale `1 / looks`: mean 1, variance `1 / looks`.
    /// `looks` must be > 0 (checked by the scene validation).
    pub fn speckle(&mut self, looks: f64) -> f64 {
        self.gamma(looks) / looks
    }

    /// Gamma with shape `k` > 0 and scale 1 (Marsaglia–Tsang, boosted below k = 1).
    fn gamma(&mut self, k: f64) -> f64 {
        if k < 1.0 {
            let u = self.uniform_open();
            return self.gamma(k + 1.0) * u.powf(1.0 / k);
        }
        let d = k - 1.0 / 3.0;
        let c = 1.0 / (9.0 * d).sqrt();
        loop {
            let x = self.normal();
            let v = 1.0 + c * x;
            if v <= 0.0 {
                continue;
            }
            let v = v * v * v;
            let u = self.uniform_open();
            if u.ln() < 0.5 * x * x + d - d * v + d * v.ln() {
                return d * v;
            }
        }
    }

    /// Rayleigh with the given mean (`σ = mean / √(π/2)`).
    pub fn rayleigh_with_mean(&mut self, mean: f64) -> f64 {
        let sigma = mean / (std::f64::consts::PI / 2.0).sqrt();
        sigma * (-2.0 * self.uniform_open().ln()).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mean_var(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / n;
        (m, xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0))
    }

    #[test]
    fn speckle_has_unit_mean_and_variance_one_over_looks() {
        let mut rng = Rng::stream(7, &[1]);
        for looks in [0.5, 1.0, 4.0, 10.0] {
            let xs: Vec<f64> = (0..200_000).map(|_| rng.speckle(looks)).collect();
            let (m, v) = mean_var(&xs);
            assert!((m - 1.0).abs() < 0.01, "looks {looks}: mean {m}");
            assert!((v * looks - 1.0).abs() < 0.05, "looks {looks}: variance {v}");
            assert!(xs.iter().all(|&x| x >= 0.0));
        }
    }

    #[test]
    fn rayleigh_mean_and_median_match_the_distribution() {
        let mut rng = Rng::stream(7, &[2]);
        let mean = 0.05;
        let xs: Vec<f64> = (0..200_000).map(|_| rng.rayleigh_with_mean(mean)).collect();
        let (m, v) = mean_var(&xs);
        assert!((m / mean - 1.0).abs() < 0.01, "mean {m}");
        // Var = (4 − π)/2 σ² and median = σ √(2 ln 2).
        let sigma = mean / (std::f64::consts::PI / 2.0).sqrt();
        assert!((v / ((4.0 - std::f64::consts::PI) / 2.0 * sigma * sigma) - 1.0).abs() < 0.03);
        let median = sigma * (2.0 * 2f64.ln()).sqrt();
        let below = xs.iter().filter(|&&x| x < median).count() as f64 / xs.len() as f64;
        assert!((below - 0.5).abs() < 0.01, "{below}");
    }

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4)
            .map({
                let mut r = Rng::stream(3, &[0, 5]);
                move |_| r.next_u64()
            })
            .collect();
        let b: Vec<u64> = (0..4)
            .map({
                let mut r = Rng::stream(3, &[0, 5]);
                move |_| r.next_u64()
            })
            .collect();
        let c = Rng::stream(3, &[0, 6]).next_u64();
        let d = Rng::stream(4, &[0, 5]).next_u64();
        assert_eq!(a, b);
        assert_ne!(a[0], c);
        assert_ne!(a[0], d);
        let mut r = Rng::stream(0, &[]);
        assert!((0..10_000).map(|_| r.uniform()).all(|u| (0.0..1.0).contains(&u)));
    }
}
