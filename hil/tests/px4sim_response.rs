//! Calibration: the simulated PX4 responds like the real PX4 SITL (SIH) of
//! `../shared/data/px4_response`, within 25 % on every figure that repeats from flight to flight.

#[path = "../../tests/src/oracle.rs"]
mod oracle;

use hil::px4sim::response::{comparison, load_px4_response, replay_into_sim, response_figures};
use hil::px4sim::{NoiseConfig, SimPx4Config};
use std::path::{Path, PathBuf};

fn data_dir() -> Option<PathBuf> {
    // <workspace root>/../shared/data; PX4_RESPONSE_DIR overrides (for out-of-tree builds).
    let d = std::env::var_os("PX4_RESPONSE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/px4_response")
        });
    oracle::require(
        d.join("setpoints.csv"),
        "the shared data set; or set PX4_RESPONSE_DIR",
    )
    .map(|_| d)
}

fn json_num(v: &serde_json::Value, path: &[&str]) -> Option<f64> {
    let mut cur = v;
    for p in path {
        cur = cur.get(p)?;
    }
    cur.as_f64()
}

/// Our implementation of the README's definitions reproduces response_figures.json on the real data.
#[test]
fn figures_of_the_real_flight_match_response_figures_json() {
    let Some(dir) = data_dir() else { return };
    let data = load_px4_response(&dir).unwrap();
    let real = response_figures(&data.real, &data.setpoints).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("response_figures.json")).unwrap())
            .unwrap();
    let checks = [
        (
            real.step_x.delay_to_10pct_s,
            &["steps", "step_x", "delay_to_10pct_s"][..],
        ),
        (real.step_x.t50_s, &["steps", "step_x", "t50_s"]),
        (
            real.step_x.rise_10_90_s,
            &["steps", "step_x", "rise_10_90_s"],
        ),
        (
            real.step_y.delay_to_10pct_s,
            &["steps", "step_y", "delay_to_10pct_s"],
        ),
        (real.step_y.t50_s, &["steps", "step_y", "t50_s"]),
        (
            real.step_z.delay_to_10pct_s,
            &["steps", "step_z", "delay_to_10pct_s"],
        ),
        (real.step_z.t50_s, &["steps", "step_z", "t50_s"]),
        (
            real.step_z.rise_10_90_s,
            &["steps", "step_z", "rise_10_90_s"],
        ),
        (
            real.step_yaw.delay_to_10pct_s,
            &["steps", "step_yaw", "delay_to_10pct_s"],
        ),
        (real.step_yaw.t50_s, &["steps", "step_yaw", "t50_s"]),
        (
            real.step_yaw.rise_10_90_s,
            &["steps", "step_yaw", "rise_10_90_s"],
        ),
        (
            Some(real.step_yaw.overshoot_pct),
            &["steps", "step_yaw", "overshoot_pct"],
        ),
        (
            real.step_yaw.settling_s,
            &[
                "steps",
                "step_yaw",
                "settling_5pct_of_step_around_setpoint_s",
            ],
        ),
        (real.takeoff.liftoff_s, &["takeoff", "liftoff_h_0p1m_s"]),
        (real.takeoff.t90_s, &["takeoff", "t90_s"]),
        (real.takeoff.settled_s, &["takeoff", "settle_5pct_s"]),
        (real.circle_lag_s, &["circle", "lag_time_best_shift_lap2_s"]),
    ];
    for (ours, path) in checks {
        let theirs = json_num(&json, path).unwrap();
        let ours = ours.unwrap_or_else(|| panic!("{path:?}: undefined"));
        assert!(
            (ours - theirs).abs() <= 0.03 + 0.02 * theirs.abs(),
            "{path:?}: ours {ours:.3} vs json {theirs:.3}"
        );
    }
}

/// The simulated PX4 (ground truth: noise off) gives every repeatable figure within 25 %.
#[test]
fn simulated_px4_is_within_25_percent_of_the_real_one() {
    let Some(dir) = data_dir() else { return };
    let data = load_px4_response(&dir).unwrap();
    let real = response_figures(&data.real, &data.setpoints).unwrap();
    let mut cfg = SimPx4Config::default();
    cfg.vehicle.noise = NoiseConfig::none();
    if let Ok(tune) = std::env::var("PX4SIM_TUNE") {
        for kv in tune.split(',') {
            let (k, v) = kv.split_once('=').unwrap();
            let v: f64 = v.parse().unwrap();
            let c = &mut cfg.vehicle.controller;
            let b = &mut cfg.vehicle.vehicle;
            match k {
                "spool" => c.spoolup_t_s = v,
                "vz0" => c.tko_ramp_vz_init_mps = Some(v),
                "yrp" => c.rate_p[2] = v,
                "yri" => c.rate_i[2] = v,
                "yp" => c.att_p[2] = v,
                "ytau" => b.yaw_torque_tau_s = v,
                "ytq" => b.max_torque_z_nm = v,
                "zi" => c.z_vel_i = v,
                _ => panic!("{k}"),
            }
        }
    }
    let trace = replay_into_sim(&data, cfg, 77.0);
    let sim = response_figures(&trace, &data.setpoints).unwrap();
    let rows = comparison(&real, &sim);
    let mut bad = Vec::new();
    println!("| figure | real | sim | sim/real |");
    for (name, r, s) in &rows {
        let (r, s) = (r.unwrap_or(f64::NAN), s.unwrap_or(f64::NAN));
        println!("| {name} | {r:.3} | {s:.3} | {:.2} |", s / r);
        let within = (s / r - 1.0).abs() <= 0.25; // false for NaN (undefined figure)
        if !within {
            bad.push(format!("{name}: real {r:.3} sim {s:.3}"));
        }
    }
    if let Some(out) = std::env::var_os("PX4SIM_WRITE_DOCS") {
        // Regenerates the docs' table and overlay: PX4SIM_WRITE_DOCS=<repo>/docs.
        let out = PathBuf::from(out);
        std::fs::create_dir_all(out.join("img")).unwrap();
        let svg = hil::px4sim::svg_overlay::overlay(&data.real, &trace, -2.0, 77.0);
        std::fs::write(out.join("img/px4sim_overlay.svg"), svg).unwrap();
        println!("{}", hil::px4sim::response::comparison_markdown(&rows));
        for seed in 1..=3 {
            let mut noisy = SimPx4Config::default();
            noisy.vehicle.noise = NoiseConfig::px4_sitl(seed);
            let tr = replay_into_sim(&data, noisy, 77.0);
            let f = response_figures(&tr, &data.setpoints).unwrap();
            let col: Vec<String> = comparison(&real, &f)
                .iter()
                .map(|(_, _, s)| s.map_or("–".into(), |x| format!("{x:.2}")))
                .collect();
            println!("noise seed {seed}: {}", col.join(" | "));
        }
    }
    assert!(bad.is_empty(), "outside 25 %: {bad:#?}");
}
