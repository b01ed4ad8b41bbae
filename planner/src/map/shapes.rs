//! An obstacle world of primitives with exact queries through parry3d.
//!
//! ## Overview
//! [`ShapeWorld`] holds axis-aligned boxes, vertical cylinders and spheres, plus an optional
//! ground plane. It answers exact signed distances ([`DistanceField`]), ray casts (the
//! simulated LiDAR of `hil`), segment clearances and sweep checks of a sampled trajectory, and
//! rasterises itself into a [`LocalMap`] (how the forest ESDF is built).
//!
//! ## Why
//! A grid ESDF is only as good as its resolution; the primitives are the ground truth it is
//! tested against, and the final trajectory is validated against them where the world is
//! known as shapes.
//!
//! ## Ground plane
//! When `ground_z_m` is `Some(g)`, the half-space `z < g` is an obstacle for every query:
//! distance (`p.z - g`, gradient +z), ray casts, clearances, sweeps and rasterisation (cells
//! whose centre lies below `g + inflation`). `ShapeWorld::from_forest_json` sets it from the
//! problem's `map.ground_z`. Note that a window whose lowest cell centre lies above the ground
//! (the forest map starts at z = 0) holds no ground cells: such an ESDF does not see the ground.
//!
//! ## Large worlds: a bounding-volume hierarchy
//! [`ShapeWorld::new`] also builds a BVH over the primitives' AABBs (padded by 1 mm; see
//! `bvh.rs`), once. Distances, ray casts and segment clearances walk it nearer-first and ask
//! parry3d only for the primitives whose box can still beat the answer so far: a query costs
//! O(log n) plus the few primitives near it, instead of n. The answers are bit-identical to the
//! linear scans kept as [`ShapeWorld::ray_cast_linear`], [`ShapeWorld::signed_distance_linear`]
//! and [`ShapeWorld::segment_clearance_linear`] (the oracles of the tests): each is a minimum,
//! and a tie in distance goes to the lowest primitive index (the ground before all). A query
//! allocates nothing.
//!
//! The primitives and their parry3d bodies are in `primitive.rs`; the forest problem's parser
//! (`ShapeWorld::from_forest_json`, feature `bench`) in `forest.rs`.

use parry3d::math::{Isometry, Point};
use parry3d::query::Ray;
use parry3d::shape::Segment;

use super::bvh::{box_box_distance, point_box_signed, ray_box_entry, Bvh};
use super::grid::{LocalMap, OCCUPIED};
use super::primitive::Body;
use crate::{DistanceField, Vec3};

pub use super::primitive::Primitive;

/// Why a shape world or problem could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ShapeError {
    /// The text is not JSON.
    #[error("forest problem is not valid JSON (line {line}, column {column}): {msg}")]
    Json {
        /// 1-based line of the syntax error.
        line: usize,
        /// 1-based column of the syntax error.
        column: usize,
        /// The parser's message.
        msg: String,
    },
    /// A required key is absent.
    #[error("forest problem: key `{key}` is missing")]
    Missing {
        /// Dotted path of the key.
        key: String,
    },
    /// A key has the wrong type or an out-of-range value.
    #[error("forest problem: key `{key}` {why}")]
    BadValue {
        /// Dotted path of the key.
        key: String,
        /// What is wrong.
        why: &'static str,
    },
    /// A primitive is degenerate.
    #[error("shape {index}: {why}")]
    BadShape {
        /// Index of the primitive.
        index: usize,
        /// What is wrong.
        why: &'static str,
    },
}

/// An obstacle world of primitives and an optional ground plane.
#[derive(Debug, Clone)]
pub struct ShapeWorld {
    shapes: Vec<Primitive>,
    bodies: Vec<Body>,
    ground_z_m: Option<f64>,
    bvh: Bvh,
}

impl ShapeWorld {
    /// Builds a world from primitives and an optional ground plane height (m).
    ///
    /// # Errors
    /// [`ShapeError::BadShape`] naming the index of a primitive with a non-finite coordinate
    /// or an empty extent; [`ShapeError::BadValue`] for a non-finite ground height.
    pub fn new(shapes: Vec<Primitive>, ground_z_m: Option<f64>) -> Result<ShapeWorld, ShapeError> {
        for (index, s) in shapes.iter().enumerate() {
            s.validate()
                .map_err(|why| ShapeError::BadShape { index, why })?;
        }
        if let Some(g) = ground_z_m {
            if !g.is_finite() {
                return Err(ShapeError::BadValue {
                    key: "ground_z".into(),
                    why: "must be finite",
                });
            }
        }
        let bodies: Vec<Body> = shapes.iter().map(Body::new).collect();
        let boxes: Vec<(Vec3, Vec3)> = bodies.iter().map(|b| (b.lo, b.hi)).collect();
        let bvh = Bvh::build(&boxes);
        Ok(ShapeWorld {
            shapes,
            bodies,
            ground_z_m,
            bvh,
        })
    }

    /// The primitives.
    pub fn shapes(&self) -> &[Primitive] {
        &self.shapes
    }

    /// The ground plane height (m), if the ground counts as an obstacle.
    pub fn ground_z_m(&self) -> Option<f64> {
        self.ground_z_m
    }

    /// Exact signed distance (m) to the nearest obstacle (negative inside one) and its
    /// gradient (the unit direction away from the closest surface point; zero on a surface).
    /// `f64::INFINITY` with a zero gradient in an empty world; `-inf` for a non-finite point.
    /// Inside overlapping obstacles it reads the deepest penetration. A tie in distance goes to
    /// the ground, then to the lowest primitive index. Through the BVH; bit-identical to
    /// [`ShapeWorld::signed_distance_linear`].
    pub fn signed_distance(&self, p_enu_m: &Vec3) -> (f64, Vec3) {
        if !p_enu_m.iter().all(|v| v.is_finite()) {
            return (f64::NEG_INFINITY, Vec3::zeros());
        }
        let (mut best, mut best_rank) = self.ground_distance(p_enu_m);
        self.bvh.traverse(
            best.0,
            |lo, hi| point_box_signed(p_enu_m, lo, hi),
            |i| {
                let s = self.bodies[i].signed(p_enu_m);
                if s.0 < best.0 || (s.0 == best.0 && i + 1 < best_rank) {
                    best = s;
                    best_rank = i + 1;
                }
                best.0
            },
        );
        best
    }

    /// [`ShapeWorld::signed_distance`] by a linear scan over every primitive: the oracle of the
    /// BVH tests and the baseline of the benches.
    pub fn signed_distance_linear(&self, p_enu_m: &Vec3) -> (f64, Vec3) {
        if !p_enu_m.iter().all(|v| v.is_finite()) {
            return (f64::NEG_INFINITY, Vec3::zeros());
        }
        let (mut best, _) = self.ground_distance(p_enu_m);
        for b in &self.bodies {
            let s = b.signed(p_enu_m);
            if s.0 < best.0 {
                best = s;
            }
        }
        best
    }

    /// The ground's signed distance and gradient (infinite without a ground) and its rank in
    /// ties: 0, before primitive `i` (rank `i + 1`); `usize::MAX` when there is no ground.
    fn ground_distance(&self, p_enu_m: &Vec3) -> ((f64, Vec3), usize) {
        match self.ground_z_m {
            Some(g) => ((p_enu_m.z - g, Vec3::z()), 0),
            None => ((f64::INFINITY, Vec3::zeros()), usize::MAX),
        }
    }

    /// Distance (m) along the ray from `origin_enu_m` in direction `dir_enu` (normalised here)
    /// to the first obstacle surface, within `max_range_m`; `None` when nothing is hit, for a
    /// zero or non-finite direction, or a non-finite origin. An origin inside an obstacle hits
    /// at 0. Through the BVH; bit-identical to [`ShapeWorld::ray_cast_linear`].
    pub fn ray_cast(&self, origin_enu_m: &Vec3, dir_enu: &Vec3, max_range_m: f64) -> Option<f64> {
        let (dir, mut best) = self.ray_start(origin_enu_m, dir_enu, max_range_m)?;
        let ray = Ray::new(Point::from(*origin_enu_m), dir);
        let inv = Vec3::new(1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z);
        self.bvh.traverse(
            best.min(max_range_m),
            |lo, hi| ray_box_entry(origin_enu_m, &dir, &inv, lo, hi),
            |i| {
                let b = &self.bodies[i];
                let limit = best.min(max_range_m);
                if let Some(t) = b.solid.shape().cast_ray(&b.iso, &ray, limit, true) {
                    best = best.min(t);
                }
                best.min(max_range_m)
            },
        );
        (best <= max_range_m).then_some(best)
    }

    /// [`ShapeWorld::ray_cast`] by a linear scan over every primitive: the oracle of the BVH
    /// tests and the baseline of the benches.
    pub fn ray_cast_linear(
        &self,
        origin_enu_m: &Vec3,
        dir_enu: &Vec3,
        max_range_m: f64,
    ) -> Option<f64> {
        let (dir, mut best) = self.ray_start(origin_enu_m, dir_enu, max_range_m)?;
        let ray = Ray::new(Point::from(*origin_enu_m), dir);
        for b in &self.bodies {
            let limit = best.min(max_range_m);
            if let Some(t) = b.solid.shape().cast_ray(&b.iso, &ray, limit, true) {
                best = best.min(t);
            }
        }
        (best <= max_range_m).then_some(best)
    }

    /// The unit direction and the ground's hit distance (`+inf` for none) of a usable ray;
    /// `None` for an unusable one (see [`ShapeWorld::ray_cast`]).
    fn ray_start(
        &self,
        origin_enu_m: &Vec3,
        dir_enu: &Vec3,
        max_range_m: f64,
    ) -> Option<(Vec3, f64)> {
        let n = dir_enu.norm();
        let usable = n.is_finite()
            && n > 1e-12
            && max_range_m >= 0.0
            && origin_enu_m.iter().all(|v| v.is_finite());
        if !usable {
            return None;
        }
        let dir = dir_enu / n;
        // Nearest hit so far; `max_range_m` plays "no hit yet".
        let mut best = f64::INFINITY;
        if let Some(g) = self.ground_z_m {
            if origin_enu_m.z <= g {
                best = 0.0;
            } else if dir.z < 0.0 {
                best = (g - origin_enu_m.z) / dir.z;
            }
        }
        Some((dir, best))
    }

    /// Smallest distance (m) between the segment `a`-`b` and any obstacle, minus `radius_m`
    /// (the clearance of a ball of that radius swept along the segment). Intersecting segments
    /// read `-radius_m`; `f64::INFINITY` in an empty world; `-inf` for non-finite input.
    /// Through the BVH; bit-identical to [`ShapeWorld::segment_clearance_linear`].
    pub fn segment_clearance(&self, a: &Vec3, b: &Vec3, radius_m: f64) -> f64 {
        let Some(mut best) = self.segment_start(a, b, radius_m) else {
            return f64::NEG_INFINITY;
        };
        let seg_lo = a.inf(b);
        let seg_hi = a.sup(b);
        self.bvh.traverse(
            best,
            |lo, hi| box_box_distance(&seg_lo, &seg_hi, lo, hi),
            |i| {
                best = best.min(self.body_segment_distance(&self.bodies[i], a, b));
                best
            },
        );
        best - radius_m
    }

    /// [`ShapeWorld::segment_clearance`] by a linear scan over every primitive: the oracle of
    /// the BVH tests.
    pub fn segment_clearance_linear(&self, a: &Vec3, b: &Vec3, radius_m: f64) -> f64 {
        let Some(mut best) = self.segment_start(a, b, radius_m) else {
            return f64::NEG_INFINITY;
        };
        for body in &self.bodies {
            best = best.min(self.body_segment_distance(body, a, b));
        }
        best - radius_m
    }

    /// The ground's distance to a segment (`+inf` without a ground); `None` for non-finite input.
    fn segment_start(&self, a: &Vec3, b: &Vec3, radius_m: f64) -> Option<f64> {
        if !(a.iter().chain(b.iter()).all(|v| v.is_finite()) && radius_m.is_finite()) {
            return None;
        }
        Some(match self.ground_z_m {
            Some(g) => (a.z.min(b.z) - g).max(0.0),
            None => f64::INFINITY,
        })
    }

    /// Distance (m) between the segment `a`-`b` and one body (0 when they intersect).
    fn body_segment_distance(&self, body: &Body, a: &Vec3, b: &Vec3) -> f64 {
        if (b - a).norm() <= 1e-12 {
            return body.signed(a).0.max(0.0);
        }
        let seg = Segment::new(Point::from(*a), Point::from(*b));
        match parry3d::query::distance(&Isometry::identity(), &seg, &body.iso, body.solid.shape()) {
            Ok(d) => d,
            // Not reached for these convex shapes; fall back to the end points.
            Err(_) => body.signed(a).0.min(body.signed(b).0).max(0.0),
        }
    }

    /// Checks a sampled trajectory: the first `i` whose segment `points[i]`-`points[i+1]` (or,
    /// for a single point, the point itself) comes closer than `d_min_m` to an obstacle, with
    /// that clearance (m); `None` when the whole polyline keeps `d_min_m`. A non-finite point
    /// fails with clearance `-inf`.
    pub fn sweep_check(&self, points: &[Vec3], d_min_m: f64) -> Option<(usize, f64)> {
        if points.len() == 1 {
            let c = self.segment_clearance(&points[0], &points[0], 0.0);
            return (c.is_nan() || c < d_min_m).then_some((0, c));
        }
        for (i, w) in points.windows(2).enumerate() {
            let c = self.segment_clearance(&w[0], &w[1], 0.0);
            if c.is_nan() || c < d_min_m {
                return Some((i, c));
            }
        }
        None
    }

    /// Marks occupied every cell of `map` whose centre lies within the map's `inflation_m` of
    /// an obstacle (inside a primitive when the inflation is 0), ground included. Returns the
    /// number of cells marked. Call [`LocalMap::update_esdf`] afterwards.
    pub fn rasterize_into(&self, map: &mut LocalMap) -> usize {
        let infl = map.cfg.inflation_m;
        let mut marked = 0usize;
        let [nx, ny, _] = map.dims;
        if let Some(g) = self.ground_z_m {
            let (z0, z1) = map.center_range(2, f64::NEG_INFINITY, g + infl);
            let plane = nx * ny;
            map.occ[z0 * plane..z1 * plane].fill(OCCUPIED);
            marked += (z1 - z0) * plane;
        }
        for body in &self.bodies {
            let rx = map.center_range(0, body.lo.x - infl, body.hi.x + infl);
            let ry = map.center_range(1, body.lo.y - infl, body.hi.y + infl);
            let rz = map.center_range(2, body.lo.z - infl, body.hi.z + infl);
            for z in rz.0..rz.1 {
                for y in ry.0..ry.1 {
                    for x in rx.0..rx.1 {
                        let c = map.cell_center([x, y, z]);
                        if body.signed(&c).0 <= infl {
                            let i = map.idx([x, y, z]);
                            map.occ[i] = OCCUPIED;
                            marked += 1;
                        }
                    }
                }
            }
        }
        if marked > 0 {
            map.stale = true;
        }
        marked
    }
}

impl DistanceField for ShapeWorld {
    /// Exact signed distance (m) to the nearest obstacle, see [`ShapeWorld::signed_distance`].
    fn distance(&self, p_enu_m: &Vec3) -> f64 {
        self.signed_distance(p_enu_m).0
    }

    /// Exact signed distance and its gradient (the closest-point direction).
    fn distance_and_gradient(&self, p_enu_m: &Vec3) -> (f64, Vec3) {
        self.signed_distance(p_enu_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::bvh::tests::rng as uniform;

    fn range(s: &mut u64, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * uniform(s)
    }

    /// `n` random primitives (overlapping, some sharing coordinates on a 0.5 m lattice so that
    /// faces, tangents and distance ties occur) in a `half_m` square, 0..10 m high.
    fn random_world(n: usize, half_m: f64, ground: bool, seed: u64) -> ShapeWorld {
        let mut s = seed;
        let mut shapes = Vec::with_capacity(n);
        for _ in 0..n {
            let snap = uniform(&mut s) < 0.3;
            let mut c = Vec3::new(
                range(&mut s, -half_m, half_m),
                range(&mut s, -half_m, half_m),
                range(&mut s, 0.0, 8.0),
            );
            if snap {
                c = c.map(|v| (v * 2.0).round() * 0.5);
            }
            let size = |s: &mut u64| {
                if snap {
                    0.5 * (1.0 + (uniform(s) * 4.0).floor())
                } else {
                    range(s, 0.05, 2.0)
                }
            };
            let p = match (uniform(&mut s) * 3.0) as u32 {
                0 => {
                    let h = Vec3::new(size(&mut s), size(&mut s), size(&mut s));
                    Primitive::Box {
                        min_enu_m: c - h,
                        max_enu_m: c + h,
                    }
                }
                1 => Primitive::Cylinder {
                    x_m: c.x,
                    y_m: c.y,
                    radius_m: size(&mut s),
                    z_min_m: c.z - size(&mut s),
                    z_max_m: c.z + size(&mut s),
                },
                _ => Primitive::Sphere {
                    center_enu_m: c,
                    radius_m: size(&mut s),
                },
            };
            shapes.push(p);
        }
        ShapeWorld::new(shapes, ground.then_some(0.0)).unwrap()
    }

    fn random_point(s: &mut u64, half_m: f64) -> Vec3 {
        let p = Vec3::new(
            range(s, -half_m, half_m),
            range(s, -half_m, half_m),
            range(s, -1.0, 10.0),
        );
        if uniform(s) < 0.2 {
            p.map(|v| (v * 2.0).round() * 0.5)
        } else {
            p
        }
    }

    fn random_dir(s: &mut u64) -> Vec3 {
        match (uniform(s) * 8.0) as u32 {
            // axis-aligned (zero components), both signs
            0 => Vec3::x() * if uniform(s) < 0.5 { 1.0 } else { -1.0 },
            1 => Vec3::y() * if uniform(s) < 0.5 { 1.0 } else { -1.0 },
            2 => Vec3::z() * if uniform(s) < 0.5 { 1.0 } else { -1.0 },
            // horizontal, like most LiDAR beams
            3 => Vec3::new(range(s, -1.0, 1.0), range(s, -1.0, 1.0), 0.0),
            _ => Vec3::new(
                range(s, -1.0, 1.0),
                range(s, -1.0, 1.0),
                range(s, -1.0, 1.0),
            ),
        }
    }

    fn bits(v: Option<f64>) -> Option<u64> {
        v.map(f64::to_bits)
    }

    #[test]
    fn bvh_ray_casts_are_bit_identical_to_the_linear_scan() {
        let mut hits = 0usize;
        let mut total = 0usize;
        for (seed, n, half, ground) in [
            (1u64, 0usize, 10.0, false),
            (2, 1, 5.0, true),
            (3, 7, 5.0, false),
            (4, 60, 10.0, true),
            (5, 300, 20.0, false),
            (6, 2000, 60.0, true),
        ] {
            let w = random_world(n, half, ground, seed);
            let mut s = seed.wrapping_mul(1_000_003);
            for _ in 0..3000 {
                let o = random_point(&mut s, half + 2.0);
                let d = random_dir(&mut s);
                let max = match (uniform(&mut s) * 4.0) as u32 {
                    0 => 0.0,
                    1 => range(&mut s, 0.0, 3.0),
                    2 => 1e6,
                    _ => range(&mut s, 0.0, 40.0),
                };
                let fast = w.ray_cast(&o, &d, max);
                let slow = w.ray_cast_linear(&o, &d, max);
                assert_eq!(bits(fast), bits(slow), "n {n} o {o:?} d {d:?} max {max}");
                hits += fast.is_some() as usize;
                total += 1;
            }
        }
        // not vacuous: a good share of the rays hit something
        assert!(hits * 4 > total, "{hits} hits of {total}");
    }

    #[test]
    fn bvh_distances_and_clearances_are_bit_identical_to_the_linear_scan() {
        for (seed, n, half, ground) in [
            (11u64, 0usize, 10.0, true),
            (12, 1, 5.0, false),
            (13, 9, 5.0, true),
            (14, 80, 10.0, false),
            (15, 400, 20.0, true),
            (16, 2000, 60.0, false),
        ] {
            let w = random_world(n, half, ground, seed);
            let mut s = seed.wrapping_mul(7_919);
            for _ in 0..2000 {
                let p = random_point(&mut s, half + 2.0);
                let (fd, fg) = w.signed_distance(&p);
                let (sd, sg) = w.signed_distance_linear(&p);
                assert_eq!(fd.to_bits(), sd.to_bits(), "n {n} p {p:?}: {fd} vs {sd}");
                assert_eq!(
                    fg.map(f64::to_bits),
                    sg.map(f64::to_bits),
                    "gradient at {p:?}"
                );
                let q = if uniform(&mut s) < 0.1 {
                    p
                } else {
                    p + random_dir(&mut s) * range(&mut s, 0.0, 4.0)
                };
                let r = range(&mut s, 0.0, 0.5);
                let fc = w.segment_clearance(&p, &q, r);
                let sc = w.segment_clearance_linear(&p, &q, r);
                assert_eq!(
                    fc.to_bits(),
                    sc.to_bits(),
                    "n {n} {p:?}-{q:?}: {fc} vs {sc}"
                );
            }
        }
    }

    #[test]
    fn overlapping_obstacles_read_the_deepest_penetration() {
        let a = Primitive::Box {
            min_enu_m: Vec3::new(-1.0, -1.0, 0.0),
            max_enu_m: Vec3::new(1.0, 1.0, 2.0),
        };
        let b = Primitive::Box {
            min_enu_m: Vec3::new(-3.0, -3.0, -3.0),
            max_enu_m: Vec3::new(3.0, 3.0, 3.0),
        };
        let w = ShapeWorld::new(vec![a, b], None).unwrap();
        let p = Vec3::new(0.0, 0.0, 1.0);
        assert_eq!(w.signed_distance(&p).0, -2.0);
        assert_eq!(w.signed_distance_linear(&p).0, -2.0);
    }

    #[test]
    fn a_ten_thousand_obstacle_world_builds_a_shallow_tree() {
        let w = random_world(10_000, 200.0, false, 21);
        // balanced: ceil(log2(10,000 / 4)) + 1 = 13 levels
        assert!(w.bvh.depth() <= 13, "depth {}", w.bvh.depth());
        let o = Vec3::new(0.0, 0.0, 2.0);
        let mut s = 5u64;
        for _ in 0..200 {
            let d = random_dir(&mut s);
            assert_eq!(
                bits(w.ray_cast(&o, &d, 10.0)),
                bits(w.ray_cast_linear(&o, &d, 10.0))
            );
        }
    }
}
