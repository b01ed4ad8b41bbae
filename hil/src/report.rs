//! Report folders of `imagineuav sim`: per scenario `summary.json`, `trace.csv`, the plots
//! (`top_view.svg`, `altitude.svg`, `limits.svg`) and the flight log; per run a `summary.json`
//! and `results.md` with the per-category table.

use crate::metrics::success_by_category;
use crate::plot::{altitude_plot, limits_plot, top_view, Obstacle2d};
use crate::scenario::{ObstacleSpec, Scenario};
use crate::sim::{FlightTrace, ScenarioResult};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

fn obstacles_2d(s: &Scenario) -> Vec<Obstacle2d> {
    s.obstacles
        .iter()
        .map(|o| match o {
            ObstacleSpec::Box {
                min_enu_m,
                max_enu_m,
            } => Obstacle2d::Rect {
                x_min: min_enu_m[0],
                y_min: min_enu_m[1],
                x_max: max_enu_m[0],
                y_max: max_enu_m[1],
            },
            ObstacleSpec::Cylinder {
                x_m, y_m, radius_m, ..
            } => Obstacle2d::Circle {
                x: *x_m,
                y: *y_m,
                r: *radius_m,
            },
        })
        .collect()
}

/// Writes one scenario's report folder.
///
/// # Errors
/// File-system errors, with the path.
pub fn write_scenario_report(
    dir: &Path,
    s: &Scenario,
    r: &ScenarioResult,
    t: &FlightTrace,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let json = serde_json::to_string_pretty(r).map_err(std::io::Error::other)?;
    std::fs::write(dir.join("summary.json"), json + "\n")?;

    let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("trace.csv"))?);
    writeln!(
        csv,
        "t_s,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,yaw_rad,sp_x_m,sp_y_m,sp_z_m,clearance_m"
    )?;
    for i in 0..t.t_s.len() {
        let (p, v) = (t.p_enu_m[i], t.v_enu_mps[i]);
        let sp = t.setpoint_enu_m[i];
        let f = |x: Option<f64>| x.map(|v| format!("{v:.4}")).unwrap_or_default();
        writeln!(
            csv,
            "{:.3},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{},{},{},{:.4}",
            t.t_s[i],
            p.x,
            p.y,
            p.z,
            v.x,
            v.y,
            v.z,
            t.yaw_enu_rad[i],
            f(sp.map(|s| s.x)),
            f(sp.map(|s| s.y)),
            f(sp.map(|s| s.z)),
            t.clearance_m[i].min(99.0)
        )?;
    }
    csv.flush()?;

    let xy = |v: &[nalgebra::Vector3<f64>]| v.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>();
    let planned: Vec<nalgebra::Vector3<f64>> = t.setpoint_enu_m.iter().flatten().copied().collect();
    let title = format!(
        "{} ({}) — {}{}",
        s.name,
        s.category.name(),
        if r.success { "success" } else { "FAILED: " },
        r.failure
    );
    std::fs::write(
        dir.join("top_view.svg"),
        top_view(
            &title,
            &xy(&t.reference_enu_m),
            &xy(&planned),
            &xy(&t.p_enu_m),
            &obstacles_2d(s),
        ),
    )?;

    // reference altitude drawn against time at the nominal pace (1.5 m/s) from the start of Follow
    let t0 = t.follow_start_s.unwrap_or(0.0);
    let mut s_m = 0.0;
    let mut ref_z = Vec::with_capacity(t.reference_enu_m.len());
    for (i, p) in t.reference_enu_m.iter().enumerate() {
        if i > 0 {
            s_m += (p - t.reference_enu_m[i - 1]).norm();
        }
        ref_z.push((t0 + s_m / 1.5, p.z));
    }
    let sp_z: Vec<(f64, f64)> = t
        .t_s
        .iter()
        .zip(&t.setpoint_enu_m)
        .filter_map(|(ts, sp)| sp.map(|p| (*ts, p.z)))
        .collect();
    let fl_z: Vec<(f64, f64)> = t
        .t_s
        .iter()
        .zip(&t.p_enu_m)
        .map(|(ts, p)| (*ts, p.z))
        .collect();
    std::fs::write(
        dir.join("altitude.svg"),
        altitude_plot(&format!("{}: altitude", s.name), &ref_z, &sp_z, &fl_z),
    )?;

    let speed: Vec<(f64, f64)> = t
        .t_s
        .iter()
        .zip(&t.v_enu_mps)
        .map(|(ts, v)| (*ts, v.norm()))
        .collect();
    let acc: Vec<(f64, f64)> = t
        .t_s
        .iter()
        .zip(&t.a_enu_mps2)
        .map(|(ts, a)| (*ts, a.norm()))
        .collect();
    std::fs::write(
        dir.join("limits.svg"),
        limits_plot(
            &format!("{}: speed and acceleration", s.name),
            &[("flown |v|", speed)],
            2.0,
            &[("flown |a|", acc)],
            3.0,
        ),
    )?;
    Ok(())
}

/// Writes the run's `summary.json` and `results.md`.
///
/// # Errors
/// File-system errors.
pub fn write_summary(dir: &Path, results: &[ScenarioResult]) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "machine": crate::figures::machine_description(),
        "results": results,
        "by_category": category_rows(results),
    }))
    .map_err(std::io::Error::other)?;
    std::fs::write(dir.join("summary.json"), json + "\n")?;
    std::fs::write(dir.join("results.md"), results_table(results))
}

fn category_rows(results: &[ScenarioResult]) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    for planner in [true, false] {
        let rs: Vec<&ScenarioResult> = results.iter().filter(|r| r.planner == planner).collect();
        if rs.is_empty() {
            continue;
        }
        let stats = success_by_category(rs.iter().map(|r| (r.category.as_str(), r.success)));
        out.insert(
            if planner { "planner" } else { "no_planner" }.to_string(),
            serde_json::to_value(stats).unwrap_or_default(),
        );
    }
    serde_json::Value::Object(out)
}

/// The results as a Markdown table (per scenario, then per category, with and without planner).
pub fn results_table(results: &[ScenarioResult]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| scenario | category | planner | result | collisions | min clearance (m) | goal error (m) | nDTW | ref RMSE (m) | max |v| (m/s) | replans | misses |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in results {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {:.2} | {:.3} | {:.2} | {:.2} | {} | {} |",
            r.name,
            r.category,
            if r.planner { "yes" } else { "no" },
            if r.success {
                "ok".to_string()
            } else {
                format!("FAIL: {}", r.failure)
            },
            r.collisions,
            if r.min_clearance_m.is_finite() {
                format!("{:.2}", r.min_clearance_m)
            } else {
                "-".into()
            },
            r.goal_error_m,
            r.ndtw,
            r.reference_rmse_m,
            r.max_speed_mps,
            r.replans,
            r.deadline_misses
        );
    }
    let both = results.iter().any(|r| r.planner) && results.iter().any(|r| !r.planner);
    if results.len() > 1 {
        let _ = writeln!(
            out,
            "\n| category | runs | success (planner) | collisions (planner) |{}",
            if both {
                " success (no planner) | collisions (no planner) |"
            } else {
                ""
            }
        );
        let _ = writeln!(
            out,
            "|---|---|---|---|{}",
            if both { "---|---|" } else { "" }
        );
        let mut cats: Vec<&str> = results.iter().map(|r| r.category.as_str()).collect();
        cats.sort();
        cats.dedup();
        let mut add_row = |name: &str, pick: &dyn Fn(&ScenarioResult) -> bool| {
            let cell = |planner: bool| {
                let rs: Vec<&ScenarioResult> = results
                    .iter()
                    .filter(|r| r.planner == planner && pick(r))
                    .collect();
                let ok = rs.iter().filter(|r| r.success).count();
                let col: usize = rs.iter().map(|r| r.collisions).sum();
                (rs.len(), ok, col)
            };
            let primary = results.first().map(|r| r.planner).unwrap_or(true);
            let (n, ok, col) = cell(primary || both);
            let mut row = format!("| {name} | {n} | {ok}/{n} | {col} |");
            if both {
                let (n2, ok2, col2) = cell(false);
                row.push_str(&format!(" {ok2}/{n2} | {col2} |"));
            }
            let _ = writeln!(out, "{row}");
        };
        for c in &cats {
            add_row(c, &|r: &ScenarioResult| r.category == *c);
        }
        add_row("all", &|_| true);
    }
    out
}
