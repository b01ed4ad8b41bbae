//! `imagineuav sim`: one scenario flown by the real stack ([`realtime::stack::Stack`], the same
//! components as `fly`) against the simulated PX4 ([`crate::px4sim`]) over loopback MAVLink (UDP,
//! PX4 SITL style), on a simulated clock, faster than real time.
//!
//! ## One step (lockstep, one thread)
//! simulated PX4 physics + telemetry out -> clock advances one tick -> LiDAR scan into the
//! stack's map (10 Hz) -> `Stack::step` (link poll, OFFBOARD protocol, planner tick, setpoint
//! out) -> simulated PX4 reads the setpoint. Ground truth (position, velocity, clearance, ground
//! contact, the stack's phase) is recorded every tick for the metrics.
//!
//! ## Collisions
//! Entries into an obstacle inflated by [`VEHICLE_RADIUS_M`] while airborne, plus ground
//! contacts: the simulated vehicle on the ground (PX4 SIH's flat ground at the start altitude)
//! while the stack flies the mission (`Follow`, `HoverAtEnd`), see
//! [`metrics::ground_is_collision`]. Take-off from the ground and the landing are not counted.
//!
//! Loopback UDP delivers a datagram before `send` returns on Linux, so in practice each side sees
//! the other's messages in the same step; a late datagram is simply read one step later.

use crate::metrics;
use crate::px4sim::{SimPx4Config, SimPx4Core, SimPx4Link};
use crate::scenario::{imagined_polyline, ImaginationSpec, Scenario};
use crate::sensors::Lidar;
use crate::world::World;
use firmware_io::frames::ned_to_enu;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use realtime::clock::{Clock, SimClock};
use realtime::config::Config;
use realtime::mission::{MissionParams, Phase};
use realtime::stack::{Stack, StackOptions};
use realtime::ulog::logger::{FlightLogger, LogSink, LoggerConfig};
use realtime::ulog::Record;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

mod imagine;
mod pty;
mod result;
use pty::PtyPair;
pub use pty::SimTransport;
pub use result::{distance_to_polyline, FlightTrace, ScenarioResult};

/// Radius of the simulated vehicle for collision checks, m (a 250-class quadrotor).
pub const VEHICLE_RADIUS_M: f64 = 0.25;
/// LiDAR scan period, s.
pub const LIDAR_PERIOD_S: f64 = 0.1;

/// How to fly.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// The deployment file (default `configs/sim.toml`).
    pub config_path: PathBuf,
    /// Fly the reference waypoints directly (the paper's ablation).
    pub no_planner: bool,
    /// Seed of the simulated PX4's noise and the LiDAR noise.
    pub seed: u64,
    /// Extra flight time allowed beyond `success.max_time_s` for take-off and landing, s.
    pub extra_time_s: f64,
    /// Write the stack's ULog flight log to this file (`None`: no log).
    pub flight_log: Option<PathBuf>,
    /// Watch the inference heartbeat ([`Stack::inference_heartbeat`]) as `fly` does; `false`
    /// (recorded references) treats the reference source as always alive.
    pub watch_inference: bool,
    /// The wire between the stack and the simulated PX4.
    pub transport: SimTransport,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            config_path: realtime::config::configs_dir().join("sim.toml"),
            no_planner: false,
            seed: 1,
            extra_time_s: 40.0,
            flight_log: None,
            transport: SimTransport::Udp,
            watch_inference: false,
        }
    }
}

/// Why a simulation could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The deployment file.
    #[error("{0}")]
    Config(#[from] realtime::config::ConfigError),
    /// The scenario.
    #[error("{0}")]
    Scenario(String),
    /// The stack could not start.
    #[error("stack: {0}")]
    Stack(#[from] realtime::stack::StackError),
    /// The simulated PX4's link.
    #[error("simulated PX4 link: {0}")]
    Px4(String),
    /// The flight log could not be created.
    #[error("flight log: {0}")]
    Log(#[from] realtime::ulog::logger::LogError),
}

/// What flows this step; a [`SimHooks`] implementation changes it to inject faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepControl {
    /// Telemetry from the simulated PX4 reaches the stack (false: dropped, a blackholed link).
    pub px4_to_stack: bool,
    /// Messages from the stack reach the simulated PX4 (false: dropped).
    pub stack_to_px4: bool,
    /// The LiDAR delivers its scan this step (when one is due).
    pub lidar: bool,
    /// The stack runs this step (false: a hung planner loop that sends nothing).
    pub run_stack: bool,
    /// Position telemetry (LOCAL_POSITION_NED, ODOMETRY) reaches the stack (false: only these
    /// are dropped, an odometry dropout; heartbeats and attitude still flow).
    pub position_telemetry: bool,
}

impl Default for StepControl {
    fn default() -> Self {
        StepControl {
            px4_to_stack: true,
            stack_to_px4: true,
            lidar: true,
            run_stack: true,
            position_telemetry: true,
        }
    }
}

/// Fault injection and observation points of a simulated flight.
pub trait SimHooks {
    /// Called at the start of every step, before anything moves; may change the flow and poke
    /// the simulated PX4 or the stack (a pilot takeover, a bad reference, ...).
    fn before_step(
        &mut self,
        _t_s: f64,
        _ctl: &mut StepControl,
        _px4: &mut SimPx4Link,
        _stack: &mut Stack,
    ) {
    }
    /// Called at the end of every step with the stack's status.
    fn after_step(&mut self, _t_s: f64, _status: &realtime::stack::StackStatus) {}
}

/// No faults.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoHooks;
impl SimHooks for NoHooks {}

/// A flight in progress: the stack, the simulated PX4, the world and the recorded trace.
pub struct SimRun {
    scn: Scenario,
    opts: SimOptions,
    clock: SimClock,
    stack: Stack,
    px4: SimPx4Link,
    world: World,
    lidar: Lidar,
    cloud: Vec<Vector3<f64>>,
    cloud_local: Vec<Vector3<f64>>,
    start: Vector3<f64>,
    yaw0: f64,
    tick_ns: u64,
    dt_s: f64,
    lidar_every: u64,
    limit_s: f64,
    step: u64,
    trace: FlightTrace,
    follow_end_s: Option<f64>,
    log: Option<(FlightLogger, LogSink)>,
    imagination: Option<imagine::SimImagination>,
    // kept alive for the flight (killed on drop)
    _pty: Option<PtyPair>,
    wall_start: std::time::Instant,
}

fn f3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

impl SimRun {
    /// Sets a flight up: opens both ends of the loopback link and hands the stack the
    /// scenario's imagined reference.
    ///
    /// # Errors
    /// A bad deployment file or scenario, or a link that cannot be opened.
    pub fn new(scn: &Scenario, opts: &SimOptions) -> Result<SimRun, SimError> {
        let cfg = Config::load(&opts.config_path)?;
        let world = World::of(scn).map_err(SimError::Scenario)?;
        let start = scn.start_enu_m();
        let yaw0 = scn.start.yaw_deg.to_radians();
        let reference_world: Vec<Vector3<f64>> = match &scn.imagination {
            ImaginationSpec::Polyline { .. } => imagined_polyline(scn).unwrap_or_default(),
            // imagined in flight from the simulated camera (see `imagine`)
            ImaginationSpec::Inference { .. } => Vec::new(),
        };
        // the stack flies in PX4's local frame, whose origin is the start position
        let reference_local: Vec<Vector3<f64>> =
            reference_world.iter().map(|p| p - start).collect();

        let clock = SimClock::new(1_000_000_000);
        let clock_dyn: Arc<dyn Clock> = Arc::new(clock.clone());
        let pty = match opts.transport {
            SimTransport::Pty => Some(PtyPair::open()?),
            SimTransport::Udp => None,
        };
        let stack_opts = StackOptions {
            no_planner: opts.no_planner,
            mission: MissionParams {
                takeoff_altitude_m: scn.start.takeoff_alt_m,
                land_at_end: true,
                ..MissionParams::default()
            },
            link_url: Some(match &pty {
                Some(p) => format!("serial:{}:921600", p.dir.join("stack").display()),
                None => "udpin:127.0.0.1:0".into(),
            }),
            watch_inference: opts.watch_inference
                || matches!(scn.imagination, ImaginationSpec::Inference { .. }),
            autostart: true,
        };
        let mut stack = Stack::new(&cfg, clock_dyn.clone(), stack_opts)?;
        // replan budgets and latency histograms on the real clock (the simulated clock stands
        // still within a step)
        stack.set_timing_clock(Arc::new(realtime::clock::MonotonicClock::new()));
        let mut px4_cfg = SimPx4Config::default();
        px4_cfg.vehicle.noise = crate::px4sim::NoiseConfig::px4_sitl(opts.seed);
        px4_cfg.vehicle.start_yaw_rad = std::f64::consts::FRAC_PI_2 - yaw0;
        let core = SimPx4Core::new(px4_cfg);
        let px4 = match &pty {
            Some(p) => SimPx4Link::serial(core, &p.dir.join("px4")),
            None => {
                let stack_addr = stack
                    .link_local_addr()
                    .ok_or_else(|| SimError::Px4("the stack's link has no UDP address".into()))?;
                let local: SocketAddr = "127.0.0.1:0"
                    .parse()
                    .map_err(|e| SimError::Px4(format!("{e}")))?;
                SimPx4Link::udp(core, local, stack_addr)
            }
        }
        .map_err(|e| SimError::Px4(e.to_string()))?;
        let imagination = match &scn.imagination {
            ImaginationSpec::Inference {
                model_dir,
                contract,
                reimagine_period_s,
            } => Some(imagine::SimImagination::start(
                &scn.name,
                model_dir,
                contract.as_deref(),
                *reimagine_period_s,
                &scn.instruction,
                &world,
                stack.reference_mailbox(),
                stack.inference_heartbeat(),
                clock_dyn.clone(),
            )?),
            ImaginationSpec::Polyline { .. } => {
                stack.set_reference(&reference_local).map_err(|e| {
                    SimError::Scenario(format!("scenario {}: reference refused: {e}", scn.name))
                })?;
                None
            }
        };
        let tick_ns = stack.tick_period_ns();
        let dt_s = tick_ns as f64 * 1e-9;
        let log = match &opts.flight_log {
            Some(path) => {
                if let Some(dir) = path.parent() {
                    std::fs::create_dir_all(dir).map_err(|source| {
                        realtime::ulog::logger::LogError::Create {
                            path: dir.to_path_buf(),
                            source,
                        }
                    })?;
                }
                let mut lc = LoggerConfig::from_config(&cfg, clock.now_ns() / 1000)?;
                lc.path = path.clone();
                // the simulation runs faster than real time: room for a few seconds of wall time
                lc.queue_capacity = 1 << 16;
                lc.header.info.push(("scenario".into(), scn.name.clone()));
                let (logger, sink) = FlightLogger::start(lc)?;
                let ts = clock.now_ns() / 1000;
                for rec in realtime::ulog::polyline_chunks(
                    ts,
                    0,
                    &reference_local.iter().map(f3).collect::<Vec<_>>(),
                ) {
                    sink.push(Record::Polyline(rec));
                }
                // the tick core writes each step's records, as in `fly`
                stack.set_log_sink(Some(sink.clone()));
                Some((logger, sink))
            }
            None => None,
        };
        Ok(SimRun {
            scn: scn.clone(),
            opts: opts.clone(),
            clock,
            stack,
            px4,
            world,
            lidar: Lidar::default_sim(opts.seed.wrapping_add(17)),
            cloud: Vec::with_capacity(4096),
            cloud_local: Vec::with_capacity(4096),
            start,
            yaw0,
            tick_ns,
            dt_s,
            lidar_every: ((LIDAR_PERIOD_S / dt_s).round() as u64).max(1),
            limit_s: scn.success.max_time_s + opts.extra_time_s,
            step: 0,
            trace: FlightTrace {
                reference_enu_m: reference_world,
                ..FlightTrace::default()
            },
            follow_end_s: None,
            log,
            imagination,
            _pty: pty,
            wall_start: std::time::Instant::now(),
        })
    }

    /// Simulated time since the start, s.
    pub fn time_s(&self) -> f64 {
        self.step as f64 * self.dt_s
    }

    /// The stack.
    pub fn stack(&self) -> &Stack {
        &self.stack
    }

    /// The simulated PX4.
    pub fn px4(&self) -> &SimPx4Link {
        &self.px4
    }

    /// The ground-truth world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The trace so far.
    pub fn trace(&self) -> &FlightTrace {
        &self.trace
    }

    /// The scenario's start position in the world (the local frame's origin), m.
    pub fn start_enu_m(&self) -> Vector3<f64> {
        self.start
    }

    /// Fault injection on the pty transport: kills the pty pair, so both ends vanish as if the
    /// cable were pulled. Returns `false` (and does nothing) on UDP.
    pub fn close_pty(&mut self) -> bool {
        match &mut self._pty {
            Some(p) => {
                p.close();
                true
            }
            None => false,
        }
    }

    /// Fault injection on the pty transport: a fresh pty pair at the same paths, and the
    /// simulated PX4 reopens its end; the stack must find its end again by itself. Returns
    /// `Ok(false)` (and does nothing) on UDP.
    ///
    /// # Errors
    /// socat could not be restarted or the simulated PX4 could not reopen its end.
    pub fn reopen_pty(&mut self) -> Result<bool, SimError> {
        let Some(p) = &mut self._pty else {
            return Ok(false);
        };
        p.reopen()?;
        self.px4
            .reopen_serial()
            .map_err(|e| SimError::Px4(e.to_string()))?;
        Ok(true)
    }

    /// `true` once the mission is over or the time limit is reached.
    pub fn done(&self) -> bool {
        self.stack.finished() || self.time_s() > self.limit_s
    }

    /// One tick of the whole loop (see the module doc).
    ///
    /// # Errors
    /// The simulated PX4's socket failed.
    pub fn step(&mut self, hooks: &mut dyn SimHooks) -> Result<(), SimError> {
        let t = self.time_s();
        if self._pty.is_some() {
            // a pty delivers in wall time (the tty layer's flip buffers): the serial path is
            // flown at real-time pace so that both sides see each other's bytes as on a vehicle
            let due = self.wall_start + std::time::Duration::from_secs_f64(t);
            let now = std::time::Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let mut ctl = StepControl::default();
        hooks.before_step(t, &mut ctl, &mut self.px4, &mut self.stack);
        self.px4.step(self.dt_s);
        if ctl.px4_to_stack {
            let sent = if ctl.position_telemetry {
                self.px4.flush_outgoing()
            } else {
                self.px4
                    .flush_outgoing_filtered(|m| !crate::px4sim::is_position_telemetry(m))
            };
            sent.map_err(|e| SimError::Px4(e.to_string()))?;
        } else {
            self.px4.discard_outgoing();
        }
        self.clock.advance_ns(self.tick_ns);
        let truth = self.px4.core().vehicle().truth().clone();
        let p_world = ned_to_enu(&truth.p_ned_m) + self.start;
        let yaw_enu = std::f64::consts::FRAC_PI_2 - truth.yaw_rad();
        if ctl.lidar && self.step % self.lidar_every == 0 {
            let pose = Isometry3::from_parts(
                Translation3::from(p_world),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_enu),
            );
            self.lidar.scan(&self.world, &pose, &mut self.cloud);
            self.cloud_local.clear();
            let start = self.start;
            self.cloud_local
                .extend(self.cloud.iter().map(|p| p - start));
            self.stack
                .push_point_cloud(&self.cloud_local, p_world - self.start);
        }
        if let Some(im) = &mut self.imagination {
            let phase = self.stack.status().phase;
            let airborne = !matches!(phase, Phase::WaitingOffboard | Phase::Takeoff);
            let pose = Isometry3::from_parts(
                Translation3::from(p_world),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_enu),
            );
            im.step(t, self.clock.now_ns(), airborne, &pose, &self.start);
        }
        if ctl.run_stack {
            self.stack.step();
        }
        if ctl.stack_to_px4 {
            self.px4
                .poll_incoming()
                .map_err(|e| SimError::Px4(e.to_string()))?;
        } else {
            self.px4.discard_incoming();
        }
        let status = self.stack.status();
        hooks.after_step(t, &status);
        let tr = &mut self.trace;
        if status.phase == Phase::Follow && tr.follow_start_s.is_none() {
            tr.follow_start_s = Some(t);
        }
        if tr.follow_start_s.is_some()
            && self.follow_end_s.is_none()
            && !matches!(
                status.phase,
                Phase::Follow | Phase::Takeoff | Phase::WaitingOffboard
            )
        {
            self.follow_end_s = Some(t);
        }
        tr.t_s.push(t);
        tr.p_enu_m.push(p_world);
        tr.v_enu_mps.push(ned_to_enu(&truth.v_ned_mps));
        tr.a_enu_mps2.push(ned_to_enu(&truth.a_ned_mps2));
        tr.yaw_enu_rad.push(yaw_enu);
        tr.setpoint_enu_m
            .push(status.last_setpoint.map(|s| s.p_enu_m + self.start));
        tr.clearance_m.push(self.world.clearance_m(&p_world));
        tr.on_ground.push(truth.on_ground);
        tr.phase.push(status.phase);
        self.step += 1;
        Ok(())
    }

    /// Ends the flight and computes the metrics.
    ///
    /// # Errors
    /// The flight log could not be completed.
    pub fn finish(self) -> Result<(ScenarioResult, FlightTrace), SimError> {
        let SimRun {
            scn,
            opts,
            stack,
            world,
            mut trace,
            follow_end_s,
            start,
            yaw0,
            log,
            clock,
            imagination,
            ..
        } = self;
        if let Some(im) = &imagination {
            // the metrics compare the flight with the last imagined polyline (world frame)
            if let Some(r) = stack.reference() {
                trace.reference_enu_m = r.points().iter().map(|p| p + start).collect();
            }
            tracing::info!(
                "imagination: {} requests, {} polylines published",
                im.submitted,
                im.published()
            );
        }
        drop(imagination);
        let sim_time_s = trace.t_s.last().copied().unwrap_or(0.0);
        let summary = stack.finish();
        if let Some((logger, _sink)) = log {
            let end = clock.now_ns() / 1000;
            // The latency lines close the log once (the logger writes them after the queue).
            logger.finish(end, &summary.latency.log_lines())?;
        }
        let goal = scn.goal_enu_m();
        // metrics over the Follow part of the flight (take-off and landing are PX4's)
        let t0 = trace.follow_start_s.unwrap_or(f64::INFINITY);
        let t1 = follow_end_s.unwrap_or(sim_time_s);
        let follow_idx: Vec<usize> = (0..trace.t_s.len())
            .filter(|&i| trace.t_s[i] >= t0 && trace.t_s[i] <= t1)
            .collect();
        let follow_path: Vec<Vector3<f64>> = follow_idx.iter().map(|&i| trace.p_enu_m[i]).collect();
        let airborne: Vec<Vector3<f64>> = trace
            .p_enu_m
            .iter()
            .copied()
            .filter(|p| p.z - start.z > 0.3)
            .collect();
        let ground_contacts = metrics::ground_contact_count(
            trace
                .on_ground
                .iter()
                .zip(&trace.phase)
                .map(|(&g, &ph)| (g, metrics::ground_is_collision(ph))),
        );
        let collisions =
            metrics::collision_count(&airborne, |p| world.clearance_m(p), VEHICLE_RADIUS_M)
                + ground_contacts;
        let min_clearance_m =
            metrics::min_clearance_m(&airborne, |p| world.clearance_m(p)).unwrap_or(f64::INFINITY);
        let goal_error_m = trace
            .p_enu_m
            .iter()
            .enumerate()
            .filter(|(i, _)| trace.t_s[*i] >= t0)
            .map(|(_, p)| (p - goal).norm())
            .fold(f64::INFINITY, f64::min);
        let reached_in_time = trace.p_enu_m.iter().zip(&trace.t_s).any(|(p, t)| {
            *t >= t0
                && *t <= t0 + scn.success.max_time_s
                && (p - goal).norm() <= scn.success.radius_m
        });
        let subsample: Vec<Vector3<f64>> = follow_path.iter().step_by(10).copied().collect();
        let ndtw = metrics::ndtw(&trace.reference_enu_m, &subsample, 1.0).unwrap_or(0.0);
        let reference_rmse_m = if follow_path.is_empty() {
            f64::NAN
        } else {
            (follow_path
                .iter()
                .map(|p| distance_to_polyline(p, &trace.reference_enu_m).powi(2))
                .sum::<f64>()
                / follow_path.len() as f64)
                .sqrt()
        };
        let max_speed_mps = follow_idx
            .iter()
            .map(|&i| trace.v_enu_mps[i].norm())
            .fold(0.0, f64::max);
        let max_acc_mps2 = follow_idx
            .iter()
            .map(|&i| trace.a_enu_mps2[i].xy().norm())
            .fold(0.0, f64::max);
        let mut yaw_ok = true;
        if let Some(want) = scn.success.yaw_deg {
            let last = follow_idx
                .last()
                .map(|&i| trace.yaw_enu_rad[i])
                .unwrap_or(yaw0);
            let err = (last.to_degrees() - want + 540.0).rem_euclid(360.0) - 180.0;
            yaw_ok = err.abs() <= scn.success.yaw_tol_deg;
        }
        let covered = if trace.reference_enu_m.is_empty() {
            1.0
        } else {
            trace
                .reference_enu_m
                .iter()
                .filter(|r| {
                    follow_path
                        .iter()
                        .any(|p| (p - *r).norm() <= scn.success.radius_m)
                })
                .count() as f64
                / trace.reference_enu_m.len() as f64
        };
        let failure = if trace.follow_start_s.is_none() {
            format!(
                "never reached Follow (phase {})",
                summary.status.phase.name()
            )
        } else if collisions > 0 {
            format!(
                "{collisions} collision(s) ({ground_contacts} with the ground), min clearance {min_clearance_m:.2} m"
            )
        } else if !reached_in_time {
            // Reached, but after max_time_s, is a late arrival, not a miss.
            let first_arrival_s = trace
                .p_enu_m
                .iter()
                .zip(&trace.t_s)
                .find(|(p, t)| **t >= t0 && (*p - goal).norm() <= scn.success.radius_m)
                .map(|(_, t)| t - t0);
            match first_arrival_s {
                Some(dt) => format!(
                    "goal reached late: {dt:.1} s after the start of Follow (limit {} s)",
                    scn.success.max_time_s
                ),
                None => format!(
                    "goal missed by {goal_error_m:.2} m (radius {} m)",
                    scn.success.radius_m
                ),
            }
        } else if scn.success.coverage.is_some_and(|c| covered < c) {
            format!(
                "flew past only {:.0} % of the imagined path (needs {:.0} %)",
                covered * 100.0,
                scn.success.coverage.unwrap_or(0.0) * 100.0
            )
        } else if !yaw_ok {
            "final heading off".to_string()
        } else {
            String::new()
        };
        let c = summary.status.counters;
        let result = ScenarioResult {
            name: scn.name.clone(),
            category: scn.category.name().to_string(),
            planner: !opts.no_planner,
            success: failure.is_empty(),
            failure,
            collisions,
            ground_contacts,
            min_clearance_m,
            goal_error_m,
            ndtw,
            reference_rmse_m,
            max_speed_mps,
            max_acc_mps2,
            follow_time_s: (t1 - t0).max(0.0),
            sim_time_s,
            replans: c.replans,
            deadline_misses: c.deadline_misses,
            final_phase: summary.status.phase.name().to_string(),
        };
        Ok((result, trace))
    }
}

/// Flies one scenario without faults; returns the result and the trace.
///
/// # Errors
/// A bad deployment file or scenario, or a link that cannot be opened.
pub fn run_scenario(
    scn: &Scenario,
    opts: &SimOptions,
) -> Result<(ScenarioResult, FlightTrace), SimError> {
    run_scenario_with(scn, opts, &mut NoHooks)
}

/// Flies one scenario with fault-injection hooks.
///
/// # Errors
/// See [`run_scenario`].
pub fn run_scenario_with(
    scn: &Scenario,
    opts: &SimOptions,
    hooks: &mut dyn SimHooks,
) -> Result<(ScenarioResult, FlightTrace), SimError> {
    let mut run = SimRun::new(scn, opts)?;
    while !run.done() {
        run.step(hooks)?;
    }
    run.finish()
}
