//! PX4-like cascaded multicopter controller.
//!
//! ## Overview
//! The same cascade as PX4's `mc_pos_control` + `mc_att_control` + `mc_rate_control`:
//! position P -> velocity PID (+ velocity and acceleration feed-forward) -> acceleration ->
//! thrust vector + yaw -> attitude P on the quaternion error (with PX4's reduced-attitude yaw
//! weighting) -> body-rate PI -> torques. Velocity, tilt and thrust limits follow PX4's
//! defaults; the take-off ramp is PX4's (`MPC_TKO_RAMP_T`, `MPC_TKO_SPEED`, ramp start chosen
//! so the thrust starts at zero). Drag is not fed forward, like PX4.
//!
//! Everything is in PX4's frames (world NED, body FRD). Pure math: no clock, no I/O; `dt_s`
//! is handed in.

use super::dynamics::{constrain, Actuation, RigidBodyState, VehicleParams, GRAVITY_MPS2};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Controller parameters. Names after the PX4 parameter they stand for; units in the doc.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerParams {
    /// MPC_XY_P: horizontal position gain [1/s].
    pub xy_p: f64,
    /// MPC_Z_P: vertical position gain [1/s].
    pub z_p: f64,
    /// MPC_XY_VEL_P_ACC [1/s].
    pub xy_vel_p: f64,
    /// MPC_XY_VEL_I_ACC [1/s²].
    pub xy_vel_i: f64,
    /// MPC_XY_VEL_D_ACC [-].
    pub xy_vel_d: f64,
    /// MPC_Z_VEL_P_ACC [1/s].
    pub z_vel_p: f64,
    /// MPC_Z_VEL_I_ACC [1/s²].
    pub z_vel_i: f64,
    /// MPC_Z_VEL_D_ACC [-].
    pub z_vel_d: f64,
    /// MPC_XY_VEL_MAX [m/s].
    pub xy_vel_max_mps: f64,
    /// MPC_Z_VEL_MAX_UP [m/s].
    pub z_vel_max_up_mps: f64,
    /// MPC_Z_VEL_MAX_DN [m/s].
    pub z_vel_max_dn_mps: f64,
    /// Horizontal acceleration setpoint limit [m/s²] (MPC_ACC_HOR).
    pub acc_hor_max_mps2: f64,
    /// MPC_TILTMAX_AIR [rad].
    pub tilt_max_rad: f64,
    /// MPC_THR_MIN in flight, as a fraction of the maximum thrust [-].
    pub thr_min: f64,
    /// MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s].
    pub att_p: [f64; 3],
    /// MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX [rad/s].
    pub rate_max_radps: [f64; 3],
    /// Body-rate P gain per axis, as angular acceleration per rate error [1/s]. The yaw gain
    /// (2.4) is calibrated on the SITL yaw step (15 % overshoot, 2.7 s settling).
    pub rate_p: [f64; 3],
    /// Body-rate I gain per axis [1/s²].
    pub rate_i: [f64; 3],
    /// Time constant of the low-pass filter on the velocity derivative (D term) [s].
    pub vel_deriv_tau_s: f64,
    /// MPC_TKO_RAMP_T: take-off ramp time [s].
    pub tko_ramp_t_s: f64,
    /// MPC_TKO_SPEED: take-off climb speed [m/s].
    pub tko_speed_mps: f64,
    /// COM_SPOOLUP_TIME: time from arming to the start of the take-off ramp [s]. PX4's default is
    /// 1.0; 0.6 is calibrated on the SITL flight (with `tko_ramp_vz_init_mps`, see docs/px4sim.md).
    pub spoolup_t_s: f64,
    /// Climb-speed limit at the start of the take-off ramp [m/s] (negative = pushing down).
    /// `None`: PX4's choice, −g / MPC_Z_VEL_P_ACC, which starts the ramp at zero thrust; the
    /// default −0.9 is calibrated: with PX4's −2.45 the simulated lift-off comes 0.7 s late.
    pub tko_ramp_vz_init_mps: Option<f64>,
    /// MPC_LAND_SPEED: descent speed in AUTO_LAND [m/s].
    pub land_speed_mps: f64,
}

impl Default for ControllerParams {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        Self {
            xy_p: 0.95,
            z_p: 1.0,
            xy_vel_p: 1.8,
            xy_vel_i: 0.4,
            xy_vel_d: 0.2,
            z_vel_p: 4.0,
            z_vel_i: 2.0,
            z_vel_d: 0.0,
            xy_vel_max_mps: 12.0,
            z_vel_max_up_mps: 3.0,
            z_vel_max_dn_mps: 1.5,
            acc_hor_max_mps2: 3.0,
            tilt_max_rad: 45.0 * deg,
            thr_min: 0.12,
            att_p: [6.5, 6.5, 2.8],
            rate_max_radps: [220.0 * deg, 220.0 * deg, 200.0 * deg],
            rate_p: [20.0, 20.0, 2.4],
            rate_i: [10.0, 10.0, 2.5],
            vel_deriv_tau_s: 0.05,
            tko_ramp_t_s: 3.0,
            tko_speed_mps: 1.5,
            spoolup_t_s: 0.6,
            tko_ramp_vz_init_mps: Some(-0.9),
            land_speed_mps: 0.7,
        }
    }
}

/// A position/velocity/acceleration/yaw setpoint in NED; `None` = not controlled (PX4's NaN).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    /// Position per axis [m].
    pub p_ned_m: [Option<f64>; 3],
    /// Velocity per axis [m/s] (feed-forward when the position is set too).
    pub v_ned_mps: [Option<f64>; 3],
    /// Acceleration per axis [m/s²] (feed-forward).
    pub a_ned_mps2: [Option<f64>; 3],
    /// Yaw [rad].
    pub yaw_rad: Option<f64>,
    /// Yaw rate [rad/s] (feed-forward, or the only yaw input when `yaw_rad` is `None`).
    pub yaw_rate_radps: Option<f64>,
}

impl Setpoint {
    /// Hold position `p_ned_m` and `yaw_rad`.
    pub fn hold(p_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            p_ned_m: [Some(p_ned_m.x), Some(p_ned_m.y), Some(p_ned_m.z)],
            yaw_rad: Some(yaw_rad),
            ..Self::default()
        }
    }
}

/// What the controller sees of the vehicle: the position/velocity estimate and the attitude.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlInput {
    /// Estimated position NED [m].
    pub p_ned_m: Vector3<f64>,
    /// Estimated velocity NED [m/s].
    pub v_ned_mps: Vector3<f64>,
    /// Attitude body FRD -> NED.
    pub q_ned_frd: UnitQuaternion<f64>,
    /// Body rates FRD [rad/s].
    pub w_frd_radps: Vector3<f64>,
}

impl ControlInput {
    /// Perfect knowledge of `state`.
    pub fn from_truth(state: &RigidBodyState) -> Self {
        Self {
            p_ned_m: state.p_ned_m,
            v_ned_mps: state.v_ned_mps,
            q_ned_frd: state.q_ned_frd,
            w_frd_radps: state.w_frd_radps,
        }
    }
}

/// Per-cycle limits the commander hands in (take-off ramp, flying or not).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleLimits {
    /// Upward speed limit [m/s]; may be negative during the take-off ramp.
    pub vz_up_max_mps: f64,
    /// Minimum thrust as a fraction of the maximum (0 on the ground to ramp from zero).
    pub thr_min: f64,
}

/// The cascade's memory: integrators and filters.
#[derive(Debug, Clone)]
pub struct Controller {
    /// Parameters.
    pub params: ControllerParams,
    vel_int_mps2: Vector3<f64>,
    rate_int: Vector3<f64>,
    v_prev: Option<Vector3<f64>>,
    v_dot_filt: Vector3<f64>,
    thrust_at_min: bool,
    thrust_at_max: bool,
    /// The last thrust vector's collective thrust [N] and desired attitude, for telemetry.
    pub last_q_sp: UnitQuaternion<f64>,
}

fn wrap_pi(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut x = (a + std::f64::consts::PI) % two_pi;
    if x < 0.0 {
        x += two_pi;
    }
    x - std::f64::consts::PI
}

/// Desired attitude from the desired body z axis (NED, pointing down through the vehicle) and yaw.
fn attitude_from_body_z(b3: Vector3<f64>, yaw_rad: f64) -> UnitQuaternion<f64> {
    let x_c = Vector3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
    let mut b2 = b3.cross(&x_c);
    if b2.norm() < 1e-6 {
        b2 = Vector3::new(-yaw_rad.sin(), yaw_rad.cos(), 0.0);
    }
    let b2 = b2.normalize();
    let b1 = b2.cross(&b3);
    let m = Matrix3::from_columns(&[b1, b2, b3]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

impl Controller {
    /// A controller with zeroed integrators.
    pub fn new(params: ControllerParams) -> Self {
        Self {
            params,
            vel_int_mps2: Vector3::zeros(),
            rate_int: Vector3::zeros(),
            v_prev: None,
            v_dot_filt: Vector3::zeros(),
            thrust_at_min: false,
            thrust_at_max: false,
            last_q_sp: UnitQuaternion::identity(),
        }
    }

    /// Clears the integrators (PX4 does this while landed / before the take-off ramp).
    pub fn reset(&mut self) {
        self.vel_int_mps2 = Vector3::zeros();
        self.rate_int = Vector3::zeros();
        self.v_prev = None;
        self.v_dot_filt = Vector3::zeros();
    }

    /// One control cycle of `dt_s`: setpoint in, motor command out.
    pub fn update(
        &mut self,
        vehicle: &VehicleParams,
        input: &ControlInput,
        sp: &Setpoint,
        lim: &CycleLimits,
        dt_s: f64,
    ) -> Actuation {
        let p = &self.params;
        // --- position P -> velocity setpoint (feed-forward added; NaN = not controlled).
        let gains = [p.xy_p, p.xy_p, p.z_p];
        let mut v_from_pos = Vector3::zeros();
        let mut v_sp = Vector3::zeros();
        let mut v_valid = [false; 3];
        for i in 0..3 {
            if let Some(ps) = sp.p_ned_m[i] {
                v_from_pos[i] = (ps - input.p_ned_m[i]) * gains[i];
                v_sp[i] += v_from_pos[i];
                v_valid[i] = true;
            }
            if let Some(vs) = sp.v_ned_mps[i] {
                v_sp[i] += vs;
                v_valid[i] = true;
            }
        }
        // Horizontal limit: the position part has priority over the feed-forward (PX4 constrainXY).
        let vxy_pos = Vector3::new(v_from_pos.x, v_from_pos.y, 0.0);
        let vxy = Vector3::new(v_sp.x, v_sp.y, 0.0);
        if vxy.norm() > p.xy_vel_max_mps {
            let scaled = if vxy_pos.norm() >= p.xy_vel_max_mps {
                vxy_pos * (p.xy_vel_max_mps / vxy_pos.norm())
            } else {
                vxy * (p.xy_vel_max_mps / vxy.norm())
            };
            v_sp.x = scaled.x;
            v_sp.y = scaled.y;
        }
        v_sp.z = constrain(v_sp.z, -lim.vz_up_max_mps, p.z_vel_max_dn_mps);

        // --- velocity PID -> acceleration setpoint.
        let v_dot = match self.v_prev {
            Some(prev) => (input.v_ned_mps - prev) / dt_s.max(1e-6),
            None => Vector3::zeros(),
        };
        self.v_prev = Some(input.v_ned_mps);
        let alpha = constrain(dt_s / (p.vel_deriv_tau_s + dt_s), 0.0, 1.0);
        self.v_dot_filt += (v_dot - self.v_dot_filt) * alpha;
        let kp = Vector3::new(p.xy_vel_p, p.xy_vel_p, p.z_vel_p);
        let ki = Vector3::new(p.xy_vel_i, p.xy_vel_i, p.z_vel_i);
        let kd = Vector3::new(p.xy_vel_d, p.xy_vel_d, p.z_vel_d);
        let mut a_sp: Vector3<f64> = Vector3::zeros();
        for i in 0..3 {
            if let Some(af) = sp.a_ned_mps2[i] {
                a_sp[i] += af;
            }
            if v_valid[i] {
                let e = v_sp[i] - input.v_ned_mps[i];
                a_sp[i] += kp[i] * e + self.vel_int_mps2[i] - kd[i] * self.v_dot_filt[i];
                // PX4's vertical anti-windup: no integration into a saturated thrust.
                let frozen =
                    i == 2 && ((self.thrust_at_min && e > 0.0) || (self.thrust_at_max && e < 0.0));
                if !frozen {
                    self.vel_int_mps2[i] += ki[i] * e * dt_s;
                }
            }
        }
        // Anti-windup: keep the integrators within what the tilt/thrust can deliver.
        let int_xy_max = GRAVITY_MPS2 * p.tilt_max_rad.tan();
        self.vel_int_mps2.x = constrain(self.vel_int_mps2.x, -int_xy_max, int_xy_max);
        self.vel_int_mps2.y = constrain(self.vel_int_mps2.y, -int_xy_max, int_xy_max);
        self.vel_int_mps2.z = constrain(self.vel_int_mps2.z, -GRAVITY_MPS2, GRAVITY_MPS2);
        let axy = (a_sp.x * a_sp.x + a_sp.y * a_sp.y).sqrt();
        if axy > p.acc_hor_max_mps2 {
            let s = p.acc_hor_max_mps2 / axy;
            a_sp.x *= s;
            a_sp.y *= s;
        }

        // --- acceleration -> thrust vector (PX4 _accelerationControl), tilt limited.
        let f_dir = Vector3::new(a_sp.x, a_sp.y, a_sp.z - GRAVITY_MPS2); // desired specific force
        let up = Vector3::new(0.0, 0.0, -1.0);
        let mut t_dir = if f_dir.norm() > 1e-9 {
            f_dir.normalize()
        } else {
            up
        };
        let cos_tilt = t_dir.dot(&up);
        if cos_tilt < p.tilt_max_rad.cos() {
            let hor = Vector3::new(t_dir.x, t_dir.y, 0.0);
            let hn = hor.norm().max(1e-9);
            t_dir = up * p.tilt_max_rad.cos() + hor * (p.tilt_max_rad.sin() / hn);
        }
        let t_dir = t_dir.normalize();
        // Collective thrust: meet the vertical demand, divided by the tilt (PX4 semantics).
        let need_up_mps2 = GRAVITY_MPS2 - a_sp.z;
        let cos_t = t_dir.dot(&up).max(0.1);
        let t_min = lim.thr_min * vehicle.max_thrust_n;
        let thrust_raw = vehicle.mass_kg * need_up_mps2 / cos_t;
        let thrust_n = constrain(thrust_raw, t_min, vehicle.max_thrust_n);
        self.thrust_at_min = thrust_raw <= t_min;
        self.thrust_at_max = thrust_raw >= vehicle.max_thrust_n;

        // --- yaw setpoint.
        let yaw_now = input.q_ned_frd.euler_angles().2;
        let yaw_sp = sp.yaw_rad.unwrap_or(yaw_now);
        let yaw_rate_ff = sp.yaw_rate_radps.unwrap_or(0.0);
        let q_sp = attitude_from_body_z(-t_dir, yaw_sp);
        self.last_q_sp = q_sp;

        // --- attitude P with PX4's yaw weighting.
        let w_sp = self.attitude_rates(input, &q_sp, yaw_rate_ff);

        // --- body-rate PI -> torque.
        let rp = Vector3::from(p.rate_p);
        let ri = Vector3::from(p.rate_i);
        let e_w = w_sp - input.w_frd_radps;
        let alpha_cmd = rp.component_mul(&e_w) + self.rate_int;
        self.rate_int += ri.component_mul(&e_w) * dt_s;
        let int_max = Vector3::new(2.0, 2.0, 1.0);
        self.rate_int = self.rate_int.zip_map(&int_max, |v, m| constrain(v, -m, m));
        let j = Vector3::from(vehicle.inertia_kgm2);
        Actuation {
            thrust_n,
            torque_frd_nm: j.component_mul(&alpha_cmd),
        }
    }

    fn attitude_rates(
        &self,
        input: &ControlInput,
        qd_full: &UnitQuaternion<f64>,
        yaw_rate_ff: f64,
    ) -> Vector3<f64> {
        let p = &self.params;
        let q = input.q_ned_frd;
        let e_z = q * Vector3::z();
        let e_z_d = *qd_full * Vector3::z();
        let yaw_w = constrain(p.att_p[2] / p.att_p[0], 0.0, 1.0);
        let mut gain = Vector3::from(p.att_p);
        if yaw_w > 1e-4 {
            gain.z /= yaw_w;
        }
        let qd = match UnitQuaternion::rotation_between(&e_z, &e_z_d) {
            Some(tilt) => {
                let qd_red = tilt * q;
                let mut q_mix = qd_red.inverse() * *qd_full;
                if q_mix.w < 0.0 {
                    q_mix = UnitQuaternion::new_unchecked(-q_mix.into_inner());
                }
                let w = constrain(q_mix.w, -1.0, 1.0);
                let z = constrain(q_mix.k, -1.0, 1.0);
                let mixed = nalgebra::Quaternion::new(
                    (yaw_w * w.acos()).cos(),
                    0.0,
                    0.0,
                    (yaw_w * z.asin()).sin(),
                );
                qd_red * UnitQuaternion::new_normalize(mixed)
            }
            None => *qd_full,
        };
        let qe = q.inverse() * qd;
        let sign = if qe.w >= 0.0 { 2.0 } else { -2.0 };
        let eq = Vector3::new(qe.i, qe.j, qe.k) * sign;
        let mut w_sp = eq.component_mul(&gain);
        // Yaw-rate feed-forward about world down, expressed in the body frame.
        w_sp += q.inverse() * Vector3::z() * yaw_rate_ff;
        for i in 0..3 {
            w_sp[i] = constrain(w_sp[i], -p.rate_max_radps[i], p.rate_max_radps[i]);
        }
        w_sp
    }
}

/// Wraps an angle to [-π, π).
pub fn wrap_angle_rad(a: f64) -> f64 {
    wrap_pi(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::px4sim::dynamics::Quadrotor;

    fn fly(sp: &Setpoint, start: Vector3<f64>, secs: f64) -> Quadrotor {
        let vp = VehicleParams::default();
        let mut quad = Quadrotor::new(vp.clone());
        quad.state.p_ned_m = start;
        quad.state.thrust_n = vp.mass_kg * GRAVITY_MPS2;
        quad.state.on_ground = false;
        let mut ctl = Controller::new(ControllerParams::default());
        let lim = CycleLimits {
            vz_up_max_mps: 3.0,
            thr_min: 0.12,
        };
        let dt = 0.002;
        for _ in 0..(secs / dt) as usize {
            let cmd = ctl.update(&vp, &ControlInput::from_truth(&quad.state), sp, &lim, dt);
            quad.step(&cmd, dt);
        }
        quad
    }

    #[test]
    fn position_and_yaw_converge() {
        let start = Vector3::new(0.0, 0.0, -3.0);
        let sp = Setpoint::hold(Vector3::new(2.0, -1.0, -4.0), 1.0);
        let quad = fly(&sp, start, 15.0);
        let err = (quad.state.p_ned_m - Vector3::new(2.0, -1.0, -4.0)).norm();
        assert!(err < 0.05, "position error {err}");
        assert!(
            (quad.state.yaw_rad() - 1.0).abs() < 0.02,
            "yaw {}",
            quad.state.yaw_rad()
        );
    }

    #[test]
    fn velocity_only_setpoint_tracks_speed() {
        let sp = Setpoint {
            p_ned_m: [None, None, Some(-3.0)],
            v_ned_mps: [Some(1.0), None, None],
            yaw_rad: Some(0.0),
            ..Setpoint::default()
        };
        // Drag is not fed forward: the velocity integrator closes the last few percent slowly.
        let quad = fly(&sp, Vector3::new(0.0, 0.0, -3.0), 40.0);
        assert!(
            (quad.state.v_ned_mps.x - 1.0).abs() < 0.05,
            "vx {}",
            quad.state.v_ned_mps.x
        );
        assert!((quad.state.p_ned_m.z + 3.0).abs() < 0.05);
    }

    #[test]
    fn wrap_is_in_range() {
        for a in [-10.0, -3.2, 0.0, 3.2, 10.0] {
            let w = wrap_angle_rad(a);
            assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&w));
            let k = (a - w) / (2.0 * std::f64::consts::PI);
            assert!((k - k.round()).abs() < 1e-9);
        }
    }
}
