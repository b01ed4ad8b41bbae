//! The link side of the tick core: MAVLink in and out, the autopilot's lifecycle, the OFFBOARD
//! protocol. Run by the lockstep [`crate::stack::Stack`] and by `fly`'s `link` thread.

use super::wire::{setpoint_of, snapshot_of, LinkView, LoopOut};
use crate::config::Config;
use crate::params;
use crate::stats::{LatencyStats, Stage};
use crate::status::Autopilot;
use firmware_io::{
    Health, LandedState, Link, LinkStats, Offboard, OffboardConfig, Px4Mode, VehicleState,
};

/// The link side; see the module doc.
pub struct LinkCore {
    link: Link,
    offboard: Offboard,
    offboard_cfg: OffboardConfig,
    vstate: VehicleState,
    setpoint_every: u32,
    tick_period_ns: u64,
    autostart: bool,
    autopilot: Autopilot,
    waiting_since_ns: u64,
    engaged: bool,
    stream: bool,
    last_tick_seq: u64,
    land_seen: u64,
    land_acked_seq: u64,
    land_pending: Option<(u64, u64)>,
    setpoints_sent: u64,
    commands_sent: u64,
    command_sent_ns: Option<(u16, u64)>,
    rtt: LatencyStats,
    last_mode: Px4Mode,
    last_armed: bool,
    last_offboard: firmware_io::Phase,
    lost_at_ns: Option<u64>,
}

/// What the link side did, for the flight summary.
#[derive(Debug, Clone, Copy)]
pub struct LinkTotals {
    /// The link's counters.
    pub link: LinkStats,
    /// The OFFBOARD phase at the end.
    pub offboard: firmware_io::Phase,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// Commands sent (attempts included).
    pub commands_sent: u64,
}

impl LinkCore {
    /// The link side over an open `link`, with the OFFBOARD timing of `cfg`. With `autostart`
    /// the OFFBOARD sequence (prestream, mode, arm) starts as soon as the autopilot is found.
    pub fn new(link: Link, cfg: &Config, autostart: bool, now_ns: u64) -> LinkCore {
        let offboard_cfg = params::offboard_config(cfg);
        LinkCore {
            link,
            offboard: Offboard::new(offboard_cfg),
            offboard_cfg,
            vstate: VehicleState::default(),
            setpoint_every: params::setpoint_every_ticks(cfg),
            tick_period_ns: params::tick_period_ns(cfg),
            autostart,
            autopilot: Autopilot::Waiting,
            waiting_since_ns: now_ns,
            engaged: false,
            stream: false,
            last_tick_seq: 0,
            land_seen: 0,
            land_acked_seq: 0,
            land_pending: None,
            setpoints_sent: 0,
            commands_sent: 0,
            command_sent_ns: None,
            rtt: LatencyStats::new(),
            last_mode: Px4Mode::Unknown,
            last_armed: false,
            last_offboard: firmware_io::Phase::Idle,
            lost_at_ns: None,
        }
    }

    /// The local UDP address of the link.
    pub fn local_addr(&self) -> Option<std::net::SocketAddr> {
        self.link.local_addr()
    }

    /// The vehicle state as decoded.
    pub fn vehicle_state(&self) -> &VehicleState {
        &self.vstate
    }

    /// The autopilot's lifecycle.
    pub fn autopilot(&self) -> Autopilot {
        self.autopilot
    }

    /// When the autopilot was lost in flight (link clock, ns).
    pub fn lost_at_ns(&self) -> Option<u64> {
        self.lost_at_ns
    }

    /// The link round-trip histogram (COMMAND_LONG -> COMMAND_ACK).
    pub fn round_trips(&self) -> &LatencyStats {
        &self.rtt
    }

    /// Totals for the summary.
    pub fn totals(&self) -> LinkTotals {
        LinkTotals {
            link: *self.link.stats(),
            offboard: self.offboard.phase(),
            setpoints_sent: self.setpoints_sent,
            commands_sent: self.commands_sent,
        }
    }

    fn heartbeat_fresh(&self) -> bool {
        self.vstate
            .heartbeat
            .rx_ns
            .is_some_and(|t| t >= self.waiting_since_ns)
    }

    /// The autopilot's lifecycle: found on its first heartbeat (the OFFBOARD sequence starts
    /// then, not before), refused while armed under another mode, waited for again when lost
    /// before we armed it, lost for good when lost after.
    fn lifecycle(&mut self, now_ns: u64) {
        let hb = self.vstate.heartbeat;
        match self.autopilot {
            Autopilot::Waiting | Autopilot::ArmedElsewhere if self.heartbeat_fresh() => {
                if hb.armed {
                    if self.autopilot != Autopilot::ArmedElsewhere {
                        tracing::warn!(
                            mode = hb.mode.name(),
                            "autopilot found armed in {}: not taking control until it is disarmed",
                            hb.mode.name()
                        );
                        self.autopilot = Autopilot::ArmedElsewhere;
                    }
                } else {
                    tracing::info!(
                        mode = hb.mode.name(),
                        "autopilot found (mode {}, {})",
                        hb.mode.name(),
                        if self.vstate.landed == LandedState::InAir {
                            "in air"
                        } else {
                            "on ground"
                        }
                    );
                    self.autopilot = Autopilot::Found;
                    self.engaged = false;
                    if self.autostart {
                        self.offboard.start(now_ns);
                    }
                }
            }
            Autopilot::Found => {
                if self.offboard.phase() == firmware_io::Phase::Active {
                    self.engaged = true;
                }
                if self.offboard.phase() == firmware_io::Phase::LinkLost {
                    let heard_s = self
                        .vstate
                        .last_rx_ns
                        .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9);
                    if self.engaged {
                        tracing::error!(
                            "autopilot lost in flight: nothing heard for {heard_s:.1} s \
                             (link_loss_timeout_s {:.1}); PX4 flies its own failsafe",
                            self.offboard_cfg.link_loss_timeout_s
                        );
                        self.autopilot = Autopilot::LostInFlight;
                        self.lost_at_ns = Some(now_ns);
                    } else {
                        tracing::warn!(
                            "autopilot lost before take-off (nothing heard for {heard_s:.1} s); \
                             waiting for it again"
                        );
                        self.autopilot = Autopilot::Waiting;
                        self.waiting_since_ns = now_ns;
                        self.offboard = Offboard::new(self.offboard_cfg);
                    }
                }
            }
            _ => {}
        }
    }

    fn console_events(&mut self) {
        let hb = self.vstate.heartbeat;
        if hb.rx_ns.is_some() && hb.mode != self.last_mode {
            tracing::info!("PX4 mode {} -> {}", self.last_mode.name(), hb.mode.name());
            self.last_mode = hb.mode;
        }
        if hb.rx_ns.is_some() && hb.armed != self.last_armed {
            tracing::info!("PX4 {}", if hb.armed { "armed" } else { "disarmed" });
            self.last_armed = hb.armed;
        }
        let ph = self.offboard.phase();
        if ph != self.last_offboard {
            tracing::info!("offboard {:?} -> {:?}", self.last_offboard, ph);
            self.last_offboard = ph;
        }
    }

    /// MAVLink in, the autopilot's lifecycle, the OFFBOARD protocol (its command sent); the view
    /// for the loop.
    pub fn poll(&mut self, now_ns: u64) -> LinkView {
        self.link.poll(now_ns, &mut self.vstate);
        if let (Some((id, sent)), Some(ack)) = (self.command_sent_ns, self.vstate.last_ack) {
            if ack.command == id && ack.rx_ns >= sent {
                self.rtt.record_ns(Stage::LinkRoundTrip, ack.rx_ns - sent);
                self.command_sent_ns = None;
            }
        }
        self.lifecycle(now_ns);
        let off = self.offboard.step(now_ns, &self.vstate);
        self.stream = off.stream_setpoints;
        if let Some((cmd, attempt)) = off.command {
            if self
                .link
                .send_command(cmd, attempt, now_ns)
                .unwrap_or(false)
            {
                self.commands_sent += 1;
                self.command_sent_ns = Some((cmd.id(), now_ns));
            }
        }
        if let Some((seq, sent)) = self.land_pending {
            let acked = self.vstate.last_ack.is_some_and(|a| {
                a.command == firmware_io::Command::Land.id() && a.rx_ns >= sent && a.result == 0
            });
            let landing = self.vstate.heartbeat.mode == Px4Mode::AutoLand
                || matches!(self.offboard.phase(), firmware_io::Phase::Landed);
            if acked || landing {
                self.land_acked_seq = seq;
                self.land_pending = None;
            }
        }
        self.console_events();
        self.view()
    }

    /// The view for the loop (as of the last poll).
    pub fn view(&self) -> LinkView {
        LinkView {
            snapshot: snapshot_of(&self.vstate),
            link_last_heard_ns: self.vstate.last_rx_ns,
            offboard: self.offboard.phase(),
            autopilot: self.autopilot,
            px4_mode: self.vstate.heartbeat.mode,
            armed: self.vstate.armed(),
            landed: self.vstate.landed == LandedState::OnGround,
            land_acked_seq: self.land_acked_seq,
            stats: *self.link.stats(),
        }
    }

    /// The loop's newest output to the autopilot: its land request (NAV_LAND), its setpoint
    /// (once per tick, at `[link].setpoint_rate_hz`, only while the protocol streams), and the
    /// heartbeat when due (CRITICAL when the loop has not ticked for 5 periods).
    pub fn forward(&mut self, now_ns: u64, out: Option<&LoopOut>) {
        let mut health = Health::Boot;
        if let Some(o) = out {
            if o.land_seq != self.land_seen {
                self.land_seen = o.land_seq;
                if self.autopilot == Autopilot::Found {
                    self.offboard.land(now_ns);
                    self.land_pending = Some((o.land_seq, now_ns));
                }
            }
            if o.tick_seq != self.last_tick_seq {
                self.last_tick_seq = o.tick_seq;
                if let Some(sp) = &o.setpoint {
                    let due = o.tick_seq % u64::from(self.setpoint_every) == 0;
                    if self.stream
                        && due
                        && self
                            .link
                            .send_setpoint(&setpoint_of(sp), now_ns)
                            .unwrap_or(false)
                    {
                        self.offboard.note_setpoint_sent(now_ns);
                        self.setpoints_sent += 1;
                    }
                }
            }
            let stalled = now_ns.saturating_sub(o.tick_ns) > 5 * self.tick_period_ns;
            health = if stalled { Health::Critical } else { o.health };
        }
        if self.link.heartbeat_due(now_ns) {
            let _ = self.link.send_heartbeat(health, now_ns);
        }
    }
}
