//! MAVLink ingest: the link's streaming `FrameParser` fed in fuzz-chosen chunk sizes, each
//! verified frame decoded and applied to a `VehicleState` (what `Link::poll` does between the
//! socket and the state, minus the socket), plus the one-shot `frame_len` / `check_frame`.
#![no_main]

use firmware_io::codec::{check_frame, frame_len, FrameParser, Parsed};
use firmware_io::telemetry::apply_message;
use firmware_io::VehicleState;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&chunk_seed, stream)) = data.split_first() else {
        return;
    };
    let _ = frame_len(stream);
    let _ = check_frame(stream);

    let mut parser = FrameParser::new();
    let mut state = VehicleState::default();
    let chunk = usize::from(chunk_seed).max(1);
    let mut off = 0;
    let mut rx_ns = 0u64;
    let mut rounds = 0usize;
    while off < stream.len() {
        let took = parser.push(&stream[off..(off + chunk).min(stream.len())]);
        off += took;
        while let Some(p) = parser.next_frame() {
            rounds += 1;
            assert!(rounds <= 4 * stream.len() + 16, "parser does not advance");
            match p {
                Parsed::Skipped { len, .. } => assert!(len > 0, "empty skip"),
                Parsed::Frame(f) => {
                    let _ = (f.version(), f.is_signed(), f.sequence(), f.system_id());
                    let _ = (f.component_id(), f.message_id(), f.payload().len());
                    let _ = f.signature_block();
                    rx_ns += 1_000;
                    if let Ok(msg) = f.decode() {
                        apply_message(&mut state, &msg, rx_ns, 255);
                    }
                }
            }
        }
        if took == 0 && parser.buffered() == 0 {
            break;
        }
        assert!(parser.buffered() <= firmware_io::codec::PARSER_CAPACITY);
    }
    let _ = (state.armed(), state.mode(), state.heartbeat_lost(rx_ns, 1));
});
