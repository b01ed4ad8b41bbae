//! The PX4 SITL response data set in memory: setpoints, commands and the real telemetry.
//!
//! ## Overview
//! Reads `setpoints.csv`, `events.csv`, `local_position.csv` and `attitude.csv` of
//! `../shared/data/px4_response` (see its README) into plain structs; bad fields give an error
//! naming the file, line and column.

use std::path::{Path, PathBuf};

/// Errors reading the data set.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ResponseError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A CSV field is missing or not a number.
    #[error("{path}: line {line}: column `{column}`: {what}")]
    Field {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Column name.
        column: String,
        /// What is wrong.
        what: String,
    },
    /// A phase the figures need is absent from setpoints.csv.
    #[error("setpoints.csv has no phase `{0}`")]
    MissingPhase(String),
}

/// One SET_POSITION_TARGET_LOCAL_NED as sent on the real flight (NED, PX4 conventions).
#[derive(Debug, Clone, PartialEq)]
pub struct SetpointRow {
    /// Seconds since ARM on PX4's clock.
    pub t_s: f64,
    /// PX4 boot time at sending [s].
    pub t_px4_s: f64,
    /// Schedule phase name.
    pub phase: String,
    /// MAVLink type_mask.
    pub type_mask: u16,
    /// x, y, z [m], vx, vy, vz [m/s], afx, afy, afz [m/s²], yaw [rad], yaw_rate [rad/s].
    pub values: [f64; 11],
}

/// A COMMAND_LONG sent on the real flight.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandRow {
    /// Seconds since ARM.
    pub t_s: f64,
    /// MAV_CMD number.
    pub command: u16,
    /// param1..param7.
    pub params: [f32; 7],
}

/// Position and yaw over time (t = seconds since ARM).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    /// (t, [x, y, z] NED m).
    pub pos: Vec<(f64, [f64; 3])>,
    /// (t, yaw deg, 0 north, clockwise positive).
    pub yaw_deg: Vec<(f64, f64)>,
}

/// The data set in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct ResponseData {
    /// Every setpoint sent.
    pub setpoints: Vec<SetpointRow>,
    /// Every command sent.
    pub commands: Vec<CommandRow>,
    /// What the real PX4 reported.
    pub real: Trace,
    /// PX4 boot time at ARM [s].
    pub t0_boot_s: f64,
}

struct Csv {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<(usize, Vec<String>)>,
}

impl Csv {
    fn read(path: PathBuf) -> Result<Self, ResponseError> {
        let text = std::fs::read_to_string(&path).map_err(|source| ResponseError::Io {
            path: path.clone(),
            source,
        })?;
        let mut lines = text.lines();
        let header = lines
            .next()
            .unwrap_or("")
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| (i + 2, l.split(',').map(str::to_string).collect()))
            .collect();
        Ok(Self { path, header, rows })
    }
    fn col(&self, name: &str) -> Result<usize, ResponseError> {
        self.header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| ResponseError::Field {
                path: self.path.clone(),
                line: 1,
                column: name.into(),
                what: "no such column".into(),
            })
    }
    fn num(&self, line: usize, row: &[String], col: usize) -> Result<f64, ResponseError> {
        let raw = row.get(col).map(String::as_str).unwrap_or("");
        raw.trim().parse::<f64>().map_err(|_| ResponseError::Field {
            path: self.path.clone(),
            line,
            column: self.header.get(col).cloned().unwrap_or_default(),
            what: format!("not a number: {raw:?}"),
        })
    }
}

/// Reads setpoints.csv, events.csv, local_position.csv and attitude.csv from `dir`.
///
/// # Errors
/// [`ResponseError`] naming the file, line and column of the first bad field.
pub fn load_px4_response(dir: &Path) -> Result<ResponseData, ResponseError> {
    let sp = Csv::read(dir.join("setpoints.csv"))?;
    let names = [
        "x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate",
    ];
    let cols: Vec<usize> = names.iter().map(|n| sp.col(n)).collect::<Result<_, _>>()?;
    let (ct, ctp, cph, cm) = (
        sp.col("t")?,
        sp.col("t_px4_est")?,
        sp.col("phase")?,
        sp.col("type_mask")?,
    );
    let mut setpoints = Vec::with_capacity(sp.rows.len());
    for (line, row) in &sp.rows {
        let mut values = [0.0; 11];
        for (k, c) in cols.iter().enumerate() {
            values[k] = sp.num(*line, row, *c)?;
        }
        setpoints.push(SetpointRow {
            t_s: sp.num(*line, row, ct)?,
            t_px4_s: sp.num(*line, row, ctp)?,
            phase: row.get(cph).cloned().unwrap_or_default(),
            type_mask: sp.num(*line, row, cm)? as u16,
            values,
        });
    }
    let t0_boot_s = setpoints.first().map(|r| r.t_px4_s - r.t_s).unwrap_or(0.0);

    // events.csv: only `cmd_sent` rows, "command=N params=[...]" (the detail holds commas).
    let path = dir.join("events.csv");
    let text = std::fs::read_to_string(&path).map_err(|source| ResponseError::Io {
        path: path.clone(),
        source,
    })?;
    let mut commands = Vec::new();
    for (i, l) in text.lines().enumerate().skip(1) {
        let mut parts = l.splitn(4, ',');
        let t = parts.next().unwrap_or("");
        let _unix = parts.next();
        if parts.next() != Some("cmd_sent") {
            continue;
        }
        let detail = parts.next().unwrap_or("").trim_matches('"');
        let bad = |what: &str| ResponseError::Field {
            path: path.clone(),
            line: i + 1,
            column: "detail".into(),
            what: what.into(),
        };
        let t_s: f64 = t.parse().map_err(|_| bad("bad t"))?;
        let cmd = detail
            .strip_prefix("command=")
            .and_then(|s| s.split_whitespace().next())
            .and_then(|s| s.parse::<u16>().ok())
            .ok_or_else(|| bad("no command=N"))?;
        let mut params = [0.0f32; 7];
        if let Some(list) = detail.split('[').nth(1).and_then(|s| s.split(']').next()) {
            for (k, v) in list.split(',').take(7).enumerate() {
                params[k] = v.trim().parse().map_err(|_| bad("bad param"))?;
            }
        }
        commands.push(CommandRow {
            t_s,
            command: cmd,
            params,
        });
    }

    let lp = Csv::read(dir.join("local_position.csv"))?;
    let (lt, lx, ly, lz) = (lp.col("t")?, lp.col("x")?, lp.col("y")?, lp.col("z")?);
    let mut pos = Vec::with_capacity(lp.rows.len());
    for (line, row) in &lp.rows {
        pos.push((
            lp.num(*line, row, lt)?,
            [
                lp.num(*line, row, lx)?,
                lp.num(*line, row, ly)?,
                lp.num(*line, row, lz)?,
            ],
        ));
    }
    let at = Csv::read(dir.join("attitude.csv"))?;
    let (at_t, at_y) = (at.col("t")?, at.col("yaw_deg")?);
    let mut yaw_deg = Vec::with_capacity(at.rows.len());
    for (line, row) in &at.rows {
        yaw_deg.push((at.num(*line, row, at_t)?, at.num(*line, row, at_y)?));
    }
    Ok(ResponseData {
        setpoints,
        commands,
        real: Trace { pos, yaw_deg },
        t0_boot_s,
    })
}
