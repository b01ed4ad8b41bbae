//! The obstacle primitives of a [`ShapeWorld`](super::shapes::ShapeWorld) (boxes, vertical
//! cylinders, spheres) and their parry3d bodies.
//!
//! Parry's cylinders are along their local y axis; vertical cylinders are built rotated by
//! +90 deg about x so that the axis is ENU z.

use parry3d::math::{Isometry, Point, Vector};
use parry3d::shape::{Ball, Cuboid, Cylinder, Shape};

use crate::Vec3;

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

    /// Why the primitive is degenerate, if it is (a non-finite coordinate, an empty extent).
    pub(super) fn validate(&self) -> Result<(), &'static str> {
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

/// The parry3d shape of a primitive.
#[derive(Debug, Clone)]
pub(super) enum Solid {
    Cuboid(Cuboid),
    Cylinder(Cylinder),
    Ball(Ball),
}

impl Solid {
    pub(super) fn shape(&self) -> &dyn Shape {
        match self {
            Solid::Cuboid(s) => s,
            Solid::Cylinder(s) => s,
            Solid::Ball(s) => s,
        }
    }
}

/// A primitive as parry3d sees it: its shape, its pose and its axis-aligned bounds.
#[derive(Debug, Clone)]
pub(super) struct Body {
    /// The shape, in its own frame.
    pub(super) solid: Solid,
    /// The shape's pose in ENU.
    pub(super) iso: Isometry<f64>,
    /// Minimum corner of the bounds (m).
    pub(super) lo: Vec3,
    /// Maximum corner of the bounds (m).
    pub(super) hi: Vec3,
}

impl Body {
    /// The parry3d body of `p`.
    pub(super) fn new(p: &Primitive) -> Body {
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

    /// Signed distance (m) and gradient at `p`.
    pub(super) fn signed(&self, p: &Vec3) -> (f64, Vec3) {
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
