//! Quadrotor rigid body of the simulated PX4.
//!
//! ## Overview
//! A 1 kg-class quadrotor in PX4's frames: world NED (x north, y east, z down, origin on the
//! ground at the take-off spot) and body FRD. Like PX4's SIH model it has a collective thrust
//! along body −z, body torques, a first-order motor response with limits, linear translational
//! drag (`SIH_KDV`) and a flat ground at z = 0. The state is integrated with a fixed substep
//! (semi-implicit Euler), so the same inputs give bit-identical trajectories.
//!
//! ## Why NED here
//! This module models PX4 itself, which speaks NED/FRD; the stack's ENU/FLU world never enters.

use nalgebra::{UnitQuaternion, Vector3};

/// Standard gravity [m/s²].
pub const GRAVITY_MPS2: f64 = 9.80665;

/// Physical parameters of the vehicle. Defaults follow PX4's SIH quadrotor where it has one.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleParams {
    /// Mass [kg] (SIH_MASS 1.0).
    pub mass_kg: f64,
    /// Diagonal inertia about body x, y, z [kg·m²] (SIH_IXX/IYY 0.025, SIH_IZZ 0.030).
    pub inertia_kgm2: [f64; 3],
    /// Linear translational drag [N·s/m] (SIH_KDV 1.0); not fed forward by the controller.
    pub drag_n_per_mps: f64,
    /// Rotational drag [N·m·s/rad] (SIH_KDW 0.025).
    pub rot_drag_nm_per_radps: f64,
    /// Maximum collective thrust [N] (4 × SIH_T_MAX 5 N = 20 N, thrust/weight ≈ 2).
    pub max_thrust_n: f64,
    /// Maximum torque about body x and y [N·m].
    pub max_torque_xy_nm: f64,
    /// Maximum torque about body z [N·m] (yaw authority of a quadrotor is small).
    pub max_torque_z_nm: f64,
    /// First-order time constant of thrust and roll/pitch torque (motor spin-up) [s].
    pub motor_tau_s: f64,
    /// First-order time constant of the yaw torque (rotor drag builds up slower) [s].
    pub yaw_torque_tau_s: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            mass_kg: 1.0,
            inertia_kgm2: [0.025, 0.025, 0.030],
            drag_n_per_mps: 1.0,
            rot_drag_nm_per_radps: 0.025,
            max_thrust_n: 20.0,
            max_torque_xy_nm: 2.0,
            max_torque_z_nm: 0.3,
            motor_tau_s: 0.03,
            yaw_torque_tau_s: 0.08,
        }
    }
}

/// What the controller asks of the motors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// Collective thrust along body −z [N], clamped to `[0, max_thrust_n]`.
    pub thrust_n: f64,
    /// Body FRD torque [N·m], clamped per axis.
    pub torque_frd_nm: Vector3<f64>,
}

impl Actuation {
    /// Motors off.
    pub fn off() -> Self {
        Self {
            thrust_n: 0.0,
            torque_frd_nm: Vector3::zeros(),
        }
    }
}

/// Rigid-body state. World NED, body FRD.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidBodyState {
    /// Position in NED [m].
    pub p_ned_m: Vector3<f64>,
    /// Velocity in NED [m/s].
    pub v_ned_mps: Vector3<f64>,
    /// Attitude: rotation body FRD -> world NED.
    pub q_ned_frd: UnitQuaternion<f64>,
    /// Body rates FRD [rad/s].
    pub w_frd_radps: Vector3<f64>,
    /// Thrust the motors produce now [N].
    pub thrust_n: f64,
    /// Torque the motors produce now [N·m].
    pub torque_frd_nm: Vector3<f64>,
    /// Acceleration of the last substep in NED [m/s²].
    pub a_ned_mps2: Vector3<f64>,
    /// True while the vehicle rests on the ground.
    pub on_ground: bool,
}

impl RigidBodyState {
    /// At rest on the ground at `p_ned_m` (z is clamped to 0 or above the ground), level, facing `yaw_rad`.
    pub fn at_rest(p_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        let on_ground = p_ned_m.z >= 0.0;
        Self {
            p_ned_m: Vector3::new(p_ned_m.x, p_ned_m.y, p_ned_m.z.min(0.0)),
            v_ned_mps: Vector3::zeros(),
            q_ned_frd: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
            w_frd_radps: Vector3::zeros(),
            thrust_n: 0.0,
            torque_frd_nm: Vector3::zeros(),
            a_ned_mps2: Vector3::zeros(),
            on_ground,
        }
    }

    /// Yaw [rad] (ZYX Euler; 0 north, positive clockwise seen from above).
    pub fn yaw_rad(&self) -> f64 {
        self.q_ned_frd.euler_angles().2
    }
}

/// The quadrotor: parameters plus state, advanced by [`Quadrotor::step`].
#[derive(Debug, Clone)]
pub struct Quadrotor {
    /// Physical parameters.
    pub params: VehicleParams,
    /// Current state.
    pub state: RigidBodyState,
}

/// PX4's `math::constrain`: `lo` wins when `lo > hi`; never panics (NaN passes through as `hi`).
pub fn constrain(v: f64, lo: f64, hi: f64) -> f64 {
    if v < lo {
        lo
    } else if v > hi {
        hi
    } else if v.is_nan() {
        hi.max(lo).min(0.0).max(lo)
    } else {
        v
    }
}

fn lag(current: f64, target: f64, tau_s: f64, dt_s: f64) -> f64 {
    if tau_s <= dt_s {
        target
    } else {
        current + (target - current) * (dt_s / tau_s)
    }
}

impl Quadrotor {
    /// A vehicle at rest at the origin, facing north.
    pub fn new(params: VehicleParams) -> Self {
        Self {
            params,
            state: RigidBodyState::at_rest(Vector3::zeros(), 0.0),
        }
    }

    /// Advances the body by `dt_s` under `cmd` (one substep; keep `dt_s` ≤ 4 ms).
    pub fn step(&mut self, cmd: &Actuation, dt_s: f64) {
        let p = &self.params;
        let s = &mut self.state;
        // Motors: clamp, then first-order response.
        let thrust_cmd = constrain(cmd.thrust_n, 0.0, p.max_thrust_n);
        let tq = Vector3::new(
            constrain(cmd.torque_frd_nm.x, -p.max_torque_xy_nm, p.max_torque_xy_nm),
            constrain(cmd.torque_frd_nm.y, -p.max_torque_xy_nm, p.max_torque_xy_nm),
            constrain(cmd.torque_frd_nm.z, -p.max_torque_z_nm, p.max_torque_z_nm),
        );
        s.thrust_n = lag(s.thrust_n, thrust_cmd, p.motor_tau_s, dt_s);
        s.torque_frd_nm.x = lag(s.torque_frd_nm.x, tq.x, p.motor_tau_s, dt_s);
        s.torque_frd_nm.y = lag(s.torque_frd_nm.y, tq.y, p.motor_tau_s, dt_s);
        s.torque_frd_nm.z = lag(s.torque_frd_nm.z, tq.z, p.yaw_torque_tau_s, dt_s);

        // Translation.
        let thrust_ned = s.q_ned_frd * Vector3::new(0.0, 0.0, -s.thrust_n);
        let f_ned = thrust_ned + Vector3::new(0.0, 0.0, p.mass_kg * GRAVITY_MPS2)
            - s.v_ned_mps * p.drag_n_per_mps;
        let mut a = f_ned / p.mass_kg;

        // Ground contact: the ground pushes back while the net force points down into it.
        let resting = s.p_ned_m.z >= 0.0 && a.z >= 0.0 && s.v_ned_mps.z >= 0.0;
        if resting {
            a = Vector3::zeros();
            s.v_ned_mps = Vector3::zeros();
            s.p_ned_m.z = 0.0;
        }
        s.v_ned_mps += a * dt_s;
        s.p_ned_m += s.v_ned_mps * dt_s;
        if s.p_ned_m.z > 0.0 {
            s.p_ned_m.z = 0.0;
            s.v_ned_mps = Vector3::zeros();
        }
        s.a_ned_mps2 = a;
        s.on_ground = s.p_ned_m.z >= 0.0;

        // Rotation: J w' = tau - w x J w - kdw w.
        let j = Vector3::from(p.inertia_kgm2);
        let jw = j.component_mul(&s.w_frd_radps);
        let wdot =
            (s.torque_frd_nm - s.w_frd_radps.cross(&jw) - s.w_frd_radps * p.rot_drag_nm_per_radps)
                .component_div(&j);
        if s.on_ground && s.thrust_n < 0.5 * p.mass_kg * GRAVITY_MPS2 {
            // Resting on its legs: the ground holds the attitude level (yaw free but damped).
            s.w_frd_radps = Vector3::zeros();
            let yaw = s.yaw_rad();
            s.q_ned_frd = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        } else {
            s.w_frd_radps += wdot * dt_s;
            let dq = UnitQuaternion::from_scaled_axis(s.w_frd_radps * dt_s);
            s.q_ned_frd *= dq;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_thrust_holds_altitude_and_falls_without_it() {
        let mut quad = Quadrotor::new(VehicleParams::default());
        quad.state = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -5.0), 0.0);
        quad.state.on_ground = false;
        quad.state.thrust_n = GRAVITY_MPS2;
        let hover = Actuation {
            thrust_n: GRAVITY_MPS2,
            torque_frd_nm: Vector3::zeros(),
        };
        for _ in 0..1000 {
            quad.step(&hover, 0.002);
        }
        assert!(
            (quad.state.p_ned_m.z + 5.0).abs() < 1e-6,
            "z {}",
            quad.state.p_ned_m.z
        );
        for _ in 0..500 {
            quad.step(&Actuation::off(), 0.002);
        }
        // Falling with drag: terminal speed g*m/kdv = 9.8 m/s, never below the ground.
        assert!(quad.state.p_ned_m.z <= 0.0);
        assert!(quad.state.p_ned_m.z > -5.0 + 1.0);
    }

    #[test]
    fn drag_decelerates_like_sih() {
        let mut quad = Quadrotor::new(VehicleParams::default());
        quad.state = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -5.0), 0.0);
        quad.state.v_ned_mps = Vector3::new(1.5, 0.0, 0.0);
        quad.state.thrust_n = GRAVITY_MPS2;
        let hover = Actuation {
            thrust_n: GRAVITY_MPS2,
            torque_frd_nm: Vector3::zeros(),
        };
        quad.step(&hover, 0.001);
        // SIH_KDV 1 N s/m on 1 kg: 1.5 m/s^2 at 1.5 m/s.
        assert!((quad.state.a_ned_mps2.x + 1.5).abs() < 1e-9);
    }
}
