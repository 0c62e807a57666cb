//! LeRobot interoperability: checkpoints written by the real LeRobot package (0.4 and 0.3
//! layouts; `tools/lerobot-fixtures/make_fixtures.py` made them) load, and give LeRobot's
//! PyTorch actions for the same observations and initial noise, within 1e-4.

use std::path::{Path, PathBuf};

use rail_policy::lerobot::load_lerobot_diffusion;
use rail_policy::{load_policy, PolicyError};
use serde_json::Value;

fn fixture(version: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(format!("lerobot-{version}"))
}

fn rows(v: &Value) -> Vec<Vec<f32>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect()
        })
        .collect()
}

fn max_abs_diff(a: &[Vec<f32>], b: &[Vec<f32>]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| {
            assert_eq!(x.len(), y.len());
            x.iter().zip(y).map(|(p, q)| (p - q).abs())
        })
        .fold(0.0, f32::max)
}

fn check_parity(version: &str) {
    let dir = fixture(version);
    let (policy, notes) = load_lerobot_diffusion(&dir).unwrap_or_else(|e| panic!("lerobot {version}: {e}"));
    assert!(notes.is_empty(), "{notes:?}");
    let fx: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("parity.json")).unwrap()).unwrap();
    let c = policy.config().clone();
    assert_eq!(c.action_start, c.n_obs_steps - 1);
    let mut worst = 0.0f32;
    for case in fx["cases"].as_array().unwrap() {
        let history: Vec<Vec<f32>> = rows(&case["state"])
            .into_iter()
            .zip(rows(&case["environment_state"]))
            .map(|(mut s, e)| {
                s.extend(e);
                s
            })
            .collect();
        let noise: Vec<f32> = rows(&case["noise"]).concat();
        let horizon = policy.denoise_horizon(&history, &noise).unwrap();
        let want = rows(&case["horizon_actions"]);
        let d = max_abs_diff(&horizon, &want);
        // The executed slice LeRobot's select_action queues.
        let executed = &horizon[c.action_start..c.action_start + c.n_action_steps];
        let d_exec = max_abs_diff(executed, &rows(&case["executed_actions"]));
        worst = worst.max(d).max(d_exec);
        // A different initial noise gives different actions: the comparison is not vacuous.
        let other: Vec<f32> = noise.iter().map(|v| -v).collect();
        assert!(max_abs_diff(&policy.denoise_horizon(&history, &other).unwrap(), &want) > 1e-2);
    }
    eprintln!("lerobot {version}: worst |rail - lerobot| = {worst:e}");
    assert!(worst < 1e-4, "lerobot {version}: max abs difference {worst}");
}

#[test]
fn parity_with_lerobot_0_4_processor_layout() {
    check_parity("0.4");
}

#[test]
fn parity_with_lerobot_0_3_buffer_layout() {
    check_parity("0.3");
}

#[test]
fn load_policy_opens_lerobot_directories() {
    let p = load_policy(&fixture("0.4")).unwrap();
    assert_eq!(p.kind(), "diffusion");
    assert_eq!(p.obs_dim(), 6);
    assert_eq!(p.n_obs_steps(), 2);
    // Chunks start at the action of the last observation (LeRobot's start = n_obs_steps - 1).
    assert_eq!(p.chunk_len(), 15);
    let chunk = p.predict_chunk(&[vec![0.1; 6], vec![0.2; 6]], 3).unwrap();
    assert_eq!(chunk.len(), 15);
}

/// Copies a fixture into a temp dir, lets `edit` change it, and loads it.
fn load_edited(version: &str, name: &str, edit: impl FnOnce(&Path)) -> Result<(), PolicyError> {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rail-lerobot-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(fixture(version)).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    edit(&dir);
    let r = load_lerobot_diffusion(&dir).map(|_| ());
    std::fs::remove_dir_all(&dir).unwrap();
    r
}

fn edit_config(dir: &Path, f: impl FnOnce(&mut Value)) {
    let p = dir.join("config.json");
    let mut j: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut j);
    std::fs::write(p, j.to_string()).unwrap();
}

#[test]
fn bad_lerobot_checkpoints_are_refused_with_a_clear_error() {
    let e = load_edited("0.4", "dims", |d| {
        edit_config(d, |j| j["down_dims"] = serde_json::json!([16, 48]))
    });
    assert!(matches!(e, Err(PolicyError::Checkpoint(_))), "{e:?}");
    let e = load_edited("0.4", "img", |d| {
        edit_config(d, |j| {
            j["input_features"]["observation.image"] = serde_json::json!({"type": "VISUAL", "shape": [3, 96, 96]})
        })
    });
    assert!(
        matches!(&e, Err(PolicyError::Config(m)) if m.contains("observation.image")),
        "{e:?}"
    );
    let e = load_edited("0.4", "sched", |d| {
        edit_config(d, |j| j["beta_schedule"] = "linear".into())
    });
    assert!(
        matches!(&e, Err(PolicyError::Config(m)) if m.contains("beta_schedule")),
        "{e:?}"
    );
    let e = load_edited("0.4", "stats", |d| {
        std::fs::remove_file(d.join("policy_preprocessor_step_3_normalizer_processor.safetensors")).unwrap()
    });
    assert!(matches!(e, Err(PolicyError::Checkpoint(_))), "{e:?}");
    let e = load_edited("0.3", "weights", |d| {
        std::fs::remove_file(d.join("model.safetensors")).unwrap()
    });
    assert!(matches!(e, Err(PolicyError::Checkpoint(_))), "{e:?}");
    // DDPM checkpoints load, sampled with DDIM, and say so.
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-lerobot-ddpm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(fixture("0.4")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    edit_config(&dir, |j| {
        j["noise_scheduler_type"] = "DDPM".into();
        j["num_inference_steps"] = Value::Null;
    });
    let (p, notes) = load_lerobot_diffusion(&dir).unwrap();
    assert_eq!(p.config().num_inference_steps, 100);
    assert!(notes.iter().any(|n| n.contains("DDPM")), "{notes:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
