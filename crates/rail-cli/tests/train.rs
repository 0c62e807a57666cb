//! `rail data` -> `rail train` -> `rail maze eval --policy diffusion|act --checkpoint` end to end
//! on tiny models, and the checkpoints' files.

mod common;
use common::rail;

/// `rail train` of a tiny Diffusion Policy (U-Net 16/32, batch 4, 2 DDIM steps) on `ds` into
/// `out`, `steps` steps with chunks of `horizon`, and any `extra` options.
fn train_tiny(ds: &str, out: &str, steps: &str, horizon: &str, extra: &[&str]) -> (i32, String, String) {
    let mut args = vec![
        "train",
        "--dataset",
        ds,
        "--out",
        out,
        "--steps",
        steps,
        "--batch",
        "4",
        "--horizon",
        horizon,
        "--down-dims",
        "16,32",
        "--inference-steps",
        "2",
    ];
    args.extend_from_slice(extra);
    rail(&args)
}

#[test]
fn data_train_eval_pipeline() {
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-train-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (ds, ck) = (dir.join("ds"), dir.join("ck"));
    let (ds, ck) = (ds.to_str().unwrap(), ck.to_str().unwrap());
    let (code, _, err) = rail(&[
        "data", "maze", "--maze", "u", "--steps", "3000", "--seed", "2", "--out", ds,
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = rail(&[
        "train",
        "--dataset",
        ds,
        "--out",
        ck,
        "--steps",
        "4",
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
    assert!(out.contains("trained 4 steps"), "{out}");
    for f in ["config.json", "model.safetensors", "loss.json", "loss.svg"] {
        assert!(std::path::Path::new(ck).join(f).exists(), "{f} missing");
    }
    // --keep-checkpoints keeps every periodic checkpoint, and each loads.
    let kept = dir.join("kept");
    let (code, _, err) = train_tiny(
        ds,
        kept.to_str().unwrap(),
        "4",
        "16",
        &["--save-every", "2", "--keep-checkpoints"],
    );
    assert_eq!(code, 0, "{err}");
    for step in ["000002", "000004"] {
        let c = kept.join("checkpoints").join(step);
        assert!(c.join("model.safetensors").exists(), "{step} missing");
        assert!(rail_policy::load_policy(&c).is_ok(), "{step} does not load");
    }
    // stderr is not a terminal here: progress comes as plain lines, the first and the last step.
    assert!(err.contains("train step 1/4: loss "), "{err}");
    assert!(
        err.contains("train step 4/4: loss ") && err.contains("steps/s, elapsed"),
        "{err}"
    );
    // The curve names the loss and the dataset, not the machine's path to it.
    let svg = std::fs::read_to_string(std::path::Path::new(ck).join("loss.svg")).unwrap();
    assert!(
        svg.contains("Diffusion Policy on ds") && svg.contains("MSE on the noise"),
        "{svg}"
    );
    assert!(!svg.contains(&dir.display().to_string()));
    // Refuses to overwrite.
    let (code, _, err) = rail(&["train", "--dataset", ds, "--out", ck, "--steps", "1"]);
    assert_eq!(code, 2);
    assert!(err.contains("not empty"), "{err}");
    // Resumes the saved run to more steps; a run that is already done is an error.
    let resume = |steps: &str| {
        rail(&[
            "train",
            "--dataset",
            ds,
            "--out",
            ck,
            "--steps",
            steps,
            "--batch",
            "4",
            "--horizon",
            "16",
            "--down-dims",
            "16,32",
            "--inference-steps",
            "2",
            "--resume",
        ])
    };
    let (code, out, err) = resume("6");
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("trained 2 steps after resuming at 4"), "{out}");
    let loss: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(std::path::Path::new(ck).join("loss.json")).unwrap()).unwrap();
    assert_eq!(loss["loss"].as_array().unwrap().len(), 6);
    let (code, _, err) = resume("6");
    assert_eq!(code, 2);
    assert!(err.contains("already done 6 steps"), "{err}");
    // The (untrained) policy runs under the filter and stays safe.
    let report = dir.join("r.json");
    let (code, _, err) = rail(&[
        "maze",
        "eval",
        "--maze",
        "u",
        "--policy",
        "diffusion",
        "--checkpoint",
        ck,
        "--filter",
        "rail",
        "--episodes",
        "1",
        "--max-steps",
        "100",
        "--out",
        report.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(v["collision_rate"], 0.0);
    // Interventions per episode, and how many episodes started inside the success radius.
    let per = v["interventions_per_episode"].as_f64().unwrap();
    assert_eq!(per, v["interventions"].as_f64().unwrap());
    assert_eq!(
        v["episodes_started_inside"],
        u64::from(v["episodes"][0]["started_inside"].as_bool().unwrap())
    );
    // Bad checkpoints are clear errors.
    let (code, _, err) = rail(&[
        "maze",
        "eval",
        "--policy",
        "diffusion",
        "--checkpoint",
        ds,
        "--episodes",
        "1",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("--checkpoint"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn act_data_train_eval_pipeline() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rail-train-act-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (ds, ck) = (dir.join("ds"), dir.join("ck"));
    let (ds, ck) = (ds.to_str().unwrap(), ck.to_str().unwrap());
    let (code, _, err) = rail(&[
        "data", "maze", "--maze", "u", "--steps", "3000", "--seed", "3", "--out", ds,
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = rail(&[
        "train",
        "--policy",
        "act",
        "--dataset",
        ds,
        "--out",
        ck,
        "--steps",
        "3",
        "--batch",
        "4",
        "--horizon",
        "16",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("trained ACT") && out.contains("3 steps"), "{out}");
    for f in ["config.json", "model.safetensors", "loss.json", "loss.svg"] {
        assert!(std::path::Path::new(ck).join(f).exists(), "{f} missing");
    }
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(std::path::Path::new(ck).join("config.json")).unwrap()).unwrap();
    assert_eq!(config["type"], "act");
    assert_eq!(config["config"]["chunk_size"], 16);
    let losses: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(std::path::Path::new(ck).join("loss.json")).unwrap()).unwrap();
    assert_eq!(losses["loss"].as_array().unwrap().len(), 3);
    // Resumes to 5 steps; the loss record continues.
    let (code, out, err) = rail(&[
        "train",
        "--policy",
        "act",
        "--dataset",
        ds,
        "--out",
        ck,
        "--steps",
        "5",
        "--batch",
        "4",
        "--horizon",
        "16",
        "--resume",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("2 steps after resuming at 3"), "{out}");
    let losses: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(std::path::Path::new(ck).join("loss.json")).unwrap()).unwrap();
    assert_eq!(losses["loss"].as_array().unwrap().len(), 5);
    // The (untrained) ACT policy runs under the filter and stays safe.
    let report = dir.join("r.json");
    let (code, _, err) = rail(&[
        "maze",
        "eval",
        "--maze",
        "u",
        "--policy",
        "act",
        "--checkpoint",
        ck,
        "--filter",
        "rail",
        "--episodes",
        "1",
        "--max-steps",
        "100",
        "--out",
        report.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(v["collision_rate"], 0.0);
    // An ACT checkpoint is not a diffusion one.
    let (code, _, err) = rail(&[
        "maze",
        "eval",
        "--policy",
        "diffusion",
        "--checkpoint",
        ck,
        "--episodes",
        "1",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("act checkpoint"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shipped_checkpoint_runs_under_the_filter() {
    // Every checkpoint in models/ (the README's tables name them).
    for (name, policy, maze) in [
        ("diffusion-medium", "diffusion", "medium"),
        ("diffusion-medium-stop", "diffusion", "medium"),
        ("diffusion-medium-intended", "diffusion", "medium"),
        ("diffusion-large", "diffusion", "large"),
        ("diffusion-large-intended", "diffusion", "large"),
        ("guided-medium-intended", "guided", "medium"),
        ("act-medium", "act", "medium"),
        ("act-large", "act", "large"),
    ] {
        shipped_runs_under_the_filter(name, policy, maze);
    }
    let shipped = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
        .unwrap()
        .count();
    assert_eq!(shipped, 8, "a checkpoint in models/ that this test does not run");
}

fn shipped_runs_under_the_filter(name: &str, policy: &str, maze: &str) {
    let ck = &format!("{}/../../models/{name}", env!("CARGO_MANIFEST_DIR"));
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-shipped-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let report = dir.join("r.json");
    let (code, _, err) = rail(&[
        "maze",
        "eval",
        "--maze",
        maze,
        "--policy",
        policy,
        "--checkpoint",
        ck,
        "--filter",
        "rail",
        "--episodes",
        "2",
        "--max-steps",
        "200",
        "--out",
        report.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(v["collision_rate"], 0.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn observation_extra_features_widen_the_policy_input() {
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-train-extra-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (ds, ck) = (dir.join("ds"), dir.join("ck"));
    let (ds, ck) = (ds.to_str().unwrap(), ck.to_str().unwrap());
    let (code, _, err) = rail(&[
        "data", "maze", "--maze", "u", "--steps", "2000", "--seed", "3", "--out", ds,
    ]);
    assert_eq!(code, 0, "{err}");
    let train = |out: &str, extra: &[&str], resume: bool| {
        let mut a = vec![
            "train",
            "--policy",
            "act",
            "--dataset",
            ds,
            "--out",
            out,
            "--steps",
            if resume { "3" } else { "2" },
            "--batch",
            "4",
            "--horizon",
            "8",
            "--dim-model",
            "16",
            "--act-layers",
            "1",
        ];
        for e in extra {
            a.extend(["--observation-extra", e]);
        }
        if resume {
            a.push("--resume");
        }
        rail(&a)
    };
    let plain = dir.join("plain");
    let (code, _, err) = train(plain.to_str().unwrap(), &[], false);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = train(ck, &["observation.environment_state"], false);
    assert_eq!(code, 0, "{err}");
    let dim = |d: &str| -> u64 {
        let c: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(std::path::Path::new(d).join("config.json")).unwrap())
                .unwrap();
        c["config"]["obs_dim"].as_u64().unwrap()
    };
    assert_eq!(
        dim(ck),
        dim(plain.to_str().unwrap()) + 2,
        "the goal's 2 numbers appended"
    );
    // Resuming without the feature is refused, naming the option.
    let (code, _, err) = train(ck, &[], true);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--observation-extra"), "{err}");
    // A feature the dataset does not hold.
    let (code, _, err) = train(dir.join("x").to_str().unwrap(), &["observation.nothing"], false);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--observation-extra observation.nothing"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_trained_checkpoint_exports_to_lerobot_and_evaluates_the_same() {
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-export-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (ds, ck, lr) = (dir.join("ds"), dir.join("ck"), dir.join("lerobot"));
    let (ds, ck, lr) = (ds.to_str().unwrap(), ck.to_str().unwrap(), lr.to_str().unwrap());
    let (code, _, err) = rail(&[
        "data", "maze", "--maze", "u", "--steps", "2000", "--seed", "3", "--out", ds,
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = train_tiny(ds, ck, "3", "32", &[]);
    assert_eq!(code, 0, "{err}");
    let export = |checkpoint: &str, dim: &str| {
        rail(&[
            "export",
            "--checkpoint",
            checkpoint,
            "--environment-state-dim",
            dim,
            "--out",
            lr,
        ])
    };
    // Bad input names the option.
    let (code, _, err) = export(ck, "6");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--environment-state-dim 6"), "{err}");
    let (code, _, err) = export(ds, "2");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--checkpoint"), "{err}");
    let (code, out, err) = export(ck, "2");
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("observation.state 4, observation.environment_state 2"),
        "{out}"
    );
    assert!(err.contains("note: rail trained this policy"), "{err}");
    for f in [
        "config.json",
        "model.safetensors",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
    ] {
        assert!(std::path::Path::new(lr).join(f).exists(), "{f} missing");
    }
    // Not overwritten.
    let (code, _, err) = export(ck, "2");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("not empty"), "{err}");
    // rail evaluates the exported checkpoint (read back as a LeRobot one).
    let report = dir.join("r.json");
    let (code, _, err) = rail(&[
        "maze",
        "eval",
        "--maze",
        "u",
        "--policy",
        "diffusion",
        "--checkpoint",
        lr,
        "--episodes",
        "1",
        "--max-steps",
        "50",
        "--out",
        report.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
