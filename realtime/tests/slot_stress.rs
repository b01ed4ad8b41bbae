//! Two threads hammer a `LatestSlot`: the reader must never see a torn value, versions must never
//! go backwards, and the value must match its version.

use realtime::slot::{LatestSlot, NewestWins, SlotReader};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// 128 bytes whose fields are all equal to the publication counter.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Wide {
    f: [u64; 16],
}

#[test]
fn reader_never_sees_a_torn_value() {
    let slot = Arc::new(LatestSlot::new(Wide { f: [0; 16] }));
    let stop = Arc::new(AtomicBool::new(false));
    const N: u64 = 2_000_000;
    let writer = {
        let slot = slot.clone();
        std::thread::spawn(move || {
            for k in 1..=N {
                slot.publish(Wide { f: [k; 16] });
            }
        })
    };
    let readers: Vec<_> = (0..2)
        .map(|_| {
            let slot = slot.clone();
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut last = 0u64;
                let (mut reads, mut none) = (0u64, 0u64);
                while !stop.load(Ordering::Relaxed) {
                    match slot.read() {
                        Some(s) => {
                            let k = s.value.f[0];
                            assert!(
                                s.value.f.iter().all(|&x| x == k),
                                "torn read: {:?}",
                                s.value.f
                            );
                            assert_eq!(k, s.version, "value does not match its version");
                            assert!(
                                s.version >= last,
                                "version went back {} -> {}",
                                last,
                                s.version
                            );
                            last = s.version;
                            reads += 1;
                        }
                        None => none += 1,
                    }
                }
                (reads, none, last)
            })
        })
        .collect();
    writer.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    for r in readers {
        let (reads, none, last) = r.join().unwrap();
        assert!(reads > 0);
        assert!(last <= N);
        println!("reader: {reads} reads, {none} empty/contended");
    }
    assert_eq!(slot.read().unwrap().value, Wide { f: [N; 16] });
    assert_eq!(slot.version(), N);
}

#[test]
fn slot_reader_keeps_the_previous_value_and_versions_are_monotonic() {
    let slot = Arc::new(LatestSlot::new([0u32; 32]));
    let w = {
        let slot = slot.clone();
        std::thread::spawn(move || {
            for k in 1..=500_000u32 {
                slot.publish([k; 32]);
            }
        })
    };
    let mut r = SlotReader::new(slot.clone());
    let mut last = 0;
    while !w.is_finished() {
        if let Some(s) = r.read() {
            assert!(s.value.iter().all(|&x| x as u64 == s.version));
            assert!(s.version >= last);
            last = s.version;
        }
    }
    w.join().unwrap();
    assert_eq!(r.read().unwrap().version, 500_000);
}

#[test]
fn newest_wins_under_contention_loses_nothing_but_replaced_values() {
    let m = Arc::new(NewestWins::<Box<u64>>::new());
    const N: u64 = 200_000;
    let p = {
        let m = m.clone();
        std::thread::spawn(move || {
            let mut displaced = 0u64;
            for k in 1..=N {
                if m.put(Box::new(k)).is_some() {
                    displaced += 1;
                }
            }
            displaced
        })
    };
    let mut taken = 0u64;
    let mut last = 0u64;
    loop {
        if let Some(v) = m.take() {
            assert!(*v > last, "newest-wins must deliver increasing values");
            last = *v;
            taken += 1;
        } else if p.is_finished() && !m.is_full() {
            break;
        }
    }
    let displaced = p.join().unwrap();
    if let Some(v) = m.take() {
        taken += 1;
        last = *v;
    }
    assert_eq!(
        taken + displaced,
        N,
        "every value is either taken or handed back"
    );
    assert_eq!(m.replaced(), displaced);
    assert_eq!(last, N, "the newest value is never lost");
}
