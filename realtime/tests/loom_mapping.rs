//! loom model check of the mapping triple buffer (`realtime::mapping::triple_buffer`).
//!
//! Run with `scripts/loom` (`RUSTFLAGS="--cfg loom" cargo test -p realtime --release --test
//! loom_mapping`). The buffers hold `loom::cell::UnsafeCell`s, so loom tracks every access the
//! writer and the reader make to them: two sides touching the same buffer without the swap of
//! the index word ordering them would be reported as a causality violation (a data race). The
//! test also asserts that the reader only moves forward and ends on the newest publication.
#![cfg(loom)]

use loom::cell::UnsafeCell;
use loom::thread;
use realtime::mapping::{triple_buffer, TripleReader, TripleWriter};

/// A buffer whose accesses loom tracks.
struct Tracked(UnsafeCell<u64>);

impl Tracked {
    fn new() -> Tracked {
        Tracked(UnsafeCell::new(0))
    }
}

fn write(w: &mut TripleWriter<Tracked>, v: u64) {
    // SAFETY: the writer owns its write buffer (the property under test: loom reports a
    // concurrent access by the reader).
    w.write().0.with_mut(|p| unsafe { *p = v });
}

fn read(r: &TripleReader<Tracked>) -> u64 {
    // SAFETY: as above, for the reader's buffer.
    r.read().0.with(|p| unsafe { *p })
}

fn check(publications: u64, reader_updates: usize, preemptions: usize) {
    let mut model = loom::model::Builder::new();
    model.preemption_bound = Some(preemptions);
    model.check(move || {
        let (mut w, mut r) = triple_buffer(Tracked::new(), Tracked::new(), Tracked::new());
        let writer = thread::spawn(move || {
            for v in 1..=publications {
                write(&mut w, v);
                w.publish();
            }
            w
        });
        let mut last = read(&r);
        assert_eq!(last, 0, "nothing published yet");
        for _ in 0..reader_updates {
            let took = r.update();
            let v = read(&r);
            if took {
                assert!(v > last, "update took {v} after {last}");
            } else {
                assert_eq!(v, last, "the buffer changed without an update");
            }
            last = v;
        }
        let _w = writer.join().expect("writer");
        r.update();
        assert_eq!(
            read(&r),
            publications,
            "the reader ends on the newest publication"
        );
        assert!(!r.update(), "nothing new after taking the newest");
    });
}

#[test]
fn two_publications_one_take() {
    check(2, 1, 3);
}

#[test]
fn three_publications_two_takes() {
    check(3, 2, 3);
}

#[test]
fn four_publications_three_takes_bounded() {
    check(4, 3, 2);
}
