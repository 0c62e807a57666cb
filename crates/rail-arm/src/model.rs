//! The arm's safety model for the RAIL filter.

use rail_filter::{Refusal, SafetyModel};
use rail_plan::arm::{ArmPlanner, ArmTarget};
use rail_robot::{HeadPlan, RobotError, Verdict, ViolationKind};
use std::time::Instant;

/// Joint positions and velocities.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmState {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
}

/// The desired joint positions and velocities one `dt` after the previous action: a knot
/// of a plan. A plan is a sequence of actions at the policy's `dt`.
pub type ArmAction = ArmState;

/// Planner calls, for the report.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlannerTelemetry {
    pub calls: usize,
    pub found: usize,
    /// Calls in which the NLP's plan (not braking) was returned.
    pub nlp_plans: usize,
    /// Whole planner call (us), per call.
    pub plan_us: Vec<u64>,
}

/// State `(q, qd)`; `predict` = perfect tracking; `verify_head` = rail-robot's verifier;
/// `backup` = ARMTD towards the policy's configuration at `t_p` (else the goal, else stop).
pub struct ArmModel {
    pub planner: ArmPlanner,
    /// Used when no reference is given (the filter's first backup, or after a stop).
    pub goal: Option<Vec<f64>>,
    pub telemetry: PlannerTelemetry,
}

impl ArmModel {
    pub fn new(planner: ArmPlanner, goal: Option<Vec<f64>>) -> Self {
        ArmModel {
            planner,
            goal,
            telemetry: PlannerTelemetry::default(),
        }
    }

    pub fn dt(&self) -> f64 {
        self.planner.family().dt
    }

    /// The head plan from `s` through `head`, in the verifier's knot format; an error names
    /// the first invalid value (a NaN from the policy, a row of the wrong length).
    pub fn head_plan(&self, s: &ArmState, head: &[ArmAction]) -> Result<HeadPlan, RobotError> {
        let mut q = Vec::with_capacity(head.len() + 1);
        let mut qd = Vec::with_capacity(head.len() + 1);
        q.push(s.q.clone());
        qd.push(s.qd.clone());
        for a in head {
            q.push(a.q.clone());
            qd.push(a.qd.clone());
        }
        let n = self.planner.scene().robot.n_joints;
        HeadPlan::for_robot(self.dt(), q, qd, self.planner.family().accel_bound.clone(), n)
    }

    /// A backup plan towards `target`, as actions (knots after the first).
    pub fn plan_towards(&mut self, s: &ArmState, target: &ArmTarget) -> Option<Vec<ArmAction>> {
        let t0 = Instant::now();
        let out = self.planner.plan(&s.q, &s.qd, target).ok()?;
        self.telemetry.calls += 1;
        self.telemetry.plan_us.push(t0.elapsed().as_micros() as u64);
        let b = out.backup?;
        self.telemetry.found += 1;
        self.telemetry.nlp_plans += usize::from(!b.braking);
        let (_, q, qd, _) = b.plan.into_parts();
        Some(
            q.into_iter()
                .zip(qd)
                .skip(1)
                .map(|(q, qd)| ArmState { q, qd })
                .collect(),
        )
    }
}

/// The first reason of an unsafe `verdict`, in plan order: a limit or a collision, whichever
/// comes first; `obstacle` names obstacle `i` in the detail. Shared with the pick-and-place
/// model (rail-pickplace).
pub fn refusal_of(verdict: &Verdict, obstacle: impl Fn(usize) -> String) -> Refusal {
    let limit = verdict.violations.iter().min_by_key(|v| v.step);
    let conflict = verdict.conflicts.iter().min_by_key(|c| c.step);
    match (limit, conflict) {
        (Some(v), c) if c.is_none_or(|c| v.step <= c.step) => {
            let what = format!("joint {}: {}", v.joint, v.kind.as_str());
            match v.kind {
                ViolationKind::InvalidPlan | ViolationKind::InfeasibleKnots => Refusal {
                    step: Some(v.step),
                    ..Refusal::invalid(what)
                },
                ViolationKind::Position | ViolationKind::Velocity => Refusal::limit(v.step, what),
            }
        }
        (_, Some(c)) => Refusal::collision(
            c.step,
            format!("link {} may touch obstacle {}", c.link, obstacle(c.obstacle)),
        ),
        // Unsafe with no reason given cannot happen; refuse all the same.
        (_, None) => Refusal::invalid("the verifier refused the plan"),
    }
}

impl SafetyModel for ArmModel {
    type State = ArmState;
    type Action = ArmAction;

    fn predict(&self, _s: &ArmState, actions: &[ArmAction]) -> Vec<ArmState> {
        actions.to_vec()
    }

    fn verify_head(&self, s: &ArmState, head: &[ArmAction]) -> Result<(), Refusal> {
        if head.is_empty() {
            return Err(Refusal::invalid("empty head plan"));
        }
        let plan = self.head_plan(s, head).map_err(|e| Refusal::invalid(e.to_string()))?;
        // The same checker as the planner's (`certified`), asked for its reasons.
        let verdict = self.planner.verifier().verify(&plan);
        if verdict.safe {
            return Ok(());
        }
        Err(refusal_of(&verdict, |i| format!("{i}")))
    }

    fn backup(&mut self, s: &ArmState, reference: &[ArmAction]) -> Option<Vec<ArmAction>> {
        let steps = self.planner.family().plan_steps;
        let target = match (reference.get(steps - 1).or(reference.last()), &self.goal) {
            (Some(r), _) => ArmTarget::Reference(r.q.clone()),
            (None, Some(g)) => ArmTarget::Goal(g.clone()),
            (None, None) => ArmTarget::Stop,
        };
        self.plan_towards(s, &target)
    }

    fn rest_action(&self, s: &ArmState) -> ArmAction {
        ArmState {
            q: s.q.clone(),
            qd: vec![0.0; s.qd.len()],
        }
    }

    fn is_stopped(&self, s: &ArmState) -> bool {
        s.qd.iter().all(|v| *v == 0.0)
    }
}
