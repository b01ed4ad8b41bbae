//! Simulated sensors: a LiDAR / depth sensor producing the point clouds the mapping consumes, and
//! an egocentric RGB camera producing the 256 x 256 frames the inference pipeline takes as o_t.
//!
//! Both cast rays into the scenario world ([`RayCaster`]); both are deterministic for a seed.
//! The ground plane is not returned as an obstacle point (the planner's map holds obstacles only;
//! take-off and landing are PX4's job).

use crate::scenario::SplitMix64;
use nalgebra::{Isometry3, Point3, Vector3};

/// Anything rays can be cast into: returns the distance to the first hit along a unit direction.
pub trait RayCaster {
    /// Distance (m) to the first hit from `origin_enu_m` along unit `dir_enu`, if within `max_m`.
    fn cast(&self, origin_enu_m: &Vector3<f64>, dir_enu: &Vector3<f64>, max_m: f64) -> Option<f64>;
    /// Index of the object hit first (for colouring), if any.
    fn cast_id(
        &self,
        origin_enu_m: &Vector3<f64>,
        dir_enu: &Vector3<f64>,
        max_m: f64,
    ) -> Option<(f64, usize)> {
        self.cast(origin_enu_m, dir_enu, max_m).map(|d| (d, 0))
    }
}

/// A rotating multi-beam LiDAR (Velodyne-like), body-mounted, level with the body.
#[derive(Debug, Clone)]
pub struct Lidar {
    /// Rays per revolution.
    pub horizontal_rays: usize,
    /// Beams, spread evenly over [-vertical_half_fov_deg, +vertical_half_fov_deg].
    pub vertical_beams: usize,
    /// Half vertical field of view, deg.
    pub vertical_half_fov_deg: f64,
    /// Maximum range, m.
    pub max_range_m: f64,
    /// Range noise, standard deviation, m.
    pub range_noise_m: f64,
    rng: SplitMix64,
    dirs_body: Vec<Vector3<f64>>,
}

impl Lidar {
    /// A sensor with the given geometry; `seed` drives the range noise.
    pub fn new(
        horizontal_rays: usize,
        vertical_beams: usize,
        vertical_half_fov_deg: f64,
        max_range_m: f64,
        range_noise_m: f64,
        seed: u64,
    ) -> Lidar {
        let mut dirs_body = Vec::with_capacity(horizontal_rays * vertical_beams);
        for v in 0..vertical_beams {
            let el = if vertical_beams == 1 {
                0.0
            } else {
                (-vertical_half_fov_deg
                    + 2.0 * vertical_half_fov_deg * v as f64 / (vertical_beams - 1) as f64)
                    .to_radians()
            };
            for h in 0..horizontal_rays {
                let az = std::f64::consts::TAU * h as f64 / horizontal_rays as f64;
                dirs_body.push(Vector3::new(
                    el.cos() * az.cos(),
                    el.cos() * az.sin(),
                    el.sin(),
                ));
            }
        }
        Lidar {
            horizontal_rays,
            vertical_beams,
            vertical_half_fov_deg,
            max_range_m,
            range_noise_m,
            rng: SplitMix64(seed),
            dirs_body,
        }
    }

    /// The default sensor of the scenarios: 180 x 16 rays, +-30 deg, 10 m, 1 cm noise.
    pub fn default_sim(seed: u64) -> Lidar {
        Lidar::new(180, 16, 30.0, 10.0, 0.01, seed)
    }

    /// One scan from `body_pose` (body FLU -> world ENU, yaw only is used so the scan stays level),
    /// hits written into `out` (cleared first; capacity reused).
    pub fn scan<W: RayCaster>(
        &mut self,
        world: &W,
        body_pose: &Isometry3<f64>,
        out: &mut Vec<Vector3<f64>>,
    ) {
        out.clear();
        let origin = body_pose.translation.vector;
        let (_, _, yaw) = body_pose.rotation.euler_angles();
        let level = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        for d in &self.dirs_body {
            let dir = level * d;
            if let Some(r) = world.cast(&origin, &dir, self.max_range_m) {
                let r = (r + self.range_noise_m * self.rng.gauss()).max(0.0);
                out.push(origin + dir * r);
            }
        }
    }
}

/// Width and height of the camera frames (the world model's input size).
pub const FRAME_SIZE: usize = 256;

/// A pinhole RGB camera looking along the body x axis (FLU), rendering flat-shaded primitives
/// over a sky gradient and a checkered ground.
#[derive(Debug, Clone)]
pub struct Camera {
    /// Horizontal field of view, deg.
    pub hfov_deg: f64,
    /// Far plane, m.
    pub max_range_m: f64,
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            hfov_deg: 90.0,
            max_range_m: 40.0,
        }
    }
}

const PALETTE: [[f64; 3]; 6] = [
    [0.80, 0.25, 0.20],
    [0.25, 0.55, 0.85],
    [0.30, 0.70, 0.35],
    [0.85, 0.70, 0.25],
    [0.60, 0.40, 0.75],
    [0.50, 0.50, 0.50],
];

impl Camera {
    /// Renders one frame from `body_pose` into `rgb` (row-major, 3 bytes a pixel,
    /// `FRAME_SIZE * FRAME_SIZE * 3` bytes).
    ///
    /// # Panics
    /// Never: a short buffer renders only the rows that fit.
    pub fn render<W: RayCaster>(&self, world: &W, body_pose: &Isometry3<f64>, rgb: &mut [u8]) {
        let n = FRAME_SIZE;
        let f = (n as f64 / 2.0) / (self.hfov_deg.to_radians() / 2.0).tan();
        let origin = body_pose.translation.vector;
        for row in 0..n {
            for col in 0..n {
                let idx = (row * n + col) * 3;
                if idx + 3 > rgb.len() {
                    return;
                }
                // body FLU: x forward, y left, z up; image u right, v down
                let u = col as f64 + 0.5 - n as f64 / 2.0;
                let v = row as f64 + 0.5 - n as f64 / 2.0;
                let d_body = Vector3::new(f, -u, -v).normalize();
                let dir = body_pose.rotation * d_body;
                let mut color = sky(dir.z);
                let mut depth = self.max_range_m;
                if dir.z < -1e-6 {
                    let t = -origin.z / dir.z;
                    if t > 0.0 && t < depth {
                        depth = t;
                        let g = origin + dir * t;
                        let check = ((g.x.floor() as i64 + g.y.floor() as i64) & 1) as f64;
                        let shade = 0.45 + 0.1 * check;
                        color = fog([shade, shade * 0.95, shade * 0.85], t, self.max_range_m);
                    }
                }
                if let Some((t, id)) = world.cast_id(&origin, &dir, depth) {
                    let base = PALETTE[id % PALETTE.len()];
                    let lambert = 0.6 + 0.4 * (1.0 - (t / self.max_range_m)).clamp(0.0, 1.0);
                    color = fog(
                        [base[0] * lambert, base[1] * lambert, base[2] * lambert],
                        t,
                        self.max_range_m,
                    );
                }
                for k in 0..3 {
                    rgb[idx + k] = (color[k].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        }
    }
}

fn sky(z: f64) -> [f64; 3] {
    let t = z.clamp(0.0, 1.0);
    [0.70 - 0.3 * t, 0.80 - 0.25 * t, 0.95]
}

fn fog(c: [f64; 3], t: f64, far: f64) -> [f64; 3] {
    let a = (t / far).clamp(0.0, 1.0) * 0.5;
    let s = sky(0.0);
    [
        c[0] * (1.0 - a) + s[0] * a,
        c[1] * (1.0 - a) + s[1] * a,
        c[2] * (1.0 - a) + s[2] * a,
    ]
}

/// Converts a point to parry's point type.
pub fn to_point(p: &Vector3<f64>) -> Point3<f64> {
    Point3::from(*p)
}

/// The simulated camera behind [`inference::frames::FrameSource`], the trait the inference side
/// takes its o_t from (as from image files): [`SimCameraSource::capture`] sets the pose of the
/// next frame, [`inference::frames::FrameSource::next_frame`] renders it (256 x 256 RGB) and
/// returns `None` until the next capture.
#[derive(Debug, Clone)]
pub struct SimCameraSource<W> {
    /// The camera model.
    pub camera: Camera,
    world: W,
    pose: Option<(Isometry3<f64>, u64)>,
    index: u64,
}

impl<W: RayCaster> SimCameraSource<W> {
    /// A camera looking into `world`.
    pub fn new(camera: Camera, world: W) -> SimCameraSource<W> {
        SimCameraSource {
            camera,
            world,
            pose: None,
            index: 0,
        }
    }

    /// The next frame is taken from `body_pose` (world ENU, body FLU) at `stamp_ns`.
    pub fn capture(&mut self, body_pose: Isometry3<f64>, stamp_ns: u64) {
        self.pose = Some((body_pose, stamp_ns));
    }
}

impl<W: RayCaster> inference::frames::FrameSource for SimCameraSource<W> {
    fn next_frame(
        &mut self,
        out: &mut inference::frames::Frame256,
    ) -> Result<Option<inference::frames::FrameMeta>, inference::frames::FrameError> {
        let Some((pose, stamp_ns)) = self.pose.take() else {
            return Ok(None);
        };
        self.camera.render(&self.world, &pose, &mut out.rgb[..]);
        self.index += 1;
        Ok(Some(inference::frames::FrameMeta {
            stamp_ns,
            index: self.index - 1,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wall at x = 5.
    struct Wall;
    impl RayCaster for Wall {
        fn cast(&self, o: &Vector3<f64>, d: &Vector3<f64>, max_m: f64) -> Option<f64> {
            if d.x <= 1e-9 {
                return None;
            }
            let t = (5.0 - o.x) / d.x;
            (t >= 0.0 && t <= max_m).then_some(t)
        }
    }

    #[test]
    fn lidar_hits_lie_on_the_wall() {
        let mut l = Lidar::new(72, 4, 15.0, 10.0, 0.0, 1);
        let mut pts = Vec::new();
        l.scan(&Wall, &Isometry3::translation(0.0, 0.0, 2.0), &mut pts);
        assert!(!pts.is_empty());
        assert!(
            pts.iter().all(|p| (p.x - 5.0).abs() < 1e-9),
            "all hits on x = 5"
        );
        // only rays pointing forward within range hit: half the azimuths at most
        assert!(pts.len() <= 72 * 4 / 2 + 4);
    }

    #[test]
    fn camera_source_renders_once_per_capture() {
        use inference::frames::{Frame256, FrameSource};
        let mut src = SimCameraSource::new(Camera::default(), Wall);
        let mut f = Frame256::black();
        assert_eq!(
            src.next_frame(&mut f).unwrap(),
            None,
            "nothing captured yet"
        );
        src.capture(Isometry3::identity(), 42);
        let meta = src.next_frame(&mut f).unwrap().expect("a frame");
        assert_eq!((meta.stamp_ns, meta.index), (42, 0));
        let mut direct = vec![0u8; FRAME_SIZE * FRAME_SIZE * 3];
        Camera::default().render(&Wall, &Isometry3::identity(), &mut direct);
        assert_eq!(
            &f.rgb[..],
            &direct[..],
            "the frame is the camera's rendering"
        );
        assert_eq!(
            src.next_frame(&mut f).unwrap(),
            None,
            "one frame per capture"
        );
    }

    #[test]
    fn camera_sees_the_wall_in_the_centre() {
        let mut rgb = vec![0u8; FRAME_SIZE * FRAME_SIZE * 3];
        Camera::default().render(&Wall, &Isometry3::translation(0.0, 0.0, 2.0), &mut rgb);
        let c = (128 * FRAME_SIZE + 128) * 3;
        // palette 0 (red-ish) dominates at the centre; sky would be blue-dominant
        assert!(rgb[c] > rgb[c + 2], "centre pixel {:?}", &rgb[c..c + 3]);
        let top = (2 * FRAME_SIZE + 128) * 3;
        assert!(rgb[top] > 0);
    }
}
