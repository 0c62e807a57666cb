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
use rail_robot::fk::link_poses;
use rail_robot::robosuite_panda::robosuite_panda;
use rail_robot::{HeadPlan, HeadPlanVerifier, Joint, Link, LinkBox, Pose, RobotModel, Scene, VerifierConfig};
use std::time::Instant;

use crate::push::{self, boxes_apart, gripper_path_bound};
pub use crate::push::{box_corners, PushRule};

/// Control period of the policy (20 Hz).
pub const DT: f64 = 0.05;

/// The measured tracking figures of rail-mujoco's impedance controller and the buffer made of
/// them. Reproduce with
/// `MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo run --release -p rail-mujoco --features mujoco --example tracking -- 40 30`
/// (40 demonstrations, 30 seeded stress walks per level; figures below from that run).
pub mod buffer {
    /// Admitted plans: each joint's cubic peaks at most this fraction of the Panda's
    /// acceleration limit. The stress walk at this level (every joint bang-bang at exactly
    /// this peak, switching at random every step, 28 seeds kept of 30, 98000 physics steps)
    /// gave the largest errors below; the 40 demonstrations (smooth, up to 0.49 of the limit on
    /// joint 4, so they are admitted) stayed below them everywhere (0.66 mm at the can against
    /// 3.15 mm). With the controller's acceleration feed-forward (`M(q) qdd_des`) the hand's
    /// error at 0.5 is 3.0 mm; without it, it was 47.9 mm at 0.5 and 8.3 mm at 0.1, which is
    /// why this fraction was 0.1 before.
    pub const ACCEL_FRACTION: f64 = 0.5;
    /// Measured max |q - q_des| per joint at that level (rad).
    pub const JOINT_ERR: [f64; 7] = [2.575e-3, 1.521e-3, 1.897e-3, 2.271e-3, 2.513e-3, 3.022e-3, 3.080e-3];
    /// Measured max |qd - qd_des| per joint at that level (rad/s); the demonstrations stayed
    /// below 0.0062.
    pub const VEL_ERR: [f64; 7] = [0.01068, 0.00655, 0.01293, 0.01179, 0.01353, 0.01620, 0.01628];
    /// Measured max displacement (m) of any corner of each link's box between the simulated
    /// and the desired configuration; `can` is a can-sized box held at the grasp.
    pub const CART_ERR: [(&str, f64); 10] = [
        ("link1", 0.36e-3),
        ("link2", 0.52e-3),
        ("link3", 1.01e-3),
        ("link4", 1.38e-3),
        ("link5", 2.25e-3),
        ("link6", 2.65e-3),
        ("link7", 2.83e-3),
        ("hand", 2.99e-3),
        ("fingers", 3.00e-3),
        ("can", 3.15e-3),
    ];
    /// The measured figures are the largest over the runs, not a proof: each is multiplied by
    /// this margin.
    pub const MARGIN: f64 = 1.5;
    /// Added to every Cartesian inflation (m), after the margin: the meshes' rounding is in
    /// the boxes already; this is slack for what the corners of a box do not see (the
    /// figures are sampled at the 500 Hz physics steps, not in between).
    pub const EXTRA: f64 = 1.0e-3;
    /// Speed cap of admitted plans per joint (rad/s): the desired speeds the stress walks at
    /// this level reached (1.250, 0.812, 0.958, 1.198, 1.437, 1.417, 1.417), rounded down, so
    /// that admitted plans stay in the range the errors above were measured over (the
    /// demonstrations' desired speeds reached 0.997 on joint 4, 0.567 on joint 2).
    pub const SPEED_CAP: [f64; 7] = [1.24, 0.81, 0.95, 1.19, 1.43, 1.41, 1.41];
}

/// Fingers at least this open (each, m), commanded at least [`OPEN_COMMAND`]: the open
/// gripper's two finger boxes hold them (they hold every opening from
/// [`rail_robot::robosuite_panda::OPEN_FINGERS_FROM`], 1 mm less, for the finger controller's
/// overshoot).
pub const OPEN_FINGERS: f64 = 0.036;
/// The least gripper command under which the fingers count as staying open.
pub const OPEN_COMMAND: f64 = 0.037;

/// The can's slip in the hand while carried: the largest displacement of a corner of the
/// can's box relative to the hand from its pose at the end of the grasp, while lifted, carried
/// (tilted up to 50 degrees) and lowered, over the 40 demonstrations of the `tracking` example
/// (m). Added to the can's Cartesian error before the margin.
pub const CAN_SLIP: f64 = 2.94e-3;

/// Peak |acceleration| of the controller's cubic over one step from `(prev, v_prev)` to `next`
/// (see [`rail_mujoco::controller::hermite`]): the cubic's second derivative is linear in time,
/// `4 (v1 - v0) / dt` at the start and `-2 (v1 - v0) / dt` at the end, `v1 = (next - prev) / dt`.
pub fn cubic_peak_acc(prev: f64, v_prev: f64, next: f64) -> f64 {
    let v1 = (next - prev) / DT;
    4.0 * (v1 - v_prev).abs() / DT
}

/// The admitted cubic peak per joint (rad/s^2).
pub fn admitted_accel() -> [f64; 7] {
    std::array::from_fn(|j| buffer::ACCEL_FRACTION * rail_robot::panda::QDD_MAX[j])
}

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

fn quat_to_mat(q: [f64; 4]) -> [f64; 9] {
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    let [w, x, y, z] = q.map(|v| v / n);
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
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
            rotation: mat_mul_t(&rh, &quat_to_mat(quat)),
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
    fn geom(self) -> &'static str {
        match self {
            Support::Bin1Floor => "bin1:floor",
            Support::Bin2Floor => "bin2:floor",
        }
    }
}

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

fn inflate(b: &LinkBox, r: f64) -> LinkBox {
    let he = b.half_extents().add_scalar(r);
    LinkBox::from_rotation_matrix(*b.center(), he, *b.rotation()).expect("a valid box grown by a finite amount")
}

/// The robosuite Panda with the tracking buffer: boxes inflated, limits shrunk, speed capped,
/// the admitted cubic peak as its acceleration limit.
pub fn buffered_robot() -> RobotModel {
    buffered(robosuite_panda())
}

/// [`buffered_robot`] with the fingers open (two finger boxes, the gap between the pads free;
/// [`rail_robot::robosuite_panda::robosuite_panda_open`]).
pub fn buffered_open_robot() -> RobotModel {
    buffered(rail_robot::robosuite_panda::robosuite_panda_open())
}

fn buffered(mut m: RobotModel) -> RobotModel {
    m.name = format!("{}_buffered", m.name);
    for l in m.links.iter_mut() {
        if let Some((_, e)) = buffer::CART_ERR.iter().find(|(n, _)| *n == l.name) {
            let r = buffer::MARGIN * e + buffer::EXTRA;
            l.volumes = l.volumes.iter().map(|b| inflate(b, r)).collect();
        } else {
            assert!(
                l.volumes.is_empty(),
                "link {} has volumes but no measured buffer",
                l.name
            );
        }
    }
    let lim = &mut m.limits;
    for j in 0..7 {
        lim.q_min[j] += buffer::MARGIN * buffer::JOINT_ERR[j];
        lim.q_max[j] -= buffer::MARGIN * buffer::JOINT_ERR[j];
        lim.qd_max[j] = (lim.qd_max[j] - buffer::MARGIN * buffer::VEL_ERR[j]).min(buffer::SPEED_CAP[j]);
    }
    lim.qdd_max = Some(admitted_accel().to_vec());
    m
}

/// The can's box in the hand frame, inflated by the can's buffer.
fn can_box(g: &CanGrasp) -> LinkBox {
    let e = buffer::CART_ERR.iter().find(|(n, _)| *n == "can").map_or(0.0, |x| x.1);
    let r = buffer::MARGIN * (e + CAN_SLIP) + buffer::EXTRA;
    LinkBox::from_quaternion(
        g.center.into(),
        [g.radius + r, g.radius + r, g.half_height + r].into(),
        rail_mujoco::obstacles::mat_to_quat(&g.rotation),
    )
    .expect("a can pose from the simulator is a rotation")
}

/// The buffered robot with the can fixed to its hand; with `only_can`, every other link's
/// volumes are dropped (the can's own scene).
fn robot_with_can(g: &CanGrasp, only_can: bool) -> RobotModel {
    let mut m = buffered_robot();
    if only_can {
        for l in m.links.iter_mut() {
            l.volumes.clear();
        }
    }
    let hand = m.link_index("hand").expect("hand");
    m.links.push(Link {
        name: "can".into(),
        parent: Some(hand),
        origin: Pose::identity(),
        joint: Joint::Fixed,
        volumes: vec![can_box(g)],
    });
    m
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

/// The free can as the gripper may push it.
struct FreeCan {
    /// The hand and fingers (buffered) against the can's box; with the fingers open.
    gripper_scene: Scene,
    gripper_scene_open: Scene,
    can: LinkBox,
    /// Every obstacle but the can's support.
    others: Vec<(String, LinkBox)>,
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
pub struct ArmSafety {
    base: [f64; 3],
    obstacles: Vec<ObstacleBox>,
    robot_scene: Scene,
    /// The same with the fingers open.
    robot_scene_open: Scene,
    /// The can against every obstacle but its support, while held.
    can_scene: Option<Scene>,
    /// Links 1-7 against the can where it stands, while not held.
    free_can_scene: Option<Scene>,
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
        let verifier = VerifierConfig {
            stop_at_first: true,
            ..VerifierConfig::default()
        };
        let planner_cfg = ArmPlannerConfig {
            dt: DT,
            plan_steps,
            // 0.9: a plan at the family's bound must not hit the admitted peak after rounding.
            accel_bound: Some(admitted_accel().iter().map(|a| 0.9 * a / 4.0).collect()),
            verifier,
            ..ArmPlannerConfig::default()
        };
        let base_pose = Pose::from_wxyz([1.0, 0.0, 0.0, 0.0], base).map_err(|e| err("base", e.to_string()))?;
        let robot_scene = Scene {
            robot: buffered_robot(),
            base: base_pose,
            obstacles: boxes(&obstacles)?,
        };
        let robot_scene_open = Scene {
            robot: buffered_open_robot(),
            ..robot_scene.clone()
        };
        let planner =
            ArmPlanner::new(robot_scene.clone(), planner_cfg.clone()).map_err(|e| err(e.field.clone(), e.msg))?;
        Ok(ArmSafety {
            base,
            obstacles,
            robot_scene,
            robot_scene_open,
            fingers_open: false,
            can_scene: None,
            free_can_scene: None,
            free_can: None,
            held: None,
            planner,
            planner_cfg,
            verifier,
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
        let base = self.robot_scene.base;
        let can_scene = Scene {
            robot: robot_with_can(&grasp, true),
            base,
            obstacles: boxes(&keep)?,
        };
        // The planner: robot and can against all but the support (the robot's own check against
        // the support floor is in the re-verification of every backup).
        let plan_scene = Scene {
            robot: robot_with_can(&grasp, false),
            base,
            obstacles: boxes(&keep)?,
        };
        self.planner =
            ArmPlanner::new(plan_scene, self.planner_cfg.clone()).map_err(|e| err(e.field.clone(), e.msg))?;
        self.can_scene = Some(can_scene);
        self.free_can_scene = None;
        self.free_can = None;
        self.held = Some((grasp, support));
        Ok(())
    }

    /// The can, not held, stands at world pose `(pos, quat [w, x, y, z])` on `support`: from
    /// now on links 1-7 must clear its box (the cylinder's bounding box grown by
    /// [`buffer::EXTRA`]; the links carry their tracking buffer). The gripper-can pair stays
    /// allowed (paper Sec. VI-B), but a plan whose gripper may touch the can must leave room for
    /// the push: the can's box grown by [`push::MARGIN`] times the gripper's path length bound
    /// over the plan, plus [`push::SLIDE`], must clear every obstacle but `support` (a pushed
    /// can moves no farther than what pushes it; see [`push`] for what that assumes). The caller
    /// sets it again whenever the can moves.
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
        let only = |keep: &dyn Fn(&str) -> bool, open: bool| {
            let mut robot = if open { buffered_open_robot() } else { buffered_robot() };
            for l in robot.links.iter_mut() {
                if !keep(&l.name) {
                    l.volumes.clear();
                }
            }
            Scene {
                robot,
                base: self.robot_scene.base,
                obstacles: vec![can.clone()],
            }
        };
        let gripper = |n: &str| n == "hand" || n == "fingers";
        self.free_can_scene = Some(only(&|n| !gripper(n), false));
        let others = self
            .obstacles
            .iter()
            .filter(|o| o.name != support.geom())
            .map(|o| Ok((o.name.clone(), boxes(std::slice::from_ref(o))?.remove(0))))
            .collect::<Result<Vec<_>, SafetyError>>()?;
        self.free_can = match rule {
            PushRule::Certified => Some(FreeCan {
                gripper_scene: only(&gripper, false),
                gripper_scene_open: only(&gripper, true),
                can,
                others,
            }),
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
        let hand = link_poses(&m, &self.robot_scene.base, hand_q)[m.link_index("hand").expect("hand")];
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

    /// Refuses `plan` if its gripper may touch the free can and the can, pushed as far as the
    /// gripper travels, may reach an obstacle.
    fn check_push(&self, plan: &HeadPlan) -> Result<(), Refusal> {
        let Some(fc) = &self.free_can else {
            return Ok(());
        };
        // Every conflict, not the first found: the push starts at the earliest step of contact.
        let all = VerifierConfig {
            stop_at_first: false,
            ..self.verifier
        };
        let scene = if self.fingers_open {
            &fc.gripper_scene_open
        } else {
            &fc.gripper_scene
        };
        let touch = HeadPlanVerifier::new(scene, all)
            .map_err(|e| Refusal::invalid(e.to_string()))?
            .verify(plan);
        if touch.safe {
            return Ok(());
        }
        let step = touch.conflicts.iter().map(|c| c.step).min().unwrap_or(0);
        let travel = gripper_path_bound(&self.robot_scene.base, plan, step);
        let grow = push::MARGIN * travel + push::SLIDE;
        // Rule 5: a NaN or infinite travel is a refusal.
        if !grow.is_finite() {
            return Err(Refusal::invalid("the gripper's path bound is not finite"));
        }
        let pushed = inflate(&fc.can, grow);
        for (name, o) in &fc.others {
            if !boxes_apart(&pushed, o) {
                return Err(Refusal::collision(
                    step,
                    format!(
                        "the gripper may push the can {:.1} mm (path bound {:.1} mm) into obstacle {name}",
                        grow * 1e3,
                        travel * 1e3
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The can is no longer held (released, or never grasped).
    pub fn release_can(&mut self) -> Result<(), SafetyError> {
        self.planner = ArmPlanner::new(self.robot_scene.clone(), self.planner_cfg.clone())
            .map_err(|e| err(e.field.clone(), e.msg))?;
        self.can_scene = None;
        self.free_can_scene = None;
        self.free_can = None;
        self.held = None;
        Ok(())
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
        Ok(HeadPlan {
            dt: DT,
            q,
            qd,
            accel_bound: peak.iter().map(|a| a.max(1e-6)).collect(),
        })
    }

    fn check(&self, scene: &Scene, plan: &HeadPlan, what: &str) -> Result<(), Refusal> {
        let v = HeadPlanVerifier::new(scene, self.verifier)
            .map_err(|e| Refusal::invalid(e.to_string()))?
            .verify(plan);
        if v.safe {
            return Ok(());
        }
        let names = |i: usize| self.scene_obstacle_name(scene, i);
        let mut r = rail_arm::model::refusal_of(&v, names);
        r.detail = format!("{what}: {}", r.detail);
        Err(r)
    }

    fn scene_obstacle_name(&self, scene: &Scene, i: usize) -> String {
        if self.free_can_scene.as_ref().is_some_and(|f| std::ptr::eq(scene, f)) {
            return "can".into();
        }
        // The can's scene leaves out the support: its obstacle i is the i-th of the others.
        let support = if std::ptr::eq(scene, &self.robot_scene) || std::ptr::eq(scene, &self.robot_scene_open) {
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
            &self.robot_scene_open
        } else {
            &self.robot_scene
        };
        self.check(robot, &plan, "robot")?;
        if let Some(cs) = &self.can_scene {
            self.check(cs, &plan, "held can")?;
        }
        if let Some(fs) = &self.free_can_scene {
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
                let brake = self.planner.braking_plan(&s.q, &s.qd);
                let why = self
                    .check(&self.robot_scene, &brake, "robot")
                    .and_then(|_| {
                        self.can_scene
                            .as_ref()
                            .map_or(Ok(()), |c| self.check(c, &brake, "held can"))
                    })
                    .err()
                    .map_or_else(
                        || "certified here, not in the planner's scene".to_string(),
                        |r| r.to_string(),
                    );
                self.telemetry.last_backup_failure = Some(format!("braking at once refused: {why}"));
                continue;
            };
            let mut targets: Vec<Target> = b.plan.q.iter().skip(1).map(|q| std::array::from_fn(|j| q[j])).collect();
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffered_boxes_hold_the_measured_boxes_and_limits_shrink() {
        let a = robosuite_panda();
        let b = buffered_robot();
        b.validate().unwrap();
        for (la, lb) in a.links.iter().zip(&b.links) {
            for (va, vb) in la.volumes.iter().zip(&lb.volumes) {
                for k in 0..3 {
                    assert!(
                        vb.half_extents()[k] >= va.half_extents()[k] + buffer::EXTRA,
                        "{}",
                        la.name
                    );
                }
            }
        }
        for j in 0..7 {
            assert!(b.limits.q_min[j] > a.limits.q_min[j] && b.limits.q_max[j] < a.limits.q_max[j]);
            assert!(b.limits.qd_max[j] <= buffer::SPEED_CAP[j]);
        }
    }

    #[test]
    fn predict_is_the_controller_reference() {
        let s = RefState::at_rest([0.0; 7]);
        let p = [[0.01; 7], [0.03; 7]];
        let m = ArmSafety::new([0.0; 3], vec![], 8).unwrap();
        let r = m.predict(&s, &p);
        assert!((r[0].qd[0] - 0.2).abs() < 1e-12 && (r[1].qd[0] - 0.4).abs() < 1e-12);
        assert_eq!(r[1].q, [0.03; 7]);
    }

    #[test]
    fn the_free_can_is_an_obstacle_to_the_arm_links_not_to_the_gripper() {
        let q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
        let s = RefState::at_rest(q0);
        let m0 = robosuite_panda();
        let base = Pose::identity();
        let poses = link_poses(&m0, &base, &q0);
        let at = |name: &str| {
            let t = poses[m0.link_index(name).unwrap()].translation();
            [t.x, t.y, t.z]
        };
        let up = [1.0, 0.0, 0.0, 0.0];
        let hold = [q0, q0];
        // The can where link 4's frame is: refused, naming the can.
        let mut m = ArmSafety::new([0.0; 3], vec![], 8).unwrap();
        m.verify_head(&s, &hold).unwrap();
        m.set_free_can(at("link4"), up, Support::Bin1Floor, PushRule::Certified, &q0)
            .unwrap();
        let r = m.verify_head(&s, &hold).unwrap_err();
        assert_eq!(r.kind, rail_filter::RefusalKind::Collision, "{r}");
        assert!(r.to_string().contains("can"), "{r}");
        // At the grip site (between the fingers, under the hand): the gripper-can pair is ignored.
        let h = poses[m0.link_index("hand").unwrap()];
        let g = h.apply(&rail_robot::robosuite_panda::GRIP_SITE.into());
        m.set_free_can([g.x, g.y, g.z], up, Support::Bin1Floor, PushRule::Certified, &q0)
            .unwrap();
        m.verify_head(&s, &hold).unwrap();
        // Held, the free can is gone (its own scene replaces it) and cannot be set.
        let grasp = CanGrasp::from_world([0.0; 3], &q0, [g.x, g.y, g.z], up);
        m.hold_can(grasp, Support::Bin1Floor).unwrap_err(); // no bin1:floor among no obstacles
        assert!(m
            .set_free_can(
                at("link4"),
                [f64::NAN, 0.0, 0.0, 0.0],
                Support::Bin1Floor,
                PushRule::Certified,
                &q0
            )
            .is_err());
    }

    #[test]
    fn a_push_toward_a_near_wall_is_refused_a_still_grasp_is_not() {
        let q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
        let m0 = robosuite_panda();
        let base = Pose::identity();
        let h = link_poses(&m0, &base, &q0)[m0.link_index("hand").unwrap()].clone();
        let rot: [f64; 9] = std::array::from_fn(|k| h.rotation()[(k / 3, k % 3)]);
        let hq = rail_mujoco::obstacles::mat_to_quat(&rot);
        let g = h.apply(&rail_robot::robosuite_panda::GRIP_SITE.into());
        // A small box beside the can's lower half, along the hand's x axis (the gripper's
        // narrow side), past the fingertips: the gripper clears it, the can's box is 1.4 cm off.
        let cube = |dx: f64| {
            let c = h.apply(&nalgebra::Vector3::new(dx, 0.0, 0.125));
            ObstacleBox {
                name: "clutter:1".into(),
                center: [c.x, c.y, c.z],
                half_extents: [0.01, 0.01, 0.01],
                rotation: hq,
            }
        };
        let floor = ObstacleBox {
            name: "bin1:floor".into(),
            center: [g.x, g.y, g.z - 0.3],
            half_extents: [0.3, 0.3, 0.01],
            rotation: [1.0, 0.0, 0.0, 0.0],
        };
        let s = RefState::at_rest(q0);
        let mut m = ArmSafety::new([0.0; 3], vec![cube(0.05), floor.clone()], 8).unwrap();
        m.set_free_can([g.x, g.y, g.z], hq, Support::Bin1Floor, PushRule::Certified, &q0)
            .unwrap();
        m.verify_head(&s, &[q0, q0]).unwrap();
        // Moving joint 1 sweeps the gripper (and the can it may push) about a centimetre.
        let targets: Vec<Target> = (1..=8)
            .map(|k| {
                let mut p = q0;
                p[0] += 0.002 * (k * k) as f64 / 8.0;
                p
            })
            .collect();
        let r = m.verify_head(&s, &targets).unwrap_err();
        assert!(r.to_string().contains("push the can"), "{r}");
        // The paper's rule does not look at the push.
        m.set_free_can([g.x, g.y, g.z], hq, Support::Bin1Floor, PushRule::Ignored, &q0)
            .unwrap();
        m.verify_head(&s, &targets).unwrap();
        // The can lower, its top below the hand, between the fingers, a box 1.2 cm off it, and a
        // motion of about 2 mm: the open gripper's two finger boxes leave the can untouched,
        // so it passes; the box over the whole travel may push it (1 cm slide at least).
        let low = h.apply(&nalgebra::Vector3::new(0.0, 0.0, 0.097 + 0.03));
        let mut low_cube = cube(0.048);
        let c = h.apply(&nalgebra::Vector3::new(0.048, 0.0, 0.097 + 0.03));
        low_cube.center = [c.x, c.y, c.z];
        let mut m2 = ArmSafety::new([0.0; 3], vec![low_cube, floor.clone()], 8).unwrap();
        m2.set_free_can([low.x, low.y, low.z], hq, Support::Bin1Floor, PushRule::Certified, &q0)
            .unwrap();
        let small: Vec<Target> = (1..=8)
            .map(|k| {
                let mut p = q0;
                p[0] += 0.0004 * (k * k) as f64 / 8.0;
                p
            })
            .collect();
        let r = m2.verify_head(&s, &small).unwrap_err();
        assert!(r.to_string().contains("push the can"), "{r}");
        m2.fingers_open = true;
        m2.verify_head(&s, &small).unwrap();
        // The same motion with the box far: passes.
        let mut far = ArmSafety::new([0.0; 3], vec![cube(0.3), floor], 8).unwrap();
        far.set_free_can([g.x, g.y, g.z], hq, Support::Bin1Floor, PushRule::Certified, &q0)
            .unwrap();
        far.verify_head(&s, &targets).unwrap();
    }

    #[test]
    fn fast_plans_are_refused_as_limits_slow_ones_pass_in_free_space() {
        let m = ArmSafety::new([0.0; 3], vec![], 8).unwrap();
        let q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
        let s = RefState::at_rest(q0);
        // A step of 0.01 rad in 50 ms from rest: the cubic starts at 16 rad/s^2.
        let mut p = q0;
        p[0] += 0.01;
        let r = m.verify_head(&s, &[p]).unwrap_err();
        assert_eq!(r.kind, rail_filter::RefusalKind::Limit, "{r}");
        // 0.0002 rad: 0.32 rad/s^2, under the admitted 1.5.
        let mut p = q0;
        p[0] += 0.0002;
        m.verify_head(&s, &[p, p, p]).unwrap();
    }

    #[test]
    fn the_can_box_has_the_grasp_s_pose_and_the_buffer() {
        // A can tilted by 0.3 rad about x and turned by 0.5 about z, in the hand frame.
        let (a, b) = (0.3f64, 0.5f64);
        let rx = [1.0, 0.0, 0.0, 0.0, a.cos(), -a.sin(), 0.0, a.sin(), a.cos()];
        let rz = [b.cos(), -b.sin(), 0.0, b.sin(), b.cos(), 0.0, 0.0, 0.0, 1.0];
        let mut r = [0.0; 9];
        for i in 0..3 {
            for k in 0..3 {
                r[3 * i + k] = (0..3).map(|j| rz[3 * i + j] * rx[3 * j + k]).sum();
            }
        }
        let g = CanGrasp {
            center: [0.001, 0.0, 0.11],
            rotation: r,
            radius: 0.025,
            half_height: 0.04,
        };
        let m = robot_with_can(&g, true);
        let can = &m.links[m.link_index("can").unwrap()];
        assert!(m.links.iter().filter(|l| l.name != "can").all(|l| l.volumes.is_empty()));
        let bx = &can.volumes[0];
        for k in 0..9 {
            assert!(
                (bx.rotation()[(k / 3, k % 3)] - r[k]).abs() < 1e-12,
                "rotation entry {k}"
            );
        }
        for k in 0..3 {
            assert!((bx.center()[k] - g.center[k]).abs() < 1e-15);
        }
        let grow = buffer::MARGIN * (3.15e-3 + CAN_SLIP) + buffer::EXTRA;
        assert!((bx.half_extents()[2] - (0.04 + grow)).abs() < 1e-12);
        assert!((bx.half_extents()[0] - (0.025 + grow)).abs() < 1e-12);
    }

    #[test]
    fn cubic_peak_matches_the_simulator_s_formula() {
        // Same numbers as rail-mujoco's tracking test: from rest to 0.01 rad in 50 ms.
        assert!((cubic_peak_acc(0.0, 0.0, 0.01) - 16.0).abs() < 1e-12);
    }
}
