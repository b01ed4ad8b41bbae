//! The crate's error type: every variant names the thing that failed (model, tensor, file, key).

use std::path::PathBuf;

use crate::contract::ContractError;
use crate::runtime::RuntimeError;

/// Everything that can go wrong between a model file and a published polyline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InferenceError {
    /// ONNX Runtime could not be found or started.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// A model does not satisfy the contract of `docs/models.md`.
    #[error(transparent)]
    Contract(#[from] ContractError),
    /// A configuration value is out of range or unknown.
    #[error("config key {key}: {message}")]
    Config {
        /// The key, e.g. `inference.providers`.
        key: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// A requested execution provider is not available (strict mode).
    #[error("execution provider {provider} requested (inference.strict_providers = true) but not available in this ONNX Runtime build; available: [{available}]")]
    ProviderUnavailable {
        /// The provider, as named in the config.
        provider: &'static str,
        /// The providers the loaded library offers.
        available: String,
    },
    /// ONNX Runtime failed while building or running a session.
    #[error("model {model}: ONNX Runtime: {message}")]
    Ort {
        /// Which model (`text_encoder`, `dit`, ...).
        model: &'static str,
        /// ONNX Runtime's message.
        message: String,
    },
    /// A model file could not be loaded.
    #[error("model {model} ({path}): {message}")]
    Load {
        /// Which model.
        model: &'static str,
        /// The file.
        path: PathBuf,
        /// ONNX Runtime's message.
        message: String,
    },
    /// A model returned NaN or infinity.
    #[error("model {model}: output {tensor} has a non-finite value at flat index {index}")]
    NonFinite {
        /// Which model.
        model: &'static str,
        /// Which output.
        tensor: &'static str,
        /// First non-finite element.
        index: usize,
    },
    /// The output polyline failed validation.
    #[error("polyline rejected: {0}")]
    Invalid(#[from] crate::polyline::PolylineError),
    /// Action extraction could not produce a trajectory.
    #[error("action extraction: {0}")]
    Extraction(String),
}

/// Shorthand used across the crate.
pub type Result<T> = std::result::Result<T, InferenceError>;

/// Wraps an `ort` error with the model it came from.
pub(crate) fn ort_err(model: &'static str) -> impl FnOnce(ort::Error) -> InferenceError {
    move |e| InferenceError::Ort {
        model,
        message: e.to_string(),
    }
}
