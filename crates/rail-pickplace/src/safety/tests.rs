use super::buffer::robot_with_can;
use super::*;
use rail_robot::fk::link_poses;
use rail_robot::robosuite_panda::robosuite_panda;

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

/// Bin 1's floor 30 cm below `g`.
fn floor_below(g: &nalgebra::Vector3<f64>) -> ObstacleBox {
    ObstacleBox {
        name: "bin1:floor".into(),
        center: [g.x, g.y, g.z - 0.3],
        half_extents: [0.3, 0.3, 0.01],
        rotation: [1.0, 0.0, 0.0, 0.0],
    }
}

#[test]
fn a_push_toward_a_near_wall_is_refused_a_still_grasp_is_not() {
    // The hand pointing straight down (q6 = q2 - q4), so that a can in the hand's frame
    // stands upright (a leaning can may not be touched at all).
    let q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.7, -0.77];
    let m0 = robosuite_panda();
    let base = Pose::identity();
    let h = link_poses(&m0, &base, &q0)[m0.link_index("hand").unwrap()];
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
    let floor = floor_below(&g);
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
    for (k, rk) in r.iter().enumerate() {
        assert!((bx.rotation()[(k / 3, k % 3)] - rk).abs() < 1e-12, "rotation entry {k}");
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

#[test]
fn a_push_away_from_a_box_is_certified_beside_the_gripper_though_its_travel_is_long() {
    use crate::push::{boxes_apart, gripper_path_bound, MARGIN, SLIDE};
    // The hand pointing straight down (q6 = q2 - q4), as over a can in the bin, its fingers
    // spread across the motion.
    let q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.7, -0.77];
    let m0 = robosuite_panda();
    let base = Pose::identity();
    let grip_at = |q: &[f64; 7]| {
        let h = link_poses(&m0, &base, q)[m0.link_index("hand").unwrap()];
        (h, h.apply(&rail_robot::robosuite_panda::GRIP_SITE.into()))
    };
    let (_, g) = grip_at(&q0);
    // Joint 1 turns 0.14 rad from rest: the gripper, closed on the can, travels about 7 cm.
    let targets: Vec<Target> = (1..=8)
        .map(|k| {
            let mut p = q0;
            p[0] += 0.14 * (k * k) as f64 / 64.0;
            p
        })
        .collect();
    let (_, g_end) = grip_at(targets.last().unwrap());
    let d = nalgebra::Vector3::new(g_end.x - g.x, g_end.y - g.y, 0.0).normalize();
    // The can held low between the fingers (its top below the hand's box), and a box level
    // with its lower half, 13 cm from it behind the motion or ahead.
    let can = g - nalgebra::Vector3::new(0.0, 0.0, 0.03);
    let cube = |sign: f64| {
        let c = can + d * (0.13 * sign) - nalgebra::Vector3::new(0.0, 0.0, 0.02);
        ObstacleBox {
            name: "clutter:1".into(),
            center: [c.x, c.y, c.z],
            half_extents: [0.01, 0.01, 0.01],
            rotation: [1.0, 0.0, 0.0, 0.0],
        }
    };
    let floor = floor_below(&g);
    let s = RefState::at_rest(q0);
    let with = |sign: f64| {
        let mut m = ArmSafety::new([0.0; 3], vec![cube(sign), floor.clone()], 8).unwrap();
        m.set_free_can(
            [can.x, can.y, can.z],
            [1.0, 0.0, 0.0, 0.0],
            Support::Bin1Floor,
            PushRule::Certified,
            &q0,
        )
        .unwrap();
        m
    };
    // Behind the motion: the travel bound alone refuses (the can's room reaches the box)...
    let behind = with(-1.0);
    let plan = behind.executed_plan(&s, &targets).unwrap();
    let travel = gripper_path_bound(&base, &plan, 0);
    assert!(travel > 0.05, "{travel}");
    let fc = behind.free_can.as_ref().unwrap();
    assert!(!fc.gripper.verify(&plan).safe, "the closed gripper touches the can");
    let room = super::buffer::inflate(&fc.can, MARGIN * travel + SLIDE);
    assert!(!boxes_apart(&room, &fc.others[0].1));
    // ...but the gripper never comes within the can's width of it: certified.
    behind.verify_head(&s, &targets).unwrap();
    // Ahead of the motion the gripper sweeps past it: refused.
    let r = with(1.0).verify_head(&s, &targets).unwrap_err();
    assert!(r.to_string().contains("within the can's width"), "{r}");
}

#[test]
fn open_fingers_on_the_can_and_touches_of_a_toppling_can_are_refused() {
    // Measured in the real-time runs: open fingers brought down on the can's rim tipped it
    // under a still gripper, and the can rolled into clutter long after. Nothing but the
    // floor is near, so only the touch itself can refuse these plans.
    // The hand pointing straight down: a can in its frame stands upright.
    let q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.7, -0.77];
    let m0 = robosuite_panda();
    let h = link_poses(&m0, &Pose::identity(), &q0)[m0.link_index("hand").unwrap()];
    let rot: [f64; 9] = std::array::from_fn(|k| h.rotation()[(k / 3, k % 3)]);
    let hq = rail_mujoco::obstacles::mat_to_quat(&rot);
    let g = h.apply(&rail_robot::robosuite_panda::GRIP_SITE.into());
    let s = RefState::at_rest(q0);
    let still = [q0, q0];
    let with_can = |local: nalgebra::Vector3<f64>, quat: [f64; 4], open: bool| {
        let c = h.apply(&local);
        let mut m = ArmSafety::new([0.0; 3], vec![floor_below(&g)], 8).unwrap();
        m.set_free_can([c.x, c.y, c.z], quat, Support::Bin1Floor, PushRule::Certified, &q0)
            .unwrap();
        m.fingers_open = open;
        m
    };
    // The can low between the open fingers, its top below the hand: untouched, certified.
    with_can(nalgebra::Vector3::new(0.0, 0.0, 0.127), hq, true)
        .verify_head(&s, &still)
        .unwrap();
    // Under one open finger (the fingers close along the hand's y axis), its rim at the
    // fingertip: refused, though the gripper does not move.
    let rim = with_can(nalgebra::Vector3::new(0.0, 0.05, 0.145), hq, true);
    let r = rim.verify_head(&s, &still).unwrap_err();
    assert!(r.to_string().contains("open fingers may touch the free can"), "{r}");
    // The same can with the closing fingers' box over it, upright: the closing push is
    // certified (nothing within its reach).
    with_can(nalgebra::Vector3::new(0.0, 0.0, 0.127), hq, false)
        .verify_head(&s, &still)
        .unwrap();
    // Leaning (about the hand's x axis) between the closed fingers: 0.2 rad falls back
    // upright (certified, nothing within its reach), 0.5 rad may tip over (refused).
    let critical = (rail_mujoco::layout::CAN_RADIUS / rail_mujoco::layout::CAN_HALF_HEIGHT).atan();
    assert!(crate::push::TOUCH_MAX_TILT <= 0.8 * critical && 0.5 < critical);
    let leaning = |a: f64| {
        let l = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(hq[0], hq[1], hq[2], hq[3]))
            * nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), a);
        with_can(nalgebra::Vector3::new(0.0, 0.0, 0.127), [l.w, l.i, l.j, l.k], false)
    };
    leaning(0.2).verify_head(&s, &still).unwrap();
    let r = leaning(0.5).verify_head(&s, &still).unwrap_err();
    assert!(r.to_string().contains("may be tipping over"), "{r}");
}
