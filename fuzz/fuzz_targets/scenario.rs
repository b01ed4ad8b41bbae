//! Scenario files: `hil::scenario::Scenario::from_toml_str` (parse + validation).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = hil::scenario::Scenario::from_toml_str(text, "fuzz.toml");
    }
});
