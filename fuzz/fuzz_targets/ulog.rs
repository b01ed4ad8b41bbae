//! ULog: the ULog reader (`realtime::ulog::read::read_bytes`, strict and keep-partial) and the
//! replay state stream built from what it read.
#![no_main]

use libfuzzer_sys::fuzz_target;
use realtime::ulog::read::{read_bytes, state_stream, ReadOptions};

fuzz_target!(|data: &[u8]| {
    let _ = realtime::ulog::read::parse_header(data);
    let strict = read_bytes(
        data,
        ReadOptions {
            keep_partial: false,
        },
    );
    if let Ok(log) = read_bytes(data, ReadOptions { keep_partial: true }) {
        let _ = state_stream(&log);
    }
    if let Err(e) = strict {
        if let Some(off) = e.offset() {
            assert!(
                off <= data.len() as u64,
                "offset {off} past the end ({})",
                data.len()
            );
        }
    }
});
