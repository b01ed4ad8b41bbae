//! Sessions: execution-provider preference from the config, strict mode, thread counts, the
//! contract check at load and a warm-up run.
//!
//! ## Providers
//! The config lists providers in order of preference (`tensorrt`, `cuda`, `cpu`). ONNX Runtime
//! tries them in that order per graph node and always keeps CPU as the last resort. A provider
//! the loaded library was not built with is skipped with a warning — or, with
//! `strict_providers = true`, refused with [`InferenceError::ProviderUnavailable`] before the
//! session is built (and registered with `error_on_failure`, so a provider that is present but
//! fails to start, e.g. no GPU, is an error too). TensorRT gets the engine cache folder and the
//! fp16 switch from the config.
//!
//! The PyPI `onnxruntime` wheel of the default setup is CPU-only: there, `cuda` and `tensorrt`
//! are unavailable, and strict mode says so. They are also unavailable when the crate is built
//! without its `cuda` / `tensorrt` cargo features (the default build).

use std::path::{Path, PathBuf};

#[cfg(feature = "tensorrt")]
use ort::ep::TensorRT;
#[cfg(feature = "cuda")]
use ort::ep::CUDA;
use ort::ep::{ExecutionProvider, ExecutionProviderDispatch, CPU};
use ort::session::Session;

use crate::contract::{self, ContractParams, ModelKind};
use crate::error::{InferenceError, Result};
use crate::runtime::Runtime;

/// An execution provider the config can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Provider {
    /// NVIDIA TensorRT (engine cache, fp16).
    TensorRt,
    /// NVIDIA CUDA.
    Cuda,
    /// The default CPU provider.
    Cpu,
}

impl Provider {
    /// The config spelling (`tensorrt`, `cuda`, `cpu`).
    pub const fn name(self) -> &'static str {
        match self {
            Provider::TensorRt => "tensorrt",
            Provider::Cuda => "cuda",
            Provider::Cpu => "cpu",
        }
    }

    /// Parses a config spelling.
    ///
    /// # Errors
    /// [`InferenceError::Config`] naming `inference.providers` for anything else.
    pub fn parse(s: &str) -> Result<Provider> {
        match s.trim().to_ascii_lowercase().as_str() {
            "tensorrt" | "trt" => Ok(Provider::TensorRt),
            "cuda" => Ok(Provider::Cuda),
            "cpu" => Ok(Provider::Cpu),
            other => Err(InferenceError::Config {
                key: "inference.providers",
                message: format!("unknown provider {other:?}; allowed: tensorrt, cuda, cpu"),
            }),
        }
    }

    /// Whether the loaded ONNX Runtime library was built with this provider.
    ///
    /// # Errors
    /// ONNX Runtime's error when it cannot list its providers.
    pub fn is_available(self) -> Result<bool> {
        // a provider whose cargo feature is off is never available (its ort type is compiled out)
        let r = match self {
            #[cfg(feature = "tensorrt")]
            Provider::TensorRt => TensorRT::is_available(),
            #[cfg(not(feature = "tensorrt"))]
            Provider::TensorRt => Ok(false),
            #[cfg(feature = "cuda")]
            Provider::Cuda => CUDA::is_available(),
            #[cfg(not(feature = "cuda"))]
            Provider::Cuda => Ok(false),
            Provider::Cpu => CPU::is_available(),
        };
        r.map_err(|e| InferenceError::Ort {
            model: "runtime",
            message: e.to_string(),
        })
    }
}

/// How sessions are built (the `[inference]` keys of the deployment config).
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// Providers in order of preference (`inference.providers`).
    pub providers: Vec<Provider>,
    /// Fail when a requested provider is unavailable (`inference.strict_providers`).
    pub strict: bool,
    /// ONNX Runtime intra-op threads (`inference.intra_threads`, >= 1).
    pub intra_threads: usize,
    /// TensorRT engine cache folder (`inference.trt_cache_dir`).
    pub trt_cache_dir: Option<PathBuf>,
    /// Allow fp16 TensorRT engines (`inference.fp16`).
    pub fp16: bool,
}

impl SessionConfig {
    /// CPU only, `intra_threads` threads, not strict.
    pub fn cpu(intra_threads: usize) -> SessionConfig {
        SessionConfig {
            providers: vec![Provider::Cpu],
            strict: false,
            intra_threads: intra_threads.max(1),
            trt_cache_dir: None,
            fp16: false,
        }
    }

    /// From the config's spelling of the keys.
    ///
    /// # Errors
    /// [`InferenceError::Config`] naming the key for an unknown provider, an empty list or
    /// `intra_threads == 0`.
    pub fn from_names<S: AsRef<str>>(
        providers: &[S],
        strict: bool,
        intra_threads: usize,
        trt_cache_dir: Option<PathBuf>,
        fp16: bool,
    ) -> Result<SessionConfig> {
        if providers.is_empty() {
            return Err(InferenceError::Config {
                key: "inference.providers",
                message: "empty; list at least one of tensorrt, cuda, cpu".into(),
            });
        }
        if intra_threads == 0 {
            return Err(InferenceError::Config {
                key: "inference.intra_threads",
                message: "0; need at least 1 thread".into(),
            });
        }
        let providers = providers
            .iter()
            .map(|s| Provider::parse(s.as_ref()))
            .collect::<Result<Vec<_>>>()?;
        Ok(SessionConfig {
            providers,
            strict,
            intra_threads,
            trt_cache_dir,
            fp16,
        })
    }

    /// The providers that will be registered, in order: the requested ones the library has.
    ///
    /// # Errors
    /// In strict mode, [`InferenceError::ProviderUnavailable`] for the first requested provider
    /// the library lacks.
    pub fn resolve(&self) -> Result<Vec<Provider>> {
        let mut used = Vec::with_capacity(self.providers.len());
        for &p in &self.providers {
            if p.is_available()? {
                used.push(p);
            } else if self.strict {
                return Err(InferenceError::ProviderUnavailable {
                    provider: p.name(),
                    available: available_providers()?.join(", "),
                });
            } else {
                tracing::warn!(
                    provider = p.name(),
                    "execution provider not available; skipped"
                );
            }
        }
        if used.is_empty() {
            used.push(Provider::Cpu);
        }
        Ok(used)
    }

    fn dispatches(&self, used: &[Provider]) -> Vec<ExecutionProviderDispatch> {
        used.iter()
            .filter_map(|p| {
                let d = match p {
                    #[cfg(feature = "tensorrt")]
                    Provider::TensorRt => {
                        let mut trt = TensorRT::default().with_fp16(self.fp16);
                        if let Some(dir) = &self.trt_cache_dir {
                            trt = trt
                                .with_engine_cache(true)
                                .with_engine_cache_path(dir.display())
                                .with_timing_cache(true)
                                .with_timing_cache_path(dir.display());
                        }
                        trt.build()
                    }
                    #[cfg(feature = "cuda")]
                    Provider::Cuda => CUDA::default().build(),
                    Provider::Cpu => CPU::default().build(),
                    // compiled out: `resolve` never returns them
                    #[allow(unreachable_patterns)]
                    _ => return None,
                };
                Some(if self.strict { d.error_on_failure() } else { d })
            })
            .collect()
    }
}

/// Providers the loaded ONNX Runtime library was built with (config spelling).
///
/// # Errors
/// ONNX Runtime's error when it cannot list them.
pub fn available_providers() -> Result<Vec<&'static str>> {
    let mut v = Vec::new();
    for p in [Provider::TensorRt, Provider::Cuda, Provider::Cpu] {
        if p.is_available()? {
            v.push(p.name());
        }
    }
    Ok(v)
}

/// A loaded, contract-checked model.
pub struct ModelSession {
    /// Which model.
    pub kind: ModelKind,
    /// The ONNX Runtime session.
    pub session: Session,
    /// Providers registered for it, in order.
    pub providers: Vec<Provider>,
}

impl std::fmt::Debug for ModelSession {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelSession")
            .field("kind", &self.kind)
            .field("providers", &self.providers)
            .finish()
    }
}

/// Builds a session for `kind` from `path` with `cfg`, and checks it against the contract at
/// sizes `params`.
///
/// # Errors
/// [`InferenceError::ProviderUnavailable`] (strict), [`InferenceError::Load`] naming the file,
/// [`InferenceError::Contract`] naming model, tensor, expected and found.
pub fn load_model(
    rt: &Runtime,
    kind: ModelKind,
    path: &Path,
    cfg: &SessionConfig,
    params: &ContractParams,
) -> Result<ModelSession> {
    let used = cfg.resolve()?;
    let load_err = |message: String| InferenceError::Load {
        model: kind.name(),
        path: path.to_path_buf(),
        message,
    };
    if !path.is_file() {
        return Err(load_err("no such file".into()));
    }
    let session = Session::builder(&rt.env)
        .map_err(|e| load_err(e.to_string()))?
        .with_intra_threads(cfg.intra_threads)
        .map_err(|e| load_err(e.to_string()))?
        .with_execution_providers(cfg.dispatches(&used))
        .map_err(|e| load_err(e.to_string()))?
        .commit_from_file(path)
        .map_err(|e| load_err(e.to_string()))?;
    contract::check(
        &contract::spec(kind, params),
        session.inputs(),
        session.outputs(),
    )?;
    Ok(ModelSession {
        kind,
        session,
        providers: used,
    })
}
