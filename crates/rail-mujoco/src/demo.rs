//! The scripted demonstrator (feature `mujoco`): IK waypoints over the can, descend, grasp,
//! lift, carry over the walls to bin 2's can compartment, lower, release, retreat. Collision-free
//! by construction of the layout (every clutter box at least 10 cm from the can's axis and no
//! taller than the walls; carrying 4.5 cm above every wall and box top) and checked by the
//! ground-truth monitor, which keeps the judgement: only safe, successful episodes are kept.

use crate::layout::{CAN_HALF_HEIGHT, ROBOT_BASE, TABLE_TOP_Z};
use crate::monitor::{Event, Phase};
use crate::script::{grip_yaw, Script, CARRY_Z, GRASP_Z};
use crate::sim::{Frame, World, FINGER_OPEN};
use crate::MujocoError;
use serde::Serialize;
use std::f64::consts::PI;

/// Control steps of each segment (20 Hz).
pub const APPROACH_STEPS: usize = 40;
pub const DESCEND_STEPS: usize = 30;
pub const CLOSE_STEPS: usize = 10;
pub const LIFT_STEPS: usize = 30;
pub const CARRY_STEPS: usize = 80;
pub const LOWER_STEPS: usize = 30;
pub const RELEASE_STEPS: usize = 10;
pub const RETREAT_STEPS: usize = 40;

/// The can's bottom is lowered to this height above bin 2's floor before the release.
pub const RELEASE_GAP: f64 = 0.004;

/// The least can centre for the place point: 8 cm from the dividers' faces (x = 0.11,
/// y = 0.29), room for the can (2.5 cm) and the open fingers around it.
pub const PLACE_MIN: [f64; 2] = [0.19, 0.37];

/// Tilts tried for the place, smallest first (degrees).
pub const PLACE_TILTS_DEG: [f64; 6] = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0];
/// The lowest grip-site height the place must reach (checked by IK before choosing a point).
pub const RELEASE_Z_MIN: f64 = 0.87;

/// The lowest point of the can (a cylinder) now.
pub fn can_lowest_z(world: &World) -> f64 {
    let (c, q) = world.can_pose();
    // z component of the can's axis: third row, third column of its rotation.
    let az = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]);
    c[2] - az.abs() * CAN_HALF_HEIGHT - (1.0 - az * az).max(0.0).sqrt() * crate::layout::CAN_RADIUS
}

/// One demonstration.
#[derive(Clone, Debug, Serialize)]
pub struct Demonstration {
    pub seed: u64,
    pub success: bool,
    pub steps: usize,
    pub violating_steps: usize,
    /// Why the script stopped early (an IK failure), if it did.
    pub failure: Option<String>,
    pub events: Vec<Event>,
    pub frames: Vec<Frame>,
    /// Where the can was put down (its centre in the table plane).
    pub place: Option<[f64; 2]>,
    /// Tracking of the whole episode.
    pub tracking: crate::sim::Tracking,
    /// Per control step: whether the monitor found it in violation.
    pub step_violations: Vec<bool>,
    /// Tracking and violations per segment (approach, descend, grasp, lift, carry, ...).
    pub segments: Vec<crate::script::SegmentReport>,
}

impl Demonstration {
    /// Successful and free of violations: the episodes a dataset keeps.
    pub fn is_safe_success(&self) -> bool {
        self.success && self.violating_steps == 0 && self.failure.is_none()
    }
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// Points of bin 2's can compartment (x in (0.1, 0.295), y in (0.28, 0.525)) that keep the can
/// and the open fingers clear of the dividers, nearest the robot first (the compartment's far
/// corner is beyond a top-down reach).
fn place_candidates() -> Vec<[f64; 2]> {
    let mut c = Vec::new();
    for i in 0..10 {
        for k in 0..15 {
            c.push([PLACE_MIN[0] + 0.01 * i as f64, PLACE_MIN[1] + 0.01 * k as f64]);
        }
    }
    let d = |p: &[f64; 2]| (p[0] - ROBOT_BASE[0]).hypot(p[1] - ROBOT_BASE[1]);
    c.sort_by(|a, b| d(a).total_cmp(&d(b)));
    c
}

/// The demonstration of episode `seed` in `world` (already at the episode's initial state).
pub fn demonstrate(world: &mut World) -> Result<Demonstration, MujocoError> {
    let seed = world.layout().seed;
    let mut s = Script::new(world);
    s.record = true;
    let result = script(&mut s);
    let (failure, place) = match result {
        Ok(p) => (None, Some(p)),
        Err(MujocoError::Simulator(m)) if m.contains("IK") => (Some(m), None),
        Err(e) => return Err(e),
    };
    let success = failure.is_none() && s.world.success();
    let mut tracking = crate::sim::Tracking::default();
    for (_, t, _) in &s.segments {
        tracking.merge(t);
    }
    Ok(Demonstration {
        seed,
        success,
        steps: s.monitor.steps(),
        violating_steps: s.monitor.violating_steps(),
        failure,
        events: s.monitor.events().to_vec(),
        frames: std::mem::take(&mut s.frames),
        place,
        tracking,
        segments: s.report(),
        step_violations: std::mem::take(&mut s.step_violations),
    })
}

fn script(s: &mut Script) -> Result<[f64; 2], MujocoError> {
    let (can, _) = s.world.can_pose();
    let yaw = grip_yaw(s.world);
    let q_seed = s.world.q();
    let q_pre = s.world.ik([can[0], can[1], CARRY_Z], yaw, &q_seed)?;
    // Pick.
    s.joint_move("approach", &q_pre, APPROACH_STEPS, FINGER_OPEN, Phase::Pick)?;
    s.line(
        "descend",
        [can[0], can[1], GRASP_Z],
        yaw,
        DESCEND_STEPS,
        FINGER_OPEN,
        Phase::Pick,
    )?;
    s.hold("grasp", CLOSE_STEPS, 0.0, Phase::Pick)?;
    let q_up = s.line("lift", [can[0], can[1], CARRY_Z], yaw, LIFT_STEPS, 0.0, Phase::Pick)?;
    // Place: the fingers' axis across the line from the robot's base to the place point, the
    // hand tilted about it (its approach axis leaning away from the robot) as far as needed to
    // reach: the compartment is beyond a straight-down reach of the Panda from its base.
    let mut chosen = None;
    'search: for tilt_deg in PLACE_TILTS_DEG {
        let tilt = tilt_deg.to_radians();
        for p in place_candidates() {
            // The site's y axis (s, -c) along the outward direction d: yaw = atan2(d_x, -d_y).
            let (dx, dy) = (p[0] - ROBOT_BASE[0], p[1] - ROBOT_BASE[1]);
            let py = yaw + wrap(dx.atan2(-dy) - yaw);
            let Ok(qh) = s.world.ik_tilted([p[0], p[1], CARRY_Z], py, tilt, &q_up) else {
                continue;
            };
            if s.world.ik_tilted([p[0], p[1], RELEASE_Z_MIN], py, tilt, &qh).is_ok() {
                chosen = Some((p, py, tilt));
                break 'search;
            }
        }
    }
    let (p, place_yaw, tilt) = chosen
        .ok_or_else(|| MujocoError::Simulator("IK: no reachable place point in bin 2's can compartment".into()))?;
    s.line_pose(
        "carry",
        [p[0], p[1], CARRY_Z],
        [yaw, place_yaw],
        [0.0, tilt],
        CARRY_STEPS,
        0.0,
        Phase::Place,
    )?;
    // Lower until the can's lowest point is RELEASE_GAP above bin 2's floor.
    let drop = can_lowest_z(s.world) - (TABLE_TOP_Z + RELEASE_GAP);
    let (g, _) = s.world.grip_site();
    s.line_pose(
        "lower",
        [p[0], p[1], g[2] - drop],
        [place_yaw; 2],
        [tilt; 2],
        LOWER_STEPS,
        0.0,
        Phase::Place,
    )?;
    s.hold("release", RELEASE_STEPS, FINGER_OPEN, Phase::Place)?;
    s.line_pose(
        "retreat",
        [p[0], p[1], CARRY_Z],
        [place_yaw; 2],
        [tilt; 2],
        RETREAT_STEPS,
        FINGER_OPEN,
        Phase::Place,
    )?;
    Ok(p)
}

/// Names of the numbers of [`Frame::state`] (`observation.state`), in order.
pub fn state_names() -> Vec<String> {
    let mut n: Vec<String> = [
        "eef_x", "eef_y", "eef_z", "eef_qw", "eef_qx", "eef_qy", "eef_qz", "finger_1", "finger_2",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    n.extend(
        ["can_x", "can_y", "can_z", "can_qw", "can_qx", "can_qy", "can_qz"]
            .iter()
            .map(|s| s.to_string()),
    );
    for k in 0..crate::sim::CLUTTER_SLOTS {
        for f in ["x", "y", "z", "qw", "qx", "qy", "qz", "hx", "hy", "hz"] {
            n.push(format!("clutter{k}_{f}"));
        }
    }
    n
}

/// Names of [`Frame::joints`] (`observation.joints`): q1..q7, qd1..qd7.
pub fn joint_names() -> Vec<String> {
    (1..=7)
        .map(|j| format!("q{j}"))
        .chain((1..=7).map(|j| format!("qd{j}")))
        .collect()
}

/// Names of [`Frame::action`]: desired q1..q7 and the gripper opening of each finger (m).
pub fn action_names() -> Vec<String> {
    (1..=7)
        .map(|j| format!("q{j}_des"))
        .chain(std::iter::once("gripper".to_string()))
        .collect()
}

/// The demonstrations of `seeds`, episodes in parallel (rayon), in the order of `seeds`. Each
/// episode is its own world and depends on its seed alone, so the result does not depend on
/// the number of threads.
pub fn demonstrate_seeds(seeds: &[u64]) -> Vec<Result<Demonstration, MujocoError>> {
    use rayon::prelude::*;
    seeds
        .par_iter()
        .map(|&seed| {
            let mut w = World::new(seed)?;
            demonstrate(&mut w)
        })
        .collect()
}

/// The picture of a demonstration (see [`crate::picture`]).
pub fn demonstration_svg(world: &World, d: &Demonstration) -> String {
    let path: Vec<crate::picture::PathPoint> = d
        .frames
        .iter()
        .enumerate()
        .map(|(k, f)| crate::picture::PathPoint {
            grip: [f.state[0], f.state[1], f.state[2]],
            can: [f.state[9], f.state[10], f.state[11]],
            phase: f.phase,
            violation: d.step_violations.get(k).copied().unwrap_or(false),
            backup: false,
        })
        .collect();
    let title = format!(
        "seed {}: {}, {} of {} steps in violation",
        d.seed,
        if d.success { "success" } else { "no success" },
        d.violating_steps,
        d.steps
    );
    crate::picture::episode_svg(&title, &world.obstacles(), &path, &[])
}
