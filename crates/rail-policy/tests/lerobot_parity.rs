//! LeRobot interoperability: checkpoints written by the real LeRobot package (0.4 and 0.3
//! layouts; `tools/lerobot-fixtures/make_fixtures.py` made them) load, and give LeRobot's
//! PyTorch actions for the same observations and initial noise, within 1e-4.

use std::path::{Path, PathBuf};

use rail_policy::lerobot::load_lerobot_diffusion;
use rail_policy::lerobot_export::{export_lerobot_diffusion, POSTPROCESSOR_STATE, PREPROCESSOR_STATE};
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
    check_parity_in(&fixture(version), version);
}

/// LeRobot's actions (the fixture's `parity.json`) from the checkpoint in `dir`.
fn check_parity_in(dir: &Path, version: &str) {
    let dir = dir.to_path_buf();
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

fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-lerobot-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The f32 tensors of a safetensors file by name: shape and values.
fn tensors(path: &Path) -> std::collections::BTreeMap<String, (Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(name, v)| {
            let vals = v
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (name, (v.shape().to_vec(), vals))
        })
        .collect()
}

#[test]
fn exporting_a_lerobot_checkpoint_gives_back_its_tensors_and_lerobot_s_actions() {
    let (policy, _) = load_lerobot_diffusion(&fixture("0.4")).unwrap();
    let out = scratch("export-fixture");
    let notes = export_lerobot_diffusion(&policy, 2, &out).unwrap();
    assert!(notes.is_empty(), "{notes:?}");
    // The same parameters, names, shapes and values as LeRobot wrote them.
    let (want, got) = (
        tensors(&fixture("0.4").join("model.safetensors")),
        tensors(&out.join("model.safetensors")),
    );
    assert_eq!(want.keys().collect::<Vec<_>>(), got.keys().collect::<Vec<_>>());
    for (name, w) in &want {
        assert_eq!(w, &got[name], "{name}");
    }
    // The statistics LeRobot normalises with (state and action, MIN_MAX).
    let want = tensors(&fixture("0.4").join(PREPROCESSOR_STATE));
    for out_file in [PREPROCESSOR_STATE, POSTPROCESSOR_STATE] {
        let got = tensors(&out.join(out_file));
        for key in [
            "observation.state.min",
            "observation.state.max",
            "action.min",
            "action.max",
        ] {
            for (w, g) in want[key].1.iter().zip(&got[key].1) {
                assert!((w - g).abs() <= 1e-5 * w.abs().max(1.0), "{out_file} {key}: {w} vs {g}");
            }
        }
    }
    // Read back, the exported checkpoint gives LeRobot's own actions.
    std::fs::copy(fixture("0.4").join("parity.json"), out.join("parity.json")).unwrap();
    check_parity_in(&out, "0.4 exported");
    let cfg: Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["drop_n_last_frames"], 7);
    assert_eq!(cfg["input_features"]["observation.environment_state"]["shape"][0], 2);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_rail_policy_exported_to_lerobot_and_read_back_predicts_the_same() {
    use rail_policy::diffusion::{DiffusionConfig, DiffusionPolicy, MinMaxNormalizer};
    let config = DiffusionConfig {
        horizon: 16,
        n_obs_steps: 2,
        n_action_steps: 8,
        obs_dim: 5,
        action_dim: 2,
        num_train_timesteps: 100,
        num_inference_steps: 10,
        down_dims: vec![16, 32],
        kernel_size: 5,
        n_groups: 8,
        diffusion_step_embed_dim: 32,
        action_start: 0,
    };
    // Column 1 is constant (rail only shifts it), column 4 nearly so.
    let rows: Vec<Vec<f32>> = (0..50)
        .map(|i| {
            let t = i as f32 / 10.0;
            vec![t.sin() * 3.0, 0.25, t * 0.1 - 2.0, 100.0 + t, 1e-5 * t]
        })
        .collect();
    let obs = MinMaxNormalizer::fit(5, rows.iter().map(|r| &r[..])).unwrap();
    let acts: Vec<Vec<f32>> = (0..50)
        .map(|i| vec![i as f32 * 0.01 - 0.2, -(i as f32) * 0.3])
        .collect();
    let act = MinMaxNormalizer::fit(2, acts.iter().map(|r| &r[..])).unwrap();
    let policy = DiffusionPolicy::new(config, obs, act, 11).unwrap();
    let out = scratch("export-rail");
    // rail's windows start at the last observation: LeRobot's chunk starts one index later.
    let notes = export_lerobot_diffusion(&policy, 2, &out).unwrap();
    assert!(notes.len() == 1 && notes[0].contains("1 step(s) later"), "{notes:?}");
    let (back, notes) = load_lerobot_diffusion(&out).unwrap();
    assert!(notes.is_empty(), "{notes:?}");
    assert_eq!(back.config().action_start, 1);
    let history = vec![rows[3].clone(), rows[4].clone()];
    // The same denoised horizon for the same noise: the weights and normalisers are the same.
    for k in 0..2 {
        let noise: Vec<f32> = (0..16 * 2)
            .map(|i| ((i * 7 + k * 13) % 11) as f32 / 5.0 - 1.0)
            .collect();
        let (a, b) = (
            policy.denoise_horizon(&history, &noise).unwrap(),
            back.denoise_horizon(&history, &noise).unwrap(),
        );
        let d = max_abs_diff(&a, &b);
        assert!(d < 1e-4, "noise {k}: {d}");
    }
    // The split must leave observation.state at least one value, and name the environment state.
    for bad in [0, 5] {
        let e = export_lerobot_diffusion(&policy, bad, &scratch("export-bad")).unwrap_err();
        assert!(e.to_string().contains("environment_state_dim"), "{e}");
    }
    let _ = std::fs::remove_dir_all(&out);
}
