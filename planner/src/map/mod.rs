//! Local occupancy grid (rolling window), Euclidean signed distance field, OctoMap loader and
//! obstacle primitives.
//!
//! ## Overview
//! * [`LocalMap`] — a fixed-size occupancy grid that follows the vehicle, with an exact
//!   Euclidean signed distance field (ESDF) and trilinear distance + gradient queries
//!   ([`DistanceField`](crate::DistanceField)). Everything is allocated in [`LocalMap::new`].
//! * [`octomap`] — a reader for OctoMap binary `.bt` files, and a way to load their occupied
//!   voxels into a [`LocalMap`].
//! * [`shapes`] — an obstacle world of primitives (boxes, vertical cylinders, spheres) with
//!   exact distances, ray casts and sweep checks through parry3d, and rasterisation into a
//!   [`LocalMap`]; with the feature `bench`, the standard forest problem read from its JSON
//!   file (`ForestProblem`, `ShapeWorld::from_forest_json`).
//!
//! ## The distance field: definition
//! With `d_occ(c)` the distance between the centre of cell `c` and the nearest occupied cell
//! centre, and `d_free(c)` the same to the nearest free cell centre (both exact: integer
//! transforms, see below), the stored field at the centre of `c` is
//!
//! * free cell: `(d_occ(c) - res / 2)`, occupied cell: `-(d_free(c) - res / 2)`,
//!
//! so the zero level lies on the faces between free and occupied cells (a free cell next to an
//! obstacle reads `+res/2`, an occupied cell next to free space `-res/2`). A window without any
//! occupied cell reads `+cap` everywhere and one without free cells `-cap` (cap = the window's
//! diagonal, m).
//!
//! ## Edge policy
//! Queries are trilinear between cell centres. A point outside the window (or in the outer half
//! cell) is clamped per axis onto the plane of the outermost cell centres: it reads the field at
//! the nearest boundary cell centre plane, and the gradient component along each clamped axis is
//! zero. The field therefore neither attracts nor repels along the outward direction beyond the
//! window; obstacles outside the window are unknown to it. A non-finite query point reads
//! `-cap` with a zero gradient (treated as deep inside an obstacle, so validation rejects it).
//!
//! ## The ground
//! [`LocalMap::set_ground_z_m`] adds a ground plane: the half-space `z <= ground_z_m` is
//! occupied everywhere (inside the window and beyond it). It is a term of the query, not cells
//! of the grid: the field reads `min(esdf(p), p.z - ground_z_m)` (the distance to the union of
//! the grid's obstacles and the ground, exact above both), with the gradient `+z` where the
//! ground is the nearer. One subtraction and one compare per query, nothing to rebuild when the
//! window moves; the grid, the ESDF transform and its cost are unchanged. A map has no ground
//! until one is set.
//!
//! [`LocalMap::set_ground_credit_m`] adds a credit `c` to the ground term only:
//! `min(esdf(p), p.z - ground_z_m + c)`. The planner keeps `d_min` from whatever the field
//! reads, so it keeps `d_min - c` from the ground: the ground is flat, known exactly and PX4
//! holds height to ~0.1 m, while `d_min` is sized for obstacles seen by the LiDAR and passed at
//! speed with PX4's lag. The stack's maps (`realtime::mapping`) set the ground at z = 0 of the
//! take-off frame with a credit of 0.4 m (0.3 m of clearance with the shipped `d_min` of
//! 0.7 m), so validation rejects every trajectory that comes within 0.3 m of the ground (minus
//! the validation tolerance), let alone through it.
//!
//! ## The transform
//! Exact squared Euclidean distances by separable passes: a binary pass along x, then a
//! lower-envelope pass (Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled
//! Functions", Theory of Computing 2012) along y and along z, for the outside and the inside
//! distance. All arithmetic is integer (squared distances in cells^2, parabola intersections
//! compared by cross-multiplication), so the result equals the brute-force minimum exactly.
//! Lines without an occupied cell skip the inside transform, the inside transform of a line
//! only runs over its occupied span, and a line of equal values (vertical structure seen by
//! the z pass) is copied. Cost is linear in the number of cells; no allocation.
//!
//! ## Why
//! The optimiser needs a distance and its gradient anywhere near the trajectory, at a cost
//! independent of the number of obstacles: a grid ESDF gives that in eight memory reads. The
//! analytic worlds give the ground truth the grid is tested against and the exact validation
//! of a final trajectory.

mod bvh;
mod edt;
mod esdf;
#[cfg(feature = "bench")]
mod forest;
mod grid;
pub mod octomap;
mod primitive;
pub mod shapes;

#[cfg(feature = "bench")]
pub use forest::ForestProblem;

pub use grid::{
    LocalMap, MapConfig, MapError, MapFootprint, MAX_CELLS, MAX_CELLS_PER_AXIS, MAX_INFLATION_CELLS,
};
