//! Scripted motions in the world (feature `mujoco`): joint-space moves and straight Cartesian
//! lines of the grip site (IK at every 20 Hz knot), each on a smooth (cosine) time profile,
//! every control step shown to the monitor. The building blocks of the scripted pick and the
//! scripted collision of the tests, and of the demonstrator.

use crate::monitor::{Monitor, Phase};
use crate::sim::{Tracking, World};
use crate::MujocoError;
use serde::Serialize;

/// Height of the grip site when the fingers close on the can: the pads' centres are 3.6 mm above
/// the grip site, so they hold the can 1.6 cm below its top (0.90), and the hand's lowest point
/// (3.1 cm above the grip site) stays above the bin walls (0.90) and every clutter box.
pub const GRASP_Z: f64 = 0.875;
/// Height of the grip site when carrying.
pub const CARRY_Z: f64 = 1.0;

/// Scripted motions use at most this fraction of each joint's speed and acceleration limit
/// (speed from the 20 Hz targets' differences, acceleration as the controller's cubic through
/// them peaks: 4 times their second difference / dt^2), leaving the rest to tracking.
pub const PACE: f64 = 0.5;
/// The longest scripted segment (100 s).
pub const MAX_SEGMENT_STEPS: usize = 2000;

/// The targets `make(n)` gives for `n` steps (at least 1), with `n` raised until their finite
/// differences (from `prev`, the last target) keep within [`PACE`] of the joint speed and
/// acceleration limits; an error beyond [`MAX_SEGMENT_STEPS`].
fn paced(
    prev: &[f64; 7],
    n: usize,
    mut make: impl FnMut(usize) -> Result<Vec<[f64; 7]>, MujocoError>,
) -> Result<Vec<[f64; 7]>, MujocoError> {
    use crate::controller::CONTROL_DT;
    use crate::sim::{QDD_MAX, QD_MAX};
    let mut n = n.max(1);
    loop {
        let t = make(n)?;
        let mut ratio: f64 = 0.0;
        let mut q = vec![*prev];
        q.extend_from_slice(&t);
        // The motion starts and ends at rest: pad both ends.
        q.insert(0, *prev);
        q.push(*t.last().unwrap_or(prev));
        for k in 1..q.len() - 1 {
            for j in 0..7 {
                let v = (q[k + 1][j] - q[k][j]).abs() / CONTROL_DT;
                // The controller's cubic between targets peaks at 4 times the second
                // difference (q'' at the start of a step is 4 (d_k - d_(k-1)) / T^2).
                let a = 4.0 * (q[k + 1][j] - 2.0 * q[k][j] + q[k - 1][j]).abs() / (CONTROL_DT * CONTROL_DT);
                ratio = ratio.max(v / (PACE * QD_MAX[j])).max((a / (PACE * QDD_MAX[j])).sqrt());
            }
        }
        if ratio <= 1.0 {
            return Ok(t);
        }
        if n >= MAX_SEGMENT_STEPS {
            return Err(MujocoError::Simulator(format!(
                "a scripted segment needs more than {MAX_SEGMENT_STEPS} steps to keep within the joint limits"
            )));
        }
        n = ((n as f64 * ratio).ceil() as usize).clamp(n + 1, MAX_SEGMENT_STEPS);
    }
}

fn smooth(s: f64) -> f64 {
    0.5 - 0.5 * (std::f64::consts::PI * s).cos()
}

/// A scripted run: the world, its monitor, and the tracking figures of each segment.
pub struct Script<'a> {
    pub world: &'a mut World,
    pub monitor: Monitor,
    /// (segment label, tracking over it, violating control steps in it)
    pub segments: Vec<(String, Tracking, usize)>,
    /// Every commanded arm target and gripper command, in order (20 Hz).
    pub actions: Vec<([f64; 7], f64)>,
    /// The observation before each action (when recording).
    pub frames: Vec<crate::sim::Frame>,
    pub record: bool,
    /// Per control step: whether the monitor found it in violation.
    pub step_violations: Vec<bool>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SegmentReport {
    pub label: String,
    pub tracking: Tracking,
    pub violating_steps: usize,
}

impl<'a> Script<'a> {
    pub fn new(world: &'a mut World) -> Script<'a> {
        Script {
            world,
            monitor: Monitor::new(),
            segments: Vec::new(),
            actions: Vec::new(),
            frames: Vec::new(),
            record: false,
            step_violations: Vec::new(),
        }
    }

    fn run(&mut self, label: &str, targets: Vec<[f64; 7]>, gripper: f64, phase: Phase) -> Result<(), MujocoError> {
        let before = self.monitor.violating_steps();
        let mut tr = Tracking::default();
        for q in targets {
            if self.record {
                let mut f = self.world.frame();
                f.action = q
                    .iter()
                    .copied()
                    .chain([gripper.clamp(0.0, crate::sim::FINGER_OPEN)])
                    .collect();
                f.phase = phase;
                self.frames.push(f);
            }
            let v0 = self.monitor.violating_steps();
            tr.merge(&self.world.step(&q, gripper, phase, Some(&mut self.monitor))?);
            self.step_violations.push(self.monitor.violating_steps() > v0);
            self.actions.push((q, gripper));
        }
        self.segments
            .push((label.to_string(), tr, self.monitor.violating_steps() - before));
        Ok(())
    }

    /// `n` control steps from the current target to `goal` in joint space.
    pub fn joint_move(
        &mut self,
        label: &str,
        goal: &[f64; 7],
        n: usize,
        gripper: f64,
        phase: Phase,
    ) -> Result<(), MujocoError> {
        // From the last target (where the controller is heading), not the measured joints.
        let start = self.actions.last().map(|a| a.0).unwrap_or_else(|| self.world.q());
        let prev = start;
        let targets = paced(&prev, n, |n| {
            Ok((1..=n)
                .map(|k| {
                    let s = smooth(k as f64 / n as f64);
                    std::array::from_fn(|j| start[j] + s * (goal[j] - start[j]))
                })
                .collect())
        })?;
        self.run(label, targets, gripper, phase)
    }

    /// `n` control steps moving the grip site on a straight line to `goal`, pointing down at
    /// `yaw`; returns the final joint target.
    pub fn line(
        &mut self,
        label: &str,
        goal: [f64; 3],
        yaw: f64,
        n: usize,
        gripper: f64,
        phase: Phase,
    ) -> Result<[f64; 7], MujocoError> {
        self.line_turning(label, goal, yaw, yaw, n, gripper, phase)
    }

    /// As [`Script::line`], the yaw turning from `yaw_from` to `yaw_to` on the way.
    #[allow(clippy::too_many_arguments)]
    pub fn line_turning(
        &mut self,
        label: &str,
        goal: [f64; 3],
        yaw_from: f64,
        yaw_to: f64,
        n: usize,
        gripper: f64,
        phase: Phase,
    ) -> Result<[f64; 7], MujocoError> {
        self.line_pose(label, goal, [yaw_from, yaw_to], [0.0, 0.0], n, gripper, phase)
    }

    /// As [`Script::line`], yaw and tilt (see [`World::ik_tilted`]) moving from their first to
    /// their second value on the way.
    #[allow(clippy::too_many_arguments)]
    pub fn line_pose(
        &mut self,
        label: &str,
        goal: [f64; 3],
        yaw: [f64; 2],
        tilt: [f64; 2],
        n: usize,
        gripper: f64,
        phase: Phase,
    ) -> Result<[f64; 7], MujocoError> {
        // From the grip site of the last target (where the controller is heading).
        let seed0 = self.actions.last().map(|a| a.0).unwrap_or_else(|| self.world.q());
        let (start, _) = self.world.grip_site_at(&seed0);
        let world = &mut *self.world;
        let targets = paced(&seed0, n, |n| {
            let mut seed = seed0;
            let mut t = Vec::with_capacity(n);
            for k in 1..=n {
                let s = smooth(k as f64 / n as f64);
                let p = std::array::from_fn(|i| start[i] + s * (goal[i] - start[i]));
                seed = world.ik_tilted(
                    p,
                    yaw[0] + s * (yaw[1] - yaw[0]),
                    tilt[0] + s * (tilt[1] - tilt[0]),
                    &seed,
                )?;
                t.push(seed);
            }
            Ok(t)
        })?;
        let seed = *targets.last().unwrap_or(&seed0);
        self.run(label, targets, gripper, phase)?;
        Ok(seed)
    }

    /// `n` control steps holding the last target while the gripper goes to `gripper`.
    pub fn hold(&mut self, label: &str, n: usize, gripper: f64, phase: Phase) -> Result<(), MujocoError> {
        let q = self.actions.last().map(|a| a.0).unwrap_or_else(|| self.world.q());
        self.run(label, vec![q; n], gripper, phase)
    }

    pub fn report(&self) -> Vec<SegmentReport> {
        self.segments
            .iter()
            .map(|(l, t, v)| SegmentReport {
                label: l.clone(),
                tracking: t.clone(),
                violating_steps: *v,
            })
            .collect()
    }
}

/// The yaw (about world z) of the grip site's x axis now.
pub fn grip_yaw(world: &World) -> f64 {
    let (_, r) = world.grip_site();
    r[3].atan2(r[0])
}

/// The scripted pick of the tests: over the can at carry height (joint move, 2 s), down to the
/// grasp height (1.5 s), close the gripper (0.5 s), lift back to carry height (1.5 s). All in
/// [`Phase::Pick`].
pub fn scripted_pick(script: &mut Script) -> Result<(), MujocoError> {
    let (can, _) = script.world.can_pose();
    let yaw = grip_yaw(script.world);
    let q_seed = script.world.q();
    let q_pre = script.world.ik([can[0], can[1], CARRY_Z], yaw, &q_seed)?;
    script.joint_move(
        "approach (free space)",
        &q_pre,
        40,
        crate::sim::FINGER_OPEN,
        Phase::Pick,
    )?;
    script.line(
        "descend to the can",
        [can[0], can[1], GRASP_Z],
        yaw,
        30,
        crate::sim::FINGER_OPEN,
        Phase::Pick,
    )?;
    script.hold("close the gripper", 10, 0.0, Phase::Pick)?;
    script.line("lift the can", [can[0], can[1], CARRY_Z], yaw, 30, 0.0, Phase::Pick)?;
    Ok(())
}
