//! The simulated world (feature `mujoco`): the scene of [`crate::mjcf`] compiled by MuJoCo 3.17,
//! stepped at 500 Hz under the joint impedance controller of [`crate::controller`], judged by
//! the [`crate::monitor`], its obstacles exported as oriented boxes from MuJoCo's own geometry.

use crate::controller::{hermite, hermite_acc, torque, Gains, SUBSTEPS};
use crate::layout::{Layout, ROBOT_BASE};
use crate::mjcf::{default_asset_dir, scene_xml};
use crate::monitor::{JointLimits, Monitor, Phase};
use crate::obstacles::{mat_to_quat, ObstacleBox};
use crate::MujocoError;
use mujoco_rs::mujoco_c::{_mjtGeomBase as GeomType, _mjtObjBase as ObjType};
use mujoco_rs::prelude::{MjData, MjModel};
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// Joint speed limits the monitor checks (Panda datasheet, ../shared/specs/environments.md).
pub const QD_MAX: [f64; 7] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Joint acceleration limits (Panda datasheet), for pacing scripted motions.
pub const QDD_MAX: [f64; 7] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Widest opening of each finger (m), robosuite's finger joint range.
pub const FINGER_OPEN: f64 = 0.04;

/// Tracking and acceleration figures of one or more control steps (arm joints).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Tracking {
    /// max over physics steps and joints of |q - q_des| (rad).
    pub max_error: f64,
    /// The same at the end of each control step, when q_des is the commanded target.
    pub max_error_at_target: f64,
    /// max |qacc| (rad/s^2) over physics steps and joints.
    pub peak_acc: f64,
    /// Per-joint max |qacc|.
    pub peak_acc_joint: [f64; 7],
    /// Sum of squared errors and count (for the RMS).
    pub sq_sum: f64,
    pub n: usize,
}

impl Tracking {
    pub fn rms_error(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            (self.sq_sum / self.n as f64).sqrt()
        }
    }

    pub fn merge(&mut self, o: &Tracking) {
        self.max_error = self.max_error.max(o.max_error);
        self.max_error_at_target = self.max_error_at_target.max(o.max_error_at_target);
        self.peak_acc = self.peak_acc.max(o.peak_acc);
        for j in 0..7 {
            self.peak_acc_joint[j] = self.peak_acc_joint[j].max(o.peak_acc_joint[j]);
        }
        self.sq_sum += o.sq_sum;
        self.n += o.n;
    }
}

/// Clutter boxes in the observation: always this many slots (absent boxes are zeros).
pub const CLUTTER_SLOTS: usize = 6;
/// Length of [`Frame::state`]: grip site position (3) and quaternion (4), the two finger joint
/// positions (2), can position (3) and quaternion (4), then per clutter slot centre (3),
/// quaternion (4) and half extents (3).
pub const STATE_DIM: usize = 3 + 4 + 2 + 3 + 4 + CLUTTER_SLOTS * 10;

/// robosuite's success region for the can's centre (bin 2's can compartment) and the least
/// distance between the gripper and the can.
pub const SUCCESS_X: [f64; 2] = [0.1, 0.295];
pub const SUCCESS_Y: [f64; 2] = [0.28, 0.525];
pub const SUCCESS_Z: [f64; 2] = [0.8, 0.9];
pub const SUCCESS_GRIPPER_DISTANCE: f64 = 0.0424;

/// One 20 Hz observation and the action taken from it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Frame {
    /// The paper's observation, [`STATE_DIM`] numbers (see there).
    pub state: Vec<f64>,
    /// Arm joint positions (7) and velocities (7).
    pub joints: Vec<f64>,
    /// Desired joint positions (7) and gripper opening of each finger (m).
    pub action: Vec<f64>,
    pub phase: Phase,
}

/// One episode's world.
pub struct World {
    data: MjData<Arc<MjModel>>,
    scratch: MjData<Arc<MjModel>>,
    layout: Layout,
    arm_qpos: [usize; 7],
    arm_dof: [usize; 7],
    finger_qpos: [usize; 2],
    can_qpos: usize,
    arm_ctrl: [usize; 7],
    finger_ctrl: [usize; 2],
    grip_site: usize,
    geom_names: Vec<String>,
    limits: JointLimits,
    gains: Gains,
    /// The last commanded arm target (start of the next interpolation) and the desired
    /// velocity there.
    target: [f64; 7],
    target_vel: [f64; 7],
    gripper_cmd: f64,
    steps: usize,
    /// Dense joint-space inertia (nv x nv), scratch for the feed-forward.
    mass: Vec<f64>,
    /// Wall time of MJCF parsing + compilation.
    pub compile_seconds: f64,
}

fn sim_err(e: impl std::fmt::Display) -> MujocoError {
    MujocoError::Simulator(e.to_string())
}

fn finite(field: &str, xs: &[f64]) -> Result<(), MujocoError> {
    for (i, x) in xs.iter().enumerate() {
        if !x.is_finite() {
            return Err(MujocoError::Input {
                field: format!("{field}[{i}]"),
                message: format!("must be finite, got {x}"),
            });
        }
    }
    Ok(())
}

impl World {
    /// The world of the episode `seed`, with robosuite's assets from the default folder.
    pub fn new(seed: u64) -> Result<World, MujocoError> {
        World::with_layout(Layout::sample(seed)?, &default_asset_dir())
    }

    pub fn with_layout(layout: Layout, asset_dir: &Path) -> Result<World, MujocoError> {
        let t0 = Instant::now();
        let xml = scene_xml(&layout, asset_dir)?;
        let model = Arc::new(
            MjModel::from_xml_string(&xml)
                .map_err(|e| MujocoError::Simulator(format!("compiling the scene: {e:?}")))?,
        );
        let compile_seconds = t0.elapsed().as_secs_f64();
        let joint = |name: &str| -> Result<usize, MujocoError> {
            model
                .name_to_id(ObjType::mjOBJ_JOINT, name)
                .ok_or_else(|| sim_err(format!("the scene has no joint {name}")))
        };
        let actuator = |name: &str| -> Result<usize, MujocoError> {
            model
                .name_to_id(ObjType::mjOBJ_ACTUATOR, name)
                .ok_or_else(|| sim_err(format!("the scene has no actuator {name}")))
        };
        let mut arm_qpos = [0; 7];
        let mut arm_dof = [0; 7];
        let mut arm_ctrl = [0; 7];
        let mut q_min = vec![0.0; 7];
        let mut q_max = vec![0.0; 7];
        for j in 0..7 {
            let id = joint(&format!("joint{}", j + 1))?;
            arm_qpos[j] = model.jnt_qposadr()[id] as usize;
            arm_dof[j] = model.jnt_dofadr()[id] as usize;
            let r = model.jnt_range()[id];
            q_min[j] = r[0];
            q_max[j] = r[1];
            arm_ctrl[j] = actuator(&format!("torq_j{}", j + 1))?;
        }
        let f1 = joint("finger_joint1")?;
        let f2 = joint("finger_joint2")?;
        let finger_qpos = [model.jnt_qposadr()[f1] as usize, model.jnt_qposadr()[f2] as usize];
        let finger_ctrl = [actuator("gripper_finger_joint1")?, actuator("gripper_finger_joint2")?];
        let can_qpos = model.jnt_qposadr()[joint("can_joint")?] as usize;
        let grip_site = model
            .name_to_id(ObjType::mjOBJ_SITE, "grip_site")
            .ok_or_else(|| sim_err("the scene has no site grip_site"))?;
        let ngeom = model.ffi().ngeom as usize;
        let geom_names = (0..ngeom)
            .map(|g| model.id_to_name(ObjType::mjOBJ_GEOM, g).unwrap_or("").to_string())
            .collect();
        let data = MjData::try_new(model.clone()).map_err(|e| sim_err(format!("{e:?}")))?;
        let scratch = MjData::try_new(model.clone()).map_err(|e| sim_err(format!("{e:?}")))?;
        let nv = model.ffi().nv as usize;
        let mut w = World {
            data,
            scratch,
            arm_qpos,
            arm_dof,
            finger_qpos,
            can_qpos,
            arm_ctrl,
            finger_ctrl,
            grip_site,
            geom_names,
            limits: JointLimits {
                q_min,
                q_max,
                qd_max: QD_MAX.to_vec(),
            },
            gains: Gains::default(),
            target: layout.q0,
            target_vel: [0.0; 7],
            gripper_cmd: FINGER_OPEN,
            steps: 0,
            mass: vec![0.0; nv * nv],
            layout,
            compile_seconds,
        };
        w.reset();
        Ok(w)
    }

    /// Back to the episode's initial state: arm at `layout.q0`, at rest, gripper open.
    pub fn reset(&mut self) {
        self.data.reset();
        let q0 = self.layout.q0;
        let qpos = self.data.qpos_mut();
        for j in 0..7 {
            qpos[self.arm_qpos[j]] = q0[j];
        }
        qpos[self.finger_qpos[0]] = FINGER_OPEN;
        qpos[self.finger_qpos[1]] = -FINGER_OPEN;
        self.target = q0;
        self.target_vel = [0.0; 7];
        self.gripper_cmd = FINGER_OPEN;
        self.steps = 0;
        self.set_gripper_ctrl();
        self.data.forward();
    }

    fn set_gripper_ctrl(&mut self) {
        let (c1, c2, w) = (self.finger_ctrl[0], self.finger_ctrl[1], self.gripper_cmd);
        let ctrl = self.data.ctrl_mut();
        ctrl[c1] = w;
        ctrl[c2] = -w;
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// The raw simulator state, for measurements and experiments (stepping it directly bypasses
    /// the controller and the monitor).
    pub fn data_mut(&mut self) -> &mut MjData<Arc<MjModel>> {
        &mut self.data
    }

    pub fn gains_mut(&mut self) -> &mut Gains {
        &mut self.gains
    }

    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// Control steps taken since the reset.
    pub fn steps(&self) -> usize {
        self.steps
    }

    pub fn q(&self) -> [f64; 7] {
        let qpos = self.data.qpos();
        std::array::from_fn(|j| qpos[self.arm_qpos[j]])
    }

    pub fn qd(&self) -> [f64; 7] {
        let qvel = self.data.qvel();
        std::array::from_fn(|j| qvel[self.arm_dof[j]])
    }

    /// Opening of each finger (m): the two finger joints' mean |position|.
    pub fn finger_opening(&self) -> f64 {
        let qpos = self.data.qpos();
        0.5 * (qpos[self.finger_qpos[0]] - qpos[self.finger_qpos[1]])
    }

    /// Can position and orientation `[w, x, y, z]`.
    pub fn can_pose(&self) -> ([f64; 3], [f64; 4]) {
        let p = &self.data.qpos()[self.can_qpos..self.can_qpos + 7];
        ([p[0], p[1], p[2]], [p[3], p[4], p[5], p[6]])
    }

    /// The gripper's grasp point (robosuite's `grip_site`) and its orientation (row-major).
    pub fn grip_site(&self) -> ([f64; 3], [f64; 9]) {
        (
            self.data.site_xpos()[self.grip_site],
            self.data.site_xmat()[self.grip_site],
        )
    }

    /// The observation now (the action is left empty, the phase `Pick`).
    pub fn frame(&self) -> Frame {
        let (p, r) = self.grip_site();
        let (cp, cq) = self.can_pose();
        let qpos = self.data.qpos();
        let mut state = Vec::with_capacity(STATE_DIM);
        state.extend_from_slice(&p);
        state.extend_from_slice(&mat_to_quat(&r));
        state.push(qpos[self.finger_qpos[0]]);
        state.push(qpos[self.finger_qpos[1]]);
        state.extend_from_slice(&cp);
        state.extend_from_slice(&cq);
        for k in 0..CLUTTER_SLOTS {
            match self.layout.clutter.get(k) {
                Some(b) => {
                    state.extend_from_slice(&b.center);
                    state.extend_from_slice(&b.quaternion());
                    state.extend_from_slice(&b.half_extents);
                }
                None => state.extend_from_slice(&[0.0; 10]),
            }
        }
        let mut joints = self.q().to_vec();
        joints.extend_from_slice(&self.qd());
        Frame {
            state,
            joints,
            action: Vec::new(),
            phase: Phase::Pick,
        }
    }

    /// robosuite's success: the can's centre in bin 2's can compartment and the gripper more
    /// than 0.0424 m from it.
    pub fn success(&self) -> bool {
        let (c, _) = self.can_pose();
        let (g, _) = self.grip_site();
        let inside = c[0] > SUCCESS_X[0]
            && c[0] < SUCCESS_X[1]
            && c[1] > SUCCESS_Y[0]
            && c[1] < SUCCESS_Y[1]
            && c[2] > SUCCESS_Z[0]
            && c[2] < SUCCESS_Z[1];
        let d = ((c[0] - g[0]).powi(2) + (c[1] - g[1]).powi(2) + (c[2] - g[2]).powi(2)).sqrt();
        inside && d > SUCCESS_GRIPPER_DISTANCE
    }

    /// Full simulator state (time, qpos, qvel, act, ...) for determinism checks.
    pub fn state(&self) -> Vec<f64> {
        let mut s = vec![self.data.time()];
        s.extend_from_slice(self.data.qpos());
        s.extend_from_slice(self.data.qvel());
        s.extend_from_slice(self.data.qacc_warmstart());
        s
    }

    /// Puts the arm at `q` and each finger at `finger` (m), at rest, and recomputes positions
    /// and contacts (`mj_forward`); no time passes. The next [`World::step`] starts from `q`.
    pub fn set_configuration(&mut self, q: &[f64; 7], finger: f64) {
        let fq = finger.clamp(0.0, FINGER_OPEN);
        {
            let qpos = self.data.qpos_mut();
            for j in 0..7 {
                qpos[self.arm_qpos[j]] = q[j];
            }
            qpos[self.finger_qpos[0]] = fq;
            qpos[self.finger_qpos[1]] = -fq;
        }
        self.data.qvel_mut().iter_mut().for_each(|v| *v = 0.0);
        self.target = *q;
        self.target_vel = [0.0; 7];
        self.data.forward();
    }

    /// Names of the geoms in contact now (penetrating or touching), each pair once per contact.
    pub fn contacts(&self) -> Vec<(String, String)> {
        self.data
            .contact()
            .iter()
            .filter(|c| c.dist <= 0.0 && c.exclude == 0)
            .map(|c| {
                (
                    self.geom_names[c.geom[0] as usize].clone(),
                    self.geom_names[c.geom[1] as usize].clone(),
                )
            })
            .collect()
    }

    /// One 20 Hz control step: the arm tracks the cubic from the last target to `q_target`
    /// ([`crate::controller::hermite`]),
    /// the fingers go to `gripper` (opening of each finger, m, clipped to [0, 0.04]); every
    /// physics step is shown to `monitor` (if any) under `phase`.
    pub fn step(
        &mut self,
        q_target: &[f64; 7],
        gripper: f64,
        phase: Phase,
        mut monitor: Option<&mut Monitor>,
    ) -> Result<Tracking, MujocoError> {
        finite("action.q", q_target)?;
        finite("action.gripper", &[gripper])?;
        self.gripper_cmd = gripper.clamp(0.0, FINGER_OPEN);
        self.set_gripper_ctrl();
        let prev = self.target;
        let v_prev = self.target_vel;
        let mut v_end = [0.0; 7];
        let mut tr = Tracking::default();
        for k in 1..=SUBSTEPS {
            let (q_des, qd_des, v1) = hermite(&prev, &v_prev, q_target, k);
            v_end = v1;
            // The physics step runs from sub-step k-1 to k: its mean desired acceleration is
            // the cubic's at the middle (the second derivative is linear in time).
            let qdd_des = hermite_acc(&prev, &v_prev, q_target, k as f64 - 0.5);
            self.apply_control(&q_des, &qd_des, &qdd_des)?;
            self.data.step();
            // mj_step leaves positions-derived quantities (contacts, xpos) of the state before
            // the step; recompute them for the state after it, for the monitor and the next bias.
            self.data.forward();
            let q = self.q();
            let qacc = self.data.qacc();
            for j in 0..7 {
                let e = (q[j] - q_des[j]).abs();
                tr.max_error = tr.max_error.max(e);
                tr.sq_sum += e * e;
                let a = qacc[self.arm_dof[j]].abs();
                tr.peak_acc = tr.peak_acc.max(a);
                tr.peak_acc_joint[j] = tr.peak_acc_joint[j].max(a);
            }
            tr.n += 7;
            if k == SUBSTEPS {
                for j in 0..7 {
                    tr.max_error_at_target = tr.max_error_at_target.max((q[j] - q_target[j]).abs());
                }
            }
            if let Some(m) = monitor.as_deref_mut() {
                for (a, b) in self.contacts() {
                    m.contact(&a, &b, phase);
                }
                m.joints(&q, &self.qd(), &self.limits);
                m.end_substep();
            }
        }
        if let Some(m) = monitor {
            m.end_step();
        }
        self.target = *q_target;
        self.target_vel = v_end;
        self.steps += 1;
        let s = self.data.qpos();
        if s.iter().any(|x| !x.is_finite()) {
            return Err(sim_err(format!(
                "the simulation diverged at control step {}",
                self.steps
            )));
        }
        Ok(tr)
    }

    /// Writes the arm's torques for one physics step towards the desired `(q_des, qd_des,
    /// qdd_des)` at the current state ([`crate::controller::torque`] with `M(q) qdd_des`):
    /// bias forces and inertia come from MuJoCo's last forward pass, which is the current
    /// state's (every step ends with `mj_forward`, as do reset and set_configuration).
    pub fn apply_control(
        &mut self,
        q_des: &[f64; 7],
        qd_des: &[f64; 7],
        qdd_des: &[f64; 7],
    ) -> Result<(), MujocoError> {
        let q = self.q();
        let qd = self.qd();
        let bias: [f64; 7] = {
            let b = self.data.qfrc_bias();
            std::array::from_fn(|j| b[self.arm_dof[j]])
        };
        self.data.full_m(&mut self.mass).map_err(sim_err)?;
        let nv = (self.mass.len() as f64).sqrt() as usize;
        let inertia_acc: [f64; 7] = std::array::from_fn(|i| {
            let row = self.arm_dof[i] * nv;
            (0..7).map(|j| self.mass[row + self.arm_dof[j]] * qdd_des[j]).sum()
        });
        let tau = torque(&self.gains, &q, &qd, q_des, qd_des, &inertia_acc, &bias);
        let ctrl = self.data.ctrl_mut();
        for j in 0..7 {
            ctrl[self.arm_ctrl[j]] = tau[j];
        }
        Ok(())
    }

    /// Every obstacle the filter must avoid, as an oriented box read from MuJoCo's compiled
    /// geometry after `mj_forward` (centre = geom_xpos, half extents = geom_size, rotation from
    /// geom_xmat): the floor (the plane as a 5 cm slab under z = 0), both bins' floors and walls
    /// (bin 2's dividers included), the clutter boxes. The mount is not in the list: it stands
    /// under link0, which does not move, and rail's Panda does not check link0.
    pub fn obstacles(&self) -> Vec<ObstacleBox> {
        let m = self.data.model();
        let xpos = self.data.geom_xpos();
        let xmat = self.data.geom_xmat();
        let size = m.geom_size();
        let types = m.geom_type();
        let mut out = Vec::new();
        for (g, name) in self.geom_names.iter().enumerate() {
            let is_obstacle = name == "floor"
                || name.starts_with("bin1:")
                || name.starts_with("bin2:")
                || name.starts_with("clutter:");
            if !is_obstacle {
                continue;
            }
            let rotation = mat_to_quat(&xmat[g]);
            if types[g] == GeomType::mjGEOM_PLANE {
                // z-up plane: a slab below it, as wide as the plane's drawn size.
                let r = &xmat[g];
                let n = [r[2], r[5], r[8]];
                let t = 0.05;
                out.push(ObstacleBox {
                    name: name.clone(),
                    center: [xpos[g][0] - t * n[0], xpos[g][1] - t * n[1], xpos[g][2] - t * n[2]],
                    half_extents: [size[g][0], size[g][1], t],
                    rotation,
                });
            } else if types[g] == GeomType::mjGEOM_BOX {
                out.push(ObstacleBox {
                    name: name.clone(),
                    center: xpos[g],
                    half_extents: size[g],
                    rotation,
                });
            }
        }
        out
    }

    /// The `rail verify` scene of this episode (the Panda at the robot base, every obstacle).
    pub fn scene_json(&self) -> String {
        crate::obstacles::scene_json(&ROBOT_BASE, &self.obstacles())
    }

    /// The grip site's position and orientation (row-major) at arm configuration `q` (a scratch
    /// copy of the state; the world is not touched).
    pub fn grip_site_at(&mut self, q: &[f64; 7]) -> ([f64; 3], [f64; 9]) {
        {
            let qpos = self.scratch.qpos_mut();
            for j in 0..7 {
                qpos[self.arm_qpos[j]] = q[j];
            }
        }
        self.scratch.kinematics();
        (
            self.scratch.site_xpos()[self.grip_site],
            self.scratch.site_xmat()[self.grip_site],
        )
    }

    /// Joint angles that put the grip site at `pos` with its z axis pointing down and its x
    /// axis at angle `yaw` about the world z axis: damped least squares on MuJoCo's site
    /// Jacobian (a scratch copy of the state; the world is not touched), starting from `seed`.
    /// Fails if it does not converge to 1e-5 m and 1e-4 rad within the joint limits.
    pub fn ik(&mut self, pos: [f64; 3], yaw: f64, seed: &[f64; 7]) -> Result<[f64; 7], MujocoError> {
        self.ik_tilted(pos, yaw, 0.0, seed)
    }

    /// As [`World::ik`], the grip site's z axis tilted by `tilt` (rad) from straight down
    /// towards its y axis: a turn about the site's own x axis, the fingers' axis, so that the
    /// hand's long side (along the fingers) stays level and only its 3 cm half-width dips. A
    /// grasped can turns with the hand (the pads' torsional friction holds it).
    pub fn ik_tilted(&mut self, pos: [f64; 3], yaw: f64, tilt: f64, seed: &[f64; 7]) -> Result<[f64; 7], MujocoError> {
        finite("ik.pos", &pos)?;
        finite("ik.yaw", &[yaw])?;
        finite("ik.tilt", &[tilt])?;
        finite("ik.seed", seed)?;
        let (s, c) = yaw.sin_cos();
        let (st, ct) = tilt.sin_cos();
        // Untilted columns: x0 = (c, s, 0), y0 = (s, -c, 0), z0 = (0, 0, -1) (a turn by pi
        // about x, then yaw); tilted: x = x0, y = ct y0 - st z0, z = st y0 + ct z0.
        let (x, y, z) = ([c, s, 0.0], [ct * s, -ct * c, st], [st * s, -st * c, -ct]);
        let r_t = [x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]];
        let nv = self.data.model().ffi().nv as usize;
        let mut q = *seed;
        let lim = self.limits.clone();
        for _ in 0..300 {
            {
                let qpos = self.scratch.qpos_mut();
                for j in 0..7 {
                    qpos[self.arm_qpos[j]] = q[j];
                }
            }
            self.scratch.kinematics();
            self.scratch.com_pos();
            let p = self.scratch.site_xpos()[self.grip_site];
            let r = self.scratch.site_xmat()[self.grip_site];
            let mut e = [0.0; 6];
            for i in 0..3 {
                e[i] = pos[i] - p[i];
            }
            // Orientation error 0.5 * sum_k (r_k x r_t,k) over the columns.
            for k in 0..3 {
                let a = [r[k], r[3 + k], r[6 + k]];
                let b = [r_t[k], r_t[3 + k], r_t[6 + k]];
                e[3] += 0.5 * (a[1] * b[2] - a[2] * b[1]);
                e[4] += 0.5 * (a[2] * b[0] - a[0] * b[2]);
                e[5] += 0.5 * (a[0] * b[1] - a[1] * b[0]);
            }
            let ep = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
            let er = (e[3] * e[3] + e[4] * e[4] + e[5] * e[5]).sqrt();
            if ep < 1e-5 && er < 1e-4 {
                return Ok(q);
            }
            let (jp, jr) = self.scratch.jac_site(true, true, self.grip_site);
            // J (6 x 7) on the arm's dofs.
            let mut jm = [[0.0; 7]; 6];
            for (j, &d) in self.arm_dof.iter().enumerate() {
                for i in 0..3 {
                    jm[i][j] = jp[i * nv + d];
                    jm[3 + i][j] = jr[i * nv + d];
                }
            }
            // dq = J^T (J J^T + l^2 I)^-1 e
            let lambda2 = 1e-4;
            let mut a = [[0.0; 6]; 6];
            for i in 0..6 {
                for k in 0..6 {
                    a[i][k] = (0..7).map(|j| jm[i][j] * jm[k][j]).sum::<f64>() + if i == k { lambda2 } else { 0.0 };
                }
            }
            let y = solve6(a, e).ok_or_else(|| sim_err("IK: singular system"))?;
            let mut step_norm = 0.0;
            let mut dq = [0.0; 7];
            for j in 0..7 {
                dq[j] = (0..6).map(|i| jm[i][j] * y[i]).sum::<f64>();
                step_norm += dq[j] * dq[j];
            }
            let scale = if step_norm.sqrt() > 0.2 {
                0.2 / step_norm.sqrt()
            } else {
                1.0
            };
            for j in 0..7 {
                q[j] = (q[j] + scale * dq[j]).clamp(lim.q_min[j] + 1e-3, lim.q_max[j] - 1e-3);
            }
        }
        Err(sim_err(format!(
            "IK did not converge for the grip site at {pos:?}, yaw {yaw}"
        )))
    }
}

/// Gaussian elimination with partial pivoting for a 6 x 6 system.
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let piv = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-14 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        let pivot_row = a[col];
        for r in col + 1..6 {
            let f = a[r][col] / pivot_row[col];
            for (x, p) in a[r][col..].iter_mut().zip(&pivot_row[col..]) {
                *x -= f * p;
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; 6];
    for r in (0..6).rev() {
        let s: f64 = (r + 1..6).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    Some(x)
}
