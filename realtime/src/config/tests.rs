//! Tests of the deployment configuration.

use super::*;

fn base() -> String {
    std::fs::read_to_string(configs_dir().join("sim.toml")).expect("configs/sim.toml")
}

fn set(text: &str, key: &str, new_line: Option<&str>) -> String {
    // replace or remove the line "key = ..." (key without section), first match
    let mut out = String::new();
    let mut done = false;
    for line in text.lines() {
        let k = line.split('=').next().unwrap_or("").trim();
        if !done && k == key {
            done = true;
            if let Some(n) = new_line {
                out.push_str(n);
                out.push('\n');
            }
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    assert!(done, "key {key} not found in the base config");
    out
}

#[test]
fn every_deployment_loads() {
    for name in ["sim.toml", "px4_sitl.toml", "orin_nx.toml"] {
        let cfg = Config::load(&configs_dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(!cfg.deployment.name.is_empty());
        assert!(cfg.planner.v_max_mps > 0.0);
    }
}

#[test]
fn vertical_limits_load_default_and_are_range_checked() {
    // Every shipped deployment sets them to PX4's defaults.
    for name in ["sim.toml", "px4_sitl.toml", "orin_nx.toml"] {
        let cfg = Config::load(&configs_dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(cfg.planner.v_max_up_mps, 3.0, "{name}");
        assert_eq!(cfg.planner.v_max_down_mps, 1.5, "{name}");
    }
    // Set: taken as written.
    let text = set(&base(), "v_max_down_mps", Some("v_max_down_mps = 0.8"));
    let cfg = Config::from_toml_str(&text, "t.toml").expect("0.8 m/s loads");
    assert_eq!(cfg.planner.v_max_down_mps, 0.8);
    // Absent (a file from before the keys): PX4's defaults.
    let old = set(&set(&base(), "v_max_up_mps", None), "v_max_down_mps", None);
    let cfg = Config::from_toml_str(&old, "old.toml").expect("a file without the keys loads");
    assert_eq!(cfg.planner.v_max_up_mps, DEFAULT_V_MAX_UP_MPS);
    assert_eq!(cfg.planner.v_max_down_mps, DEFAULT_V_MAX_DOWN_MPS);
    // Out of range or of the wrong type: the error names the key, its unit and range.
    for (key, line) in [
        ("v_max_up_mps", "v_max_up_mps = 20.0"),
        ("v_max_up_mps", "v_max_up_mps = 0.0"),
        ("v_max_down_mps", "v_max_down_mps = -1.5"),
        ("v_max_down_mps", "v_max_down_mps = 16"),
        ("v_max_down_mps", "v_max_down_mps = \"slow\""),
    ] {
        let e = Config::from_toml_str(&set(&base(), key, Some(line)), "t.toml").expect_err(line);
        assert_eq!(e.key, format!("planner.{key}"), "{line}: {e}");
        let msg = e.to_string();
        assert!(msg.contains("0.1 ..= 15 m/s"), "{line}: {msg}");
    }
}

#[test]
fn every_schema_key_is_in_the_sim_config_or_optional() {
    let table: toml::Table = base().parse().expect("toml");
    for p in SCHEMA {
        let (s, k) = p.key.split_once('.').expect("dotted");
        let present = table.get(s).and_then(|t| t.get(k)).is_some();
        assert!(
            present || !p.required,
            "{} required but not in sim.toml",
            p.key
        );
    }
}

#[test]
fn malformed_configs_name_key_and_range() {
    // (key line to replace, replacement or None to delete, key expected in the error, text expected)
    let cases: &[(&str, Option<&str>, &str, &str)] = &[
        ("v_max_mps", None, "planner.v_max_mps", "0.1 ..= 15 m/s"),
        (
            "v_max_mps",
            Some("v_max_mps = 200.0"),
            "planner.v_max_mps",
            "0.1 ..= 15 m/s",
        ),
        (
            "v_max_mps",
            Some("v_max_mps = -2.0"),
            "planner.v_max_mps",
            "out of range",
        ),
        (
            "v_max_mps",
            Some("v_max_mps = \"fast\""),
            "planner.v_max_mps",
            "0.1 ..= 15 m/s",
        ),
        (
            "rate_hz",
            Some("rate_hz = -100.0"),
            "loop.rate_hz",
            "10 ..= 1000 Hz",
        ),
        (
            "replan_budget_ms",
            Some("replan_budget_ms = 5000.0"),
            "loop.replan_budget_ms",
            "0.05 ..= 100 ms",
        ),
        (
            "resolution_m",
            Some("resolution_m = 10"),
            "map.resolution_m",
            "0.02 ..= 1 m",
        ),
        (
            "d_min_m",
            Some("d_min_m = 50.0"),
            "planner.d_min_m",
            "0 ..= 5 m",
        ),
        (
            "a_max_mps2",
            Some("a_max_mps2 = nan"),
            "planner.a_max_mps2",
            "0.1 ..= 20 m/s^2",
        ),
        (
            "system_id",
            Some("system_id = 300"),
            "link.system_id",
            "1 ..= 255",
        ),
        (
            "system_id",
            Some("system_id = 1.5"),
            "link.system_id",
            "expected an integer",
        ),
        (
            "horizon_m",
            Some("horizon_m = 7.0\nhorizon_cm = 700"),
            "planner.horizon_cm",
            "allowed keys here",
        ),
        (
            "size_m",
            Some("size_m = [10.0, 10.0]"),
            "map.size_m",
            "1 ..= 100 m",
        ),
        (
            "odometry_stale_s",
            Some("odometry_stale_s = 100.0"),
            "failsafe.odometry_stale_s",
            "0.02 ..= 5 s",
        ),
        (
            "setpoint_rate_hz",
            Some("setpoint_rate_hz = 1.0"),
            "link.setpoint_rate_hz",
            "2.5 ..= 250 Hz",
        ),
        (
            "enabled",
            Some("enabled = \"yes\""),
            "inference.enabled",
            "expected a boolean",
        ),
        (
            "providers",
            Some("providers = [\"gpu\"]"),
            "inference.providers",
            "tensorrt, cuda, cpu",
        ),
    ];
    for (key, repl, want_key, want_text) in cases {
        let text = set(&base(), key, *repl);
        let e = Config::from_toml_str(&text, "test.toml").expect_err("must be refused");
        let line = e.to_string();
        assert!(!line.contains('\n'), "one line: {line}");
        assert_eq!(e.key, *want_key, "{line}");
        assert!(line.contains(want_key), "{line}");
        assert!(line.contains(want_text), "expected {want_text:?} in {line}");
    }
}

#[test]
fn unknown_section_and_bad_syntax() {
    let e = Config::from_toml_str(&format!("{}\n[extra]\nx = 1\n", base()), "t.toml")
        .expect_err("unknown section");
    assert!(e.to_string().contains("extra"), "{e}");
    let e = Config::from_toml_str("[planner\nv_max_mps = 2", "t.toml").expect_err("syntax");
    assert!(e.to_string().contains("not valid TOML"), "{e}");
}

#[test]
fn budget_must_fit_the_replan_period() {
    let text = set(&base(), "replan_budget_ms", Some("replan_budget_ms = 90.0"));
    let e = Config::from_toml_str(&text, "t.toml").expect_err("budget > period");
    assert_eq!(e.key, "loop.replan_budget_ms");
    assert!(e.to_string().contains("allowed range"), "{e}");
}

#[test]
fn the_fence_floor_has_a_range_a_default_and_stays_below_the_ceiling() {
    let cfg = Config::from_toml_str(&base(), "sim.toml").expect("sim.toml");
    assert_eq!(cfg.failsafe.fence_min_altitude_m, Some(0.5));
    // absent: the default floor, 0.5 m over the start
    let text = set(&base(), "fence_min_altitude_m", None);
    let cfg = Config::from_toml_str(&text, "t.toml").expect("floor absent");
    assert_eq!(cfg.failsafe.fence_min_altitude_m, None);
    let mission =
        crate::params::executive_params(&cfg, crate::mission::MissionParams::default()).mission;
    assert_eq!(
        mission.fence_min_altitude_m,
        crate::mission::DEFAULT_FENCE_MIN_ALTITUDE_M
    );
    assert_eq!(mission.fence_min_altitude_m, 0.5);
    // out of range: the key, the unit and the range
    let text = set(
        &base(),
        "fence_min_altitude_m",
        Some("fence_min_altitude_m = -500"),
    );
    let e = Config::from_toml_str(&text, "t.toml").expect_err("out of range");
    assert_eq!(e.key, "failsafe.fence_min_altitude_m");
    assert!(e.to_string().contains("-100 ..= 100 m"), "{e}");
    // at or above the ceiling (15 m in sim.toml)
    let text = set(
        &base(),
        "fence_min_altitude_m",
        Some("fence_min_altitude_m = 15.0"),
    );
    let e = Config::from_toml_str(&text, "t.toml").expect_err("floor at the ceiling");
    assert_eq!(e.key, "failsafe.fence_min_altitude_m");
    assert!(e.to_string().contains("fence_max_altitude_m"), "{e}");
    // below the take-off point is allowed (a start on a roof)
    let text = set(
        &base(),
        "fence_min_altitude_m",
        Some("fence_min_altitude_m = -5.0"),
    );
    let cfg = Config::from_toml_str(&text, "t.toml").expect("negative floor");
    assert_eq!(cfg.failsafe.fence_min_altitude_m, Some(-5.0));
}
