//! The simulated PX4 in real time: a thread paced by the wall clock, with late start, kill and
//! reboot.
//!
//! ## Overview
//! [`spawn_realtime`] opens the transport at once (so a bind error comes back to the caller and
//! the port is held) and runs [`SimPx4Link`] in a thread: read, bring the simulated clock up to
//! the wall clock, handle, send, sleep one tick. [`RealtimeConfig::start_delay_s`] boots the
//! simulated PX4 that long after the spawn: until then it sends nothing and everything that
//! arrives is discarded (the real PX4 was not running to read it), and its clock starts at 0 at
//! boot. [`RealtimeHandle::kill`] ends it as SIGKILL ends PX4: nothing more is sent, not even
//! what was due; the socket closes. [`RealtimeHandle::restart`] kills it and boots a fresh one
//! on the same address (state from scratch: on the ground, disarmed, boot clock at 0).
//!
//! On UDP the sends go to the configured remote whether or not anybody listens there; the
//! "connection refused" that an unreachable port reports on a later call is ignored.

use super::commander::{LandedState, SystemStatus};
use super::core::{SimPx4Config, SimPx4Core, SimPx4Stats};
use super::mavlink_peer::{LinkError, SimPx4Link, Transport};
use super::rtl::RtlPhase;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Configuration of the real-time runner.
#[derive(Debug, Clone, PartialEq)]
pub struct RealtimeConfig {
    /// The simulated PX4.
    pub sim: SimPx4Config,
    /// The wire.
    pub transport: Transport,
    /// Simulated seconds per wall second (1.0 = real time).
    pub speed: f64,
    /// Wall-clock period of the loop [s].
    pub tick_s: f64,
    /// Wall time from the spawn to the boot of the simulated PX4 [s] (0 = at once). Before it,
    /// nothing is sent and what arrives is discarded.
    pub start_delay_s: f64,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            sim: SimPx4Config::default(),
            transport: Transport::default(),
            speed: 1.0,
            tick_s: 0.002,
            start_delay_s: 0.0,
        }
    }
}

impl RealtimeConfig {
    /// The simulated PX4 as the real PX4 SITL of `shared/data/px4_sitl_fly` behaved
    /// ([`SimPx4Config::px4_sitl`]), on `transport`.
    pub fn px4_sitl(transport: Transport) -> Self {
        Self {
            sim: SimPx4Config::px4_sitl(),
            transport,
            ..Self::default()
        }
    }
}

/// A snapshot of the running simulation, refreshed every tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealtimeStatus {
    /// Whether the simulated PX4 has booted (false during `start_delay_s`).
    pub booted: bool,
    /// Simulated time since boot [s].
    pub time_s: f64,
    /// Armed.
    pub armed: bool,
    /// HEARTBEAT custom_mode now.
    pub custom_mode: u32,
    /// HEARTBEAT system_status now.
    pub system_status: SystemStatus,
    /// EXTENDED_SYS_STATE landed state now.
    pub landed_state: LandedState,
    /// Phase of the return while in AUTO_RTL.
    pub rtl_phase: Option<RtlPhase>,
    /// Ground-truth position NED [m].
    pub p_ned_m: [f64; 3],
    /// Failsafe activations.
    pub failsafe_count: u32,
    /// Simulated time of the last failsafe [s].
    pub last_failsafe_s: Option<f64>,
    /// Simulated arrival time of the last setpoint [s].
    pub last_setpoint_s: Option<f64>,
    /// Counters.
    pub stats: SimPx4Stats,
}

/// Handle of a running real-time simulation.
pub struct RealtimeHandle {
    stop: Arc<AtomicBool>,
    kill: Arc<AtomicBool>,
    status: Arc<Mutex<RealtimeStatus>>,
    join: Option<JoinHandle<Result<SimPx4Stats, LinkError>>>,
    local_addr: Option<SocketAddr>,
    cfg: RealtimeConfig,
}

impl RealtimeHandle {
    /// The latest status.
    pub fn status(&self) -> RealtimeStatus {
        match self.status.lock() {
            Ok(s) => *s,
            Err(p) => *p.into_inner(),
        }
    }

    /// The bound UDP address (None on serial).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.local_addr
    }

    /// The configuration it was started with.
    pub fn config(&self) -> &RealtimeConfig {
        &self.cfg
    }

    /// Whether the thread has ended (an error, or a panic).
    pub fn is_finished(&self) -> bool {
        self.join.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Stops the thread (after the tick in progress, which still sends what is due) and
    /// returns the final counters.
    ///
    /// # Errors
    /// The error that ended the loop, or [`LinkError::Runner`] if it panicked.
    pub fn stop(mut self) -> Result<SimPx4Stats, LinkError> {
        self.stop.store(true, Ordering::SeqCst);
        self.join_thread()
    }

    /// Kills the simulated PX4 as SIGKILL kills PX4: from now on nothing is sent (what was due
    /// is dropped), the socket or device is closed when this returns.
    ///
    /// # Errors
    /// As [`stop`](Self::stop).
    pub fn kill(mut self) -> Result<SimPx4Stats, LinkError> {
        self.kill.store(true, Ordering::SeqCst);
        self.join_thread()
    }

    /// Kills this one and boots a fresh simulated PX4 on the same address (UDP: the address it
    /// had bound, also when the configuration said port 0; serial: the same device), with the
    /// same configuration and a boot `start_delay_s` after the kill. State from scratch: on the
    /// ground, disarmed, boot clock at 0. Returns the new handle (the old counters are lost).
    ///
    /// # Errors
    /// When the transport cannot be opened again.
    pub fn restart(self, start_delay_s: f64) -> Result<RealtimeHandle, LinkError> {
        let mut cfg = self.cfg.clone();
        if let (Transport::Udp { local, .. }, Some(bound)) = (&mut cfg.transport, self.local_addr) {
            *local = bound;
        }
        cfg.start_delay_s = start_delay_s;
        // A thread that already failed has nothing left to kill; its error is not ours now.
        let _ = self.kill();
        spawn_realtime(cfg)
    }

    fn join_thread(&mut self) -> Result<SimPx4Stats, LinkError> {
        match self.join.take() {
            Some(j) => j
                .join()
                .map_err(|_| LinkError::Runner("thread panicked".into()))?,
            None => Err(LinkError::Runner("already stopped".into())),
        }
    }
}

impl Drop for RealtimeHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

fn snapshot(link: &SimPx4Link, booted: bool) -> RealtimeStatus {
    let v = link.core().vehicle();
    let p = v.truth().p_ned_m;
    RealtimeStatus {
        booted,
        time_s: v.time_s(),
        armed: v.armed(),
        custom_mode: v.mode().custom_mode(),
        system_status: v.system_status(v.time_s()),
        landed_state: v.landed_state(),
        rtl_phase: v.rtl_phase(),
        p_ned_m: [p.x, p.y, p.z],
        failsafe_count: v.failsafe_count(),
        last_failsafe_s: v.last_failsafe_s(),
        last_setpoint_s: v.last_setpoint_s(),
        stats: link.core().stats(),
    }
}

/// Opens the transport and runs the simulated PX4 in a thread, paced by the wall clock, booting
/// it `cfg.start_delay_s` from now.
///
/// # Errors
/// When the transport cannot be opened (the thread is not started then).
pub fn spawn_realtime(cfg: RealtimeConfig) -> Result<RealtimeHandle, LinkError> {
    let mut link = SimPx4Link::open(SimPx4Core::new(cfg.sim.clone()), &cfg.transport)?;
    let local_addr = link.local_addr();
    let stop = Arc::new(AtomicBool::new(false));
    let kill = Arc::new(AtomicBool::new(false));
    let status = Arc::new(Mutex::new(snapshot(&link, false)));
    let (stop2, kill2, status2) = (stop.clone(), kill.clone(), status.clone());
    let speed = if cfg.speed.is_finite() && cfg.speed > 0.0 {
        cfg.speed
    } else {
        1.0
    };
    let tick = Duration::from_secs_f64(cfg.tick_s.clamp(0.0005, 0.05));
    let delay = Duration::from_secs_f64(if cfg.start_delay_s.is_finite() {
        cfg.start_delay_s.clamp(0.0, 3600.0)
    } else {
        0.0
    });
    let ended = move || stop2.load(Ordering::SeqCst) || kill2.load(Ordering::SeqCst);
    let killed = {
        let k = kill.clone();
        move || k.load(Ordering::SeqCst)
    };
    let join = std::thread::Builder::new()
        .name("px4sim".into())
        .spawn(move || -> Result<SimPx4Stats, LinkError> {
            let boot_at = Instant::now() + delay;
            // Not booted yet: nobody reads the socket, nothing is sent.
            loop {
                link.discard_incoming();
                if ended() {
                    return Ok(link.core().stats());
                }
                let now = Instant::now();
                if now >= boot_at {
                    break;
                }
                std::thread::sleep(tick.min(boot_at - now));
            }
            let start = Instant::now();
            let mut next = start;
            while !ended() {
                // Read first, then bring the simulated clock up to the wall clock of that
                // moment, then handle: what was read is stamped with the time it was in hand
                // (as PX4 stamps reception on its own clock), never with the time of the tick
                // before, which is older by however long the read or a descheduling took.
                link.read_incoming()?;
                let target = start.elapsed().as_secs_f64() * speed;
                let dt = target - link.core().time_s();
                if dt > 0.0 {
                    link.step(dt);
                }
                let now = link.core().time_s();
                link.handle_incoming(now);
                if killed() {
                    break;
                }
                link.flush_outgoing()?;
                if let Ok(mut s) = status2.lock() {
                    *s = snapshot(&link, true);
                }
                next += tick;
                let now = Instant::now();
                if next > now {
                    std::thread::sleep(next - now);
                } else {
                    next = now;
                }
            }
            Ok(link.core().stats())
        })
        .map_err(|e| LinkError::Runner(e.to_string()))?;
    Ok(RealtimeHandle {
        stop,
        kill,
        status,
        join: Some(join),
        local_addr,
        cfg,
    })
}
