//! The can in the model's phases (paper Sec. VI-B): held as a box fixed to the hand, or free
//! on its support as an obstacle to links 1-7 that the gripper may push.

use super::buffer::{self, buffered_open_robot, buffered_robot, inflate, robot_with_can};
use super::{boxes, err, ArmSafety, SafetyError};
use crate::push::{self, boxes_apart, gripper_path_bound, PushRule};
use rail_filter::Refusal;
use rail_mujoco::ObstacleBox;
use rail_plan::arm::ArmPlanner;
use rail_robot::fk::link_poses;
use rail_robot::robosuite_panda::robosuite_panda;
use rail_robot::{HeadPlan, HeadPlanVerifier, LinkBox, Pose, Scene, VerifierConfig, ViolationKind};

/// The can as the hand holds it: its axis and centre in the hand frame.
#[derive(Clone, Debug, PartialEq)]
pub struct CanGrasp {
    pub center: [f64; 3],
    /// Row-major rotation of the can in the hand frame.
    pub rotation: [f64; 9],
    /// Cylinder radius and half-height (m).
    pub radius: f64,
    pub half_height: f64,
}

fn mat_mul_t(a: &[f64; 9], b: &[f64; 9]) -> [f64; 9] {
    // a^T b, row-major.
    let mut r = [0.0; 9];
    for i in 0..3 {
        for k in 0..3 {
            r[3 * i + k] = (0..3).map(|j| a[3 * j + i] * b[3 * j + k]).sum();
        }
    }
    r
}

impl CanGrasp {
    /// The can at world pose `(pos, quat [w, x, y, z])` seen from the hand of the robosuite
    /// Panda (base at `base`) at joint angles `q` (the simulator's measured joints).
    pub fn from_world(base: [f64; 3], q: &[f64; 7], pos: [f64; 3], quat: [f64; 4]) -> CanGrasp {
        let m = robosuite_panda();
        let base = Pose::from_wxyz([1.0, 0.0, 0.0, 0.0], base).expect("a finite base");
        let h = link_poses(&m, &base, q)[m.link_index("hand").expect("hand")];
        let r = h.rotation();
        let t = h.translation();
        let rh: [f64; 9] = std::array::from_fn(|k| r[(k / 3, k % 3)]);
        let d = [pos[0] - t[0], pos[1] - t[1], pos[2] - t[2]];
        let center = std::array::from_fn(|i| (0..3).map(|j| rh[3 * j + i] * d[j]).sum());
        CanGrasp {
            center,
            rotation: mat_mul_t(&rh, &rail_mujoco::obstacles::quat_to_mat(quat)),
            radius: rail_mujoco::layout::CAN_RADIUS,
            half_height: rail_mujoco::layout::CAN_HALF_HEIGHT,
        }
    }
}

/// Where the can may rest while held (the monitor's phases).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Support {
    /// Reaching, picking, lifting: bin 1's floor.
    Bin1Floor,
    /// Carrying, lowering, releasing: bin 2's floor.
    Bin2Floor,
}

impl Support {
    pub(super) fn geom(self) -> &'static str {
        match self {
            Support::Bin1Floor => "bin1:floor",
            Support::Bin2Floor => "bin2:floor",
        }
    }
}

/// The free can as the gripper may push it.
#[derive(Clone)]
pub(super) struct FreeCan {
    /// The hand and fingers (buffered) against the can's box; with the fingers open.
    /// Every conflict, not the first (the push starts at the earliest step of contact).
    pub(super) gripper: HeadPlanVerifier,
    pub(super) gripper_open: HeadPlanVerifier,
    /// The open fingers alone (buffered) against the can's box: they may not touch it.
    pub(super) open_fingers: HeadPlanVerifier,
    pub(super) can: LinkBox,
    /// Every obstacle but the can's support.
    pub(super) others: Vec<(String, LinkBox)>,
    /// The "beside the pusher" bound ([`push::beside_prisms`]), where it applies.
    pub(super) beside: Option<Beside>,
}

/// The closed gripper (the only one that may push: [`ArmSafety::check_push`]) against the
/// prisms of [`push::beside_prisms`], every conflict.
#[derive(Clone)]
pub(super) struct Beside {
    pub(super) gripper: HeadPlanVerifier,
    /// For each of `others`, its prism's index among the verifiers' obstacles (`None`: out of
    /// the can's reach).
    pub(super) prism_of: Vec<Option<usize>>,
}

impl ArmSafety {
    /// From now on the can is held as `grasp` and may rest on `support` only.
    pub fn hold_can(&mut self, grasp: CanGrasp, support: Support) -> Result<(), SafetyError> {
        let keep: Vec<ObstacleBox> = self
            .obstacles
            .iter()
            .filter(|o| o.name != support.geom())
            .cloned()
            .collect();
        if keep.len() == self.obstacles.len() {
            return Err(err("support", format!("no obstacle named {}", support.geom())));
        }
        let base = self.robot.scene().base;
        let held_can = super::verifier(
            Scene {
                robot: robot_with_can(&grasp, true),
                base,
                obstacles: boxes(&keep)?,
            },
            self.verifier,
        )?;
        // The planner: robot and can against all but the support (the robot's own check against
        // the support floor is in the re-verification of every backup).
        let plan_scene = Scene {
            robot: robot_with_can(&grasp, false),
            base,
            obstacles: boxes(&keep)?,
        };
        self.planner =
            ArmPlanner::new(plan_scene, self.planner_cfg.clone()).map_err(|e| err(e.field.clone(), e.msg))?;
        self.held_can = Some(held_can);
        self.arm_vs_free_can = None;
        self.free_can = None;
        self.held = Some((grasp, support));
        Ok(())
    }

    /// The can, not held, stands at world pose `(pos, quat [w, x, y, z])` on `support`: from
    /// now on links 1-7 must clear its box (the cylinder's bounding box grown by
    /// [`buffer::EXTRA`]; the links carry their tracking buffer). The gripper-can pair stays
    /// allowed (paper Sec. VI-B), but a plan whose gripper may touch the can must leave room for
    /// the push: every obstacle but `support` must be out of the pushed can's reach by one of
    /// [`push`]'s two bounds (the can's box grown by [`push::MARGIN`] times the gripper's path
    /// length bound plus [`push::SLIDE`]; or the gripper clearing the obstacle's footprint
    /// grown by the can's width over the can's height band). Open fingers may not touch it,
    /// nor may any part of the gripper while it leans. See [`push`] for what they assume.
    /// The caller sets it again whenever the can moves.
    ///
    /// With [`PushRule::Ignored`] (the paper's rule taken literally) the push is not checked:
    /// only links 1-7 must clear the can.
    pub fn set_free_can(
        &mut self,
        pos: [f64; 3],
        quat: [f64; 4],
        support: Support,
        rule: PushRule,
        hand_q: &[f64; 7],
    ) -> Result<(), SafetyError> {
        if self.held.is_some() {
            return Err(err("can", "the can is held; release it first"));
        }
        let can = self.free_can_box(pos, quat, hand_q)?;
        // Every conflict for the push check, not the first found.
        let all = VerifierConfig {
            stop_at_first: false,
            ..self.verifier
        };
        let only = |keep: &dyn Fn(&str) -> bool, open: bool, cfg: VerifierConfig, obstacles: Vec<LinkBox>| {
            let mut robot = if open { buffered_open_robot() } else { buffered_robot() };
            for l in robot.links.iter_mut() {
                if !keep(&l.name) {
                    l.volumes.clear();
                }
            }
            super::verifier(
                Scene {
                    robot,
                    base: self.robot.scene().base,
                    obstacles,
                },
                cfg,
            )
        };
        let gripper = |n: &str| n == "hand" || n == "fingers";
        self.arm_vs_free_can = Some(only(&|n| !gripper(n), false, self.verifier, vec![can])?);
        let others = self
            .obstacles
            .iter()
            .filter(|o| o.name != support.geom())
            .map(|o| Ok((o.name.clone(), boxes(std::slice::from_ref(o))?.remove(0))))
            .collect::<Result<Vec<_>, SafetyError>>()?;
        self.free_can = match rule {
            PushRule::Certified => {
                let beside = match push::beside_prisms(&can, &others) {
                    Some(prisms) => {
                        let mut prism_of = Vec::with_capacity(prisms.len());
                        let mut kept = Vec::new();
                        for p in prisms {
                            prism_of.push(p.map(|b| {
                                kept.push(b);
                                kept.len() - 1
                            }));
                        }
                        Some(Beside {
                            gripper: only(&gripper, false, all, kept)?,
                            prism_of,
                        })
                    }
                    None => None,
                };
                Some(FreeCan {
                    gripper: only(&gripper, false, all, vec![can])?,
                    gripper_open: only(&gripper, true, all, vec![can])?,
                    open_fingers: only(&|n| n == "fingers", true, self.verifier, vec![can])?,
                    can,
                    others,
                    beside,
                })
            }
            PushRule::Ignored => None,
        };
        Ok(())
    }

    /// The free can's box: the cylinder (radius and half-height grown by [`buffer::EXTRA`])
    /// about its axis, turned about that axis to face the hand at `hand_q` (any turn encloses
    /// the cylinder; this one is narrowest between the open fingers).
    fn free_can_box(&self, pos: [f64; 3], quat: [f64; 4], hand_q: &[f64; 7]) -> Result<LinkBox, SafetyError> {
        let r = rail_mujoco::layout::CAN_RADIUS + buffer::EXTRA;
        let h = rail_mujoco::layout::CAN_HALF_HEIGHT + buffer::EXTRA;
        if let Some(k) = hand_q.iter().position(|x| !x.is_finite()) {
            return Err(err(format!("hand_q[{k}]"), "must be a finite number"));
        }
        let upright =
            LinkBox::from_quaternion(pos.into(), [r, r, h].into(), quat).map_err(|e| err("can pose", e.reason))?;
        let axis = upright.rotation().column(2).into_owned();
        let m = robosuite_panda();
        let hand = link_poses(&m, &self.robot.scene().base, hand_q)[m.link_index("hand").expect("hand")];
        let hx = hand.rotation().column(0).into_owned();
        let x = hx - axis * axis.dot(&hx);
        if x.norm() < 1e-6 {
            return Ok(upright);
        }
        let x = x.normalize();
        let y = axis.cross(&x);
        let rot = nalgebra::Matrix3::from_columns(&[x, y, axis]);
        LinkBox::from_rotation_matrix(pos.into(), [r, r, h].into(), rot).or(Ok(upright))
    }

    /// Refuses `plan` if its gripper may touch the free can and the pushed can may reach an
    /// obstacle by both of [`push`]'s bounds.
    pub(super) fn check_push(&self, plan: &HeadPlan) -> Result<(), Refusal> {
        let Some(fc) = &self.free_can else {
            return Ok(());
        };
        let gripper = if self.fingers_open {
            &fc.gripper_open
        } else {
            &fc.gripper
        };
        let touch = gripper.verify(plan);
        if touch.safe {
            return Ok(());
        }
        let step = touch.conflicts.iter().map(|c| c.step).min().unwrap_or(0);
        // Open fingers may not touch the can (see [`push`]): one that does lands on its rim
        // or side with nothing on the far side, which tips it over (measured: a finger
        // resting on the rim tipped the can under a still gripper, and the can rolled into
        // clutter hundreds of steps later), and neither bound covers a can that tips. The
        // palm may (the push bounds below): its flat face over the can presses it into its
        // support.
        if self.fingers_open {
            let v = fc.open_fingers.verify(plan);
            if !v.safe {
                let at = v.conflicts.iter().map(|c| c.step).min().unwrap_or(step);
                return Err(Refusal::collision(
                    at,
                    "the open fingers may touch the free can (only closing fingers may push it)",
                ));
            }
        }
        // A can leaning far may be tipping over: no touch of it is certified (nor of a NaN
        // lean, rule 5).
        let tilt = push::tilt_of(&fc.can);
        if !push::touchable(tilt) {
            return Err(Refusal::collision(
                step,
                format!(
                    "the gripper may touch the free can, which leans {tilt:.3} rad, more than {} (it may be tipping over: no push is certified)",
                    push::TOUCH_MAX_TILT
                ),
            ));
        }
        let travel = gripper_path_bound(&self.robot.scene().base, plan, step);
        let grow = push::MARGIN * travel + push::SLIDE;
        // Rule 5: a NaN or infinite travel is a refusal.
        if !grow.is_finite() {
            return Err(Refusal::invalid("the gripper's path bound is not finite"));
        }
        let pushed = inflate(&fc.can, grow);
        // The beside-the-pusher bound, verified once when the travel bound does not clear
        // an obstacle: its conflicts over the whole plan (not only from the first step of
        // contact with the can's box: an earlier plan's push may have moved the can before
        // the model is set again). A verdict whose sets are not enclosures (an invalid plan,
        // knots no trajectory joins) clears nothing.
        let mut beside: Option<Option<rail_robot::Verdict>> = None;
        for (i, (name, o)) in fc.others.iter().enumerate() {
            if boxes_apart(&pushed, o) {
                continue;
            }
            // No prisms (a number in them not finite): the travel bound only.
            let Some(b) = &fc.beside else {
                return Err(Refusal::collision(
                    step,
                    format!(
                        "the gripper may push the can {:.1} mm (path bound {:.1} mm) into obstacle {name} (no bound beside the gripper for this can)",
                        grow * 1e3,
                        travel * 1e3,
                    ),
                ));
            };
            let v = beside.get_or_insert_with(|| {
                let v = b.gripper.verify(plan);
                let enclosed = v
                    .violations
                    .iter()
                    .all(|x| !matches!(x.kind, ViolationKind::InvalidPlan | ViolationKind::InfeasibleKnots));
                enclosed.then_some(v)
            });
            let near = match (v, b.prism_of[i]) {
                (Some(_), None) => continue,
                (Some(v), Some(k)) => match v.conflicts.iter().find(|c| c.obstacle == k) {
                    Some(c) => format!("{} at step {}", c.link, c.step),
                    None => continue,
                },
                (None, _) => "an invalid plan".into(),
            };
            return Err(Refusal::collision(
                step,
                format!(
                    "the gripper may push the can {:.1} mm (path bound {:.1} mm) into obstacle {name}, and comes within the can's width of it ({near})",
                    grow * 1e3,
                    travel * 1e3,
                ),
            ));
        }
        Ok(())
    }

    /// The can is no longer held (released, or never grasped).
    pub fn release_can(&mut self) -> Result<(), SafetyError> {
        self.planner = ArmPlanner::new(self.robot.scene().clone(), self.planner_cfg.clone())
            .map_err(|e| err(e.field.clone(), e.msg))?;
        self.held_can = None;
        self.arm_vs_free_can = None;
        self.free_can = None;
        self.held = None;
        Ok(())
    }
}
