//! The mission layer: take off to a set altitude above the start, follow the reference, hover at
//! its end, land — as a small pure state machine over facts the executive hands in.
//!
//! ## Phases
//! | phase | flies | leaves when | to |
//! | --- | --- | --- | --- |
//! | `WaitingOffboard` | hold at the current position (the OFFBOARD prestream) | OFFBOARD active and armed | `Takeoff` |
//! | `Takeoff` | a straight vertical line to `takeoff_altitude_m` above the start | the line is done and the vehicle within `arrive_tolerance_m` of its top | `Follow` |
//! | `Follow` | the planner's receding-horizon trajectory along the reference (hold until one arrives) | the vehicle is within `arrive_tolerance_m` of the reference's end and the trajectory is done | `HoverAtEnd` |
//! | `HoverAtEnd` | hold at the reference's end | a newer reference arrives / `hover_at_end_s` passed with `land_at_end` | `Follow` / `Landing` |
//! | `Landing` | a vertical line down to the start altitude; the land command is sent once | the vehicle reports landed or disarmed | `Landed` |
//! | any airborne phase | | a land request | `Landing` |
//! | any phase after `WaitingOffboard` but `Landing`/`Landed` | | OFFBOARD lost (the pilot or PX4 took over) | `Stopped` |

/// Where the mission is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Phase {
    /// Streaming hold setpoints, waiting for OFFBOARD and arming.
    #[default]
    WaitingOffboard,
    /// Climbing to the take-off altitude.
    Takeoff,
    /// Following the reference.
    Follow,
    /// At the reference's end, holding.
    HoverAtEnd,
    /// Landing (land command sent).
    Landing,
    /// On the ground after landing.
    Landed,
    /// OFFBOARD was lost: no longer commanding.
    Stopped,
}

impl Phase {
    /// Short lower-case name (status, logs).
    pub fn name(self) -> &'static str {
        match self {
            Phase::WaitingOffboard => "waiting_offboard",
            Phase::Takeoff => "takeoff",
            Phase::Follow => "follow",
            Phase::HoverAtEnd => "hover_at_end",
            Phase::Landing => "landing",
            Phase::Landed => "landed",
            Phase::Stopped => "stopped",
        }
    }

    /// Whether the mission has ended (landed or stopped).
    pub fn is_final(self) -> bool {
        matches!(self, Phase::Landed | Phase::Stopped)
    }
}

/// The geofence's floor when `failsafe.fence_min_altitude_m` is absent: 0.5 m above the start
/// position (the take-off point, on the ground), m.
pub const DEFAULT_FENCE_MIN_ALTITUDE_M: f64 = 0.5;

/// Mission parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionParams {
    /// Take-off altitude above the start position, m.
    pub takeoff_altitude_m: f64,
    /// Climb and descent speed, m/s.
    pub vertical_speed_mps: f64,
    /// Distance at which a target counts as reached, m.
    pub arrive_tolerance_m: f64,
    /// Hover at the reference's end this long before landing (with `land_at_end`), s.
    pub hover_at_end_s: f64,
    /// Land when the reference is done (the `sim` mission); otherwise hover until told.
    pub land_at_end: bool,
    /// Geofence: highest point of a reference above the start position, m
    /// (`failsafe.fence_max_altitude_m`; infinite: none).
    pub fence_max_altitude_m: f64,
    /// Geofence: lowest point of a reference above the start position, m
    /// (`failsafe.fence_min_altitude_m`, default [`DEFAULT_FENCE_MIN_ALTITUDE_M`]; minus
    /// infinity: none). The landing is not a reference and is not cut by it.
    pub fence_min_altitude_m: f64,
    /// Geofence: farthest horizontal distance of a reference point from the start position, m
    /// (`failsafe.fence_radius_m`; infinite: none).
    pub fence_radius_m: f64,
}

impl Default for MissionParams {
    fn default() -> Self {
        MissionParams {
            takeoff_altitude_m: 2.0,
            vertical_speed_mps: 1.0,
            arrive_tolerance_m: 0.3,
            hover_at_end_s: 2.0,
            land_at_end: true,
            fence_max_altitude_m: f64::INFINITY,
            fence_min_altitude_m: DEFAULT_FENCE_MIN_ALTITUDE_M,
            fence_radius_m: f64::INFINITY,
        }
    }
}

/// What the mission sees this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionFacts {
    /// Tick time, ns.
    pub now_ns: u64,
    /// OFFBOARD is the active mode.
    pub offboard_active: bool,
    /// The vehicle is armed.
    pub armed: bool,
    /// The vehicle reports being on the ground.
    pub landed: bool,
    /// The active mission trajectory (take-off line, planned trajectory) has run its course.
    pub trajectory_done: bool,
    /// Distance from the vehicle to the current phase's target (take-off top, reference end), m;
    /// `None` when there is none.
    pub distance_to_target_m: Option<f64>,
    /// A reference newer than the one the hover began with has arrived.
    pub new_reference: bool,
    /// Land has been requested (operator, control interface).
    pub land_requested: bool,
}

/// The mission state machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mission {
    params: MissionParams,
    phase: Phase,
    entered_ns: u64,
}

impl Mission {
    /// A mission waiting for OFFBOARD.
    pub fn new(params: MissionParams) -> Mission {
        Mission {
            params,
            phase: Phase::WaitingOffboard,
            entered_ns: 0,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &MissionParams {
        &self.params
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// When the current phase began, ns.
    pub fn entered_ns(&self) -> u64 {
        self.entered_ns
    }

    /// OFFBOARD is gone while commanding is frozen (a failsafe that stops setpoints): the
    /// mission ends in `Stopped` if it was airborne; returns whether it changed.
    pub fn stop_if_offboard_lost(&mut self, f: &MissionFacts) -> bool {
        let airborne = matches!(
            self.phase,
            Phase::Takeoff | Phase::Follow | Phase::HoverAtEnd
        );
        if airborne && !f.offboard_active {
            self.phase = Phase::Stopped;
            self.entered_ns = f.now_ns;
            true
        } else {
            false
        }
    }

    /// Applies one tick's facts; returns `Some(new phase)` on a transition.
    pub fn update(&mut self, f: &MissionFacts) -> Option<Phase> {
        let reached = |tol: f64| f.distance_to_target_m.is_some_and(|d| d <= tol);
        let airborne = matches!(
            self.phase,
            Phase::Takeoff | Phase::Follow | Phase::HoverAtEnd
        );
        let next = if airborne && !f.offboard_active {
            Some(Phase::Stopped)
        } else if airborne && f.land_requested {
            Some(Phase::Landing)
        } else {
            match self.phase {
                Phase::WaitingOffboard if f.offboard_active && f.armed => Some(Phase::Takeoff),
                Phase::WaitingOffboard if f.land_requested => Some(Phase::Landed),
                Phase::Takeoff if f.trajectory_done && reached(self.params.arrive_tolerance_m) => {
                    Some(Phase::Follow)
                }
                Phase::Follow if f.trajectory_done && reached(self.params.arrive_tolerance_m) => {
                    Some(Phase::HoverAtEnd)
                }
                Phase::HoverAtEnd if f.new_reference => Some(Phase::Follow),
                Phase::HoverAtEnd
                    if self.params.land_at_end
                        && f.now_ns.saturating_sub(self.entered_ns) as f64 * 1e-9
                            >= self.params.hover_at_end_s =>
                {
                    Some(Phase::Landing)
                }
                Phase::Landing if f.landed || !f.armed => Some(Phase::Landed),
                _ => None,
            }
        };
        if let Some(p) = next {
            self.phase = p;
            self.entered_ns = f.now_ns;
        }
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts(now_ns: u64) -> MissionFacts {
        MissionFacts {
            now_ns,
            offboard_active: true,
            armed: true,
            landed: false,
            trajectory_done: false,
            distance_to_target_m: None,
            new_reference: false,
            land_requested: false,
        }
    }

    #[test]
    fn takeoff_follow_hover_land_in_order() {
        let mut m = Mission::new(MissionParams::default());
        let mut f = facts(0);
        f.offboard_active = false;
        assert_eq!(m.update(&f), None);
        f.offboard_active = true;
        assert_eq!(m.update(&f), Some(Phase::Takeoff));
        f.trajectory_done = true;
        f.distance_to_target_m = Some(1.0);
        assert_eq!(m.update(&f), None, "not at the top yet");
        f.distance_to_target_m = Some(0.1);
        assert_eq!(m.update(&f), Some(Phase::Follow));
        f.now_ns = 1_000_000_000;
        assert_eq!(m.update(&f), Some(Phase::HoverAtEnd));
        f.now_ns = 2_000_000_000;
        assert_eq!(m.update(&f), None, "hovers 2 s");
        f.now_ns = 3_000_000_000;
        assert_eq!(m.update(&f), Some(Phase::Landing));
        f.offboard_active = false; // PX4 switched to AUTO.LAND: not a loss
        assert_eq!(m.update(&f), None);
        f.landed = true;
        assert_eq!(m.update(&f), Some(Phase::Landed));
        assert!(m.phase().is_final());
    }

    #[test]
    fn offboard_loss_stops_and_land_request_lands() {
        let mut m = Mission::new(MissionParams::default());
        let mut f = facts(0);
        m.update(&f);
        f.offboard_active = false;
        assert_eq!(m.update(&f), Some(Phase::Stopped));
        let mut m = Mission::new(MissionParams::default());
        let mut f = facts(0);
        m.update(&f);
        f.land_requested = true;
        assert_eq!(m.update(&f), Some(Phase::Landing));
    }

    #[test]
    fn a_new_reference_resumes_following() {
        let mut m = Mission::new(MissionParams {
            land_at_end: false,
            ..MissionParams::default()
        });
        let mut f = facts(0);
        m.update(&f);
        f.trajectory_done = true;
        f.distance_to_target_m = Some(0.0);
        m.update(&f);
        m.update(&f);
        assert_eq!(m.phase(), Phase::HoverAtEnd);
        f.now_ns = 100_000_000_000;
        assert_eq!(m.update(&f), None, "no landing without land_at_end");
        f.new_reference = true;
        assert_eq!(m.update(&f), Some(Phase::Follow));
    }
}
