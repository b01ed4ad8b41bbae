//! Behaviour of the simulated PX4 on the simulated clock (no wire): OFFBOARD admission, arming,
//! take-off, the offboard-loss failsafe, landing, FORCE rejection, telemetry rates, determinism.

use hil::px4sim::mavlink_peer::encode_frame;
use hil::px4sim::{NavMode, NoiseConfig, SimPx4Config, SimPx4Core};
use mavlink::dialects::common::*;
use mavlink::MavHeader;

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

fn setpoint(x: f32, y: f32, z: f32, mask: u16) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x,
        y,
        z,
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

fn command(cmd: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: cmd,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

/// Runs `secs` of simulated time streaming `sp` at 50 Hz (if Some), returning every message sent.
fn run(core: &mut SimPx4Core, secs: f64, sp: Option<&MavMessage>, out: &mut Vec<MavMessage>) {
    let n = (secs * 50.0).round() as usize;
    for _ in 0..n {
        if let Some(sp) = sp {
            let now = core.time_s();
            core.handle_message(sp, &GCS, now);
        }
        core.step(0.02);
        let now = core.time_s();
        out.extend(core.due_messages(now));
    }
}

fn acks(out: &[MavMessage]) -> Vec<(MavCmd, MavResult)> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_ACK(a) => Some((a.command, a.result)),
            _ => None,
        })
        .collect()
}

fn send(core: &mut SimPx4Core, msg: &MavMessage) {
    let now = core.time_s();
    core.handle_message(msg, &GCS, now);
}

#[test]
fn offboard_takeoff_failsafe_and_land_follow_px4_rules() {
    let mut cfg = SimPx4Config::default();
    cfg.vehicle.noise = NoiseConfig::none();
    let mut core = SimPx4Core::new(cfg);
    let mut out = Vec::new();
    run(&mut core, 1.0, None, &mut out);
    let hb = out.iter().find_map(|m| match m {
        MavMessage::HEARTBEAT(h) => Some(h.clone()),
        _ => None,
    });
    let hb = hb.expect("heartbeat within 1 s");
    assert_eq!(hb.custom_mode, 0x0304_0000, "AUTO_LOITER at boot");
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert!(hb
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED));
    assert!(!hb
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    assert_eq!(hb.system_status, MavState::MAV_STATE_STANDBY);

    // OFFBOARD without a stream: rejected.
    out.clear();
    send(&mut core, &command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0));
    run(&mut core, 0.1, None, &mut out);
    assert_eq!(
        acks(&out),
        vec![(
            MavCmd::MAV_CMD_DO_SET_MODE,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        )]
    );

    // 0.6 s of stream: still too short.
    let sp = setpoint(0.0, 0.0, -3.0, 2552);
    out.clear();
    run(&mut core, 0.6, Some(&sp), &mut out);
    send(&mut core, &command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0));
    run(&mut core, 0.6, Some(&sp), &mut out);
    assert_eq!(
        acks(&out),
        vec![(
            MavCmd::MAV_CMD_DO_SET_MODE,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        )]
    );
    // After > 1 s of stream: accepted, then arm.
    out.clear();
    send(&mut core, &command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0));
    run(&mut core, 0.1, Some(&sp), &mut out);
    send(
        &mut core,
        &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0),
    );
    run(&mut core, 0.1, Some(&sp), &mut out);
    assert_eq!(
        acks(&out),
        vec![
            (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
            (
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_ACCEPTED
            )
        ]
    );
    assert_eq!(core.vehicle().mode(), NavMode::Offboard);
    assert!(core.vehicle().armed());
    let rate = core.vehicle().setpoint_rate_hz(core.time_s()).unwrap();
    assert!((rate - 50.0).abs() < 1.0, "stream rate {rate} Hz");

    // Take-off reaches 3 m within 9 s of arming.
    let t_arm = core.time_s();
    let mut t_reached = None;
    for _ in 0..(12 * 50) {
        run(&mut core, 0.02, Some(&sp), &mut out);
        if t_reached.is_none() && core.vehicle().truth().p_ned_m.z < -2.9 {
            t_reached = Some(core.time_s() - t_arm);
        }
    }
    let t_reached = t_reached.expect("reached 2.9 m");
    assert!(
        (4.0..9.0).contains(&t_reached),
        "take-off took {t_reached:.2} s"
    );
    assert!((core.vehicle().truth().p_ned_m.z + 3.0).abs() < 0.1);

    // Setpoints stop: OFFBOARD is left after COM_OF_LOSS_T (1 s), within 0.1 s.
    let t_stop = core.vehicle().last_setpoint_s().unwrap();
    run(&mut core, 2.0, None, &mut out);
    let t_fs = core.vehicle().last_failsafe_s().expect("failsafe fired");
    let dt = t_fs - t_stop;
    assert!(
        dt > 1.0 && dt <= 1.1,
        "failsafe {dt:.3} s after the last setpoint"
    );
    assert_eq!(core.vehicle().mode(), NavMode::AutoLoiter);
    assert_eq!(core.vehicle().setpoint_rate_hz(core.time_s()), None);
    let hold_z = core.vehicle().truth().p_ned_m.z;
    assert!(
        (hold_z + 3.0).abs() < 0.2,
        "holds altitude in hold: z {hold_z}"
    );
    out.clear();
    run(&mut core, 1.1, None, &mut out);
    let last_hb = out.iter().rev().find_map(|m| match m {
        MavMessage::HEARTBEAT(h) => Some(h.clone()),
        _ => None,
    });
    let last_hb = last_hb.unwrap();
    assert_eq!(
        last_hb.custom_mode, 0x0304_0000,
        "heartbeat reports the hold"
    );
    assert!(last_hb
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    assert_eq!(last_hb.system_status, MavState::MAV_STATE_ACTIVE);

    // Land: AUTO_LAND (sub mode 6), lands and disarms by itself.
    out.clear();
    send(&mut core, &command(MavCmd::MAV_CMD_NAV_LAND, 0.0, 0.0));
    run(&mut core, 1.5, None, &mut out);
    assert_eq!(
        acks(&out),
        vec![(MavCmd::MAV_CMD_NAV_LAND, MavResult::MAV_RESULT_ACCEPTED)]
    );
    assert_eq!(core.vehicle().mode().custom_mode(), 0x0604_0000);
    let landed_states: Vec<MavLandedState> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::EXTENDED_SYS_STATE(e) => Some(e.landed_state),
            _ => None,
        })
        .collect();
    assert!(landed_states.contains(&MavLandedState::MAV_LANDED_STATE_LANDING));
    run(&mut core, 12.0, None, &mut out);
    assert!(!core.vehicle().armed(), "disarmed after landing");
    assert!(core.vehicle().truth().p_ned_m.z.abs() < 1e-6);
}

#[test]
fn force_and_wrong_frame_setpoints_are_rejected() {
    let mut core = SimPx4Core::new(SimPx4Config::default());
    send(&mut core, &setpoint(0.0, 0.0, -3.0, 2552 | 512));
    let mut body = setpoint(0.0, 0.0, -3.0, 2552);
    if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &mut body {
        d.coordinate_frame = MavFrame::MAV_FRAME_GLOBAL;
    }
    send(&mut core, &body);
    send(&mut core, &setpoint(f32::NAN, 0.0, -3.0, 2552));
    send(&mut core, &setpoint(0.0, 0.0, -3.0, 2552));
    let s = core.stats();
    assert_eq!(s.rx_setpoints_rejected, 3);
    assert_eq!(s.rx_setpoints, 1);
}

#[test]
fn telemetry_rates_match_px4_on_the_simulated_clock() {
    let mut core = SimPx4Core::new(SimPx4Config::default());
    let mut out = Vec::new();
    run(&mut core, 10.0, None, &mut out);
    let count = |id: u32| {
        out.iter()
            .filter(|m| mavlink::Message::message_id(*m) == id)
            .count() as f64
            / 10.0
    };
    let rates = [
        (30, 100.0),
        (31, 50.0),
        (32, 30.0),
        (331, 30.0),
        (245, 5.0),
        (1, 5.0),
        (0, 1.0),
    ];
    for (id, hz) in rates {
        let got = count(id);
        assert!(
            (got - hz).abs() <= 0.05 * hz + 0.11,
            "message {id}: {got} Hz, want {hz}"
        );
    }
    let odo = out.iter().find_map(|m| match m {
        MavMessage::ODOMETRY(o) => Some(o.clone()),
        _ => None,
    });
    let odo = odo.unwrap();
    assert_eq!(odo.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
    assert_eq!(odo.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
}

#[test]
fn latency_delays_every_message() {
    let cfg = SimPx4Config {
        latency_s: 0.1,
        ..SimPx4Config::default()
    };
    let mut core = SimPx4Core::new(cfg);
    core.step(0.05);
    assert_eq!(
        core.due_messages(0.05).count(),
        0,
        "nothing before the latency"
    );
    let n = core.due_messages(0.151).count();
    assert!(n > 0);
}

fn flight_bytes(seed: u64) -> Vec<u8> {
    let mut cfg = SimPx4Config::default();
    cfg.vehicle.noise = NoiseConfig::px4_sitl(seed);
    let mut core = SimPx4Core::new(cfg);
    let sp = setpoint(1.0, -1.0, -3.0, 2552);
    let mut out = Vec::new();
    run(&mut core, 1.5, Some(&sp), &mut out);
    send(&mut core, &command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0));
    send(
        &mut core,
        &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0),
    );
    run(&mut core, 10.0, Some(&sp), &mut out);
    let mut bytes = Vec::new();
    for (seq, m) in out.iter().enumerate() {
        encode_frame(&mut bytes, 1, 1, seq as u8, m);
    }
    bytes
}

#[test]
fn same_seed_gives_byte_identical_telemetry() {
    let a = flight_bytes(42);
    let b = flight_bytes(42);
    let c = flight_bytes(43);
    assert!(a.len() > 50_000, "{} bytes", a.len());
    assert!(a == b, "same seed, different bytes");
    assert!(a != c, "different seeds gave the same bytes");
}
