//! Inference benches.
//!
//! First prints the overhead report of [`inference::bench::bench_inference`] on the bench models
//! (`models/test/bench/`, real compute) and on the small test models, then runs the divan benches
//! of the pipeline, the bare `session.run` baseline and the extraction arithmetic.
//!
//! `cargo bench -p inference --features bench --bench pipeline`

use std::path::Path;

use inference::bench::{bench_frame, bench_inference, median};
use inference::extract::{compose, smooth_low_confidence};
use inference::pipeline::{ModelPaths, Pipeline, PipelineConfig};
use inference::polyline::{Polyline, Pose};
use inference::runtime::init_runtime;

fn models(sub: &str) -> ModelPaths {
    ModelPaths::in_dir(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../models/test")
            .join(sub),
    )
}

fn report(label: &str, paths: &ModelPaths, cfg: PipelineConfig, samples: usize) {
    let rt = match init_runtime(None) {
        Ok(rt) => rt,
        Err(e) => return eprintln!("skipping the overhead report: {e}"),
    };
    match bench_inference(&rt, paths, cfg, samples) {
        Ok(r) => {
            println!(
                "{label}: pipeline median {:.1} us, bare session.run median {:.1} us, overhead {:.1} us = {:.2} %",
                median(&r.pipeline_us),
                median(&r.bare_us),
                r.overhead_us(),
                r.overhead_pct()
            );
            for s in &r.stages {
                println!("  {:8} median {:10.1} us", s.name, median(&s.samples_us));
            }
        }
        Err(e) => eprintln!("{label}: {e}"),
    }
}

/// The small models with smoothing off (the bench frame gives low test-extractor confidences).
fn small_cfg() -> PipelineConfig {
    let mut c = PipelineConfig::test_small();
    c.extract.min_confidence = 0.0;
    c
}

fn main() {
    report(
        "bench models (256x256, 17 frames, 10 steps)",
        &models("bench"),
        PipelineConfig::bench(),
        25,
    );
    report("small test models", &models(""), small_cfg(), 200);
    divan::main();
}

#[divan::bench(sample_count = 200)]
fn small_pipeline_imagine(b: divan::Bencher) {
    let Ok(rt) = init_runtime(None) else { return };
    let Ok(mut pipe) = Pipeline::load(&rt, &models(""), small_cfg()) else {
        return;
    };
    let frame = bench_frame();
    let mut out = Polyline::new(0, Pose::IDENTITY);
    b.bench_local(|| {
        pipe.imagine(
            &frame,
            "fly along the river",
            &Pose::IDENTITY,
            1,
            1,
            &mut out,
        )
    });
}

#[divan::bench(sample_count = 200)]
fn small_bare_session_runs(b: divan::Bencher) {
    let Ok(rt) = init_runtime(None) else { return };
    let Ok(mut pipe) = Pipeline::load(&rt, &models(""), small_cfg()) else {
        return;
    };
    b.bench_local(|| pipe.bare_runs());
}

#[divan::bench]
fn compose_80_motions(b: divan::Bencher) {
    let motions = vec![[0.3, 0.01, 0.02, 0.001, -0.002, 0.05]; 80];
    let conf = vec![0.9f32; 80];
    let mut out = Polyline::new(0, Pose::IDENTITY);
    let mut poses = Vec::with_capacity(81);
    b.bench_local(|| {
        compose(
            &Pose::IDENTITY,
            divan::black_box(&motions),
            &conf,
            &mut out,
            &mut poses,
        )
    });
}

#[divan::bench]
fn smooth_80_motions(b: divan::Bencher) {
    let conf: Vec<f32> = (0..80)
        .map(|k| if k % 7 == 3 { 0.1 } else { 0.9 })
        .collect();
    let base = vec![[0.3, 0.01, 0.02, 0.001, -0.002, 0.05]; 80];
    let mut motions = base.clone();
    b.bench_local(|| {
        motions.copy_from_slice(&base);
        smooth_low_confidence(&mut motions, &conf, 0.3)
    });
}

/// The pipeline's own fixed costs at the bench-model sizes (what the overhead is made of).
#[divan::bench]
fn noise_fill_16x5x32x32(b: divan::Bencher) {
    let mut x = vec![0.0f32; 16 * 5 * 32 * 32];
    b.bench_local(|| inference::sampler::NoiseRng::new(divan::black_box(7)).fill_normal(&mut x));
}

#[divan::bench]
fn frame_to_planar_256(b: divan::Bencher) {
    let f = bench_frame();
    let mut out = vec![0.0f32; 3 * 256 * 256];
    b.bench_local(|| f.to_planar(256, &mut out));
}
