//! Injected time: the [`Clock`] trait, the flight clock ([`MonotonicClock`]) and the steppable
//! simulated clock ([`SimClock`]).
//!
//! ## Why
//! Every component that needs "now" is handed a clock instead of reading one, so tests, replays and
//! the HIL harness can step time by hand and the same inputs give the same outputs.
//!
//! ## Time base
//! Nanoseconds since an arbitrary epoch, monotonic, as `u64`. [`MonotonicClock`] reads
//! `CLOCK_MONOTONIC` directly (not `Instant`), so two processes on one machine agree on the value:
//! the kill -9 test of the flight log compares a child's log timestamps with the parent's clock.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// A source of monotonic time in nanoseconds since an arbitrary epoch.
///
/// Implementations must be cheap (called several times per tick), never go backwards, and never
/// allocate or block.
pub trait Clock: Send + Sync {
    /// Monotonic nanoseconds since this clock's epoch.
    fn now_ns(&self) -> u64;

    /// Sleep until `now_ns() >= deadline_ns` (an absolute deadline on this clock).
    ///
    /// The default polls `now_ns` with 50 us naps, which suits a clock advanced by another thread
    /// (a [`SimClock`] stepped by a test). [`MonotonicClock`] overrides it with
    /// `clock_nanosleep(TIMER_ABSTIME)`. [`SimClock`] overrides it by jumping to the deadline.
    fn sleep_until_ns(&self, deadline_ns: u64) {
        while self.now_ns() < deadline_ns {
            std::thread::sleep(std::time::Duration::from_micros(50));
        }
    }
}

impl<C: Clock + ?Sized> Clock for Arc<C> {
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
    fn sleep_until_ns(&self, deadline_ns: u64) {
        (**self).sleep_until_ns(deadline_ns)
    }
}

/// Read `CLOCK_MONOTONIC` in nanoseconds (the epoch is the kernel's, shared by all processes).
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always supported on Linux,
    // so the call cannot fail and only writes into `ts`.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// The flight clock: `CLOCK_MONOTONIC`, with absolute-deadline sleeps.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl MonotonicClock {
    /// The flight clock (stateless; every instance reads the same kernel clock).
    pub fn new() -> Self {
        MonotonicClock
    }

    /// Sleep until `CLOCK_MONOTONIC >= deadline_ns` with `clock_nanosleep(TIMER_ABSTIME)`,
    /// retrying on `EINTR`. Returns at once when the deadline has passed. Absolute deadlines do not
    /// accumulate drift the way relative sleeps do.
    pub fn sleep_until_ns(&self, deadline_ns: u64) {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; with TIMER_ABSTIME the remaining-time pointer is
            // unused and may be null.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            // clock_nanosleep returns the error number instead of setting errno.
            if rc != libc::EINTR {
                return;
            }
        }
    }
}

impl MonotonicClock {
    /// Like [`MonotonicClock::sleep_until_ns`], but sleeps only until `guard_ns` before the
    /// deadline and busy-waits the rest (`spin_loop` hints). On a virtual machine or a CPU in a
    /// deep idle state the wake-up from a timer can take hundreds of microseconds; a thread
    /// already running when its deadline passes does not pay that. Costs up to `guard_ns` of CPU
    /// per call (e.g. 300 us per 10 ms period = 3 % of the loop's core). `guard_ns = 0` is the
    /// plain sleep.
    pub fn sleep_until_spin_ns(&self, deadline_ns: u64, guard_ns: u64) {
        if guard_ns == 0 {
            return self.sleep_until_ns(deadline_ns);
        }
        let wake = deadline_ns.saturating_sub(guard_ns);
        if monotonic_now_ns() < wake {
            self.sleep_until_ns(wake);
        }
        while monotonic_now_ns() < deadline_ns {
            std::hint::spin_loop();
        }
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_now_ns()
    }
    fn sleep_until_ns(&self, deadline_ns: u64) {
        MonotonicClock::sleep_until_ns(self, deadline_ns)
    }
}

/// A steppable clock for tests, replays and HIL: time moves only when told to.
///
/// Clones share one time value (an `Arc<AtomicU64>`), so a test keeps a clone and steps the clock
/// that a thread under test reads.
#[derive(Debug, Clone, Default)]
pub struct SimClock {
    t_ns: Arc<AtomicU64>,
}

impl SimClock {
    /// A simulated clock reading `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        SimClock {
            t_ns: Arc::new(AtomicU64::new(start_ns)),
        }
    }

    /// Move time forward by `dt_ns` (saturating at `u64::MAX`).
    pub fn advance_ns(&self, dt_ns: u64) {
        let _ = self
            .t_ns
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |t| {
                Some(t.saturating_add(dt_ns))
            });
    }

    /// Wait (polling with 50 us naps) until another thread has advanced the clock to
    /// `deadline_ns`, without moving it: for a thread under test whose time a test steps by hand.
    /// [`Clock::sleep_until_ns`] on a `SimClock` jumps instead.
    pub fn wait_until_ns(&self, deadline_ns: u64) {
        while self.now_ns() < deadline_ns {
            std::thread::sleep(std::time::Duration::from_micros(50));
        }
    }

    /// Set the time to `t_ns`. A value earlier than now is ignored (the clock stays monotonic).
    pub fn set_ns(&self, t_ns: u64) {
        self.t_ns.fetch_max(t_ns, Ordering::AcqRel);
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> u64 {
        self.t_ns.load(Ordering::Acquire)
    }
    /// Simulated sleep: jump the clock to the deadline (never backwards) and return at once, so a
    /// loop driven by a `SimClock` runs as fast as it can, deterministically.
    fn sleep_until_ns(&self, deadline_ns: u64) {
        self.set_ns(deadline_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_steps_and_is_shared_by_clones() {
        let c = SimClock::new(5);
        let d = c.clone();
        c.advance_ns(10);
        assert_eq!(d.now_ns(), 15);
        d.set_ns(100);
        assert_eq!(c.now_ns(), 100);
        c.set_ns(50); // backwards: ignored
        assert_eq!(c.now_ns(), 100);
        c.sleep_until_ns(250);
        assert_eq!(c.now_ns(), 250);
        let dynclock: Arc<dyn Clock> = Arc::new(c.clone());
        assert_eq!(dynclock.now_ns(), 250);
    }

    #[test]
    fn sim_clock_wait_until_returns_once_another_thread_advanced_it() {
        let c = SimClock::new(0);
        let d = c.clone();
        let waiter = std::thread::spawn(move || {
            d.wait_until_ns(1_000);
            d.now_ns()
        });
        for _ in 0..10 {
            std::thread::sleep(std::time::Duration::from_millis(1));
            c.advance_ns(100);
        }
        assert_eq!(waiter.join().unwrap(), 1_000);
    }

    #[test]
    fn monotonic_clock_sleeps_to_absolute_deadline() {
        let c = MonotonicClock::new();
        let t0 = c.now_ns();
        let deadline = t0 + 2_000_000;
        c.sleep_until_ns(deadline);
        let t1 = c.now_ns();
        assert!(t1 >= deadline, "woke at {t1} before deadline {deadline}");
        // A past deadline returns at once (no assertion on how fast: that is a bench's job).
        c.sleep_until_ns(t0);
        assert!(c.now_ns() >= t1);
    }
}
