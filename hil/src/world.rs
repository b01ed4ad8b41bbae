//! The scenario world: the scenario's obstacle primitives as a [`planner::map::shapes::ShapeWorld`]
//! (parry3d underneath) used for ground truth — collisions, clearance — and as what the simulated
//! sensors see.

use crate::scenario::{ObstacleSpec, Scenario};
use crate::sensors::RayCaster;
use nalgebra::Vector3;
use planner::map::shapes::{Primitive, ShapeWorld};

/// Ground-truth world of one scenario.
#[derive(Debug, Clone)]
pub struct World {
    /// Obstacles only (the ground is not an obstacle here; see [`crate::sensors`]).
    pub shapes: ShapeWorld,
}

/// Converts the scenario's obstacles to planner primitives.
pub fn primitives(s: &Scenario) -> Vec<Primitive> {
    s.obstacles
        .iter()
        .map(|o| match o {
            ObstacleSpec::Box {
                min_enu_m,
                max_enu_m,
            } => Primitive::Box {
                min_enu_m: Vector3::from(*min_enu_m),
                max_enu_m: Vector3::from(*max_enu_m),
            },
            ObstacleSpec::Cylinder {
                x_m,
                y_m,
                radius_m,
                z_min_m,
                z_max_m,
            } => Primitive::Cylinder {
                x_m: *x_m,
                y_m: *y_m,
                radius_m: *radius_m,
                z_min_m: *z_min_m,
                z_max_m: *z_max_m,
            },
        })
        .collect()
}

impl World {
    /// The world of a scenario.
    ///
    /// # Errors
    /// The message of the planner's shape check (names the obstacle index).
    pub fn of(s: &Scenario) -> Result<World, String> {
        ShapeWorld::new(primitives(s), None)
            .map(|shapes| World { shapes })
            .map_err(|e| format!("scenario {}: {e}", s.name))
    }

    /// Distance (m) from a point to the nearest obstacle (infinite in an empty world).
    pub fn clearance_m(&self, p_enu_m: &Vector3<f64>) -> f64 {
        self.shapes.signed_distance(p_enu_m).0
    }
}

impl RayCaster for World {
    fn cast(&self, origin_enu_m: &Vector3<f64>, dir_enu: &Vector3<f64>, max_m: f64) -> Option<f64> {
        self.shapes.ray_cast(origin_enu_m, dir_enu, max_m)
    }
}
