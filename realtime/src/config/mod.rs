//! Deployment configuration: one TOML file per deployment (`configs/sim.toml`,
//! `configs/px4_sitl.toml`, `configs/orin_nx.toml`).
//!
//! ## Why a schema
//! Every physical value is a parameter with a unit and an allowed range, as PX4 declares its
//! parameters. The file is first checked against [`SCHEMA`] (unknown keys, missing keys, types,
//! ranges), so that a bad file gives **one error line naming the key, the value, the unit and the
//! allowed range**; only then is it deserialised into the typed [`Config`]. A test keeps the schema
//! and the structs in agreement.

use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// The type a parameter must have in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A number (integers are accepted and widened).
    Float,
    /// A whole number.
    Int,
    /// `true` / `false`.
    Bool,
    /// A string.
    Str,
    /// An array of strings.
    StrList,
    /// An array of three numbers.
    Vec3,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Float => "a number",
            Kind::Int => "an integer",
            Kind::Bool => "a boolean",
            Kind::Str => "a string",
            Kind::StrList => "an array of strings",
            Kind::Vec3 => "an array of 3 numbers",
        }
    }
}

/// One parameter of the deployment file.
#[derive(Debug, Clone, Copy)]
pub struct Param {
    /// Dotted key, `section.name`.
    pub key: &'static str,
    /// Its type.
    pub kind: Kind,
    /// Its unit ("" where it has none).
    pub unit: &'static str,
    /// Smallest allowed value (numbers, and each element of a `Vec3`).
    pub min: f64,
    /// Largest allowed value.
    pub max: f64,
    /// Whether the key must be present.
    pub required: bool,
    /// What it means.
    pub doc: &'static str,
}

mod schema;
pub use schema::SCHEMA;

/// The typed deployment configuration.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[deployment]`
    pub deployment: DeploymentSection,
    /// `[link]`
    pub link: LinkSection,
    /// `[loop]`
    #[serde(rename = "loop")]
    pub loop_: LoopSection,
    /// `[planner]`
    pub planner: PlannerSection,
    /// `[map]`
    pub map: MapSection,
    /// `[inference]`
    pub inference: InferenceSection,
    /// `[failsafe]`
    pub failsafe: FailsafeSection,
    /// `[log]`
    pub log: LogSection,
    /// `[control]` (may be left out: every key has a default)
    #[serde(default)]
    pub control: ControlSection,
}

/// `[deployment]`
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DeploymentSection {
    /// Name of this deployment.
    pub name: String,
}

/// `[link]`: the MAVLink connection to the autopilot.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinkSection {
    /// `udpin:HOST:PORT`, `udpout:HOST:PORT` or `serial:DEVICE:BAUD`.
    pub url: String,
    /// Our system id.
    pub system_id: u8,
    /// Our component id.
    pub component_id: u8,
    /// Autopilot system id.
    pub autopilot_system_id: u8,
    /// Autopilot component id.
    pub autopilot_component_id: u8,
    /// Heartbeat rate, Hz.
    pub heartbeat_rate_hz: f64,
    /// Setpoint stream rate, Hz.
    pub setpoint_rate_hz: f64,
    /// Setpoint prestream before OFFBOARD, s.
    pub prestream_s: f64,
    /// Link-loss timeout, s.
    pub link_loss_timeout_s: f64,
    /// COMMAND_ACK timeout, s.
    pub command_ack_timeout_s: f64,
    /// Command retries.
    pub command_retries: u32,
    /// Signing key file.
    #[serde(default)]
    pub signing_key_file: Option<PathBuf>,
    /// Reject unsigned frames.
    #[serde(default)]
    pub require_signed: bool,
}

/// `[loop]`: the planner loop.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LoopSection {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Replan every k ticks.
    pub replan_every_ticks: u32,
    /// Replan budget, ms.
    pub replan_budget_ms: f64,
    /// SCHED_FIFO priority (0 = normal).
    pub realtime_priority: u8,
    /// Pinned core (-1 = none).
    pub cpu_core: i32,
    /// Sleep until this long before each tick's deadline, then busy-wait, us (absent: 0).
    #[serde(default)]
    pub spin_guard_us: Option<f64>,
}

/// `[planner]`: optimiser limits and weights.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlannerSection {
    /// Speed limit, m/s.
    pub v_max_mps: f64,
    /// Climb speed limit (ENU +z), m/s (absent: [`DEFAULT_V_MAX_UP_MPS`]).
    #[serde(default = "default_v_max_up_mps")]
    pub v_max_up_mps: f64,
    /// Descent speed limit (ENU -z), m/s (absent: [`DEFAULT_V_MAX_DOWN_MPS`]).
    #[serde(default = "default_v_max_down_mps")]
    pub v_max_down_mps: f64,
    /// Acceleration limit, m/s^2.
    pub a_max_mps2: f64,
    /// Control-point spacing, m.
    pub control_point_spacing_m: f64,
    /// Horizon, m.
    pub horizon_m: f64,
    /// Clearance, m.
    pub d_min_m: f64,
    /// L-BFGS iteration cap.
    pub max_iterations: u32,
    /// L-BFGS memory.
    pub lbfgs_memory: u32,
    /// Smoothness weight.
    pub w_smooth: f64,
    /// Obstacle weight.
    pub w_obstacle: f64,
    /// Feasibility weight.
    pub w_feasibility: f64,
    /// Reference weight.
    pub w_reference: f64,
}

/// `planner.v_max_up_mps` when absent: PX4's default `MPC_Z_VEL_MAX_UP`, m/s.
pub const DEFAULT_V_MAX_UP_MPS: f64 = 3.0;
/// `planner.v_max_down_mps` when absent: PX4's default `MPC_Z_VEL_MAX_DN`, m/s.
pub const DEFAULT_V_MAX_DOWN_MPS: f64 = 1.5;

fn default_v_max_up_mps() -> f64 {
    DEFAULT_V_MAX_UP_MPS
}

fn default_v_max_down_mps() -> f64 {
    DEFAULT_V_MAX_DOWN_MPS
}

/// `[map]`: the rolling local map.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MapSection {
    /// Size (x, y, z), m.
    pub size_m: [f64; 3],
    /// Voxel size, m.
    pub resolution_m: f64,
    /// Inflation, m.
    pub inflation_m: f64,
}

/// `[inference]`: the imagination pipeline.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct InferenceSection {
    /// Run the pipeline.
    pub enabled: bool,
    /// Model folder.
    #[serde(default)]
    pub model_dir: Option<PathBuf>,
    /// libonnxruntime path.
    #[serde(default)]
    pub ort_dylib_path: Option<PathBuf>,
    /// Execution providers in order.
    pub providers: Vec<String>,
    /// Fail when a provider is unavailable.
    pub strict_providers: bool,
    /// Intra-op threads.
    pub intra_threads: u32,
    /// Denoising steps.
    pub denoise_steps: u32,
    /// Stall timeout, s.
    pub stall_timeout_s: f64,
    /// TensorRT engine cache.
    #[serde(default)]
    pub trt_cache_dir: Option<PathBuf>,
    /// Allow fp16.
    #[serde(default)]
    pub fp16: bool,
    /// Sizes the models are checked against: `imagineuav` (default), `bench`, `test_small`.
    #[serde(default)]
    pub contract: Option<String>,
    /// Camera frames o_t as binary PPM/PGM files, in name order (until a camera driver lands).
    #[serde(default)]
    pub frame_dir: Option<PathBuf>,
    /// While an instruction is in force, a new imagination from the newest frame this often, s.
    #[serde(default)]
    pub reimagine_period_s: Option<f64>,
}

/// `[failsafe]`: staleness limits.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FailsafeSection {
    /// Odometry stale after, s.
    pub odometry_stale_s: f64,
    /// Reference stale after, s.
    pub reference_stale_s: f64,
    /// Inference dead after, s.
    pub inference_dead_s: f64,
    /// Geofence for references: highest point above the start position, m (absent: none).
    #[serde(default)]
    pub fence_max_altitude_m: Option<f64>,
    /// Geofence for references: lowest point above the start position, m (absent: 0.5 m,
    /// [`crate::mission::DEFAULT_FENCE_MIN_ALTITUDE_M`]).
    #[serde(default)]
    pub fence_min_altitude_m: Option<f64>,
    /// Geofence for references: horizontal radius around the start position, m (absent: none).
    #[serde(default)]
    pub fence_radius_m: Option<f64>,
    /// What the first SIGINT/SIGTERM in the air commands (absent: land).
    #[serde(default)]
    pub on_signal: Option<OnSignal>,
}

/// `failsafe.on_signal`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum OnSignal {
    /// Land where the vehicle is, then wait for PX4 to disarm.
    Land,
    /// Hold where the vehicle is until told to land or PX4 takes over.
    Hold,
}

/// `[log]`: the flight log.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LogSection {
    /// Log folder.
    pub dir: PathBuf,
    /// Flush interval, ms.
    pub flush_interval_ms: f64,
}

/// `[control]`: the local control interface.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControlSection {
    /// Unix socket path; its folder must be ours with mode 0700 (`fly` creates it). Default:
    /// [`crate::control::default_socket_path`] (`$XDG_RUNTIME_DIR/imagineuav/control.sock`, else
    /// `/run/imagineuav/control.sock` for root, else `/tmp/imagineuav-<uid>/control.sock`).
    #[serde(default = "crate::control::default_socket_path")]
    pub socket_path: PathBuf,
}

impl Default for ControlSection {
    fn default() -> Self {
        ControlSection {
            socket_path: crate::control::default_socket_path(),
        }
    }
}

/// Why a deployment file was refused. `Display` is one line naming the file and the key.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// The file (or `<string>`).
    pub source_name: String,
    /// The dotted key at fault ("" for a syntax error).
    pub key: String,
    /// What is wrong, including the allowed range and unit where they apply.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.source_name, self.message)
        } else {
            write!(f, "{}: {}: {}", self.source_name, self.key, self.message)
        }
    }
}

impl std::error::Error for ConfigError {}

/// Where `span` starts in `text`, for a TOML error: ` at line L, column C` (1-based) followed by
/// the line itself and its `[section]` where there is one, e.g.
/// `` at line 7, column 17 (`takeoff_alt_m = "high"` in [start]) ``; "" without a span.
pub fn line_col(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    let Some(span) = span else {
        return String::new();
    };
    let at = span.start.min(text.len());
    let before = text.get(..at).unwrap_or("");
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    let here = text.lines().nth(line - 1).unwrap_or("").trim();
    let section = text
        .lines()
        .take(line)
        .map(str::trim)
        .filter(|l| l.starts_with('['))
        .last()
        .filter(|s| *s != here);
    let mut out = format!(" at line {line}, column {col}");
    if !here.is_empty() {
        let shown: String = here.chars().take(80).collect();
        out.push_str(&format!(" (`{shown}`"));
        if let Some(sec) = section {
            out.push_str(&format!(" in {sec}"));
        }
        out.push(')');
    }
    out
}

/// The allowed range of a parameter as error text ("allowed range 1 ..= 10 m").
pub fn range_text(p: &Param) -> String {
    let unit = if p.unit.is_empty() {
        String::new()
    } else {
        format!(" {}", p.unit)
    };
    if p.max.is_infinite() {
        format!("allowed range >= {}{}", p.min, unit)
    } else {
        format!("allowed range {} ..= {}{}", p.min, p.max, unit)
    }
}

fn describe(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("\"{s}\""),
        other => other.to_string(),
    }
}

impl Config {
    /// Loads and validates a deployment file.
    ///
    /// # Errors
    /// A [`ConfigError`] naming the file, the key, the value, the unit and the allowed range.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            source_name: name.clone(),
            key: String::new(),
            message: format!("cannot read the deployment file: {e}"),
        })?;
        Self::from_toml_str(&text, &name)
    }

    /// Parses and validates deployment TOML text; `source_name` names it in errors.
    ///
    /// # Errors
    /// See [`Config::load`].
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Config, ConfigError> {
        let err = |key: &str, message: String| ConfigError {
            source_name: source_name.to_string(),
            key: key.to_string(),
            message,
        };
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            err(
                "",
                format!(
                    "not valid TOML{}: {}",
                    line_col(text, e.span()),
                    e.message().replace('\n', " ")
                ),
            )
        })?;
        validate_table(&table, source_name)?;
        let cfg: Config = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| err("", e.message().replace('\n', " ")))?;
        cfg.cross_check(source_name)?;
        Ok(cfg)
    }

    fn cross_check(&self, source_name: &str) -> Result<(), ConfigError> {
        let err = |key: &str, message: String| ConfigError {
            source_name: source_name.to_string(),
            key: key.to_string(),
            message,
        };
        let period_ms = 1000.0 / self.loop_.rate_hz;
        if self.loop_.replan_budget_ms > period_ms * f64::from(self.loop_.replan_every_ticks) {
            return Err(err(
                "loop.replan_budget_ms",
                format!(
                    "= {} ms exceeds the replan period ({:.3} ms = replan_every_ticks / rate_hz); allowed range 0.05 ..= {:.3} ms",
                    self.loop_.replan_budget_ms,
                    period_ms * f64::from(self.loop_.replan_every_ticks),
                    period_ms * f64::from(self.loop_.replan_every_ticks)
                ),
            ));
        }
        if self.link.require_signed && self.link.signing_key_file.is_none() {
            return Err(err(
                "link.require_signed",
                "= true needs link.signing_key_file".to_string(),
            ));
        }
        let fs = &self.failsafe;
        let floor_m = fs
            .fence_min_altitude_m
            .unwrap_or(crate::mission::DEFAULT_FENCE_MIN_ALTITUDE_M);
        if fs.fence_max_altitude_m.is_some_and(|top| floor_m >= top) {
            return Err(err(
                "failsafe.fence_min_altitude_m",
                format!(
                    "= {floor_m} m is not below failsafe.fence_max_altitude_m = {} m; the floor must be lower than the ceiling",
                    fs.fence_max_altitude_m.unwrap_or(f64::INFINITY)
                ),
            ));
        }
        for prov in &self.inference.providers {
            if !matches!(prov.as_str(), "tensorrt" | "cuda" | "cpu") {
                return Err(err(
                    "inference.providers",
                    format!("unknown provider \"{prov}\"; allowed values: tensorrt, cuda, cpu"),
                ));
            }
        }
        if self.inference.providers.is_empty() {
            return Err(err(
                "inference.providers",
                "is empty; allowed values: tensorrt, cuda, cpu (at least one)".to_string(),
            ));
        }
        Ok(())
    }
}

fn validate_table(table: &toml::Table, source_name: &str) -> Result<(), ConfigError> {
    let err = |key: &str, message: String| ConfigError {
        source_name: source_name.to_string(),
        key: key.to_string(),
        message,
    };
    // unknown sections and keys
    for (section, value) in table {
        let Some(inner) = value.as_table() else {
            return Err(err(
                section,
                "is not a [section]; the file holds sections [deployment] [link] [loop] [planner] [map] [inference] [failsafe] [log] [control]".to_string(),
            ));
        };
        for key in inner.keys() {
            let full = format!("{section}.{key}");
            if !SCHEMA.iter().any(|p| p.key == full) {
                let known: Vec<&str> = SCHEMA
                    .iter()
                    .filter(|p| p.key.starts_with(&format!("{section}.")))
                    .map(|p| p.key)
                    .collect();
                return Err(err(
                    &full,
                    if known.is_empty() {
                        format!("unknown section [{section}]")
                    } else {
                        format!("unknown key; allowed keys here: {}", known.join(", "))
                    },
                ));
            }
        }
    }
    for param in SCHEMA {
        let (section, name) = param.key.split_once('.').unwrap_or(("", param.key));
        let value = table
            .get(section)
            .and_then(|s| s.as_table())
            .and_then(|s| s.get(name));
        let Some(value) = value else {
            if param.required {
                let unit = if param.unit.is_empty() {
                    String::new()
                } else {
                    format!(", {}", range_text(param))
                };
                return Err(err(
                    param.key,
                    format!(
                        "missing: expected {} ({}{unit})",
                        param.kind.name(),
                        param.doc
                    ),
                ));
            }
            continue;
        };
        check_value(param, value).map_err(|m| err(param.key, m))?;
    }
    Ok(())
}

fn check_value(param: &Param, value: &toml::Value) -> Result<(), String> {
    let wrong_type = || {
        let range = if param.unit.is_empty() && param.max == 0.0 && param.min == 0.0 {
            String::new()
        } else {
            format!(", {}", range_text(param))
        };
        format!(
            "= {} has the wrong type: expected {}{range}",
            describe(value),
            param.kind.name()
        )
    };
    let in_range = |x: f64| -> Result<(), String> {
        if !x.is_finite() || x < param.min || x > param.max {
            Err(format!(
                "= {} is out of range: {}",
                describe(value),
                range_text(param)
            ))
        } else {
            Ok(())
        }
    };
    match param.kind {
        Kind::Float => match value {
            toml::Value::Float(x) => in_range(*x),
            toml::Value::Integer(i) => in_range(*i as f64),
            _ => Err(wrong_type()),
        },
        Kind::Int => match value {
            toml::Value::Integer(i) => in_range(*i as f64),
            _ => Err(wrong_type()),
        },
        Kind::Bool => match value {
            toml::Value::Boolean(_) => Ok(()),
            _ => Err(wrong_type()),
        },
        Kind::Str => match value {
            toml::Value::String(_) => Ok(()),
            _ => Err(wrong_type()),
        },
        Kind::StrList => match value {
            toml::Value::Array(a) if a.iter().all(|v| v.is_str()) => Ok(()),
            _ => Err(wrong_type()),
        },
        Kind::Vec3 => match value {
            toml::Value::Array(a) if a.len() == 3 => {
                for v in a {
                    match v {
                        toml::Value::Float(x) => in_range(*x)?,
                        toml::Value::Integer(i) => in_range(*i as f64)?,
                        _ => return Err(wrong_type()),
                    }
                }
                Ok(())
            }
            _ => Err(wrong_type()),
        },
    }
}

/// The `configs/` folder of the home, resolved at run time ([`crate::paths`]: `IMAGINEUAV_HOME`,
/// a checkout above the current folder or the executable, an install's `share/imagineuav`).
///
/// When no home is found this warns with every place tried and returns the relative `configs`,
/// so that the load that follows names the file it could not read; [`crate::paths::home_dir`]
/// gives the error itself.
pub fn configs_dir() -> PathBuf {
    crate::paths::home_dir_or_relative("configs")
}

#[cfg(test)]
mod tests;
