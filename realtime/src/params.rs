//! From the deployment [`Config`] to each component's parameters.
//!
//! ## Why one place
//! The deployment file is validated once (`config.rs`); this module is the only place that knows
//! which key feeds which component, so a renamed key breaks one function, not five.

use crate::config::Config;
use crate::executive::ExecutiveParams;
use crate::failsafe::FailsafeConfig;
use crate::mission::MissionParams;
use firmware_io::time::s_to_ns;
use firmware_io::{LinkConfig, LinkError, OffboardConfig, SigningSetup};
use planner::map::MapConfig;
use planner::{PlannerParams, Vec3};

/// Tick period of `[loop].rate_hz`, ns.
pub fn tick_period_ns(cfg: &Config) -> u64 {
    s_to_ns(1.0 / cfg.loop_.rate_hz)
}

/// `[loop].spin_guard_us` in ns (absent: 0, plain sleeps).
pub fn spin_guard_ns(cfg: &Config) -> u64 {
    (cfg.loop_.spin_guard_us.unwrap_or(0.0) * 1000.0) as u64
}

/// The executive's parameters: `[loop]` (rate, replan cadence and budget), `[planner]` (limits of
/// the mission's own motions and of braking) and the mission.
pub fn executive_params(cfg: &Config, mission: MissionParams) -> ExecutiveParams {
    ExecutiveParams {
        tick_period_ns: tick_period_ns(cfg),
        replan_every_ticks: cfg.loop_.replan_every_ticks.max(1),
        replan_budget_ns: s_to_ns(cfg.loop_.replan_budget_ms * 1e-3),
        v_max_mps: cfg.planner.v_max_mps,
        a_max_mps2: cfg.planner.a_max_mps2,
        track_reset_m: 1.0,
        yaw_follow_speed_mps: 0.5,
        mission: MissionParams {
            fence_max_altitude_m: cfg
                .failsafe
                .fence_max_altitude_m
                .unwrap_or(mission.fence_max_altitude_m),
            fence_min_altitude_m: cfg
                .failsafe
                .fence_min_altitude_m
                .unwrap_or(mission.fence_min_altitude_m),
            fence_radius_m: cfg
                .failsafe
                .fence_radius_m
                .unwrap_or(mission.fence_radius_m),
            ..mission
        },
    }
}

/// The failsafe thresholds (`[failsafe]`, `[link]`, `[inference]`).
pub fn failsafe_config(cfg: &Config) -> FailsafeConfig {
    FailsafeConfig::from_config(cfg)
}

/// The planner's parameters from `[planner]`; the optimiser's other settings keep their
/// defaults, except the nominal speed of the initial fit, kept at or below 0.8 `v_max_mps`.
pub fn planner_params(cfg: &Config) -> PlannerParams {
    let p = &cfg.planner;
    let d = PlannerParams::default();
    PlannerParams {
        v_max_mps: p.v_max_mps,
        v_max_up_mps: p.v_max_up_mps,
        v_max_down_mps: p.v_max_down_mps,
        a_max_mps2: p.a_max_mps2,
        control_point_spacing_m: p.control_point_spacing_m,
        horizon_m: p.horizon_m,
        d_min_m: p.d_min_m,
        max_iterations: p.max_iterations,
        lbfgs_memory: p.lbfgs_memory as usize,
        w_smooth: p.w_smooth,
        w_obstacle: p.w_obstacle,
        w_feasibility: p.w_feasibility,
        w_reference: p.w_reference,
        nominal_speed_mps: d.nominal_speed_mps.min(0.8 * p.v_max_mps),
        ..d
    }
}

/// The rolling map's configuration from `[map]`.
pub fn map_config(cfg: &Config) -> MapConfig {
    MapConfig {
        size_m: Vec3::new(cfg.map.size_m[0], cfg.map.size_m[1], cfg.map.size_m[2]),
        resolution_m: cfg.map.resolution_m,
        inflation_m: cfg.map.inflation_m,
    }
}

/// The link's configuration from `[link]`, loading the signing key when one is named.
///
/// # Errors
/// The signing key file cannot be read or is malformed ([`LinkError::BadKey`]).
pub fn link_config(cfg: &Config) -> Result<LinkConfig, LinkError> {
    let l = &cfg.link;
    let signing = match &l.signing_key_file {
        Some(path) => Some(SigningSetup {
            key: firmware_io::load_signing_key(path)?,
            link_id: 0,
            require_signed: l.require_signed,
        }),
        None => None,
    };
    Ok(LinkConfig {
        url: l.url.clone(),
        system_id: l.system_id,
        component_id: l.component_id,
        autopilot_system_id: l.autopilot_system_id,
        autopilot_component_id: l.autopilot_component_id,
        heartbeat_rate_hz: l.heartbeat_rate_hz,
        link_loss_timeout_s: l.link_loss_timeout_s,
        command_ack_timeout_s: l.command_ack_timeout_s,
        command_retries: l.command_retries,
        signing,
    })
}

/// The OFFBOARD protocol's timing from `[link]`.
pub fn offboard_config(cfg: &Config) -> OffboardConfig {
    OffboardConfig {
        prestream_s: cfg.link.prestream_s,
        command_ack_timeout_s: cfg.link.command_ack_timeout_s,
        command_retries: cfg.link.command_retries,
        link_loss_timeout_s: cfg.link.link_loss_timeout_s,
        ..OffboardConfig::default()
    }
}

/// Send a setpoint every this many ticks, so that the stream runs at about
/// `[link].setpoint_rate_hz` (at least every tick, at most the loop rate).
pub fn setpoint_every_ticks(cfg: &Config) -> u32 {
    let k = (cfg.loop_.rate_hz / cfg.link.setpoint_rate_hz).round();
    if k.is_finite() && k >= 1.0 {
        k as u32
    } else {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::configs_dir;

    #[test]
    fn sim_config_maps_to_100_hz_and_5_ms() {
        let cfg = Config::load(&configs_dir().join("sim.toml")).expect("sim.toml");
        let p = executive_params(&cfg, MissionParams::default());
        assert_eq!(p.tick_period_ns, 10_000_000);
        assert_eq!(p.replan_every_ticks, cfg.loop_.replan_every_ticks);
        assert_eq!(
            p.replan_budget_ns,
            (cfg.loop_.replan_budget_ms * 1e6).round() as u64
        );
        assert_eq!(p.v_max_mps, cfg.planner.v_max_mps);
        let pp = planner_params(&cfg);
        pp.validate()
            .expect("planner params from sim.toml are valid");
        assert_eq!(pp.horizon_m, cfg.planner.horizon_m);
        assert_eq!(
            (pp.v_max_up_mps, pp.v_max_down_mps),
            (cfg.planner.v_max_up_mps, cfg.planner.v_max_down_mps)
        );
        let l = link_config(&cfg).expect("link");
        assert_eq!(l.url, cfg.link.url);
        l.validate().expect("valid link config");
        assert_eq!(map_config(&cfg).resolution_m, cfg.map.resolution_m);
        assert_eq!(setpoint_every_ticks(&cfg), 2, "100 Hz loop, 50 Hz stream");
    }
}
