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
}
