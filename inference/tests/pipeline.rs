//! The pipeline on the small test models, checked against values computed here independently:
//! - the analytic action extractor reproduces a known trajectory (windows, merging, smoothing,
//!   composition, anchoring) within 1e-4 m / 1e-4 rad;
//! - the sampler lands on the clean latent the test denoiser encodes in closed form;
//! - end to end: text -> latent -> frames -> poses -> polyline, each stage recomputed here.

#![allow(clippy::needless_range_loop)] // index arithmetic mirrors the tensor layouts

mod common;

use inference::extract::ExtractConfig;
use inference::frames::Frame256;
use inference::pipeline::{ActionExtractor, ModelPaths, Pipeline};
use inference::polyline::{Polyline, Pose};
use inference::session::SessionConfig;
use inference::tokenizer::{HashTokenizer, Tokenizer};
use inference::InferenceError;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

const S: usize = 16;
const PLANE: usize = S * S;

/// A clip of `f` frames (frame-major [F, 3, S, S]) whose frame k + 1 encodes motion k the way the
/// analytic extractor reads it: 2 * (dp, dr) in channel 0, row 0, columns 0..6, and
/// 2 * confidence - 1 in channel 1, pixel (0, 0).
fn encode_clip(motions: &[[f64; 6]], conf: &[f64]) -> Vec<f32> {
    let f = motions.len() + 1;
    let mut clip = vec![0.0f32; 3 * f * PLANE];
    for (k, (m, &c)) in motions.iter().zip(conf).enumerate() {
        for j in 0..6 {
            clip[(k + 1) * 3 * PLANE + j] = (2.0 * m[j]) as f32;
        }
        clip[((k + 1) * 3 + 1) * PLANE] = (2.0 * c - 1.0) as f32;
    }
    clip
}

fn iso(p: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// T_k of a climbing, weaving turn, relative to the capture frame (T_0 = identity).
fn trajectory(k: usize) -> Isometry3<f64> {
    let t = k as f64;
    iso(
        [
            3.0 * (0.1 * t).sin(),
            3.0 * (1.0 - (0.1 * t).cos()),
            0.04 * t,
        ],
        [0.03 * (0.2 * t).sin(), 0.02 * (0.3 * t).sin(), 0.1 * t],
    )
}

fn anchor() -> Pose {
    Pose::from_isometry(&iso([12.0, -4.0, 3.5], [0.02, -0.01, 2.2]))
}

fn extractor(max_frames: usize, stride: usize, min_confidence: f32) -> ActionExtractor {
    ActionExtractor::load(
        &common::rt(),
        &common::model("action_extractor"),
        &SessionConfig::cpu(1),
        common::cfg().params,
        ExtractConfig {
            stride,
            min_confidence,
        },
        max_frames,
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

fn check_against(
    ext: &ActionExtractor,
    out: &Polyline,
    truth: impl Fn(usize) -> Isometry3<f64>,
    n: usize,
) {
    let a = anchor().to_isometry();
    assert_eq!(out.points_enu_m.len(), n);
    assert_eq!(ext.poses().len(), n);
    let (mut worst_m, mut worst_rad) = (0.0f64, 0.0f64);
    for k in 0..n {
        let want = a * truth(k);
        let p = out.points_enu_m[k];
        let dp = (Vector3::new(p[0], p[1], p[2]) - want.translation.vector).norm();
        let got = ext.poses()[k].to_isometry();
        let dr = got.rotation.angle_to(&want.rotation);
        worst_m = worst_m.max(dp);
        worst_rad = worst_rad.max(dr);
    }
    assert!(
        worst_m < 1e-4 && worst_rad < 1e-4,
        "worst {worst_m} m, {worst_rad} rad"
    );
}

#[test]
fn analytic_extractor_reproduces_a_known_trajectory() {
    let f = 41;
    let motions: Vec<[f64; 6]> = (0..f - 1)
        .map(|k| {
            let d = trajectory(k).inverse() * trajectory(k + 1);
            let r = d.rotation.scaled_axis();
            let t = d.translation.vector;
            [t.x, t.y, t.z, r.x, r.y, r.z]
        })
        .collect();
    let conf: Vec<f64> = (0..f - 1)
        .map(|k| 0.5 + 0.5 * ((k % 3) as f64 / 2.0))
        .collect();
    let clip = encode_clip(&motions, &conf);
    // stride 3 over windows of 5: overlapping windows, last one aligned to the end
    let mut ext = extractor(f, 3, 0.3);
    let mut out = Polyline::new(0, Pose::IDENTITY);
    let replaced = ext.extract(&clip, &anchor(), 77, &mut out).unwrap();
    assert_eq!(replaced, 0);
    assert_eq!(out.stamp_ns, 77);
    assert_eq!(out.capture_pose, anchor());
    check_against(&ext, &out, trajectory, f);
    for k in 1..f {
        assert!((f64::from(out.confidence[k]) - conf[k - 1]).abs() < 1e-6);
    }
}

#[test]
fn low_confidence_steps_are_smoothed_to_the_known_trajectory() {
    // constant twist (a helix): interpolating the neighbours of a bad segment is exact
    let twist = [0.3, 0.05, 0.02, 0.01, -0.02, 0.08];
    let d = Isometry3::new(
        Vector3::new(twist[0], twist[1], twist[2]),
        Vector3::new(twist[3], twist[4], twist[5]),
    );
    let f = 25;
    let mut motions = vec![twist; f - 1];
    let mut conf = vec![0.9; f - 1];
    for k in [6, 7, 8, 15] {
        motions[k] = [0.9, -0.7, 0.5, 0.4, 0.3, -0.6]; // garbage the smoothing must remove
        conf[k] = 0.1;
    }
    let clip = encode_clip(&motions, &conf);
    let mut ext = extractor(f, 2, 0.3);
    let mut out = Polyline::new(0, Pose::IDENTITY);
    assert_eq!(ext.extract(&clip, &anchor(), 1, &mut out).unwrap(), 4);
    check_against(
        &ext,
        &out,
        |k| (0..k).fold(Isometry3::identity(), |t, _| t * d),
        f,
    );
    assert!(
        (out.confidence[8] - 0.1).abs() < 1e-6,
        "confidence kept as measured"
    );
    // no confident step at all: refused
    let clip = encode_clip(&motions, &vec![0.0; f - 1]);
    let e = ext.extract(&clip, &anchor(), 1, &mut out).unwrap_err();
    assert!(e.to_string().contains("no motion has confidence"), "{e}");
    // a clip shorter than a window: refused with its sizes
    let e = ext
        .extract(&clip[..3 * 4 * PLANE], &anchor(), 1, &mut out)
        .unwrap_err();
    assert!(matches!(e, InferenceError::Extraction(_)), "{e}");
}

fn test_frame() -> Frame256 {
    let mut fr = Frame256::black();
    for r in 0..256 {
        for c in 0..256 {
            let i = (r * 256 + c) * 3;
            fr.rgb[i] = (r as u8).wrapping_mul(3);
            fr.rgb[i + 1] = c as u8;
            fr.rgb[i + 2] = ((r + c) / 2) as u8;
        }
    }
    fr
}

/// Independent: x0 = cond + mean(text_emb); cond = 16x16 box means of the frame, channel 3 =
/// mean of channels 0..2; text_emb = E[token], E[v, d] = sin(0.37 v + 0.11 d) / 2.
fn expected_latent(frame: &Frame256, instruction: &str) -> Vec<f64> {
    let mut ids = [0i64; 16];
    HashTokenizer { vocab_size: 64 }.encode(instruction, &mut ids);
    let mut tm = 0.0;
    for &v in &ids {
        for d in 0..8 {
            tm += (0.37 * v as f64 + 0.11 * d as f64).sin() / 2.0;
        }
    }
    tm /= 16.0 * 8.0;
    let mut cond = [[[0.0f64; 4]; 4]; 4];
    for c in 0..3 {
        for (h, row) in cond[c].iter_mut().enumerate() {
            for (w, v) in row.iter_mut().enumerate() {
                let mut acc = 0.0;
                for r in 0..64 {
                    for q in 0..64 {
                        acc +=
                            f64::from(frame.pixel(h * 64 + r, w * 64 + q)[c]) / 255.0 * 2.0 - 1.0;
                    }
                }
                *v = acc / 4096.0;
            }
        }
    }
    for h in 0..4 {
        for w in 0..4 {
            cond[3][h][w] = (cond[0][h][w] + cond[1][h][w] + cond[2][h][w]) / 3.0;
        }
    }
    let mut x0 = Vec::with_capacity(4 * 3 * 16);
    for ch in &cond {
        for _t in 0..3 {
            for row in ch {
                x0.extend(row.iter().map(|v| v + tm));
            }
        }
    }
    x0
}

#[test]
fn sampler_lands_on_the_closed_form_latent_whatever_the_seed() {
    let mut pipe = Pipeline::load(&common::rt(), &common::paths(), common::cfg())
        .unwrap_or_else(|e| panic!("{e}"));
    let frame = test_frame();
    let want = expected_latent(&frame, "fly over the bridge");
    for seed in [1u64, 99] {
        pipe.imagine_latent(&frame, "fly over the bridge", seed)
            .unwrap();
        let got = pipe.latent();
        assert_eq!(got.len(), want.len());
        let worst = got
            .iter()
            .zip(&want)
            .map(|(g, w)| (f64::from(*g) - w).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-4, "seed {seed}: worst {worst}");
    }
    // the instruction matters (different tokens, different text mean)
    pipe.imagine_latent(&frame, "land next to the tree", 1)
        .unwrap();
    let other = expected_latent(&frame, "land next to the tree");
    assert!(pipe
        .latent()
        .iter()
        .zip(&other)
        .all(|(g, w)| (f64::from(*g) - w).abs() < 1e-4));
}

#[test]
fn end_to_end_text_latent_frames_poses_polyline() {
    let mut cfg = common::cfg();
    cfg.extract.min_confidence = 0.0; // no smoothing: the polyline is recomputed exactly below
    let mut pipe =
        Pipeline::load(&common::rt(), &common::paths(), cfg).unwrap_or_else(|e| panic!("{e}"));
    let frame = test_frame();
    let instruction = "follow the road to the white house";
    let mut out = Polyline::new(0, Pose::IDENTITY);
    pipe.imagine(&frame, instruction, &anchor(), 123_456, 7, &mut out)
        .unwrap_or_else(|e| panic!("{e}"));

    // latent -> frames: channels 0..2, nearest resize (T 3 -> F 9, 4 -> 16), tanh
    let x0 = expected_latent(&frame, instruction);
    let frames = pipe.frames();
    assert_eq!(frames.len(), 3 * 9 * PLANE);
    for c in 0..3 {
        for fi in 0..9 {
            let t = fi * 3 / 9;
            for r in 0..S {
                for q in 0..S {
                    let want = x0[((c * 3 + t) * 4 + r / 4) * 4 + q / 4].tanh();
                    let got = f64::from(frames[(fi * 3 + c) * PLANE + r * S + q]);
                    assert!(
                        (got - want).abs() < 1e-4,
                        "frame {fi} c{c} ({r},{q}): {got} vs {want}"
                    );
                }
            }
        }
    }
    // frames -> motions -> polyline, composed here with nalgebra from the decoded pixels
    let mut t = anchor().to_isometry();
    assert_eq!(out.points_enu_m.len(), 9);
    assert_eq!(out.stamp_ns, 123_456);
    for k in 0..9 {
        if k > 0 {
            let m: Vec<f64> = (0..6)
                .map(|j| 0.5 * f64::from(frames[k * 3 * PLANE + j]))
                .collect();
            t *= Isometry3::new(
                Vector3::new(m[0], m[1], m[2]),
                Vector3::new(m[3], m[4], m[5]),
            );
            let c = 0.5 * (f64::from(frames[(k * 3 + 1) * PLANE]) + 1.0);
            assert!((f64::from(out.confidence[k]) - c).abs() < 1e-6);
        }
        let p = out.points_enu_m[k];
        let d = (Vector3::new(p[0], p[1], p[2]) - t.translation.vector).norm();
        assert!(d < 1e-4, "point {k}: off by {d} m");
    }
    let times = pipe.last_times();
    assert!(
        times.denoise_us > 0.0 && times.extract_us > 0.0 && times.total_us() >= times.denoise_us
    );
}

/// Loads the pipeline (no warm-up) with one model swapped by `swap`, runs it once and returns
/// the error it must end with, and the pipeline.
fn first_run_error(swap: impl FnOnce(&mut ModelPaths)) -> (InferenceError, Pipeline) {
    let mut paths = common::paths();
    swap(&mut paths);
    let mut cfg = common::cfg();
    cfg.warmup = false;
    let mut pipe = Pipeline::load(&common::rt(), &paths, cfg).unwrap_or_else(|e| panic!("{e}"));
    let mut out = Polyline::new(0, Pose::IDENTITY);
    let e = pipe
        .imagine(&test_frame(), "go", &anchor(), 1, 1, &mut out)
        .unwrap_err();
    (e, pipe)
}

#[test]
fn nan_denoiser_is_reported_with_model_and_tensor() {
    let (e, _) = first_run_error(|p| p.dit = common::model("dit_nan"));
    assert!(
        matches!(
            e,
            InferenceError::NonFinite {
                model: "dit",
                tensor: "velocity",
                index: 0
            }
        ),
        "{e}"
    );
    // with warm-up on, the NaN model is refused at load
    let mut paths = common::paths();
    paths.dit = common::model("dit_nan");
    let e = Pipeline::load(&common::rt(), &paths, common::cfg()).unwrap_err();
    assert!(matches!(e, InferenceError::NonFinite { .. }), "{e}");
}

#[test]
fn nan_decoder_is_reported_as_the_decoders() {
    // The clip is not scanned on the success path; the extractor's non-finite output is traced
    // back to the clip it read.
    let (e, pipe) = first_run_error(|p| p.vae_decoder = common::model("vae_decoder_nan"));
    assert!(
        matches!(
            e,
            InferenceError::NonFinite {
                model: "vae_decoder",
                tensor: "frames",
                index: 0
            }
        ),
        "{e}"
    );
    assert!(pipe.frames().iter().all(|v| v.is_nan()));
}

#[cfg(feature = "bench")]
#[test]
fn bench_models_satisfy_the_contract_and_the_bench_reports_every_stage() {
    use inference::bench::bench_inference;
    use inference::pipeline::{ModelPaths, PipelineConfig};
    let paths = ModelPaths::in_dir(&common::models().join("bench"));
    let r = bench_inference(&common::rt(), &paths, PipelineConfig::bench(), 2)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.pipeline_us.len(), 2);
    assert_eq!(r.bare_us.len(), 2);
    assert_eq!(r.stages.len(), 6);
    assert!(r
        .stages
        .iter()
        .all(|s| s.samples_us.len() == 2 && s.samples_us.iter().all(|&v| v > 0.0)));
    assert!(r.overhead_pct().is_finite());
}
