//! loom model checks of the latest-value slot (`realtime::slot::LatestSlot`, a double-buffered
//! seqlock), of the reference mailbox built on it, and of the seqlock protocol with atomic data.
//!
//! Run with `scripts/loom`. What loom can and cannot check here (see docs/fuzzing.md):
//! - The real `LatestSlot` is compiled with loom's atomics and fences (`--cfg loom`), so loom
//!   explores every interleaving of its version/sequence protocol, with the weak-memory
//!   behaviour of those atomics. Its data copy is a `read_volatile` of a cell the writer may be
//!   writing: a deliberate data race that the sequence check makes harmless. loom cannot track
//!   such a copy (a `loom::cell::UnsafeCell` would report the race itself, correctly), so for the
//!   real slot the data are seen as if written and read at one instant.
//! - `SeqlockModel` below is the same protocol, ordering for ordering, with the data held in
//!   relaxed atomic words, which loom does model: it checks that the fences make a reader
//!   reject every copy that overlapped a write. `broken_seqlock_is_caught` removes the writer's
//!   release fence and expects loom to find the torn read, to show the check has teeth.
#![cfg(loom)]

use loom::sync::atomic::{fence, AtomicU64, Ordering};
use loom::sync::Arc;
use loom::thread;
use realtime::reference::{Reference, ReferenceMailbox};
use realtime::slot::LatestSlot;

fn model(preemptions: usize, f: impl Fn() + Sync + Send + 'static) {
    let mut m = loom::model::Builder::new();
    m.preemption_bound = Some(preemptions);
    m.check(f);
}

/// The real slot with a writer that laps the reader: versions never go back, a reader that had
/// a value never gets `None`, and the newest value is read once the writer is done.
///
/// The value is *not* compared with its version here: loom does not see the volatile data copy,
/// so it lets the second sequence load return a stale value even after the copy read the
/// lapping write, and reports a torn read (`[4, 4]` labelled version 2) that the fences exclude
/// on real hardware. That the fences make the reader reject such a copy is checked on
/// `SeqlockModel`, whose data loom does model (see docs/fuzzing.md).
#[test]
fn latest_slot_versions_are_monotonic_and_never_lost() {
    model(3, || {
        let slot = Arc::new(LatestSlot::new([0u64; 2]));
        // Publication 1 before the race, so that within the bound the writer can lap the reader.
        slot.publish([1, 1]);
        let w = slot.clone();
        let writer = thread::spawn(move || {
            for k in 2..=4u64 {
                w.publish([k, k]);
            }
        });
        let mut last = 1;
        for _ in 0..2 {
            let s = slot
                .read()
                .expect("a reader that had a value never gets None");
            assert!(s.version >= last, "went back from {last} to {}", s.version);
            assert!(s.version <= 4);
            last = s.version;
        }
        writer.join().expect("writer");
        let s = slot.read().expect("published");
        assert_eq!(
            (s.value, s.version),
            ([4, 4], 4),
            "newest after the writer is done"
        );
    });
}

/// Without a lap (two publications), the value read is always the one of its version.
#[test]
fn latest_slot_reader_sees_whole_values_without_a_lap() {
    model(3, || {
        let slot = Arc::new(LatestSlot::new([0u64; 2]));
        let w = slot.clone();
        let writer = thread::spawn(move || {
            w.publish([1, 1]);
            w.publish([2, 2]);
        });
        let mut last = 0;
        for _ in 0..2 {
            match slot.read() {
                Some(s) => {
                    assert_eq!(s.value, [s.version, s.version], "torn or mislabelled");
                    assert!(s.version >= last, "went back from {last} to {}", s.version);
                    last = s.version;
                }
                None => assert_eq!(last, 0, "lost the value after version {last}"),
            }
        }
        writer.join().expect("writer");
        assert_eq!(slot.read().map(|s| (s.value, s.version)), Some(([2, 2], 2)));
    });
}

/// Two readers at once (the planner loop and the logger share the state slot).
#[test]
fn latest_slot_two_readers() {
    model(2, || {
        let slot = Arc::new(LatestSlot::new([0u64; 2]));
        let (w, r2) = (slot.clone(), slot.clone());
        let writer = thread::spawn(move || {
            w.publish([1, 1]);
            w.publish([2, 2]);
        });
        let reader = thread::spawn(move || {
            if let Some(s) = r2.read() {
                assert_eq!(s.value, [s.version, s.version]);
            }
        });
        if let Some(s) = slot.read() {
            assert_eq!(s.value, [s.version, s.version]);
        }
        writer.join().expect("writer");
        reader.join().expect("reader");
        assert_eq!(slot.read().map(|s| s.version), Some(2));
    });
}

/// The reference mailbox: the loop takes each new reference at most once, in order, and ends on
/// the newest.
#[test]
fn reference_mailbox_takes_newer_in_order() {
    model(2, || {
        let mb = Arc::new(ReferenceMailbox::new());
        let p = mb.clone();
        let producer = thread::spawn(move || {
            for k in 1..=2u64 {
                let r =
                    Reference::new(&[planner::Vec3::new(k as f64, 0.0, 0.0)], k, k).expect("valid");
                p.publish(r, 10 + k);
            }
        });
        let mut seen = 0;
        let mut out = Reference::placeholder();
        for _ in 0..2 {
            let before = seen;
            if mb.take_newer(&mut seen, &mut out) {
                assert!(seen > before, "took an old reference");
                assert_eq!(out.seq, seen, "reference and its publish count disagree");
                assert_eq!(out.points()[0].x, seen as f64);
            } else {
                assert_eq!(seen, before);
            }
        }
        producer.join().expect("producer");
        mb.take_newer(&mut seen, &mut out);
        assert_eq!((seen, out.seq, out.published_ns), (2, 2, 12));
        assert!(
            !mb.take_newer(&mut seen, &mut out),
            "nothing new after the newest"
        );
    });
}

/// `LatestSlot`'s protocol (same orderings as realtime/src/slot.rs) with the data in relaxed
/// atomic words, so that loom models the data accesses too.
struct SeqlockModel {
    version: AtomicU64,
    seq: [AtomicU64; 2],
    data: [[AtomicU64; 2]; 2],
    release_fence: bool,
}

impl SeqlockModel {
    fn new(release_fence: bool) -> SeqlockModel {
        let z = || [AtomicU64::new(0), AtomicU64::new(0)];
        SeqlockModel {
            version: AtomicU64::new(0),
            seq: [AtomicU64::new(0), AtomicU64::new(0)],
            data: [z(), z()],
            release_fence,
        }
    }

    fn publish(&self, v: [u64; 2]) {
        let n = self.version.load(Ordering::Relaxed) + 1;
        let b = (n % 2) as usize;
        self.seq[b].store(2 * n - 1, Ordering::Relaxed);
        if self.release_fence {
            fence(Ordering::Release);
        }
        for (d, x) in self.data[b].iter().zip(v) {
            d.store(x, Ordering::Relaxed);
        }
        self.seq[b].store(2 * n, Ordering::Release);
        self.version.store(n, Ordering::Release);
    }

    /// One attempt: `Some((version, value))` when the copy is proven whole.
    fn try_read(&self) -> Option<(u64, [u64; 2])> {
        let n = self.version.load(Ordering::Acquire);
        if n == 0 {
            return None;
        }
        let b = (n % 2) as usize;
        let s1 = self.seq[b].load(Ordering::Acquire);
        if s1 != 2 * n {
            return None;
        }
        let v = [
            self.data[b][0].load(Ordering::Relaxed),
            self.data[b][1].load(Ordering::Relaxed),
        ];
        fence(Ordering::Acquire);
        let s2 = self.seq[b].load(Ordering::Relaxed);
        (s1 == s2).then_some((n, v))
    }
}

fn seqlock_scenario(release_fence: bool) {
    model(3, move || {
        let s = Arc::new(SeqlockModel::new(release_fence));
        // Publication 1 before the race, so that within the bound the writer can lap the
        // reader (publications 2 and 3 land in the other buffer, then in the one being read).
        s.publish([1, 1]);
        let w = s.clone();
        let writer = thread::spawn(move || {
            for k in 2..=3u64 {
                w.publish([k, k]);
            }
        });
        for _ in 0..2 {
            if let Some((n, v)) = s.try_read() {
                assert_eq!(v, [n, n], "accepted a copy that overlapped a write");
            }
        }
        writer.join().expect("writer");
    });
}

#[test]
fn seqlock_protocol_with_atomic_data_rejects_torn_copies() {
    seqlock_scenario(true);
}

#[test]
#[should_panic(expected = "accepted a copy that overlapped a write")]
fn broken_seqlock_is_caught() {
    seqlock_scenario(false);
}
