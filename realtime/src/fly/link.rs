//! The link thread of `fly`: the tick core's link side ([`LinkCore`]) every millisecond —
//! MAVLink in, the autopilot's lifecycle and the OFFBOARD protocol, the view published for the
//! loop, the loop's newest setpoint forwarded (never one of its own), the heartbeat with the
//! loop's health.

use super::Shared;
use crate::clock::Clock;
use crate::loop_core::LinkCore;
use std::sync::atomic::Ordering;

pub(super) fn link_thread(sh: &Shared, mut core: LinkCore) -> LinkCore {
    while !sh.stop.load(Ordering::Acquire) {
        let now = sh.clock.now_ns();
        let view = core.poll(now);
        sh.link_view.publish(view);
        let out = sh.loop_out.read().map(|s| s.value);
        core.forward(now, out.as_ref());
        sh.clock.sleep_until_ns(now + 1_000_000);
    }
    core
}
