//! Model outputs: the action extractor's post-processing of raw `rel_pose` / `confidence`
//! tensors (arbitrary f32 incl. NaN/Inf) exactly as `ActionExtractor::extract` chains it:
//! windows -> `MotionMerger::add` -> `finish` -> `smooth_low_confidence` -> `compose` from an
//! arbitrary anchor -> `validate`. Whatever the numbers, nothing panics, and a polyline that
//! passes validation is finite.
#![no_main]

use imagineuav_fuzz::Input;
use inference::extract::{compose, smooth_low_confidence, window_starts, MotionMerger};
use inference::polyline::{validate, Polyline, PolylineLimits, Pose, MAX_POINTS};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut input = Input::new(data);
    let frames = usize::from(input.u8()) % (MAX_POINTS + 4);
    let window = usize::from(input.u8() % 20);
    let stride = usize::from(input.u8() % 20);
    let min_confidence = input.f32_mixed();
    let anchor = Pose {
        p_enu_m: [input.f64_mixed(), input.f64_mixed(), input.f64_mixed()],
        q_enu_flu_wxyz: [
            input.f64_mixed(),
            input.f64_mixed(),
            input.f64_mixed(),
            input.f64_mixed(),
        ],
    };
    let motions_n = frames.saturating_sub(1);
    let mut merger = MotionMerger::new(motions_n);
    merger.reset(motions_n);
    let w1 = window.saturating_sub(1);
    let mut rel = vec![0f32; w1 * 6];
    let mut conf = vec![0f32; w1];
    for start in window_starts(frames, window, stride) {
        assert!(start + window <= frames, "window past the clip");
        for v in rel.iter_mut() {
            *v = input.f32_mixed();
        }
        for c in conf.iter_mut() {
            *c = input.f32_mixed();
        }
        merger.add(start, &rel, &conf);
    }
    if merger.finish().is_err() {
        return;
    }
    let MotionMerger {
        motions,
        confidence,
        ..
    } = &mut merger;
    if smooth_low_confidence(motions, confidence, min_confidence).is_none() {
        return;
    }
    let mut out = Polyline::new(0, anchor);
    let mut poses = Vec::with_capacity(motions.len() + 1);
    if compose(&anchor, motions, confidence, &mut out, &mut poses).is_err() {
        assert!(
            motions.len() + 1 > MAX_POINTS,
            "compose refused a clip that fits"
        );
        return;
    }
    assert_eq!(out.points_enu_m.len(), motions.len() + 1);
    assert!(out.confidence.iter().all(|c| !(*c < 0.0 || *c > 1.0)));
    if validate(&out, &PolylineLimits::default()).is_ok() {
        assert!(out.points_enu_m.iter().flatten().all(|v| v.is_finite()));
    }
});
