//! Per-stage timings and the pipeline's overhead over bare `session.run`.
//!
//! [`bench_inference`] alternates full pipeline runs ([`Pipeline::imagine`]) with the bare
//! baseline ([`Pipeline::bare_runs`]: the same `session.run` calls on the same models and
//! preallocated inputs, nothing else) and returns every sample, so `imagineuav bench inference`
//! and the divan bench report the same figures. Overhead = median(pipeline) / median(bare) - 1:
//! what tokenizing, frame conversion, noise, Euler updates, output copies/checks, window
//! assembly, merging, composition and validation add to the models' own time.

use std::time::Instant;

use crate::error::Result;
use crate::frames::Frame256;
use crate::pipeline::{ModelPaths, Pipeline, PipelineConfig, StageTimes};
use crate::polyline::{Polyline, Pose};
use crate::runtime::Runtime;

/// Samples of one stage, µs.
#[derive(Debug, Clone, PartialEq)]
pub struct StageSamples {
    /// Stage name (`text`, `encode`, `denoise`, `decode`, `extract`, `compose`).
    pub name: &'static str,
    /// One value per run, µs.
    pub samples_us: Vec<f64>,
}

/// What [`bench_inference`] measured.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    /// Per-stage samples of the pipeline runs.
    pub stages: Vec<StageSamples>,
    /// Whole pipeline runs, µs.
    pub pipeline_us: Vec<f64>,
    /// Bare `session.run` baseline runs, µs.
    pub bare_us: Vec<f64>,
    /// Per-stage samples of the bare runs (`compose` all 0: it runs no model), so that each
    /// stage's own overhead can be told apart.
    pub bare_stages: Vec<StageSamples>,
}

/// Median of `v` (NaN when empty).
pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

impl BenchReport {
    /// Median over the samples of (pipeline_k / bare_k - 1), in percent: each pipeline run is
    /// paired with the bare run right after it, so slow drifts of the machine's load cancel.
    pub fn overhead_pct(&self) -> f64 {
        let r: Vec<f64> = self
            .pipeline_us
            .iter()
            .zip(&self.bare_us)
            .map(|(p, b)| (p / b - 1.0) * 100.0)
            .collect();
        median(&r)
    }

    /// median(pipeline) - median(bare), µs.
    pub fn overhead_us(&self) -> f64 {
        median(&self.pipeline_us) - median(&self.bare_us)
    }
}

/// A frame with structure (gradients), so that the bench does not run on a constant image.
pub fn bench_frame() -> Frame256 {
    let mut f = Frame256::black();
    for (i, px) in f.rgb.chunks_exact_mut(3).enumerate() {
        let (r, c) = (i / 256, i % 256);
        px[0] = (r as u8).wrapping_mul(3);
        px[1] = c as u8;
        px[2] = ((r + c) / 2) as u8;
    }
    f
}

/// Loads the pipeline from `paths` with `cfg` and measures `samples` pipeline runs and as many
/// bare runs, interleaved.
///
/// # Errors
/// Any load or run error.
pub fn bench_inference(
    rt: &Runtime,
    paths: &ModelPaths,
    cfg: PipelineConfig,
    samples: usize,
) -> Result<BenchReport> {
    let mut pipe = Pipeline::load(rt, paths, cfg)?;
    let frame = bench_frame();
    let mut out = Polyline::new(0, Pose::IDENTITY);
    let names = ["text", "encode", "denoise", "decode", "extract", "compose"];
    let mut stages: Vec<StageSamples> = names
        .iter()
        .map(|&name| StageSamples {
            name,
            samples_us: Vec::with_capacity(samples),
        })
        .collect();
    let mut bare_stages = stages.clone();
    let mut pipeline_us = Vec::with_capacity(samples);
    let mut bare_us = Vec::with_capacity(samples);
    for k in 0..samples {
        let t0 = Instant::now();
        pipe.imagine(
            &frame,
            "fly along the river",
            &Pose::IDENTITY,
            k as u64,
            k as u64,
            &mut out,
        )?;
        pipeline_us.push(t0.elapsed().as_secs_f64() * 1e6);
        let StageTimes {
            text_us,
            encode_us,
            denoise_us,
            decode_us,
            extract_us,
            compose_us,
        } = pipe.last_times();
        for (s, v) in stages.iter_mut().zip([
            text_us, encode_us, denoise_us, decode_us, extract_us, compose_us,
        ]) {
            s.samples_us.push(v);
        }
        let t0 = Instant::now();
        pipe.bare_runs()?;
        bare_us.push(t0.elapsed().as_secs_f64() * 1e6);
        let b = pipe.last_bare_times();
        for (s, v) in bare_stages.iter_mut().zip([
            b.text_us,
            b.encode_us,
            b.denoise_us,
            b.decode_us,
            b.extract_us,
            b.compose_us,
        ]) {
            s.samples_us.push(v);
        }
    }
    Ok(BenchReport {
        stages,
        pipeline_us,
        bare_us,
        bare_stages,
    })
}
