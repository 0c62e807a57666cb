//! `rail data` -> `rail train --policy diffusion` -> `rail train --policy guided` ->
//! `rail maze eval --policy guided` end to end on tiny models, and the guided checkpoint's files.

mod common;
use common::rail;

#[test]
fn guided_pipeline() {
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-guided-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let path = |p: &str| dir.join(p).to_str().unwrap().to_string();
    let (ds, base, ck) = (path("ds"), path("base"), path("ck"));
    let (code, _, err) = rail(&[
        "data", "maze", "--maze", "u", "--steps", "3000", "--seed", "2", "--out", &ds,
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = rail(&[
        "train",
        "--dataset",
        &ds,
        "--out",
        &base,
        "--steps",
        "3",
        "--batch",
        "4",
        "--horizon",
        "16",
        "--down-dims",
        "16,32",
        "--inference-steps",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    let guided = |out: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--policy",
            "guided",
            "--dataset",
            &ds,
            "--base",
            &base,
            "--out",
            out,
            "--steps",
            "5",
            "--batch",
            "8",
            "--plans",
            "64",
            "--scale",
            "2",
        ];
        args.extend_from_slice(extra);
        rail(&args)
    };
    let (code, out, err) = guided(&ck, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("labelled 64 plans"), "{out}");
    for f in [
        "config.json",
        "classifier.safetensors",
        "base/config.json",
        "base/model.safetensors",
        "loss.json",
        "loss.svg",
    ] {
        assert!(dir.join("ck").join(f).exists(), "{f} missing");
    }
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ck/config.json")).unwrap()).unwrap();
    assert_eq!(cfg["type"], "guided");
    assert_eq!(cfg["scale"], 2.0);
    let loss: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ck/loss.json")).unwrap()).unwrap();
    let l = &loss["labels"];
    let n: u64 = ["base_policy", "demonstrations"]
        .iter()
        .flat_map(|k| ["safe", "unsafe_"].map(|c| l[k][c].as_u64().unwrap()))
        .sum();
    assert_eq!(n, 64);
    assert_eq!(loss["loss"].as_array().unwrap().len(), 5);
    // --resume continues on the kept labelled plans (no relabelling) to more steps.
    let (code, out, err) = rail(&[
        "train",
        "--policy",
        "guided",
        "--dataset",
        &ds,
        "--base",
        &base,
        "--out",
        &ck,
        "--steps",
        "8",
        "--batch",
        "8",
        "--plans",
        "64",
        "--scale",
        "2",
        "--resume",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("3 steps after resuming at 5"), "{out}");
    let loss: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ck/loss.json")).unwrap()).unwrap();
    assert_eq!(loss["loss"].as_array().unwrap().len(), 8);

    // The guided policy runs under the filter and stays safe.
    let report = path("r.json");
    let (code, _, err) = rail(&[
        "maze",
        "eval",
        "--maze",
        "u",
        "--policy",
        "guided",
        "--checkpoint",
        &ck,
        "--filter",
        "rail",
        "--episodes",
        "1",
        "--max-steps",
        "60",
        "--out",
        &report,
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(v["collision_rate"], 0.0);

    // Clear errors, exit code 2: no --base, a base that is not a diffusion checkpoint, an
    // unknown --maze, and a dataset whose robot_type names no maze.
    let (code, _, err) = rail(&["train", "--policy", "guided", "--dataset", &ds, "--out", &path("x1")]);
    assert_eq!(code, 2);
    assert!(err.contains("--base"), "{err}");
    let (code, _, err) = rail(&[
        "train",
        "--policy",
        "guided",
        "--dataset",
        &ds,
        "--base",
        &ck,
        "--out",
        &path("x2"),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("--base"), "{err}");
    let (code, _, err) = guided(&path("x3"), &["--maze", "nowhere"]);
    assert_eq!(code, 2);
    assert!(err.contains("--maze nowhere"), "{err}");
    let info = dir.join("ds/meta/info.json");
    let mut meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&info).unwrap()).unwrap();
    meta["robot_type"] = serde_json::json!("some_robot");
    std::fs::write(&info, meta.to_string()).unwrap();
    let (code, _, err) = guided(&path("x4"), &[]);
    assert_eq!(code, 2);
    assert!(err.contains("--maze NAME is required"), "{err}");
    let (code, _, err) = guided(&path("x5"), &["--maze", "u"]);
    assert_eq!(code, 0, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
