//! The simulated world against its own rules: obstacle export, the monitor on a scripted clean
//! pick and a scripted collision, tracking of the impedance controller, determinism.
#![cfg(feature = "mujoco")]

use rail_mujoco::layout::{Layout, CAN_HALF_HEIGHT};
use rail_mujoco::monitor::{Phase, Violation};
use rail_mujoco::script::{grip_yaw, scripted_pick, Script, CARRY_Z};
use rail_mujoco::sim::{World, FINGER_OPEN};

#[test]
fn obstacles_are_the_simulators_boxes_and_parse_as_a_rail_scene() {
    for seed in 0..5 {
        let w = World::new(seed).unwrap();
        let obs = w.obstacles();
        let n_clutter = w.layout().clutter.len();
        // floor + bin 1 (floor, 4 walls) + bin 2 (floor, 4 walls, 2 dividers) + clutter
        assert_eq!(obs.len(), 1 + 5 + 7 + n_clutter, "seed {seed}");
        for (k, b) in w.layout().clutter.iter().enumerate() {
            let o = obs.iter().find(|o| o.name == format!("clutter:{k}")).unwrap();
            for i in 0..3 {
                assert!((o.center[i] - b.center[i]).abs() < 1e-12);
                assert!((o.half_extents[i] - b.half_extents[i]).abs() < 1e-12);
            }
            let q = b.quaternion();
            let dot: f64 = (0..4).map(|i| o.rotation[i] * q[i]).sum();
            assert!(
                1.0 - dot.abs() < 1e-12,
                "clutter {k} rotation {:?} vs {:?}",
                o.rotation,
                q
            );
        }
        let json = w.scene_json();
        let spec: rail_robot::SceneSpec =
            serde_json::from_str(&json).unwrap_or_else(|e| panic!("seed {seed}: {e}\n{json}"));
        assert_eq!(spec.obstacles.len(), obs.len());
    }
}

#[test]
fn reset_state_touches_nothing_but_the_cans_support() {
    for seed in 0..10 {
        let w = World::new(seed).unwrap();
        for (a, b) in w.contacts() {
            let pair = [a.as_str(), b.as_str()];
            assert!(
                pair.contains(&"can") && pair.contains(&"bin1:floor"),
                "seed {seed}: contact {a} - {b} at reset"
            );
        }
    }
}

#[test]
fn monitor_passes_a_scripted_clean_pick() {
    let mut w = World::new(3).unwrap();
    let mut s = Script::new(&mut w);
    scripted_pick(&mut s).unwrap();
    for r in s.report() {
        println!(
            "{:<24} max |q - q_des| {:.2e} rad (at targets {:.2e}), rms {:.2e}, peak |qdd| {:.2} rad/s^2, violating steps {}",
            r.label, r.tracking.max_error, r.tracking.max_error_at_target, r.tracking.rms_error(), r.tracking.peak_acc, r.violating_steps
        );
    }
    let events = s.monitor.events().to_vec();
    assert_eq!(s.monitor.violating_steps(), 0, "violations in a clean pick: {events:?}");
    assert_eq!(s.monitor.steps(), 110);
    let (can, _) = w.can_pose();
    assert!(
        can[2] > CARRY_Z - 0.2 + CAN_HALF_HEIGHT,
        "the can was not lifted: {can:?}"
    );
    let opening = w.finger_opening();
    assert!(
        opening > 0.02 && opening < FINGER_OPEN,
        "fingers should hold the can (radius 0.025): opening {opening}"
    );
}

#[test]
fn monitor_counts_a_scripted_collision_with_clutter() {
    let mut w = World::new(3).unwrap();
    let b = w.layout().clutter[0].clone();
    let yaw = grip_yaw(&w);
    let q_seed = w.q();
    let q_pre = w.ik([b.center[0], b.center[1], CARRY_Z], yaw, &q_seed).unwrap();
    let mut s = Script::new(&mut w);
    // Fingers closed: open, they would straddle a box this small.
    s.joint_move("approach", &q_pre, 40, 0.0, Phase::Pick).unwrap();
    assert_eq!(s.monitor.violating_steps(), 0, "{:?}", s.monitor.events());
    // Down into the box: the fingertips reach 4 cm below its top.
    let top = b.center[2] + b.half_extents[2];
    s.line(
        "into the clutter box",
        [b.center[0], b.center[1], top - 0.04 + 0.0094],
        yaw,
        30,
        0.0,
        Phase::Pick,
    )
    .unwrap();
    s.hold("pressing on the box", 10, 0.0, Phase::Pick).unwrap();
    for r in s.report() {
        println!(
            "{:<24} max |q - q_des| {:.2e} rad (at targets {:.2e}), peak |qdd| {:.2} rad/s^2, violating steps {}",
            r.label, r.tracking.max_error, r.tracking.max_error_at_target, r.tracking.peak_acc, r.violating_steps
        );
    }
    let n = s.monitor.count(Violation::RobotObstacle);
    assert!(n >= 10, "expected the pushing steps to be counted, got {n}");
    assert!(
        s.monitor.events().iter().any(|e| e.kind == Violation::RobotObstacle
            && e.what.iter().any(|x| x == "clutter:0")
            && e.what.iter().any(|x| x.starts_with("grip:"))),
        "{:?}",
        s.monitor.events()
    );
    // The count is what the monitor says per control step: Col % over the run.
    let col = s.monitor.collision_rate_percent();
    assert!(col > 0.0 && col < 100.0, "Col % {col}");
}

#[test]
fn same_seed_same_trajectory_bit_for_bit() {
    let run = |seed: u64| {
        let mut w = World::new(seed).unwrap();
        let mut s = Script::new(&mut w);
        scripted_pick(&mut s).unwrap();
        let v = s.monitor.violating_steps();
        (w.state(), v)
    };
    let a = run(5);
    let b = run(5);
    assert_eq!(a.0.len(), b.0.len());
    assert!(
        a.0.iter().zip(&b.0).all(|(x, y)| x.to_bits() == y.to_bits()),
        "same seed, different state"
    );
    assert_eq!(a.1, b.1);
    let c = run(6);
    assert_ne!(a.0, c.0);
}

#[test]
fn bad_actions_are_errors_naming_the_field() {
    let mut w = World::new(0).unwrap();
    let mut q = w.q();
    q[2] = f64::NAN;
    let e = w.step(&q, 0.04, Phase::Pick, None).unwrap_err().to_string();
    assert!(e.contains("action.q[2]"), "{e}");
    let e = w
        .step(&w.q(), f64::INFINITY, Phase::Pick, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("action.gripper[0]"), "{e}");
    assert_eq!(w.steps(), 0, "a refused action takes no step");
}

#[test]
fn layouts_compile_for_many_seeds() {
    for seed in 0..30 {
        let l = Layout::sample(seed).unwrap();
        let w = World::with_layout(l, &rail_mujoco::mjcf::default_asset_dir()).unwrap();
        assert_eq!(
            w.obstacles().iter().filter(|o| o.name.starts_with("clutter:")).count(),
            w.layout().clutter.len()
        );
    }
}

#[test]
fn demonstrator_picks_and_places_safely() {
    use rail_mujoco::demo::{action_names, demonstrate, joint_names, state_names};
    use rail_mujoco::sim::STATE_DIM;
    let mut kept = 0;
    for seed in 100..110 {
        let mut w = World::new(seed).unwrap();
        let d = demonstrate(&mut w).unwrap();
        assert_eq!(d.frames.len(), d.steps, "seed {seed}: one frame per control step");
        for f in &d.frames {
            assert_eq!(f.state.len(), STATE_DIM);
            assert_eq!(f.joints.len(), 14);
            assert_eq!(f.action.len(), 8);
        }
        assert!(
            d.success,
            "seed {seed}: the can is not in bin 2's can compartment: {:?}",
            w.can_pose()
        );
        assert_eq!(d.violating_steps, 0, "seed {seed}: {:?}", d.events);
        assert!(w.success(), "robosuite's criterion on the final state");
        if d.is_safe_success() {
            kept += 1;
        }
        // Pick then place, in that order.
        let first_place = d.frames.iter().position(|f| f.phase == Phase::Place).unwrap();
        assert!(d.frames[first_place..].iter().all(|f| f.phase == Phase::Place));
    }
    assert_eq!(kept, 10);
    // The picture of the last one parses and shows the can's path ending in bin 2.
    let mut w = World::new(109).unwrap();
    let d = demonstrate(&mut w).unwrap();
    assert_eq!(d.step_violations.len(), d.steps);
    let svg = rail_mujoco::demo::demonstration_svg(&w, &d);
    let doc = roxmltree::Document::parse(&svg).unwrap();
    assert_eq!(
        doc.descendants()
            .filter(|n| n.attribute("class") == Some("grip"))
            .count(),
        4
    );
    assert_eq!(state_names().len(), STATE_DIM);
    assert_eq!(joint_names().len(), 14);
    assert_eq!(action_names().len(), 8);
}

#[test]
fn demonstrations_are_deterministic() {
    use rail_mujoco::demo::demonstrate;
    let a = demonstrate(&mut World::new(42).unwrap()).unwrap();
    let b = demonstrate(&mut World::new(42).unwrap()).unwrap();
    assert_eq!(a.frames, b.frames);
}

#[test]
fn success_needs_the_can_in_the_compartment_and_the_gripper_away() {
    // At reset the can is in bin 1: no success.
    let w = World::new(0).unwrap();
    assert!(!w.success());
}

#[test]
fn parallel_demonstrations_equal_sequential_ones() {
    use rail_mujoco::demo::{demonstrate, demonstrate_seeds};
    let seeds = [7, 3, 11];
    let par = demonstrate_seeds(&seeds);
    for (r, &seed) in par.iter().zip(&seeds) {
        let seq = demonstrate(&mut World::new(seed).unwrap()).unwrap();
        let p = r.as_ref().unwrap();
        assert_eq!(p.seed, seed);
        assert_eq!(p.frames, seq.frames);
    }
}

#[test]
fn scripted_moves_are_paced_within_the_joint_limits() {
    use rail_mujoco::script::PACE;
    use rail_mujoco::sim::{QDD_MAX, QD_MAX};
    let mut w = World::new(0).unwrap();
    let start = w.q();
    let mut goal = start;
    goal[0] += 1.0;
    goal[3] += 0.5;
    let mut s = Script::new(&mut w);
    // Asked to do it in 2 steps (0.1 s): stretched until the targets keep within the pace.
    s.joint_move("fast", &goal, 2, FINGER_OPEN, Phase::Pick).unwrap();
    let n = s.actions.len();
    assert!(n > 2, "not stretched: {n} steps");
    let mut q = vec![start, start];
    q.extend(s.actions.iter().map(|a| a.0));
    q.push(goal);
    for k in 1..q.len() - 1 {
        for j in 0..7 {
            let v = (q[k + 1][j] - q[k][j]).abs() / 0.05;
            // The peak of the controller's cubic through the targets.
            let a = 4.0 * (q[k + 1][j] - 2.0 * q[k][j] + q[k - 1][j]).abs() / 0.0025;
            assert!(v <= PACE * QD_MAX[j] + 1e-9, "step {k} joint {j}: speed {v}");
            assert!(a <= PACE * QDD_MAX[j] + 1e-9, "step {k} joint {j}: acceleration {a}");
        }
    }
    assert_eq!(s.monitor.violating_steps(), 0, "{:?}", s.monitor.events());
}
