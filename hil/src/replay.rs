//! # replay — run the planner on a real PX4 flight log
//!
//! ## Overview
//! [`run`] reads a PX4 ULog ([`realtime::ulog::read`]), turns its `vehicle_local_position` and
//! `vehicle_attitude` into an ENU state stream, and steps a simulated clock over the log's own
//! timestamps at a fixed tick rate. Each tick takes the latest logged state at or before the tick;
//! every `replan_every_ticks` ticks the planner replans from that state against a reference, and
//! every tick the current trajectory is sampled into a setpoint, exactly as the real-time loop
//! does. No wall clock is read by the logic: time comes from the log, the planner's budget is a
//! deterministic check count. The only wall-clock reads are the `Instant`s around each replan that
//! *measure* its latency; they never feed back.
//!
//! ## Outputs and determinism
//! The setpoints and outcomes are written as a CSV byte stream ([`ReplayReport::outputs`],
//! columns in `docs/replay.md`); timings are not in it. [`ReplayReport::digest`] is the FNV-1a
//! 64-bit hash of those bytes, so replaying the same log twice must give the same digest.
//!
//! ## Reference
//! By default ([`ReferenceSource::FlownAhead`]) the reference at a replan is the path the vehicle
//! actually flew over the next `horizon_s` seconds of the log (points at least `spacing_m` apart,
//! starting at the current position): the imagination stand-in that a perfect world model would
//! produce. [`ReferenceSource::StraightAhead`] uses a straight line along the current yaw instead.
//! The map is free space (no obstacles are known in these logs).
//!
//! ## Bad logs
//! A log that cannot be read is an error naming the byte offset; with
//! [`ReadOptions::keep_partial`] (`--allow-truncated`) the messages before that offset are
//! replayed and the report says where the read stopped ([`ReplayReport::stopped_at_byte`]). A log
//! with no [`ulog_read::STATE_TOPIC`] sample is [`ReplayError::NoStateStream`], naming the topic:
//! there is nothing to replay, and zero rows are not a result. [`LogResult`] is one log's row of a
//! multi-log replay (ok, partial or failed with the reason), so one bad log does not discard the
//! others' results.

mod follower;
mod kinodynamic;
mod plots;
mod report;

pub use follower::ReferenceFollower;
pub use kinodynamic::{FreeSpace, KinodynamicPlanner};
pub use plots::plots;
pub use report::{format_results, format_table, print_table, LatencyStats};

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use realtime::ulog::read::{self as ulog_read, LogEnd, ReadOptions, StateSample, UlogError};

/// The state a replan starts from (ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayStart {
    /// Position, m.
    pub p_enu_m: Vector3<f64>,
    /// Velocity, m/s.
    pub v_enu_mps: Vector3<f64>,
    /// Acceleration, m/s^2 (zero where the log has none).
    pub a_enu_mps2: Vector3<f64>,
    /// Yaw, rad (ENU, 0 = east); 0 where the log has none.
    pub yaw_rad: f64,
}

/// One setpoint (ENU) as the real-time loop would send it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplaySetpoint {
    /// Position, m.
    pub p_enu_m: Vector3<f64>,
    /// Velocity, m/s.
    pub v_enu_mps: Vector3<f64>,
    /// Acceleration, m/s^2.
    pub a_enu_mps2: Vector3<f64>,
    /// Yaw, rad.
    pub yaw_rad: f64,
}

/// What one replan produced, in words and figures that go into the deterministic outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplanResult {
    /// Outcome kind (`ok`, `infeasible`, `collision`, `budget_exhausted`, `bad_input:<why>`).
    pub kind: String,
    /// Whether this replan produced a new trajectory (the setpoints restart from it, and its
    /// latency counts towards the histogram); `false` keeps the previous trajectory.
    pub optimised: bool,
    /// Iterations used (0 where not applicable).
    pub iterations: u32,
    /// Largest speed along the result, m/s (0 where not applicable).
    pub max_speed_mps: f64,
}

/// A planner the replay can drive: the kinodynamic planner ([`KinodynamicPlanner`]) or the
/// no-planner ablation ([`ReferenceFollower`]).
pub trait ReplayPlanner {
    /// Short name for the report.
    fn name(&self) -> &'static str;
    /// Replans from `start` along `reference` (ENU points, the first is the current position).
    fn replan(&mut self, start: &ReplayStart, reference: &[Vector3<f64>]) -> ReplanResult;
    /// The setpoint `t_s` after the latest replan began; `None` before any trajectory exists.
    fn setpoint(&self, t_s: f64, fallback_yaw_rad: f64) -> Option<ReplaySetpoint>;
}

/// Where the reference of each replan comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReferenceSource {
    /// The log's own positions over the next `horizon_s`, points at least `spacing_m` apart.
    FlownAhead {
        /// Look-ahead time, s (default 5.4: the imagination horizon).
        horizon_s: f64,
        /// Minimum distance between reference points, m.
        spacing_m: f64,
    },
    /// A straight line of `length_m` along the current yaw at the current height.
    StraightAhead {
        /// Length, m.
        length_m: f64,
    },
}

/// Which planner [`run`] uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlannerChoice {
    /// The kinodynamic B-spline planner with these parameters.
    Kinodynamic(planner::PlannerParams),
    /// Follow the reference directly at `speed_mps` (the `--no-planner` ablation).
    Follower {
        /// Speed along the reference, m/s.
        speed_mps: f64,
    },
}

/// Replay settings. `Default`: 100 Hz ticks, a replan every 10 ticks (10 Hz), the flown path 5.4 s
/// ahead at 0.25 m spacing, the kinodynamic planner with default parameters, a budget of 300
/// deadline checks per replan, track reset at 1 m, gaps over 1 s skipped, strict log reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayOptions {
    /// Tick rate of the simulated clock, Hz (setpoint rate).
    pub tick_hz: f64,
    /// Replan every this many ticks.
    pub replan_every_ticks: u32,
    /// Reference of each replan.
    pub reference: ReferenceSource,
    /// Planner.
    pub planner: PlannerChoice,
    /// Deadline checks per replan (the planner asks once per iteration); deterministic.
    pub budget_checks: u32,
    /// A replan continues from the active trajectory's setpoint while the logged position is
    /// within this distance of it, else it restarts from the logged state (m; the executive's
    /// rule and default).
    pub track_reset_m: f64,
    /// A stretch longer than this without any state is skipped (the clock jumps to the next
    /// state, a `G` row records it), s.
    pub max_gap_s: f64,
    /// How the log is read.
    pub read: ReadOptions,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            tick_hz: 100.0,
            replan_every_ticks: 10,
            reference: ReferenceSource::FlownAhead {
                horizon_s: 5.4,
                spacing_m: 0.25,
            },
            planner: PlannerChoice::Kinodynamic(planner::PlannerParams::default()),
            budget_checks: 300,
            track_reset_m: 1.0,
            max_gap_s: 1.0,
            read: ReadOptions::default(),
        }
    }
}

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The log could not be read (the error names the byte offset where it applies).
    #[error("{path}: {source}")]
    Log {
        /// The log file.
        path: PathBuf,
        /// The reader's error.
        source: UlogError,
    },
    /// An option is out of range.
    #[error("replay option `{field}` = {value} is outside {allowed}")]
    Option {
        /// Field of [`ReplayOptions`].
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// The planner rejected its parameters.
    #[error("planner parameters: {0}")]
    Planner(String),
    /// The log (or, with `keep_partial`, its readable part) has no sample of the state topic.
    #[error("{path}: no usable state stream: {}", no_state_detail(topic, *subscribed, *stopped_at_byte))]
    NoStateStream {
        /// The log file.
        path: PathBuf,
        /// The topic the state stream is built from ([`ulog_read::STATE_TOPIC`]).
        topic: &'static str,
        /// Whether the log subscribes the topic (and then logged no sample of it).
        subscribed: bool,
        /// Where a partial read stopped, when it did.
        stopped_at_byte: Option<u64>,
    },
}

fn no_state_detail(topic: &str, subscribed: bool, stopped_at_byte: Option<u64>) -> String {
    let part = match stopped_at_byte {
        Some(o) => format!(" in the part before byte offset {o}, where the read stopped"),
        None => String::new(),
    };
    if subscribed {
        format!(
            "the log subscribes `{topic}`, which the replay's states come from, but has no \
             sample of it{part}"
        )
    } else {
        format!("the log has no `{topic}` topic (instance 0), which the replay's states come from{part}")
    }
}

impl ReplayError {
    /// The error without the log's path in front (for a row that names the log already).
    pub fn reason(&self) -> String {
        match self {
            Self::Log {
                source: UlogError::Io { source, .. },
                ..
            } => format!("cannot read the file: {source}"),
            Self::Log { source, .. } => source.to_string(),
            Self::NoStateStream {
                topic,
                subscribed,
                stopped_at_byte,
                ..
            } => format!(
                "no usable state stream: {}",
                no_state_detail(topic, *subscribed, *stopped_at_byte)
            ),
            Self::Option { .. } | Self::Planner(_) => self.to_string(),
        }
    }

    /// The byte offset the error refers to, when it concerns the log's content.
    pub fn offset(&self) -> Option<u64> {
        match self {
            Self::Log { source, .. } => source.offset(),
            Self::NoStateStream {
                stopped_at_byte, ..
            } => *stopped_at_byte,
            Self::Option { .. } | Self::Planner(_) => None,
        }
    }
}

/// What a replay did. Serialisable for `--json`; the outputs themselves are not serialised.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplayReport {
    /// Log file name.
    pub log: String,
    /// Planner name.
    pub planner: String,
    /// Where the read stopped, when only the part before it was replayed (`keep_partial`,
    /// `--allow-truncated`): the byte offset of the first message that could not be read.
    pub stopped_at_byte: Option<u64>,
    /// Why the read stopped there (the reader's error), with `stopped_at_byte`.
    pub stop_reason: Option<String>,
    /// Log duration from its start timestamp to the last timestamp seen, s.
    pub log_duration_s: f64,
    /// Time span of the state stream (first to last local position), s.
    pub replay_duration_s: f64,
    /// States in the stream (one per `vehicle_local_position`).
    pub states: usize,
    /// States with valid, finite position.
    pub valid_states: usize,
    /// Attitude samples.
    pub attitudes: usize,
    /// `nav_state` changes as (seconds since the first state, value).
    pub nav_state_changes: Vec<(f64, u8)>,
    /// Ticks stepped.
    pub ticks: u64,
    /// Gaps longer than `max_gap_s` jumped over, and the time skipped, s.
    pub gaps: (u64, f64),
    /// Setpoints produced.
    pub setpoints: u64,
    /// Replan slots (every `replan_every_ticks` ticks).
    pub replans: u64,
    /// Outcome counts by kind, including `skipped:invalid_state` for slots whose state was invalid.
    pub outcomes: BTreeMap<String, u64>,
    /// Latency of the replans that ran the optimisation, µs (wall clock, this machine).
    pub replan_latency_us: LatencyStats,
    /// RMSE between each setpoint position and the logged position at the same time, m.
    pub setpoint_vs_flown_rmse_m: Option<f64>,
    /// Size of the deterministic output stream, bytes.
    pub output_bytes: usize,
    /// FNV-1a 64 of the output stream, hex.
    pub digest: String,
    /// The deterministic output stream (CSV).
    #[serde(skip)]
    pub outputs: Vec<u8>,
}

impl ReplayReport {
    /// Writes the output stream to `path`.
    ///
    /// # Errors
    /// The I/O error.
    pub fn write_outputs(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(path, &self.outputs)
    }
}

/// FNV-1a 64-bit hash.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn check_options(o: &ReplayOptions) -> Result<(), ReplayError> {
    let bad = |field, value, allowed| {
        Err(ReplayError::Option {
            field,
            value,
            allowed,
        })
    };
    if !(o.tick_hz.is_finite() && (1.0..=1000.0).contains(&o.tick_hz)) {
        return bad("tick_hz", o.tick_hz, "[1, 1000] Hz");
    }
    if !(o.max_gap_s.is_finite() && o.max_gap_s > 0.0) {
        return bad("max_gap_s", o.max_gap_s, "> 0 s");
    }
    if !(o.track_reset_m.is_finite() && o.track_reset_m >= 0.0) {
        return bad("track_reset_m", o.track_reset_m, ">= 0 m");
    }
    if o.replan_every_ticks == 0 {
        return bad("replan_every_ticks", 0.0, ">= 1");
    }
    match o.reference {
        ReferenceSource::FlownAhead {
            horizon_s,
            spacing_m,
        } => {
            if !(horizon_s.is_finite() && horizon_s > 0.0) {
                return bad("reference.horizon_s", horizon_s, "> 0 s");
            }
            if !(spacing_m.is_finite() && spacing_m > 0.0) {
                return bad("reference.spacing_m", spacing_m, "> 0 m");
            }
        }
        ReferenceSource::StraightAhead { length_m } => {
            if !(length_m.is_finite() && length_m > 0.0) {
                return bad("reference.length_m", length_m, "> 0 m");
            }
        }
    }
    if let PlannerChoice::Follower { speed_mps } = o.planner {
        if !(speed_mps.is_finite() && speed_mps > 0.0) {
            return bad("planner.speed_mps", speed_mps, "> 0 m/s");
        }
    }
    Ok(())
}

/// The most reference points handed to a planner (below the planner's fixed capacity).
const MAX_REFERENCE_POINTS: usize = 200;

/// Builds the reference of a replan at state index `i` into `out`.
fn build_reference(
    src: ReferenceSource,
    states: &[StateSample],
    i: usize,
    out: &mut Vec<Vector3<f64>>,
) {
    out.clear();
    let now = &states[i];
    out.push(now.p_enu_m);
    match src {
        ReferenceSource::FlownAhead {
            horizon_s,
            spacing_m,
        } => {
            let t_end = now.t_us.saturating_add((horizon_s * 1e6) as u64);
            let mut last = now.p_enu_m;
            let mut tail = None;
            for s in states[i + 1..].iter().take_while(|s| s.t_us <= t_end) {
                if !(s.xy_valid && s.z_valid) {
                    continue;
                }
                tail = Some(s.p_enu_m);
                if (s.p_enu_m - last).norm() >= spacing_m {
                    out.push(s.p_enu_m);
                    last = s.p_enu_m;
                }
            }
            if let Some(t) = tail {
                if t != last {
                    out.push(t);
                }
            }
            if out.len() > MAX_REFERENCE_POINTS {
                // Keep the first and last, thin the rest evenly (deterministic).
                let n = out.len();
                let thinned: Vec<Vector3<f64>> = (0..MAX_REFERENCE_POINTS)
                    .map(|k| out[k * (n - 1) / (MAX_REFERENCE_POINTS - 1)])
                    .collect();
                *out = thinned;
            }
        }
        ReferenceSource::StraightAhead { length_m } => {
            let yaw = now.yaw_enu_rad.unwrap_or(0.0);
            let dir = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
            let steps = 8;
            for k in 1..=steps {
                out.push(now.p_enu_m + dir * (length_m * k as f64 / steps as f64));
            }
        }
    }
}

fn push_vec(line: &mut String, v: &Vector3<f64>) {
    let _ = write!(line, ",{:.6},{:.6},{:.6}", v.x, v.y, v.z);
}

/// Replays `log_path` with `opts`. See the module documentation.
///
/// # Errors
/// [`ReplayError::Log`] when the log cannot be read (with the byte offset; with
/// `opts.read.keep_partial` only when not even the file header can),
/// [`ReplayError::NoStateStream`] when it (or its readable part) has no sample of
/// [`ulog_read::STATE_TOPIC`], [`ReplayError::Option`] / [`ReplayError::Planner`] for bad
/// settings.
pub fn run(log_path: &Path, opts: ReplayOptions) -> Result<ReplayReport, ReplayError> {
    check_options(&opts)?;
    let mut planner: Box<dyn ReplayPlanner> = match opts.planner {
        PlannerChoice::Kinodynamic(params) => Box::new(
            KinodynamicPlanner::new(params, opts.budget_checks)
                .map_err(|e| ReplayError::Planner(e.to_string()))?,
        ),
        PlannerChoice::Follower { speed_mps } => Box::new(ReferenceFollower::new(speed_mps)),
    };
    let log = ulog_read::read_file(log_path, opts.read).map_err(|source| ReplayError::Log {
        path: log_path.to_path_buf(),
        source,
    })?;
    if log.local_position.is_empty() {
        return Err(ReplayError::NoStateStream {
            path: log_path.to_path_buf(),
            topic: ulog_read::STATE_TOPIC,
            subscribed: log.local_position_subscribed,
            stopped_at_byte: match log.end {
                LogEnd::Partial { offset, .. } => Some(offset),
                LogEnd::Complete => None,
            },
        });
    }
    Ok(run_streams(&log, planner.as_mut(), &opts, log_path))
}

/// Replays already-read streams with a caller-supplied planner (tests, benches, other planners).
pub fn run_streams(
    log: &ulog_read::UlogStreams,
    planner: &mut dyn ReplayPlanner,
    opts: &ReplayOptions,
    log_path: &Path,
) -> ReplayReport {
    let states = ulog_read::state_stream(log);
    let mut out = String::from("# imagineuav replay outputs v1\n");
    let _ = writeln!(
        out,
        "# log={} planner={} tick_hz={} replan_every_ticks={} states={}",
        log_path
            .file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default(),
        planner.name(),
        opts.tick_hz,
        opts.replan_every_ticks,
        states.len()
    );
    if let LogEnd::Partial { offset, .. } = &log.end {
        let _ = writeln!(out, "# partial: the read stopped at byte offset {offset}");
    }
    out.push_str("# R rows: t_us,R,outcome,iterations,max_speed_mps,reference_points\n");
    out.push_str("# G rows: t_us,G,t_us of the next state (a gap the clock jumped)\n");
    out.push_str("# S rows: t_us,S,px,py,pz (m),vx,vy,vz (m/s),ax,ay,az (m/s^2),yaw (rad); ENU\n");
    let mut outcomes: BTreeMap<String, u64> = BTreeMap::new();
    let mut latencies_us: Vec<u64> = Vec::new();
    let (mut ticks, mut setpoints, mut replans) = (0u64, 0u64, 0u64);
    let (mut sq_sum, mut sq_n) = (0.0f64, 0usize);
    let mut reference = Vec::with_capacity(MAX_REFERENCE_POINTS + 2);
    let mut plan_start_us: Option<u64> = None;
    let tick_us = (1e6 / opts.tick_hz).round().max(1.0) as u64;
    let gap_us = (opts.max_gap_s * 1e6) as u64;
    let (mut gaps, mut skipped_us) = (0u64, 0u64);

    if let (Some(first), Some(last)) = (states.first(), states.last()) {
        let mut idx = 0usize;
        let mut t = first.t_us;
        loop {
            while idx + 1 < states.len() && states[idx + 1].t_us <= t {
                idx += 1;
            }
            let s = &states[idx];
            let valid = s.xy_valid
                && s.z_valid
                && s.v_enu_mps.iter().all(|c| c.is_finite())
                && s.p_enu_m.iter().all(|c| c.is_finite());
            if ticks % u64::from(opts.replan_every_ticks) == 0 {
                replans += 1;
                if valid {
                    build_reference(opts.reference, &states, idx, &mut reference);
                    let yaw_rad = s.yaw_enu_rad.unwrap_or(0.0);
                    // As the executive does: continue from the active trajectory while the
                    // vehicle is within `track_reset_m` of it, else restart from the measured
                    // position and velocity with zero acceleration.
                    let sampled = plan_start_us
                        .and_then(|t_plan| planner.setpoint((t - t_plan) as f64 * 1e-6, yaw_rad));
                    let start = match sampled {
                        Some(sp) if (sp.p_enu_m - s.p_enu_m).norm() <= opts.track_reset_m => {
                            ReplayStart {
                                p_enu_m: sp.p_enu_m,
                                v_enu_mps: sp.v_enu_mps,
                                a_enu_mps2: sp.a_enu_mps2,
                                yaw_rad,
                            }
                        }
                        _ => ReplayStart {
                            p_enu_m: s.p_enu_m,
                            v_enu_mps: s.v_enu_mps,
                            a_enu_mps2: Vector3::zeros(),
                            yaw_rad,
                        },
                    };
                    let t0 = std::time::Instant::now();
                    let r = planner.replan(&start, &reference);
                    let dt = t0.elapsed();
                    if r.optimised {
                        latencies_us.push(dt.as_micros().min(u128::from(u64::MAX)) as u64);
                    }
                    if r.optimised {
                        plan_start_us = Some(t);
                    }
                    let _ = writeln!(
                        out,
                        "{t},R,{},{},{:.6},{}",
                        r.kind,
                        r.iterations,
                        r.max_speed_mps,
                        reference.len()
                    );
                    *outcomes.entry(r.kind).or_insert(0) += 1;
                } else {
                    let _ = writeln!(out, "{t},R,skipped:invalid_state");
                    *outcomes
                        .entry("skipped:invalid_state".to_string())
                        .or_insert(0) += 1;
                }
            }
            if let Some(t_plan) = plan_start_us {
                let fallback = s.yaw_enu_rad.unwrap_or(0.0);
                if let Some(sp) = planner.setpoint((t - t_plan) as f64 * 1e-6, fallback) {
                    let mut line = format!("{t},S");
                    push_vec(&mut line, &sp.p_enu_m);
                    push_vec(&mut line, &sp.v_enu_mps);
                    push_vec(&mut line, &sp.a_enu_mps2);
                    let _ = writeln!(line, ",{:.6}", sp.yaw_rad);
                    out.push_str(&line);
                    setpoints += 1;
                    if valid {
                        sq_sum += (sp.p_enu_m - s.p_enu_m).norm_squared();
                        sq_n += 1;
                    }
                }
            }
            ticks += 1;
            match t.checked_add(tick_us) {
                Some(n) if n <= last.t_us => {
                    // A gap in the log (or a corrupt timestamp far ahead): jump to the next state
                    // instead of ticking through the silence.
                    t = match states.get(idx + 1) {
                        Some(next) if next.t_us > n.saturating_add(gap_us) => {
                            let _ = writeln!(out, "{n},G,{}", next.t_us);
                            gaps += 1;
                            skipped_us += next.t_us - n;
                            next.t_us
                        }
                        _ => n,
                    };
                }
                _ => break,
            }
        }
    }

    let first_t = states.first().map_or(0, |s| s.t_us);
    let mut nav_state_changes = Vec::new();
    let mut prev = None;
    for n in &log.nav_state {
        if prev != Some(n.nav_state) {
            nav_state_changes.push(((n.t_us as f64 - first_t as f64) * 1e-6, n.nav_state));
            prev = Some(n.nav_state);
        }
    }
    let outputs = out.into_bytes();
    ReplayReport {
        log: log_path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        planner: planner.name().to_string(),
        stopped_at_byte: match &log.end {
            LogEnd::Partial { offset, .. } => Some(*offset),
            LogEnd::Complete => None,
        },
        stop_reason: match &log.end {
            LogEnd::Partial { reason, .. } => Some(reason.clone()),
            LogEnd::Complete => None,
        },
        log_duration_s: log.last_timestamp_us.saturating_sub(log.start_timestamp_us) as f64 * 1e-6,
        replay_duration_s: match (states.first(), states.last()) {
            (Some(a), Some(b)) => (b.t_us - a.t_us) as f64 * 1e-6,
            _ => 0.0,
        },
        states: states.len(),
        valid_states: states.iter().filter(|s| s.xy_valid && s.z_valid).count(),
        attitudes: log.attitude.len(),
        nav_state_changes,
        ticks,
        gaps: (gaps, skipped_us as f64 * 1e-6),
        setpoints,
        replans,
        outcomes,
        replan_latency_us: LatencyStats::from_samples(&mut latencies_us),
        setpoint_vs_flown_rmse_m: (sq_n > 0).then(|| (sq_sum / sq_n as f64).sqrt()),
        output_bytes: outputs.len(),
        digest: format!("{:016x}", fnv1a64(&outputs)),
        outputs,
    }
}

/// How one log of a multi-log replay ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum LogStatus {
    /// Replayed to the end of the log.
    Ok,
    /// Replayed up to the byte offset where the read stopped (`keep_partial` only).
    Partial,
    /// Not replayed: see the error.
    Failed,
}

/// One log's row of a multi-log replay (`imagineuav replay A.ulg B.ulg ...`): the report, or why
/// the log failed. Serialises (`--json`) as `path`, `status`, `error`/`error_at_byte` when failed,
/// and the report's fields when it ran.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LogResult {
    /// The log as given.
    pub path: String,
    /// ok, partial or failed.
    pub status: LogStatus,
    /// Why it failed ([`ReplayError::reason`]: without the path).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The byte offset the failure refers to, where it concerns the log's content.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_at_byte: Option<u64>,
    /// The report, when the replay ran.
    #[serde(flatten)]
    pub report: Option<ReplayReport>,
}

impl LogResult {
    /// The row of `path` from the result of [`run`] on it.
    pub fn new(path: &Path, result: Result<ReplayReport, ReplayError>) -> Self {
        let path = path.display().to_string();
        match result {
            Ok(r) => Self {
                path,
                status: if r.stopped_at_byte.is_some() {
                    LogStatus::Partial
                } else {
                    LogStatus::Ok
                },
                error: None,
                error_at_byte: None,
                report: Some(r),
            },
            Err(e) => Self::failed(path, e.offset(), e.reason()),
        }
    }

    /// A failed row with its reason.
    pub fn failed(path: String, error_at_byte: Option<u64>, error: String) -> Self {
        Self {
            path,
            status: LogStatus::Failed,
            error: Some(error),
            error_at_byte,
            report: None,
        }
    }
}
