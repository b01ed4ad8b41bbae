//! Reading the setpoints back from a replay's output stream, and the replay's plots.

use nalgebra::Vector3;

use super::{ReplayReport, ReplaySetpoint};
use crate::plot;
use realtime::ulog::read::{state_stream, UlogStreams};

impl ReplayReport {
    /// The setpoint rows of [`ReplayReport::outputs`] as (t_us, setpoint), in order. Lines that
    /// are not setpoint rows are skipped.
    pub fn setpoints(&self) -> Vec<(u64, ReplaySetpoint)> {
        let text = String::from_utf8_lossy(&self.outputs);
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .filter_map(|l| {
                let mut it = l.split(',');
                let t: u64 = it.next()?.parse().ok()?;
                if it.next()? != "S" {
                    return None;
                }
                let v: Vec<f64> = it.map(|x| x.parse::<f64>().ok()).collect::<Option<_>>()?;
                if v.len() != 10 {
                    return None;
                }
                Some((
                    t,
                    ReplaySetpoint {
                        p_enu_m: Vector3::new(v[0], v[1], v[2]),
                        v_enu_mps: Vector3::new(v[3], v[4], v[5]),
                        a_enu_mps2: Vector3::new(v[6], v[7], v[8]),
                        yaw_rad: v[9],
                    },
                ))
            })
            .collect()
    }
}

/// The replay's plots as (file name, SVG): `replay_top.svg` (flown vs setpoints, x-y),
/// `replay_altitude.svg` (z vs t) and `replay_limits.svg` (setpoint and logged |v|, setpoint |a|,
/// against `v_max_mps` / `a_max_mps2`). Times are seconds since the first logged state.
pub fn plots(
    report: &ReplayReport,
    log: &UlogStreams,
    v_max_mps: f64,
    a_max_mps2: f64,
) -> Vec<(&'static str, String)> {
    let states = state_stream(log);
    let t0 = states.first().map_or(0, |s| s.t_us);
    let ts = |t: u64| (t as f64 - t0 as f64) * 1e-6;
    let valid: Vec<_> = states.iter().filter(|s| s.xy_valid && s.z_valid).collect();
    let sps = report.setpoints();
    let flown_xy: Vec<(f64, f64)> = valid.iter().map(|s| (s.p_enu_m.x, s.p_enu_m.y)).collect();
    let planned_xy: Vec<(f64, f64)> = sps
        .iter()
        .map(|(_, s)| (s.p_enu_m.x, s.p_enu_m.y))
        .collect();
    let flown_z: Vec<(f64, f64)> = valid.iter().map(|s| (ts(s.t_us), s.p_enu_m.z)).collect();
    let planned_z: Vec<(f64, f64)> = sps.iter().map(|(t, s)| (ts(*t), s.p_enu_m.z)).collect();
    let flown_v: Vec<(f64, f64)> = valid
        .iter()
        .map(|s| (ts(s.t_us), s.v_enu_mps.norm()))
        .collect();
    let planned_v: Vec<(f64, f64)> = sps
        .iter()
        .map(|(t, s)| (ts(*t), s.v_enu_mps.norm()))
        .collect();
    let planned_a: Vec<(f64, f64)> = sps
        .iter()
        .map(|(t, s)| (ts(*t), s.a_enu_mps2.norm()))
        .collect();
    let title = |what: &str| format!("{} ({}): {what}", report.log, report.planner);
    vec![
        (
            "replay_top.svg",
            plot::top_view(&title("top view"), &[], &planned_xy, &flown_xy, &[]),
        ),
        (
            "replay_altitude.svg",
            plot::altitude_plot(&title("altitude"), &[], &planned_z, &flown_z),
        ),
        (
            "replay_limits.svg",
            plot::limits_plot(
                &title("speed and acceleration"),
                &[("flown", flown_v), ("setpoint", planned_v)],
                v_max_mps,
                &[("setpoint", planned_a)],
                a_max_mps2,
            ),
        ),
    ]
}
