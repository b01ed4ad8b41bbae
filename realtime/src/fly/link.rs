//! The link thread of `fly`: owns the MAVLink link and the OFFBOARD protocol, publishes the
//! state slot, forwards the planner loop's setpoints (never one of its own) and reports the
//! loop's health in its heartbeat.

use super::{LinkView, Shared};
use crate::clock::Clock;
use crate::stack::{setpoint_of, snapshot_of};
use crate::stats::{LatencyStats, Stage};
use firmware_io::{Health, LandedState, Link, Offboard, VehicleState};
use std::sync::atomic::Ordering;
use std::sync::Arc;

pub(super) struct LinkResult {
    pub(super) link: firmware_io::LinkStats,
    pub(super) offboard: firmware_io::Phase,
    pub(super) setpoints_sent: u64,
    pub(super) commands_sent: u64,
    pub(super) rtt: LatencyStats,
}

pub(super) fn link_thread(
    sh: Arc<Shared>,
    mut link: Link,
    mut offboard: Offboard,
    setpoint_every: u32,
) -> LinkResult {
    let mut vs = VehicleState::default();
    let mut rtt = LatencyStats::new();
    let (mut setpoints_sent, mut commands_sent) = (0u64, 0u64);
    let (mut last_tick_seq, mut land_seen) = (0u64, 0u64);
    let mut cmd_sent: Option<(u16, u64)> = None;
    offboard.start(sh.clock.now_ns());
    while !sh.stop.load(Ordering::Acquire) {
        let now = sh.clock.now_ns();
        link.poll(now, &mut vs);
        if let (Some((id, sent)), Some(ack)) = (cmd_sent, vs.last_ack) {
            if ack.command == id && ack.rx_ns >= sent {
                rtt.record_ns(Stage::LinkRoundTrip, ack.rx_ns - sent);
                cmd_sent = None;
            }
        }
        let off = offboard.step(now, &vs);
        if let Some((cmd, attempt)) = off.command {
            if link.send_command(cmd, attempt, now).unwrap_or(false) {
                commands_sent += 1;
                cmd_sent = Some((cmd.id(), now));
            }
        }
        sh.link_view.publish(LinkView {
            snapshot: snapshot_of(&vs),
            link_last_heard_ns: vs.last_rx_ns,
            offboard: Some(offboard.phase()),
            armed: vs.armed(),
            landed: vs.landed == LandedState::OnGround,
            stats: *link.stats(),
        });
        let out = sh.loop_out.read().map(|s| s.value);
        let mut health = Health::Boot;
        if let Some(o) = out {
            if o.land_seq != land_seen {
                land_seen = o.land_seq;
                offboard.land(now);
            }
            // forward the loop's newest setpoint once; never make one up
            if o.tick_seq != last_tick_seq {
                last_tick_seq = o.tick_seq;
                if let Some(sp) = o.setpoint {
                    let due = o.tick_seq % u64::from(setpoint_every) == 0;
                    if off.stream_setpoints
                        && due
                        && link.send_setpoint(&setpoint_of(&sp), now).unwrap_or(false)
                    {
                        offboard.note_setpoint_sent(now);
                        setpoints_sent += 1;
                    }
                }
            }
            let stalled = now.saturating_sub(o.tick_ns) > 5 * sh.tick_period_ns;
            health = if stalled { Health::Critical } else { o.health };
        }
        if link.heartbeat_due(now) {
            let _ = link.send_heartbeat(health, now);
        }
        sh.clock.sleep_until_ns(now + 1_000_000);
    }
    LinkResult {
        link: *link.stats(),
        offboard: offboard.phase(),
        setpoints_sent,
        commands_sent,
        rtt,
    }
}
