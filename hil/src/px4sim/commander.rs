//! Arming, modes, OFFBOARD admission, take-off state machine and failsafes of the simulated PX4.
//!
//! ## Overview
//! [`SimPx4`] is the whole vehicle without MAVLink: rigid body, estimate noise, controller and
//! this commander, stepped on a simulated clock. The commander follows PX4's rules:
//! OFFBOARD is granted only after a setpoint stream of more than `offboard_min_stream_s` at more
//! than 2 Hz; when the stream stops for `of_loss_t_s` (COM_OF_LOSS_T) the vehicle leaves OFFBOARD
//! into AUTO_LOITER and holds position; arming spools up (COM_SPOOLUP_TIME), then the take-off
//! ramps the climb-speed limit from the value that gives zero thrust to MPC_TKO_SPEED over
//! MPC_TKO_RAMP_T; AUTO_LAND descends at MPC_LAND_SPEED and disarms COM_DISARM_LAND after the
//! landing is detected.
//!
//! [`CommanderParams::px4_sitl`] adds what the real PX4 SITL did in the flights of
//! `shared/data/px4_sitl_fly` (see docs/px4sim.md, "Behaviours taken from real PX4 flights"):
//! pre-arm checks failing for the first 3.6 s after boot, the offboard-loss failsafe going to
//! AUTO_RTL ([`super::rtl`]) instead of holding, the mode falling back to the last mode the user
//! selected after the landing disarm, and PX4's EVENTs ([`Px4Event`]) for take-off, landing,
//! failsafe and RTL, queued for the MAVLink side ([`SimPx4::drain_events`]).

use super::controller::{ControlInput, Controller, ControllerParams, CycleLimits, Setpoint};
use super::dynamics::{Actuation, Quadrotor, RigidBodyState, VehicleParams};
use super::events::Px4Event;
use super::noise::{EstimateNoise, NoiseConfig};
use super::rtl::{Rtl, RtlParams, RtlPhase};
use nalgebra::Vector3;
use std::collections::VecDeque;

/// Capacity of the commander's event queue (drop-oldest when full).
const EVENT_QUEUE: usize = 32;

/// What the offboard-loss failsafe does (PX4's COM_OBL_RC_ACT, without RC).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OffboardLossAction {
    /// Hold position in AUTO_LOITER (the sim's model before the real flights).
    Hold,
    /// AUTO_RTL: climb to the return altitude, fly home, land, disarm (the real PX4 SITL).
    Rtl,
}

/// System state as in HEARTBEAT `system_status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SystemStatus {
    /// MAV_STATE_UNINIT (0): disarmed and the pre-arm checks do not pass.
    Uninit,
    /// MAV_STATE_STANDBY (3): disarmed, ready to arm.
    Standby,
    /// MAV_STATE_ACTIVE (4): armed.
    Active,
    /// MAV_STATE_CRITICAL (5): armed, in a failsafe.
    Critical,
}

/// Commander parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct CommanderParams {
    /// COM_OF_LOSS_T: setpoint silence after which OFFBOARD is left [s].
    pub of_loss_t_s: f64,
    /// Stream length required before OFFBOARD is granted [s].
    pub offboard_min_stream_s: f64,
    /// Largest gap that still counts as a stream (2 Hz) [s].
    pub offboard_max_gap_s: f64,
    /// Time on the ground before a landing is detected [s].
    pub land_detect_s: f64,
    /// COM_DISARM_LAND: disarm this long after a detected landing [s].
    pub disarm_land_s: f64,
    /// COM_DISARM_PRFLT: disarm when armed this long without taking off [s].
    pub disarm_preflight_s: f64,
    /// What the offboard-loss failsafe does.
    pub offboard_loss_action: OffboardLossAction,
    /// AUTO_RTL parameters.
    pub rtl: RtlParams,
    /// Boot time after which the pre-arm checks pass [s] (`None`: ready at boot, and the status
    /// is never UNINIT). With `Some`, arming before is TEMPORARILY_REJECTED, and the status is
    /// UNINIT while disarmed and not ready (also in OFFBOARD without a setpoint stream).
    pub preflight_ready_s: Option<f64>,
    /// After the landing disarm, fall back to the mode the user selected last (PX4: OFFBOARD
    /// after an RTL or LAND that ended an offboard flight) instead of AUTO_LOITER.
    pub disarm_to_user_mode: bool,
    /// Home altitude AMSL [m], for the RTL event (SIH's default location: 489.4 m).
    pub home_amsl_m: f64,
}

impl CommanderParams {
    /// What the real PX4 SITL did in the flights of `shared/data/px4_sitl_fly` (parameters from
    /// their `px4.ulg`): pre-arm ready 3.6 s after boot ("Ready for takeoff!" at 3.592-3.808 s in
    /// all four logs), offboard loss -> AUTO_RTL, OFFBOARD again after the landing disarm, the
    /// landing detected 2 s after touchdown (1.7 s in nominal_pass_unseen_sign, 3.1 s in
    /// sigint_midflight: `vehicle_local_position` at rest vs `vehicle_land_detected.landed`).
    pub fn px4_sitl() -> Self {
        Self {
            land_detect_s: 2.0,
            offboard_loss_action: OffboardLossAction::Rtl,
            preflight_ready_s: Some(3.6),
            disarm_to_user_mode: true,
            ..Self::default()
        }
    }
}

impl Default for CommanderParams {
    fn default() -> Self {
        Self {
            of_loss_t_s: 1.0,
            offboard_min_stream_s: 1.0,
            offboard_max_gap_s: 0.5,
            land_detect_s: 1.0,
            disarm_land_s: 2.0,
            disarm_preflight_s: 10.0,
            offboard_loss_action: OffboardLossAction::Hold,
            rtl: RtlParams::default(),
            preflight_ready_s: None,
            disarm_to_user_mode: false,
            home_amsl_m: 489.4,
        }
    }
}

/// PX4 navigation modes the simulation knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavMode {
    /// AUTO_LOITER (hold): main mode 4, sub mode 3. The mode at boot and after the failsafe.
    AutoLoiter,
    /// OFFBOARD: main mode 6.
    Offboard,
    /// AUTO_LAND: main mode 4, sub mode 6.
    AutoLand,
    /// AUTO_RTL: main mode 4, sub mode 5 (84148224 in the real heartbeat).
    AutoRtl,
}

impl NavMode {
    /// HEARTBEAT `custom_mode`: main mode in byte 2, sub mode in byte 3.
    pub fn custom_mode(self) -> u32 {
        match self {
            NavMode::AutoLoiter => 0x0304_0000,
            NavMode::Offboard => 0x0006_0000,
            NavMode::AutoLand => 0x0604_0000,
            NavMode::AutoRtl => 0x0504_0000,
        }
    }
}

/// Take-off state machine (PX4 `TakeoffState`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TakeoffState {
    /// Motors off.
    Disarmed,
    /// Armed, motors spooling up.
    Spoolup,
    /// Armed on the ground, waiting for a setpoint above.
    ReadyForTakeoff,
    /// Climb-speed limit ramping up.
    Rampup,
    /// Flying.
    Flight,
}

/// MAVLink-independent outcome of a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandOutcome {
    /// Done (MAV_RESULT_ACCEPTED).
    Accepted,
    /// Not now, maybe later (MAV_RESULT_TEMPORARILY_REJECTED).
    TemporarilyRejected,
    /// Refused (MAV_RESULT_DENIED).
    Denied,
    /// Not implemented (MAV_RESULT_UNSUPPORTED).
    Unsupported,
}

/// Landed state as in EXTENDED_SYS_STATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandedState {
    /// On the ground.
    OnGround,
    /// Taking off.
    Takeoff,
    /// Flying.
    InAir,
    /// Landing.
    Landing,
}

/// Whole configuration of the vehicle simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSimConfig {
    /// Rigid body.
    pub vehicle: VehicleParams,
    /// Controller.
    pub controller: ControllerParams,
    /// Commander.
    pub commander: CommanderParams,
    /// Estimate noise.
    pub noise: NoiseConfig,
    /// Physics and control rate [Hz] (fixed substep 1/physics_hz).
    pub physics_hz: f64,
    /// Start position NED [m] (z = 0 on the ground).
    pub start_p_ned_m: [f64; 3],
    /// Start yaw [rad].
    pub start_yaw_rad: f64,
}

impl Default for VehicleSimConfig {
    fn default() -> Self {
        Self {
            vehicle: VehicleParams::default(),
            controller: ControllerParams::default(),
            commander: CommanderParams::default(),
            noise: NoiseConfig::default(),
            physics_hz: 500.0,
            start_p_ned_m: [0.0; 3],
            start_yaw_rad: 0.0,
        }
    }
}

/// The simulated vehicle: body + estimate + controller + commander on a simulated clock.
#[derive(Debug, Clone)]
pub struct SimPx4 {
    cfg: VehicleSimConfig,
    quad: Quadrotor,
    ctl: Controller,
    noise: EstimateNoise,
    h_s: f64,
    ticks: u64,
    t_target_s: f64,
    mode: NavMode,
    armed: bool,
    takeoff: TakeoffState,
    t_armed_s: f64,
    ramp_progress: f64,
    offboard_sp: Option<Setpoint>,
    hold_sp: Setpoint,
    land_sp: Setpoint,
    last_sp_s: Option<f64>,
    stream_start_s: Option<f64>,
    ground_since_s: Option<f64>,
    landed_at_s: Option<f64>,
    est_p: Vector3<f64>,
    est_v: Vector3<f64>,
    failsafe_count: u32,
    last_failsafe_s: Option<f64>,
    sp_interval_ema_s: Option<f64>,
    last_cmd: Actuation,
    rtl: Option<Rtl>,
    home: Vector3<f64>,
    in_failsafe: bool,
    user_mode: NavMode,
    airborne: bool,
    events: VecDeque<(f64, Px4Event)>,
    events_dropped: u64,
}

impl SimPx4 {
    /// A vehicle at rest at the start pose, disarmed, in AUTO_LOITER.
    pub fn new(cfg: VehicleSimConfig) -> Self {
        let mut quad = Quadrotor::new(cfg.vehicle.clone());
        let p0 = Vector3::from(cfg.start_p_ned_m);
        quad.state = RigidBodyState::at_rest(p0, cfg.start_yaw_rad);
        let noise = EstimateNoise::new(&cfg.noise);
        let (np, nv) = noise.current();
        let h_s = 1.0 / cfg.physics_hz.clamp(50.0, 5000.0);
        let hold = Setpoint::hold(quad.state.p_ned_m, cfg.start_yaw_rad);
        Self {
            ctl: Controller::new(cfg.controller.clone()),
            est_p: quad.state.p_ned_m + np,
            est_v: quad.state.v_ned_mps + nv,
            quad,
            noise,
            h_s,
            ticks: 0,
            t_target_s: 0.0,
            mode: NavMode::AutoLoiter,
            armed: false,
            takeoff: TakeoffState::Disarmed,
            t_armed_s: 0.0,
            ramp_progress: 0.0,
            offboard_sp: None,
            hold_sp: hold,
            land_sp: hold,
            last_sp_s: None,
            stream_start_s: None,
            ground_since_s: None,
            landed_at_s: None,
            failsafe_count: 0,
            last_failsafe_s: None,
            sp_interval_ema_s: None,
            last_cmd: Actuation::off(),
            rtl: None,
            home: p0,
            in_failsafe: false,
            user_mode: NavMode::AutoLoiter,
            airborne: false,
            events: VecDeque::with_capacity(EVENT_QUEUE),
            events_dropped: 0,
            cfg,
        }
    }

    /// Simulated time since boot [s].
    pub fn time_s(&self) -> f64 {
        self.ticks as f64 * self.h_s
    }

    /// The physics substep [s].
    pub fn substep_s(&self) -> f64 {
        self.h_s
    }

    /// Ground truth of the rigid body.
    pub fn truth(&self) -> &RigidBodyState {
        &self.quad.state
    }

    /// Position estimate NED [m] (truth + Gauss–Markov wander).
    pub fn est_p_ned_m(&self) -> Vector3<f64> {
        self.est_p
    }

    /// Velocity estimate NED [m/s].
    pub fn est_v_ned_mps(&self) -> Vector3<f64> {
        self.est_v
    }

    /// Current navigation mode.
    pub fn mode(&self) -> NavMode {
        self.mode
    }

    /// Armed or not.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Take-off state.
    pub fn takeoff_state(&self) -> TakeoffState {
        self.takeoff
    }

    /// How many times the offboard-loss failsafe fired.
    pub fn failsafe_count(&self) -> u32 {
        self.failsafe_count
    }

    /// Simulated time of the last offboard-loss failsafe [s].
    pub fn last_failsafe_s(&self) -> Option<f64> {
        self.last_failsafe_s
    }

    /// Rate of the current setpoint stream [Hz] (moving average of the intervals; `None` before
    /// two setpoints of one stream, or once the stream is older than COM_OF_LOSS_T at `now_s`).
    pub fn setpoint_rate_hz(&self, now_s: f64) -> Option<f64> {
        let fresh = self
            .last_sp_s
            .is_some_and(|l| now_s - l <= self.cfg.commander.of_loss_t_s);
        self.sp_interval_ema_s
            .filter(|e| fresh && *e > 0.0)
            .map(|e| 1.0 / e)
    }

    /// Arrival time of the last accepted setpoint [s].
    pub fn last_setpoint_s(&self) -> Option<f64> {
        self.last_sp_s
    }

    /// The last motor command.
    pub fn last_actuation(&self) -> &Actuation {
        &self.last_cmd
    }

    /// Landed state for EXTENDED_SYS_STATE.
    pub fn landed_state(&self) -> LandedState {
        match (self.armed, self.takeoff) {
            (false, _) => LandedState::OnGround,
            (true, TakeoffState::Rampup) => LandedState::Takeoff,
            (true, TakeoffState::Flight) if self.mode == NavMode::AutoLand => LandedState::Landing,
            (true, TakeoffState::Flight) if self.rtl_phase() == Some(RtlPhase::Land) => {
                LandedState::Landing
            }
            (true, TakeoffState::Flight) => LandedState::InAir,
            (true, _) => LandedState::OnGround,
        }
    }

    /// The phase of the return while in AUTO_RTL.
    pub fn rtl_phase(&self) -> Option<RtlPhase> {
        self.rtl
            .as_ref()
            .filter(|_| self.mode == NavMode::AutoRtl)
            .map(Rtl::phase)
    }

    /// The return in progress (home, return height), while in AUTO_RTL.
    pub fn rtl(&self) -> Option<&Rtl> {
        self.rtl.as_ref().filter(|_| self.mode == NavMode::AutoRtl)
    }

    /// Home NED [m]: the start pose, then where the vehicle armed, then where it took off.
    pub fn home_ned_m(&self) -> Vector3<f64> {
        self.home
    }

    /// Whether a failsafe is active (cleared by a mode the user selects, or by disarming).
    pub fn in_failsafe(&self) -> bool {
        self.in_failsafe
    }

    /// Whether the pre-arm checks pass at `now_s` (boot time over; OFFBOARD needs its stream).
    pub fn prearm_ok(&self, now_s: f64) -> bool {
        let booted = self
            .cfg
            .commander
            .preflight_ready_s
            .is_none_or(|t| now_s >= t);
        booted && (self.mode != NavMode::Offboard || self.offboard_signal_ok(now_s))
    }

    /// HEARTBEAT `system_status` at `now_s`.
    pub fn system_status(&self, now_s: f64) -> SystemStatus {
        match (self.armed, self.in_failsafe) {
            (true, true) => SystemStatus::Critical,
            (true, false) => SystemStatus::Active,
            (false, _) if self.cfg.commander.preflight_ready_s.is_none() => SystemStatus::Standby,
            (false, _) if self.prearm_ok(now_s) => SystemStatus::Standby,
            (false, _) => SystemStatus::Uninit,
        }
    }

    /// Takes the events queued since the last call, oldest first, with their simulated time [s].
    pub fn drain_events(&mut self) -> impl Iterator<Item = (f64, Px4Event)> + '_ {
        self.events.drain(..)
    }

    /// Events lost because the queue was full.
    pub fn events_dropped(&self) -> u64 {
        self.events_dropped
    }

    fn push_event(&mut self, ev: Px4Event) {
        if self.events.len() >= EVENT_QUEUE {
            self.events.pop_front();
            self.events_dropped += 1;
        }
        let now = self.time_s();
        self.events.push_back((now, ev));
    }

    /// True while the setpoint stream is good enough for OFFBOARD (> min stream, gaps ≤ 0.5 s).
    pub fn offboard_signal_ok(&self, now_s: f64) -> bool {
        let c = &self.cfg.commander;
        match (self.last_sp_s, self.stream_start_s) {
            (Some(last), Some(start)) => {
                now_s - last <= c.offboard_max_gap_s.min(c.of_loss_t_s)
                    && last - start >= c.offboard_min_stream_s
            }
            _ => false,
        }
    }

    /// An OFFBOARD setpoint arrived at `now_s`.
    pub fn offboard_setpoint(&mut self, sp: Setpoint, now_s: f64) {
        let gap_ok = self
            .last_sp_s
            .is_some_and(|l| now_s - l <= self.cfg.commander.offboard_max_gap_s);
        if gap_ok {
            if let Some(l) = self.last_sp_s {
                let dt = (now_s - l).max(0.0);
                let ema = self.sp_interval_ema_s.map_or(dt, |e| e + 0.1 * (dt - e));
                self.sp_interval_ema_s = Some(ema);
            }
        } else {
            self.stream_start_s = Some(now_s);
            self.sp_interval_ema_s = None;
        }
        self.last_sp_s = Some(now_s);
        self.offboard_sp = Some(sp);
    }

    /// MAV_CMD_DO_SET_MODE with PX4 main/sub mode.
    pub fn command_set_mode(&mut self, main_mode: u8, sub_mode: u8, now_s: f64) -> CommandOutcome {
        match (main_mode, sub_mode) {
            (6, _) => {
                if self.offboard_signal_ok(now_s) {
                    self.mode = NavMode::Offboard;
                    self.user_mode = NavMode::Offboard;
                    self.in_failsafe = false;
                    CommandOutcome::Accepted
                } else {
                    CommandOutcome::TemporarilyRejected
                }
            }
            (4, 3) => {
                self.enter_hold();
                self.user_mode = NavMode::AutoLoiter;
                self.in_failsafe = false;
                CommandOutcome::Accepted
            }
            (4, 5) if self.armed => {
                self.enter_rtl();
                CommandOutcome::Accepted
            }
            (4, 5) => CommandOutcome::Denied,
            (4, 6) => self.command_land(),
            _ => CommandOutcome::Unsupported,
        }
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM.
    pub fn command_arm(&mut self, arm: bool, force: bool, now_s: f64) -> CommandOutcome {
        if arm {
            if self.armed {
                return CommandOutcome::Accepted;
            }
            let booting = self
                .cfg
                .commander
                .preflight_ready_s
                .is_some_and(|t| now_s < t);
            if booting && !force {
                return CommandOutcome::TemporarilyRejected;
            }
            let ok = match self.mode {
                NavMode::Offboard => self.offboard_signal_ok(now_s),
                NavMode::AutoLoiter => true,
                NavMode::AutoLand | NavMode::AutoRtl => false,
            };
            if !ok && !force {
                return CommandOutcome::Denied;
            }
            self.armed = true;
            self.takeoff = TakeoffState::Spoolup;
            self.t_armed_s = now_s;
            self.home = self.est_p;
            self.ctl.reset();
            self.push_event(Px4Event::ArmedByExternalCommand);
            CommandOutcome::Accepted
        } else {
            let on_ground = matches!(
                self.takeoff,
                TakeoffState::Spoolup | TakeoffState::ReadyForTakeoff | TakeoffState::Disarmed
            ) || self.quad.state.on_ground;
            if !on_ground && !force {
                return CommandOutcome::Denied;
            }
            self.disarm();
            CommandOutcome::Accepted
        }
    }

    /// MAV_CMD_NAV_LAND: descend where we are, disarm after landing.
    pub fn command_land(&mut self) -> CommandOutcome {
        if !self.armed {
            return CommandOutcome::Denied;
        }
        let yaw = self.quad.state.yaw_rad();
        self.land_sp = Setpoint {
            p_ned_m: [Some(self.est_p.x), Some(self.est_p.y), None],
            v_ned_mps: [None, None, Some(self.cfg.controller.land_speed_mps)],
            yaw_rad: Some(yaw),
            ..Setpoint::default()
        };
        self.mode = NavMode::AutoLand;
        self.push_event(Px4Event::LandingAtCurrentPosition);
        CommandOutcome::Accepted
    }

    fn disarm(&mut self) {
        self.armed = false;
        self.takeoff = TakeoffState::Disarmed;
        self.landed_at_s = None;
        self.in_failsafe = false;
        self.airborne = false;
        self.rtl = None;
        self.ctl.reset();
    }

    fn enter_rtl(&mut self) {
        let yaw = self.quad.state.yaw_rad();
        let rtl = Rtl::start(&self.cfg.commander.rtl, self.home, self.est_p, yaw);
        self.push_event(Px4Event::RtlReturnAt {
            return_amsl_m: self.cfg.commander.home_amsl_m + rtl.return_height_m(),
            above_destination_m: rtl.return_height_m(),
        });
        if rtl.phase() == RtlPhase::Land {
            self.push_event(Px4Event::RtlLandAtDestination);
        }
        self.rtl = Some(rtl);
        self.mode = NavMode::AutoRtl;
    }

    fn enter_hold(&mut self) {
        let yaw = self.quad.state.yaw_rad();
        self.hold_sp = Setpoint::hold(self.est_p, yaw);
        self.mode = NavMode::AutoLoiter;
    }

    /// Advances the simulation by `dt_s` in fixed substeps (the clock advances in whole substeps;
    /// a remainder carries over to the next call).
    pub fn step(&mut self, dt_s: f64) {
        self.t_target_s += dt_s.max(0.0);
        while (self.ticks as f64 + 0.5) * self.h_s <= self.t_target_s {
            self.substep();
        }
    }

    fn rtl_setpoint(&mut self, h: f64) -> Setpoint {
        let land_speed = self.cfg.controller.land_speed_mps;
        let Some(rtl) = self.rtl.as_mut() else {
            return self.hold_sp;
        };
        let (sp, changed) = rtl.update(&self.cfg.commander.rtl, self.est_p, land_speed, h);
        if changed == Some(RtlPhase::Land) {
            self.push_event(Px4Event::RtlLandAtDestination);
        }
        sp
    }

    /// One fixed physics/control substep.
    pub fn substep(&mut self) {
        let h = self.h_s;
        let now = self.time_s();
        let c = self.cfg.commander.clone();
        // Offboard-loss failsafe.
        if self.mode == NavMode::Offboard && self.armed {
            let lost = self.last_sp_s.is_none_or(|l| now - l > c.of_loss_t_s);
            if lost {
                self.failsafe_count += 1;
                self.last_failsafe_s = Some(now);
                match c.offboard_loss_action {
                    OffboardLossAction::Hold => self.enter_hold(),
                    OffboardLossAction::Rtl => {
                        self.in_failsafe = true;
                        self.push_event(Px4Event::ArmingCheckReport {
                            offboard_lost: true,
                        });
                        self.push_event(Px4Event::FailsafeRtl);
                        self.enter_rtl();
                    }
                }
            }
        }
        let sp = match self.mode {
            NavMode::Offboard => self.offboard_sp.unwrap_or(self.hold_sp),
            NavMode::AutoLoiter => self.hold_sp,
            NavMode::AutoLand => self.land_sp,
            NavMode::AutoRtl => self.rtl_setpoint(h),
        };
        let cp = &self.cfg.controller;
        let z_now = self.est_p.z;
        let wants_up = sp.p_ned_m[2].is_some_and(|z| z < z_now - 0.2)
            || sp.v_ned_mps[2].is_some_and(|v| v < -0.1);
        let mut lim = CycleLimits {
            vz_up_max_mps: cp.z_vel_max_up_mps,
            thr_min: 0.0,
        };
        let mut motors_idle = false;
        match self.takeoff {
            TakeoffState::Disarmed => motors_idle = true,
            TakeoffState::Spoolup => {
                motors_idle = true;
                if now - self.t_armed_s >= cp.spoolup_t_s {
                    self.takeoff = TakeoffState::ReadyForTakeoff;
                }
            }
            TakeoffState::ReadyForTakeoff => {
                motors_idle = true;
                if wants_up && self.mode != NavMode::AutoLand {
                    self.takeoff = TakeoffState::Rampup;
                    self.ramp_progress = 0.0;
                    self.ctl.reset();
                } else if now - self.t_armed_s > c.disarm_preflight_s && self.landed_at_s.is_none()
                {
                    self.disarm();
                }
            }
            TakeoffState::Rampup => {
                let vz_init = cp
                    .tko_ramp_vz_init_mps
                    .unwrap_or(-super::dynamics::GRAVITY_MPS2 / cp.z_vel_p.max(0.1));
                self.ramp_progress = (self.ramp_progress + h / cp.tko_ramp_t_s.max(h)).min(1.0);
                lim.vz_up_max_mps = vz_init + (cp.tko_speed_mps - vz_init) * self.ramp_progress;
                if self.ramp_progress >= 1.0 {
                    self.takeoff = TakeoffState::Flight;
                }
            }
            TakeoffState::Flight => lim.thr_min = cp.thr_min,
        }
        // Take-off detection: the first lift-off after arming (PX4: "Takeoff detected"; home is
        // set again there).
        if self.armed
            && !self.airborne
            && matches!(self.takeoff, TakeoffState::Rampup | TakeoffState::Flight)
            && !self.quad.state.on_ground
        {
            self.airborne = true;
            self.home = self.est_p;
            self.push_event(Px4Event::TakeoffDetected);
        }
        // Land detection (in flight only): on the ground long enough.
        if self.takeoff == TakeoffState::Flight {
            if self.quad.state.on_ground {
                let since = *self.ground_since_s.get_or_insert(now);
                if now - since >= c.land_detect_s {
                    self.takeoff = TakeoffState::ReadyForTakeoff;
                    self.landed_at_s = Some(now);
                    self.ground_since_s = None;
                    motors_idle = true;
                    self.push_event(Px4Event::LandingDetected);
                }
            } else {
                self.ground_since_s = None;
            }
        }
        if let Some(landed) = self.landed_at_s {
            if self.armed
                && self.takeoff == TakeoffState::ReadyForTakeoff
                && now - landed >= c.disarm_land_s
            {
                self.disarm();
                self.enter_hold();
                if c.disarm_to_user_mode {
                    self.mode = self.user_mode;
                }
                self.push_event(Px4Event::DisarmedByLanding);
            }
        }
        let cmd = if motors_idle || !self.armed {
            self.ctl.reset();
            Actuation::off()
        } else {
            let input = ControlInput {
                p_ned_m: self.est_p,
                v_ned_mps: self.est_v,
                q_ned_frd: self.quad.state.q_ned_frd,
                w_frd_radps: self.quad.state.w_frd_radps,
            };
            self.ctl.update(&self.cfg.vehicle, &input, &sp, &lim, h)
        };
        self.quad.step(&cmd, h);
        self.last_cmd = cmd;
        let (np, nv) = self.noise.step(h);
        self.est_p = self.quad.state.p_ned_m + np;
        self.est_v = self.quad.state.v_ned_mps + nv;
        self.ticks += 1;
    }
}
