//! UDP peer lock: fuzz-chosen (sender, datagram) sequences through `Link::ingest_datagram` (the
//! code `Link::poll` runs after `recv_from`), asserting after every datagram that the peer never
//! moves to a sender that did not itself send a complete valid (signed when required) autopilot
//! frame, that a signed lock never moves to an unsigned sender, and that a live autopilot keeps
//! its lock. The harness is shared with the CI property test `firmware_io/tests/peer_property.rs`.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../firmware_io/tests/peer_rule/mod.rs"]
mod peer_rule;

fuzz_target!(|data: &[u8]| {
    let _ = peer_rule::run(data);
});
