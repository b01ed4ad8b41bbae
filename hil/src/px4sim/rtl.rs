//! AUTO_RTL of the simulated PX4: climb to the return altitude, fly home, land.
//!
//! ## Overview
//! PX4's navigator (RTL_TYPE 0, "direct") with its return-altitude cone: the vehicle climbs to
//! the return height above home, at least its current height, which is
//! `clamp(d / tan(RTL_CONE_ANG), 2·NAV_ACC_RAD, RTL_RETURN_ALT)` for a horizontal distance `d`
//! to home; the climb ends within NAV_MC_ALT_RAD of it; then it flies home at that height and
//! lands once within NAV_ACC_RAD of home ("RTL: land at destination"), descending at
//! MPC_LAND_SPEED. The commander's land detection and COM_DISARM_LAND do the rest.
//!
//! ## Why
//! In `sigint_midflight` the stream stopped 7.9 m from home at 2 m; PX4 logged "RTL: start
//! return at 498 (8 above destination)" and climbed to 7.45 m: the cone (45°) gives 7.9 m, far
//! below RTL_RETURN_ALT = 30 m.

use super::controller::Setpoint;
use nalgebra::Vector3;

/// RTL parameters (PX4 names; defaults are the values in the real flights' `px4.ulg`).
#[derive(Debug, Clone, PartialEq)]
pub struct RtlParams {
    /// RTL_RETURN_ALT: highest return height above home [m].
    pub return_alt_m: f64,
    /// RTL_CONE_ANG: half angle of the cone above home [deg] (0 = always RTL_RETURN_ALT).
    pub cone_half_angle_deg: f64,
    /// NAV_ACC_RAD: horizontal acceptance radius [m].
    pub nav_acc_rad_m: f64,
    /// NAV_MC_ALT_RAD: altitude acceptance radius [m].
    pub alt_acc_rad_m: f64,
    /// Horizontal speed of the return leg [m/s] (PX4 plans it with MPC_XY_CRUISE = 5 m/s and its
    /// jerk limits; over the 8 m of the real return it peaked at ~2.6 m/s).
    pub return_speed_mps: f64,
    /// Time constant of the altitude setpoint's approach to the return height [s] (PX4's
    /// jerk-limited auto trajectory; fitted: the real climb reached NAV_MC_ALT_RAD of 7.9 m
    /// 5.1 s after the failsafe and peaked at 7.44 m).
    pub climb_tau_s: f64,
    /// Fastest climb of the altitude setpoint [m/s] (real climb peaked at 2.06 m/s).
    pub climb_speed_mps: f64,
    /// MPC_LAND_CRWL: descent speed in the last `crawl_alt_m` above home [m/s].
    pub crawl_speed_mps: f64,
    /// MPC_LAND_ALT3: height above home below which the descent crawls [m].
    pub crawl_alt_m: f64,
}

impl Default for RtlParams {
    fn default() -> Self {
        Self {
            return_alt_m: 30.0,
            cone_half_angle_deg: 45.0,
            nav_acc_rad_m: 2.0,
            alt_acc_rad_m: 0.8,
            return_speed_mps: 2.6,
            climb_tau_s: 2.5,
            climb_speed_mps: 2.0,
            crawl_speed_mps: 0.3,
            crawl_alt_m: 1.0,
        }
    }
}

/// The return height above home [m] for a start `dist_m` from home at `height_m` above it.
pub fn return_height_m(p: &RtlParams, dist_m: f64, height_m: f64) -> f64 {
    let min_h = 2.0 * p.nav_acc_rad_m;
    let cone = if p.cone_half_angle_deg > 0.0 {
        let a = p.cone_half_angle_deg.clamp(1.0, 89.0).to_radians();
        (dist_m / a.tan()).clamp(min_h, p.return_alt_m.max(min_h))
    } else {
        p.return_alt_m
    };
    cone.max(height_m)
}

/// Phase of the return.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtlPhase {
    /// Climbing to the return height above the start.
    Climb,
    /// Flying home at the return height.
    Return,
    /// Descending over home.
    Land,
}

/// A return in progress.
#[derive(Debug, Clone, PartialEq)]
pub struct Rtl {
    phase: RtlPhase,
    home: Vector3<f64>,
    z_return: f64,
    carrot: Vector3<f64>,
    yaw: f64,
    height_m: f64,
}

/// One step of the altitude setpoint from `z` towards `target`: first order with `tau`, at
/// most `vmax` [m/s].
fn approach(z: f64, target: f64, tau: f64, vmax: f64, h: f64) -> f64 {
    let dz = (target - z) * (h / tau.max(h));
    let lim = vmax.max(0.1) * h;
    z + dz.clamp(-lim, lim)
}

impl Rtl {
    /// Starts a return from estimate `p` to `home` (NED) holding `yaw`.
    pub fn start(params: &RtlParams, home: Vector3<f64>, p: Vector3<f64>, yaw: f64) -> Self {
        let dist = (p - home).xy().norm();
        let height = return_height_m(params, dist, home.z - p.z);
        let phase = if dist <= params.nav_acc_rad_m {
            RtlPhase::Land
        } else {
            RtlPhase::Climb
        };
        Self {
            phase,
            home,
            z_return: home.z - height,
            carrot: p,
            yaw,
            height_m: height,
        }
    }

    /// Current phase.
    pub fn phase(&self) -> RtlPhase {
        self.phase
    }

    /// The return height above home chosen at the start [m].
    pub fn return_height_m(&self) -> f64 {
        self.height_m
    }

    /// Home (NED) [m].
    pub fn home(&self) -> Vector3<f64> {
        self.home
    }

    /// The setpoint for estimate `p` after a step of `h` seconds; advances the phase (returns the
    /// new phase when it changed).
    pub fn update(
        &mut self,
        params: &RtlParams,
        p: Vector3<f64>,
        land_speed_mps: f64,
        h: f64,
    ) -> (Setpoint, Option<RtlPhase>) {
        let before = self.phase;
        match self.phase {
            RtlPhase::Climb if (p.z - self.z_return).abs() <= params.alt_acc_rad_m => {
                self.phase = RtlPhase::Return;
            }
            RtlPhase::Return if (p - self.home).xy().norm() <= params.nav_acc_rad_m => {
                self.phase = RtlPhase::Land;
            }
            _ => {}
        }
        if matches!(self.phase, RtlPhase::Climb | RtlPhase::Return) {
            self.carrot.z = approach(
                self.carrot.z,
                self.z_return,
                params.climb_tau_s,
                params.climb_speed_mps,
                h,
            );
        }
        if self.phase == RtlPhase::Return {
            let to_home = (self.home - self.carrot).xy();
            let step = params.return_speed_mps.max(0.1) * h;
            let d = to_home.norm();
            if d > step {
                let s = to_home * (step / d);
                self.carrot.x += s.x;
                self.carrot.y += s.y;
            } else {
                self.carrot.x = self.home.x;
                self.carrot.y = self.home.y;
            }
        }
        let sp = match self.phase {
            RtlPhase::Climb | RtlPhase::Return => Setpoint {
                p_ned_m: [
                    Some(self.carrot.x),
                    Some(self.carrot.y),
                    Some(self.carrot.z),
                ],
                yaw_rad: Some(self.yaw),
                ..Setpoint::default()
            },
            RtlPhase::Land => Setpoint {
                p_ned_m: [Some(self.home.x), Some(self.home.y), None],
                v_ned_mps: [
                    None,
                    None,
                    Some(if self.home.z - p.z < params.crawl_alt_m {
                        params.crawl_speed_mps
                    } else {
                        land_speed_mps
                    }),
                ],
                yaw_rad: Some(self.yaw),
                ..Setpoint::default()
            },
        };
        (sp, (self.phase != before).then_some(self.phase))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cone_gives_the_real_return_height() {
        // sigint_midflight: 7.86 m from home at 2 m -> "8 above destination".
        let h = return_height_m(&RtlParams::default(), 7.86, 2.0);
        assert!((h - 7.86).abs() < 1e-9);
        // Close to home: at least 2 NAV_ACC_RAD; far: RTL_RETURN_ALT.
        assert_eq!(return_height_m(&RtlParams::default(), 1.0, 0.5), 4.0);
        assert_eq!(return_height_m(&RtlParams::default(), 100.0, 2.0), 30.0);
        // Higher than the cone already: keep the height.
        assert_eq!(return_height_m(&RtlParams::default(), 7.86, 12.0), 12.0);
    }
}
