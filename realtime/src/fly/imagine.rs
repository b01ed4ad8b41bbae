//! Operator instructions -> imagined references: the `imagination` thread of [`super::run`].
//!
//! The control socket's `instruct` reaches the planner loop, which hands it on without waiting
//! (a bounded channel, `try_send`). This thread keeps the instruction in force and, at once and
//! then every `inference.reimagine_period_s`, takes the newest camera frame o_t and the vehicle
//! pose at that moment and submits (frame, instruction, pose) to the inference worker
//! ([`inference::worker::InferenceHandle::submit`]: never blocks, newest wins). The worker
//! publishes each validated polyline into the reference mailbox the loop reads. A frame source
//! with no new frame (files exhausted, camera late) gives the newest frame again; with no frame
//! at all nothing is submitted and one warning says so.
//!
//! Nothing here runs on the planner loop: the loop only forwards the instruction and reads the
//! mailbox.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use crossbeam::channel::{Receiver, TryRecvError};
use inference::frames::{Frame256, FrameSource, PnmSequence};
use inference::pipeline::{ModelPaths, Pipeline, PipelineConfig};
use inference::polyline::Pose;
use inference::worker::{spawn_inference, InferenceHandle, Request, WorkerConfig};

use super::Shared;
use crate::clock::Clock;
use crate::config::Config;
use crate::reference::{MailboxSink, ReferenceMailbox, WorkerClock};

/// Default of `inference.reimagine_period_s`, s.
pub const DEFAULT_REIMAGINE_PERIOD_S: f64 = 2.0;

/// The imagination could not be set up from `[inference]`.
#[derive(Debug, thiserror::Error)]
#[error("{key}: {message}")]
pub struct ImaginationError {
    /// The config key at fault.
    pub key: &'static str,
    /// What is wrong.
    pub message: String,
}

/// Everything the `imagination` thread needs: the running worker (publishing into `mailbox`),
/// a frame source and the re-imagination period.
pub struct Imagination {
    /// The inference worker; shut down at the end of the flight.
    pub handle: InferenceHandle,
    /// The mailbox the worker's [`MailboxSink`] publishes into.
    pub mailbox: Arc<ReferenceMailbox>,
    /// Camera frames o_t.
    pub frames: Box<dyn FrameSource + Send>,
    /// While an instruction is in force, submit again this often, ns.
    pub period_ns: u64,
}

impl std::fmt::Debug for Imagination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Imagination")
            .field("period_ns", &self.period_ns)
            .finish_non_exhaustive()
    }
}

fn err(key: &'static str, message: impl Into<String>) -> ImaginationError {
    ImaginationError {
        key,
        message: message.into(),
    }
}

/// The contract sizes named by `inference.contract`.
///
/// # Errors
/// An unknown name, with the allowed ones.
pub fn contract_params(
    name: Option<&str>,
) -> Result<inference::contract::ContractParams, ImaginationError> {
    use inference::contract::ContractParams;
    match name.unwrap_or("imagineuav") {
        "imagineuav" => Ok(ContractParams::imagineuav()),
        "bench" => Ok(ContractParams::bench()),
        "test_small" => Ok(ContractParams::test_small()),
        other => Err(err(
            "inference.contract",
            format!("\"{other}\"; allowed imagineuav, bench, test_small"),
        )),
    }
}

impl Imagination {
    /// Loads the five models of `inference.model_dir` (checked against `inference.contract`),
    /// warms them up, starts the worker (nice +10) publishing into a new mailbox stamped by
    /// `clock`, and opens `inference.frame_dir` as the frame source.
    ///
    /// # Errors
    /// One error naming the key: no model folder or frame folder, an unknown contract, a
    /// provider or thread setting refused, ONNX Runtime not found, a model missing or breaking
    /// the contract.
    pub fn from_config(
        cfg: &Config,
        clock: Arc<dyn Clock>,
    ) -> Result<Imagination, ImaginationError> {
        let inf = &cfg.inference;
        let model_dir = inf
            .model_dir
            .clone()
            .ok_or_else(|| err("inference.model_dir", "not set (inference.enabled = true)"))?;
        let frame_dir: PathBuf = inf.frame_dir.clone().ok_or_else(|| {
            err(
                "inference.frame_dir",
                "not set: the imagination needs camera frames (PPM/PGM files until a camera \
                 driver lands)",
            )
        })?;
        let period_s = inf.reimagine_period_s.unwrap_or(DEFAULT_REIMAGINE_PERIOD_S);
        let session = inference::session::SessionConfig::from_names(
            &inf.providers,
            inf.strict_providers,
            inf.intra_threads as usize,
            inf.trt_cache_dir.clone(),
            inf.fp16,
        )
        .map_err(|e| err("inference.providers", e.to_string()))?;
        let params = contract_params(inf.contract.as_deref())?;
        let pcfg = PipelineConfig {
            session,
            params,
            sampler: inference::sampler::SamplerConfig {
                steps: inf.denoise_steps as usize,
                ..inference::sampler::SamplerConfig::default()
            },
            ..PipelineConfig::test_small()
        };
        let rt = inference::runtime::init_runtime(inf.ort_dylib_path.as_deref())
            .map_err(|e| err("inference.ort_dylib_path", e.to_string()))?;
        let pipe = Pipeline::load(&rt, &ModelPaths::in_dir(&model_dir), pcfg).map_err(|e| {
            err(
                "inference.model_dir",
                format!("{}: {e}", model_dir.display()),
            )
        })?;
        let frames = PnmSequence::from_dir(&frame_dir, clock.now_ns(), 0)
            .map_err(|e| err("inference.frame_dir", e.to_string()))?;
        let mailbox = Arc::new(ReferenceMailbox::new());
        let sink = MailboxSink::new(mailbox.clone(), clock.clone());
        let wcfg = WorkerConfig {
            stall_timeout_ns: (inf.stall_timeout_s * 1e9) as u64,
            ..WorkerConfig::default()
        };
        let handle = spawn_inference(pipe, sink, wcfg, Arc::new(WorkerClock(clock)))
            .map_err(|e| err("inference", format!("worker thread: {e}")))?;
        Ok(Imagination {
            handle,
            mailbox,
            frames: Box::new(frames),
            period_ns: (period_s * 1e9) as u64,
        })
    }
}

/// The pose for a request from the vehicle snapshot (attitude from its yaw alone).
fn pose_of(s: &crate::executive::VehicleSnapshot) -> Pose {
    let (sy, cy) = (0.5 * s.yaw_enu_rad).sin_cos();
    Pose {
        p_enu_m: [s.p_enu_m.x, s.p_enu_m.y, s.p_enu_m.z],
        q_enu_flu_wxyz: [cy, 0.0, 0.0, sy],
    }
}

/// The `imagination` thread; returns how many requests it submitted.
pub(super) fn run_requester(
    sh: &Shared,
    instructions: &Receiver<(u64, String)>,
    frames: &mut dyn FrameSource,
    handle: &InferenceHandle,
    period_ns: u64,
) -> u64 {
    let mut frame = Box::new(Frame256::black());
    let mut have_frame = false;
    let mut active: Option<(u64, String)> = None;
    let mut next_submit_ns = 0u64;
    let mut submitted = 0u64;
    let mut warned = false;
    while !sh.stop.load(Ordering::Acquire) {
        // polled, never waited on: a receiver parked in the channel would make the planner
        // loop's `try_send` take the channel's waker lock, held by this lower-priority thread
        match instructions.try_recv() {
            Ok(i) => {
                tracing::info!(id = i.0, "instruction: {}", i.1);
                active = Some(i);
                next_submit_ns = 0;
            }
            Err(TryRecvError::Empty) => std::thread::sleep(Duration::from_millis(20)),
            Err(TryRecvError::Disconnected) => break,
        }
        let Some((id, text)) = &active else { continue };
        let now = sh.clock.now_ns();
        if now < next_submit_ns {
            continue;
        }
        match frames.next_frame(&mut frame) {
            Ok(Some(_)) => have_frame = true,
            Ok(None) => {}
            Err(e) => tracing::warn!("camera frame refused: {e}"),
        }
        let pose = sh.link_view.read().and_then(|v| v.value.snapshot);
        let (true, Some(snap)) = (have_frame, pose) else {
            if !warned {
                tracing::warn!(
                    "instruction {id}: no camera frame or no vehicle pose yet; nothing imagined"
                );
                warned = true;
            }
            next_submit_ns = now + 100_000_000;
            continue;
        };
        submitted += 1;
        handle.submit(Request {
            frame: frame.clone(),
            instruction: text.clone(),
            capture_pose: pose_of(&snap),
            stamp_ns: now,
            seed: submitted,
        });
        sh.instruction_id.store(*id, Ordering::Release);
        next_submit_ns = now + period_ns.max(1);
    }
    submitted
}
