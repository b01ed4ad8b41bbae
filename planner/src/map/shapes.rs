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
//! whose centre lies below `g + inflation`). [`ShapeWorld::from_forest_json`] sets it from the
//! problem's `map.ground_z`. Note that a window whose lowest cell centre lies above the ground
//! (the forest map starts at z = 0) holds no ground cells: such an ESDF does not see the ground.
//!
//! Parry's cylinders are along their local y axis; vertical cylinders are built rotated by
//! +90 deg about x so that the axis is ENU z.

use parry3d::math::{Isometry, Point, Vector};
use parry3d::query::Ray;
use parry3d::shape::{Ball, Cuboid, Cylinder, Segment, Shape};

use super::grid::{LocalMap, OCCUPIED};
use crate::{DistanceField, Vec3};

pub use super::forest::{ForestProblem, ShapeError};

/// One obstacle primitive, ENU metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Primitive {
    /// An axis-aligned box between two corners.
    Box {
        /// Minimum corner (m).
        min_enu_m: Vec3,
        /// Maximum corner (m).
        max_enu_m: Vec3,
    },
    /// A vertical cylinder (axis along ENU z).
    Cylinder {
        /// Axis x (m).
        x_m: f64,
        /// Axis y (m).
        y_m: f64,
        /// Radius (m).
        radius_m: f64,
        /// Bottom face z (m).
        z_min_m: f64,
        /// Top face z (m).
        z_max_m: f64,
    },
    /// A sphere.
    Sphere {
        /// Centre (m).
        center_enu_m: Vec3,
        /// Radius (m).
        radius_m: f64,
    },
}

impl Primitive {
    /// Axis-aligned bounds (min, max) of the primitive (m).
    pub fn aabb(&self) -> (Vec3, Vec3) {
        match *self {
            Primitive::Box {
                min_enu_m,
                max_enu_m,
            } => (min_enu_m, max_enu_m),
            Primitive::Cylinder {
                x_m,
                y_m,
                radius_m,
                z_min_m,
                z_max_m,
            } => (
                Vec3::new(x_m - radius_m, y_m - radius_m, z_min_m),
                Vec3::new(x_m + radius_m, y_m + radius_m, z_max_m),
            ),
            Primitive::Sphere {
                center_enu_m,
                radius_m,
            } => {
                let r = Vec3::repeat(radius_m);
                (center_enu_m - r, center_enu_m + r)
            }
        }
    }

    fn validate(&self) -> Result<(), &'static str> {
        let (lo, hi) = self.aabb();
        if !(lo.iter().chain(hi.iter()).all(|v| v.is_finite())) {
            return Err("non-finite coordinate");
        }
        let ok = match *self {
            Primitive::Box {
                min_enu_m,
                max_enu_m,
            } => (0..3).all(|a| max_enu_m[a] > min_enu_m[a]),
            Primitive::Cylinder {
                radius_m,
                z_min_m,
                z_max_m,
                ..
            } => radius_m > 0.0 && z_max_m > z_min_m,
            Primitive::Sphere { radius_m, .. } => radius_m > 0.0,
        };
        if ok {
            Ok(())
        } else {
            Err("empty extent (radius <= 0 or max <= min)")
        }
    }
}

#[derive(Debug, Clone)]
enum Solid {
    Cuboid(Cuboid),
    Cylinder(Cylinder),
    Ball(Ball),
}

impl Solid {
    fn shape(&self) -> &dyn Shape {
        match self {
            Solid::Cuboid(s) => s,
            Solid::Cylinder(s) => s,
            Solid::Ball(s) => s,
        }
    }
}

#[derive(Debug, Clone)]
struct Body {
    solid: Solid,
    iso: Isometry<f64>,
    lo: Vec3,
    hi: Vec3,
}

impl Body {
    fn new(p: &Primitive) -> Body {
        let (lo, hi) = p.aabb();
        let (solid, iso) = match *p {
            Primitive::Box { .. } => (
                Solid::Cuboid(Cuboid::new((hi - lo) * 0.5)),
                Isometry::translation(
                    0.5 * (lo.x + hi.x),
                    0.5 * (lo.y + hi.y),
                    0.5 * (lo.z + hi.z),
                ),
            ),
            Primitive::Cylinder {
                x_m,
                y_m,
                radius_m,
                z_min_m,
                z_max_m,
            } => (
                Solid::Cylinder(Cylinder::new(0.5 * (z_max_m - z_min_m), radius_m)),
                Isometry::new(
                    Vector::new(x_m, y_m, 0.5 * (z_min_m + z_max_m)),
                    Vector::x() * std::f64::consts::FRAC_PI_2,
                ),
            ),
            Primitive::Sphere {
                center_enu_m,
                radius_m,
            } => (
                Solid::Ball(Ball::new(radius_m)),
                Isometry::translation(center_enu_m.x, center_enu_m.y, center_enu_m.z),
            ),
        };
        Body { solid, iso, lo, hi }
    }

    /// Lower bound on the distance from `p` to the body (distance to its AABB).
    fn aabb_lower_bound(&self, p: &Vec3) -> f64 {
        let mut s = 0.0;
        for a in 0..3 {
            let e = (self.lo[a] - p[a]).max(p[a] - self.hi[a]).max(0.0);
            s += e * e;
        }
        s.sqrt()
    }

    /// Signed distance (m) and gradient at `p`.
    fn signed(&self, p: &Vec3) -> (f64, Vec3) {
        let pt = Point::from(*p);
        let proj = self.solid.shape().project_point(&self.iso, &pt, false);
        let diff = p - proj.point.coords;
        let d = diff.norm();
        if d <= 1e-12 {
            return (0.0, Vec3::zeros());
        }
        if proj.is_inside {
            (-d, -diff / d)
        } else {
            (d, diff / d)
        }
    }
}

/// An obstacle world of primitives and an optional ground plane.
#[derive(Debug, Clone)]
pub struct ShapeWorld {
    shapes: Vec<Primitive>,
    bodies: Vec<Body>,
    ground_z_m: Option<f64>,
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
        let bodies = shapes.iter().map(Body::new).collect();
        Ok(ShapeWorld {
            shapes,
            bodies,
            ground_z_m,
        })
    }

    /// Parses the standard forest problem (`fixtures/forest.json`): its cylinders and ground
    /// plane as a world, and the start state, reference, limits and planner settings.
    ///
    /// # Errors
    /// [`ShapeError`] naming the key that is missing or invalid.
    pub fn from_forest_json(text: &str) -> Result<(ShapeWorld, ForestProblem), ShapeError> {
        super::forest::parse(text)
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
    pub fn signed_distance(&self, p_enu_m: &Vec3) -> (f64, Vec3) {
        if !p_enu_m.iter().all(|v| v.is_finite()) {
            return (f64::NEG_INFINITY, Vec3::zeros());
        }
        let mut best = (f64::INFINITY, Vec3::zeros());
        if let Some(g) = self.ground_z_m {
            best = (p_enu_m.z - g, Vec3::z());
        }
        for b in &self.bodies {
            if b.aabb_lower_bound(p_enu_m) >= best.0 {
                continue;
            }
            let s = b.signed(p_enu_m);
            if s.0 < best.0 {
                best = s;
            }
        }
        best
    }

    /// Distance (m) along the ray from `origin_enu_m` in direction `dir_enu` (normalised here)
    /// to the first obstacle surface, within `max_range_m`; `None` when nothing is hit, for a
    /// zero or non-finite direction, or a non-finite origin. An origin inside an obstacle hits
    /// at 0.
    pub fn ray_cast(&self, origin_enu_m: &Vec3, dir_enu: &Vec3, max_range_m: f64) -> Option<f64> {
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
        let ray = Ray::new(Point::from(*origin_enu_m), dir);
        for b in &self.bodies {
            let limit = best.min(max_range_m);
            if let Some(t) = b.solid.shape().cast_ray(&b.iso, &ray, limit, true) {
                best = best.min(t);
            }
        }
        (best <= max_range_m).then_some(best)
    }

    /// Smallest distance (m) between the segment `a`-`b` and any obstacle, minus `radius_m`
    /// (the clearance of a ball of that radius swept along the segment). Intersecting segments
    /// read `-radius_m`; `f64::INFINITY` in an empty world; `-inf` for non-finite input.
    pub fn segment_clearance(&self, a: &Vec3, b: &Vec3, radius_m: f64) -> f64 {
        if !(a.iter().chain(b.iter()).all(|v| v.is_finite()) && radius_m.is_finite()) {
            return f64::NEG_INFINITY;
        }
        let mut best = f64::INFINITY;
        if let Some(g) = self.ground_z_m {
            best = (a.z.min(b.z) - g).max(0.0);
        }
        let seg_lo = a.inf(b);
        let seg_hi = a.sup(b);
        let seg = Segment::new(Point::from(*a), Point::from(*b));
        let identity = Isometry::identity();
        for body in &self.bodies {
            // Lower bound: the distance between the two AABBs.
            let mut s = 0.0;
            for k in 0..3 {
                let e = (body.lo[k] - seg_hi[k])
                    .max(seg_lo[k] - body.hi[k])
                    .max(0.0);
                s += e * e;
            }
            if s.sqrt() >= best {
                continue;
            }
            let d = if (b - a).norm() <= 1e-12 {
                body.signed(a).0.max(0.0)
            } else {
                match parry3d::query::distance(&identity, &seg, &body.iso, body.solid.shape()) {
                    Ok(d) => d,
                    // Not reached for these convex shapes; fall back to the end points.
                    Err(_) => body.signed(a).0.min(body.signed(b).0).max(0.0),
                }
            };
            best = best.min(d);
        }
        best - radius_m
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
