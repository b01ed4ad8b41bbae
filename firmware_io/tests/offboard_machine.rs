//! The OFFBOARD state machine, stepped with a hand-made clock and hand-made vehicle states.

use firmware_io::offboard::{Command, FailReason, LostReason, Phase};
use firmware_io::state::CommandAck;
use firmware_io::{Offboard, OffboardConfig, Px4Mode, VehicleState};

const MS: u64 = 1_000_000;

struct Sim {
    ob: Offboard,
    st: VehicleState,
    now: u64,
    sent: Vec<(u64, Command, u8)>,
}

impl Sim {
    fn new() -> Self {
        let mut st = VehicleState::default();
        st.heartbeat.rx_ns = Some(0);
        st.heartbeat.mode = Px4Mode::AutoLoiter;
        Self {
            ob: Offboard::new(OffboardConfig::default()),
            st,
            now: 0,
            sent: Vec::new(),
        }
    }
    fn hb(&mut self, mode: Px4Mode, armed: bool) {
        self.st.heartbeat.rx_ns = Some(self.now);
        self.st.heartbeat.mode = mode;
        self.st.heartbeat.armed = armed;
    }
    fn ack(&mut self, cmd: Command, result: u8) {
        self.st.last_ack = Some(CommandAck {
            rx_ns: self.now,
            command: cmd.id(),
            result,
        });
    }
    /// Steps 20 ms at a time for `ms`, streaming setpoints when asked, keeping heartbeats fresh.
    fn run(&mut self, ms: u64, stream: bool) {
        for _ in 0..ms / 20 {
            self.now += 20 * MS;
            if self.now % (500 * MS) == 0 {
                let (m, a) = (self.st.heartbeat.mode, self.st.heartbeat.armed);
                self.hb(m, a);
            }
            let out = self.ob.step(self.now, &self.st);
            if out.stream_setpoints && stream {
                self.ob.note_setpoint_sent(self.now);
            }
            if let Some((c, k)) = out.command {
                self.sent.push((self.now, c, k));
            }
        }
    }
}

#[test]
fn full_sequence_prestream_mode_arm_active_land() {
    let mut s = Sim::new();
    s.ob.start(s.now);
    s.run(1000, true);
    assert_eq!(
        s.ob.phase(),
        Phase::Prestreaming,
        "must stream > 1.5 s first"
    );
    assert!(s.sent.is_empty());
    s.run(600, true);
    assert_eq!(s.ob.phase(), Phase::RequestingOffboard);
    assert_eq!(s.sent.len(), 1);
    assert_eq!(s.sent[0].1, Command::SetModeOffboard);
    assert_eq!(Command::SetModeOffboard.params()[..2], [1.0, 6.0]);
    assert!(s.sent[0].0 > 1500 * MS);
    s.ack(Command::SetModeOffboard, 0);
    s.hb(Px4Mode::Offboard, false);
    s.run(40, true);
    assert_eq!(s.ob.phase(), Phase::Arming);
    assert_eq!(s.sent.last().unwrap().1, Command::Arm);
    s.ack(Command::Arm, 0);
    s.hb(Px4Mode::Offboard, true);
    s.run(40, true);
    assert_eq!(s.ob.phase(), Phase::Active);
    s.ob.land(s.now);
    s.run(40, true);
    assert_eq!(s.ob.phase(), Phase::Landing);
    assert_eq!(s.sent.last().unwrap().1, Command::Land);
    s.ack(Command::Land, 0);
    s.hb(Px4Mode::AutoLand, true);
    s.run(200, true);
    assert_eq!(s.ob.phase(), Phase::Landing);
    assert_eq!(s.sent.iter().filter(|c| c.1 == Command::Land).count(), 1);
    s.hb(Px4Mode::AutoLoiter, false);
    s.run(40, true);
    assert_eq!(s.ob.phase(), Phase::Landed);
}

#[test]
fn a_gap_in_the_stream_restarts_prestreaming() {
    let mut s = Sim::new();
    s.ob.start(0);
    s.run(1000, true);
    s.run(1000, false);
    s.run(1000, true);
    assert_eq!(s.ob.phase(), Phase::Prestreaming);
    s.run(600, true);
    assert_eq!(s.ob.phase(), Phase::RequestingOffboard);
}

#[test]
fn retries_then_fails_without_ack() {
    let mut s = Sim::new();
    s.ob.start(0);
    s.run(1600, true);
    s.run(3000, true);
    let modes: Vec<u8> = s
        .sent
        .iter()
        .filter(|c| c.1 == Command::SetModeOffboard)
        .map(|c| c.2)
        .collect();
    assert_eq!(
        modes,
        vec![0, 1, 2, 3],
        "first try + 3 retries, confirmation counts up"
    );
    assert_eq!(
        s.ob.phase(),
        Phase::Failed(FailReason::NoAck(Command::SetModeOffboard))
    );
    let out = s.ob.step(s.now, &s.st);
    assert!(!out.stream_setpoints);
}

#[test]
fn denied_fails_with_result() {
    let mut s = Sim::new();
    s.ob.start(0);
    s.run(1600, true);
    s.ack(Command::SetModeOffboard, 4);
    s.run(20, true);
    assert_eq!(
        s.ob.phase(),
        Phase::Failed(FailReason::Denied(Command::SetModeOffboard, 4))
    );
}

#[test]
fn pilot_takeover_is_reported_and_commanding_stops_until_restarted() {
    let mut s = Sim::new();
    s.ob.start(0);
    s.run(1600, true);
    s.ack(Command::SetModeOffboard, 0);
    s.hb(Px4Mode::Offboard, false);
    s.run(20, true);
    s.ack(Command::Arm, 0);
    s.hb(Px4Mode::Offboard, true);
    s.run(40, true);
    assert_eq!(s.ob.phase(), Phase::Active);
    s.hb(Px4Mode::Posctl, true);
    let out = s.ob.step(s.now + MS, &s.st);
    assert!(out.changed && !out.stream_setpoints);
    assert_eq!(
        s.ob.phase(),
        Phase::OffboardLost(LostReason::ModeChanged(Px4Mode::Posctl))
    );
    s.run(2000, true);
    assert_eq!(
        s.ob.phase(),
        Phase::OffboardLost(LostReason::ModeChanged(Px4Mode::Posctl))
    );
    s.ob.start(s.now);
    assert_eq!(s.ob.phase(), Phase::Prestreaming);
}

#[test]
fn heartbeat_silence_is_link_loss() {
    let mut s = Sim::new();
    s.ob.start(0);
    s.run(1000, true);
    // No heartbeat for more than link_loss_timeout_s (3 s).
    let mut now = s.now;
    let last_hb = s.st.heartbeat.rx_ns.unwrap();
    while now < last_hb + 3_100 * MS {
        now += 20 * MS;
        s.ob.step(now, &s.st);
    }
    assert_eq!(s.ob.phase(), Phase::LinkLost);
}

/// Drives the machine to `Arming` (OFFBOARD accepted).
fn to_arming(s: &mut Sim) {
    s.ob.start(s.now);
    s.run(1600, true);
    s.ack(Command::SetModeOffboard, 0);
    s.hb(Px4Mode::Offboard, false);
    s.run(40, true);
    assert_eq!(s.ob.phase(), Phase::Arming);
}

#[test]
fn arm_temporarily_rejected_while_px4_boots_is_resent_beyond_the_retries() {
    // PX4 answers ARM with TEMPORARILY_REJECTED until its pre-arm checks pass (~3.6 s after boot
    // in SITL): an autopilot found during its boot must still be armed once it is ready, not
    // given up on after command_retries x command_ack_timeout_s (2 s).
    let mut s = Sim::new();
    to_arming(&mut s);
    for _ in 0..12 {
        // 6 s of "not yet": an answer to every send
        s.ack(Command::Arm, 1);
        s.run(500, true);
        assert_eq!(
            s.ob.phase(),
            Phase::Arming,
            "still waiting at {} ms",
            s.now / MS
        );
    }
    let arms: Vec<_> = s.sent.iter().filter(|x| x.1 == Command::Arm).collect();
    assert!(arms.len() >= 12, "resent every ack timeout: {arms:?}");
    // MAVLink: each retransmission carries the next confirmation number
    let conf: Vec<u8> = arms.iter().map(|a| a.2).collect();
    assert_eq!(conf, (0..arms.len() as u8).collect::<Vec<u8>>());
    s.ack(Command::Arm, 0);
    s.hb(Px4Mode::Offboard, true);
    s.run(40, true);
    assert_eq!(s.ob.phase(), Phase::Active);
}

#[test]
fn arm_temporarily_rejected_for_longer_than_busy_wait_fails() {
    let mut s = Sim::new();
    to_arming(&mut s);
    let t0 = s.now;
    while s.ob.phase() == Phase::Arming && s.now - t0 < 40_000 * MS {
        s.ack(Command::Arm, 1);
        s.run(100, true);
    }
    assert_eq!(s.ob.phase(), Phase::Failed(FailReason::NoAck(Command::Arm)));
    let waited_s = (s.now - t0) as f64 * 1e-9;
    // busy_wait_s (15 s), then the 3 ordinary retries of 0.5 s
    assert!(
        (15.0..18.0).contains(&waited_s),
        "gave up after {waited_s:.1} s"
    );
}

#[test]
fn arm_never_answered_still_fails_after_the_retries() {
    let mut s = Sim::new();
    to_arming(&mut s);
    s.run(3000, true);
    assert_eq!(s.ob.phase(), Phase::Failed(FailReason::NoAck(Command::Arm)));
    let arms = s.sent.iter().filter(|x| x.1 == Command::Arm).count();
    assert_eq!(arms, 4, "first send + 3 retries");
}
