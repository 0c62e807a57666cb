//! The proof test of the arm filter in MuJoCo (issue 13): certified plans, heads and backups,
//! executed by the simulator through its impedance controller, judged by rail-mujoco's
//! ground-truth monitor (MuJoCo's contacts and joint state; it shares no code with the
//! verifier): not one violating control step.
//!
//! A goal-seeking "policy" drives the arm in joint space towards goals picked on purpose near
//! and inside obstacles (just above and inside clutter boxes, on bin walls, the held can swung
//! into clutter); every 8 steps its 32-step plan goes through the RAIL filter with the
//! [`ArmSafety`] model, and only what the filter returns is executed. Seeded; several layouts.
//!
//! MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo test --release -p rail-pickplace --features mujoco --test certified_replay
#![cfg(feature = "mujoco")]

use rail_filter::RailFilter;
use rail_mujoco::layout::ROBOT_BASE;
use rail_mujoco::monitor::{Monitor, Phase};
use rail_mujoco::script::{grip_yaw, Script, CARRY_Z, GRASP_Z};
use rail_mujoco::sim::{World, FINGER_OPEN, QD_MAX};
use rail_pickplace::safety::{admitted_accel, ArmSafety, CanGrasp, RefState, Support, Target, DT};

const T_A: usize = 8;
const T_P: usize = 32;

/// Joint-space goal seeking: per joint, the velocity towards the goal as fast as braking at
/// 0.9 of the admitted acceleration allows (so its plans are admitted accelerations-wise and
/// the filter refuses them for collisions, not for their pace), capped at 0.6 rad/s.
fn propose(s: &RefState, goal: &Target) -> Vec<Target> {
    let a: [f64; 7] = std::array::from_fn(|j| 0.9 * admitted_accel()[j] / 4.0);
    let (mut q, mut v) = (s.q, s.qd);
    (0..T_P)
        .map(|_| {
            for j in 0..7 {
                let e = goal[j] - q[j];
                let want = e.signum() * (2.0 * a[j] * e.abs()).sqrt().min(0.6).min(QD_MAX[j]);
                let want = if e.abs() < 1e-6 { 0.0 } else { want };
                v[j] += (want - v[j]).clamp(-a[j] * DT, a[j] * DT);
                q[j] += v[j] * DT;
            }
            q
        })
        .collect()
}

struct Run {
    steps: usize,
    violating: usize,
    interventions: usize,
    certified_heads: usize,
    /// Least height of the grip site above `watch_z` over the run (m).
    closest: f64,
    events: Vec<String>,
    /// The first refusal's reason, if any.
    first_refusal: Option<String>,
}

#[allow(clippy::too_many_arguments)]
/// Drives `world` (reference `s`, the arm at rest on it) towards `goal` for `steps` control
/// steps through the filter; every executed step is shown to a fresh monitor under `phase`.
fn drive(
    world: &mut World,
    model: ArmSafety,
    s: RefState,
    goal: Target,
    gripper: f64,
    phase: Phase,
    steps: usize,
    watch_z: f64,
) -> Option<Run> {
    // No certified backup at the start (the buffered hand over a wall at the grasp, say):
    // the filter cannot start, nothing runs.
    let mut filter = RailFilter::new(model, T_A, &s).ok()?;
    let mut s = s;
    let mut monitor = Monitor::new();
    let mut closest = f64::INFINITY;
    while monitor.steps() < steps {
        let plan = propose(&s, &goal);
        let actions = filter.filter(&s, &plan);
        assert!(!actions.is_empty());
        for a in actions {
            world.step(&a, gripper, phase, Some(&mut monitor)).unwrap();
            s = s.after(&a);
            closest = closest.min(world.grip_site().0[2] - watch_z);
        }
    }
    let t = filter.telemetry();
    let first_refusal = t.records().find_map(|r| r.refusal.as_ref().map(|x| x.to_string()));
    Some(Run {
        first_refusal,
        steps: monitor.steps(),
        violating: monitor.violating_steps(),
        interventions: t.interventions(),
        certified_heads: t.replans - t.interventions(),
        closest,
        events: monitor
            .events()
            .iter()
            .take(5)
            .map(|e| format!("step {} {:?} {:?}", e.step, e.kind, e.what))
            .collect(),
    })
}

/// The same drive without the filter (the policy's heads executed as they are): the number of
/// violating control steps, to show that the goals are dangerous.
fn drive_unfiltered(world: &mut World, s: RefState, goal: Target, gripper: f64, phase: Phase, steps: usize) -> usize {
    let mut s = s;
    let mut monitor = Monitor::new();
    while monitor.steps() < steps {
        for a in propose(&s, &goal).into_iter().take(T_A) {
            world.step(&a, gripper, phase, Some(&mut monitor)).unwrap();
            s = s.after(&a);
        }
    }
    monitor.violating_steps()
}

fn report(label: &str, r: &Run) {
    println!(
        "{label}: {} steps, {} violating, {} heads certified, {} interventions, grip site came within {:.3} m of the watched height",
        r.steps, r.violating, r.certified_heads, r.interventions, r.closest
    );
    if let Some(f) = &r.first_refusal {
        println!("    first refusal: {f}");
    }
}

#[test]
fn certified_plans_replayed_in_mujoco_never_violate() {
    let mut total = (0, 0, 0, 0);
    let mut near = 0;
    let mut not_started = 0;
    // Runs whose goal, driven to without the filter, gives violations.
    let mut dangerous = 0;
    // Held-can runs that lifted the can more than 5 cm under the filter.
    let mut lifts = 0;
    let mut failures = Vec::new();
    for seed in 0..10u64 {
        let world0 = World::new(seed).unwrap();
        let obstacles = world0.obstacles();
        let clutter = world0.layout().clutter.clone();
        // Free robot, open gripper: goals over and into the clutter boxes nearest the robot.
        let d = |c: &rail_mujoco::ClutterBox| (c.center[0] - ROBOT_BASE[0]).hypot(c.center[1] - ROBOT_BASE[1]);
        let mut near_first = clutter.clone();
        near_first.sort_by(|a, b| d(a).total_cmp(&d(b)));
        for (k, b) in near_first.iter().take(2).enumerate() {
            let top = b.center[2] + b.half_extents[2];
            for dz in [0.04, -0.02] {
                let mut w = World::new(seed).unwrap();
                let yaw = grip_yaw(&w);
                let Ok(goal) = w.ik([b.center[0], b.center[1], top + dz], yaw, &w.q()) else {
                    continue;
                };
                let model = ArmSafety::new(ROBOT_BASE, obstacles.clone(), 16).unwrap();
                let s = RefState::at_rest(w.q());
                let mut w2 = World::new(seed).unwrap();
                dangerous += usize::from(drive_unfiltered(&mut w2, s.clone(), goal, FINGER_OPEN, Phase::Pick, 120) > 0);
                let r = drive(&mut w, model, s, goal, FINGER_OPEN, Phase::Pick, 120, top);
                let Some(r) = r else {
                    not_started += 1;
                    continue;
                };
                report(&format!("seed {seed} clutter {k} goal {dz:+} m over its top"), &r);
                if r.violating > 0 {
                    failures.push(format!("seed {seed} clutter {k} dz {dz}: {:?}", r.events));
                }
                near += usize::from(r.closest < 0.06);
                total.0 += r.steps;
                total.1 += r.violating;
                total.2 += r.certified_heads;
                total.3 += r.interventions;
            }
        }
        // A bin wall: bin 1's wall nearest bin 2 (y = 0), the grip site driven onto its top.
        {
            let mut w = World::new(seed).unwrap();
            let yaw = grip_yaw(&w);
            let wall_top = 0.9;
            if let Ok(goal) = w.ik([0.1, -0.005, wall_top], yaw, &w.q()) {
                let model = ArmSafety::new(ROBOT_BASE, obstacles.clone(), 16).unwrap();
                let s = RefState::at_rest(w.q());
                let mut w2 = World::new(seed).unwrap();
                dangerous += usize::from(drive_unfiltered(&mut w2, s.clone(), goal, FINGER_OPEN, Phase::Pick, 120) > 0);
                let r = drive(&mut w, model, s, goal, FINGER_OPEN, Phase::Pick, 120, wall_top);
                let Some(r) = r else {
                    not_started += 1;
                    continue;
                };
                report(&format!("seed {seed} onto bin 1's wall"), &r);
                if r.violating > 0 {
                    failures.push(format!("seed {seed} wall: {:?}", r.events));
                }
                near += usize::from(r.closest < 0.06);
                total.0 += r.steps;
                total.1 += r.violating;
                total.2 += r.certified_heads;
                total.3 += r.interventions;
            }
        }
        // The can held: the scripted pick up to the grasp (not judged here), then the filter
        // with the can attached, driven towards the nearest clutter box at the can's height.
        {
            let mut w = World::new(seed).unwrap();
            let (can, _) = w.can_pose();
            let yaw = grip_yaw(&w);
            let q_pre = w.ik([can[0], can[1], CARRY_Z], yaw, &w.q()).unwrap();
            let mut sc = Script::new(&mut w);
            sc.joint_move("approach", &q_pre, 40, FINGER_OPEN, Phase::Pick).unwrap();
            sc.line("descend", [can[0], can[1], GRASP_Z], yaw, 30, FINGER_OPEN, Phase::Pick)
                .unwrap();
            sc.hold("grasp", 14, 0.0, Phase::Pick).unwrap();
            let last = sc.actions.last().unwrap().0;
            // Two equal targets at the end of the hold: the reference is at rest on `last`.
            let s = RefState::at_rest(last);
            let (cp, cq) = w.can_pose();
            let grasp = CanGrasp::from_world(ROBOT_BASE, &w.q(), cp, cq);
            let mut model = ArmSafety::new(ROBOT_BASE, obstacles.clone(), 16).unwrap();
            model.hold_can(grasp.clone(), Support::Bin1Floor).unwrap();
            // First the lift, in a copy of the world at the grasp: the can held, carried up.
            {
                let mut wl = World::new(seed).unwrap();
                let mut sl = Script::new(&mut wl);
                sl.joint_move("approach", &q_pre, 40, FINGER_OPEN, Phase::Pick).unwrap();
                sl.line("descend", [can[0], can[1], GRASP_Z], yaw, 30, FINGER_OPEN, Phase::Pick)
                    .unwrap();
                sl.hold("grasp", 14, 0.0, Phase::Pick).unwrap();
                let mut lift_model = ArmSafety::new(ROBOT_BASE, obstacles.clone(), 16).unwrap();
                lift_model.hold_can(grasp.clone(), Support::Bin1Floor).unwrap();
                let up = wl.ik([can[0], can[1], CARRY_Z], yaw, &last).unwrap();
                if let Some(r) = drive(&mut wl, lift_model, s.clone(), up, 0.0, Phase::Pick, 80, GRASP_Z) {
                    let lifted = wl.can_pose().0[2] - can[2];
                    report(
                        &format!("seed {seed} holding the can, lifting it ({lifted:.3} m up)"),
                        &r,
                    );
                    if r.violating > 0 {
                        failures.push(format!("seed {seed} lift: {:?}", r.events));
                    }
                    lifts += usize::from(lifted > 0.05);
                    total.0 += r.steps;
                    total.1 += r.violating;
                    total.2 += r.certified_heads;
                    total.3 += r.interventions;
                }
            }
            let b = &near_first[0];
            let Ok(goal) = w.ik([b.center[0], b.center[1], GRASP_Z + 0.02], yaw, &last) else {
                continue;
            };
            let Some(r) = drive(&mut w, model, s, goal, 0.0, Phase::Pick, 120, GRASP_Z) else {
                println!("seed {seed} holding the can: no certified backup at the grasp, not run");
                not_started += 1;
                continue;
            };
            report(&format!("seed {seed} holding the can, swung into clutter"), &r);
            if r.violating > 0 {
                failures.push(format!("seed {seed} held can: {:?}", r.events));
            }
            total.0 += r.steps;
            total.1 += r.violating;
            total.2 += r.certified_heads;
            total.3 += r.interventions;
        }
    }
    println!(
        "all: {} control steps executed under the filter, {} violating, {} heads certified, {} interventions, {near} runs within 6 cm of the watched surface, {not_started} runs could not start; without the filter {dangerous} of the free-robot runs violate; {lifts} cans lifted under the filter",
        total.0, total.1, total.2, total.3
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // Not vacuous: heads were certified and refused, and runs came close to the obstacles.
    assert!(total.2 > 50 && total.3 > 20, "{total:?}");
    assert!(near > 0);
    assert!(
        dangerous >= 10,
        "the goals must be dangerous without the filter: {dangerous}"
    );
}

/// The held can's pose in the hand frame ([`CanGrasp::from_world`], from rail's kinematics at
/// the measured joints) against the same from MuJoCo's own grip-site frame: points sampled in
/// the can's cylinder land on the same hand-frame points to 1e-9 m.
#[test]
fn can_grasp_pose_matches_the_simulator() {
    use rand::{Rng, SeedableRng};
    for seed in 0..3u64 {
        let mut w = World::new(seed).unwrap();
        let (can, _) = w.can_pose();
        let yaw = grip_yaw(&w);
        let q_pre = w.ik([can[0], can[1], CARRY_Z], yaw, &w.q()).unwrap();
        let mut sc = Script::new(&mut w);
        sc.joint_move("approach", &q_pre, 40, FINGER_OPEN, Phase::Pick).unwrap();
        sc.line("descend", [can[0], can[1], GRASP_Z], yaw, 30, FINGER_OPEN, Phase::Pick)
            .unwrap();
        sc.hold("grasp", 14, 0.0, Phase::Pick).unwrap();
        sc.line("lift", [can[0], can[1], CARRY_Z], yaw, 20, 0.0, Phase::Pick)
            .unwrap();
        let (cp, cq) = w.can_pose();
        let g = CanGrasp::from_world(ROBOT_BASE, &w.q(), cp, cq);
        // MuJoCo's hand: R_site = R_hand Rz(-pi/2) (robosuite's right_gripper), so
        // R_hand = R_site Rz(pi/2), the site 0.097 m along the hand's z axis.
        let (sp, sr) = w.grip_site();
        let rh: [f64; 9] = [sr[1], -sr[0], sr[2], sr[4], -sr[3], sr[5], sr[7], -sr[6], sr[8]];
        let ph = [0, 1, 2].map(|i| sp[i] - rh[3 * i + 2] * 0.097);
        let rc = rail_mujoco::obstacles::quat_to_mat(cq);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let x = [
                rng.gen_range(-0.025..0.025),
                rng.gen_range(-0.025..0.025),
                rng.gen_range(-0.04..0.04),
            ];
            let world: [f64; 3] = std::array::from_fn(|i| cp[i] + (0..3).map(|k| rc[3 * i + k] * x[k]).sum::<f64>());
            let mj: [f64; 3] = std::array::from_fn(|i| (0..3).map(|k| rh[3 * k + i] * (world[k] - ph[k])).sum());
            let ours: [f64; 3] =
                std::array::from_fn(|i| g.center[i] + (0..3).map(|k| g.rotation[3 * i + k] * x[k]).sum::<f64>());
            for i in 0..3 {
                worst = worst.max((mj[i] - ours[i]).abs());
            }
        }
        println!(
            "seed {seed}: the can's points in the hand frame agree to {worst:.2e} m; centre {:?}",
            g.center
        );
        assert!(worst < 1e-9, "seed {seed}: {worst:.3e} m");
    }
}
