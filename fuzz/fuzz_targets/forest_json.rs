//! Forest / shape-world JSON: `ShapeWorld::from_forest_json`, then distance queries on what
//! it built.
#![no_main]

use libfuzzer_sys::fuzz_target;
use planner::map::shapes::ShapeWorld;
use planner::Vec3;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok((world, _problem)) = ShapeWorld::from_forest_json(text) {
        let p = Vec3::new(1.0, 2.0, 1.5);
        let _ = world.signed_distance(&p);
        let _ = world.ray_cast(&p, &Vec3::new(1.0, 0.0, 0.0), 50.0);
        let _ = world.segment_clearance(&p, &Vec3::new(5.0, -3.0, 2.0), 0.3);
    }
});
