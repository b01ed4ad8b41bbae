//! The inference thread: newest-wins in and out, non-blocking submit and publish, the watchdog,
//! and that NaN outputs, invalid polylines and stalled runs never reach the sink.

mod common;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crossbeam::channel::{bounded, Receiver, Sender};
use inference::frames::Frame256;
use inference::pipeline::Pipeline;
use inference::polyline::{Polyline, Pose};
use inference::worker::{
    polyline_channel, spawn_inference, Clock, Delayed, Imaginer, InferenceEvent, PolylineSink,
    RejectReason, Request, WorkerConfig,
};
use inference::InferenceError;

/// A clock the test advances by hand.
#[derive(Default)]
struct ManualClock(AtomicU64);
impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.0.load(Ordering::SeqCst)
    }
}

/// Writes a straight line of `step_m` steps, but only after the test opens the gate once per run;
/// tells the test when a run has started.
struct Gated {
    gate: Receiver<()>,
    started: Sender<u64>,
    step_m: f64,
}
impl Imaginer for Gated {
    fn imagine(&mut self, req: &Request, out: &mut Polyline) -> Result<(), InferenceError> {
        let _ = self.started.send(req.stamp_ns);
        let _ = self.gate.recv();
        *out = Polyline::new(req.stamp_ns, req.capture_pose);
        for k in 0..5 {
            out.push([k as f64 * self.step_m, 0.0, 0.0], 1.0)?;
        }
        Ok(())
    }
}

fn req(stamp_ns: u64) -> Request {
    Request {
        frame: Box::default(),
        instruction: "go".into(),
        capture_pose: Pose::IDENTITY,
        stamp_ns,
        seed: 1,
    }
}

fn wait<T>(rx: &Receiver<T>) -> T {
    rx.recv_timeout(Duration::from_secs(10))
        .expect("worker answered within 10 s")
}

#[test]
fn submit_and_publish_never_block_and_newest_wins() {
    let (gate_tx, gate) = bounded(0);
    let (started_tx, started) = bounded(8);
    let (sink, polylines) = polyline_channel(4);
    let clock = Arc::new(ManualClock::default());
    let h = spawn_inference(
        Gated {
            gate,
            started: started_tx,
            step_m: 0.5,
        },
        sink.clone(),
        WorkerConfig::default(),
        clock.clone(),
    )
    .unwrap();
    assert!(!h.submit(req(1)));
    assert_eq!(wait(&started), 1);
    // the worker is stuck inside a run: submitting still returns at once, and replaces
    assert!(!h.submit(req(2)));
    assert!(h.submit(req(3)), "request 2 replaced by 3");
    assert!(h.health().busy_since_ns.is_some());
    assert!(!h.health().stalled);
    gate_tx.send(()).unwrap();
    assert_eq!(wait(&polylines).stamp_ns, 1);
    assert_eq!(wait(&started), 3, "newest request ran, 2 was dropped");
    gate_tx.send(()).unwrap();
    assert_eq!(wait(&polylines).stamp_ns, 3);
    assert!(matches!(
        wait(h.events()),
        InferenceEvent::Published { stamp_ns: 1, .. }
    ));
    assert!(matches!(
        wait(h.events()),
        InferenceEvent::Published { stamp_ns: 3, .. }
    ));
    let s = h.stats();
    assert_eq!(s.requests_dropped.load(Ordering::SeqCst), 1);
    assert_eq!(s.published.load(Ordering::SeqCst), 2);
    assert!(
        s.nice_applied.load(Ordering::SeqCst),
        "nice +10 applied to the worker thread"
    );
    drop(gate_tx);
    h.shutdown();
}

#[test]
fn channel_sink_drops_oldest_without_blocking() {
    let (sink, rx) = polyline_channel(2);
    for k in 0..5 {
        sink.publish(Polyline::new(k, Pose::IDENTITY));
    }
    assert_eq!(sink.dropped(), 3);
    let got: Vec<u64> = rx.try_iter().map(|p| p.stamp_ns).collect();
    assert_eq!(got, vec![3, 4]);
}

#[test]
fn a_stall_is_visible_to_the_consumer_and_its_result_not_published() {
    let (gate_tx, gate) = bounded(0);
    let (started_tx, started) = bounded(8);
    let (sink, polylines) = polyline_channel(4);
    let clock = Arc::new(ManualClock::default());
    clock.0.store(1_000, Ordering::SeqCst);
    let cfg = WorkerConfig {
        stall_timeout_ns: 1_000_000_000,
        ..WorkerConfig::default()
    };
    let h = spawn_inference(
        Gated {
            gate,
            started: started_tx,
            step_m: 0.5,
        },
        sink,
        cfg,
        clock.clone(),
    )
    .unwrap();
    h.submit(req(10));
    wait(&started);
    assert!(!h.health().stalled);
    clock.0.fetch_add(2_000_000_000, Ordering::SeqCst);
    let health = h.health();
    assert!(
        health.stalled && health.busy_since_ns.is_some(),
        "{health:?}"
    );
    gate_tx.send(()).unwrap();
    match wait(h.events()) {
        InferenceEvent::Rejected {
            reason, stamp_ns, ..
        } => assert_eq!((reason, stamp_ns), (RejectReason::Stalled, 10)),
        e => panic!("{e:?}"),
    }
    assert!(
        polylines.try_recv().is_err(),
        "stale polyline not published"
    );
    assert_eq!(h.stats().stalled.load(Ordering::SeqCst), 1);
    assert!(!h.health().stalled, "idle again, heartbeat fresh");
}

#[test]
fn an_invalid_polyline_is_not_published() {
    let (gate_tx, gate) = bounded(1);
    let (started_tx, _started) = bounded(8);
    let (sink, polylines) = polyline_channel(4);
    let h = spawn_inference(
        Gated {
            gate,
            started: started_tx,
            step_m: 5.0,
        },
        sink,
        WorkerConfig::default(),
        Arc::new(ManualClock::default()),
    )
    .unwrap();
    gate_tx.send(()).unwrap();
    h.submit(req(5));
    match wait(h.events()) {
        InferenceEvent::Rejected {
            reason, message, ..
        } => {
            assert_eq!(reason, RejectReason::Invalid);
            assert!(message.contains("step 1"), "{message}");
        }
        e => panic!("{e:?}"),
    }
    assert!(polylines.try_recv().is_err());
    assert_eq!(h.stats().rejected_invalid.load(Ordering::SeqCst), 1);
}

#[test]
fn a_nan_model_never_reaches_the_sink_and_a_good_one_does() {
    let mut paths = common::paths();
    paths.dit = common::model("dit_nan");
    let mut cfg = common::cfg();
    cfg.warmup = false;
    let nan = Pipeline::load(&common::rt(), &paths, cfg).unwrap_or_else(|e| panic!("{e}"));
    let (sink, polylines) = polyline_channel(4);
    let h = spawn_inference(
        nan,
        sink,
        WorkerConfig::default(),
        Arc::new(ManualClock::default()),
    )
    .unwrap();
    let mut r = req(42);
    let mut grey = Frame256::black();
    grey.rgb.fill(200); // bright enough for confident motions from the test extractor
    r.frame = Box::new(grey);
    h.submit(r.clone());
    match wait(h.events()) {
        InferenceEvent::Rejected {
            reason, message, ..
        } => {
            assert_eq!(reason, RejectReason::NonFinite);
            assert!(
                message.contains("model dit") && message.contains("velocity"),
                "{message}"
            );
        }
        e => panic!("{e:?}"),
    }
    assert!(polylines.try_recv().is_err());
    assert_eq!(h.stats().rejected_nonfinite.load(Ordering::SeqCst), 1);
    h.shutdown();

    let good = Pipeline::load(&common::rt(), &common::paths(), common::cfg())
        .unwrap_or_else(|e| panic!("{e}"));
    let (sink, polylines) = polyline_channel(4);
    let h = spawn_inference(
        good,
        sink,
        WorkerConfig::default(),
        Arc::new(ManualClock::default()),
    )
    .unwrap();
    h.submit(r);
    assert!(matches!(
        wait(h.events()),
        InferenceEvent::Published { stamp_ns: 42, .. }
    ));
    let p = wait(&polylines);
    assert_eq!((p.stamp_ns, p.points_enu_m.len()), (42, 9));
    assert!(p.points_enu_m.iter().flatten().all(|v| v.is_finite()));
}

#[test]
fn a_slow_imaginer_runs_behind_a_non_blocking_handle() {
    use inference::recorded::RecordedImagination;
    use inference::worker::MonotonicClock;
    let rec = RecordedImagination::from_json(
        r#"[{"stamp_ns": 0, "capture_pose": {"p_enu_m": [0, 0, 0], "q_enu_flu_wxyz": [1, 0, 0, 0]},
             "points_enu_m": [[0, 0, 0], [1, 0, 0]], "confidence": [1, 1]}]"#,
        std::path::Path::new("inline"),
        &Default::default(),
    )
    .unwrap()
    .reanchored(true);
    let slow = Delayed {
        inner: rec,
        delay: Duration::from_millis(300),
    };
    let (sink, polylines) = polyline_channel(1);
    let clock = Arc::new(MonotonicClock::default());
    let h = spawn_inference(slow, sink, WorkerConfig::default(), clock).unwrap();
    h.submit(req(0));
    let t0 = std::time::Instant::now();
    while h.health().busy_since_ns.is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "worker never started"
        );
        std::thread::yield_now();
    }
    for k in 1..50 {
        h.submit(req(k)); // a burst while the first run sleeps: all return, older ones replaced
    }
    let first = wait(&polylines);
    let second = wait(&polylines);
    assert_eq!(first.stamp_ns, 0, "the first request started at once");
    assert_eq!(second.stamp_ns, 49, "then only the newest of the burst ran");
    assert_eq!(h.stats().requests_dropped.load(Ordering::SeqCst), 48);
}
