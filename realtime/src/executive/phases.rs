//! The executive's mission-phase entries and its replan, split from `mod.rs` for size.

use super::backend::{PlanBackend, PlanResult, StartState};
use super::motion::{LineMotion, Motion};
use super::{Active, ClockDeadline, Executive, ReplanReport, VehicleSnapshot};
use crate::failsafe::PlannerStatus;
use crate::mission::Phase;
use planner::{Deadline, DistanceField, Vec3};

impl<B: PlanBackend> Executive<B> {
    pub(super) fn enter_phase(
        &mut self,
        phase: Phase,
        state: Option<&VehicleSnapshot>,
        now_ns: u64,
    ) {
        let v = self
            .params
            .mission
            .vertical_speed_mps
            .min(self.params.v_max_mps);
        match phase {
            Phase::Takeoff => {
                let Some(s) = state else { return };
                self.start_p_enu_m = Some(s.p_enu_m);
                self.yaw_enu_rad = s.yaw_enu_rad;
                let top = s.p_enu_m + Vec3::new(0.0, 0.0, self.params.mission.takeoff_altitude_m);
                let line =
                    LineMotion::new(s.p_enu_m, top, v, self.params.a_max_mps2, s.yaw_enu_rad);
                self.set_motion(Motion::Line(line), now_ns);
            }
            Phase::Follow => {
                // hold until the first replan swaps in a trajectory
                self.hold_here(state, now_ns);
                self.reference_new = self.reference_received_ns.is_some();
            }
            Phase::HoverAtEnd => {
                self.reference_seq_at_hover = self.reference.seq;
                let end = self.reference.end_enu_m();
                let from = self.last_setpoint.map(|s| s.p_enu_m).unwrap_or(end);
                let line = LineMotion::new(from, end, v, self.params.a_max_mps2, self.yaw_enu_rad);
                self.set_motion(Motion::Line(line), now_ns);
            }
            Phase::Landing => {
                let from = self
                    .last_setpoint
                    .map(|s| s.p_enu_m)
                    .or(state.map(|s| s.p_enu_m));
                if let Some(from) = from {
                    let z = self.start_p_enu_m.map_or(from.z - 10.0, |p| p.z);
                    let to = Vec3::new(from.x, from.y, z);
                    let line =
                        LineMotion::new(from, to, v, self.params.a_max_mps2, self.yaw_enu_rad);
                    self.set_motion(Motion::Line(line), now_ns);
                }
            }
            Phase::WaitingOffboard | Phase::Landed | Phase::Stopped => {}
        }
    }

    pub(super) fn replan<F: DistanceField>(
        &mut self,
        now_ns: u64,
        state: Option<&VehicleSnapshot>,
        field: &F,
    ) -> ReplanReport {
        self.counters.replans += 1;
        self.reference_new = false;
        let sampled = self.sample_active(now_ns);
        let start = match (sampled, state) {
            (Some(s), Some(m)) if (s.p_enu_m - m.p_enu_m).norm() <= self.params.track_reset_m => {
                StartState {
                    p_enu_m: s.p_enu_m,
                    v_enu_mps: s.v_enu_mps,
                    a_enu_mps2: s.a_enu_mps2,
                }
            }
            (_, Some(m)) => StartState {
                p_enu_m: m.p_enu_m,
                v_enu_mps: m.v_enu_mps,
                a_enu_mps2: Vec3::zeros(),
            },
            (Some(s), None) => StartState {
                p_enu_m: s.p_enu_m,
                v_enu_mps: s.v_enu_mps,
                a_enu_mps2: s.a_enu_mps2,
            },
            (None, None) => StartState {
                p_enu_m: Vec3::zeros(),
                v_enu_mps: Vec3::zeros(),
                a_enu_mps2: Vec3::zeros(),
            },
        };
        let t_start = self.clock.now_ns();
        let result = {
            let mut deadline =
                ClockDeadline::new(&*self.clock, t_start, self.params.replan_budget_ns);
            let r = self.backend.plan(
                &start,
                self.reference.points(),
                field,
                &mut deadline,
                &mut self.scratch_traj,
            );
            // a plan that finished after the budget is a miss even if the backend accepted it
            if r == PlanResult::Accepted && deadline.expired() {
                PlanResult::OverBudget
            } else {
                r
            }
        };
        let duration_ns = self.clock.now_ns().saturating_sub(t_start);
        match result {
            PlanResult::Accepted => {
                std::mem::swap(&mut self.active_traj, &mut self.scratch_traj);
                self.active = Some(Active::Planned { t0_ns: now_ns });
                self.counters.replans_accepted += 1;
                self.planner_status = PlannerStatus::Ok;
                self.last_plan_ok_ns = Some(now_ns);
            }
            PlanResult::OverBudget => {
                self.counters.deadline_misses += 1;
                self.planner_status = PlannerStatus::BudgetMissed;
            }
            PlanResult::Failed => {
                self.counters.replans_failed += 1;
                self.planner_status = PlannerStatus::Failed;
            }
        }
        ReplanReport {
            result,
            duration_ns,
            reference_seq: self.reference.seq,
        }
    }
}
