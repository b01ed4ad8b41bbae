//! The standard forest problem (`fixtures/forest.json`): parsing into a [`ShapeWorld`] and a
//! [`ForestProblem`] (start state, reference polyline, limits, planner settings).

use serde_json::Value;

use super::grid::MapConfig;
use super::shapes::{Primitive, ShapeError, ShapeWorld};
use crate::Vec3;

impl ShapeWorld {
    /// Parses the standard forest problem (`fixtures/forest.json`): its cylinders and ground
    /// plane as a world, and the start state, reference, limits and planner settings.
    ///
    /// # Errors
    /// [`ShapeError`] naming the key that is missing or invalid.
    pub fn from_forest_json(text: &str) -> Result<(ShapeWorld, ForestProblem), ShapeError> {
        parse(text)
    }
}

/// The planning problem of `forest.json`, ENU metres.
#[derive(Debug, Clone, PartialEq)]
pub struct ForestProblem {
    /// Minimum corner of the map box (m).
    pub map_min_enu_m: Vec3,
    /// Maximum corner of the map box (m).
    pub map_max_enu_m: Vec3,
    /// Map resolution (m).
    pub resolution_m: f64,
    /// Ground plane height (m).
    pub ground_z_m: f64,
    /// Start position (m).
    pub start_p_enu_m: Vec3,
    /// Start velocity (m/s).
    pub start_v_enu_mps: Vec3,
    /// Start acceleration (m/s^2).
    pub start_a_enu_mps2: Vec3,
    /// Reference polyline (m).
    pub reference_enu_m: Vec<Vec3>,
    /// Speed limit (m/s).
    pub v_max_mps: f64,
    /// Acceleration limit (m/s^2).
    pub a_max_mps2: f64,
    /// Planning horizon along the reference (m).
    pub horizon_m: f64,
    /// Control-point spacing (m).
    pub control_point_spacing_m: f64,
    /// Required clearance (m).
    pub d_min_m: f64,
}

impl ForestProblem {
    /// A [`MapConfig`] covering the whole map box at the problem's resolution.
    pub fn map_config(&self, inflation_m: f64) -> MapConfig {
        MapConfig {
            size_m: self.map_max_enu_m - self.map_min_enu_m,
            resolution_m: self.resolution_m,
            inflation_m,
        }
    }

    /// The centre of the map box (m): recentre a [`LocalMap`](super::LocalMap) built from
    /// [`map_config`](Self::map_config) here to cover the box exactly.
    pub fn map_center_enu_m(&self) -> Vec3 {
        (self.map_min_enu_m + self.map_max_enu_m) * 0.5
    }
}

fn get<'a>(v: &'a Value, path: &str) -> Result<&'a Value, ShapeError> {
    let mut cur = v;
    for part in path.split('.') {
        cur = cur
            .get(part)
            .ok_or_else(|| ShapeError::Missing { key: path.into() })?;
    }
    Ok(cur)
}

fn finite(v: &Value, key: &str) -> Result<f64, ShapeError> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(ShapeError::BadValue {
            key: key.into(),
            why: "must be a finite number",
        }),
    }
}

fn num(v: &Value, path: &str) -> Result<f64, ShapeError> {
    finite(get(v, path)?, path)
}

fn positive(v: &Value, path: &str) -> Result<f64, ShapeError> {
    let x = num(v, path)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(ShapeError::BadValue {
            key: path.into(),
            why: "must be > 0",
        })
    }
}

fn vec3_of(v: &Value, key: &str) -> Result<Vec3, ShapeError> {
    let bad = || ShapeError::BadValue {
        key: key.into(),
        why: "must be an array of 3 finite numbers",
    };
    let a = v.as_array().ok_or_else(bad)?;
    if a.len() != 3 {
        return Err(bad());
    }
    let mut out = Vec3::zeros();
    for (i, x) in a.iter().enumerate() {
        out[i] = x.as_f64().filter(|x| x.is_finite()).ok_or_else(bad)?;
    }
    Ok(out)
}

fn vec3(v: &Value, path: &str) -> Result<Vec3, ShapeError> {
    vec3_of(get(v, path)?, path)
}

/// Parses `forest.json`; see [`ShapeWorld::from_forest_json`].
fn parse(text: &str) -> Result<(ShapeWorld, ForestProblem), ShapeError> {
    let root: Value = serde_json::from_str(text).map_err(|e| ShapeError::Json {
        line: e.line(),
        column: e.column(),
        msg: e.to_string(),
    })?;
    let map_min = vec3(&root, "map.min")?;
    let map_max = vec3(&root, "map.max")?;
    if !(0..3).all(|a| map_max[a] > map_min[a]) {
        return Err(ShapeError::BadValue {
            key: "map.max".into(),
            why: "must exceed map.min on every axis",
        });
    }
    let ground_z = num(&root, "map.ground_z")?;
    let cyl = get(&root, "cylinders")?
        .as_array()
        .ok_or_else(|| ShapeError::BadValue {
            key: "cylinders".into(),
            why: "must be an array",
        })?;
    let mut shapes = Vec::with_capacity(cyl.len());
    for (i, c) in cyl.iter().enumerate() {
        let field = |k: &str| -> Result<f64, ShapeError> {
            let key = format!("cylinders[{i}].{k}");
            let v = c
                .get(k)
                .ok_or_else(|| ShapeError::Missing { key: key.clone() })?;
            finite(v, &key)
        };
        shapes.push(Primitive::Cylinder {
            x_m: field("x")?,
            y_m: field("y")?,
            radius_m: field("r")?,
            z_min_m: field("z_min")?,
            z_max_m: field("z_max")?,
        });
    }
    let reference = get(&root, "reference_polyline")?
        .as_array()
        .ok_or_else(|| ShapeError::BadValue {
            key: "reference_polyline".into(),
            why: "must be an array",
        })?
        .iter()
        .enumerate()
        .map(|(i, p)| vec3_of(p, &format!("reference_polyline[{i}]")))
        .collect::<Result<Vec<_>, _>>()?;
    let problem = ForestProblem {
        map_min_enu_m: map_min,
        map_max_enu_m: map_max,
        resolution_m: positive(&root, "map.resolution")?,
        ground_z_m: ground_z,
        start_p_enu_m: vec3(&root, "start.p")?,
        start_v_enu_mps: vec3(&root, "start.v")?,
        start_a_enu_mps2: vec3(&root, "start.a")?,
        reference_enu_m: reference,
        v_max_mps: positive(&root, "limits.v_max")?,
        a_max_mps2: positive(&root, "limits.a_max")?,
        horizon_m: positive(&root, "planner.horizon_m")?,
        control_point_spacing_m: positive(&root, "planner.control_point_spacing_m")?,
        d_min_m: positive(&root, "planner.d_min_m")?,
    };
    let world = ShapeWorld::new(shapes, Some(ground_z))?;
    Ok((world, problem))
}
