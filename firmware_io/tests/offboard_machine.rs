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
