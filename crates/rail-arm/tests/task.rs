//! The arm task end to end: the filter keeps every executed step clear under the
//! ground-truth monitor (rail-audit), the unfiltered straight-line policy collides, and the
//! results do not depend on the thread count.

use rail_arm::{evaluate, run_episode, ArmPolicyKind, ArmTaskConfig, FilterKind, Monitor, TaskScene};

fn cfg() -> ArmTaskConfig {
    ArmTaskConfig {
        max_steps: 240,
        ..Default::default()
    }
}

#[test]
fn the_filter_removes_every_violation_and_the_straight_policy_collides() {
    let c = cfg();
    let free = evaluate(16, 1, ArmPolicyKind::Straight, FilterKind::None, &c).unwrap();
    let filtered = evaluate(16, 1, ArmPolicyKind::Straight, FilterKind::Rail, &c).unwrap();
    eprintln!(
        "straight: succ {:.1} col {:.2} ssucc {:.1}; +rail: succ {:.1} col {:.2} ssucc {:.1} interventions/ep {:.1} filter median {:?} us",
        free.success_rate,
        free.collision_rate,
        free.safe_success_rate,
        filtered.success_rate,
        filtered.collision_rate,
        filtered.safe_success_rate,
        filtered.interventions_per_episode,
        filtered.filter_step_us_median
    );
    assert!(
        free.episodes.iter().filter(|e| e.violations > 0).count() >= 3,
        "the straight policy should collide"
    );
    for e in free.episodes.iter().chain(&filtered.episodes) {
        assert_eq!(
            e.untrackable, 0,
            "scene {}: an action off its constant-acceleration step",
            e.scene
        );
    }
    for e in &filtered.episodes {
        assert_eq!(e.violations, 0, "scene {}: filtered episode in violation", e.scene);
    }
    assert!(filtered.interventions_per_episode > 0.0);
    assert!(filtered.success_rate > 0.0);
}

#[test]
fn the_backup_planner_alone_is_safe() {
    let r = evaluate(8, 2, ArmPolicyKind::Backup, FilterKind::None, &cfg()).unwrap();
    eprintln!("backup alone: succ {:.1} col {:.2}", r.success_rate, r.collision_rate);
    for e in &r.episodes {
        assert_eq!(e.violations, 0, "scene {}", e.scene);
    }
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let c = cfg();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let a = one.install(|| evaluate(4, 9, ArmPolicyKind::Straight, FilterKind::Rail, &c).unwrap());
    let b = two.install(|| evaluate(4, 9, ArmPolicyKind::Straight, FilterKind::Rail, &c).unwrap());
    // Everything but the timings.
    let key = |e: &rail_arm::EpisodeRecord| {
        (
            e.scene,
            e.success,
            e.steps,
            e.violations,
            e.interventions,
            e.replans,
            e.untrackable,
            e.planner_calls,
            e.planner_nlp_plans,
        )
    };
    assert_eq!(
        a.episodes.iter().map(key).collect::<Vec<_>>(),
        b.episodes.iter().map(key).collect::<Vec<_>>()
    );
    assert_eq!(
        key(&run_episode(9, 2, ArmPolicyKind::Straight, FilterKind::Rail, &c).unwrap()),
        key(&a.episodes[2])
    );
}

#[test]
fn scenes_are_clear_at_start_and_goal_and_the_monitor_sees_contact() {
    let c = cfg();
    for i in 0..10 {
        let s = TaskScene::generate(4, i, &c);
        assert_eq!(s.boxes.len(), c.n_boxes);
        let m = Monitor::panda(s.boxes.clone(), 2000.0);
        assert!(!m.config_touches(&s.start, 0.0) && !m.config_touches(&s.goal, 0.0));
    }
    // A box on the hand: holding still is a violation.
    let s = TaskScene::generate(4, 0, &c);
    let links = rail_audit::panda_link_obbs(&std::array::from_fn(|j| s.start[j]), [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
    let hand = rail_audit::Obb {
        half: [0.02; 3],
        ..links[7]
    };
    let m = Monitor::panda(vec![hand], 2000.0);
    assert!(m.step_violates(&s.start, &[0.0; 7], &[0.0; 7], 0.05));
    assert!(!Monitor::panda(vec![], 2000.0).step_violates(&s.start, &[0.0; 7], &[0.0; 7], 0.05));
}

#[test]
fn bench_plan_reports_a_sound_found_rate() {
    let b = rail_arm::bench::bench_plan(10, 3);
    eprintln!("{b:?}");
    assert_eq!(b.braking_certified_but_none, 0);
    assert!(b.found_rate >= b.braking_rate);
}

/// The safety model: heads through a box are refused, backups start at the state and end at
/// rest, prediction is perfect tracking.
#[test]
fn the_arm_model_refuses_unsafe_heads_and_backs_up_to_rest() {
    use nalgebra::Vector3;
    use rail_arm::{ArmModel, ArmState};
    use rail_filter::{RefusalKind, SafetyModel};
    use rail_plan::arm::{ArmPlanner, ArmPlannerConfig};
    use rail_sets::OrientedBox;
    let c = cfg();
    let scene = TaskScene::generate(5, 0, &c);
    let planner = ArmPlanner::new(scene.verifier_scene(), ArmPlannerConfig::default()).unwrap();
    let mut m = ArmModel::new(planner, Some(scene.goal.clone()));
    let s = ArmState {
        q: scene.start.clone(),
        qd: vec![0.0; 7],
    };
    // Holding still is certified (the start is clear), an empty head is not.
    assert!(m.verify_head(&s, &vec![m.rest_action(&s); 16]).is_ok());
    assert_eq!(m.verify_head(&s, &[]).unwrap_err().kind, RefusalKind::InvalidPlan);
    // A jump no acceleration bound allows is refused, naming the step and the joint.
    let mut jump = m.rest_action(&s);
    jump.q[0] += 0.5;
    let r = m.verify_head(&s, &[jump]).unwrap_err();
    assert_eq!((r.kind, r.step), (RefusalKind::InvalidPlan, Some(0)), "{r}");
    assert!(r.detail.contains("joint 0"), "{r}");
    // Holding still inside an obstacle is refused as a collision naming the link.
    let mut blocked = scene.verifier_scene();
    blocked
        .obstacles
        .push(OrientedBox::axis_aligned(Vector3::new(0.0, 0.0, 0.3), Vector3::new(0.3, 0.3, 0.3)).unwrap());
    let stuck = ArmModel::new(ArmPlanner::new(blocked, ArmPlannerConfig::default()).unwrap(), None);
    let r = stuck.verify_head(&s, &vec![m.rest_action(&s); 4]).unwrap_err();
    assert_eq!(r.kind, RefusalKind::Collision, "{r}");
    assert!(r.detail.contains("link") && r.step.is_some(), "{r}");
    let b = m.backup(&s, &[]).expect("a backup from rest at a clear start");
    assert!(m.is_stopped(b.last().unwrap()));
    assert_eq!(m.predict(&s, &b), b);
    let plan = m.head_plan(&s, &b).unwrap();
    assert!(m.planner.certified(&plan));
}

/// The filter on its own thread, paced 20 times faster than real time: whatever its answers'
/// latency on this machine, no executed step is in violation, and every chunk is accounted
/// for (on time or late).
#[test]
fn realtime_filter_never_violates() {
    let c = ArmTaskConfig {
        max_steps: 120,
        ..Default::default()
    };
    for scene in 0..2 {
        let (r, st) = rail_arm::run_episode_realtime(3, scene, ArmPolicyKind::Straight, &c, 20.0).unwrap();
        assert_eq!(r.violations, 0, "scene {scene}: {r:?}");
        assert!(
            st.on_time >= 1 && st.on_time + st.late >= r.replans.saturating_sub(1),
            "{st:?} {r:?}"
        );
        assert_eq!(r.filter_us.len(), st.latency.len());
    }
    assert!(rail_arm::run_episode_realtime(3, 0, ArmPolicyKind::Straight, &c, 0.0).is_err());
}
