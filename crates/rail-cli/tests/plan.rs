//! `rail plan` end to end: every plan it prints is certified by `rail verify` on the same
//! scene; a state in contact gets `found: false`; bad input exits 2 naming the field.

mod common;
use common::rail;

fn tmp(name: &str, text: &str) -> String {
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-plan-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_string_lossy().into_owned()
}

const SCENE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/panda_scene.json");

#[test]
fn printed_plans_are_certified_by_rail_verify() {
    let states = tmp(
        "states.json",
        r#"[{"q": [0, -0.785, 0, -2.356, 0, 1.571, 0.785], "qd": [0.3, 0.2, 0, 0.1, 0, 0, 0]},
            {"q": [0.2, -0.5, 0.1, -2.0, 0.2, 1.8, 0.5], "qd": [-0.5, 0.4, 0.3, -0.2, 0.6, -0.3, 0.2]},
            {"q": [0, -0.785, 0, -2.356, 0, 1.571, 0.785], "qd": [0, 0, 0, 0, 0, 0, 0]}]"#,
    );
    let goal = tmp("goal.json", r#"{"q": [0.4, -0.6, 0, -2.2, 0, 1.6, 0.785]}"#);
    for extra in [vec![], vec!["--goal", goal.as_str()]] {
        let mut args = vec!["plan", "--scene", SCENE, "--state", states.as_str()];
        args.extend(extra.iter());
        let (code, out, err) = rail(&args);
        assert_eq!(code, 0, "{err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let results = v.as_array().unwrap();
        assert_eq!(results.len(), 3);
        for (i, r) in results.iter().enumerate() {
            assert_eq!(r["found"], true, "state {i}: {r}");
            let plan = &r["plan"];
            let last = plan["qd"].as_array().unwrap().last().unwrap();
            assert!(last.as_array().unwrap().iter().all(|x| x.as_f64() == Some(0.0)));
            let p = tmp(&format!("plan{i}.json"), &plan.to_string());
            let (code, vout, verr) = rail(&["verify", "--scene", SCENE, "--plan", &p]);
            assert_eq!(code, 0, "{verr}");
            assert!(vout.contains("\"safe\": true"), "state {i}: {vout}");
        }
    }
    // With a reference plan: the same contract.
    let reference = tmp(
        "ref.json",
        r#"{"dt": 0.05, "q": [[0, -0.785, 0, -2.356, 0, 1.571, 0.785], [0.3, -0.7, 0, -2.3, 0, 1.6, 0.785]], "qd": [[0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0]]}"#,
    );
    let one = tmp(
        "one.json",
        r#"{"q": [0, -0.785, 0, -2.356, 0, 1.571, 0.785], "qd": [0.3, 0.2, 0, 0.1, 0, 0, 0]}"#,
    );
    let (code, out, err) = rail(&["plan", "--scene", SCENE, "--state", &one, "--reference", &reference]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["found"], true);
    let p = tmp("plan_ref.json", &v["plan"].to_string());
    let (_, vout, _) = rail(&["verify", "--scene", SCENE, "--plan", &p]);
    assert!(vout.contains("\"safe\": true"), "{vout}");
}

#[test]
fn a_state_in_contact_has_no_plan_and_bad_input_names_the_field() {
    // A box around the hand of the ready pose.
    let scene = tmp(
        "blocked.json",
        r#"{"robot": "panda", "obstacles": [{"center": [0.307, 0, 0.59], "half_extents": [0.15, 0.15, 0.15]}]}"#,
    );
    let state = tmp(
        "ready.json",
        r#"{"q": [0, -0.785, 0, -2.356, 0, 1.571, 0.785], "qd": [0, 0, 0, 0, 0, 0, 0]}"#,
    );
    let (code, out, err) = rail(&["plan", "--scene", &scene, "--state", &state]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("\"found\": false"), "{out}");

    let short = tmp(
        "short.json",
        r#"[{"q": [0, 0, 0, -1, 0, 1, 0], "qd": [0, 0, 0, 0, 0, 0, 0]}, {"q": [0, 0], "qd": [0, 0, 0, 0, 0, 0, 0]}]"#,
    );
    let (code, _, err) = rail(&["plan", "--scene", SCENE, "--state", &short]);
    assert_eq!(code, 2);
    assert!(err.contains("[1].q: expected 7 joint values"), "{err}");
    let missing = tmp("missing.json", r#"{"q": [0, 0, 0, -1, 0, 1, 0]}"#);
    let (code, _, err) = rail(&["plan", "--scene", SCENE, "--state", &missing]);
    assert_eq!(code, 2);
    assert!(err.contains("qd"), "{err}");
    let goal = tmp("badgoal.json", r#"{"q": [0, 0, 0, -1, 0, 1, "x"]}"#);
    let (code, _, err) = rail(&["plan", "--scene", SCENE, "--state", &state, "--goal", &goal]);
    assert_eq!(code, 2);
    assert!(err.contains("q[6]"), "{err}");
    // A URDF arm has no acceleration limits: --accel-bound is required, and then it plans.
    let urdf = tmp(
        "arm.urdf",
        r#"<robot name="arm">
          <link name="base"/>
          <link name="upper"><collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.05" length="0.5"/></geometry></collision></link>
          <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><axis xyz="0 1 0"/><limit lower="-2" upper="2.5" velocity="3.5"/></joint>
        </robot>"#,
    );
    let uscene = tmp(
        "urdf_scene.json",
        &format!(
            r#"{{"robot": {{"urdf": "{urdf}"}}, "obstacles": [{{"center": [0.4, 0, 0.1], "half_extents": [0.05, 0.05, 0.05]}}]}}"#
        ),
    );
    let ustate = tmp("ustate.json", r#"{"q": [0.5], "qd": [1.0]}"#);
    let (code, _, err) = rail(&["plan", "--scene", &uscene, "--state", &ustate]);
    assert_eq!(code, 2);
    assert!(err.contains("--accel-bound"), "{err}");
    let (code, out, err) = rail(&["plan", "--scene", &uscene, "--state", &ustate, "--accel-bound", "4"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["found"], true, "{out}");
    let p = tmp("uplan.json", &v["plan"].to_string());
    let (_, vout, _) = rail(&["verify", "--scene", &uscene, "--plan", &p]);
    assert!(vout.contains("\"safe\": true"), "{vout}");
}
