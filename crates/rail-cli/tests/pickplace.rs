//! `rail pickplace`: bad input exits 2 naming the option; a build without the `mujoco` feature
//! exits 2 saying how to build with it. (The dataset and the evaluation themselves are tested
//! in rail-pickplace with the simulator.)

mod common;
use common::rail;

#[test]
fn pickplace_bad_arguments_exit_2() {
    let (code, _, err) = rail(&["pickplace", "data", "--episodes", "0", "--out", "/tmp/x"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--episodes"), "{err}");
    let (code, _, err) = rail(&["pickplace", "eval", "--policy", "jazz", "--out", "/tmp/x.json"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--policy"), "{err}");
}

#[cfg(not(feature = "mujoco"))]
#[test]
fn without_mujoco_pickplace_says_how_to_build_it() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rail-cli-pickplace-{}", std::process::id()));
    let out = dir.join("ds");
    let (code, _, err) = rail(&["pickplace", "data", "--episodes", "1", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--features mujoco") && err.contains("setup-mujoco.sh"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
}

#[cfg(feature = "mujoco")]
#[test]
fn pickplace_eval_needs_a_checkpoint_for_learned_policies() {
    let (code, _, err) = rail(&["pickplace", "eval", "--policy", "diffusion", "--out", "/tmp/never.json"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--checkpoint"), "{err}");
    let (code, _, err) = rail(&[
        "pickplace",
        "eval",
        "--policy",
        "act",
        "--checkpoint",
        "/no/such/dir",
        "--out",
        "/tmp/never.json",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--checkpoint"), "{err}");
}

#[cfg(feature = "mujoco")]
#[test]
fn pickplace_realtime_and_resampling_options_are_checked_and_run() {
    let bad = |args: &[&str], needle: &str| {
        let mut a = vec!["pickplace", "eval", "--out", "/tmp/never.json"];
        a.extend_from_slice(args);
        let (code, _, err) = rail(&a);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    };
    bad(&["--realtime"], "--realtime needs --filter");
    bad(&["--time-scale", "2"], "--time-scale applies only with --realtime");
    bad(&["--time-scale", "0", "--realtime", "--filter", "rail"], "--time-scale");
    bad(
        &["--realtime", "--filter", "rail", "--svg", "/tmp/never.svg"],
        "--svg does not apply",
    );
    bad(&["--resample", "4"], "--resample needs --filter");
    bad(
        &["--resample", "4", "--filter", "rail"],
        "--resample applies to --policy diffusion or act",
    );
    bad(&["--resample", "257", "--filter", "rail"], "--resample");
    bad(&["--blend", "8"], "--blend applies to --policy diffusion or act");
    bad(&["--blend", "257", "--policy", "act"], "--blend");
    let act = concat!(env!("CARGO_MANIFEST_DIR"), "/../../checkpoints/pickplace/act");
    bad(
        &["--blend", "33", "--policy", "act", "--checkpoint", act],
        "--blend 33: more than the policy's chunk of 32",
    );
    // One short episode of the expert in real time, twenty times faster than real time.
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rail-cli-pickplace-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("rt.json");
    let (code, stdout, err) = rail(&[
        "pickplace",
        "eval",
        "--filter",
        "rail",
        "--realtime",
        "--time-scale",
        "20",
        "--episodes",
        "1",
        "--max-steps",
        "64",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("real time (2.5 ms per control step"), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let rt = &v["episodes"][0]["realtime"];
    assert_eq!(v["summary"]["collision_pct"], 0.0);
    assert!(
        rt["on_time"].as_u64().unwrap() + rt["late"].as_u64().unwrap() >= 8,
        "{rt}"
    );
    assert_eq!(v["config"]["blend_steps"], 0, "the expert is not blended");
    // A learned policy is blended over 8 actions unless told otherwise.
    for (args, want) in [(&[][..], 8), (&["--blend", "0"][..], 0), (&["--blend", "3"][..], 3)] {
        let out = dir.join(format!("act-{want}.json"));
        let mut a = vec![
            "pickplace",
            "eval",
            "--policy",
            "act",
            "--checkpoint",
            act,
            "--episodes",
            "1",
            "--max-steps",
            "8",
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(args);
        let (code, _, err) = rail(&a);
        assert_eq!(code, 0, "{args:?}: {err}");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(v["config"]["blend_steps"], want, "{args:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
