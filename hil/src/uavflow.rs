//! Closed-loop batch over the UAV-Flow-Sim reference paths (`../shared/data/uavflow`, read in
//! place: the files have no licence and are never copied into this repository).
//!
//! Each task's `reference_path_preprocessed` (start-pose frame: x forward, y right, z up, UE
//! left-handed, centimetres) becomes the imagined polyline of a scenario in world ENU metres with
//! the vehicle starting at the origin facing east: `x_enu = x / 100`, `y_enu = -y / 100`,
//! `z_enu = takeoff altitude + z / 100` (kept at least 0.5 m above the ground). Two variants per
//! task: free space, and a pole placed across the path at half its length (the obstacle the
//! imagination never saw), only where the path's middle lies at least 1.5 m (horizontally) from
//! both its ends. Turn/Rotate tasks have no translation and are skipped (counted).

use crate::scenario::{Category, ImaginationSpec, ObstacleSpec, Scenario, StartSpec, SuccessSpec};
use std::path::{Path, PathBuf};

/// Most points a reference may have (the stack's capacity is 128).
pub const MAX_POINTS: usize = 120;

/// Take-off altitude of the batch, m.
pub const TAKEOFF_ALT_M: f64 = 2.0;

/// One UAV-Flow task turned into scenarios.
#[derive(Debug, Clone)]
pub struct UavFlowTask {
    /// The task file.
    pub file: PathBuf,
    /// Its category.
    pub category: Category,
    /// The polyline in world ENU, m (consecutive points at least 5 cm apart).
    pub points_enu_m: Vec<[f64; 3]>,
    /// The instruction.
    pub instruction: String,
}

fn category_of(name: &str) -> Option<Category> {
    Category::ALL.into_iter().find(|c| c.name() == name)
}

/// Reads every task listed in `dir/index.csv` from `dir/test_jsons/`. Tasks without translation
/// (Turn, Rotate, or paths shorter than 0.5 m) are returned in the second list by name.
///
/// # Errors
/// The folder or its index is missing or unreadable, or a task file is malformed (named).
pub fn load_tasks(dir: &Path) -> Result<(Vec<UavFlowTask>, Vec<String>), String> {
    let index = dir.join("index.csv");
    let text = std::fs::read_to_string(&index).map_err(|e| format!("{}: {e}", index.display()))?;
    let mut tasks = Vec::new();
    let mut skipped = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let mut cols = line.splitn(3, ',');
        let (Some(file), Some(cat)) = (cols.next(), cols.next()) else {
            return Err(format!(
                "{}: line {} has no file,category",
                index.display(),
                i + 1
            ));
        };
        let category = category_of(cat).ok_or_else(|| {
            format!(
                "{}: line {}: unknown category {cat}",
                index.display(),
                i + 1
            )
        })?;
        let path = dir.join("test_jsons").join(file);
        let raw = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&raw).map_err(|e| format!("{}: {e}", path.display()))?;
        let pts = v["reference_path_preprocessed"]
            .as_array()
            .ok_or_else(|| format!("{}: no reference_path_preprocessed", path.display()))?;
        let mut out: Vec<[f64; 3]> = Vec::with_capacity(pts.len());
        for (k, p) in pts.iter().enumerate() {
            let c = |j: usize| p.get(j).and_then(serde_json::Value::as_f64);
            let (Some(x), Some(y), Some(z)) = (c(0), c(1), c(2)) else {
                return Err(format!(
                    "{}: reference_path_preprocessed[{k}] is not [x, y, z, ...]",
                    path.display()
                ));
            };
            let q = [x / 100.0, -y / 100.0, (TAKEOFF_ALT_M + z / 100.0).max(0.5)];
            if out.last().is_none_or(|l| {
                ((l[0] - q[0]).powi(2) + (l[1] - q[1]).powi(2) + (l[2] - q[2]).powi(2)).sqrt()
                    >= 0.05
            }) {
                out.push(q);
            }
        }
        // the stack takes at most 128 points a reference: keep every k-th and the last
        if out.len() > MAX_POINTS {
            let k = out.len().div_ceil(MAX_POINTS - 1);
            let last = out[out.len() - 1];
            out = out.iter().step_by(k).copied().collect();
            if out.last() != Some(&last) {
                out.push(last);
            }
        }
        let length: f64 = out
            .windows(2)
            .map(|w| {
                ((w[1][0] - w[0][0]).powi(2)
                    + (w[1][1] - w[0][1]).powi(2)
                    + (w[1][2] - w[0][2]).powi(2))
                .sqrt()
            })
            .sum();
        let name = file.trim_end_matches(".json").to_string();
        if matches!(category, Category::Turn | Category::Rotate) || length < 0.5 || out.len() < 2 {
            skipped.push(name);
            continue;
        }
        tasks.push(UavFlowTask {
            file: path,
            category,
            points_enu_m: out,
            instruction: v["instruction"].as_str().unwrap_or("").to_string(),
        });
    }
    Ok((tasks, skipped))
}

/// Horizontal distance a pole keeps from the start and the end of a path, m: take-off and
/// landing are vertical lines flown by PX4, not planned, so a pole there would test nothing.
pub const POLE_CLEAR_OF_ENDS_M: f64 = 1.5;

/// The pole variant of a task, when the path's middle is far enough (horizontally) from both of
/// its ends; `None` for short or vertical paths.
pub fn pole_scenario_of(t: &UavFlowTask) -> Option<Scenario> {
    let s = scenario_of(t, true);
    let (first, last) = (t.points_enu_m.first()?, t.points_enu_m.last()?);
    let ok = s.obstacles.iter().all(|o| match o {
        ObstacleSpec::Cylinder { x_m, y_m, .. } => [first, last]
            .iter()
            .all(|e| ((e[0] - x_m).powi(2) + (e[1] - y_m).powi(2)).sqrt() >= POLE_CLEAR_OF_ENDS_M),
        ObstacleSpec::Box { .. } => true,
    });
    ok.then_some(s)
}

/// The scenario of a task; `with_obstacle` puts a pole (r = 0.3 m) across the path at half its
/// arc length (see [`pole_scenario_of`] for the variant the batch uses).
pub fn scenario_of(t: &UavFlowTask, with_obstacle: bool) -> Scenario {
    let pts = &t.points_enu_m;
    let mut seg = Vec::with_capacity(pts.len());
    let mut total = 0.0;
    for w in pts.windows(2) {
        let d = ((w[1][0] - w[0][0]).powi(2)
            + (w[1][1] - w[0][1]).powi(2)
            + (w[1][2] - w[0][2]).powi(2))
        .sqrt();
        seg.push(d);
        total += d;
    }
    let mut obstacles = Vec::new();
    if with_obstacle {
        let (mut s, mut mid) = (0.0, pts[0]);
        for (k, d) in seg.iter().enumerate() {
            if s + d >= total / 2.0 {
                let f = if *d > 0.0 { (total / 2.0 - s) / d } else { 0.0 };
                mid = [0, 1, 2].map(|j| pts[k][j] + (pts[k + 1][j] - pts[k][j]) * f);
                break;
            }
            s += d;
        }
        obstacles.push(ObstacleSpec::Cylinder {
            x_m: mid[0],
            y_m: mid[1],
            radius_m: 0.3,
            z_min_m: 0.0,
            z_max_m: mid[2] + 3.0,
        });
    }
    let stem = t
        .file
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    Scenario {
        name: format!("uavflow_{stem}{}", if with_obstacle { "_pole" } else { "" }),
        category: t.category,
        instruction: t.instruction.clone(),
        description: "UAV-Flow-Sim reference path".into(),
        start: StartSpec {
            p_enu_m: [0.0, 0.0, 0.0],
            yaw_deg: 0.0,
            takeoff_alt_m: TAKEOFF_ALT_M,
        },
        imagination: ImaginationSpec::Polyline {
            points_enu_m: pts.clone(),
            perturb: None,
        },
        obstacles,
        success: SuccessSpec {
            goal_enu_m: pts.last().copied(),
            radius_m: 1.0,
            max_time_s: total / 1.0 + 20.0,
            yaw_deg: None,
            yaw_tol_deg: 20.0,
            coverage: None,
        },
        frame: Default::default(),
    }
}

/// `<data>/uavflow` ([`realtime::paths::data_dir`]: `IMAGINEUAV_DATA`, `<home>/data`,
/// `<home>/../shared/data`), if it holds an `index.csv`.
pub fn default_dir() -> Option<PathBuf> {
    let p = realtime::paths::data_dir().ok()?.join("uavflow");
    p.join("index.csv").is_file().then_some(p)
}
