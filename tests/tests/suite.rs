//! The built-in suite (scenarios/, three or more per UAV-Flow motion category, with drifted,
//! jittered, scaled and obstacle-crossing imagination): with the planner, no flight collides.

use hil::scenario::{builtin_suite_dir, load_suite, Category};
use hil::sim::{run_scenario, SimOptions};

#[test]
fn the_suite_flies_without_a_collision() {
    let suite = load_suite(&builtin_suite_dir()).expect("suite");
    for c in Category::ALL {
        let n = suite.iter().filter(|(_, s)| s.category == c).count();
        assert!(n >= 3, "category {} has {n} scenarios", c.name());
    }
    let mut results = Vec::new();
    for (_, s) in &suite {
        let (r, _) =
            run_scenario(s, &SimOptions::default()).unwrap_or_else(|e| panic!("{}: {e}", s.name));
        results.push(r);
    }
    print!("{}", hil::report::results_table(&results));
    let collided: Vec<String> = results
        .iter()
        .filter(|r| r.collisions > 0)
        .map(|r| {
            format!(
                "{} ({} collisions, min clearance {:.2} m)",
                r.name, r.collisions, r.min_clearance_m
            )
        })
        .collect();
    assert!(
        collided.is_empty(),
        "collisions with the planner: {collided:?}"
    );
    let ok = results.iter().filter(|r| r.success).count();
    assert!(
        ok * 10 >= results.len() * 7,
        "only {ok}/{} scenarios succeeded",
        results.len()
    );
}
