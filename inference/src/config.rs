//! Building the crate's settings from the deployment config's `[inference]` keys.
//!
//! `realtime` owns the TOML schema (and depends on this crate, not the other way round), so these
//! constructors take the values, not the section.

use std::path::PathBuf;

use crate::contract::ContractParams;
use crate::error::{InferenceError, Result};
use crate::extract::ExtractConfig;
use crate::pipeline::PipelineConfig;
use crate::polyline::PolylineLimits;
use crate::sampler::{SamplerConfig, Schedule};
use crate::session::SessionConfig;
use crate::worker::WorkerConfig;

/// The `[inference]` keys this crate reads, as plain values.
#[derive(Debug, Clone, PartialEq)]
pub struct InferenceKeys {
    /// `inference.providers`
    pub providers: Vec<String>,
    /// `inference.strict_providers`
    pub strict_providers: bool,
    /// `inference.intra_threads`
    pub intra_threads: u32,
    /// `inference.denoise_steps`
    pub denoise_steps: u32,
    /// `inference.stall_timeout_s`
    pub stall_timeout_s: f64,
    /// `inference.trt_cache_dir`
    pub trt_cache_dir: Option<PathBuf>,
    /// `inference.fp16`
    pub fp16: bool,
}

impl InferenceKeys {
    /// Session settings.
    ///
    /// # Errors
    /// [`InferenceError::Config`] naming the key.
    pub fn session(&self) -> Result<SessionConfig> {
        SessionConfig::from_names(
            &self.providers,
            self.strict_providers,
            self.intra_threads as usize,
            self.trt_cache_dir.clone(),
            self.fp16,
        )
    }

    /// Pipeline settings for the ImagineUAV networks ([`ContractParams::imagineuav`]; Wan2.1
    /// timestep scale 1000, linear schedule, windows of 16 by 8).
    ///
    /// # Errors
    /// [`InferenceError::Config`] naming the key.
    pub fn imagineuav_pipeline(&self) -> Result<PipelineConfig> {
        Ok(PipelineConfig {
            session: self.session()?,
            params: ContractParams::imagineuav(),
            sampler: SamplerConfig {
                steps: self.denoise_steps as usize,
                schedule: Schedule::Linear,
                timestep_scale: 1000.0,
            },
            extract: ExtractConfig {
                stride: 8,
                min_confidence: 0.3,
            },
            limits: PolylineLimits::default(),
            max_tokens: 512,
            vocab_size: 256_384,
            warmup: true,
        })
    }

    /// Worker settings (nice +10, default polyline limits).
    ///
    /// # Errors
    /// [`InferenceError::Config`] naming `inference.stall_timeout_s` outside (0, 600] s.
    pub fn worker(&self) -> Result<WorkerConfig> {
        let s = self.stall_timeout_s;
        if !(s.is_finite() && s > 0.0 && s <= 600.0) {
            return Err(InferenceError::Config {
                key: "inference.stall_timeout_s",
                message: format!("{s} s; allowed (0, 600] s"),
            });
        }
        Ok(WorkerConfig {
            stall_timeout_ns: (s * 1e9) as u64,
            ..WorkerConfig::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::Provider;

    fn keys() -> InferenceKeys {
        InferenceKeys {
            providers: vec!["tensorrt".into(), "cuda".into(), "cpu".into()],
            strict_providers: false,
            intra_threads: 2,
            denoise_steps: 10,
            stall_timeout_s: 30.0,
            trt_cache_dir: Some("/var/cache/imagineuav/trt".into()),
            fp16: true,
        }
    }

    #[test]
    fn orin_keys_map_and_bad_values_name_their_key() {
        let p = keys().imagineuav_pipeline().unwrap();
        assert_eq!(
            p.session.providers,
            vec![Provider::TensorRt, Provider::Cuda, Provider::Cpu]
        );
        assert_eq!(
            (p.sampler.steps, p.session.intra_threads, p.session.fp16),
            (10, 2, true)
        );
        assert_eq!(keys().worker().unwrap().stall_timeout_ns, 30_000_000_000);
        let mut bad = keys();
        bad.stall_timeout_s = -1.0;
        assert!(bad
            .worker()
            .unwrap_err()
            .to_string()
            .contains("inference.stall_timeout_s"));
        bad.providers = vec!["npu".into()];
        assert!(bad
            .session()
            .unwrap_err()
            .to_string()
            .contains("inference.providers"));
    }
}
