//! The sampler's arithmetic: the timestep schedule, the seeded noise generator and the Euler
//! step of flow matching. The ONNX calls live in [`crate::pipeline`].
//!
//! ## Why
//! The world model is DMD-distilled with classifier-free guidance baked in, so one denoiser call
//! per step and no unconditional branch. Flow matching with straight paths
//! (x_t = (1 - t) x_0 + t eps, the model predicts v = eps - x_0) integrates from t_0 = 1 (pure
//! noise) to t_m = 0 with Euler steps x_{k+1} = x_k + (t_{k+1} - t_k) v(x_k, t_k).
//!
//! The noise is our own xoshiro256** seeded through splitmix64, with Box-Muller normals, so the
//! same seed gives bit-identical noise on every machine and every crate version.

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

/// Deterministic normal noise (xoshiro256** + Box-Muller).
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

    /// Uniform in (0, 1] (never 0, so the logarithm of Box-Muller is finite).
    pub fn next_open01(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64)
    }

    /// Fills `out` with independent standard normals.
    pub fn fill_normal(&mut self, out: &mut [f32]) {
        let mut chunks = out.chunks_exact_mut(2);
        for pair in &mut chunks {
            let (a, b) = self.pair();
            pair[0] = a;
            pair[1] = b;
        }
        if let [last] = chunks.into_remainder() {
            *last = self.pair().0;
        }
    }

    fn pair(&mut self) -> (f32, f32) {
        let r = (-2.0 * self.next_open01().ln()).sqrt();
        let th = std::f64::consts::TAU * self.next_open01();
        ((r * th.cos()) as f32, (r * th.sin()) as f32)
    }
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
