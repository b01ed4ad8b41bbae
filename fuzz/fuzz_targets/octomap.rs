//! OctoMap binary trees: `planner::map::octomap::read_bt` and the summaries of what it read.
#![no_main]

use libfuzzer_sys::fuzz_target;
use planner::map::octomap::read_bt;

fuzz_target!(|data: &[u8]| {
    if let Ok(map) = read_bt(data) {
        let _ = map.node_count();
        let _ = map.occupied_bounds();
        let _ = map.occupied_volume_m3();
    }
});
