//! Loading Diffusion Policy checkpoints trained with LeRobot (spec `policies.md`, "LeRobot
//! checkpoints"): `config.json` + `model.safetensors`, with the normaliser statistics either in
//! the processor files (LeRobot >= 0.4) or inside `model.safetensors` (<= 0.3).
//!
//! The observation rail feeds the policy is LeRobot's global condition per step:
//! `observation.state` followed by `observation.environment_state` (if the checkpoint has one).
//! The policy returns chunks from the action at the last observation (LeRobot's
//! `start = n_obs_steps - 1`) to the end of the horizon. Checkpoints configured for DDPM
//! sampling are sampled with DDIM over the same number of steps (deterministic; the
//! returned notes say so). Image inputs are not supported.

use std::collections::HashMap;
use std::path::Path;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use serde_json::Value;

use crate::diffusion::{DiffusionConfig, DiffusionPolicy, CONFIG_FILE, WEIGHTS_FILE};
use crate::error::PolicyError;
use crate::normalize::MinMaxNormalizer;

const STATE: &str = "observation.state";
const ENV_STATE: &str = "observation.environment_state";
const ACTION: &str = "action";

/// Whether `dir/config.json` is a LeRobot policy config (it lists `input_features`).
pub fn is_lerobot_checkpoint(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join(CONFIG_FILE))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .is_some_and(|j| j.get("input_features").is_some())
}

fn cfg_err(m: impl Into<String>) -> PolicyError {
    PolicyError::Config(format!("LeRobot config.json: {}", m.into()))
}

fn ckpt_err(m: impl Into<String>) -> PolicyError {
    PolicyError::Checkpoint(m.into())
}

fn usize_field(j: &Value, key: &str) -> Result<usize, PolicyError> {
    j.get(key)
        .and_then(Value::as_u64)
        .map(|v| v as usize)
        .ok_or_else(|| cfg_err(format!("field {key:?} missing or not a non-negative integer")))
}

/// `(type, dim)` of a feature entry such as `{"type": "STATE", "shape": [4]}`.
fn feature(features: &Value, key: &str) -> Result<Option<(String, usize)>, PolicyError> {
    let Some(f) = features.get(key) else {
        return Ok(None);
    };
    let kind = f
        .get("type")
        .and_then(Value::as_str)
        .ok_or_else(|| cfg_err(format!("feature {key:?}: no \"type\"")))?;
    let shape: Vec<u64> = f
        .get("shape")
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_u64).collect())
        .unwrap_or_default();
    if shape.len() != 1 || shape[0] == 0 {
        return Err(cfg_err(format!(
            "feature {key:?}: shape {shape:?} is not one positive dimension"
        )));
    }
    Ok(Some((kind.to_string(), shape[0] as usize)))
}

/// The statistics of one feature (`min`, `max`, `mean`, `std`, whichever are present).
type Stats = HashMap<String, Vec<f32>>;

fn read_safetensors(path: &Path) -> Result<HashMap<String, Vec<f32>>, PolicyError> {
    let bytes = std::fs::read(path).map_err(|e| ckpt_err(format!("{}: {e}", path.display())))?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| ckpt_err(format!("{}: {e}", path.display())))?;
    let mut out = HashMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != safetensors::Dtype::F32 {
            continue;
        }
        let v = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        out.insert(name, v);
    }
    Ok(out)
}

/// Statistics by feature key from a processor state file (`observation.state.min`, ...).
fn processor_stats(flat: &HashMap<String, Vec<f32>>) -> HashMap<String, Stats> {
    let mut out: HashMap<String, Stats> = HashMap::new();
    for (name, v) in flat {
        if let Some((key, stat)) = name.rsplit_once('.') {
            out.entry(key.to_string())
                .or_default()
                .insert(stat.to_string(), v.clone());
        }
    }
    out
}

/// The state file and epsilon of the processor step `registry_name` in `dir/file`.
fn processor_step(dir: &Path, file: &str, registry_name: &str) -> Result<Option<(String, f32)>, PolicyError> {
    let path = dir.join(file);
    if !path.is_file() {
        return Ok(None);
    }
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&path)?)?;
    let steps = json
        .get("steps")
        .and_then(Value::as_array)
        .ok_or_else(|| ckpt_err(format!("{}: no \"steps\" list", path.display())))?;
    for step in steps {
        if step.get("registry_name").and_then(Value::as_str) == Some(registry_name) {
            let state = step
                .get("state_file")
                .and_then(Value::as_str)
                .ok_or_else(|| ckpt_err(format!("{}: {registry_name} has no \"state_file\"", path.display())))?;
            let eps = step.pointer("/config/eps").and_then(Value::as_f64).unwrap_or(1e-8) as f32;
            return Ok(Some((state.to_string(), eps)));
        }
    }
    Ok(None)
}

/// Which LeRobot normalisation rule the statistics come with.
#[derive(Clone, Copy)]
enum Rule {
    /// The processors of LeRobot 0.4 and later: `2 (x - min) / d - 1` with `d = max - min`
    /// (eps only where 0); `(x - mean) / (std + eps)`.
    Processor { eps: f32 },
    /// The `Normalize` modules of LeRobot 0.3 and earlier: `d = max - min + 1e-8`;
    /// `(x - mean) / (std + 1e-8)`.
    Legacy,
}

/// Per-dimension `(scale, offset)` of one feature under its normalisation mode.
fn feature_affine(
    key: &str,
    mode: &str,
    dim: usize,
    stats: Option<&Stats>,
    rule: Rule,
) -> Result<(Vec<f32>, Vec<f32>), PolicyError> {
    let get = |s: &str| -> Result<&Vec<f32>, PolicyError> {
        let v = stats.and_then(|m| m.get(s)).ok_or_else(|| {
            ckpt_err(format!(
                "normalisation {mode} of {key:?} needs its {s:?} statistic, not found"
            ))
        })?;
        if v.len() != dim {
            return Err(ckpt_err(format!(
                "statistic {key}.{s} has {} values, the feature {dim}",
                v.len()
            )));
        }
        Ok(v)
    };
    match mode {
        "IDENTITY" => Ok((vec![1.0; dim], vec![0.0; dim])),
        "MIN_MAX" => {
            let (min, max) = (get("min")?, get("max")?);
            let (mut scale, mut offset) = (Vec::with_capacity(dim), Vec::with_capacity(dim));
            for i in 0..dim {
                let d = match rule {
                    Rule::Processor { eps } => {
                        let d = max[i] - min[i];
                        if d == 0.0 {
                            eps
                        } else {
                            d
                        }
                    }
                    Rule::Legacy => max[i] - min[i] + 1e-8,
                };
                scale.push(2.0 / d);
                offset.push(-1.0 - 2.0 * min[i] / d);
            }
            Ok((scale, offset))
        }
        "MEAN_STD" => {
            let (mean, std) = (get("mean")?, get("std")?);
            let eps = match rule {
                Rule::Processor { eps } => eps,
                Rule::Legacy => 1e-8,
            };
            let scale: Vec<f32> = std.iter().map(|s| 1.0 / (s + eps)).collect();
            let offset = mean.iter().zip(&scale).map(|(m, s)| -m * s).collect();
            Ok((scale, offset))
        }
        other => Err(cfg_err(format!(
            "normalisation mode {other:?} of {key:?} is not supported"
        ))),
    }
}

/// Key renames from LeRobot's `DiffusionConditionalUnet1d` names to rail's U-Net (applied in
/// order); `PyTorchToBurnAdapter` then transposes Linear weights and maps GroupNorm
/// `weight`/`bias` to `gamma`/`beta`.
const KEY_REMAPS: &[(&str, &str)] = &[
    (r"^diffusion\.unet\.", ""),
    (r"^diffusion_step_encoder\.1\.", "diffusion_step_encoder.linear1."),
    (r"^diffusion_step_encoder\.3\.", "diffusion_step_encoder.linear2."),
    (r"^(down|up)_modules\.(\d+)\.0\.", "${1}_modules.${2}.res1."),
    (r"^(down|up)_modules\.(\d+)\.1\.", "${1}_modules.${2}.res2."),
    (r"^down_modules\.(\d+)\.2\.", "down_modules.${1}.downsample."),
    (r"^up_modules\.(\d+)\.2\.", "up_modules.${1}.upsample."),
    (r"\.block\.0\.", ".conv."),
    (r"\.block\.1\.", ".norm."),
    (r"^final_conv\.0\.", "final_conv.block."),
    (r"^final_conv\.1\.", "final_conv.conv."),
    (r"\.cond_encoder\.1\.", ".cond_encoder."),
];

/// Loads a LeRobot Diffusion Policy directory. Returns the policy and notes on anything that
/// differs from how LeRobot itself would run it.
pub fn load_lerobot_diffusion(dir: &Path) -> Result<(DiffusionPolicy, Vec<String>), PolicyError> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| ckpt_err(format!("{}: {e}", path.display())))?;
    let j: Value = serde_json::from_str(&text)?;
    let mut notes = Vec::new();
    match j.get("type").and_then(Value::as_str) {
        Some("diffusion") => {}
        other => {
            return Err(cfg_err(format!(
                "\"type\" is {}; only \"diffusion\" is supported",
                other.unwrap_or("missing")
            )))
        }
    }
    let inputs = j
        .get("input_features")
        .ok_or_else(|| cfg_err("no \"input_features\""))?;
    let outputs = j
        .get("output_features")
        .ok_or_else(|| cfg_err("no \"output_features\""))?;
    if let Some(map) = inputs.as_object() {
        if let Some(k) = map.keys().find(|k| k.as_str() != STATE && k.as_str() != ENV_STATE) {
            return Err(cfg_err(format!(
                "input feature {k:?} is not supported (state-only: {STATE} and {ENV_STATE})"
            )));
        }
    }
    let state = feature(inputs, STATE)?.ok_or_else(|| cfg_err(format!("input_features has no {STATE:?}")))?;
    let env = feature(inputs, ENV_STATE)?;
    let action = feature(outputs, ACTION)?.ok_or_else(|| cfg_err(format!("output_features has no {ACTION:?}")))?;

    for (key, want) in [("beta_schedule", "squaredcos_cap_v2"), ("prediction_type", "epsilon")] {
        let got = j.get(key).and_then(Value::as_str).unwrap_or("");
        if got != want {
            return Err(cfg_err(format!("{key} {got:?} is not supported (only {want:?})")));
        }
    }
    if j.get("clip_sample").and_then(Value::as_bool) != Some(true)
        || j.get("clip_sample_range").and_then(Value::as_f64) != Some(1.0)
    {
        return Err(cfg_err("only clip_sample true with clip_sample_range 1.0 is supported"));
    }
    if j.get("use_film_scale_modulation").and_then(Value::as_bool) != Some(true) {
        return Err(cfg_err("only use_film_scale_modulation true is supported"));
    }
    let n_obs_steps = usize_field(&j, "n_obs_steps")?;
    let horizon = usize_field(&j, "horizon")?;
    let num_train_timesteps = usize_field(&j, "num_train_timesteps")?;
    let num_inference_steps = match j.get("num_inference_steps") {
        None | Some(Value::Null) => num_train_timesteps,
        Some(_) => usize_field(&j, "num_inference_steps")?,
    };
    match j.get("noise_scheduler_type").and_then(Value::as_str) {
        Some("DDIM") => {}
        Some("DDPM") => notes.push(format!(
            "noise_scheduler_type DDPM: sampled with DDIM over {num_inference_steps} steps (deterministic)"
        )),
        other => {
            return Err(cfg_err(format!(
                "noise_scheduler_type {} is not supported",
                other.unwrap_or("(missing)")
            )))
        }
    }
    let down_dims: Vec<usize> = j
        .get("down_dims")
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_u64).map(|v| v as usize).collect())
        .ok_or_else(|| cfg_err("no \"down_dims\" list"))?;
    let config = DiffusionConfig {
        horizon,
        n_obs_steps,
        n_action_steps: usize_field(&j, "n_action_steps")?,
        obs_dim: state.1 + env.as_ref().map_or(0, |e| e.1),
        action_dim: action.1,
        num_train_timesteps,
        num_inference_steps,
        down_dims,
        kernel_size: usize_field(&j, "kernel_size")?,
        n_groups: usize_field(&j, "n_groups")?,
        diffusion_step_embed_dim: usize_field(&j, "diffusion_step_embed_dim")?,
        action_start: n_obs_steps.saturating_sub(1),
    };
    config.validate()?;

    // Normalisation statistics: processor files (>= 0.4) or model buffers (<= 0.3).
    let weights = dir.join(WEIGHTS_FILE);
    if !weights.is_file() {
        return Err(ckpt_err(format!("{} not found", weights.display())));
    }
    let pre = processor_step(dir, "policy_preprocessor.json", "normalizer_processor")?;
    let post = processor_step(dir, "policy_postprocessor.json", "unnormalizer_processor")?;
    let (input_stats, action_stats, rule) = match (pre, post) {
        (Some((pre_file, eps)), post) => {
            let inputs = processor_stats(&read_safetensors(&dir.join(&pre_file))?);
            let actions = match post {
                Some((post_file, _)) => processor_stats(&read_safetensors(&dir.join(post_file))?),
                None => inputs.clone(),
            };
            (inputs, actions, Rule::Processor { eps })
        }
        (None, _) => {
            let flat = read_safetensors(&weights)?;
            let mut inputs: HashMap<String, Stats> = HashMap::new();
            let mut actions: HashMap<String, Stats> = HashMap::new();
            for (name, v) in flat {
                // normalize_inputs.buffer_observation_state.min -> (observation.state, min)
                let (target, rest) = if let Some(r) = name.strip_prefix("normalize_inputs.buffer_") {
                    (&mut inputs, r)
                } else if let Some(r) = name
                    .strip_prefix("unnormalize_outputs.buffer_")
                    .or_else(|| name.strip_prefix("normalize_targets.buffer_"))
                {
                    // The two share their buffers; safetensors keeps one copy of shared tensors.
                    (&mut actions, r)
                } else {
                    continue;
                };
                if let Some((key, stat)) = rest.rsplit_once('.') {
                    let key = match key {
                        "observation_state" => STATE,
                        "observation_environment_state" => ENV_STATE,
                        "action" => ACTION,
                        _ => continue,
                    };
                    target.entry(key.to_string()).or_default().insert(stat.to_string(), v);
                }
            }
            (inputs, actions, Rule::Legacy)
        }
    };
    let norm_map = j.get("normalization_mapping").cloned().unwrap_or(Value::Null);
    let mode_of = |kind: &str| {
        norm_map
            .get(kind)
            .and_then(Value::as_str)
            .unwrap_or("IDENTITY")
            .to_string()
    };
    let (mut scale, mut offset) = feature_affine(STATE, &mode_of(&state.0), state.1, input_stats.get(STATE), rule)?;
    if let Some((kind, dim)) = &env {
        let (s, o) = feature_affine(ENV_STATE, &mode_of(kind), *dim, input_stats.get(ENV_STATE), rule)?;
        scale.extend(s);
        offset.extend(o);
    }
    let obs_norm = MinMaxNormalizer::from_affine(scale, offset)?;
    let (s, o) = feature_affine(ACTION, &mode_of(&action.0), action.1, action_stats.get(ACTION), rule)?;
    let action_norm = MinMaxNormalizer::from_affine(s, o)?;

    // Weights: LeRobot names mapped onto rail's U-Net, every tensor shape-checked.
    let device = Device::flex();
    let mut unet = config.unet().init(&device);
    let mut store = SafetensorsStore::from_file(&weights)
        .with_from_adapter(PyTorchToBurnAdapter)
        .validate(false)
        .allow_partial(true);
    for (from, to) in KEY_REMAPS {
        store = store.with_key_remapping(from, *to);
    }
    let mut result = unet
        .load_from(&mut store)
        .map_err(|e| ckpt_err(format!("{}: {e}", weights.display())))?;
    // LeRobot <= 0.3 keeps the normaliser statistics beside the weights.
    result
        .unused
        .retain(|p| !p.starts_with("normalize_") && !p.starts_with("unnormalize_"));
    if let Some(m) = crate::checkpoint::mismatch_summary(&result) {
        return Err(ckpt_err(format!("{} {m}", weights.display())));
    }
    if let Some(p) = crate::checkpoint::first_non_finite(&unet) {
        return Err(ckpt_err(format!(
            "{}: tensor {p} holds NaN or infinite values",
            weights.display()
        )));
    }
    let policy = DiffusionPolicy::from_parts(config, obs_norm, action_norm, unet, device)?;
    Ok((policy, notes))
}
