//! Writing a rail Diffusion Policy in LeRobot's checkpoint layout (>= 0.4: `config.json`,
//! `model.safetensors` with LeRobot's parameter names and PyTorch's layouts, and the
//! normaliser statistics in the pre- and post-processor files), so that LeRobot's own tools
//! load it, and so that [`crate::lerobot::load_lerobot_diffusion`] reads it back to the same
//! predictions (the round trip is tested both ways).
//!
//! rail's observation is LeRobot's global condition per step: `observation.state` followed by
//! `observation.environment_state`. A rail checkpoint does not record where one ends and the
//! other begins, so the caller says how many of the last observation values are the
//! environment state (rail's maze: the goal, 2). LeRobot's Diffusion Policy needs an image or an
//! environment state among its inputs, so at least one is required.
//!
//! LeRobot executes a chunk from index `n_obs_steps - 1` of the denoised horizon (its windows
//! start at the first observation); rail's own training windows start at the last one
//! (`action_start` 0). Such a policy is written as it is, with a note: LeRobot then executes
//! the plan from one index later (for two observations), and rail reads the export back as a
//! LeRobot checkpoint (`action_start = n_obs_steps - 1`); the denoised horizon is the same.
//!
//! The normalisers are written as LeRobot's `MIN_MAX` statistics chosen so that LeRobot's
//! rule (`2 (x - min) / (max - min) - 1`) is rail's affine map `scale x + offset` for every
//! dimension, also those rail only shifts (a range below
//! [`MinMaxNormalizer::RANGE_EPS`]): `min = (-1 - offset) / scale`, `max = (1 - offset) / scale`.

use std::collections::BTreeMap;
use std::path::Path;

use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot};
use serde_json::{json, Value};

use crate::diffusion::{DiffusionPolicy, CONFIG_FILE, WEIGHTS_FILE};
use crate::error::PolicyError;
use crate::normalize::MinMaxNormalizer;

/// The processor files LeRobot 0.4 writes beside a policy (and reads back by these names).
pub const PREPROCESSOR: &str = "policy_preprocessor.json";
pub const PREPROCESSOR_STATE: &str = "policy_preprocessor_step_3_normalizer_processor.safetensors";
pub const POSTPROCESSOR: &str = "policy_postprocessor.json";
pub const POSTPROCESSOR_STATE: &str = "policy_postprocessor_step_0_unnormalizer_processor.safetensors";

fn err(m: impl Into<String>) -> PolicyError {
    PolicyError::Config(format!("LeRobot export: {}", m.into()))
}

/// LeRobot's name of a U-Net parameter from rail's (after burn's PyTorch adapter: `gamma` /
/// `beta` already `weight` / `bias`): the inverse of the loader's key remapping.
pub fn lerobot_parameter_name(rail: &str) -> String {
    let mut s = rail.to_string();
    // The final block first: its `block` / `conv` are not the generic conv-norm pair.
    if let Some(rest) = s.strip_prefix("final_conv.block.") {
        s = format!("final_conv.0.{rest}");
    } else if let Some(rest) = s.strip_prefix("final_conv.conv.") {
        s = format!("final_conv.1.{rest}");
    }
    for (from, to) in [
        ("diffusion_step_encoder.linear1.", "diffusion_step_encoder.1."),
        ("diffusion_step_encoder.linear2.", "diffusion_step_encoder.3."),
    ] {
        if let Some(rest) = s.strip_prefix(from) {
            s = format!("{to}{rest}");
        }
    }
    for side in ["down", "up"] {
        let prefix = format!("{side}_modules.");
        if let Some(rest) = s.strip_prefix(&prefix) {
            if let Some((level, tail)) = rest.split_once('.') {
                let sample = if side == "down" { "downsample." } else { "upsample." };
                let tail = if let Some(t) = tail.strip_prefix("res1.") {
                    format!("0.{t}")
                } else if let Some(t) = tail.strip_prefix("res2.") {
                    format!("1.{t}")
                } else if let Some(t) = tail.strip_prefix(sample) {
                    format!("2.{t}")
                } else {
                    tail.to_string()
                };
                s = format!("{prefix}{level}.{tail}");
            }
        }
    }
    let s = s
        .replace(".conv.", ".block.0.")
        .replace(".norm.", ".block.1.")
        .replace(".cond_encoder.", ".cond_encoder.1.");
    format!("diffusion.unet.{s}")
}

/// LeRobot `MIN_MAX` statistics that reproduce `norm` exactly (see the module documentation).
fn min_max(norm: &MinMaxNormalizer, range: std::ops::Range<usize>) -> (Vec<f32>, Vec<f32>) {
    let (mut min, mut max) = (Vec::new(), Vec::new());
    for i in range {
        let (s, o) = norm.scale_offset(i);
        min.push((-1.0 - o) / s);
        max.push((1.0 - o) / s);
    }
    (min, max)
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Writes `tensors` (name, shape, little-endian f32 bytes) as a safetensors file.
fn write_safetensors(path: &Path, tensors: &BTreeMap<String, (Vec<usize>, Vec<u8>)>) -> Result<(), PolicyError> {
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(name, (shape, bytes))| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .map(|v| (name.clone(), v))
                .map_err(|e| PolicyError::Checkpoint(format!("{name}: {e}")))
        })
        .collect::<Result<_, _>>()?;
    let bytes = safetensors::serialize(views, None).map_err(|e| PolicyError::Checkpoint(e.to_string()))?;
    std::fs::write(path, bytes)?;
    Ok(())
}

fn features(state: usize, env: usize, action: usize) -> (Value, Value) {
    (
        json!({
            "observation.state": {"type": "STATE", "shape": [state]},
            "observation.environment_state": {"type": "ENV", "shape": [env]},
        }),
        json!({"action": {"type": "ACTION", "shape": [action]}}),
    )
}

/// Writes `policy` into `dir` (created if needed; existing files of these names are replaced)
/// as a LeRobot >= 0.4 Diffusion Policy checkpoint whose last `environment_state_dim`
/// observation values are `observation.environment_state`. Returns notes on what LeRobot will
/// run differently (see the module documentation).
pub fn export_lerobot_diffusion(
    policy: &DiffusionPolicy,
    environment_state_dim: usize,
    dir: &Path,
) -> Result<Vec<String>, PolicyError> {
    let c = policy.config();
    if environment_state_dim == 0 || environment_state_dim >= c.obs_dim {
        return Err(err(format!(
            "environment_state_dim {environment_state_dim}: must be 1..{} (LeRobot's Diffusion Policy needs an environment state or an image, and observation.state at least one value; this policy observes {} values)",
            c.obs_dim, c.obs_dim
        )));
    }
    let mut notes = Vec::new();
    let lerobot_start = c.n_obs_steps.saturating_sub(1);
    if c.action_start != lerobot_start {
        notes.push(format!(
            "rail trained this policy with its chunks starting at index {} of the denoised horizon; LeRobot executes from index {lerobot_start} (n_obs_steps - 1), {} step(s) later in the plan",
            c.action_start,
            lerobot_start as i64 - c.action_start as i64
        ));
    }
    // LeRobot requires n_action_steps <= horizon - n_obs_steps + 1.
    let n_action_steps = c.n_action_steps.min(c.horizon.saturating_sub(lerobot_start).max(1));
    if n_action_steps != c.n_action_steps {
        notes.push(format!(
            "n_action_steps {} is more than LeRobot allows from index {lerobot_start} of a {}-step horizon: written as {n_action_steps}",
            c.n_action_steps, c.horizon
        ));
    }
    let state_dim = c.obs_dim - environment_state_dim;
    std::fs::create_dir_all(dir)?;
    let (inputs, outputs) = features(state_dim, environment_state_dim, c.action_dim);
    let norm_map = json!({"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ENV": "MIN_MAX", "ACTION": "MIN_MAX"});
    // LeRobot 0.4.4's DiffusionConfig fields; the ones rail has no counterpart for at
    // LeRobot's defaults.
    let config = json!({
        "type": "diffusion",
        "n_obs_steps": c.n_obs_steps,
        "input_features": inputs,
        "output_features": outputs,
        "device": "cpu",
        "use_amp": false,
        "use_peft": false,
        "push_to_hub": false,
        "repo_id": null,
        "private": null,
        "tags": null,
        "license": null,
        "pretrained_path": null,
        "horizon": c.horizon,
        "n_action_steps": n_action_steps,
        "normalization_mapping": norm_map,
        "drop_n_last_frames": (c.horizon + 1).saturating_sub(n_action_steps + c.n_obs_steps),
        "vision_backbone": "resnet18",
        "resize_shape": null,
        "crop_ratio": 1.0,
        "crop_shape": null,
        "crop_is_random": true,
        "pretrained_backbone_weights": null,
    });
    let rest = json!({
        "use_group_norm": true,
        "spatial_softmax_num_keypoints": 32,
        "use_separate_rgb_encoder_per_camera": false,
        "down_dims": c.down_dims,
        "kernel_size": c.kernel_size,
        "n_groups": c.n_groups,
        "diffusion_step_embed_dim": c.diffusion_step_embed_dim,
        "use_film_scale_modulation": true,
        "noise_scheduler_type": "DDIM",
        "num_train_timesteps": c.num_train_timesteps,
        "beta_schedule": "squaredcos_cap_v2",
        "beta_start": 0.0001,
        "beta_end": 0.02,
        "prediction_type": "epsilon",
        "clip_sample": true,
        "clip_sample_range": 1.0,
        "num_inference_steps": c.num_inference_steps,
        "compile_model": false,
        "compile_mode": "reduce-overhead",
        "do_mask_loss_for_padding": false,
        "optimizer_lr": 0.0001,
        "optimizer_betas": [0.95, 0.999],
        "optimizer_eps": 1e-08,
        "optimizer_weight_decay": 1e-06,
        "scheduler_name": "cosine",
        "scheduler_warmup_steps": 500,
    });
    let mut config = config;
    if let (Some(c), Value::Object(r)) = (config.as_object_mut(), rest) {
        c.extend(r);
    }
    std::fs::write(dir.join(CONFIG_FILE), serde_json::to_string_pretty(&config)?)?;

    // Weights: PyTorch layouts (Linear transposed, GroupNorm weight/bias), LeRobot's names.
    let mut weights = BTreeMap::new();
    for t in policy.unet().collect(None, Some(Box::new(BurnToPyTorchAdapter)), false) {
        let name = lerobot_parameter_name(&t.name);
        let shape: Vec<usize> = t.shape.iter().copied().collect();
        let bytes = t
            .to_bytes()
            .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", t.name)))?;
        if weights.insert(name.clone(), (shape, bytes.to_vec())).is_some() {
            return Err(err(format!("two parameters map to {name}")));
        }
    }
    write_safetensors(&dir.join(WEIGHTS_FILE), &weights)?;

    // Normaliser statistics, in both processors' state files.
    let (s_min, s_max) = min_max(policy.obs_normalizer(), 0..state_dim);
    let (e_min, e_max) = min_max(policy.obs_normalizer(), state_dim..c.obs_dim);
    let (a_min, a_max) = min_max(policy.action_normalizer(), 0..c.action_dim);
    let mut stats = BTreeMap::new();
    for (key, min, max) in [
        ("observation.state", s_min, s_max),
        ("observation.environment_state", e_min, e_max),
        ("action", a_min, a_max),
    ] {
        stats.insert(format!("{key}.min"), (vec![min.len()], f32_bytes(&min)));
        stats.insert(format!("{key}.max"), (vec![max.len()], f32_bytes(&max)));
    }
    write_safetensors(&dir.join(PREPROCESSOR_STATE), &stats)?;
    write_safetensors(&dir.join(POSTPROCESSOR_STATE), &stats)?;
    let (inputs, outputs) = features(state_dim, environment_state_dim, c.action_dim);
    let mut all = inputs.as_object().cloned().unwrap_or_default();
    all.extend(outputs.as_object().cloned().unwrap_or_default());
    let device = json!({"registry_name": "device_processor", "config": {"device": "cpu", "float_dtype": null}});
    let pre = json!({
        "name": "policy_preprocessor",
        "steps": [
            {"registry_name": "rename_observations_processor", "config": {"rename_map": {}}},
            {"registry_name": "to_batch_processor", "config": {}},
            device,
            {"registry_name": "normalizer_processor",
             "config": {"eps": 1e-08, "features": all, "norm_map": norm_map},
             "state_file": PREPROCESSOR_STATE},
        ]
    });
    let post = json!({
        "name": "policy_postprocessor",
        "steps": [
            {"registry_name": "unnormalizer_processor",
             "config": {"eps": 1e-08, "features": outputs, "norm_map": norm_map},
             "state_file": POSTPROCESSOR_STATE},
            device,
        ]
    });
    std::fs::write(dir.join(PREPROCESSOR), serde_json::to_string_pretty(&pre)?)?;
    std::fs::write(dir.join(POSTPROCESSOR), serde_json::to_string_pretty(&post)?)?;
    Ok(notes)
}
