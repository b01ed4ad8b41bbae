//! Shared helpers of the integration tests (not a test target itself).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use inference::pipeline::{ModelPaths, PipelineConfig};
use inference::runtime::{init_runtime, Runtime};

pub fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/test")
}

pub fn model(name: &str) -> PathBuf {
    models().join(format!("{name}.onnx"))
}

pub fn rt() -> Runtime {
    init_runtime(None).unwrap_or_else(|e| panic!("{e}"))
}

pub fn paths() -> ModelPaths {
    ModelPaths::in_dir(&models())
}

pub fn cfg() -> PipelineConfig {
    PipelineConfig::test_small()
}
