//! Calibration against a real PX4 SITL flight: replay its setpoint schedule, compute its figures.
//!
//! ## Overview
//! `../shared/data/px4_response` holds an OFFBOARD flight of a real PX4 SITL (SIH): every
//! SET_POSITION_TARGET_LOCAL_NED sent (50 Hz, with type_mask; `t` = seconds since ARM on PX4's
//! clock), the commands, and every LOCAL_POSITION_NED / ATTITUDE_QUATERNION received.
//! [`load_px4_response`] reads it, [`replay_into_sim`] feeds the same setpoints and commands at
//! the same times into a [`SimPx4Core`] (no network) and records its telemetry, and
//! [`response_figures`] computes, for either trace, the figures of the data set's README with its
//! definitions: delay to 10 %, t50 and 10–90 % rise of the x / y / z steps, the whole yaw step
//! (delay, t50, rise, overshoot, settling), the take-off times and the circle's lag.

use super::core::{SimPx4Config, SimPx4Core};
use mavlink::dialects::common::*;
use mavlink::MavHeader;

pub use super::response_data::{
    load_px4_response, CommandRow, ResponseData, ResponseError, SetpointRow, Trace,
};

fn setpoint_message(r: &SetpointRow) -> MavMessage {
    let v = r.values.map(|x| x as f32);
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x: v[0],
        y: v[1],
        z: v[2],
        vx: v[3],
        vy: v[4],
        vz: v[5],
        afx: v[6],
        afy: v[7],
        afz: v[8],
        yaw: v[9],
        yaw_rate: v[10],
        type_mask: PositionTargetTypemask::from_bits_truncate(r.type_mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

fn command_message(c: &CommandRow) -> Option<MavMessage> {
    let command = match c.command {
        176 => MavCmd::MAV_CMD_DO_SET_MODE,
        400 => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        21 => MavCmd::MAV_CMD_NAV_LAND,
        _ => return None,
    };
    let p = c.params;
    Some(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    }))
}

/// Replays the real flight's setpoints and commands, at their PX4-clock times, into a fresh
/// [`SimPx4Core`] built from `cfg`, until `t_end_s` after ARM; records the core's
/// LOCAL_POSITION_NED and ATTITUDE_QUATERNION (stamped with their time_boot_ms) as a [`Trace`].
pub fn replay_into_sim(data: &ResponseData, cfg: SimPx4Config, t_end_s: f64) -> Trace {
    let mut core = SimPx4Core::new(cfg);
    let t0 = data.t0_boot_s;
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let mut events: Vec<(f64, MavMessage)> = data
        .setpoints
        .iter()
        .map(|r| (r.t_s + t0, setpoint_message(r)))
        .collect();
    events.extend(
        data.commands
            .iter()
            .filter_map(|c| command_message(c).map(|m| (c.t_s + t0, m))),
    );
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut trace = Trace::default();
    let collect = |core: &mut SimPx4Core, trace: &mut Trace| {
        let now = core.time_s();
        for m in core.due_messages(now) {
            match m {
                MavMessage::LOCAL_POSITION_NED(d) => trace.pos.push((
                    d.time_boot_ms as f64 / 1000.0 - t0,
                    [d.x as f64, d.y as f64, d.z as f64],
                )),
                MavMessage::ATTITUDE_QUATERNION(d) => {
                    let (w, x, y, z) = (d.q1 as f64, d.q2 as f64, d.q3 as f64, d.q4 as f64);
                    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
                    trace
                        .yaw_deg
                        .push((d.time_boot_ms as f64 / 1000.0 - t0, yaw.to_degrees()));
                }
                _ => {}
            }
        }
    };
    for (t, msg) in &events {
        if *t > t_end_s + t0 {
            break;
        }
        let dt = t - core.time_s();
        if dt > 0.0 {
            core.step(dt);
        }
        collect(&mut core, &mut trace);
        let now = core.time_s();
        core.handle_message(msg, &header, now);
    }
    let dt = t_end_s + t0 - core.time_s();
    if dt > 0.0 {
        core.step(dt);
    }
    let far = core.time_s() + 10.0;
    for m in core.due_messages(far) {
        if let MavMessage::LOCAL_POSITION_NED(d) = m {
            trace.pos.push((
                d.time_boot_ms as f64 / 1000.0 - t0,
                [d.x as f64, d.y as f64, d.z as f64],
            ));
        }
    }
    trace
}

/// Figures of one step response (times relative to the step, seconds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepFigures {
    /// Mean over the 1 s before the step.
    pub initial: f64,
    /// Target.
    pub target: f64,
    /// Time to 10 % of the step.
    pub delay_to_10pct_s: Option<f64>,
    /// Time to 50 %.
    pub t50_s: Option<f64>,
    /// 10 % -> 90 % rise time.
    pub rise_10_90_s: Option<f64>,
    /// Peak beyond the target over the hold, percent of the step.
    pub overshoot_pct: f64,
    /// Last exit from the ±5 %-of-step band around the target.
    pub settling_s: Option<f64>,
}

/// Take-off figures (times since ARM, seconds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TakeoffFigures {
    /// Height above the pre-arm ground estimate exceeds 0.1 m.
    pub liftoff_s: Option<f64>,
    /// 90 % of the climb.
    pub t90_s: Option<f64>,
    /// Last exit from ±5 % of the climb around the target, within the take-off phase.
    pub settled_s: Option<f64>,
}

/// The figures the README says repeat from flight to flight.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ResponseFigures {
    /// x +2 m.
    pub step_x: StepFigures,
    /// y +2 m.
    pub step_y: StepFigures,
    /// z 1 m up.
    pub step_z: StepFigures,
    /// yaw +90° (degrees).
    pub step_yaw: StepFigures,
    /// Take-off.
    pub takeoff: TakeoffFigures,
    /// Circle: best time shift of the position against the setpoint, lap 2 [s].
    pub circle_lag_s: Option<f64>,
}

fn crossing(samples: &[(f64, f64)], level: f64, rising: bool) -> Option<f64> {
    for w in samples.windows(2) {
        let ((t0, a), (t1, b)) = (w[0], w[1]);
        let hit = if rising {
            a < level && b >= level
        } else {
            a > level && b <= level
        };
        if hit {
            let f = if (b - a).abs() > 1e-12 {
                (level - a) / (b - a)
            } else {
                0.0
            };
            return Some(t0 + f * (t1 - t0));
        }
    }
    samples
        .first()
        .filter(|s| if rising { s.1 >= level } else { s.1 <= level })
        .map(|s| s.0)
}

fn step_figures(sig: &[(f64, f64)], t_start: f64, t_end: f64, target: f64) -> StepFigures {
    let before: Vec<f64> = sig
        .iter()
        .filter(|(t, _)| *t >= t_start - 1.0 && *t < t_start)
        .map(|s| s.1)
        .collect();
    let initial = if before.is_empty() {
        0.0
    } else {
        before.iter().sum::<f64>() / before.len() as f64
    };
    let step = target - initial;
    let hold: Vec<(f64, f64)> = sig
        .iter()
        .filter(|(t, _)| *t >= t_start && *t < t_end)
        .map(|&(t, v)| (t - t_start, (v - initial) / step))
        .collect();
    let t10 = crossing(&hold, 0.1, true);
    let t50 = crossing(&hold, 0.5, true);
    let t90 = crossing(&hold, 0.9, true);
    let peak = hold.iter().map(|s| s.1).fold(f64::NEG_INFINITY, f64::max);
    let mut settling = None;
    for w in hold.windows(2) {
        let (out_a, out_b) = ((w[0].1 - 1.0).abs() > 0.05, (w[1].1 - 1.0).abs() > 0.05);
        if out_b {
            settling = None;
        } else if out_a {
            settling = Some(w[1].0);
        }
    }
    StepFigures {
        initial,
        target,
        delay_to_10pct_s: t10,
        t50_s: t50,
        rise_10_90_s: t10.zip(t90).map(|(a, b)| b - a),
        overshoot_pct: ((peak - 1.0) * 100.0).max(0.0),
        settling_s: settling,
    }
}

fn phase_start(sp: &[SetpointRow], name: &str) -> Result<f64, ResponseError> {
    sp.iter()
        .find(|r| r.phase == name)
        .map(|r| r.t_s)
        .ok_or_else(|| ResponseError::MissingPhase(name.into()))
}

fn interp_xy(sp: &[SetpointRow], t: f64) -> Option<[f64; 2]> {
    let i = sp.partition_point(|r| r.t_s <= t);
    if i == 0 || i >= sp.len() {
        return None;
    }
    let (a, b) = (&sp[i - 1], &sp[i]);
    let f = (t - a.t_s) / (b.t_s - a.t_s).max(1e-9);
    Some([
        a.values[0] + f * (b.values[0] - a.values[0]),
        a.values[1] + f * (b.values[1] - a.values[1]),
    ])
}

/// Computes the README's figures for `trace` against the schedule in `setpoints`.
///
/// # Errors
/// [`ResponseError::MissingPhase`] when the schedule lacks a phase the figures need.
pub fn response_figures(
    trace: &Trace,
    setpoints: &[SetpointRow],
) -> Result<ResponseFigures, ResponseError> {
    let ph = |n: &str| phase_start(setpoints, n);
    let (sx, sy, sz, syaw, sc, shold) = (
        ph("step_x")?,
        ph("step_y")?,
        ph("step_z")?,
        ph("step_yaw")?,
        ph("circle")?,
        ph("hold_after_circle")?,
    );
    let hover = ph("hover")?;
    let axis =
        |k: usize| -> Vec<(f64, f64)> { trace.pos.iter().map(|(t, p)| (*t, p[k])).collect() };
    let target_at = |t: f64, k: usize| {
        setpoints
            .iter()
            .find(|r| r.t_s >= t)
            .map(|r| r.values[k])
            .unwrap_or(0.0)
    };
    let step_x = step_figures(&axis(0), sx, sy, target_at(sx, 0));
    let step_y = step_figures(&axis(1), sy, sz, target_at(sy, 1));
    let step_z = step_figures(&axis(2), sz, syaw, target_at(sz, 2));
    let step_yaw = step_figures(&trace.yaw_deg, syaw, sc, target_at(syaw, 9).to_degrees());

    // Take-off.
    let z = axis(2);
    let pre: Vec<f64> = z
        .iter()
        .filter(|(t, _)| *t >= -1.0 && *t < 0.0)
        .map(|s| s.1)
        .collect();
    let ground = if pre.is_empty() {
        0.0
    } else {
        pre.iter().sum::<f64>() / pre.len() as f64
    };
    let target_z = target_at(0.0, 2);
    let climb = ground - target_z;
    let h: Vec<(f64, f64)> = z
        .iter()
        .filter(|(t, _)| *t >= 0.0 && *t < hover)
        .map(|&(t, v)| (t, ground - v))
        .collect();
    let liftoff = crossing(&h, 0.1, true);
    let t90 = crossing(&h, 0.9 * climb, true);
    let mut settled = None;
    for w in h.windows(2) {
        let out = |v: f64| (v - climb).abs() > 0.05 * climb;
        if out(w[1].1) {
            settled = None;
        } else if out(w[0].1) {
            settled = Some(w[1].0);
        }
    }

    // Circle lag over lap 2.
    let circle: Vec<SetpointRow> = setpoints
        .iter()
        .filter(|r| r.phase == "circle")
        .cloned()
        .collect();
    let mid = 0.5 * (sc + shold);
    let lap2: Vec<(f64, [f64; 3])> = trace
        .pos
        .iter()
        .filter(|(t, _)| *t >= mid && *t < shold)
        .cloned()
        .collect();
    let mut best: Option<(f64, f64)> = None;
    for k in 0..=150 {
        let tau = k as f64 * 0.01;
        let (mut s2, mut n) = (0.0, 0usize);
        for (t, p) in &lap2 {
            if let Some(q) = interp_xy(&circle, t - tau) {
                s2 += (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                n += 1;
            }
        }
        if n > 0 {
            let rms = (s2 / n as f64).sqrt();
            if best.is_none_or(|(_, r)| rms < r) {
                best = Some((tau, rms));
            }
        }
    }
    Ok(ResponseFigures {
        step_x,
        step_y,
        step_z,
        step_yaw,
        takeoff: TakeoffFigures {
            liftoff_s: liftoff,
            t90_s: t90,
            settled_s: settled,
        },
        circle_lag_s: best.map(|b| b.0),
    })
}

/// The calibrated figures side by side: (name, real, sim). `None` where a figure is undefined.
pub fn comparison(
    real: &ResponseFigures,
    sim: &ResponseFigures,
) -> Vec<(&'static str, Option<f64>, Option<f64>)> {
    let s = |f: &ResponseFigures| {
        [
            f.step_x.delay_to_10pct_s,
            f.step_x.t50_s,
            f.step_x.rise_10_90_s,
            f.step_y.delay_to_10pct_s,
            f.step_y.t50_s,
            f.step_z.delay_to_10pct_s,
            f.step_z.t50_s,
            f.step_z.rise_10_90_s,
            f.step_yaw.delay_to_10pct_s,
            f.step_yaw.t50_s,
            f.step_yaw.rise_10_90_s,
            Some(f.step_yaw.overshoot_pct),
            f.step_yaw.settling_s,
            f.takeoff.liftoff_s,
            f.takeoff.t90_s,
            f.takeoff.settled_s,
            f.circle_lag_s,
        ]
    };
    let names = [
        "x step: delay to 10 % [s]",
        "x step: t50 [s]",
        "x step: rise 10-90 % [s]",
        "y step: delay to 10 % [s]",
        "y step: t50 [s]",
        "z step: delay to 10 % [s]",
        "z step: t50 [s]",
        "z step: rise 10-90 % [s]",
        "yaw step: delay to 10 % [s]",
        "yaw step: t50 [s]",
        "yaw step: rise 10-90 % [s]",
        "yaw step: overshoot [%]",
        "yaw step: settling ±5 % [s]",
        "take-off: lift-off (h > 0.1 m) [s]",
        "take-off: 90 % of climb [s]",
        "take-off: settled ±5 % [s]",
        "circle: lag, lap 2 [s]",
    ];
    let (a, b) = (s(real), s(sim));
    names
        .iter()
        .enumerate()
        .map(|(i, n)| (*n, a[i], b[i]))
        .collect()
}

/// The comparison as a Markdown table: figure, real, sim, sim/real.
pub fn comparison_markdown(rows: &[(&'static str, Option<f64>, Option<f64>)]) -> String {
    let mut s = String::from(
        "| figure | real PX4 SITL | simulated | sim / real |\n| --- | ---: | ---: | ---: |\n",
    );
    let f = |v: Option<f64>| v.map_or("–".to_string(), |x| format!("{x:.2}"));
    for (name, r, m) in rows {
        let ratio = r
            .zip(*m)
            .map(|(r, m)| format!("{:.2}", m / r))
            .unwrap_or_else(|| "–".into());
        s.push_str(&format!("| {name} | {} | {} | {ratio} |\n", f(*r), f(*m)));
    }
    s
}

/// Result of [`calibrate`]: the real and the simulated figures and the side-by-side rows.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// Figures of the real PX4 SITL flight (recomputed from its CSVs).
    pub real: ResponseFigures,
    /// Figures of the simulated PX4 replaying the same schedule.
    pub sim: ResponseFigures,
    /// (figure, real, sim) rows, as in docs/px4sim.md.
    pub rows: Vec<(&'static str, Option<f64>, Option<f64>)>,
    /// The simulated trace (for plots).
    pub sim_trace: Trace,
    /// The data set (for plots).
    pub data: ResponseData,
}

/// Loads the data set in `dir`, replays it into a simulated PX4 built from `cfg` (use
/// `NoiseConfig::none()` for the ground-truth comparison of the docs) and compares the figures.
/// Print `comparison_markdown(&c.rows)` for the table.
///
/// # Errors
/// [`ResponseError`] when the data set cannot be read or lacks a phase.
pub fn calibrate(dir: &std::path::Path, cfg: SimPx4Config) -> Result<Calibration, ResponseError> {
    let data = load_px4_response(dir)?;
    let real = response_figures(&data.real, &data.setpoints)?;
    let sim_trace = replay_into_sim(&data, cfg, 77.0);
    let sim = response_figures(&sim_trace, &data.setpoints)?;
    let rows = comparison(&real, &sim);
    Ok(Calibration {
        real,
        sim,
        rows,
        sim_trace,
        data,
    })
}
