//! Scheduling of the stack's threads: SCHED_FIFO and CPU pinning for the planner loop when the
//! system permits them, a lowered priority for inference — and a warning, never a failure, when
//! it does not.
//!
//! ## Why warn and continue
//! SCHED_FIFO needs root or `CAP_SYS_NICE` (or an `rtprio` limit); a developer machine often has
//! neither. The stack still flies under normal scheduling, only with worse wake-up lateness, which
//! the latency histograms then show.

/// What was applied to the calling thread.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SchedOutcome {
    /// SCHED_FIFO priority in force (`None`: normal scheduling).
    pub fifo_priority: Option<u8>,
    /// Core the thread is pinned to (`None`: not pinned).
    pub pinned_core: Option<usize>,
    /// Why a request was refused (one line each).
    pub warnings: Vec<String>,
}

/// Puts the calling thread under SCHED_FIFO at `priority` (0 = leave it under normal
/// scheduling) and pins it to `core` (`< 0` = not pinned). Refusals are returned as warnings and
/// logged; the thread keeps running either way.
pub fn make_realtime(priority: u8, core: i32) -> SchedOutcome {
    let mut out = SchedOutcome::default();
    if priority > 0 {
        let param = libc::sched_param {
            sched_priority: i32::from(priority.min(99)),
        };
        // SAFETY: `pthread_self()` is the calling thread, always valid; `param` is a valid,
        // initialised sched_param that the call only reads.
        let rc =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc == 0 {
            out.fifo_priority = Some(priority.min(99));
        } else {
            out.warnings.push(format!(
                "SCHED_FIFO priority {priority} refused ({}); running under normal scheduling",
                std::io::Error::from_raw_os_error(rc)
            ));
        }
    }
    if core >= 0 {
        let id = core as usize;
        let exists =
            core_affinity::get_core_ids().is_some_and(|ids| ids.iter().any(|c| c.id == id));
        if exists && core_affinity::set_for_current(core_affinity::CoreId { id }) {
            out.pinned_core = Some(id);
        } else {
            out.warnings.push(format!(
                "pinning to core {core} refused or no such core; not pinned"
            ));
        }
    }
    for w in &out.warnings {
        tracing::warn!("{w}");
    }
    out
}

/// Lowers the calling thread's priority to `nice` (19 = lowest) under normal scheduling: the
/// inference thread. A refusal is logged and ignored.
pub fn make_background(nice: i32) {
    // SAFETY: gettid has no preconditions.
    let tid = unsafe { libc::syscall(libc::SYS_gettid) } as libc::id_t;
    // SAFETY: setpriority on our own thread id with a plain integer; no memory is passed.
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, tid, nice) };
    if rc != 0 {
        tracing::warn!(
            "setpriority(nice {nice}) refused: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// Locks every page of the process into RAM, now and for what it maps later
/// (`mlockall(MCL_CURRENT | MCL_FUTURE)`), so that the planner loop never waits for a page
/// fault served from disk. `fly` calls it at start-up when `loop.realtime_priority > 0`.
///
/// # Errors
/// The kernel refused: the text names the error, the process's `RLIMIT_MEMLOCK` and how to
/// raise it (`LimitMEMLOCK=infinity` in the systemd unit, `ulimit -l unlimited`, or
/// `CAP_IPC_LOCK`).
pub fn lock_memory() -> Result<(), String> {
    // SAFETY: mlockall takes two flag bits and no pointers; it changes only how this process's
    // pages are kept in memory, never their contents or addresses.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Ok(())
    } else {
        Err(lock_refused(
            &std::io::Error::last_os_error(),
            memlock_limit(),
        ))
    }
}

/// The soft `RLIMIT_MEMLOCK` of this process, bytes (`None`: unlimited or unreadable).
fn memlock_limit() -> Option<u64> {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one `rlimit` into the valid, exclusively borrowed `lim`.
    let rc = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lim) };
    (rc == 0 && lim.rlim_cur != libc::RLIM_INFINITY).then_some(lim.rlim_cur)
}

fn lock_refused(err: &std::io::Error, limit_bytes: Option<u64>) -> String {
    let limit = match limit_bytes {
        Some(b) => format!("RLIMIT_MEMLOCK is {} KiB", b / 1024),
        None => "RLIMIT_MEMLOCK is unlimited or unreadable".to_string(),
    };
    format!(
        "mlockall(MCL_CURRENT | MCL_FUTURE) refused: {err}; {limit}: raise it \
         (LimitMEMLOCK=infinity in the systemd unit, `ulimit -l unlimited` in a shell) \
         or grant CAP_IPC_LOCK"
    )
}

/// Number of cores this process may run on.
pub fn available_cores() -> usize {
    core_affinity::get_core_ids().map_or(1, |ids| ids.len().max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_are_warnings_not_failures() {
        // on a thread of its own, so the test runner's thread keeps its policy
        let out = std::thread::spawn(|| {
            let o = make_realtime(10, 9_999);
            // whatever the permissions, either FIFO was applied or a warning says why
            assert!(o.fifo_priority == Some(10) || !o.warnings.is_empty());
            assert_eq!(o.pinned_core, None, "there is no core 9999");
            make_background(19);
            o
        })
        .join()
        .expect("thread");
        assert!(out.warnings.iter().any(|w| w.contains("core 9999")));
        assert!(available_cores() >= 1);
    }

    #[test]
    fn a_refused_lock_names_the_limit_and_how_to_raise_it() {
        let e = lock_refused(
            &std::io::Error::from_raw_os_error(libc::ENOMEM),
            Some(8 << 20),
        );
        for part in [
            "mlockall",
            "RLIMIT_MEMLOCK is 8192 KiB",
            "LimitMEMLOCK",
            "CAP_IPC_LOCK",
        ] {
            assert!(e.contains(part), "`{part}` missing from: {e}");
        }
        let e = lock_refused(&std::io::Error::from_raw_os_error(libc::EPERM), None);
        assert!(e.contains("unlimited or unreadable"), "{e}");
    }
}
