//! Seeded estimate noise: GPS-like first-order Gauss–Markov wander.
//!
//! ## Overview
//! PX4's `sensor_gps_sim` adds first-order Gauss–Markov noise to the simulated GPS and EKF2
//! follows it; on the real SITL flight the estimate wandered 0.09 / 0.15 / 0.19 m RMS from the
//! truth in x / y / z. [`GaussMarkov3`] reproduces that wander: per axis
//! `n[k+1] = a n[k] + σ √(1 − a²) ξ`, `a = exp(−dt/τ)`, stationary standard deviation σ.
//! The generator is a seeded `SmallRng`, so a seed gives the same sequence every run.

use nalgebra::Vector3;
use rand::rngs::SmallRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// Noise settings of the position/velocity estimate. All zero = the estimate is the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseConfig {
    /// Stationary standard deviation of the position wander per NED axis [m].
    pub pos_sigma_m: [f64; 3],
    /// Correlation time of the position wander [s].
    pub pos_tau_s: f64,
    /// Stationary standard deviation of the velocity estimate error per axis [m/s].
    pub vel_sigma_mps: [f64; 3],
    /// Correlation time of the velocity error [s].
    pub vel_tau_s: f64,
    /// Seed of the generator.
    pub seed: u64,
}

impl NoiseConfig {
    /// No noise: the estimate equals the ground truth.
    pub fn none() -> Self {
        Self {
            pos_sigma_m: [0.0; 3],
            pos_tau_s: 1.0,
            vel_sigma_mps: [0.0; 3],
            vel_tau_s: 1.0,
            seed: 0,
        }
    }

    /// The wander seen on the real PX4 SITL (SIH) flight: 0.09 / 0.15 / 0.19 m RMS.
    pub fn px4_sitl(seed: u64) -> Self {
        Self {
            pos_sigma_m: [0.09, 0.15, 0.19],
            pos_tau_s: 4.0,
            vel_sigma_mps: [0.03, 0.03, 0.03],
            vel_tau_s: 1.0,
            seed,
        }
    }
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self::px4_sitl(1)
    }
}

/// Three independent first-order Gauss–Markov processes.
#[derive(Debug, Clone)]
pub struct GaussMarkov3 {
    sigma: [f64; 3],
    tau_s: f64,
    value: Vector3<f64>,
}

impl GaussMarkov3 {
    /// A process started at a draw from its stationary distribution.
    pub fn new(sigma: [f64; 3], tau_s: f64, rng: &mut SmallRng) -> Self {
        let mut value = Vector3::zeros();
        for i in 0..3 {
            let xi: f64 = StandardNormal.sample(rng);
            value[i] = sigma[i] * xi;
        }
        Self {
            sigma,
            tau_s: tau_s.max(1e-6),
            value,
        }
    }

    /// Advances by `dt_s` and returns the new value.
    pub fn step(&mut self, dt_s: f64, rng: &mut SmallRng) -> Vector3<f64> {
        let a = (-dt_s / self.tau_s).exp();
        let b = (1.0 - a * a).max(0.0).sqrt();
        for i in 0..3 {
            if self.sigma[i] > 0.0 {
                let xi: f64 = StandardNormal.sample(rng);
                self.value[i] = a * self.value[i] + self.sigma[i] * b * xi;
            }
        }
        self.value
    }

    /// Current value.
    pub fn value(&self) -> Vector3<f64> {
        self.value
    }
}

/// Position and velocity estimate errors with their own seeded generator.
#[derive(Debug, Clone)]
pub struct EstimateNoise {
    rng: SmallRng,
    pos: GaussMarkov3,
    vel: GaussMarkov3,
}

impl EstimateNoise {
    /// Builds the processes from `cfg` (seeded by `cfg.seed`).
    pub fn new(cfg: &NoiseConfig) -> Self {
        let mut rng = SmallRng::seed_from_u64(cfg.seed);
        let pos = GaussMarkov3::new(cfg.pos_sigma_m, cfg.pos_tau_s, &mut rng);
        let vel = GaussMarkov3::new(cfg.vel_sigma_mps, cfg.vel_tau_s, &mut rng);
        Self { rng, pos, vel }
    }

    /// Advances both processes by `dt_s`; returns (position error [m], velocity error [m/s]).
    pub fn step(&mut self, dt_s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let p = self.pos.step(dt_s, &mut self.rng);
        let v = self.vel.step(dt_s, &mut self.rng);
        (p, v)
    }

    /// Current (position error, velocity error).
    pub fn current(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.pos.value(), self.vel.value())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stationary_std_matches_sigma_and_seed_repeats() {
        let cfg = NoiseConfig::px4_sitl(7);
        let mut a = EstimateNoise::new(&cfg);
        let mut b = EstimateNoise::new(&cfg);
        let n = 400_000;
        let mut sum2 = Vector3::zeros();
        for _ in 0..n {
            let (pa, _) = a.step(0.01);
            let (pb, _) = b.step(0.01);
            assert_eq!(pa, pb);
            sum2 += pa.component_mul(&pa);
        }
        let rms = (sum2 / n as f64).map(f64::sqrt);
        for i in 0..3 {
            let rel = rms[i] / cfg.pos_sigma_m[i];
            assert!(
                (0.75..1.25).contains(&rel),
                "axis {i}: rms {} vs sigma {}",
                rms[i],
                cfg.pos_sigma_m[i]
            );
        }
    }

    #[test]
    fn zero_sigma_is_zero() {
        let mut n = EstimateNoise::new(&NoiseConfig::none());
        for _ in 0..100 {
            let (p, v) = n.step(0.01);
            assert_eq!(p, Vector3::zeros());
            assert_eq!(v, Vector3::zeros());
        }
    }
}
