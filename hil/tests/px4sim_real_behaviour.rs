//! The simulated PX4 against what the real PX4 SITL did in `shared/data/px4_sitl_fly`
//! (four flights of `imagineuav fly`, PX4 main 2026-05-16, SIH quadrotor). Each expected figure
//! names the folder and where in it the figure comes from.

use hil::px4sim::events::ids;
use hil::px4sim::mavlink_peer::encode_frame;
use hil::px4sim::{
    spawn_realtime, LandedState, NavMode, RealtimeConfig, SimPx4Config, SimPx4Core, SystemStatus,
    Transport,
};
use mavlink::dialects::common::*;
use mavlink::{MavHeader, MessageData};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

const STACK: MavHeader = MavHeader {
    system_id: 1,
    component_id: 191,
    sequence: 0,
};

/// What the stack's side saw, with the simulated time of each message.
#[derive(Default)]
struct Seen {
    heartbeats: Vec<(f64, HEARTBEAT_DATA)>,
    landed: Vec<(f64, MavLandedState)>,
    events: Vec<(f64, EVENT_DATA)>,
    acks: Vec<(f64, COMMAND_ACK_DATA)>,
    statustext: usize,
    z_min_m: f64,
    last_p: [f64; 3],
}

impl Seen {
    fn take(&mut self, core: &mut SimPx4Core) {
        let now = core.time_s();
        for m in core.due_messages(now) {
            match m {
                MavMessage::HEARTBEAT(h) => self.heartbeats.push((now, h)),
                MavMessage::EXTENDED_SYS_STATE(e)
                    if self.landed.last().is_none_or(|l| l.1 != e.landed_state) =>
                {
                    self.landed.push((now, e.landed_state));
                }
                MavMessage::EVENT(e) => self.events.push((now, e)),
                MavMessage::COMMAND_ACK(a) => self.acks.push((now, a)),
                MavMessage::STATUSTEXT(_) => self.statustext += 1,
                MavMessage::LOCAL_POSITION_NED(p) => {
                    self.z_min_m = self.z_min_m.min(f64::from(p.z));
                    self.last_p = [f64::from(p.x), f64::from(p.y), f64::from(p.z)];
                }
                _ => {}
            }
        }
    }

    fn event_times(&self, id: u32) -> Vec<f64> {
        self.events
            .iter()
            .filter(|(_, e)| e.id == id)
            .map(|(_, e)| f64::from(e.event_time_boot_ms) / 1000.0)
            .collect()
    }
}

fn stack_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn setpoint(p: [f32; 3]) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        // Position + yaw (the stack's type_mask 2048 ignores only the yaw rate).
        type_mask: PositionTargetTypemask::from_bits_truncate(8 | 16 | 32 | 64 | 128 | 256 | 2048),
        x: p[0],
        y: p[1],
        z: p[2],
        yaw: 1.570_796_4,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
    })
}

fn command(cmd: MavCmd, p: [f32; 3]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: cmd,
        param1: p[0],
        param2: p[1],
        param3: p[2],
        ..COMMAND_LONG_DATA::default()
    })
}

/// The stack's side in lockstep: heartbeats at 1 Hz while `stack_alive`, setpoints at 50 Hz
/// from `sp(t)` while it returns `Some`, 20 ms steps until `t_end`.
fn fly(
    core: &mut SimPx4Core,
    seen: &mut Seen,
    t_end: f64,
    stack_alive: &dyn Fn(f64) -> bool,
    sp: &dyn Fn(f64) -> Option<[f32; 3]>,
    commands: &mut Vec<(f64, MavMessage)>,
) {
    let mut next_hb = core.time_s();
    while core.time_s() < t_end {
        let now = core.time_s();
        if stack_alive(now) && now >= next_hb {
            core.handle_message(&stack_heartbeat(), &STACK, now);
            next_hb += 1.0;
        }
        if let Some(p) = sp(now) {
            core.handle_message(&setpoint(p), &STACK, now);
        }
        while commands.first().is_some_and(|(t, _)| *t <= now) {
            let (_, c) = commands.remove(0);
            core.handle_message(&c, &STACK, now);
        }
        core.step(0.02);
        seen.take(core);
    }
}

#[test]
fn boot_sequence_matches_stack_started_before_px4() {
    // stack_started_before_px4/wire/hb.csv (offb_from_px4, boot time from lpos.csv):
    // custom_mode 50593792 (AUTO_LOITER), base_mode 29, system_status 0 (UNINIT) at 1.28,
    // 2.29, 3.29 s, 3 (STANDBY) from 4.30 s; px4.ulg: "Ready for takeoff!" at 3.600 s
    // (3.592 / 3.600 / 3.808 s in the other three); events.jsonl: landed_state ON_GROUND.
    let mut core = SimPx4Core::new(SimPx4Config::px4_sitl());
    let mut seen = Seen::default();
    let mut cmds = vec![
        (
            2.0,
            command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0]),
        ),
        (
            4.0,
            command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 0.0, 0.0]),
        ),
    ];
    fly(&mut core, &mut seen, 6.0, &|_| false, &|_| None, &mut cmds);
    let first = &seen.heartbeats[0].1;
    assert_eq!(first.custom_mode, 50_593_792);
    assert_eq!(first.base_mode.bits(), 29);
    assert_eq!(first.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(first.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    for (t, h) in &seen.heartbeats {
        let want = if *t < 3.6 {
            MavState::MAV_STATE_UNINIT
        } else {
            MavState::MAV_STATE_STANDBY
        };
        assert_eq!(h.system_status, want, "heartbeat at {t:.2} s");
    }
    assert!(seen.heartbeats.iter().any(|(t, _)| *t >= 4.0));
    assert_eq!(seen.landed[0].1, MavLandedState::MAV_LANDED_STATE_ON_GROUND);
    assert_eq!(seen.landed.len(), 1, "on the ground throughout");
    // Pre-arm not ready before 3.6 s: the arm at 2 s is refused; nothing armed.
    assert_eq!(
        seen.acks[0].1.result,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(!core.vehicle().armed());
    assert_eq!(seen.statustext, 0);
}

/// The sigint_midflight flight in lockstep: take off, fly 7.9 m from home at 2 m, the stack
/// stops (setpoints and heartbeats) at `t_stop`.
struct SigintFlight {
    seen: Seen,
    core: SimPx4Core,
    t_stop: f64,
    last_hb: f64,
}

fn sigint_flight() -> SigintFlight {
    let mut core = SimPx4Core::new(SimPx4Config::px4_sitl());
    let mut seen = Seen::default();
    // As in the real flight: the stack appears at 7.7 s, streams 1.5 s, OFFBOARD, ARM; the path
    // goes 7.8 m east at 2 m (sigint_midflight/px4.ulg vehicle_local_position at 22.43 s:
    // x -0.46, y 7.84, z -1.97).
    let t0 = 7.7;
    let t_arm = t0 + 1.55;
    let t_stop = t_arm + 12.2;
    let sp = move |t: f64| -> Option<[f32; 3]> {
        if t < t0 || t >= t_stop {
            return None;
        }
        let climb = ((t - t_arm) / 3.0).clamp(0.0, 1.0) as f32;
        let east = ((t - t_arm - 4.0) / 7.0).clamp(0.0, 1.0) as f32;
        Some([-0.46 * east, 7.84 * east, -1.97 * climb])
    };
    let mut cmds = vec![
        (
            t_arm - 0.01,
            command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0]),
        ),
        (
            t_arm,
            command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0]),
        ),
    ];
    fly(
        &mut core,
        &mut seen,
        t_stop + 45.0,
        &|t| (t0..t_stop).contains(&t),
        &sp,
        &mut cmds,
    );
    let last_hb = core.last_obc_heartbeat_s().expect("heartbeats");
    SigintFlight {
        seen,
        core,
        t_stop,
        last_hb,
    }
}

#[test]
fn offboard_loss_returns_home_like_sigint_midflight() {
    let f = sigint_flight();
    let v = f.core.vehicle();
    // Failsafe COM_OF_LOSS_T after the last setpoint: sigint_midflight sp.csv last setpoint
    // 21.44-21.48 s (PX4 boot), vehicle_status failsafe at 22.432 s => 0.95-0.99 s; 1.0 s is
    // PX4's COM_OF_LOSS_T in px4.ulg.
    let t_fs = v.last_failsafe_s().expect("failsafe");
    let last_sp = v.last_setpoint_s().unwrap();
    assert!(
        (t_fs - last_sp - 1.0).abs() < 0.01,
        "failsafe {:.3} s after the last setpoint",
        t_fs - last_sp
    );
    // The heartbeat after it: AUTO_RTL 84148224, base_mode 157, system_status 5 (CRITICAL)
    // (sigint_midflight/wire/events.jsonl at 16.376 s).
    let hb = &f.seen.heartbeats.iter().find(|(t, _)| *t > t_fs).unwrap().1;
    assert_eq!(hb.custom_mode, 84_148_224);
    assert_eq!(hb.base_mode.bits(), 157);
    assert_eq!(hb.system_status, MavState::MAV_STATE_CRITICAL);
    // "RTL: start return at 498 (8 above destination)" (vrtl_return_at args [242, 1, 0, 0, 8]).
    let ret = &f
        .seen
        .events
        .iter()
        .find(|(_, e)| e.id == ids::RTL_RETURN_AT)
        .unwrap()
        .1;
    let amsl = i32::from_le_bytes([
        ret.arguments[0],
        ret.arguments[1],
        ret.arguments[2],
        ret.arguments[3],
    ]);
    assert!((amsl - 498).abs() <= 1, "return at {amsl} m AMSL");
    assert_eq!(ret.arguments[4], 8, "8 m above destination");
    // The climb: from 2 m to 7.45 m (px4.ulg vehicle_local_position, peak z -7.44 at 29.97 s),
    // towards the 7.9 m return height it announced; the real one began the landing 0.45 m
    // short of it, the simulated one gets there (about 7.96 m): between the two, with margin.
    let peak = -f.seen.z_min_m;
    assert!(
        (7.45 - 0.3..=7.86 + 0.25).contains(&peak),
        "climbed to {peak:.2} m, real 7.45 m (return height 7.86 m)"
    );
    // Home and landed: the real vehicle touched down 0.7 m from home (x -0.05, y -0.66 at
    // 44.75 s) and disarmed at 49.288 s, 26.86 s after the failsafe at 22.432 s.
    let p = f.seen.last_p;
    let from_home = (p[0].powi(2) + p[1].powi(2)).sqrt();
    assert!(from_home < 1.0, "landed {from_home:.2} m from home");
    assert!(!v.armed(), "disarmed after the landing");
    let disarm = f.seen.event_times(ids::DISARMED_BY_LANDING);
    assert_eq!(disarm.len(), 1);
    let rtl_s = disarm[0] - t_fs;
    assert!(
        (rtl_s - 26.86).abs() < 0.15 * 26.86,
        "failsafe to disarm {rtl_s:.1} s, real 26.86 s"
    );
    // After the landing disarm the real PX4 falls back to OFFBOARD, base_mode 17, status 0
    // (nominal_pass_unseen_sign/wire/events.jsonl at 32.764 s; vehicle_status nav_state 14 at
    // 49.288 s in sigint_midflight).
    let last = &f.seen.heartbeats.last().unwrap().1;
    assert_eq!(last.custom_mode, 393_216);
    assert_eq!(last.base_mode.bits(), 17);
    assert_eq!(last.system_status, MavState::MAV_STATE_UNINIT);
    assert_eq!(v.mode(), NavMode::Offboard);
    let lost = f.seen.event_times(ids::MISSION_COMPUTER_LOST);
    eprintln!(
        "sim: failsafe {:.3} s after the last setpoint, peak {peak:.2} m, landed {from_home:.2} m \
         from home, failsafe to disarm {rtl_s:.2} s, mission computer lost {:.2} s after the \
         last heartbeat",
        t_fs - last_sp,
        lost.first().map_or(f64::NAN, |t| t - f.last_hb),
    );
    assert!(f.t_stop > 0.0);
}

#[test]
fn disarms_two_seconds_after_touchdown() {
    // "Landing detected" -> "Disarmed by landing": 36.408 -> 38.412 s in
    // nominal_pass_unseen_sign/px4.ulg and 47.284 -> 49.288 s in sigint_midflight/px4.ulg
    // (2.004 s, COM_DISARM_LAND 2.0); on the wire (nominal) landed_state ON_GROUND at 30.738 s,
    // disarmed heartbeat at 32.764 s.
    let f = sigint_flight();
    let landed = f.seen.event_times(ids::LANDING_DETECTED);
    let disarmed = f.seen.event_times(ids::DISARMED_BY_LANDING);
    assert_eq!((landed.len(), disarmed.len()), (1, 1));
    let delay = disarmed[0] - landed[0];
    assert!((delay - 2.004).abs() < 0.02, "disarm {delay:.3} s after");
    // ON_GROUND while still armed, then the heartbeat without the armed bit.
    let on_ground = f
        .seen
        .landed
        .iter()
        .rev()
        .find(|(_, l)| *l == MavLandedState::MAV_LANDED_STATE_ON_GROUND)
        .unwrap()
        .0;
    assert!((on_ground - landed[0]).abs() < 0.25);
    let first_disarmed_hb = f
        .seen
        .heartbeats
        .iter()
        .find(|(t, h)| *t > on_ground && h.base_mode.bits() & 128 == 0)
        .unwrap()
        .0;
    assert!(first_disarmed_hb - on_ground >= 2.0 && first_disarmed_hb - on_ground < 3.05);
    assert_eq!(f.core.vehicle().landed_state(), LandedState::OnGround);
    // In the RTL's descent the landed state was LANDING.
    assert!(f
        .seen
        .landed
        .iter()
        .any(|(_, l)| *l == MavLandedState::MAV_LANDED_STATE_LANDING));
}

#[test]
fn events_instead_of_statustext() {
    // sigint_midflight/px4.ulg, topic event: ids and log levels in this order.
    let f = sigint_flight();
    assert_eq!(f.seen.statustext, 0, "PX4 sends no STATUSTEXT for these");
    let order = [
        (ids::ARMING_CHECK_SUMMARY, 136),
        (ids::ARMED_BY, 102),
        (ids::TAKEOFF_DETECTED, 102),
        (ids::ARMING_CHECK_SUMMARY, 136),
        (ids::NO_OFFBOARD_SIGNAL, 51),
        (ids::FAILSAFE_ENTER, 66),
        (ids::RTL_RETURN_AT, 102),
        (ids::MISSION_COMPUTER_LOST, 34),
        (ids::RTL_LAND_AT_DESTINATION, 102),
        (ids::LANDING_DETECTED, 102),
        (ids::DISARMED_BY_LANDING, 102),
    ];
    let mut it = f.seen.events.iter();
    for (id, levels) in order {
        let found = it.by_ref().find(|(_, e)| e.id == id);
        let (_, e) = found.unwrap_or_else(|| panic!("event {id} missing or out of order"));
        assert_eq!(e.log_levels, levels, "log levels of {id}");
        assert_eq!((e.destination_system, e.destination_component), (0, 0));
    }
    // Sequence numbers count up by one.
    for w in f.seen.events.windows(2) {
        assert_eq!(w[1].1.sequence, w[0].1.sequence.wrapping_add(1));
    }
}

#[test]
fn mission_computer_lost_once_seven_seconds_after_the_last_heartbeat() {
    // Last heartbeat of the stack -> "Connection to mission computer lost": 67.80 -> 74.82 s in
    // stack_started_before_px4 (hb.csv offb_to_px4, px4.ulg), 20.73 -> 27.92 s in
    // sigint_midflight: 7.0-7.2 s.
    let f = sigint_flight();
    let lost = f.seen.event_times(ids::MISSION_COMPUTER_LOST);
    assert_eq!(lost.len(), 1, "reported once");
    let after = lost[0] - f.last_hb;
    assert!((6.95..=7.25).contains(&after), "{after:.2} s after");
}

/// CRC-16/MCRF4XX (MAVLink's X.25).
fn crc_x25(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        let mut tmp = b ^ (crc & 0xFF) as u8;
        tmp ^= tmp << 4;
        crc = (crc >> 8) ^ (u16::from(tmp) << 8) ^ (u16::from(tmp) << 3) ^ (u16::from(tmp) >> 4);
    }
    crc
}

#[test]
fn event_frame_is_mavlink2_message_410_with_crc_extra_160() {
    // common.xml (mavlink 0.21): EVENT id 410, fields destination_component u8,
    // destination_system u8, id u32, event_time_boot_ms u32, sequence u16, log_levels u8,
    // arguments u8[40]; CRC_EXTRA 160.
    assert_eq!(EVENT_DATA::ID, 410);
    assert_eq!(EVENT_DATA::EXTRA_CRC, 160);
    let msg = MavMessage::EVENT(EVENT_DATA {
        id: ids::TAKEOFF_DETECTED,
        event_time_boot_ms: 11_068,
        sequence: 12,
        log_levels: 102,
        ..EVENT_DATA::default()
    });
    let mut frame = Vec::new();
    let n = encode_frame(&mut frame, 1, 1, 7, &msg);
    assert_eq!(frame[0], 0xFD);
    assert_eq!(&frame[7..10], &[0x9A, 0x01, 0x00], "message id 410");
    let len = usize::from(frame[1]);
    assert_eq!(n, 10 + len + 2);
    let mut crc_in = frame[1..10 + len].to_vec();
    crc_in.push(160);
    let crc = crc_x25(&crc_in);
    assert_eq!(
        u16::from_le_bytes([frame[10 + len], frame[11 + len]]),
        crc,
        "CRC with CRC_EXTRA 160"
    );
    // Payload: id u32 first (wire order by size), then time, sequence, the u8 fields.
    assert_eq!(&frame[10..14], &ids::TAKEOFF_DETECTED.to_le_bytes());
    assert_eq!(&frame[14..18], &11_068u32.to_le_bytes());
}

fn free_udp_port() -> SocketAddr {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap()
}

fn recv_heartbeat(sock: &UdpSocket, within: Duration) -> Option<HEARTBEAT_DATA> {
    let end = Instant::now() + within;
    let mut buf = [0u8; 2048];
    while Instant::now() < end {
        sock.set_read_timeout(Some(Duration::from_millis(50))).ok();
        if let Ok((n, _)) = sock.recv_from(&mut buf) {
            let mut r = mavlink::MavlinkReader::new(&buf[..n]);
            while let Ok((_, m)) = r.read_any_message::<MavMessage>() {
                if let MavMessage::HEARTBEAT(h) = m {
                    return Some(h);
                }
            }
        }
    }
    None
}

fn drain(sock: &UdpSocket) -> usize {
    sock.set_nonblocking(true).unwrap();
    let mut buf = [0u8; 2048];
    let mut n = 0;
    while sock.recv_from(&mut buf).is_ok() {
        n += 1;
    }
    sock.set_nonblocking(false).unwrap();
    n
}

#[test]
fn late_start_and_nobody_listening() {
    // Nobody listens at the remote for 1 s: the sim keeps sending (refused sends ignored).
    let remote = free_udp_port();
    let cfg = RealtimeConfig::px4_sitl(Transport::Udp {
        local: "127.0.0.1:0".parse().unwrap(),
        remote,
    });
    let h = spawn_realtime(cfg).unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    assert!(!h.is_finished(), "still running with nobody listening");
    let stack = UdpSocket::bind(remote).unwrap();
    let hb = recv_heartbeat(&stack, Duration::from_secs(3)).expect("heartbeat once listening");
    assert_eq!(hb.custom_mode, 50_593_792);
    h.stop().unwrap();

    // Started after the stack (stack_started_before_px4: fly 6 s before PX4): nothing during
    // the start delay, then the boot heartbeat (UNINIT, AUTO_LOITER), boot clock from 0.
    let stack = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut cfg = RealtimeConfig::px4_sitl(Transport::Udp {
        local: "127.0.0.1:0".parse().unwrap(),
        remote: stack.local_addr().unwrap(),
    });
    cfg.start_delay_s = 0.8;
    let h = spawn_realtime(cfg).unwrap();
    let sim_addr = h.local_addr().unwrap();
    // What the stack sends before the boot is lost, as with the real PX4.
    let mut f = Vec::new();
    encode_frame(
        &mut f,
        1,
        191,
        0,
        &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 21196.0, 0.0]),
    );
    stack.send_to(&f, sim_addr).unwrap();
    assert!(
        recv_heartbeat(&stack, Duration::from_millis(500)).is_none(),
        "silent before boot"
    );
    assert!(!h.status().booted);
    let hb = recv_heartbeat(&stack, Duration::from_secs(3)).expect("boot heartbeat");
    assert_eq!(hb.custom_mode, 50_593_792);
    assert_eq!(hb.system_status, MavState::MAV_STATE_UNINIT);
    let st = h.status();
    assert!(st.booted && st.time_s < 2.0 && !st.armed);
    assert_eq!(st.stats.rx_commands, 0, "the early command was never read");
    h.stop().unwrap();
}

#[test]
fn kill_midflight_and_reboot() {
    let stack = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut cfg = RealtimeConfig::px4_sitl(Transport::Udp {
        local: "127.0.0.1:0".parse().unwrap(),
        remote: stack.local_addr().unwrap(),
    });
    cfg.sim.vehicle.commander.preflight_ready_s = Some(0.5);
    cfg.speed = 2.0;
    let h = spawn_realtime(cfg).unwrap();
    let sim = h.local_addr().unwrap();
    let send = |m: &MavMessage| {
        let mut f = Vec::new();
        encode_frame(&mut f, 1, 191, 0, m);
        let _ = stack.send_to(&f, sim);
    };
    // Stream, OFFBOARD, ARM, climb: wall 20 ms = 40 ms simulated between setpoints.
    let start = Instant::now();
    let mut commanded = false;
    while start.elapsed() < Duration::from_secs(6) {
        send(&setpoint([0.0, 0.0, -2.0]));
        if !commanded && start.elapsed() > Duration::from_millis(1200) {
            send(&command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0]));
            send(&command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0],
            ));
            commanded = true;
        }
        if h.status().p_ned_m[2] < -1.0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let st = h.status();
    assert!(st.armed && st.p_ned_m[2] < -1.0, "in flight: {st:?}");
    let stats = h.kill().unwrap();
    assert!(stats.rx_setpoints > 0);
    drain(&stack);
    assert!(
        recv_heartbeat(&stack, Duration::from_millis(1200)).is_none(),
        "killed: silent"
    );
    // Reboot on the same port: from scratch.
    let h = spawn_realtime(RealtimeConfig {
        transport: Transport::Udp {
            local: sim,
            remote: stack.local_addr().unwrap(),
        },
        ..RealtimeConfig::px4_sitl(Transport::default())
    })
    .unwrap();
    assert_eq!(h.local_addr(), Some(sim));
    let hb = recv_heartbeat(&stack, Duration::from_secs(3)).expect("rebooted");
    assert_eq!(hb.custom_mode, 50_593_792);
    assert_eq!(hb.base_mode.bits() & 128, 0, "disarmed");
    let st = h.status();
    assert!(!st.armed && st.time_s < 2.0 && st.p_ned_m[2].abs() < 0.01);
    assert_eq!(st.landed_state, LandedState::OnGround);
    assert_eq!(st.system_status, SystemStatus::Uninit);
    // restart(): kill + boot again on the address it had.
    let h2 = h.restart(0.0).unwrap();
    assert_eq!(h2.local_addr(), Some(sim));
    assert!(recv_heartbeat(&stack, Duration::from_secs(3)).is_some());
    h2.stop().unwrap();
}
