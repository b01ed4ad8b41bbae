//! Analytic distance fields and the forest problem, shared by the planner's integration tests.
#![allow(dead_code)]

use planner::{DistanceField, Vec3};
use std::path::{Path, PathBuf};

/// An infinite vertical cylinder.
#[derive(Debug, Clone, Copy)]
pub struct Cylinder {
    pub x: f64,
    pub y: f64,
    pub r: f64,
}

/// Exact signed distance to a set of vertical cylinders and (optionally) a ground plane.
#[derive(Debug, Clone, Default)]
pub struct AnalyticForest {
    pub cylinders: Vec<Cylinder>,
    pub ground_z: Option<f64>,
}

impl DistanceField for AnalyticForest {
    fn distance(&self, p: &Vec3) -> f64 {
        self.distance_and_gradient(p).0
    }
    fn distance_and_gradient(&self, p: &Vec3) -> (f64, Vec3) {
        let mut best = (f64::INFINITY, Vec3::z());
        if let Some(g) = self.ground_z {
            best = (p.z - g, Vec3::z());
        }
        for c in &self.cylinders {
            let d = Vec3::new(p.x - c.x, p.y - c.y, 0.0);
            let n = d.norm();
            let dist = n - c.r;
            if dist < best.0 {
                let g = if n > 1e-12 { d / n } else { Vec3::x() };
                best = (dist, g);
            }
        }
        best
    }
}

/// A wall: the slab |x - x0| <= half_thickness, over y in [y_min, y_max] (infinite in z).
#[derive(Debug, Clone, Copy)]
pub struct Wall {
    pub x0: f64,
    pub half_thickness: f64,
    pub y_min: f64,
    pub y_max: f64,
}

impl DistanceField for Wall {
    fn distance(&self, p: &Vec3) -> f64 {
        self.distance_and_gradient(p).0
    }
    fn distance_and_gradient(&self, p: &Vec3) -> (f64, Vec3) {
        // Box SDF in (x, y).
        let cx = self.x0;
        let cy = 0.5 * (self.y_min + self.y_max);
        let hx = self.half_thickness;
        let hy = 0.5 * (self.y_max - self.y_min);
        let qx = (p.x - cx).abs() - hx;
        let qy = (p.y - cy).abs() - hy;
        let sx = (p.x - cx).signum();
        let sy = (p.y - cy).signum();
        if qx > 0.0 || qy > 0.0 {
            let ox = qx.max(0.0);
            let oy = qy.max(0.0);
            let n = (ox * ox + oy * oy).sqrt();
            (n, Vec3::new(sx * ox / n, sy * oy / n, 0.0))
        } else if qx > qy {
            (qx, Vec3::new(sx, 0.0, 0.0))
        } else {
            (qy, Vec3::new(0.0, sy, 0.0))
        }
    }
}

/// The forest problem as plain data.
pub struct Forest {
    pub field: AnalyticForest,
    pub start: Vec3,
    pub reference: Vec<Vec3>,
}

pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `fixtures/forest.json` (a copy of `data/bench/forest.json`), parsed.
pub fn forest_text() -> String {
    std::fs::read_to_string(workspace_root().join("fixtures/forest.json")).unwrap()
}

/// The forest problem through the planner's own parser (feature `bench`).
#[cfg(feature = "bench")]
pub fn forest() -> Forest {
    use planner::map::shapes::{Primitive, ShapeWorld};
    let (world, problem) = ShapeWorld::from_forest_json(&forest_text()).unwrap();
    let cylinders = world
        .shapes()
        .iter()
        .filter_map(|s| match *s {
            Primitive::Cylinder {
                x_m, y_m, radius_m, ..
            } => Some(Cylinder {
                x: x_m,
                y: y_m,
                r: radius_m,
            }),
            _ => None,
        })
        .collect();
    Forest {
        field: AnalyticForest {
            cylinders,
            ground_z: world.ground_z_m(),
        },
        start: problem.start_p_enu_m,
        reference: problem.reference_enu_m,
    }
}
