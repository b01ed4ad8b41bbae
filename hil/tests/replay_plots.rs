//! The SVG plots: well formed (balanced tags, finite coordinates), containing every series, and
//! drawn from a real replay.

mod replay_common;

use hil::plot::{self, check_well_formed, Obstacle2d, Series};
use hil::replay::{self, ReplayOptions};
use realtime::ulog::read::{read_file, state_stream, ReadOptions};

#[test]
fn line_plot_is_well_formed_and_holds_every_series_and_obstacle() {
    let sine: Vec<(f64, f64)> = (0..200)
        .map(|i| (i as f64 * 0.05, (i as f64 * 0.05).sin()))
        .collect();
    let mut gappy = sine.iter().map(|&(x, y)| (x, 0.5 * y)).collect::<Vec<_>>();
    gappy[50] = (f64::NAN, 0.0); // split into two runs
    gappy[120] = (2.0, f64::INFINITY);
    let svg = plot::line_plot(
        "a <test> & more",
        "t (s)",
        "y (m)",
        &[
            Series::new("sine", sine.clone(), "#1f77b4"),
            Series::new("half", gappy, "#ff7f0e").dashed(),
            Series::new("empty", Vec::new(), "black"),
        ],
        &[
            Obstacle2d::Circle {
                x: 3.0,
                y: 0.0,
                r: 0.4,
            },
            Obstacle2d::Rect {
                x_min: 6.0,
                y_min: -0.5,
                x_max: 7.0,
                y_max: 0.5,
            },
        ],
    );
    let s = check_well_formed(&svg).unwrap_or_else(|e| panic!("{e}\n{svg}"));
    assert!(s.texts.iter().any(|t| t == "a <test> & more"));
    for name in ["sine", "half", "empty", "t (s)", "y (m)"] {
        assert!(
            s.texts.iter().any(|t| t == name),
            "legend/label {name} missing"
        );
    }
    // 200 sine points + 198 finite half points: one polyline for sine, three for half.
    assert_eq!(s.polyline_points, 200 + 198);
    assert_eq!(s.elements.iter().filter(|e| *e == "polyline").count(), 4);
    assert_eq!(s.elements.iter().filter(|e| *e == "circle").count(), 1);
    assert!(svg.contains("stroke-dasharray"));
}

#[test]
fn degenerate_inputs_still_give_valid_svg() {
    for pts in [
        vec![],
        vec![(1.0, 1.0)],
        vec![(f64::NAN, f64::NAN)],
        vec![(0.0, 5.0), (0.0, 5.0)],
    ] {
        let svg = plot::top_view("t", &pts, &pts, &pts, &[]);
        check_well_formed(&svg).unwrap_or_else(|e| panic!("{e}\n{svg}"));
        let svg = plot::limits_plot(
            "l",
            &[("flown", pts.clone())],
            2.0,
            &[("flown", pts.clone())],
            3.0,
        );
        check_well_formed(&svg).unwrap_or_else(|e| panic!("{e}\n{svg}"));
    }
    assert!(check_well_formed("<svg><g></svg>").is_err());
    assert!(check_well_formed(r#"<svg><rect x="NaN"/></svg>"#).is_err());
    assert!(check_well_formed(r#"<svg><polyline points="1,2 inf,3"/></svg>"#).is_err());
}

#[test]
fn plots_of_a_real_replay() {
    let Some(p) = replay_common::log("px4_sitl_sih_offboard.ulg")
        .or_else(|| replay_common::log("flight-review-rs_gps_interference.ulg"))
    else {
        return;
    };
    let log = read_file(&p, ReadOptions::default()).unwrap();
    let states = state_stream(&log);
    let t0 = states[0].t_us;
    let flown: Vec<(f64, f64)> = states.iter().map(|s| (s.p_enu_m.x, s.p_enu_m.y)).collect();
    let rep = replay::run(&p, ReplayOptions::default()).unwrap();
    // Setpoint rows of the deterministic output: t_us,S,px,py,pz,vx,vy,vz,ax,ay,az,yaw.
    let text = String::from_utf8(rep.outputs.clone()).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.starts_with('#') && l.split(',').nth(1) == Some("S"))
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != 1)
                .map(|(_, v)| v.parse::<f64>().unwrap())
                .collect()
        })
        .collect();
    assert_eq!(rows.len() as u64, rep.setpoints);
    let planned: Vec<(f64, f64)> = rows.iter().map(|r| (r[1], r[2])).collect();
    let svg = plot::top_view("replay top view", &flown, &planned, &flown, &[]);
    let s = check_well_formed(&svg).unwrap();
    assert_eq!(s.polyline_points, 2 * flown.len() + planned.len());
    let alt_flown: Vec<(f64, f64)> = states
        .iter()
        .map(|s| ((s.t_us - t0) as f64 * 1e-6, s.p_enu_m.z))
        .collect();
    let alt_planned: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| ((r[0] - t0 as f64) * 1e-6, r[3]))
        .collect();
    check_well_formed(&plot::altitude_plot(
        "altitude",
        &[],
        &alt_planned,
        &alt_flown,
    ))
    .unwrap();
    let speed: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| {
            (
                (r[0] - t0 as f64) * 1e-6,
                (r[4] * r[4] + r[5] * r[5] + r[6] * r[6]).sqrt(),
            )
        })
        .collect();
    let accel: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| {
            (
                (r[0] - t0 as f64) * 1e-6,
                (r[7] * r[7] + r[8] * r[8] + r[9] * r[9]).sqrt(),
            )
        })
        .collect();
    let svg = plot::limits_plot(
        "limits",
        &[("planned", speed)],
        2.0,
        &[("planned", accel)],
        3.0,
    );
    let s = check_well_formed(&svg).unwrap();
    assert!(s.texts.iter().any(|t| t == "limit 2 m/s"));
    assert!(s.texts.iter().any(|t| t == "limit 3 m/s^2"));
    if let Ok(dir) = std::env::var("REPLAY_PLOT_DIR") {
        std::fs::write(
            std::path::Path::new(&dir).join("replay_top.svg"),
            plot::top_view("replay top view", &flown, &planned, &flown, &[]),
        )
        .unwrap();
        std::fs::write(std::path::Path::new(&dir).join("replay_limits.svg"), &svg).unwrap();
    }
}

#[test]
fn replay_plots_and_setpoints_read_back_from_the_outputs() {
    let Some(p) = replay_common::log("flight-review-rs_gps_interference.ulg") else {
        return;
    };
    let log = read_file(&p, ReadOptions::default()).unwrap();
    let rep = replay::run(&p, ReplayOptions::default()).unwrap();
    let sps = rep.setpoints();
    assert_eq!(sps.len() as u64, rep.setpoints);
    assert!(sps.windows(2).all(|w| w[0].0 < w[1].0));
    assert!(sps
        .iter()
        .all(|(_, s)| s.p_enu_m.iter().all(|c| c.is_finite())));
    let figs = replay::plots(&rep, &log, 2.0, 3.0);
    assert_eq!(figs.len(), 3);
    for (name, svg) in &figs {
        let s = check_well_formed(svg).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(s.polyline_points >= sps.len(), "{name}");
        assert!(s.texts.iter().any(|t| t == "flown"), "{name}");
    }
}
