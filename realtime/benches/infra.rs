//! Hot-path costs of the executive's infrastructure: latest-value slot publish/read (idle and
//! with a concurrent writer), newest-wins mailbox, flight-log push, latency recording, one
//! failsafe step, and the logger's write + flush + fdatasync of a 50 ms batch.
//!
//! `cargo bench -p realtime --bench infra`

use realtime::failsafe::{Failsafe, FailsafeConfig, FailsafeInputs, FailsafeMode};
use realtime::slot::{LatestSlot, NewestWins};
use realtime::stats::{LatencyStats, Stage};
use realtime::ulog::logger::LogSink;
use realtime::ulog::writer::{UlogHeader, UlogWriter};
use realtime::ulog::{Record, SetpointRec, VehicleStateRec};
use std::hint::black_box;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

fn main() {
    divan::main();
}

#[divan::bench]
fn slot_publish(b: divan::Bencher) {
    let s = LatestSlot::new(VehicleStateRec::default());
    b.bench_local(|| s.publish(black_box(VehicleStateRec::default())));
}

#[divan::bench]
fn slot_read_idle(b: divan::Bencher) {
    let s = LatestSlot::with_value(VehicleStateRec::default());
    b.bench_local(|| black_box(s.read()));
}

#[divan::bench]
fn slot_read_with_writer_at_1khz(b: divan::Bencher) {
    let s = Arc::new(LatestSlot::with_value(VehicleStateRec::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let w = {
        let (s, stop) = (s.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut k = 0u64;
            while !stop.load(Ordering::Relaxed) {
                k += 1;
                s.publish(VehicleStateRec {
                    timestamp_us: k,
                    ..VehicleStateRec::default()
                });
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        })
    };
    b.bench_local(|| black_box(s.read()));
    stop.store(true, Ordering::Relaxed);
    let _ = w.join();
}

#[divan::bench]
fn newest_wins_put_take(b: divan::Bencher) {
    let m = NewestWins::<[f32; 3 * 81]>::new();
    b.bench_local(|| {
        m.put(black_box([0.0; 3 * 81]));
        black_box(m.take())
    });
}

#[divan::bench]
fn log_push_pop(b: divan::Bencher) {
    let sink = LogSink::detached(1024);
    b.bench_local(|| {
        sink.push(Record::Setpoint(black_box(SetpointRec::default())));
        black_box(sink.pop())
    });
}

#[divan::bench]
fn stats_record(b: divan::Bencher) {
    let mut s = LatencyStats::new();
    let mut k = 0u64;
    b.bench_local(|| {
        k = k.wrapping_add(7919);
        s.record_ns(Stage::Tick, black_box(1000 + k % 1_000_000));
    });
}

#[divan::bench]
fn failsafe_step(b: divan::Bencher) {
    let cfg = FailsafeConfig {
        link_loss_ns: 1_000_000_000,
        odometry_stale_ns: 300_000_000,
        planner_stale_ns: 500_000_000,
        reference_stale_ns: 30_000_000_000,
        inference_stall_ns: 10_000_000_000,
        inference_dead_ns: 60_000_000_000,
        recovery_ns: 1_000_000_000,
    };
    let mut f = Failsafe::new(cfg, FailsafeMode::Nominal, 0);
    let mut t = 0u64;
    b.bench_local(|| {
        t += 10_000_000;
        black_box(f.step(&FailsafeInputs {
            now_ns: t,
            link_last_heard_ns: Some(t),
            last_odometry_ns: Some(t),
            last_plan_ok_ns: Some(t),
            reference_received_ns: Some(t),
            inference_heartbeat_ns: Some(t),
            ..FailsafeInputs::default()
        }))
    });
}

/// A 50 ms batch at 100 Hz state + setpoint + timing (15 records), written, flushed, fdatasync'd.
#[divan::bench(sample_count = 50, sample_size = 1)]
fn logger_batch_write_flush_sync(b: divan::Bencher) {
    let dir = std::env::temp_dir().join(format!("rt-infra-bench-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join("bench.ulg");
    let Ok(file) = std::fs::File::create(&path) else {
        return;
    };
    let Ok(mut w) = UlogWriter::new(std::io::BufWriter::new(file), &UlogHeader::default()) else {
        return;
    };
    b.bench_local(|| {
        for k in 0..5u64 {
            let _ = w.write_record(&Record::VehicleState(VehicleStateRec {
                timestamp_us: k,
                ..VehicleStateRec::default()
            }));
            let _ = w.write_record(&Record::Setpoint(SetpointRec::default()));
            let _ = w.write_record(&Record::Setpoint(SetpointRec::default()));
        }
        let _ = w.flush();
        let _ = w.get_mut().get_ref().sync_data();
    });
    let _ = std::fs::remove_dir_all(&dir);
}
