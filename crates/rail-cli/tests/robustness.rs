//! Issue 8, one test per class of failure of the binary: out-of-range options, sizes beyond
//! memory, options that do not apply, output files (never half-written, never silently
//! overwritten, checked before a run), a closed stdout, missing or damaged checkpoints,
//! diverging training, and `--resume` with changed options or a corrupt state.

mod common;
use common::rail;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn example(name: &str) -> String {
    root().join("examples").join(name).to_string_lossy().into_owned()
}

/// A fresh scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let d = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rail-robust-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// Runs `rail args` and asserts exit code 2 with `needle` in the message.
fn refused(args: &[&str], needle: &str) -> String {
    let (code, _, err) = rail(args);
    assert_eq!(code, 2, "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: wanted {needle:?} in: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    err
}

/// The tiny Diffusion Policy settings of the end-to-end tests.
const TINY: [&str; 8] = [
    "--batch",
    "4",
    "--horizon",
    "16",
    "--down-dims",
    "16,32",
    "--inference-steps",
    "2",
];

/// A 3000-frame U-maze dataset, made once for the tests that train.
fn dataset() -> String {
    static DS: OnceLock<String> = OnceLock::new();
    DS.get_or_init(|| {
        let d = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("rail-robust-{}-dataset", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let (code, _, err) = rail(&[
            "data",
            "maze",
            "--maze",
            "u",
            "--steps",
            "3000",
            "--seed",
            "4",
            "--out",
            &s(&d),
        ]);
        assert_eq!(code, 0, "{err}");
        s(&d)
    })
    .clone()
}

/// Trains the tiny policy for `steps` steps into `out` (with `extra` options).
fn train(out: &Path, steps: &str, extra: &[&str]) -> (i32, String, String) {
    let ds = dataset();
    let mut args = vec!["train", "--dataset", &ds, "--steps", steps];
    let out = s(out);
    args.extend(["--out", &out]);
    args.extend(TINY);
    args.extend(extra);
    rail(&args)
}

#[test]
fn numeric_options_out_of_range_exit_2_naming_the_option() {
    let cases: &[(&[&str], &str)] = &[
        (&["audit", "--partitions", "0"], "--partitions"),
        (&["audit", "--partitions", "1,64"], "--partitions"),
        (&["audit", "--refine", "7"], "--refine"),
        (&["audit", "--cases", "0"], "--cases"),
        (&["audit", "--cases", "100000000000"], "--cases"),
        (&["bench", "verify", "--partitions", "0"], "--partitions"),
        (&["bench", "verify", "--iters", "0"], "--iters"),
        (&["bench", "policy", "--checkpoint", "x", "--iters", "0"], "--iters"),
        (
            &["verify", "--scene", "x", "--plan", "y", "--partitions", "33"],
            "--partitions",
        ),
        (&["verify", "--scene", "x", "--plan", "y", "--refine", "7"], "--refine"),
        (&["maze", "eval", "--episodes", "0"], "--episodes"),
        (&["maze", "eval", "--episodes", "1000000000"], "--episodes"),
        (&["maze", "eval", "--max-steps", "0"], "--max-steps"),
        (&["maze", "eval", "--noise=-1"], "--noise"),
        (&["maze", "eval", "--noise", "nan"], "--noise"),
        (&["maze", "eval", "--success-radius", "0"], "--success-radius"),
        (&["maze", "eval", "--speed-limit", "inf"], "--speed-limit"),
        (&["maze", "eval", "--wall-margin=-0.1"], "--wall-margin"),
        (&["maze", "eval", "--inference-steps", "0"], "--inference-steps"),
        (
            &["maze", "plot", "--heatmap-episodes", "1000000000"],
            "--heatmap-episodes",
        ),
        (&["data", "maze", "--steps", "0", "--out", "x"], "--steps"),
        (&["data", "maze", "--steps", "1e12", "--out", "x"], "--steps"),
        (&["data", "maze", "--labels", "clean", "--out", "x"], "--labels"),
        (
            &["train", "--dataset", "x", "--out", "y", "--down-dims", "0"],
            "--down-dims",
        ),
        (
            &["train", "--dataset", "x", "--out", "y", "--down-dims", "100000"],
            "--down-dims",
        ),
        (&["train", "--dataset", "x", "--out", "y", "--steps", "0"], "--steps"),
        (&["train", "--dataset", "x", "--out", "y", "--batch", "0"], "--batch"),
        (
            &["train", "--dataset", "x", "--out", "y", "--batch", "100000"],
            "--batch",
        ),
        (
            &["train", "--dataset", "x", "--out", "y", "--horizon", "100000"],
            "--horizon",
        ),
        (&["train", "--dataset", "x", "--out", "y", "--lr", "0"], "--lr"),
        (&["train", "--dataset", "x", "--out", "y", "--lr", "inf"], "--lr"),
        (
            &["train", "--dataset", "x", "--out", "y", "--dim-model", "0"],
            "--dim-model",
        ),
        (&["train", "--dataset", "x", "--out", "y", "--plans", "1"], "--plans"),
    ];
    for (args, needle) in cases {
        refused(args, needle);
    }
    // Every option's help states its range or its choices.
    let (code, help, _) = rail(&["maze", "eval", "--help"]);
    assert_eq!(code, 0);
    assert!(
        help.contains("1..=1000000") && help.contains("[default: 100]"),
        "{help}"
    );
}

#[test]
fn sizes_beyond_memory_are_refused_before_allocating() {
    // A batch larger than the dataset it is drawn from.
    let dir = scratch("sizes");
    let ds = dataset();
    refused(
        &[
            "train",
            "--dataset",
            &ds,
            "--out",
            &s(&dir.join("ck")),
            "--batch",
            "4096",
        ],
        "exceeds the 3000 dataset frames",
    );
    // What the machine cannot hold is refused with the estimate, before anything is written
    // (the dataset streams to disk, so the disk is what bounds it).
    let d = dir.join("d");
    if rail_cli::limits::available_disk(&dir).is_some_and(|a| (a as f64) < rail_cli::data::disk_bytes(1_000_000_000)) {
        let t0 = std::time::Instant::now();
        refused(
            &["data", "maze", "--steps", "1000000000", "--out", &s(&d)],
            "--steps 1000000000 needs about",
        );
        assert!(t0.elapsed().as_secs() < 10);
        assert!(!d.exists());
    }
    let wide = rail_cli::train::diffusion_bytes(&[4096; 4], 3000, 1024);
    if rail_cli::limits::available_memory().is_some_and(|a| (a as f64) < wide) {
        let err = refused(
            &[
                "train",
                "--dataset",
                &ds,
                "--out",
                &s(&dir.join("w")),
                "--down-dims",
                "4096,4096,4096,4096",
                "--batch",
                "3000",
                "--horizon",
                "1024",
            ],
            "--down-dims 4096,4096,4096,4096 with --batch 3000 and --horizon 1024 needs about",
        );
        assert!(!dir.join("w").join("config.json").exists(), "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn options_that_do_not_apply_are_refused() {
    let ck = s(&root().join("models/diffusion-medium"));
    let cases: &[(&[&str], &str)] = &[
        (
            &["maze", "eval", "--policy", "expert", "--checkpoint", &ck],
            "--checkpoint does not apply to --policy expert",
        ),
        (
            &["maze", "eval", "--policy", "backup", "--noise", "0.3"],
            "--noise does not apply",
        ),
        (
            &[
                "maze",
                "eval",
                "--policy",
                "diffusion",
                "--checkpoint",
                &ck,
                "--guidance-scale",
                "1",
            ],
            "--guidance-scale",
        ),
        (
            &[
                "maze",
                "eval",
                "--policy",
                "act",
                "--checkpoint",
                &ck,
                "--inference-steps",
                "5",
            ],
            "--inference-steps",
        ),
        (
            &["maze", "plot", "--policy", "expert", "--checkpoint", &ck],
            "--checkpoint does not apply",
        ),
        (
            &[
                "train",
                "--policy",
                "act",
                "--dataset",
                "x",
                "--out",
                "y",
                "--down-dims",
                "16,32",
            ],
            "--down-dims does not apply to --policy act",
        ),
        (
            &[
                "train",
                "--policy",
                "diffusion",
                "--dataset",
                "x",
                "--out",
                "y",
                "--base",
                "z",
            ],
            "--base does not apply",
        ),
        (
            &[
                "train",
                "--policy",
                "diffusion",
                "--dataset",
                "x",
                "--out",
                "y",
                "--dim-model",
                "64",
            ],
            "--dim-model",
        ),
        (
            &[
                "train",
                "--policy",
                "guided",
                "--dataset",
                "x",
                "--out",
                "y",
                "--horizon",
                "16",
            ],
            "--horizon",
        ),
        (
            &["train", "--policy", "expert", "--dataset", "x", "--out", "y"],
            "--policy",
        ),
    ];
    for (args, needle) in cases {
        refused(args, needle);
    }
    // `rail train --help` offers only what it can train.
    let (_, help, _) = rail(&["train", "--help"]);
    assert!(help.contains("diffusion") && help.contains("act"), "{help}");
    assert!(!help.contains("expert") && !help.contains("backup"), "{help}");
    // Messages carry no Rust Debug text.
    let (code, out, err) = rail(&["maze", "eval", "--maze", "u", "--episodes", "1", "--max-steps", "20"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("speed limit 5 m/s") && !out.contains("Some("), "{out}");
}

#[test]
fn outputs_are_written_whole_never_overwritten_and_checked_first() {
    let dir = scratch("outputs");
    let report = dir.join("r.json");
    let eval = |extra: &[&str]| {
        let r = s(&report);
        let mut args = vec![
            "maze",
            "eval",
            "--maze",
            "u",
            "--episodes",
            "2",
            "--max-steps",
            "30",
            "--out",
            &r,
        ];
        args.extend(extra);
        rail(&args)
    };
    let (code, _, err) = eval(&[]);
    assert_eq!(code, 0, "{err}");
    let first = std::fs::read_to_string(&report).unwrap();
    // An existing report is kept unless --force.
    std::fs::write(&report, "keep me").unwrap();
    let (code, _, err) = eval(&[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("exists") && err.contains("--force"), "{err}");
    assert_eq!(std::fs::read_to_string(&report).unwrap(), "keep me");
    let (code, _, err) = eval(&["--force"]);
    assert_eq!(code, 0, "{err}");
    let episodes = |t: &str| serde_json::from_str::<serde_json::Value>(t).unwrap()["episodes"].clone();
    assert_eq!(episodes(&std::fs::read_to_string(&report).unwrap()), episodes(&first));
    // The same for the audit.
    let audit = dir.join("a.json");
    std::fs::write(&audit, "keep me").unwrap();
    refused(&["audit", "--cases", "2", "--out", &s(&audit)], "exists");
    assert_eq!(std::fs::read_to_string(&audit).unwrap(), "keep me");
    // An --out that cannot be written is refused before the run (a million episodes would
    // take hours).
    let t0 = std::time::Instant::now();
    refused(
        &[
            "maze",
            "eval",
            "--episodes",
            "1000000",
            "--out",
            &s(&dir.join("no/such/dir/r.json")),
        ],
        "cannot be written",
    );
    refused(&["audit", "--cases", "10000000", "--out", &s(&dir)], "is a directory");
    assert!(t0.elapsed().as_secs() < 10);
    // Figures are complete SVG documents, and no temporary file is left anywhere.
    let figs = dir.join("figs");
    let (code, _, err) = rail(&[
        "maze",
        "plot",
        "--maze",
        "u",
        "--heatmap-episodes",
        "2",
        "--out-dir",
        &s(&figs),
    ]);
    assert_eq!(code, 0, "{err}");
    for f in ["episode-0.svg", "interventions.svg"] {
        let svg = std::fs::read_to_string(figs.join(f)).unwrap();
        assert!(svg.trim_end().ends_with("</svg>"), "{f}");
    }
    // A dataset is renamed into place whole.
    let (code, _, err) = rail(&[
        "data",
        "maze",
        "--maze",
        "u",
        "--steps",
        "500",
        "--out",
        &s(&dir.join("ds")),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(dir.join("ds/meta/info.json").is_file());
    for d in [&dir, &figs] {
        for e in std::fs::read_dir(d).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(!name.contains(".tmp"), "temporary file left: {name}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `rail args` with stdout closed before it writes; returns (exit code, stderr).
fn with_closed_stdout(args: &[&str]) -> (Option<i32>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rail"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into())
}

#[test]
fn a_closed_stdout_ends_the_program_quietly() {
    let dir = scratch("pipe");
    // 600 plans: more output than a pipe buffers, so a write fails even if one came early.
    let plan = std::fs::read_to_string(example("panda_plan.json")).unwrap();
    let batch = dir.join("batch.json");
    std::fs::write(&batch, format!("[{}]", vec![plan.trim(); 600].join(","))).unwrap();
    let scene = example("panda_scene.json");
    let runs: [&[&str]; 3] = [
        &["verify", "--scene", &scene, "--plan", &s(&batch)],
        &["maze", "eval", "--maze", "u", "--episodes", "1", "--max-steps", "20"],
        &["audit", "--cases", "2"],
    ];
    for args in runs {
        let (code, err) = with_closed_stdout(args);
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{args:?}: {err}"
        );
        assert_ne!(code, Some(101), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn missing_and_damaged_checkpoints_are_named_in_one_short_line() {
    let dir = scratch("checkpoints");
    let eval = |ck: &Path| {
        rail(&[
            "maze",
            "eval",
            "--maze",
            "u",
            "--policy",
            "diffusion",
            "--checkpoint",
            &s(ck),
            "--episodes",
            "1",
            "--max-steps",
            "20",
        ])
    };
    let (code, _, err) = eval(&dir.join("missing"));
    assert_eq!(code, 2);
    assert!(err.contains("not found") && !err.contains("mismatch"), "{err}");
    let ck = dir.join("ck");
    let (code, _, err) = train(&ck, "2", &[]);
    assert_eq!(code, 0, "{err}");
    let config = std::fs::read_to_string(ck.join("config.json")).unwrap();
    let damage = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut j: serde_json::Value = serde_json::from_str(&config).unwrap();
        edit(&mut j);
        std::fs::write(ck.join("config.json"), j.to_string()).unwrap();
        let (code, _, err) = eval(&ck);
        std::fs::write(ck.join("config.json"), &config).unwrap();
        assert_eq!(code, 2, "{err}");
        assert!(
            err.len() < 600 && err.lines().count() == 1,
            "{} bytes: {err}",
            err.len()
        );
        err
    };
    let err = damage(&|j| j["config"]["down_dims"] = serde_json::json!([16, 64]));
    assert!(err.contains("does not match config.json"), "{err}");
    let err = damage(&|j| j["action_normalizer"]["min"][0] = serde_json::json!(1e9));
    assert!(err.contains("action_normalizer"), "{err}");
    // A NaN weight (the weight file's last float).
    let weights = ck.join("model.safetensors");
    let mut bytes = std::fs::read(&weights).unwrap();
    let n = bytes.len();
    bytes[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&weights, &bytes).unwrap();
    let (code, _, err) = eval(&ck);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("NaN or infinite"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn diverging_training_stops_and_keeps_the_last_good_checkpoint() {
    let dir = scratch("diverge");
    let ck = dir.join("ck");
    let (code, _, err) = train(&ck, "60", &["--lr", "1e30", "--save-every", "1"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("training diverged at step"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // Whatever was saved is the last good checkpoint, and it loads.
    if ck.join("config.json").exists() {
        assert!(err.contains("last good checkpoint"), "{err}");
        // loss.json is written with every checkpoint, so it holds the saved steps' losses.
        let read = |p: std::path::PathBuf| -> serde_json::Value {
            serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
        };
        let saved_step = read(ck.join("train_state/state.json"))["step"].as_u64().unwrap();
        let losses = read(ck.join("loss.json"))["loss"].as_array().unwrap().len() as u64;
        assert_eq!(losses, saved_step);
        let (code, _, err) = rail(&[
            "maze",
            "eval",
            "--maze",
            "u",
            "--policy",
            "diffusion",
            "--checkpoint",
            &s(&ck),
            "--episodes",
            "1",
            "--max-steps",
            "20",
        ]);
        assert_eq!(code, 0, "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_refuses_changed_options_and_names_a_corrupt_state() {
    let dir = scratch("resume");
    let ck = dir.join("ck");
    let (code, _, err) = train(&ck, "2", &[]);
    assert_eq!(code, 0, "{err}");
    let ds = dataset();
    let resume = |extra: &[&str]| {
        let c = s(&ck);
        let mut args = vec!["train", "--dataset", &ds, "--out", &c, "--steps", "3", "--resume"];
        args.extend(extra);
        rail(&args)
    };
    for (extra, needle) in [
        (&["--down-dims", "16,64"][..], "--down-dims 16,64 (saved: 16,32)"),
        (&["--batch", "8"][..], "--batch 8 (saved: 4)"),
        (&["--horizon", "32"][..], "--horizon 32 (saved: 16)"),
        (&["--lr", "0.001"][..], "--lr 0.001 (saved: 0.0001)"),
    ] {
        let (code, _, err) = resume(extra);
        assert_eq!(code, 2, "{extra:?}: {err}");
        assert!(err.contains(needle), "{extra:?}: {err}");
    }
    // Options left out keep the saved ones (the tiny architecture, not the defaults).
    let (code, out, err) = resume(&[]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("trained 1 steps after resuming at 2 (batch 4)"), "{out}");
    std::fs::write(ck.join("train_state/state.json"), "{\"type\": \"diff").unwrap();
    let (code, _, err) = rail(&["train", "--dataset", &ds, "--out", &s(&ck), "--steps", "5", "--resume"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("state.json is corrupt"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Progress lines on a stderr that cannot be written (a full disk) are lost, not the run:
/// the report is still printed and the exit code is 0.
#[cfg(target_os = "linux")]
#[test]
fn an_unwritable_stderr_costs_the_progress_not_the_report() {
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_rail"))
        .args(["maze", "eval", "--maze", "u", "--episodes", "2"])
        .stderr(Stdio::from(full))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stdout).contains("Succ %"));
}
