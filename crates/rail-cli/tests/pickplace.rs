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
