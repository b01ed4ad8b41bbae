//! UAV-Flow benchmark: every reference path of the UAV-Flow-Sim test tasks
//! (`../shared/data/uavflow/test_jsons/*.json`, read in place, never copied) flown
//! receding-horizon by the planner with a perfect kinematic follower, in free space and with a
//! pole placed across the path; per category the share of tasks planned collision-free and
//! feasible, and the nDTW of the flown path to the reference.
//!
//! Run: `cargo run --release -p planner --features bench --example uavflow [-- DATA_DIR]` (default
//! `<workspace>/../shared/data/uavflow`). Skips with a message where the data is absent.
//!
//! Conventions:
//! - `reference_path_preprocessed` is in the start-pose frame of UE (left-handed: x forward,
//!   y right, z up), centimetres. ENU here: x = forward, y = -right (left), z = up, metres.
//! - A task "passes" when every replan returns `Ok`, the flown path keeps d_min - 0.02 m from the
//!   obstacle (sampled every 10 ms), |v| <= v_max and |a| <= a_max along it (sampled), and the
//!   vehicle comes to rest within 0.1 m of the path's end.
//! - nDTW = exp(-DTW(R, F) / (|R| d_th)) over positions (Ilharco et al. 2019), R the reference
//!   points, F the flown path sampled every 0.1 s, d_th = 1 m. (UAV-Flow's own metric also mixes
//!   in cosines of the attitude angles; this one is position only.)
//! - Tasks whose path has no translation (Turn, Rotate: positions all zero) are counted as
//!   "no path" (the planner correctly returns `BadInput`).
//! - The obstacle: a capsule of radius 0.3 m and length 4 m centred on the path at half its arc
//!   length, its axis vertical for a mostly horizontal path and horizontal (perpendicular to the
//!   path) otherwise; only on paths of at least 2 m.

use planner::{DistanceField, NoDeadline, PlanOutcome, Planner, PlannerParams, StartState, Vec3};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Free space, or free space with one capsule.
struct World {
    pole: Option<(Vec3, Vec3, f64)>,
}

impl DistanceField for World {
    fn distance(&self, p: &Vec3) -> f64 {
        self.distance_and_gradient(p).0
    }
    fn distance_and_gradient(&self, p: &Vec3) -> (f64, Vec3) {
        match self.pole {
            None => (100.0, Vec3::z()),
            Some((a, b, r)) => {
                let ab = b - a;
                let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                let d = p - (a + ab * t);
                let n = d.norm();
                let g = if n > 1e-12 { d / n } else { Vec3::z() };
                (n - r, g)
            }
        }
    }
}

#[derive(Default)]
struct Tally {
    tasks: usize,
    no_path: usize,
    free_pass: usize,
    free_ndtw: f64,
    obs_tasks: usize,
    obs_pass: usize,
    obs_ndtw: f64,
}

struct Flight {
    pass: bool,
    ndtw: f64,
    why: &'static str,
}

fn ndtw(reference: &[Vec3], flown: &[Vec3], d_th: f64) -> f64 {
    let (n, m) = (reference.len(), flown.len());
    let mut prev = vec![f64::INFINITY; m + 1];
    let mut cur = vec![f64::INFINITY; m + 1];
    prev[0] = 0.0;
    for r in reference {
        cur[0] = f64::INFINITY;
        for j in 1..=m {
            let c = (r - flown[j - 1]).norm();
            cur[j] = c + prev[j].min(cur[j - 1]).min(prev[j - 1]);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    (-prev[m] / (n as f64 * d_th)).exp()
}

fn fly(planner: &mut Planner, reference: &[Vec3], world: &World) -> Flight {
    let p = *planner.params();
    planner.reset_progress();
    let goal = *reference.last().unwrap_or(&Vec3::zeros());
    let mut state = StartState::at_rest(reference[0]);
    let tick = 0.25;
    let mut flown = vec![state.p_enu_m];
    let mut pass = true;
    let mut reached = false;
    let mut why = "";
    for _ in 0..2000 {
        let out = planner.replan(&state, reference, world, &mut NoDeadline);
        if !matches!(out, PlanOutcome::Ok(_)) {
            pass = false;
            if std::env::var_os("UAVFLOW_DEBUG").is_some() {
                eprintln!("  at {:?} v {:?}: {out:?}", state.p_enu_m, state.v_enu_mps);
            }
            why = match out {
                PlanOutcome::Infeasible(_) => "replan Infeasible",
                PlanOutcome::Collision(_) => "replan Collision",
                PlanOutcome::BudgetExhausted(_) => "replan BudgetExhausted",
                _ => "replan BadInput",
            };
            break;
        }
        let t = planner.trajectory();
        let mut k = 1;
        while k as f64 * 0.01 <= tick {
            let s = t.sample(k as f64 * 0.01);
            if world.distance(&s.p_enu_m) < p.d_min_m - 0.02
                || s.v_enu_mps.norm() > p.v_max_mps + 1e-9
                || s.a_enu_mps2.norm() > p.a_max_mps2 + 1e-9
            {
                pass = false;
                why = "limit or clearance violated while flying";
            }
            if k % 10 == 0 {
                flown.push(s.p_enu_m);
            }
            k += 1;
        }
        let s = t.sample(tick);
        state = StartState::from_sample(&s);
        if (state.p_enu_m - goal).norm() < 0.1 && state.v_enu_mps.norm() < 0.05 {
            reached = true;
            break;
        }
    }
    if pass && !reached {
        why = "did not come to rest at the end";
    }
    Flight {
        pass: pass && reached,
        ndtw: ndtw(reference, &flown, 1.0),
        why,
    }
}

fn main() {
    let dir = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/uavflow")
        });
    let index = match std::fs::read_to_string(dir.join("index.csv")) {
        Ok(t) => t,
        Err(e) => {
            println!("skipping: {} absent ({e})", dir.join("index.csv").display());
            return;
        }
    };
    let mut planner = match Planner::new(PlannerParams::default()) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    let mut tallies: BTreeMap<String, Tally> = BTreeMap::new();
    for line in index.lines().skip(1) {
        let mut cols = line.split(',');
        let (Some(file), Some(cat)) = (cols.next(), cols.next()) else {
            continue;
        };
        let path = dir.join("test_jsons").join(file);
        let Ok(text) = std::fs::read_to_string(&path) else {
            println!("skipping {}: unreadable", path.display());
            continue;
        };
        let Ok(j) = serde_json::from_str::<serde_json::Value>(&text) else {
            println!("skipping {}: not JSON", path.display());
            continue;
        };
        let pts: Vec<Vec3> = j["reference_path_preprocessed"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|p| {
                        let c = |i: usize| p.get(i).and_then(|v| v.as_f64());
                        // UE start frame (x fwd, y right, z up; cm) -> ENU-like (x fwd, y left).
                        Some(Vec3::new(c(0)? / 100.0, -c(1)? / 100.0, c(2)? / 100.0))
                    })
                    .collect()
            })
            .unwrap_or_default();
        let t = tallies.entry(cat.to_string()).or_default();
        t.tasks += 1;
        // Subsample long paths to the reference capacity.
        let stride = pts
            .len()
            .div_ceil(planner::reference::MAX_REFERENCE_POINTS)
            .max(1);
        let mut reference: Vec<Vec3> = pts.iter().step_by(stride).copied().collect();
        if let (Some(last), Some(r_last)) = (pts.last(), reference.last()) {
            if last != r_last {
                reference.push(*last);
            }
        }
        let length: f64 = reference.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        if length < 1e-3 {
            t.no_path += 1;
            continue;
        }
        let free = fly(&mut planner, &reference, &World { pole: None });
        t.free_pass += usize::from(free.pass);
        if !free.pass {
            println!("{cat} {file} free space: {}", free.why);
        }
        t.free_ndtw += free.ndtw;
        if length >= 2.0 {
            // Midpoint by arc length and the tangent there.
            let mut s = 0.0;
            let mut mid = (reference[0], Vec3::x());
            for w in reference.windows(2) {
                let l = (w[1] - w[0]).norm();
                if s + l >= length / 2.0 && l > 0.0 {
                    let u = (length / 2.0 - s) / l;
                    mid = (w[0] + (w[1] - w[0]) * u, (w[1] - w[0]) / l);
                    break;
                }
                s += l;
            }
            let (c, tan) = mid;
            let axis = if tan.z.abs() < 0.7 {
                Vec3::z()
            } else {
                let h = tan.cross(&Vec3::x());
                if h.norm() > 1e-6 {
                    h.normalize()
                } else {
                    Vec3::y()
                }
            };
            let world = World {
                pole: Some((c - axis * 2.0, c + axis * 2.0, 0.3)),
            };
            let obs = fly(&mut planner, &reference, &world);
            t.obs_tasks += 1;
            t.obs_pass += usize::from(obs.pass);
            if !obs.pass {
                println!("{cat} {file} pole: {}", obs.why);
            }
            t.obs_ndtw += obs.ndtw;
        }
    }
    println!("| category | tasks | no path | free: pass | free: nDTW | pole: tasks | pole: pass | pole: nDTW |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    let pct = |a: usize, b: usize| {
        if b == 0 {
            "-".to_string()
        } else {
            format!("{:.0} % ({a}/{b})", 100.0 * a as f64 / b as f64)
        }
    };
    let avg = |s: f64, b: usize| {
        if b == 0 {
            "-".to_string()
        } else {
            format!("{:.3}", s / b as f64)
        }
    };
    for (cat, t) in &tallies {
        let flown = t.tasks - t.no_path;
        println!(
            "| {cat} | {} | {} | {} | {} | {} | {} | {} |",
            t.tasks,
            t.no_path,
            pct(t.free_pass, flown),
            avg(t.free_ndtw, flown),
            t.obs_tasks,
            pct(t.obs_pass, t.obs_tasks),
            avg(t.obs_ndtw, t.obs_tasks)
        );
    }
}
