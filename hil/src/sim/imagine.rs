//! The `inference` imagination source of a scenario: the simulated camera renders o_t from the
//! vehicle's true pose, the ONNX pipeline (the generated models of `models/test`, or any model
//! folder meeting the contract) imagines the polyline on the inference worker thread, and the
//! worker publishes it into the stack's reference mailbox — the same path as `fly` with
//! `[inference] enabled`, with the camera of [`crate::sensors`] behind the `FrameSource` trait.
//!
//! Requests go out once airborne and then every `reimagine_period_s` of simulated time. The
//! worker runs in wall time beside the lockstep simulation, so when a polyline arrives (in
//! simulated time) depends on the machine: flights with this source are not bit-reproducible.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use inference::frames::{Frame256, FrameSource};
use inference::pipeline::{ModelPaths, Pipeline, PipelineConfig};
use inference::polyline::Pose;
use inference::worker::{spawn_inference, InferenceHandle, Request, WorkerConfig};
use nalgebra::{Isometry3, Vector3};
use realtime::clock::Clock;
use realtime::reference::{MailboxSink, ReferenceMailbox, WorkerClock};

use super::SimError;
use crate::sensors::{Camera, SimCameraSource};
use crate::world::World;

/// Default re-imagination period, s.
pub const DEFAULT_REIMAGINE_PERIOD_S: f64 = 2.0;

/// The camera, the worker and when to ask next.
pub(crate) struct SimImagination {
    handle: InferenceHandle,
    camera: SimCameraSource<World>,
    frame: Box<Frame256>,
    instruction: String,
    period_s: f64,
    next_s: f64,
    heartbeat: Arc<AtomicU64>,
    pub(crate) submitted: u64,
}

impl SimImagination {
    /// Loads the pipeline (contract `contract`, default `test_small`), starts the worker
    /// publishing into `mailbox` and stamping with `clock`, and points a camera at `world`.
    ///
    /// # Errors
    /// [`SimError::Scenario`] naming the model folder or the contract.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn start(
        scenario: &str,
        model_dir: &Path,
        contract: Option<&str>,
        period_s: Option<f64>,
        instruction: &str,
        world: &World,
        mailbox: Arc<ReferenceMailbox>,
        heartbeat: Arc<AtomicU64>,
        clock: Arc<dyn Clock>,
    ) -> Result<SimImagination, SimError> {
        let bad = |m: String| SimError::Scenario(format!("scenario {scenario}: {m}"));
        let params =
            realtime::fly::imagine::contract_params(Some(contract.unwrap_or("test_small")))
                .map_err(|e| bad(e.to_string()))?;
        let mut cfg = PipelineConfig {
            params,
            ..PipelineConfig::test_small()
        };
        if contract.unwrap_or("test_small") == "test_small" {
            // the generated models' confidence is an arbitrary function of the pixels
            cfg.extract.min_confidence = 0.0;
        }
        let rt = inference::runtime::init_runtime(None).map_err(|e| bad(e.to_string()))?;
        // as given, from the current folder, or below the home (IMAGINEUAV_HOME, a checkout)
        let dir = realtime::paths::input(model_dir).map_err(|e| bad(e.to_string()))?;
        let pipe = Pipeline::load(&rt, &ModelPaths::in_dir(&dir), cfg)
            .map_err(|e| bad(format!("imagination models {}: {e}", dir.display())))?;
        let sink = MailboxSink::new(mailbox, clock.clone());
        let handle = spawn_inference(
            pipe,
            sink,
            WorkerConfig::default(),
            Arc::new(WorkerClock(clock)),
        )
        .map_err(|e| bad(format!("inference thread: {e}")))?;
        let period_s = period_s.unwrap_or(DEFAULT_REIMAGINE_PERIOD_S);
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(bad(format!(
                "reimagine_period_s = {period_s}; must be > 0 s"
            )));
        }
        Ok(SimImagination {
            handle,
            camera: SimCameraSource::new(Camera::default(), world.clone()),
            frame: Box::new(Frame256::black()),
            instruction: instruction.to_string(),
            period_s,
            next_s: 0.0,
            heartbeat,
            submitted: 0,
        })
    }

    /// One simulation step at `t_s`: forwards the worker's heartbeat to the stack and, once
    /// `airborne` and due, renders o_t from `body_world` (true pose) and submits it with the
    /// pose in the stack's local frame (`start` = its origin).
    pub(crate) fn step(
        &mut self,
        t_s: f64,
        now_ns: u64,
        airborne: bool,
        body_world: &Isometry3<f64>,
        start: &Vector3<f64>,
    ) {
        let beat = self.handle.stats().heartbeat_ns.load(Ordering::Acquire);
        self.heartbeat.store(beat, Ordering::Release);
        if !airborne || t_s < self.next_s {
            return;
        }
        self.next_s = t_s + self.period_s;
        self.camera.capture(*body_world, now_ns);
        match self.camera.next_frame(&mut self.frame) {
            Ok(Some(_)) => {}
            Ok(None) => return,
            Err(e) => {
                tracing::warn!("simulated camera: {e}");
                return;
            }
        }
        let p = body_world.translation.vector - start;
        let q = body_world.rotation;
        self.submitted += 1;
        self.handle.submit(Request {
            frame: self.frame.clone(),
            instruction: self.instruction.clone(),
            capture_pose: Pose {
                p_enu_m: [p.x, p.y, p.z],
                q_enu_flu_wxyz: [q.w, q.i, q.j, q.k],
            },
            stamp_ns: now_ns,
            seed: self.submitted,
        });
    }

    /// Polylines the worker published so far.
    pub(crate) fn published(&self) -> u64 {
        self.handle.stats().published.load(Ordering::Relaxed)
    }
}
