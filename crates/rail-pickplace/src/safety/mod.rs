//! The arm [`SafetyModel`] for the simulated Panda (paper Sec. VI-B, issue 13): RAIL's head
//! plans and backup plans certified for the motion MuJoCo actually produces.
//!
//! **What is certified.** The policy's action is the desired joint positions for the next
//! 20 Hz steps. The simulator's controller ([`rail_mujoco::controller`]) does not follow those
//! knots exactly: between targets it tracks the cubic Hermite from the previous target (left
//! with the previous segment's end velocity) to the next, ending with the line's velocity
//! `(p_k - p_{k-1}) / dt`. That desired trajectory is known exactly from the targets, so the
//! model's state is the controller's reference, `(q_ref, qd_ref)` = the last target and the
//! cubic's velocity there ([`RefState`]; [`SafetyModel::predict`] is exact), and a plan is
//! verified as the knots `(p_k, (p_k - p_{k-1}) / dt)` with the acceleration bound each joint's
//! cubics actually reach (`4 |v_k - v_{k-1}| / dt`, [`cubic_peak_acc`]): the cubic is one of
//! the trajectories the verifier encloses. The simulated joints then differ from the cubic by
//! the tracking error, which the buffer below covers.
//!
//! **The tracking buffer** (measured, see [`buffer`]): plans whose cubics stay within
//! [`buffer::ACCEL_FRACTION`] of the Panda's acceleration limits are admitted (others are
//! refused as `Limit`); every link box is inflated by [`buffer::MARGIN`] times the largest
//! Cartesian displacement of its corners measured between the simulated and the desired
//! configuration, plus [`buffer::EXTRA`]; joint position limits shrink by the margin times the
//! measured joint error, speed limits by the margin times the velocity error, and speeds are
//! capped at [`buffer::SPEED_CAP`] (the range the errors were measured over).
//!
//! **Phases** (paper Sec. VI-B, the monitor's rules): the robot (arm, hand, fingers at any
//! opening) must clear every obstacle box (bin floors and walls, clutter, the floor). While
//! the can is not held, only the gripper-can pair is ignored (reaching and picking): the can,
//! at its current pose ([`ArmSafety::set_free_can`]), is an obstacle to links 1-7. Once grasped
//! ([`ArmSafety::hold_can`]), the can joins the forward occupancy as a box fixed to the hand
//! (its pose at the grasp, inflated by the margin times its measured Cartesian error plus its
//! measured slip in the hand) and must clear
//! every obstacle except its support in the phase: bin 1's floor while picking, bin 2's floor
//! while placing (two scenes: the robot against all boxes, the can against all but that floor).
//!
//! **Backups**: rail-plan's ARMTD on the buffered robot (with the can when held), its family's
//! acceleration a quarter of the admitted cubic peak (a cubic through constant-acceleration
//! samples peaks at 4 times it); every backup is re-verified here in the executed (cubic) form,
//! with one more knot repeating its last target so that the reference ends at rest; if the
//! NLP's plan fails that, the braking plan is tried; else there is none.
//!
//! Not covered (say "may collide" by never certifying, or not checked at all): self-collision
//! and contact of the held can with the arm are not modelled by rail-robot's verifier (the
//! monitor counts them); the gripper (hand and fingers) may touch the free can, as the paper
//! allows, so it may push it: where the can goes then is not certified (the monitor counts
//! the can touching clutter or a wall); the
//! closed fingers pressed down onto the can while picking (an allowed contact) hold the arm back
//! by the pressed depth, far beyond the buffer (measured 45 mrad on joint 2 for 3.4 cm), so a
//! policy that presses on the can leaves the measured envelope.

use rail_filter::{Refusal, SafetyModel};
use rail_mujoco::ObstacleBox;
use rail_plan::arm::{ArmPlanner, ArmPlannerConfig, ArmTarget};
use rail_robot::{HeadPlan, HeadPlanVerifier, LinkBox, Pose, Scene, VerifierConfig};
use std::time::Instant;

pub mod buffer;
mod can;
#[cfg(test)]
mod tests;

pub use crate::push::{box_corners, PushRule};
pub use buffer::{admitted_accel, buffered_open_robot, buffered_robot, cubic_peak_acc, CAN_SLIP};
use can::FreeCan;
pub use can::{CanGrasp, Support};

/// Control period of the policy (20 Hz).
pub const DT: f64 = 0.05;

/// Fingers at least this open (each, m), commanded at least [`OPEN_COMMAND`]: the open
/// gripper's two finger boxes hold them (they hold every opening from
/// [`rail_robot::robosuite_panda::OPEN_FINGERS_FROM`], 1 mm less, for the finger controller's
/// overshoot).
pub const OPEN_FINGERS: f64 = 0.036;
/// The least gripper command under which the fingers count as staying open.
pub const OPEN_COMMAND: f64 = 0.037;

/// The controller's reference: the last target and the cubic's velocity there.
#[derive(Clone, Debug, PartialEq)]
pub struct RefState {
    pub q: [f64; 7],
    pub qd: [f64; 7],
}

impl RefState {
    /// At rest on `q` (after a reset or `World::set_configuration`).
    pub fn at_rest(q: [f64; 7]) -> RefState {
        RefState { q, qd: [0.0; 7] }
    }
    /// The reference after the controller goes to `target`.
    pub fn after(&self, target: &[f64; 7]) -> RefState {
        RefState {
            q: *target,
            qd: std::array::from_fn(|j| (target[j] - self.q[j]) / DT),
        }
    }
}

/// A desired arm configuration for one 20 Hz step.
pub type Target = [f64; 7];

/// Bad set-up of the model; names the field.
#[derive(Debug, thiserror::Error)]
#[error("{field}: {message}")]
pub struct SafetyError {
    pub field: String,
    pub message: String,
}

fn err(field: impl Into<String>, message: impl Into<String>) -> SafetyError {
    SafetyError {
        field: field.into(),
        message: message.into(),
    }
}

/// A verifier on `scene`, the model's configuration checked.
fn verifier(scene: Scene, cfg: VerifierConfig) -> Result<HeadPlanVerifier, SafetyError> {
    HeadPlanVerifier::new(scene, cfg).map_err(|e| err("verifier", e.to_string()))
}

fn boxes(obstacles: &[ObstacleBox]) -> Result<Vec<LinkBox>, SafetyError> {
    obstacles
        .iter()
        .enumerate()
        .map(|(i, o)| {
            LinkBox::from_quaternion(o.center.into(), o.half_extents.into(), o.rotation)
                .map_err(|e| err(format!("obstacles[{i}] ({})", o.name), e.reason))
        })
        .collect()
}

/// Planner and verifier calls, for reports.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SafetyTelemetry {
    pub backup_calls: usize,
    /// Backups whose NLP plan passed the executed-form check.
    pub nlp_backups: usize,
    pub braking_backups: usize,
    pub no_backup: usize,
    /// Wall time per backup call (us).
    pub backup_us: Vec<u64>,
    /// Why the last call found no backup: the refusal of its last candidate plan.
    pub last_backup_failure: Option<String>,
}

/// The arm safety model of the pick-and-place task (see the module documentation).
#[derive(Clone)]
pub struct ArmSafety {
    base: [f64; 3],
    obstacles: Vec<ObstacleBox>,
    /// The buffered robot against every obstacle (its scene is the planner's while the can is
    /// not held).
    robot: HeadPlanVerifier,
    /// The same with the fingers open.
    robot_open: HeadPlanVerifier,
    /// The can against every obstacle but its support, while held.
    held_can: Option<HeadPlanVerifier>,
    /// Links 1-7 against the can where it stands, while not held.
    arm_vs_free_can: Option<HeadPlanVerifier>,
    /// The free can the gripper may push (see [`ArmSafety::set_free_can`]).
    free_can: Option<FreeCan>,
    held: Option<(CanGrasp, Support)>,
    planner: ArmPlanner,
    planner_cfg: ArmPlannerConfig,
    verifier: VerifierConfig,
    pub telemetry: SafetyTelemetry,
    /// The fingers stay open (each at least [`OPEN_FINGERS`]) through the plans verified next:
    /// set by the caller before each filter call; the open gripper's two finger boxes are
    /// then used instead of the box over the whole travel.
    pub fingers_open: bool,
    /// What a backup asked for with no reference plan heads towards (the filter sets up a new
    /// backup with none once the robot has stopped): the policy's latest wish, set by the
    /// caller; `None`: stop.
    pub reference_hint: Option<Target>,
}

impl ArmSafety {
    /// The model for a world whose robot base is at `base` among `obstacles` (the simulator's
    /// boxes, `World::obstacles`), ARMTD planning `plan_steps` steps before braking.
    pub fn new(base: [f64; 3], obstacles: Vec<ObstacleBox>, plan_steps: usize) -> Result<ArmSafety, SafetyError> {
        if let Some(k) = base.iter().position(|x| !x.is_finite()) {
            return Err(err(format!("base[{k}]"), "must be a finite number"));
        }
        if plan_steps == 0 {
            return Err(err("plan_steps", "must be at least 1"));
        }
        let verifier_cfg = VerifierConfig {
            stop_at_first: true,
            ..VerifierConfig::default()
        };
        let planner_cfg = ArmPlannerConfig {
            dt: DT,
            plan_steps,
            // 0.9: a plan at the family's bound must not hit the admitted peak after rounding.
            accel_bound: Some(admitted_accel().iter().map(|a| 0.9 * a / 4.0).collect()),
            verifier: verifier_cfg,
            ..ArmPlannerConfig::default()
        };
        let base_pose = Pose::from_wxyz([1.0, 0.0, 0.0, 0.0], base).map_err(|e| err("base", e.to_string()))?;
        let robot = verifier(
            Scene {
                robot: buffered_robot(),
                base: base_pose,
                obstacles: boxes(&obstacles)?,
            },
            verifier_cfg,
        )?;
        let robot_open = verifier(
            Scene {
                robot: buffered_open_robot(),
                ..(**robot.scene()).clone()
            },
            verifier_cfg,
        )?;
        let planner =
            ArmPlanner::new(robot.scene().clone(), planner_cfg.clone()).map_err(|e| err(e.field.clone(), e.msg))?;
        Ok(ArmSafety {
            base,
            obstacles,
            robot,
            robot_open,
            fingers_open: false,
            held_can: None,
            arm_vs_free_can: None,
            free_can: None,
            held: None,
            planner,
            planner_cfg,
            verifier: verifier_cfg,
            telemetry: SafetyTelemetry::default(),
            reference_hint: None,
        })
    }

    pub fn obstacles(&self) -> &[ObstacleBox] {
        &self.obstacles
    }

    pub fn base(&self) -> [f64; 3] {
        self.base
    }

    pub fn held(&self) -> Option<&(CanGrasp, Support)> {
        self.held.as_ref()
    }

    /// The executed form of `targets` from `s`: knots `(p_k, (p_k - p_{k-1}) / dt)` and each
    /// joint's peak cubic acceleration, or why not admitted.
    // Rule 5: the admission test is a negated comparison so that a NaN is refused.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub fn executed_plan(&self, s: &RefState, targets: &[Target]) -> Result<HeadPlan, Refusal> {
        if targets.is_empty() {
            return Err(Refusal::invalid("empty plan"));
        }
        let admitted = admitted_accel();
        let mut q = vec![s.q.to_vec()];
        let mut qd = vec![s.qd.to_vec()];
        let mut peak = [0.0f64; 7];
        let mut r = s.clone();
        for (k, p) in targets.iter().enumerate() {
            if let Some(j) = p.iter().position(|x| !x.is_finite()) {
                return Err(Refusal::invalid(format!("target {k} joint {j} is not finite")));
            }
            for j in 0..7 {
                let a = cubic_peak_acc(r.q[j], r.qd[j], p[j]);
                // Rounding: the cubic's peak computed in f64, pushed up by far more than its error.
                let a = a * (1.0 + 1e-9) + 1e-9;
                if !(a <= admitted[j]) {
                    return Err(Refusal::limit(
                        k,
                        format!(
                            "joint {}: the controller's cubic accelerates at {a:.3} rad/s^2, beyond the {:.3} the tracking buffer was measured for",
                            j + 1,
                            admitted[j]
                        ),
                    ));
                }
                peak[j] = peak[j].max(a);
            }
            r = r.after(p);
            q.push(r.q.to_vec());
            qd.push(r.qd.to_vec());
        }
        HeadPlan::new(DT, q, qd, peak.iter().map(|a| a.max(1e-6)).collect())
            .map_err(|e| Refusal::invalid(format!("executed plan: {e}")))
    }

    fn check(&self, verifier: &HeadPlanVerifier, plan: &HeadPlan, what: &str) -> Result<(), Refusal> {
        let v = verifier.verify(plan);
        if v.safe {
            return Ok(());
        }
        let names = |i: usize| self.scene_obstacle_name(verifier, i);
        let mut r = rail_arm::model::refusal_of(&v, names);
        r.detail = format!("{what}: {}", r.detail);
        Err(r)
    }

    fn scene_obstacle_name(&self, verifier: &HeadPlanVerifier, i: usize) -> String {
        if self.arm_vs_free_can.as_ref().is_some_and(|f| std::ptr::eq(verifier, f)) {
            return "can".into();
        }
        // The can's scene leaves out the support: its obstacle i is the i-th of the others.
        let support = if std::ptr::eq(verifier, &self.robot) || std::ptr::eq(verifier, &self.robot_open) {
            None
        } else {
            self.held.as_ref().map(|h| h.1.geom())
        };
        self.obstacles
            .iter()
            .filter(|o| Some(o.name.as_str()) != support)
            .nth(i)
            .map_or_else(|| format!("obstacle {i}"), |o| o.name.clone())
    }

    /// Is executing `targets` from `s` safe in the simulator (within the buffer)?
    pub fn verify_targets(&self, s: &RefState, targets: &[Target]) -> Result<(), Refusal> {
        let plan = self.executed_plan(s, targets)?;
        let robot = if self.fingers_open {
            &self.robot_open
        } else {
            &self.robot
        };
        self.check(robot, &plan, "robot")?;
        if let Some(cs) = &self.held_can {
            self.check(cs, &plan, "held can")?;
        }
        if let Some(fs) = &self.arm_vs_free_can {
            self.check(fs, &plan, "arm")?;
        }
        self.check_push(&plan)
    }

    /// A certified backup from `s` towards `target` (or braking), as targets ending at rest.
    pub fn backup_towards(&mut self, s: &RefState, target: &ArmTarget) -> Option<Vec<Target>> {
        let t0 = Instant::now();
        self.telemetry.backup_calls += 1;
        let mut found = None;
        for (attempt, t) in [target.clone(), ArmTarget::Stop].iter().enumerate() {
            if attempt == 1 && *target == ArmTarget::Stop {
                break;
            }
            let out = match self.planner.plan(&s.q, &s.qd, t) {
                Ok(out) => out,
                Err(e) => {
                    self.telemetry.last_backup_failure = Some(format!("planner: {e}"));
                    continue;
                }
            };
            let Some(b) = out.backup else {
                // Why braking at once failed, in this model's scenes (the planner's plan scene
                // is the union of them).
                let why = match self.planner.braking_plan(&s.q, &s.qd) {
                    None => Some("its knots overflow".to_string()),
                    Some(brake) => self
                        .check(&self.robot, &brake, "robot")
                        .and_then(|_| {
                            self.held_can
                                .as_ref()
                                .map_or(Ok(()), |c| self.check(c, &brake, "held can"))
                        })
                        .err()
                        .map(|r| r.to_string()),
                }
                .unwrap_or_else(|| "certified here, not in the planner's scene".to_string());
                self.telemetry.last_backup_failure = Some(format!("braking at once refused: {why}"));
                continue;
            };
            let mut targets: Vec<Target> = b
                .plan
                .q()
                .iter()
                .skip(1)
                .map(|q| std::array::from_fn(|j| q[j]))
                .collect();
            let Some(last) = targets.last().copied() else {
                continue;
            };
            targets.push(last);
            let checked = self.verify_targets(s, &targets);
            if let Err(r) = &checked {
                self.telemetry.last_backup_failure =
                    Some(format!("{} plan: {r}", if b.braking { "braking" } else { "NLP" }));
            }
            if checked.is_ok() {
                if b.braking {
                    self.telemetry.braking_backups += 1;
                } else {
                    self.telemetry.nlp_backups += 1;
                }
                found = Some(targets);
                break;
            }
        }
        if found.is_none() {
            self.telemetry.no_backup += 1;
        }
        self.telemetry.backup_us.push(t0.elapsed().as_micros() as u64);
        found
    }
}

impl SafetyModel for ArmSafety {
    type State = RefState;
    type Action = Target;

    fn predict(&self, s: &RefState, actions: &[Target]) -> Vec<RefState> {
        let mut r = s.clone();
        actions
            .iter()
            .map(|a| {
                r = r.after(a);
                r.clone()
            })
            .collect()
    }

    fn verify_head(&self, s: &RefState, head: &[Target]) -> Result<(), Refusal> {
        self.verify_targets(s, head)
    }

    fn backup(&mut self, s: &RefState, reference: &[Target]) -> Option<Vec<Target>> {
        let steps = self.planner_cfg.plan_steps;
        let target = match (reference.get(steps - 1).or(reference.last()), &self.reference_hint) {
            (Some(r), _) | (None, Some(r)) => ArmTarget::Reference(r.to_vec()),
            (None, None) => ArmTarget::Stop,
        };
        self.backup_towards(s, &target)
    }

    fn rest_action(&self, s: &RefState) -> Target {
        s.q
    }

    fn is_stopped(&self, s: &RefState) -> bool {
        s.qd.iter().all(|v| *v == 0.0)
    }
}
