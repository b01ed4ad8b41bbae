//! Latest-value slots and a newest-wins mailbox: how threads of different priorities hand data to
//! each other without locks.
//!
//! ## Overview
//! - [`LatestSlot<T>`]: one writer, any number of readers, `T: Copy`. The writer is wait-free (it
//!   never waits for a reader); a reader never blocks (it retries a bounded number of times when
//!   the writer lapped it). Used for vehicle state, reference metadata, status snapshots.
//! - [`SlotReader<T>`]: a reader with a memory of the last good value, which it returns when a
//!   read is contended past the bound, and which tells whether the value is new.
//! - [`Heartbeat`]: a wait-free "last heard at" time for the failsafe inputs.
//! - [`NewestWins<T>`]: a capacity-1 mailbox for values that are not `Copy` (polylines): `put`
//!   replaces whatever is waiting and hands the displaced value back to the producer.
//!
//! ## Design: a double-buffered seqlock
//! The slot holds two buffers, each guarded by its own sequence number. Publish `v` (the v-th
//! publication) writes buffer `v % 2`: mark its sequence odd, write, then store `2 * v` into it and
//! `v` into the global version. The latest complete value therefore stays readable in the *other*
//! buffer while a write is in progress, so a reader only retries when the writer published twice
//! during one read (it lapped the reader). The reader checks the buffer's sequence before and after
//! copying; a mismatch means the copy may be torn and is thrown away.
//!
//! Copying a value that may be concurrently written uses `ptr::read_volatile` into a
//! `MaybeUninit<T>` between fences, the same approach as crossbeam's `AtomicCell` fallback and the
//! Linux kernel's seqlocks; the copy becomes a `T` only when the sequence proves it was not written
//! during the read (so a torn mix of two values, which may not even be a valid `T`, is never
//! materialised), and `T: Copy` means a discarded copy has no destructor to run.
//!
//! ## Why not a triple buffer
//! A triple buffer is wait-free for both sides but admits one reader; the state slot has several
//! (planner loop, control server, logger).
//!
//! ## Why `NewestWins` is a crossbeam `ArrayQueue` of capacity 1
//! It is lock-free (no mutex a low-priority thread could hold while the planner waits), needs no
//! `unsafe` of ours, and `force_push` implements drop-oldest. The displaced value is returned to
//! the producer (the low-priority inference thread), so its destructor — possibly a deallocation —
//! runs there and not on the planner thread.

use crossbeam::queue::ArrayQueue;
use std::cell::UnsafeCell;
// Under `--cfg loom` the atomics, fences and spin hints are loom's so that
// realtime/tests/loom_slot.rs can model-check the protocol (scripts/loom); the normal build is
// unchanged. The data copy itself stays a volatile copy, which loom does not model (see
// docs/fuzzing.md); `SeqlockModel` in that test mirrors the orderings of `publish` and
// `try_read_once` with atomic data: change both together.
#[cfg(loom)]
use loom::hint::spin_loop;
#[cfg(loom)]
use loom::sync::atomic::{fence, AtomicBool, AtomicU64, Ordering};
#[cfg(not(loom))]
use std::hint::spin_loop;
#[cfg(not(loom))]
use std::sync::atomic::{fence, AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// How many times [`LatestSlot::read`] retries a read the writer interfered with before giving up.
pub const MAX_READ_ATTEMPTS: u32 = 64;

/// A value and the publication it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped<T> {
    /// The value.
    pub value: T,
    /// Publication number: 1 for the first `publish`, +1 for each later one.
    pub version: u64,
}

/// A single-writer, multi-reader latest-value slot (double-buffered seqlock); see the module doc.
pub struct LatestSlot<T: Copy + Send> {
    /// Number of completed publications (0 = nothing published yet).
    version: AtomicU64,
    /// Per-buffer sequence: `2 * v` once publication `v` is complete, odd while being written.
    seq: [AtomicU64; 2],
    bufs: [UnsafeCell<T>; 2],
    /// Guards against two concurrent writers (a contract violation that would otherwise let a
    /// reader accept a torn value). Uncontended in correct use, so the writer stays wait-free.
    writing: AtomicBool,
}

// SAFETY: readers only ever obtain copies of `T` (never `&T`), and a copy is only returned when the
// sequence check proves no write overlapped it; writers are serialised by `writing`. Moving copies
// of `T` between threads needs `T: Send`, which the bound requires.
unsafe impl<T: Copy + Send> Sync for LatestSlot<T> {}

impl<T: Copy + Send + Default> Default for LatestSlot<T> {
    fn default() -> Self {
        Self::new(T::default())
    }
}

impl<T: Copy + Send> LatestSlot<T> {
    /// An empty slot. `init` fills the buffers (so no uninitialised memory exists) but is never
    /// returned by [`read`](Self::read): until the first `publish`, `read` returns `None`.
    pub fn new(init: T) -> Self {
        LatestSlot {
            version: AtomicU64::new(0),
            seq: [AtomicU64::new(0), AtomicU64::new(0)],
            bufs: [UnsafeCell::new(init), UnsafeCell::new(init)],
            writing: AtomicBool::new(false),
        }
    }

    /// A slot that already holds `v` as publication 1.
    pub fn with_value(v: T) -> Self {
        let s = Self::new(v);
        s.publish(v);
        s
    }

    /// Publish `v` as the latest value. Wait-free for a single writer; never allocates.
    ///
    /// Intended for one writer thread. A second concurrent writer is memory-safe (it spins until
    /// the first one is done) but loses the wait-free guarantee.
    pub fn publish(&self, v: T) {
        while self
            .writing
            .compare_exchange_weak(false, true, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            spin_loop();
        }
        let n = self.version.load(Ordering::Relaxed) + 1;
        let b = (n % 2) as usize;
        self.seq[b].store(2 * n - 1, Ordering::Relaxed);
        // Order the odd marker before the data writes.
        fence(Ordering::Release);
        // SAFETY: only the holder of `writing` writes `bufs`; readers copy with volatile reads and
        // discard a copy whose sequence changed, so no reader observes this write as a valid value.
        unsafe { std::ptr::write_volatile(self.bufs[b].get(), v) };
        self.seq[b].store(2 * n, Ordering::Release);
        self.version.store(n, Ordering::Release);
        self.writing.store(false, Ordering::Release);
    }

    /// Number of completed publications (0 before the first `publish`).
    pub fn version(&self) -> u64 {
        self.version.load(Ordering::Acquire)
    }

    /// The latest value, or `None` before the first publication or if the writer lapped this
    /// reader [`MAX_READ_ATTEMPTS`] times in a row (use a [`SlotReader`] to get the previous value
    /// instead). Never blocks, never allocates.
    pub fn read(&self) -> Option<Stamped<T>> {
        for _ in 0..MAX_READ_ATTEMPTS {
            match self.try_read_once() {
                ReadOnce::Empty => return None,
                ReadOnce::Value(s) => return Some(s),
                ReadOnce::Torn => spin_loop(),
            }
        }
        None
    }

    fn try_read_once(&self) -> ReadOnce<T> {
        let n = self.version.load(Ordering::Acquire);
        if n == 0 {
            return ReadOnce::Empty;
        }
        let b = (n % 2) as usize;
        let s1 = self.seq[b].load(Ordering::Acquire);
        if s1 != 2 * n {
            return ReadOnce::Torn;
        }
        // SAFETY: the pointer is valid and aligned for `T` for the slot's lifetime. The writer may
        // be writing this buffer concurrently, so the copy is taken as `MaybeUninit<T>`: a torn
        // copy (bytes from two publications, possibly an invalid `T`) is never turned into a `T`.
        let raw = unsafe {
            std::ptr::read_volatile(self.bufs[b].get() as *const std::mem::MaybeUninit<T>)
        };
        // Order the data reads before the second sequence load.
        fence(Ordering::Acquire);
        let s2 = self.seq[b].load(Ordering::Relaxed);
        if s1 == s2 {
            // SAFETY: the sequence did not change during the copy, so no write overlapped it and
            // `raw` holds the complete value of publication `n`.
            let value = unsafe { raw.assume_init() };
            ReadOnce::Value(Stamped { value, version: n })
        } else {
            ReadOnce::Torn
        }
    }
}

enum ReadOnce<T> {
    Empty,
    Torn,
    Value(Stamped<T>),
}

/// A reader of a [`LatestSlot`] that remembers the last value it read.
pub struct SlotReader<T: Copy + Send> {
    slot: Arc<LatestSlot<T>>,
    last: Option<Stamped<T>>,
}

impl<T: Copy + Send> SlotReader<T> {
    /// A reader of `slot` that has seen nothing yet.
    pub fn new(slot: Arc<LatestSlot<T>>) -> Self {
        SlotReader { slot, last: None }
    }

    /// The latest value; when the read is contended past the bound, the previous good value.
    /// `None` only before the first publication.
    pub fn read(&mut self) -> Option<Stamped<T>> {
        if let Some(s) = self.slot.read() {
            self.last = Some(s);
        }
        self.last
    }

    /// Like [`read`](Self::read) but only returns a value newer than the last one returned.
    pub fn read_new(&mut self) -> Option<Stamped<T>> {
        let before = self.last.map(|s| s.version);
        match self.read() {
            Some(s) if Some(s.version) != before => Some(s),
            _ => None,
        }
    }

    /// The last value this reader returned, without reading the slot.
    pub fn last(&self) -> Option<Stamped<T>> {
        self.last
    }
}

/// A capacity-1, newest-wins mailbox for values that need not be `Copy` (see the module doc).
pub struct NewestWins<T> {
    q: ArrayQueue<T>,
    replaced: AtomicU64,
    put_count: AtomicU64,
}

impl<T> Default for NewestWins<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T> NewestWins<T> {
    /// An empty mailbox.
    pub fn new() -> Self {
        NewestWins {
            q: ArrayQueue::new(1),
            replaced: AtomicU64::new(0),
            put_count: AtomicU64::new(0),
        }
    }

    /// Leave `v` for the consumer, replacing a value not yet taken; the replaced value is returned
    /// so that the producer drops (or recycles) it on its own thread. Lock-free, never blocks.
    pub fn put(&self, v: T) -> Option<T> {
        self.put_count.fetch_add(1, Ordering::Relaxed);
        let old = self.q.force_push(v);
        if old.is_some() {
            self.replaced.fetch_add(1, Ordering::Relaxed);
        }
        old
    }

    /// Take the waiting value, if any. Lock-free, never blocks, never allocates.
    pub fn take(&self) -> Option<T> {
        self.q.pop()
    }

    /// Whether a value is waiting.
    pub fn is_full(&self) -> bool {
        self.q.is_full()
    }

    /// How many values were replaced before the consumer took them.
    pub fn replaced(&self) -> u64 {
        self.replaced.load(Ordering::Relaxed)
    }

    /// How many values were ever put.
    pub fn put_count(&self) -> u64 {
        self.put_count.load(Ordering::Relaxed)
    }
}

/// A "last heard at" time shared between threads (inference heartbeat, link last-heard): one
/// atomic, so `beat` and `last_ns` are wait-free. The executive feeds `last_ns` into
/// [`crate::failsafe::FailsafeInputs`].
#[derive(Debug, Default)]
pub struct Heartbeat {
    /// 0 = never; otherwise the time + 1 (so that time 0 is representable).
    t_plus_1: AtomicU64,
}

impl Heartbeat {
    /// Never beaten.
    pub fn new() -> Self {
        Heartbeat {
            t_plus_1: AtomicU64::new(0),
        }
    }

    /// Record a beat at `now_ns` (a later beat never moves the time back).
    pub fn beat(&self, now_ns: u64) {
        self.t_plus_1
            .fetch_max(now_ns.saturating_add(1), Ordering::AcqRel);
    }

    /// Time of the latest beat, `None` if never.
    pub fn last_ns(&self) -> Option<u64> {
        match self.t_plus_1.load(Ordering::Acquire) {
            0 => None,
            t => Some(t - 1),
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn heartbeat_keeps_the_latest_time() {
        let h = super::Heartbeat::new();
        assert_eq!(h.last_ns(), None);
        h.beat(0);
        assert_eq!(h.last_ns(), Some(0));
        h.beat(50);
        h.beat(20);
        assert_eq!(h.last_ns(), Some(50));
    }

    use super::*;

    #[test]
    fn empty_then_latest() {
        let s = LatestSlot::new(0u32);
        assert_eq!(s.read(), None);
        assert_eq!(s.version(), 0);
        s.publish(7);
        s.publish(9);
        assert_eq!(
            s.read(),
            Some(Stamped {
                value: 9,
                version: 2
            })
        );
    }

    #[test]
    fn reader_reports_new_values_once() {
        let s = Arc::new(LatestSlot::with_value(1u8));
        let mut r = SlotReader::new(s.clone());
        assert_eq!(r.read_new().map(|v| v.value), Some(1));
        assert_eq!(r.read_new(), None);
        s.publish(2);
        assert_eq!(r.read_new().map(|v| v.value), Some(2));
        assert_eq!(r.last().map(|v| v.version), Some(2));
    }

    #[test]
    fn newest_wins_replaces_and_returns_displaced() {
        let m = NewestWins::new();
        assert!(m.put(String::from("a")).is_none());
        assert_eq!(m.put(String::from("b")).as_deref(), Some("a"));
        assert_eq!(m.replaced(), 1);
        assert_eq!(m.take().as_deref(), Some("b"));
        assert!(m.take().is_none());
        assert_eq!(m.put_count(), 2);
    }
}
