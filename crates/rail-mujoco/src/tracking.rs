//! Per-joint tracking figures of the joint impedance controller (feature `mujoco`), for the
//! arm filter's tracking buffer: how far the simulated joints get from the controller's
//! desired trajectory (the cubic of [`crate::controller::hermite`] through the 20 Hz targets)
//! in position and velocity, and how fast they accelerate, joint by joint, at every 500 Hz
//! physics step.
//!
//! [`Tracker::step`] is [`World::step`] without the monitor, recording per joint: the same
//! controller law on the same simulator state in the same order (the test
//! `tracker_steps_like_the_world` checks that both give bit-identical states), so the figures
//! are those of the motion `World::step` produces.

use crate::controller::{hermite, hermite_acc, CONTROL_DT, SUBSTEPS};
use crate::sim::{World, FINGER_OPEN};
use crate::MujocoError;
use mujoco_rs::mujoco_c::_mjtObjBase as ObjType;
use serde::Serialize;

/// Worst figures per arm joint over the physics steps seen.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct JointTracking {
    /// max |q - q_des| (rad).
    pub pos_err: [f64; 7],
    /// max |qd - qd_des| (rad/s).
    pub vel_err: [f64; 7],
    /// max |qdd| of the simulated joints (rad/s^2).
    pub acc: [f64; 7],
    /// max |q_des''| of the desired cubic (rad/s^2): the demand the figures were measured at.
    pub des_acc: [f64; 7],
    /// max |qd_des| (rad/s).
    pub des_vel: [f64; 7],
    /// Physics steps seen.
    pub substeps: usize,
}

impl JointTracking {
    pub fn merge(&mut self, o: &JointTracking) {
        for j in 0..7 {
            self.pos_err[j] = self.pos_err[j].max(o.pos_err[j]);
            self.vel_err[j] = self.vel_err[j].max(o.vel_err[j]);
            self.acc[j] = self.acc[j].max(o.acc[j]);
            self.des_acc[j] = self.des_acc[j].max(o.des_acc[j]);
            self.des_vel[j] = self.des_vel[j].max(o.des_vel[j]);
        }
        self.substeps += o.substeps;
    }
}

/// Peak |acceleration| of the controller's cubic on one control step from `(prev, v_prev)` to
/// `next`: the cubic's second derivative is linear in time, `4 (v1 - v0) / T` at the start and
/// `-2 (v1 - v0) / T` at the end (`v1 = (next - prev) / T`), so its peak is `4 |v1 - v0| / T`.
pub fn cubic_peak_acc(prev: f64, v_prev: f64, next: f64) -> f64 {
    let v1 = (next - prev) / CONTROL_DT;
    4.0 * (v1 - v_prev).abs() / CONTROL_DT
}

/// Steps a [`World`] as [`World::step`] does and records per-joint figures. It keeps its own
/// copy of the controller's last target: build it right after [`World::reset`] or
/// [`World::set_configuration`] (the arm at rest on its target) and step the world only
/// through it.
pub struct Tracker {
    arm_qpos: [usize; 7],
    arm_dof: [usize; 7],
    finger_ctrl: [usize; 2],
    target: [f64; 7],
    target_vel: [f64; 7],
}

impl Tracker {
    pub fn new(world: &mut World) -> Result<Tracker, MujocoError> {
        let m = world.model();
        let err = |what: String| MujocoError::Simulator(format!("the scene has no {what}"));
        let mut t = Tracker {
            arm_qpos: [0; 7],
            arm_dof: [0; 7],
            finger_ctrl: [0; 2],
            target: world.q(),
            target_vel: [0.0; 7],
        };
        for j in 0..7 {
            let id = m
                .name_to_id(ObjType::mjOBJ_JOINT, &format!("joint{}", j + 1))
                .ok_or_else(|| err(format!("joint{}", j + 1)))?;
            t.arm_qpos[j] = m.jnt_qposadr()[id] as usize;
            t.arm_dof[j] = m.jnt_dofadr()[id] as usize;
        }
        for (k, name) in ["gripper_finger_joint1", "gripper_finger_joint2"].iter().enumerate() {
            t.finger_ctrl[k] = m
                .name_to_id(ObjType::mjOBJ_ACTUATOR, name)
                .ok_or_else(|| err(format!("actuator {name}")))?;
        }
        if world.qd().iter().any(|v| *v != 0.0) {
            return Err(MujocoError::Input {
                field: "world".into(),
                message: "the arm must be at rest on its target (just reset or set_configuration)".into(),
            });
        }
        Ok(t)
    }

    /// The controller's last target and the desired velocity there.
    pub fn reference(&self) -> ([f64; 7], [f64; 7]) {
        (self.target, self.target_vel)
    }

    /// One 20 Hz control step to `q_target` with the gripper at `gripper`, as
    /// [`World::step`]; the figures of its 25 physics steps are merged into `out`.
    pub fn step(
        &mut self,
        world: &mut World,
        q_target: &[f64; 7],
        gripper: f64,
        out: &mut JointTracking,
    ) -> Result<(), MujocoError> {
        self.step_observed(world, q_target, gripper, out, |_, _| {})
    }

    /// As [`Tracker::step`], calling `each(q, q_des)` after every physics step.
    pub fn step_observed(
        &mut self,
        world: &mut World,
        q_target: &[f64; 7],
        gripper: f64,
        out: &mut JointTracking,
        mut each: impl FnMut(&[f64; 7], &[f64; 7]),
    ) -> Result<(), MujocoError> {
        if let Some(j) = q_target.iter().position(|x| !x.is_finite()) {
            return Err(MujocoError::Input {
                field: format!("action.q[{j}]"),
                message: "must be finite".into(),
            });
        }
        let g = if gripper.is_finite() {
            gripper.clamp(0.0, FINGER_OPEN)
        } else {
            return Err(MujocoError::Input {
                field: "action.gripper".into(),
                message: "must be finite".into(),
            });
        };
        {
            let ctrl = world.data_mut().ctrl_mut();
            ctrl[self.finger_ctrl[0]] = g;
            ctrl[self.finger_ctrl[1]] = -g;
        }
        let (prev, v_prev) = (self.target, self.target_vel);
        let mut v_end = [0.0; 7];
        for j in 0..7 {
            out.des_acc[j] = out.des_acc[j].max(cubic_peak_acc(prev[j], v_prev[j], q_target[j]));
        }
        for k in 1..=SUBSTEPS {
            let (q_des, qd_des, v1) = hermite(&prev, &v_prev, q_target, k);
            v_end = v1;
            // The world's own control law, so a tracker and a world stepped alike agree bit
            // for bit (the test below).
            let qdd_des = hermite_acc(&prev, &v_prev, q_target, k as f64 - 0.5);
            world.apply_control(&q_des, &qd_des, &qdd_des)?;
            let d = world.data_mut();
            d.step();
            d.forward();
            let q_now: [f64; 7] = std::array::from_fn(|j| d.qpos()[self.arm_qpos[j]]);
            each(&q_now, &q_des);
            for j in 0..7 {
                let (qj, vj) = (q_now[j], d.qvel()[self.arm_dof[j]]);
                out.pos_err[j] = out.pos_err[j].max((qj - q_des[j]).abs());
                out.vel_err[j] = out.vel_err[j].max((vj - qd_des[j]).abs());
                out.acc[j] = out.acc[j].max(d.qacc()[self.arm_dof[j]].abs());
                out.des_vel[j] = out.des_vel[j].max(qd_des[j].abs());
            }
            out.substeps += 1;
        }
        let d = world.data_mut();
        if d.qpos().iter().any(|x| !x.is_finite()) {
            return Err(MujocoError::Simulator("the simulation diverged".into()));
        }
        self.target = *q_target;
        self.target_vel = v_end;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::Phase;

    #[test]
    fn tracker_steps_like_the_world() {
        let mut a = World::new(3).unwrap();
        let mut b = World::new(3).unwrap();
        let mut t = Tracker::new(&mut b).unwrap();
        let mut fig = JointTracking::default();
        let q0 = a.q();
        for k in 0..20 {
            let s = (k as f64 * 0.3).sin();
            let q: [f64; 7] = std::array::from_fn(|j| q0[j] + 0.05 * s * (j as f64 + 1.0) / 7.0);
            let grip = if k < 10 { FINGER_OPEN } else { 0.0 };
            a.step(&q, grip, Phase::Pick, None).unwrap();
            t.step(&mut b, &q, grip, &mut fig).unwrap();
            assert_eq!(a.state(), b.state(), "step {k}");
        }
        assert_eq!(fig.substeps, 20 * SUBSTEPS);
        assert!(
            fig.pos_err.iter().all(|e| *e > 0.0),
            "the arm never tracks exactly: {fig:?}"
        );
    }

    #[test]
    fn cubic_peak_is_the_start_acceleration() {
        // From rest to 0.01 rad in 50 ms: v1 = 0.2 rad/s, the cubic starts at 4 * 0.2 / 0.05.
        assert!((cubic_peak_acc(0.0, 0.0, 0.01) - 16.0).abs() < 1e-12);
        // Sample the cubic's second difference: no point beyond the peak.
        let (prev, next, v0) = ([0.0; 7], [0.01; 7], [0.3; 7]);
        let peak = cubic_peak_acc(0.0, 0.3, 0.01);
        let h = 1e-4;
        for i in 1..SUBSTEPS {
            let q = |k: f64| {
                let s = k / SUBSTEPS as f64;
                let t = CONTROL_DT;
                let (s2, s3) = (s * s, s * s * s);
                (2.0 * s3 - 3.0 * s2 + 1.0) * prev[0]
                    + (s3 - 2.0 * s2 + s) * t * v0[0]
                    + (-2.0 * s3 + 3.0 * s2) * next[0]
                    + (s3 - s2) * t * (next[0] - prev[0]) / t
            };
            let k = i as f64;
            let dk = h * SUBSTEPS as f64 / CONTROL_DT;
            let acc = (q(k + dk) - 2.0 * q(k) + q(k - dk)) / (h * h);
            assert!(acc.abs() <= peak * (1.0 + 1e-6), "{acc} > {peak}");
        }
    }
}
