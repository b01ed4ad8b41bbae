//! `imagineuav bench <what>`: latency figures measured on this computer (users run them on their
//! own vehicle computer). Each bench returns [`Figure`]s: n, median, p99, p99.9, max, unit.
//!
//! The timings wrap the library calls with `std::time::Instant`; the libraries themselves read
//! no clock.

use crate::figures::Figure;
use planner::map::{LocalMap, MapConfig};
use planner::Vec3;
use std::path::PathBuf;
use std::time::Instant;

/// What can be benchmarked.
pub const WHAT: &[&str] = &["replan", "esdf", "link", "loop", "inference", "all"];

/// `<home>/fixtures/<name>` ([`realtime::paths::home_dir`]).
fn fixture(name: &str) -> Result<PathBuf, String> {
    realtime::paths::home_dir("fixtures")
        .map(|d| d.join(name))
        .map_err(|e| e.to_string())
}

fn us_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e6
}

/// Replans on the standard forest problem (`fixtures/forest.json`), with a slightly different
/// start each time.
///
/// # Errors
/// The fixture is missing or the planner refuses it.
pub fn bench_replan(n: usize) -> Result<Vec<Figure>, String> {
    let text = std::fs::read_to_string(fixture("forest.json")?)
        .map_err(|e| format!("fixtures/forest.json: {e}"))?;
    let mut b = planner::forest_bench::ForestBench::new(&text, planner::PlannerParams::default())
        .map_err(|e| e.to_string())?;
    for k in 0..20 {
        b.replan(k);
    }
    let mut samples = Vec::with_capacity(n);
    let mut ok = 0usize;
    for k in 0..n {
        let t = Instant::now();
        let out = b.replan(k as u32);
        samples.push(us_since(t));
        ok += usize::from(out.is_ok());
    }
    let mut f = Figure::from_samples(
        "replan, forest problem (7 m, ~20 control points)",
        "us",
        &samples,
    );
    f.name = format!("{} [{ok}/{n} Ok]", f.name);
    Ok(vec![f])
}

/// ESDF updates of a 5.5 x 5.5 x 4.5 m box at 0.1 m (Fast-Planner's local map) holding the forest
/// cylinders near the centre of the forest problem, and of the whole 20 x 20 x 5 m map.
///
/// # Errors
/// The fixture is missing or the map refuses its configuration.
pub fn bench_esdf(n: usize) -> Result<Vec<Figure>, String> {
    let text = std::fs::read_to_string(fixture("forest.json")?)
        .map_err(|e| format!("fixtures/forest.json: {e}"))?;
    let (world, _) =
        planner::map::shapes::ShapeWorld::from_forest_json(&text).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    for (label, size, reps) in [
        (
            "ESDF update 5.5 x 5.5 x 4.5 m @ 0.1 m",
            Vec3::new(5.5, 5.5, 4.5),
            n,
        ),
        (
            "ESDF update 20 x 20 x 5 m @ 0.1 m",
            Vec3::new(20.0, 20.0, 5.0),
            (n / 20).max(5),
        ),
    ] {
        let mut map = LocalMap::new(MapConfig {
            size_m: size,
            resolution_m: 0.1,
            inflation_m: 0.0,
        })
        .map_err(|e| e.to_string())?;
        map.recenter(&Vec3::new(0.0, 0.0, 2.5));
        world.rasterize_into(&mut map);
        map.update_esdf();
        let mut samples = Vec::with_capacity(reps);
        for _ in 0..reps {
            // mark one cell so the update has work to do, as after a scan
            map.set_occupied_box(&Vec3::new(0.0, 0.0, 2.0), &Vec3::new(0.05, 0.05, 2.05));
            let t = Instant::now();
            map.update_esdf();
            samples.push(us_since(t));
        }
        out.push(Figure::from_samples(label, "us", &samples));
    }
    Ok(out)
}

/// MAVLink: setpoint encode, and telemetry decode of a real PX4 SITL capture
/// (`../shared/data/tlog/px4_sitl_sih_offboard.tlog` when present, else the ArduSub fixture).
///
/// # Errors
/// No capture could be read.
pub fn bench_link(n: usize) -> Result<Vec<Figure>, String> {
    use firmware_io::bench_api::encode_setpoints;
    use firmware_io::codec::{Encoder, FrameParser};
    use firmware_io::telemetry::decode_stream;
    let mut enc = Encoder::new(1, 191, None);
    let mut samples = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        std::hint::black_box(encode_setpoints(&mut enc, 1));
        samples.push(us_since(t) * 1e3);
    }
    let mut figs = vec![Figure::from_samples(
        "setpoint encode (SET_POSITION_TARGET_LOCAL_NED)",
        "ns",
        &samples,
    )];

    let shared = realtime::paths::data_dir()
        .map(|d| d.join("tlog").join("px4_sitl_sih_offboard.tlog"))
        .ok()
        .filter(|p| p.is_file());
    let (name, path) = match shared {
        Some(p) => ("PX4 SITL capture", p),
        None => ("ArduSub fixture", fixture("ardusub_log_tools_small.tlog")?),
    };
    let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    // strip the 8-byte tlog timestamps: the frames as they came off the wire
    let mut wire = Vec::with_capacity(bytes.len());
    let mut frames = 0usize;
    for item in firmware_io::tlog::TlogReader::new(&bytes) {
        if let firmware_io::tlog::TlogItem::Frame { frame, .. } = item {
            wire.extend_from_slice(frame.bytes());
            frames += 1;
        }
    }
    let mut per_frame = Vec::new();
    for _ in 0..(n / 1000).clamp(3, 20) {
        let mut parser = FrameParser::new();
        let mut state = firmware_io::VehicleState::default();
        let t = Instant::now();
        let s = decode_stream(&wire, &mut parser, &mut state, (1, 1));
        let ns = us_since(t) * 1e3;
        per_frame.push(ns / (s.frames.max(1) as f64));
    }
    figs.push(Figure::from_samples(
        &format!("telemetry decode per frame ({name}, {frames} frames)"),
        "ns",
        &per_frame,
    ));
    Ok(figs)
}

/// The imagination pipeline on the bench models (`models/test/bench`, 256 x 256, 10 denoising
/// steps, CPU): per stage, the whole pipeline, and a bare `session.run` baseline.
///
/// # Errors
/// ONNX Runtime or the models could not be loaded.
pub fn bench_inference(n: usize) -> Result<Vec<Figure>, String> {
    use inference::pipeline::{ModelPaths, PipelineConfig};
    let rt = inference::runtime::init_runtime(None).map_err(|e| e.to_string())?;
    let dir = realtime::paths::home_dir("models")
        .map_err(|e| e.to_string())?
        .join("test")
        .join("bench");
    let paths = ModelPaths::in_dir(&dir);
    let r = inference::bench::bench_inference(&rt, &paths, PipelineConfig::bench(), n.max(3))
        .map_err(|e| e.to_string())?;
    let mut figs: Vec<Figure> = r
        .stages
        .iter()
        .map(|s| Figure::from_samples(&format!("inference stage {}", s.name), "us", &s.samples_us))
        .collect();
    // each stage's bare session.run calls alone (compose runs no model)
    figs.extend(
        r.bare_stages
            .iter()
            .filter(|s| s.name != "compose")
            .map(|s| {
                Figure::from_samples(
                    &format!("bare session.run, stage {}", s.name),
                    "us",
                    &s.samples_us,
                )
            }),
    );
    figs.push(Figure::from_samples(
        "inference pipeline (whole)",
        "us",
        &r.pipeline_us,
    ));
    figs.push(Figure::from_samples(
        "bare session.run of the same models",
        "us",
        &r.bare_us,
    ));
    let pct: Vec<f64> = r
        .pipeline_us
        .iter()
        .zip(&r.bare_us)
        .map(|(p, b)| (p / b - 1.0) * 100.0)
        .collect();
    figs.push(Figure::from_samples(
        "pipeline overhead over bare runs",
        "%",
        &pct,
    ));
    Ok(figs)
}

/// The 100 Hz planner loop's wake-up lateness, tick and replan latency, idle and with a
/// CPU-saturating thread on the other core (an inference stand-in); SCHED_FIFO and pinning when
/// permitted; the loop sleeps with a spin guard of `spin_guard_us` (`loop.spin_guard_us`, 0 =
/// plain sleeps). `n` ticks per case (at 100 Hz: n / 100 seconds).
///
/// # Errors
/// Never; kept fallible like the other benches.
pub fn bench_loop(n: usize, spin_guard_us: f64) -> Result<Vec<Figure>, String> {
    let secs = (n as f64 / 100.0).clamp(2.0, 120.0);
    let guard_ns = (spin_guard_us.max(0.0) * 1000.0) as u64;
    let mut out = Vec::new();
    for with_load in [false, true] {
        let r = realtime::executive::bench::bench_loop(secs, with_load, guard_ns);
        let load = if with_load { "with load" } else { "idle" };
        let tag = format!("{load}, spin guard {spin_guard_us:.0} us");
        let fig = |name: &str, s: &realtime::stats::Summary| Figure {
            name: format!("{name}, {tag}"),
            unit: "us".into(),
            n: s.n as usize,
            median: s.median_us,
            p99: s.p99_us,
            p99_9: s.p999_us,
            max: s.max_us,
        };
        out.push(fig("loop wake-up lateness", &r.lateness));
        out.push(fig("loop tick", &r.tick));
        out.push(fig("loop replan", &r.replan));
        for w in &r.warnings {
            eprintln!("bench loop: {w}");
        }
    }
    Ok(out)
}
