//! Scenario files: a world (obstacles), a start pose, an instruction, the imagination source and
//! the success criteria, in TOML (`scenarios/*.toml`).
//!
//! ## Why files
//! A suite is data, not code: the built-in suite in `scenarios/` covers the ten UAV-Flow motion
//! categories, and users add their own without rebuilding. A bad file gives one error line naming
//! the file and the field.
//!
//! ## Frames
//! World ENU, metres, degrees only where the key says `_deg`. Yaw 0 = facing east (+x), counter-
//! clockwise positive (ENU convention).

use nalgebra::Vector3;
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// The ten UAV-Flow motion categories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize)]
pub enum Category {
    /// Fly towards a target.
    Approach,
    /// Back away from a target.
    Retreat,
    /// Pass by or through (a gap, under a bridge).
    Pass,
    /// Land on or near a target.
    Land,
    /// Turn in place towards a direction.
    Turn,
    /// Move to a point.
    Move,
    /// Lateral shift.
    Shift,
    /// Rotate by an angle.
    Rotate,
    /// Circle around a target.
    Surround,
    /// Climb or descend.
    #[serde(rename = "Ascend/Descend", alias = "AscendDescend")]
    AscendDescend,
}

impl Category {
    /// All categories in report order.
    pub const ALL: [Category; 10] = [
        Category::Approach,
        Category::Retreat,
        Category::Pass,
        Category::Land,
        Category::Turn,
        Category::Move,
        Category::Shift,
        Category::Rotate,
        Category::Surround,
        Category::AscendDescend,
    ];

    /// Display name (as UAV-Flow writes it).
    pub fn name(self) -> &'static str {
        match self {
            Category::Approach => "Approach",
            Category::Retreat => "Retreat",
            Category::Pass => "Pass",
            Category::Land => "Land",
            Category::Turn => "Turn",
            Category::Move => "Move",
            Category::Shift => "Shift",
            Category::Rotate => "Rotate",
            Category::Surround => "Surround",
            Category::AscendDescend => "Ascend/Descend",
        }
    }
}

/// An obstacle primitive, as the scenario file spells it.
///
/// Boilerplate, on purpose: the same fields as the planner's `Primitive` (`planner::map`), which
/// the pure planner keeps free of serde; this is the file format's side of that boundary,
/// converted in one place (`hil/src/world.rs`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObstacleSpec {
    /// Axis-aligned box.
    Box {
        /// Minimum corner, m.
        min_enu_m: [f64; 3],
        /// Maximum corner, m.
        max_enu_m: [f64; 3],
    },
    /// Vertical cylinder.
    Cylinder {
        /// Axis position x, m.
        x_m: f64,
        /// Axis position y, m.
        y_m: f64,
        /// Radius, m.
        radius_m: f64,
        /// Bottom, m.
        z_min_m: f64,
        /// Top, m.
        z_max_m: f64,
    },
}

/// Where the vehicle starts.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    /// Start position on the ground, m.
    pub p_enu_m: [f64; 3],
    /// Start heading, deg (ENU: 0 = east, CCW positive).
    #[serde(default)]
    pub yaw_deg: f64,
    /// Take-off altitude above the start, m.
    pub takeoff_alt_m: f64,
}

/// Perturbations applied to the given polyline to mimic imagination errors.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct PerturbSpec {
    /// Lateral drift growing linearly with arc length, m per m travelled.
    #[serde(default)]
    pub drift_m_per_m: f64,
    /// Gaussian jitter added to each point, standard deviation, m.
    #[serde(default)]
    pub jitter_m: f64,
    /// Scale error about the first point (1.0 = none).
    #[serde(default = "one")]
    pub scale: f64,
    /// Seed of the perturbation noise.
    #[serde(default)]
    pub seed: u64,
}

fn one() -> f64 {
    1.0
}

/// Where the imagined reference polyline comes from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "source", rename_all = "snake_case", deny_unknown_fields)]
pub enum ImaginationSpec {
    /// A given polyline (world ENU, m), optionally perturbed.
    Polyline {
        /// The points.
        points_enu_m: Vec<[f64; 3]>,
        /// Perturbations.
        #[serde(default)]
        perturb: Option<PerturbSpec>,
    },
    /// The inference pipeline with the test models (simulated camera frames as o_t).
    Inference {
        /// Model folder (relative to the workspace root).
        model_dir: PathBuf,
        /// Sizes the models are checked against: `test_small` (default), `bench`, `imagineuav`.
        #[serde(default)]
        contract: Option<String>,
        /// Imagine again from a new camera frame this often, s (default 2).
        #[serde(default)]
        reimagine_period_s: Option<f64>,
    },
}

/// What counts as success.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuccessSpec {
    /// The goal position, m; default: the end of the (unperturbed) polyline.
    #[serde(default)]
    pub goal_enu_m: Option<[f64; 3]>,
    /// Success radius around the goal, m.
    pub radius_m: f64,
    /// Time limit of the flight after take-off, s.
    pub max_time_s: f64,
    /// Final heading to reach, deg, with tolerance (Turn/Rotate), if any.
    #[serde(default)]
    pub yaw_deg: Option<f64>,
    /// Heading tolerance, deg.
    #[serde(default = "yaw_tol")]
    pub yaw_tol_deg: f64,
    /// Share of the imagined polyline's points the flown path must pass within `radius_m` of
    /// (0..1), for paths whose goal alone says little (a closed loop ends where it starts).
    #[serde(default)]
    pub coverage: Option<f64>,
}

fn yaw_tol() -> f64 {
    20.0
}

/// One scenario.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// Motion category.
    pub category: Category,
    /// The language instruction.
    pub instruction: String,
    /// What the scenario tests, for the report.
    #[serde(default)]
    pub description: String,
    /// Start pose.
    pub start: StartSpec,
    /// Imagination source.
    pub imagination: ImaginationSpec,
    /// Obstacles.
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// Success criteria.
    pub success: SuccessSpec,
    /// How `fly --scenario` places the polyline: `"mission_start"` (default) relative to the
    /// vehicle's pose when the mission starts (the scenario's start pose maps onto it: its
    /// position, and its `yaw_deg` onto the vehicle's heading); `"local"` as given, in PX4's
    /// local frame. `sim` flies the scenario's own world either way.
    #[serde(default)]
    pub frame: ScenarioFrame,
}

/// See [`Scenario::frame`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScenarioFrame {
    /// Relative to the vehicle's pose at mission start.
    #[default]
    MissionStart,
    /// PX4's local frame, as given.
    Local,
}

impl Scenario {
    /// The polyline `fly --scenario` flies and its frame: relative to the scenario's start pose
    /// (x ahead along `start.yaw_deg`, y left, z up) for [`ScenarioFrame::MissionStart`], as
    /// given for [`ScenarioFrame::Local`]. `None` for the inference source.
    pub fn fly_reference(&self) -> Option<(Vec<Vector3<f64>>, ScenarioFrame)> {
        let poly = imagined_polyline(self)?;
        Some(match self.frame {
            ScenarioFrame::Local => (poly, ScenarioFrame::Local),
            ScenarioFrame::MissionStart => {
                let start = self.start_enu_m();
                let (s, c) = self.start.yaw_deg.to_radians().sin_cos();
                let rel = poly
                    .iter()
                    .map(|p| {
                        let d = p - start;
                        Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
                    })
                    .collect();
                (rel, ScenarioFrame::MissionStart)
            }
        })
    }
}

/// A scenario file could not be used.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The file.
    pub file: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "scenario {}: {}", self.file, self.message)
    }
}

impl std::error::Error for ScenarioError {}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Scenario {
    /// Parses and validates scenario TOML; `file` names it in errors.
    ///
    /// # Errors
    /// One [`ScenarioError`] line naming the file and the field.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let err = |m: String| ScenarioError {
            file: file.to_string(),
            message: m,
        };
        // The message alone ("invalid type: string, expected f64") does not say which key: add
        // the line, its text and its section.
        let s: Scenario = toml::from_str(text).map_err(|e| {
            err(format!(
                "{}{}",
                e.message().replace('\n', " "),
                realtime::config::line_col(text, e.span())
            ))
        })?;
        s.validate().map_err(err)?;
        Ok(s)
    }

    /// Loads a scenario file.
    ///
    /// # Errors
    /// See [`Scenario::from_toml_str`].
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml_str(&text, &file)
    }

    fn validate(&self) -> Result<(), String> {
        if !finite3(&self.start.p_enu_m) || !self.start.yaw_deg.is_finite() {
            return Err("start.p_enu_m / start.yaw_deg must be finite".into());
        }
        if !(0.5..=50.0).contains(&self.start.takeoff_alt_m) {
            return Err(format!(
                "start.takeoff_alt_m = {} is out of range: allowed range 0.5 ..= 50 m",
                self.start.takeoff_alt_m
            ));
        }
        if let ImaginationSpec::Polyline {
            points_enu_m,
            perturb,
        } = &self.imagination
        {
            if points_enu_m.len() < 2 {
                return Err(format!(
                    "imagination.points_enu_m has {} points: at least 2 are needed",
                    points_enu_m.len()
                ));
            }
            if let Some(i) = points_enu_m.iter().position(|p| !finite3(p)) {
                return Err(format!("imagination.points_enu_m[{i}] is not finite"));
            }
            if let Some(p) = perturb {
                if !(p.drift_m_per_m.is_finite() && p.jitter_m.is_finite() && p.scale.is_finite())
                    || p.jitter_m < 0.0
                    || p.scale <= 0.0
                {
                    return Err("imagination.perturb: drift_m_per_m, jitter_m >= 0 and scale > 0 must be finite".into());
                }
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let ok = match o {
                ObstacleSpec::Box {
                    min_enu_m,
                    max_enu_m,
                } => {
                    finite3(min_enu_m)
                        && finite3(max_enu_m)
                        && (0..3).all(|k| min_enu_m[k] < max_enu_m[k])
                }
                ObstacleSpec::Cylinder {
                    x_m,
                    y_m,
                    radius_m,
                    z_min_m,
                    z_max_m,
                } => {
                    [x_m, y_m, radius_m, z_min_m, z_max_m]
                        .iter()
                        .all(|v| v.is_finite())
                        && *radius_m > 0.0
                        && z_min_m < z_max_m
                }
            };
            if !ok {
                return Err(format!(
                    "obstacles[{i}] is degenerate (need finite values, min < max, radius > 0)"
                ));
            }
        }
        if !(self.success.radius_m > 0.0 && self.success.max_time_s > 0.0) {
            return Err("success.radius_m and success.max_time_s must be > 0".into());
        }
        Ok(())
    }

    /// The start position as a vector.
    pub fn start_enu_m(&self) -> Vector3<f64> {
        Vector3::from(self.start.p_enu_m)
    }

    /// The goal: `success.goal_enu_m`, else the last point of the given polyline, else the
    /// take-off point.
    pub fn goal_enu_m(&self) -> Vector3<f64> {
        if let Some(g) = self.success.goal_enu_m {
            return Vector3::from(g);
        }
        match &self.imagination {
            ImaginationSpec::Polyline { points_enu_m, .. } => points_enu_m
                .last()
                .map(|p| Vector3::from(*p))
                .unwrap_or_else(|| self.start_enu_m()),
            ImaginationSpec::Inference { .. } => {
                self.start_enu_m() + Vector3::new(0.0, 0.0, self.start.takeoff_alt_m)
            }
        }
    }
}

/// The reference polyline the scenario feeds the stack: the given points with the perturbations
/// applied (deterministic for a seed). `None` for the inference source.
pub fn imagined_polyline(s: &Scenario) -> Option<Vec<Vector3<f64>>> {
    let ImaginationSpec::Polyline {
        points_enu_m,
        perturb,
    } = &s.imagination
    else {
        return None;
    };
    let pts: Vec<Vector3<f64>> = points_enu_m.iter().map(|p| Vector3::from(*p)).collect();
    let Some(pert) = perturb else {
        return Some(pts);
    };
    let origin = pts[0];
    let mut rng = SplitMix64(pert.seed ^ 0x9E37_79B9_7F4A_7C15);
    let mut out = Vec::with_capacity(pts.len());
    let mut s_m = 0.0;
    for (i, p) in pts.iter().enumerate() {
        if i > 0 {
            s_m += (p - pts[i - 1]).norm();
        }
        // direction of travel here, for the lateral drift
        let dir = if i + 1 < pts.len() {
            pts[i + 1] - p
        } else {
            p - pts[i.saturating_sub(1)]
        };
        let lateral = Vector3::new(-dir.y, dir.x, 0.0);
        let lateral = if lateral.norm() > 1e-9 {
            lateral.normalize()
        } else {
            Vector3::new(0.0, 1.0, 0.0)
        };
        let jitter = Vector3::new(rng.gauss(), rng.gauss(), rng.gauss() * 0.3) * pert.jitter_m;
        let q = origin + (p - origin) * pert.scale + lateral * (pert.drift_m_per_m * s_m) + jitter;
        out.push(q);
    }
    Some(out)
}

/// A small deterministic generator (SplitMix64) for perturbations and sensor noise.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    pub fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The scenarios of a folder (every `*.toml`), sorted by file name.
///
/// # Errors
/// The first file that fails to load, or an unreadable folder.
pub fn load_suite(dir: &Path) -> Result<Vec<(PathBuf, Scenario)>, ScenarioError> {
    let rd = std::fs::read_dir(dir).map_err(|e| ScenarioError {
        file: dir.display().to_string(),
        message: format!("cannot read the suite folder: {e}"),
    })?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(ScenarioError {
            file: dir.display().to_string(),
            message: "holds no *.toml scenario".into(),
        });
    }
    files
        .into_iter()
        .map(|f| Scenario::load(&f).map(|s| (f, s)))
        .collect()
}

/// The built-in suite folder, `<home>/scenarios` ([`realtime::paths::home_dir_or_relative`]).
pub fn builtin_suite_dir() -> PathBuf {
    realtime::paths::home_dir_or_relative("scenarios")
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = r#"
name = "t"
category = "Pass"
instruction = "pass the pole"
[start]
p_enu_m = [0, 0, 0]
takeoff_alt_m = 2
[imagination]
source = "polyline"
points_enu_m = [[0, 0, 2], [10, 0, 2]]
[[obstacles]]
type = "cylinder"
x_m = 5
y_m = 0
radius_m = 0.4
z_min_m = 0
z_max_m = 5
[success]
radius_m = 1
max_time_s = 40
"#;

    #[test]
    fn parses_and_defaults_goal() {
        let s = Scenario::from_toml_str(OK, "t.toml").expect("valid");
        assert_eq!(s.category, Category::Pass);
        assert_eq!(s.goal_enu_m(), Vector3::new(10.0, 0.0, 2.0));
        assert_eq!(imagined_polyline(&s).map(|p| p.len()), Some(2));
    }

    #[test]
    fn a_type_error_names_the_key_and_its_line() {
        let e = Scenario::from_toml_str(
            &OK.replace("takeoff_alt_m = 2", "takeoff_alt_m = \"high\""),
            "x.toml",
        )
        .expect_err("a string altitude")
        .to_string();
        assert!(e.contains("x.toml"), "{e}");
        assert!(e.contains("line 7"), "{e}");
        assert!(e.contains("takeoff_alt_m") && e.contains("[start]"), "{e}");
    }

    #[test]
    fn bad_files_name_the_field() {
        let e = Scenario::from_toml_str(&OK.replace("radius_m = 0.4", "radius_m = -1"), "x.toml")
            .expect_err("bad radius");
        assert!(e.to_string().contains("obstacles[0]"), "{e}");
        let e = Scenario::from_toml_str(&OK.replace("[10, 0, 2]]", "]"), "x.toml")
            .expect_err("1 point");
        assert!(e.to_string().contains("points_enu_m"), "{e}");
        let e = Scenario::from_toml_str(
            &OK.replace("category = \"Pass\"", "category = \"Dance\""),
            "x.toml",
        )
        .expect_err("category");
        assert!(e.to_string().contains("x.toml"), "{e}");
        let e = Scenario::from_toml_str(
            &OK.replace("takeoff_alt_m = 2", "takeoff_alt_m = 200"),
            "x.toml",
        )
        .expect_err("alt");
        assert!(e.to_string().contains("takeoff_alt_m"), "{e}");
    }

    #[test]
    fn perturbation_is_deterministic_and_applied() {
        let t = OK.replace(
            "points_enu_m = [[0, 0, 2], [10, 0, 2]]",
            "points_enu_m = [[0, 0, 2], [5, 0, 2], [10, 0, 2]]\nperturb = { drift_m_per_m = 0.1, jitter_m = 0.0, scale = 1.0, seed = 1 }",
        );
        let s = Scenario::from_toml_str(&t, "t.toml").expect("valid");
        let a = imagined_polyline(&s).expect("polyline");
        let b = imagined_polyline(&s).expect("polyline");
        assert_eq!(a, b);
        assert!(
            (a[2].y - 1.0).abs() < 1e-9,
            "drift 0.1 m/m over 10 m: {}",
            a[2].y
        );
    }
}
