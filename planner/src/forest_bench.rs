//! The standard forest problem (`data/bench/forest.json`, copied as `fixtures/forest.json`) set
//! up for timing replans: the callers (divan bench `benches/replan.rs`, the example
//! `examples/replan_percentiles.rs`, `imagineuav bench replan`) time [`ForestBench::replan`] with
//! their own clock; this module reads none.
//!
//! The world is rasterised into a [`LocalMap`] covering the whole 20 x 20 x 5 m box at 0.1 m and
//! its ESDF computed once in [`ForestBench::new`]; a replan then queries the ESDF only
//! (trilinear, eight reads), as it would on the vehicle.

use crate::map::shapes::ShapeWorld;
use crate::map::LocalMap;
use crate::{PlanOutcome, Planner, PlannerParams, StartState, Vec3};
use thiserror::Error;

/// Why the forest bench could not be built.
#[derive(Debug, Error)]
pub enum ForestBenchError {
    /// The problem file is invalid.
    #[error("forest problem: {0}")]
    Problem(#[from] crate::map::shapes::ShapeError),
    /// The map could not be built.
    #[error("forest map: {0}")]
    Map(#[from] crate::map::MapError),
    /// The planner parameters are invalid.
    #[error("forest planner: {0}")]
    Planner(#[from] crate::PlannerError),
}

/// Everything one forest replan needs, built once.
#[derive(Debug)]
pub struct ForestBench {
    /// The planner (default parameters with the problem's limits, horizon, spacing, d_min).
    pub planner: Planner,
    /// The ESDF of the forest.
    pub map: LocalMap,
    /// The exact world (for validation against primitives).
    pub world: ShapeWorld,
    /// The problem's start state.
    pub start: StartState,
    /// The problem's reference polyline.
    pub reference: Vec<Vec3>,
}

impl ForestBench {
    /// Parses `forest_json` and builds map, ESDF and planner. `params` gives everything the
    /// problem file does not (its limits, horizon, spacing and d_min override `params`).
    ///
    /// # Errors
    /// A bad problem file, map or parameter set.
    pub fn new(forest_json: &str, params: PlannerParams) -> Result<Self, ForestBenchError> {
        let (world, problem) = ShapeWorld::from_forest_json(forest_json)?;
        let mut map = LocalMap::new(problem.map_config(0.0))?;
        map.recenter(&problem.map_center_enu_m());
        world.rasterize_into(&mut map);
        map.update_esdf();
        let params = PlannerParams {
            v_max_mps: problem.v_max_mps,
            a_max_mps2: problem.a_max_mps2,
            horizon_m: problem.horizon_m,
            control_point_spacing_m: problem.control_point_spacing_m,
            d_min_m: problem.d_min_m,
            ..params
        };
        Ok(Self {
            planner: Planner::new(params)?,
            map,
            world,
            start: StartState {
                p_enu_m: problem.start_p_enu_m,
                v_enu_mps: problem.start_v_enu_mps,
                a_enu_mps2: problem.start_a_enu_mps2,
            },
            reference: problem.reference_enu_m,
        })
    }

    /// The start state of run `k`: the problem's start moved by up to 2 cm and given up to
    /// 0.05 m/s, deterministically in `k`, so consecutive runs are not bit-identical.
    pub fn start_for(&self, k: u32) -> StartState {
        let t = f64::from(k);
        StartState {
            p_enu_m: self.start.p_enu_m
                + Vec3::new(
                    0.02 * (0.7 * t).sin(),
                    0.02 * (1.3 * t).cos(),
                    0.01 * (0.3 * t).sin(),
                ),
            v_enu_mps: self.start.v_enu_mps + Vec3::new(0.05 * (0.9 * t).sin().abs(), 0.0, 0.0),
            a_enu_mps2: self.start.a_enu_mps2,
        }
    }

    /// One replan from [`ForestBench::start_for`]`(k)` against the ESDF, without a deadline.
    pub fn replan(&mut self, k: u32) -> PlanOutcome {
        let start = self.start_for(k);
        self.planner
            .replan(&start, &self.reference, &self.map, &mut crate::NoDeadline)
    }

    /// The same replan against the exact primitives instead of the ESDF.
    pub fn replan_exact(&mut self, k: u32) -> PlanOutcome {
        let start = self.start_for(k);
        self.planner
            .replan(&start, &self.reference, &self.world, &mut crate::NoDeadline)
    }
}
