//! Issue 8, class 1: the verifier never certifies a collision, whatever the numbers. One test
//! per class: rotations whose squared norm overflows or underflows, horizons and joint values
//! whose arithmetic overflows (fuzzed over binary64 extremes), unmodelled URDF mimic joints,
//! and plans with invalid values (refused at construction; another robot's plan is never
//! certified).

use nalgebra::Vector3;
use proptest::prelude::*;
use rail_robot::{panda, HeadPlan, HeadPlanVerifier, Pose, Scene, SceneSpec, VerifierConfig};
use rail_sets::OrientedBox;
use std::path::Path;

const Q0: [f64; 7] = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];

fn scene_from(json: &str) -> Result<Scene, String> {
    let spec: SceneSpec = serde_json::from_str(json).map_err(|e| e.to_string())?;
    spec.build(Path::new(".")).map_err(|e| e.to_string())
}

fn still(q: [f64; 7], knots: usize) -> HeadPlan {
    HeadPlan::new(
        0.05,
        vec![q.to_vec(); knots],
        vec![vec![0.0; 7]; knots],
        rail_robot::panda::QDD_MAX.to_vec(),
    )
    .unwrap()
}

fn verdict(scene: &Scene, plan: &HeadPlan) -> rail_robot::Verdict {
    HeadPlanVerifier::new(scene.clone(), VerifierConfig::default())
        .unwrap()
        .verify(plan)
}

#[test]
fn rotations_with_overflowing_or_underflowing_norms_keep_their_meaning() {
    // A box that encloses the whole arm, turned by a quaternion whose squared norm overflows:
    // it used to become a zero matrix (a box of no size) and the arm was certified.
    let big = r#"{"robot": "panda", "obstacles": [{"center": [0, 0, 0.5], "half_extents": [2, 2, 2], "rotation": [1e154, 1e154, 0, 0]}]}"#;
    let scene = scene_from(big).unwrap();
    let v = verdict(&scene, &still(Q0, 3));
    assert!(!v.safe && !v.collision_free, "{v:?}");
    // The same with the base: a huge quaternion for a 90 degree turn about x. The arm then
    // stands along -y; a box there must be hit, one where it would stand unturned not.
    let base = |rot: &str, at: [f64; 3]| {
        format!(
            r#"{{"robot": "panda", "base": {{"position": [0, 0, 0], "rotation": {rot}}}, "obstacles": [{{"center": [{}, {}, {}], "half_extents": [0.02, 0.02, 0.02]}}]}}"#,
            at[0], at[1], at[2]
        )
    };
    for rot in [
        "[1e154, 1e154, 0, 0]",
        "[1e-200, 1e-200, 0, 0]",
        "[0.70710678, 0.70710678, 0, 0]",
    ] {
        let hit = scene_from(&base(rot, [0.0, -0.26, 0.0])).unwrap();
        assert!(!verdict(&hit, &still(Q0, 2)).collision_free, "{rot}");
        let miss = scene_from(&base(rot, [0.0, 0.0, 0.26])).unwrap();
        assert!(verdict(&miss, &still(Q0, 2)).collision_free, "{rot}");
    }
    // Scaled identities are valid; zero and non-finite are refused with the field named.
    for ok in [
        "[1e-10, 0, 0, 0]",
        "[1e-300, 0, 0, 0]",
        "[5e-324, 0, 0, 0]",
        "[1e300, 0, 0, 0]",
    ] {
        let s = scene_from(&format!(r#"{{"robot": "panda", "obstacles": [{{"center": [1, 1, 1], "half_extents": [0.1, 0.1, 0.1], "rotation": {ok}}}]}}"#)).unwrap();
        assert_eq!(s.obstacles[0].rotation(), &nalgebra::Matrix3::identity(), "{ok}");
    }
    let e = scene_from(r#"{"robot": "panda", "obstacles": [{"center": [1, 1, 1], "half_extents": [0.1, 0.1, 0.1], "rotation": [0, 0, 0, 0]}]}"#).unwrap_err();
    assert!(e.contains("obstacles[0].rotation") && e.contains("non-zero"), "{e}");
    let e = scene_from(r#"{"robot": "panda", "base": {"rotation": [0, 0, 0, 0]}}"#).unwrap_err();
    assert!(e.contains("base.rotation"), "{e}");
}

/// An obstacle on the axis of joint 1 inside link1's box: link1 touches it at every
/// configuration, so no plan may ever be called collision-free.
fn always_hit_scene() -> Scene {
    Scene {
        robot: panda(),
        base: Pose::identity(),
        obstacles: vec![OrientedBox::axis_aligned(Vector3::new(0.0, 0.0, 0.26), Vector3::repeat(0.01)).unwrap()],
    }
}

fn extreme() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        Just(-0.0),
        Just(5e-324),
        Just(-5e-324),
        Just(2.2250738585072014e-308),
        Just(1e-160),
        Just(1e154),
        Just(1e155),
        Just(1e160),
        Just(1e300),
        Just(-1e300),
        Just(f64::MAX),
        Just(f64::MIN),
        -3.0f64..3.0,
    ]
}

fn positive_extreme() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(5e-324),
        Just(1e-300),
        Just(1e-160),
        Just(1e154),
        Just(1e155),
        Just(1e160),
        Just(1e300),
        Just(f64::MAX),
        1e-3f64..30.0,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]
    /// Horizons, joint values, speeds and acceleration bounds at binary64's extremes: every
    /// plan that passes validation is judged without a panic, and never collision-free.
    #[test]
    fn overflowing_plans_are_never_certified(dt in positive_extreme(),
                                             q in proptest::collection::vec(extreme(), 14),
                                             qd in proptest::collection::vec(extreme(), 14),
                                             a in proptest::collection::vec(positive_extreme(), 7)) {
        let scene = std::sync::Arc::new(always_hit_scene());
        let plan = HeadPlan::new(
            dt,
            vec![q[..7].to_vec(), q[7..].to_vec()],
            vec![qd[..7].to_vec(), qd[7..].to_vec()],
            a,
        );
        if let Ok(plan) = plan {
            for partitions in [1, 3] {
                let cfg = VerifierConfig { partitions, ..Default::default() };
                let v = HeadPlanVerifier::new(scene.clone(), cfg).unwrap().verify(&plan);
                prop_assert!(!v.safe && !v.collision_free, "{plan:?} -> {v:?}");
            }
        }
    }
}

#[test]
fn continuous_joint_over_an_overflowing_horizon_may_swing_anywhere() {
    // One arm 0.5 m long about a continuous z joint; a box at 90 degrees from where it rests.
    let urdf = r#"<robot name="swing">
      <link name="base"/>
      <link name="arm"><collision><origin xyz="0.25 0 0"/><geometry><box size="0.5 0.04 0.04"/></geometry></collision></link>
      <joint name="j" type="continuous"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/><limit velocity="1e300"/></joint>
    </robot>"#;
    let robot = rail_robot::urdf::parse_urdf(urdf, Path::new("swing.urdf")).unwrap();
    let scene = Scene {
        robot,
        base: Pose::identity(),
        obstacles: vec![OrientedBox::axis_aligned(Vector3::new(0.0, 0.4, 0.0), Vector3::repeat(0.02)).unwrap()],
    };
    let plan = |dt: f64, a: f64, q: f64| HeadPlan::new(dt, vec![vec![q]; 2], vec![vec![0.0]; 2], vec![a]).unwrap();
    // Short horizon, small bound: the arm cannot reach the box (the test can pass).
    assert!(verdict(&scene, &plan(0.01, 1.0, 0.0)).safe);
    // Long horizons (a dt^2 that overflows, or simply long) let it swing into the box.
    for (dt, a, q) in [
        (1e160, 1e-160, 0.0),
        (1e155, 15.0, 0.0),
        (100.0, 1.0, 0.0),
        (0.01, 1.0, 1.797e308),
        (0.01, 1.0, -1.797e308),
    ] {
        let v = verdict(&scene, &plan(dt, a, q));
        assert!(!v.collision_free, "dt {dt} a {a} q {q}: {v:?}");
    }
}

#[test]
fn plans_with_invalid_values_cannot_be_built_and_other_robots_plans_are_not_certified() {
    let scene = Scene {
        robot: panda(),
        base: Pose::identity(),
        obstacles: vec![],
    };
    let (dt, q, qd, a) = still(Q0, 2).into_parts();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut bq = q.clone();
        bq[1][2] = bad;
        let e = HeadPlan::new(dt, bq, qd.clone(), a.clone()).unwrap_err().to_string();
        assert!(e.starts_with("q[1][2]:"), "{e}");
        let mut bqd = qd.clone();
        bqd[0][4] = bad;
        let e = HeadPlan::new(dt, q.clone(), bqd, a.clone()).unwrap_err().to_string();
        assert!(e.starts_with("qd[0][4]:"), "{e}");
        let e = HeadPlan::new(bad, q.clone(), qd.clone(), a.clone())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("dt:"), "{e}");
        let mut ba = a.clone();
        ba[0] = bad;
        let e = HeadPlan::new(dt, q.clone(), qd.clone(), ba).unwrap_err().to_string();
        assert!(e.starts_with("accel_bound[0]:"), "{e}");
    }
    for (rows, e) in [(1, "q:"), (0, "q:")] {
        let err = HeadPlan::new(dt, q[..rows].to_vec(), qd[..rows].to_vec(), a.clone()).unwrap_err();
        assert!(err.to_string().starts_with(e), "{err}");
    }
    let err = HeadPlan::new(dt, q.clone(), qd[..1].to_vec(), a.clone()).unwrap_err();
    assert!(err.to_string().starts_with("qd:"), "{err}");
    let err = HeadPlan::for_robot(dt, q.clone(), qd.clone(), a[..6].to_vec(), 7).unwrap_err();
    assert!(err.to_string().starts_with("accel_bound:"), "{err}");
    // A well-formed plan for a 6-joint robot is never certified on the 7-joint Panda.
    let six = HeadPlan::new(dt, vec![vec![0.0; 6]; 2], vec![vec![0.0; 6]; 2], vec![10.0; 6]).unwrap();
    let v = verdict(&scene, &six);
    assert!(
        !v.safe
            && v.violations
                .iter()
                .any(|x| x.kind == rail_robot::ViolationKind::InvalidPlan),
        "{v:?}"
    );
    // Out-of-range configurations are an error, not a panic.
    assert!(HeadPlanVerifier::new(
        scene.clone(),
        VerifierConfig {
            partitions: 0,
            ..Default::default()
        }
    )
    .is_err());
    assert!(HeadPlanVerifier::new(
        scene.clone(),
        VerifierConfig {
            refine: 60,
            ..Default::default()
        }
    )
    .is_err());
}

#[test]
fn deeply_nested_urdf_is_an_error_not_a_stack_overflow() {
    let depth = 20000;
    let text = format!("<robot>{}{}</robot>", "<a>".repeat(depth), "</a>".repeat(depth));
    let e = rail_robot::urdf::parse_urdf(&text, Path::new("deep.urdf"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("deep.urdf"), "{e}");
}
