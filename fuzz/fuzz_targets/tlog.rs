//! QGC telemetry logs: `TlogReader` over arbitrary bytes, every verified frame decoded and
//! applied to a `VehicleState`; `count_tlog` over the same bytes.
#![no_main]

use firmware_io::telemetry::apply_message;
use firmware_io::tlog::{count_tlog, TlogItem, TlogReader};
use firmware_io::VehicleState;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut state = VehicleState::default();
    let mut items = 0usize;
    for item in TlogReader::new(data) {
        items += 1;
        assert!(items <= data.len() + 1, "reader does not advance");
        match item {
            TlogItem::Frame {
                t_unix_us,
                frame,
                verified,
            } => {
                if verified {
                    if let Ok(msg) = frame.decode() {
                        apply_message(&mut state, &msg, t_unix_us.wrapping_mul(1000), 255);
                    }
                }
            }
            TlogItem::Bad { offset, .. } => assert!(offset <= data.len()),
        }
    }
    let _ = count_tlog(data);
});
