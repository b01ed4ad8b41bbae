//! Polyline ingestion, both ways a polyline reaches the planner loop:
//! - `inference::polyline::validate` (the check every imagined polyline passes before it is
//!   published) on a polyline of arbitrary f64 points / f32 confidences (NaN, ±Inf included)
//!   and arbitrary limits, then the worker sink `realtime::reference::MailboxSink` (what the
//!   inference thread calls) into a `ReferenceMailbox`;
//! - `realtime::reference::Reference::new` (what `Stack::set_reference` calls) and the mailbox
//!   round trip, with the invariant that a taken reference is finite and non-empty.
#![no_main]

use imagineuav_fuzz::Input;
use inference::polyline::{validate, Polyline, PolylineLimits, Pose, MAX_POINTS};
use inference::worker::PolylineSink;
use libfuzzer_sys::fuzz_target;
use planner::Vec3;
use realtime::clock::SimClock;
use realtime::reference::{MailboxSink, Reference, ReferenceMailbox, MAX_REFERENCE_POINTS};
use std::sync::Arc;

fuzz_target!(|data: &[u8]| {
    let mut input = Input::new(data);
    let n = usize::from(input.u8()) % (MAX_POINTS + 8);
    let limits = PolylineLimits {
        min_points: usize::from(input.u8() % 8),
        max_step_m: input.f64_mixed(),
        max_length_m: input.f64_mixed(),
        max_radius_m: input.f64_mixed(),
    };
    let pose = Pose {
        p_enu_m: [input.f64_mixed(), input.f64_mixed(), input.f64_mixed()],
        q_enu_flu_wxyz: if input.u8() & 1 == 0 {
            Pose::IDENTITY.q_enu_flu_wxyz
        } else {
            [
                input.f64_mixed(),
                input.f64_mixed(),
                input.f64_mixed(),
                input.f64_mixed(),
            ]
        },
    };
    let mut poly = Polyline::new(input.u64(), pose);
    let mut points = Vec::with_capacity(n);
    for _ in 0..n {
        let p = [input.f64_mixed(), input.f64_mixed(), input.f64_mixed()];
        let c = input.f32_mixed();
        points.push(Vec3::new(p[0], p[1], p[2]));
        let _ = poly.push(p, c);
        if input.remaining() == 0 {
            break;
        }
    }
    let _ = poly.length_m();
    let valid = validate(&poly, &limits).is_ok();
    if valid {
        let finite = poly.points_enu_m.iter().flatten().all(|v| v.is_finite());
        assert!(finite, "validate accepted a non-finite point");
    }

    let mailbox = Arc::new(ReferenceMailbox::new());
    let sink = MailboxSink::new(mailbox.clone(), Arc::new(SimClock::new(1)));
    sink.publish(poly);
    let mut seen = 0;
    let mut out = Reference::placeholder();
    if mailbox.take_newer(&mut seen, &mut out) {
        check_reference(&out);
    }

    match Reference::new(&points, 7, 1) {
        Ok(r) => {
            mailbox.publish(r, 9);
            assert!(
                mailbox.take_newer(&mut seen, &mut out),
                "a published reference is new"
            );
            check_reference(&out);
            let _ = (out.length_m(), out.end_enu_m());
        }
        Err(_) => {
            let ok = !points.is_empty()
                && points.len() <= MAX_REFERENCE_POINTS
                && points.iter().all(|p| p.iter().all(|v| v.is_finite()));
            assert!(!ok, "a good polyline was refused");
        }
    }
});

fn check_reference(r: &Reference) {
    assert!(!r.points().is_empty() && r.points().len() <= MAX_REFERENCE_POINTS);
    assert!(r.points().iter().all(|p| p.iter().all(|v| v.is_finite())));
}
