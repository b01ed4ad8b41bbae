//! ULog decoding and replay benches: decoding the 23 MB PX4 SITL log (read in place from
//! `../shared/data/ulog`, skipped when absent) and a fixture log, and a whole replay of the real
//! OFFBOARD fixture log with the kinodynamic planner.
//!
//! Run: `cargo bench -p hil --bench replay`.

use std::path::{Path, PathBuf};

use divan::{black_box, Bencher};
use hil::replay::{run_streams, KinodynamicPlanner, ReplayOptions};
use realtime::ulog::read::{read_bytes, state_stream, ReadOptions};

fn main() {
    divan::main();
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn bytes_of(path: &Path) -> Option<Vec<u8>> {
    match std::fs::read(path) {
        Ok(b) => Some(b),
        Err(e) => {
            eprintln!("skipping: {}: {e}", path.display());
            None
        }
    }
}

/// Decode + ENU state stream of the 23.7 MB SITL log (13 122 local positions, 25 921 attitudes).
#[divan::bench(sample_count = 30, sample_size = 1)]
fn decode_sitl_log(b: Bencher) {
    let Some(bytes) = bytes_of(&root().join("../shared/data/ulog/px4_sitl_sih_offboard.ulg"))
    else {
        return;
    };
    b.bench(|| {
        let s =
            read_bytes(black_box(&bytes), ReadOptions::default()).map(|s| state_stream(&s).len());
        black_box(s.ok())
    });
}

/// Decode + state stream of the 2.6 MB real OFFBOARD fixture.
#[divan::bench(sample_count = 50, sample_size = 1)]
fn decode_gps_interference_fixture(b: Bencher) {
    let Some(bytes) = bytes_of(&root().join("fixtures/flight-review-rs_gps_interference.ulg"))
    else {
        return;
    };
    b.bench(|| {
        let s =
            read_bytes(black_box(&bytes), ReadOptions::default()).map(|s| state_stream(&s).len());
        black_box(s.ok())
    });
}

/// The whole 62 s replay of the OFFBOARD fixture (623 replans at 10 Hz, 6221 setpoints).
#[divan::bench(sample_count = 10, sample_size = 1)]
fn replay_gps_interference_fixture(b: Bencher) {
    let path = root().join("fixtures/flight-review-rs_gps_interference.ulg");
    let Some(bytes) = bytes_of(&path) else {
        return;
    };
    let Ok(log) = read_bytes(&bytes, ReadOptions::default()) else {
        return;
    };
    let opts = ReplayOptions::default();
    b.bench(|| {
        let Ok(mut planner) = KinodynamicPlanner::new(planner::PlannerParams::default(), 300)
        else {
            return None;
        };
        Some(run_streams(&log, &mut planner, &opts, &path).output_bytes)
    });
}
