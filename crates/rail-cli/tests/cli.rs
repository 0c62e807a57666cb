//! The `rail` binary end to end: verdicts on the shipped examples, and exit code 2 with a
//! message naming the field for every kind of bad input.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn rail(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rail"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run rail");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn tmp(name: &str, text: &str) -> String {
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_string_lossy().into_owned()
}

#[test]
fn example_plan_is_certified() {
    let (code, out, err) = rail(&[
        "verify",
        "--scene",
        "examples/panda_scene.json",
        "--plan",
        "examples/panda_plan.json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["safe"], true);
    assert_eq!(v["collision_free"], true);
    assert_eq!(v["limits_ok"], true);
    assert!(v["elapsed_us"].as_u64().is_some());
}

#[test]
fn batch_keeps_order_and_names_conflicts() {
    let (code, out, err) = rail(&[
        "verify",
        "--scene",
        "examples/panda_scene.json",
        "--plan",
        "examples/panda_plans_batch.json",
        "--partitions",
        "1",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let a = v.as_array().unwrap();
    assert_eq!(a.len(), 2);
    assert_eq!(a[0]["safe"], true);
    assert_eq!(a[1]["safe"], false);
    let c = a[1]["conflicts"].as_array().unwrap();
    // The second plan lowers the hand into the table (obstacle 0).
    assert!(
        c.iter()
            .any(|c| c["obstacle"] == 0 && (c["link"] == "hand" || c["link"] == "fingers")),
        "{c:?}"
    );
}

const SCENE: &str =
    r#"{"robot": "panda", "obstacles": [{"center": [0.5, 0, 0.3], "half_extents": [0.05, 0.05, 0.05]}]}"#;

fn plan_json(dt: &str, q0: &str) -> String {
    let z = "[0, 0, 0, -1.5, 0, 1.5, 0]";
    let zero = "[0, 0, 0, 0, 0, 0, 0]";
    format!(r#"{{"dt": {dt}, "q": [{q0}, {z}], "qd": [{zero}, {zero}]}}"#)
}

#[test]
fn bad_inputs_exit_2_naming_the_field() {
    let good_scene = tmp("scene.json", SCENE);
    let good_plan = tmp("plan.json", &plan_json("0.05", "[0, 0, 0, -1.5, 0, 1.5, 0]"));
    let cases: Vec<(String, String, &str)> = vec![
        (
            tmp("s1.json", "{\"robot\": \"panda\", "),
            good_plan.clone(),
            "invalid JSON",
        ),
        (tmp("s2.json", r#"{"robot": "kuka"}"#), good_plan.clone(), "robot"),
        (
            tmp(
                "s3.json",
                r#"{"robot": "panda", "obstacles": [{"center": [0,0,0], "half_extents": [0.1,-0.1,0.1]}]}"#,
            ),
            good_plan.clone(),
            "obstacles[0].half_extents[1]",
        ),
        (
            tmp(
                "s4.json",
                r#"{"robot": "panda", "obstacles": [{"center": [0,0], "half_extents": [0.1,0.1,0.1]}]}"#,
            ),
            good_plan.clone(),
            "obstacles[0].center",
        ),
        (
            tmp("s5.json", r#"{"robot": {"urdf": "does/not/exist.urdf"}}"#),
            good_plan.clone(),
            "cannot read URDF",
        ),
        (
            tmp(
                "s6.json",
                r#"{"robot": "panda", "base": {"position": [0,0,0], "rotation": [0,0,0,0]}}"#,
            ),
            good_plan.clone(),
            "base.rotation",
        ),
        (
            tmp(
                "s7.json",
                r#"{"robot": "panda", "obstacles": [{"center": [0,0,1e999], "half_extents": [0.1,0.1,0.1]}]}"#,
            ),
            good_plan.clone(),
            "obstacles[0].center",
        ),
        (
            good_scene.clone(),
            tmp("p1.json", &plan_json("0", "[0, 0, 0, -1.5, 0, 1.5, 0]")),
            "dt",
        ),
        (
            good_scene.clone(),
            tmp(
                "p1b.json",
                &format!("{} trailing", plan_json("0.05", "[0, 0, 0, -1.5, 0, 1.5, 0]")),
            ),
            "trailing characters",
        ),
        (
            good_scene.clone(),
            tmp("p2.json", &plan_json("-0.1", "[0, 0, 0, -1.5, 0, 1.5, 0]")),
            "dt",
        ),
        (
            good_scene.clone(),
            tmp("p3.json", &plan_json("0.05", "[0, 0, 0, -1.5, 0, 1.5]")),
            "q[0]",
        ),
        (
            good_scene.clone(),
            tmp("p4.json", &plan_json("0.05", "[0, 0, 0, -1.5, 0, 1.5, \"NaN\"]")),
            "q[0][6]",
        ),
        (
            good_scene.clone(),
            tmp(
                "p5.json",
                r#"{"dt": 0.1, "q": [[0,0,0,-1.5,0,1.5,0]], "qd": [[0,0,0,0,0,0,0]]}"#,
            ),
            "q",
        ),
        (
            good_scene.clone(),
            tmp(
                "p6.json",
                r#"{"dt": 0.1, "q": [[0,0,0,-1.5,0,1.5,0],[0,0,0,-1.5,0,1.5,0]], "qd": [[0,0,0,0,0,0,0]]}"#,
            ),
            "qd",
        ),
        (
            good_scene.clone(),
            tmp(
                "p7.json",
                r#"{"dt": 0.1, "q": [[0,0,0,-1.5,0,1.5,0],[0,0,0,-1.5,0,1.5,0]], "qd": [[0,0,0,0,0,0,0],[0,0,0,0,0,0,0]], "accel_bound": [1,1,1]}"#,
            ),
            "accel_bound",
        ),
        (
            good_scene.clone(),
            tmp(
                "p8.json",
                &format!("[{}, {{\"dt\": 0.1}}]", plan_json("0.05", "[0, 0, 0, -1.5, 0, 1.5, 0]")),
            ),
            "[1]",
        ),
        (good_scene.clone(), "no/such/plan.json".into(), "cannot read"),
    ];
    for (scene, plan, needle) in cases {
        let (code, out, err) = rail(&["verify", "--scene", &scene, "--plan", &plan]);
        assert_eq!(
            code, 2,
            "scene {scene} plan {plan}: exit {code}, stdout {out}, stderr {err}"
        );
        assert!(err.contains(needle), "expected '{needle}' in: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn urdf_robot_in_a_scene() {
    let urdf = tmp(
        "arm.urdf",
        r#"<robot name="arm">
          <link name="base"/>
          <link name="upper"><collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.05" length="0.5"/></geometry></collision></link>
          <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><axis xyz="0 1 0"/><limit lower="-2" upper="2.5" velocity="3.5"/></joint>
        </robot>"#,
    );
    // A box at x = 0.4, z = 0.1: the arm swinging from upright to horizontal (+x) hits it.
    let scene = tmp(
        "urdf_scene.json",
        &format!(
            r#"{{"robot": {{"urdf": "{urdf}"}}, "obstacles": [{{"center": [0.4, 0, 0.1], "half_extents": [0.05, 0.05, 0.05]}}]}}"#
        ),
    );
    let no_accel = tmp("urdf_plan0.json", r#"{"dt": 0.5, "q": [[0], [0.2]], "qd": [[0], [0]]}"#);
    let (code, _, err) = rail(&["verify", "--scene", &scene, "--plan", &no_accel]);
    assert_eq!(code, 2);
    assert!(err.contains("accel_bound"), "{err}");
    let still = tmp(
        "urdf_plan1.json",
        r#"{"dt": 0.5, "q": [[0], [0]], "qd": [[0], [0]], "accel_bound": [4]}"#,
    );
    let (code, out, _) = rail(&["verify", "--scene", &scene, "--plan", &still]);
    assert_eq!(code, 0);
    assert!(out.contains("\"safe\": true"), "{out}");
    // Swing over in 1.5 s: accelerate at 4 rad/s^2 for 0.5 s, cruise at 2 rad/s, brake:
    // exact knots of that profile, ending at 2 rad.
    let swing = tmp(
        "urdf_plan2.json",
        r#"{"dt": 0.5, "q": [[0], [0.5], [1.5], [2.0]], "qd": [[0], [2], [2], [0]], "accel_bound": [4]}"#,
    );
    let (code, out, _) = rail(&["verify", "--scene", &scene, "--plan", &swing]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["collision_free"], false, "{out}");
    assert_eq!(v["limits_ok"], true, "{out}");
    assert_eq!(v["conflicts"][0]["link"], "upper");
}
