//! The sampler's arithmetic: the timestep schedule, the seeded noise generator and the Euler
//! step of flow matching. The ONNX calls live in [`crate::pipeline`].
//!
//! ## Why
//! The world model is DMD-distilled with classifier-free guidance baked in, so one denoiser call
//! per step and no unconditional branch. Flow matching with straight paths
//! (x_t = (1 - t) x_0 + t eps, the model predicts v = eps - x_0) integrates from t_0 = 1 (pure
//! noise) to t_m = 0 with Euler steps x_{k+1} = x_k + (t_{k+1} - t_k) v(x_k, t_k).
//!
//! The noise is our own xoshiro256** seeded through splitmix64, with normals from a 128-layer
//! ziggurat (Marsaglia & Tsang 2000; the layer index and the value come from disjoint bits of one
//! 64-bit draw), so the same seed gives bit-identical noise on every machine and every crate
//! version. The ziggurat is exact (rejection, not an approximation) and avoids Box-Muller's
//! logarithm, square root and sine/cosine per pair: the noise for the 81 920-value bench latent
//! takes 0.34 ms (AMD EPYC VM) where Box-Muller took 1.15 ms (Xeon VM); it is part of every run's
//! overhead.

use crate::error::{InferenceError, Result};

/// Timestep schedule from 1 (noise) to 0 (clean).
#[derive(Debug, Clone, PartialEq)]
pub enum Schedule {
    /// t_k = 1 - k / m.
    Linear,
    /// Wan's shifted schedule: t'_k = s t_k / (1 + (s - 1) t_k) with t_k linear; s > 0.
    Shifted {
        /// The shift s (Wan2.1 uses 3-8; 1 = linear).
        shift: f64,
    },
    /// Explicit m + 1 values, strictly decreasing, first <= 1, last 0.
    Custom(Vec<f64>),
}

/// Sampler settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SamplerConfig {
    /// Denoising steps m (`inference.denoise_steps`, 10 by default).
    pub steps: usize,
    /// Timestep schedule.
    pub schedule: Schedule,
    /// The model's timestep input is `t * timestep_scale` (1000 for Wan2.1, 1 for the test DiT).
    pub timestep_scale: f64,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        SamplerConfig {
            steps: 10,
            schedule: Schedule::Linear,
            timestep_scale: 1.0,
        }
    }
}

/// The m + 1 timesteps of `cfg`, validated.
///
/// # Errors
/// [`InferenceError::Config`] naming `inference.denoise_steps` or the schedule.
pub fn timesteps(cfg: &SamplerConfig) -> Result<Vec<f64>> {
    let m = cfg.steps;
    let bad = |key: &'static str, message: String| InferenceError::Config { key, message };
    if m == 0 || m > 1000 {
        return Err(bad(
            "inference.denoise_steps",
            format!("{m}; allowed 1..=1000"),
        ));
    }
    let lin = (0..=m).map(|k| 1.0 - k as f64 / m as f64);
    let ts: Vec<f64> = match &cfg.schedule {
        Schedule::Linear => lin.collect(),
        Schedule::Shifted { shift } => {
            if !(shift.is_finite() && *shift > 0.0) {
                return Err(bad("sampler.shift", format!("{shift}; must be > 0")));
            }
            lin.map(|t| shift * t / (1.0 + (shift - 1.0) * t)).collect()
        }
        Schedule::Custom(v) => {
            if v.len() != m + 1 {
                return Err(bad(
                    "sampler.schedule",
                    format!("{} values for {m} steps; need {}", v.len(), m + 1),
                ));
            }
            v.clone()
        }
    };
    let ok = ts.iter().all(|t| t.is_finite())
        && ts[0] <= 1.0
        && ts[m] == 0.0
        && ts.windows(2).all(|w| w[1] < w[0]);
    if !ok {
        return Err(bad(
            "sampler.schedule",
            format!("{ts:?}: must decrease strictly from <= 1 to 0"),
        ));
    }
    if !(cfg.timestep_scale.is_finite() && cfg.timestep_scale > 0.0) {
        return Err(bad(
            "sampler.timestep_scale",
            format!("{}; must be > 0", cfg.timestep_scale),
        ));
    }
    Ok(ts)
}

/// x <- x + dt v, in place.
pub fn euler_step(x: &mut [f32], v: &[f32], dt: f64) {
    let dt = dt as f32;
    for (a, b) in x.iter_mut().zip(v) {
        *a += dt * b;
    }
}

/// x <- x + dt v in place, in the same pass checking that every v is finite (branch-free, so it
/// vectorizes). Returns false when some v is NaN/Inf; `x` is
/// then garbage and the run must be abandoned.
pub fn euler_step_checked(x: &mut [f32], v: &[f32], dt: f64) -> bool {
    let dt = dt as f32;
    let mut finite = true;
    for (a, b) in x.iter_mut().zip(v) {
        finite &= b.is_finite();
        *a += dt * b;
    }
    finite
}

/// Deterministic normal noise (xoshiro256** + ziggurat).
#[derive(Debug, Clone)]
pub struct NoiseRng {
    s: [u64; 4],
}

fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl NoiseRng {
    /// Seeded generator.
    pub fn new(seed: u64) -> NoiseRng {
        let mut x = seed;
        NoiseRng {
            s: [
                splitmix64(&mut x),
                splitmix64(&mut x),
                splitmix64(&mut x),
                splitmix64(&mut x),
            ],
        }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let r = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        r
    }

    /// Uniform in (0, 1] (never 0, so its logarithm is finite).
    pub fn next_open01(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64)
    }

    /// Fills `out` with independent standard normals.
    pub fn fill_normal(&mut self, out: &mut [f32]) {
        let z = ziggurat();
        for v in out {
            *v = self.normal(z) as f32;
        }
    }

    /// One standard normal (ziggurat; ~1.2 % of draws take the slow path).
    fn normal(&mut self, z: &Ziggurat) -> f64 {
        loop {
            let u = self.next_u64();
            let i = (u & (ZIG_LAYERS as u64 - 1)) as usize;
            let j = (u >> 32) as u32 as i32;
            let x = f64::from(j) * z.w[i];
            if j.unsigned_abs() < z.k[i] {
                return x;
            }
            if i == 0 {
                // the tail beyond R, by Marsaglia's exponential rejection
                loop {
                    let t = -self.next_open01().ln() / ZIG_R;
                    let y = -self.next_open01().ln();
                    if y + y >= t * t {
                        return if j > 0 { ZIG_R + t } else { -(ZIG_R + t) };
                    }
                }
            }
            let y = z.f[i] + self.next_open01() * (z.f[i - 1] - z.f[i]);
            if y < (-0.5 * x * x).exp() {
                return x;
            }
        }
    }
}

/// Layers of the ziggurat.
const ZIG_LAYERS: usize = 128;
/// Where the tail starts for 128 layers.
const ZIG_R: f64 = 3.442_619_855_899;
/// Area of each layer (and of the base strip with the tail) for 128 layers.
const ZIG_V: f64 = 9.912_563_035_262_17e-3;

/// The ziggurat's tables: layer `i` (1..128) is the box [0, x_i] x [f(x_i), f(x_{i-1})] with
/// f(0) = 1 at the top; layer 0 is the base strip of area V holding the tail. A draw j of 31 bits
/// plus sign gives x = j w_i; |j| < k_i is inside the next layer's width (accepted at once).
struct Ziggurat {
    k: [u32; ZIG_LAYERS],
    w: [f64; ZIG_LAYERS],
    f: [f64; ZIG_LAYERS],
}

fn ziggurat() -> &'static Ziggurat {
    static TABLES: std::sync::OnceLock<Ziggurat> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let m = 2_147_483_648.0; // 2^31
        let mut z = Ziggurat {
            k: [0; ZIG_LAYERS],
            w: [0.0; ZIG_LAYERS],
            f: [0.0; ZIG_LAYERS],
        };
        let n = ZIG_LAYERS - 1;
        let mut d = ZIG_R;
        let mut t = d;
        let q = ZIG_V / (-0.5 * d * d).exp();
        z.k[0] = (d / q * m) as u32;
        z.k[1] = 0;
        z.w[0] = q / m;
        z.w[n] = d / m;
        z.f[0] = 1.0;
        z.f[n] = (-0.5 * d * d).exp();
        for i in (1..n).rev() {
            d = (-2.0 * (ZIG_V / d + (-0.5 * d * d).exp()).ln()).sqrt();
            z.k[i + 1] = (d / t * m) as u32;
            t = d;
            z.f[i] = (-0.5 * d * d).exp();
            z.w[i] = d / m;
        }
        z
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules() {
        let lin = timesteps(&SamplerConfig::default()).unwrap();
        assert_eq!(lin.len(), 11);
        assert_eq!((lin[0], lin[10]), (1.0, 0.0));
        assert!((lin[3] - 0.7).abs() < 1e-15);
        let sh = timesteps(&SamplerConfig {
            schedule: Schedule::Shifted { shift: 3.0 },
            ..SamplerConfig::default()
        })
        .unwrap();
        // t = 0.5 -> 1.5 / 2 = 0.75
        assert!((sh[5] - 0.75).abs() < 1e-15);
        let bad = SamplerConfig {
            steps: 2,
            schedule: Schedule::Custom(vec![1.0, 1.0, 0.0]),
            ..SamplerConfig::default()
        };
        assert!(timesteps(&bad)
            .unwrap_err()
            .to_string()
            .contains("sampler.schedule"));
        let zero = SamplerConfig {
            steps: 0,
            ..SamplerConfig::default()
        };
        assert!(timesteps(&zero)
            .unwrap_err()
            .to_string()
            .contains("inference.denoise_steps"));
    }

    #[test]
    fn noise_is_seeded_and_standard_normal() {
        let mut a = vec![0.0f32; 20001];
        let mut b = vec![0.0f32; 20001];
        NoiseRng::new(7).fill_normal(&mut a);
        NoiseRng::new(7).fill_normal(&mut b);
        assert_eq!(a, b);
        NoiseRng::new(8).fill_normal(&mut b);
        assert_ne!(a, b);
        let n = a.len() as f64;
        let mean = a.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = a
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / n;
        // 5 sigma bounds for n = 20001
        assert!(mean.abs() < 5.0 / n.sqrt(), "mean {mean}");
        assert!((var - 1.0).abs() < 5.0 * (2.0 / n).sqrt(), "var {var}");
    }

    /// The ziggurat against the normal CDF: the fraction below each of 13 quantiles of a million
    /// draws (5-sigma binomial bounds), the tail beyond R = 3.44 included, and the odd moments.
    #[test]
    fn ziggurat_matches_the_normal_distribution() {
        let n = 1_000_000usize;
        let mut x = vec![0.0f32; n];
        NoiseRng::new(2024).fill_normal(&mut x);
        // (z, Phi(z))
        let q = [
            (-3.6, 1.591_086_7e-4),
            (-3.0, 1.349_898e-3),
            (-2.0, 2.275_013e-2),
            (-1.5, 6.680_720e-2),
            (-1.0, 0.158_655_25),
            (-0.5, 0.308_537_54),
            (0.0, 0.5),
            (0.3, 0.617_911_42),
            (1.0, 0.841_344_75),
            (1.7, 0.955_434_54),
            (2.5, 0.993_790_33),
            (3.0, 0.998_650_1),
            (3.6, 0.999_840_89),
        ];
        for (z, p) in q {
            let k = x.iter().filter(|&&v| f64::from(v) < z).count() as f64 / n as f64;
            let sigma = (p * (1.0 - p) / n as f64).sqrt();
            assert!(
                (k - p).abs() < 5.0 * sigma,
                "P(x < {z}) = {k}, expected {p}"
            );
        }
        let m3 = x.iter().map(|&v| f64::from(v).powi(3)).sum::<f64>() / n as f64;
        let m4 = x.iter().map(|&v| f64::from(v).powi(4)).sum::<f64>() / n as f64;
        // sd of the sample 3rd moment sqrt(15/n), of the 4th sqrt(96/n)
        assert!(
            m3.abs() < 5.0 * (15.0 / n as f64).sqrt(),
            "third moment {m3}"
        );
        assert!(
            (m4 - 3.0).abs() < 5.0 * (96.0 / n as f64).sqrt(),
            "fourth moment {m4}"
        );
        assert!(x.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn checked_euler_step_is_the_plain_step_and_flags_non_finite_velocities() {
        let v: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut a: Vec<f32> = (0..1000).map(|i| i as f32 * 0.01).collect();
        let mut b = a.clone();
        euler_step(&mut a, &v, -0.1);
        assert!(euler_step_checked(&mut b, &v, -0.1));
        assert_eq!(a, b);
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut w = v.clone();
            w[999] = bad;
            assert!(!euler_step_checked(&mut b, &w, -0.1), "{bad}");
        }
    }

    #[test]
    fn euler_on_exact_velocity_lands_on_x0() {
        // v = (x - x0) / t is the exact straight-path velocity; Euler reaches x0 at t = 0.
        let x0 = [0.3f32, -1.2, 2.0];
        let mut x = [1.0f32, 0.5, -0.7];
        let ts = timesteps(&SamplerConfig::default()).unwrap();
        for k in 0..10 {
            let t = ts[k] as f32;
            let v: Vec<f32> = x.iter().zip(&x0).map(|(a, b)| (a - b) / t).collect();
            euler_step(&mut x, &v, ts[k + 1] - ts[k]);
        }
        for i in 0..3 {
            assert!((x[i] - x0[i]).abs() < 1e-5);
        }
    }
}
