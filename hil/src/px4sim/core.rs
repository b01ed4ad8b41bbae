//! The MAVLink face of the simulated PX4, without any I/O.
//!
//! ## Overview
//! [`SimPx4Core`] wraps [`SimPx4`] with what PX4's `mavlink` module does on the Onboard link:
//! it decodes SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, PX4's type_mask semantics,
//! FORCE rejected), COMMAND_LONG / COMMAND_INT (DO_SET_MODE 176, COMPONENT_ARM_DISARM 400,
//! NAV_LAND 21) with COMMAND_ACKs, and streams telemetry at PX4's rates on the simulated clock:
//! ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED and ODOMETRY 30 Hz,
//! EXTENDED_SYS_STATE and SYS_STATUS 5 Hz, HEARTBEAT 1 Hz. Outgoing messages pass a delay queue
//! (`latency_s`) of fixed capacity (drop-oldest when full, counted).
//!
//! With [`SimPx4Config::px4_sitl`] it also does what the real PX4 SITL did in the flights of
//! `shared/data/px4_sitl_fly`: EVENT messages (no STATUSTEXT) for the commander's events, the
//! arming-check report when the offboard computer's first heartbeat arrives, and "Connection to
//! mission computer lost" once that heartbeat has been silent for `obc_loss_t_s`.
//!
//! Pure: `handle_message`, `step`, `due_messages`; the wire lives in [`super::mavlink_peer`].

use super::commander::{
    CommandOutcome, CommanderParams, LandedState, NavMode, SimPx4, SystemStatus, VehicleSimConfig,
};
use super::controller::Setpoint;
use super::events::{event_message, Px4Event};
use mavlink::dialects::common::*;
use mavlink::MavHeader;
use std::collections::VecDeque;

/// Telemetry stream rates [Hz]; `None` or 0 disables a stream.
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetryRates {
    /// ATTITUDE (PX4: ~100 Hz).
    pub attitude_hz: Option<f64>,
    /// ATTITUDE_QUATERNION (PX4: 50 Hz).
    pub attitude_quaternion_hz: Option<f64>,
    /// LOCAL_POSITION_NED (PX4: 30 Hz).
    pub local_position_hz: Option<f64>,
    /// ODOMETRY (PX4: 30 Hz).
    pub odometry_hz: Option<f64>,
    /// EXTENDED_SYS_STATE (PX4: 5 Hz).
    pub extended_sys_state_hz: Option<f64>,
    /// SYS_STATUS (PX4: 5 Hz).
    pub sys_status_hz: Option<f64>,
    /// HEARTBEAT (PX4: 1 Hz).
    pub heartbeat_hz: Option<f64>,
}

impl Default for TelemetryRates {
    fn default() -> Self {
        Self {
            attitude_hz: Some(100.0),
            attitude_quaternion_hz: Some(50.0),
            local_position_hz: Some(30.0),
            odometry_hz: Some(30.0),
            extended_sys_state_hz: Some(5.0),
            sys_status_hz: Some(5.0),
            heartbeat_hz: Some(1.0),
        }
    }
}

/// Configuration of the simulated PX4 (vehicle + MAVLink side).
#[derive(Debug, Clone, PartialEq)]
pub struct SimPx4Config {
    /// The vehicle: body, controller, commander, noise, physics rate, start pose.
    pub vehicle: VehicleSimConfig,
    /// Telemetry rates.
    pub telemetry: TelemetryRates,
    /// Delay of every outgoing message [s] (link + estimator latency).
    pub latency_s: f64,
    /// Capacity of the outgoing delay queue [messages].
    pub queue_capacity: usize,
    /// Our MAVLink system id (PX4: 1).
    pub system_id: u8,
    /// Our MAVLink component id (PX4 autopilot: 1).
    pub component_id: u8,
    /// Send PX4's EVENT messages (the real PX4 does; off keeps the older message set).
    pub events: bool,
    /// Report "Connection to mission computer lost" (an EVENT) once the heartbeat of the
    /// offboard computer (MAV_TYPE_ONBOARD_CONTROLLER or component 191) has been silent this
    /// long [s]; `None`: never. Real PX4 SITL: 7.0-7.2 s after the last heartbeat.
    pub obc_loss_t_s: Option<f64>,
}

impl SimPx4Config {
    /// The simulated PX4 as the real PX4 SITL of `shared/data/px4_sitl_fly` behaved: the
    /// commander of [`CommanderParams::px4_sitl`], EVENT messages, the mission-computer loss
    /// after 7.0 s. Noise stays off (set `vehicle.noise` for GPS-like wander).
    pub fn px4_sitl() -> Self {
        let mut cfg = Self::default();
        cfg.vehicle.commander = CommanderParams::px4_sitl();
        cfg.events = true;
        cfg.obc_loss_t_s = Some(7.0);
        cfg
    }
}

impl Default for SimPx4Config {
    fn default() -> Self {
        Self {
            vehicle: VehicleSimConfig::default(),
            telemetry: TelemetryRates::default(),
            latency_s: 0.005,
            queue_capacity: 4096,
            system_id: 1,
            component_id: 1,
            events: false,
            obc_loss_t_s: None,
        }
    }
}

/// Counters of what the core saw and did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimPx4Stats {
    /// Messages handed to `handle_message`.
    pub rx_messages: u64,
    /// Setpoints accepted.
    pub rx_setpoints: u64,
    /// Setpoints rejected (wrong frame, FORCE, NaN where valid, wrong target).
    pub rx_setpoints_rejected: u64,
    /// Commands handled (ACKed).
    pub rx_commands: u64,
    /// Messages ignored (not for us or not handled).
    pub rx_ignored: u64,
    /// Frames that failed to decode (counted by the wire adapter).
    pub rx_decode_errors: u64,
    /// Messages released for sending.
    pub tx_messages: u64,
    /// Messages dropped because the delay queue was full.
    pub tx_dropped: u64,
    /// EVENT messages queued for sending.
    pub tx_events: u64,
    /// Heartbeats received from the offboard computer.
    pub rx_obc_heartbeats: u64,
}

#[derive(Debug, Clone, Copy)]
enum Stream {
    Attitude,
    AttitudeQuaternion,
    LocalPosition,
    Odometry,
    ExtendedSysState,
    SysStatus,
    Heartbeat,
}

#[derive(Debug, Clone)]
struct Scheduled {
    stream: Stream,
    period_ticks: u64,
    next_tick: u64,
}

/// The simulated PX4 speaking MAVLink messages (no I/O).
#[derive(Debug, Clone)]
pub struct SimPx4Core {
    cfg: SimPx4Config,
    sim: SimPx4,
    streams: Vec<Scheduled>,
    ticks: u64,
    out: VecDeque<(f64, MavMessage)>,
    stats: SimPx4Stats,
    time_boot_offset_ms: i64,
    event_seq: u16,
    last_obc_hb_s: Option<f64>,
    obc_lost_reported: bool,
}

impl SimPx4Core {
    /// A disarmed vehicle in AUTO_LOITER at the start pose, clock at 0.
    pub fn new(cfg: SimPx4Config) -> Self {
        let sim = SimPx4::new(cfg.vehicle.clone());
        let hz = 1.0 / sim.substep_s();
        let t = &cfg.telemetry;
        let mut streams = Vec::new();
        for (stream, rate) in [
            (Stream::Heartbeat, t.heartbeat_hz),
            (Stream::SysStatus, t.sys_status_hz),
            (Stream::ExtendedSysState, t.extended_sys_state_hz),
            (Stream::LocalPosition, t.local_position_hz),
            (Stream::Odometry, t.odometry_hz),
            (Stream::AttitudeQuaternion, t.attitude_quaternion_hz),
            (Stream::Attitude, t.attitude_hz),
        ] {
            if let Some(r) = rate.filter(|r| *r > 0.0) {
                let period_ticks = ((hz / r).round() as u64).max(1);
                streams.push(Scheduled {
                    stream,
                    period_ticks,
                    next_tick: 0,
                });
            }
        }
        let cap = cfg.queue_capacity.max(16);
        Self {
            sim,
            streams,
            ticks: 0,
            out: VecDeque::with_capacity(cap),
            stats: SimPx4Stats::default(),
            cfg,
            time_boot_offset_ms: 0,
            event_seq: 0,
            last_obc_hb_s: None,
            obc_lost_reported: false,
        }
    }

    /// Shifts the boot time stamped into telemetry (`time_boot_ms`, ODOMETRY `time_usec`) by
    /// `offset_ms` from now on, clamped at 0 (fault injection: a clock jump of the autopilot).
    /// The simulation's own clock is not touched.
    pub fn set_time_boot_offset_ms(&mut self, offset_ms: i64) {
        self.time_boot_offset_ms = offset_ms;
    }

    /// The current telemetry time-stamp offset, ms (0 unless a clock jump is injected).
    pub fn time_boot_offset_ms(&self) -> i64 {
        self.time_boot_offset_ms
    }

    /// Simulated time since boot [s].
    pub fn time_s(&self) -> f64 {
        self.sim.time_s()
    }

    /// The vehicle (truth, estimate, mode, ...).
    pub fn vehicle(&self) -> &SimPx4 {
        &self.sim
    }

    /// The vehicle, mutable (tests: inject disturbances).
    pub fn vehicle_mut(&mut self) -> &mut SimPx4 {
        &mut self.sim
    }

    /// Counters.
    pub fn stats(&self) -> SimPx4Stats {
        self.stats
    }

    /// The wire adapter reports a frame it could not decode.
    pub fn count_decode_error(&mut self) {
        self.stats.rx_decode_errors += 1;
    }

    /// Configuration.
    pub fn config(&self) -> &SimPx4Config {
        &self.cfg
    }

    /// Advances physics by `dt_s`, sampling telemetry at its rates on the simulated clock.
    pub fn step(&mut self, dt_s: f64) {
        let target = self.sim.time_s() + dt_s.max(0.0);
        let h = self.sim.substep_s();
        while (self.ticks as f64 + 0.5) * h <= target {
            self.emit_due_streams();
            self.sim.substep();
            self.ticks += 1;
            self.emit_events();
        }
    }

    /// Simulated time of the last heartbeat from the offboard computer [s].
    pub fn last_obc_heartbeat_s(&self) -> Option<f64> {
        self.last_obc_hb_s
    }

    /// Sends the commander's queued events as EVENT messages (dropped when `events` is off), and
    /// the mission-computer loss when its heartbeat has been silent for `obc_loss_t_s`.
    fn emit_events(&mut self) {
        let now = self.sim.time_s();
        let lost = match (self.cfg.obc_loss_t_s, self.last_obc_hb_s) {
            (Some(t), Some(last)) => !self.obc_lost_reported && now - last > t,
            _ => false,
        };
        if lost {
            self.obc_lost_reported = true;
            self.send_event(Px4Event::MissionComputerLost, now);
        }
        // Fixed-size staging: the commander's queue is bounded, and this runs every substep.
        let mut staged = [None; 8];
        loop {
            let mut n = 0;
            for (slot, ev) in staged.iter_mut().zip(self.sim.drain_events()) {
                *slot = Some(ev);
                n += 1;
            }
            for (t, ev) in staged.iter_mut().take(n).filter_map(Option::take) {
                self.send_event(ev, t);
            }
            if n < staged.len() {
                break;
            }
        }
    }

    fn send_event(&mut self, ev: Px4Event, t_s: f64) {
        if !self.cfg.events {
            return;
        }
        let stamp_ms = (t_s * 1000.0).round() + self.time_boot_offset_ms as f64;
        let t_ms = stamp_ms.clamp(0.0, f64::from(u32::MAX)) as u32;
        for rec in ev.records() {
            let msg = event_message(&rec, t_ms, self.event_seq);
            self.event_seq = self.event_seq.wrapping_add(1);
            self.stats.tx_events += 1;
            self.enqueue(msg);
        }
    }

    fn emit_due_streams(&mut self) {
        for i in 0..self.streams.len() {
            if self.streams[i].next_tick <= self.ticks {
                self.streams[i].next_tick += self.streams[i].period_ticks;
                let msg = self.telemetry(self.streams[i].stream);
                self.enqueue(msg);
            }
        }
    }

    fn enqueue(&mut self, msg: MavMessage) {
        if self.out.len() >= self.cfg.queue_capacity.max(16) {
            self.out.pop_front();
            self.stats.tx_dropped += 1;
        }
        self.out
            .push_back((self.sim.time_s() + self.cfg.latency_s.max(0.0), msg));
    }

    /// Messages whose release time (creation + latency) is ≤ `now_s`, oldest first.
    pub fn due_messages(&mut self, now_s: f64) -> impl Iterator<Item = MavMessage> + '_ {
        std::iter::from_fn(move || {
            if self.out.front().is_some_and(|(t, _)| *t <= now_s + 1e-12) {
                self.stats.tx_messages += 1;
                self.out.pop_front().map(|(_, m)| m)
            } else {
                None
            }
        })
    }

    /// Handles one received message; `now_s` is its arrival time on the simulated clock.
    pub fn handle_message(&mut self, msg: &MavMessage, header: &MavHeader, now_s: f64) {
        self.stats.rx_messages += 1;
        let sys = self.cfg.system_id;
        let for_us = |t: u8| t == 0 || t == sys;
        match msg {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) if for_us(d.target_system) => {
                match setpoint_from_mavlink(d) {
                    Some(sp) => {
                        self.stats.rx_setpoints += 1;
                        self.sim.offboard_setpoint(sp, now_s);
                    }
                    None => self.stats.rx_setpoints_rejected += 1,
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(_) => self.stats.rx_setpoints_rejected += 1,
            MavMessage::COMMAND_LONG(d) if for_us(d.target_system) => {
                let p = [d.param1, d.param2, d.param3, d.param4];
                self.command(d.command, p, header, now_s);
            }
            MavMessage::COMMAND_INT(d) if for_us(d.target_system) => {
                let p = [d.param1, d.param2, d.param3, d.param4];
                self.command(d.command, p, header, now_s);
            }
            MavMessage::HEARTBEAT(d)
                if d.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER
                    || header.component_id == 191 =>
            {
                self.stats.rx_obc_heartbeats += 1;
                if self.last_obc_hb_s.is_none() {
                    // PX4 sends its arming-check report when the partner shows up (7.744 s
                    // in sigint_midflight, 28 ms after the first heartbeat of the stack).
                    self.send_event(
                        Px4Event::ArmingCheckReport {
                            offboard_lost: false,
                        },
                        now_s,
                    );
                }
                self.last_obc_hb_s = Some(now_s);
                self.obc_lost_reported = false;
            }
            _ => self.stats.rx_ignored += 1,
        }
    }

    fn command(&mut self, command: MavCmd, p: [f32; 4], header: &MavHeader, now_s: f64) {
        self.stats.rx_commands += 1;
        let outcome = match command {
            MavCmd::MAV_CMD_DO_SET_MODE => {
                if (p[0] as u32) & 1 == 0 {
                    CommandOutcome::Unsupported
                } else {
                    self.sim.command_set_mode(p[1] as u8, p[2] as u8, now_s)
                }
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let force = (p[1] - 21196.0).abs() < 0.5;
                self.sim.command_arm(p[0] > 0.5, force, now_s)
            }
            MavCmd::MAV_CMD_NAV_LAND => self.sim.command_land(),
            _ => CommandOutcome::Unsupported,
        };
        let result = match outcome {
            CommandOutcome::Accepted => MavResult::MAV_RESULT_ACCEPTED,
            CommandOutcome::TemporarilyRejected => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            CommandOutcome::Denied => MavResult::MAV_RESULT_DENIED,
            CommandOutcome::Unsupported => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: header.system_id as u8,
            target_component: header.component_id,
        });
        self.enqueue(ack);
    }

    fn telemetry(&self, stream: Stream) -> MavMessage {
        let s = &self.sim;
        let truth = s.truth();
        let stamp_ms = (s.time_s() * 1000.0).round() + self.time_boot_offset_ms as f64;
        let t_ms = stamp_ms.clamp(0.0, f64::from(u32::MAX)) as u32;
        let q = truth.q_ned_frd;
        let w = truth.w_frd_radps;
        let (roll, pitch, yaw) = q.euler_angles();
        let p = s.est_p_ned_m();
        let v = s.est_v_ned_mps();
        match stream {
            Stream::Heartbeat => {
                // As the real heartbeats: OFFBOARD 17 / 145 (armed), AUTO_* 29 / 157.
                let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
                if s.mode() != NavMode::Offboard {
                    base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
                        | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED;
                }
                if s.armed() {
                    base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
                }
                MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: s.mode().custom_mode(),
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                    base_mode: base,
                    system_status: match s.system_status(s.time_s()) {
                        SystemStatus::Uninit => MavState::MAV_STATE_UNINIT,
                        SystemStatus::Standby => MavState::MAV_STATE_STANDBY,
                        SystemStatus::Active => MavState::MAV_STATE_ACTIVE,
                        SystemStatus::Critical => MavState::MAV_STATE_CRITICAL,
                    },
                    mavlink_version: 3,
                })
            }
            Stream::SysStatus => {
                let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS;
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: sensors,
                    load: 200,
                    voltage_battery: 16_200,
                    current_battery: -1,
                    battery_remaining: 100,
                    ..SYS_STATUS_DATA::default()
                })
            }
            Stream::ExtendedSysState => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                landed_state: match s.landed_state() {
                    LandedState::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                    LandedState::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                    LandedState::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
                    LandedState::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
                },
            }),
            Stream::LocalPosition => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t_ms,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                vx: v.x as f32,
                vy: v.y as f32,
                vz: v.z as f32,
            }),
            Stream::Odometry => {
                let v_body = q.inverse() * v;
                let nc = &self.cfg.vehicle.noise;
                let mut pose_cov = [0.0f32; 21];
                let mut vel_cov = [0.0f32; 21];
                // Upper-triangle diagonal indices of a 6x6 matrix.
                for (k, idx) in [0usize, 6, 11, 15, 18, 20].into_iter().enumerate() {
                    pose_cov[idx] = if k < 3 {
                        (nc.pos_sigma_m[k] * nc.pos_sigma_m[k]).max(1e-4) as f32
                    } else {
                        1e-4
                    };
                    vel_cov[idx] = if k < 3 {
                        (nc.vel_sigma_mps[k] * nc.vel_sigma_mps[k]).max(1e-4) as f32
                    } else {
                        1e-4
                    };
                }
                MavMessage::ODOMETRY(ODOMETRY_DATA {
                    time_usec: ((s.time_s() * 1e6).round()
                        + self.time_boot_offset_ms as f64 * 1000.0)
                        .max(0.0) as u64,
                    x: p.x as f32,
                    y: p.y as f32,
                    z: p.z as f32,
                    q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                    vx: v_body.x as f32,
                    vy: v_body.y as f32,
                    vz: v_body.z as f32,
                    rollspeed: w.x as f32,
                    pitchspeed: w.y as f32,
                    yawspeed: w.z as f32,
                    pose_covariance: pose_cov,
                    velocity_covariance: vel_cov,
                    frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                    child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                    reset_counter: 0,
                    estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_GPS_INS,
                    quality: 100,
                })
            }
            Stream::AttitudeQuaternion => {
                MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: t_ms,
                    q1: q.w as f32,
                    q2: q.i as f32,
                    q3: q.j as f32,
                    q4: q.k as f32,
                    rollspeed: w.x as f32,
                    pitchspeed: w.y as f32,
                    yawspeed: w.z as f32,
                    repr_offset_q: [0.0; 4],
                })
            }
            Stream::Attitude => MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: t_ms,
                roll: roll as f32,
                pitch: pitch as f32,
                yaw: yaw as f32,
                rollspeed: w.x as f32,
                pitchspeed: w.y as f32,
                yawspeed: w.z as f32,
            }),
        }
    }
}

/// PX4's reading of SET_POSITION_TARGET_LOCAL_NED: ignore bits -> `None`; `None` for the whole
/// message when the frame is not MAV_FRAME_LOCAL_NED, FORCE is set, or a used field is not finite.
pub fn setpoint_from_mavlink(d: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Option<Setpoint> {
    if d.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
        return None;
    }
    let m = d.type_mask.bits();
    if m & 512 != 0 {
        return None;
    }
    let pick = |bit: u16, v: f32| -> Result<Option<f64>, ()> {
        if m & bit != 0 {
            Ok(None)
        } else if v.is_finite() {
            Ok(Some(v as f64))
        } else {
            Err(())
        }
    };
    let sp = (|| -> Result<Setpoint, ()> {
        Ok(Setpoint {
            p_ned_m: [pick(1, d.x)?, pick(2, d.y)?, pick(4, d.z)?],
            v_ned_mps: [pick(8, d.vx)?, pick(16, d.vy)?, pick(32, d.vz)?],
            a_ned_mps2: [pick(64, d.afx)?, pick(128, d.afy)?, pick(256, d.afz)?],
            yaw_rad: pick(1024, d.yaw)?,
            yaw_rate_radps: pick(2048, d.yaw_rate)?,
        })
    })()
    .ok()?;
    let any = sp
        .p_ned_m
        .iter()
        .chain(sp.v_ned_mps.iter())
        .chain(sp.a_ned_mps2.iter())
        .any(Option::is_some);
    any.then_some(sp)
}
