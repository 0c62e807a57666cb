//! `rail train --policy act`: ACT (state-only) on a LeRobotDataset, with a progress bar showing
//! the loss (L1 + KL), a loss curve, and a checkpoint that `rail maze eval --policy act
//! --checkpoint` loads. `--horizon` is ACT's `chunk_size`.

use crate::train::{check_batch, check_resume, frames, run_error, Given, LossLog, TrainArgs};
use rail_policy::act::{ActConfig, ActRun, ActTrainConfig};

use rail_policy::train_state::TRAIN_STATE_DIR;
use rail_policy::PolicyError;
use std::time::Instant;

/// Memory of an ACT run (estimate): weights five times (weights, gradients, AdamW moments,
/// a copy) of about 12 d^2 per layer, and activations of about 16 floats per window, token,
/// width and layer.
pub fn act_bytes(dim_model: usize, layers: usize, batch: usize, chunk: usize) -> f64 {
    let (d, l) = (dim_model as f64, (2 * layers + 1) as f64);
    5.0 * 4.0 * 12.0 * d * d * l + 64.0 * batch as f64 * (chunk + 2) as f64 * d * l
}

/// Train and write `out/` (config.json, model.safetensors, loss.json, loss.svg); returns a
/// one-line summary. `given`: the options given on the command line (for `--resume`).
pub fn train_act_cmd(a: &TrainArgs, given: &Given) -> Result<String, String> {
    let ds = crate::train::read_training_data(a)?;
    if ds.episodes.is_empty() {
        return Err(format!("--dataset {}: no episodes", a.dataset.display()));
    }
    let cfg = ActConfig {
        chunk_size: a.horizon,
        n_action_steps: a.horizon.min(16),
        dim_model: a.dim_model,
        dim_feedforward: 4 * a.dim_model,
        n_encoder_layers: a.act_layers,
        n_vae_encoder_layers: a.act_layers,
        ..ActConfig::new(ds.meta.observation_names.len(), ds.meta.action_names.len())
    };
    let saved_step = || ActRun::saved_settings(&a.out).ok().map(|s| s.2);
    let mut run = if a.resume {
        if !a.out.join(TRAIN_STATE_DIR).is_dir() {
            return Err(format!(
                "--resume: {} has no {TRAIN_STATE_DIR}/ to resume from",
                a.out.display()
            ));
        }
        let err = |e: PolicyError| format!("--resume {}: {e}", a.out.display());
        let (saved, saved_tc, done) = ActRun::saved_settings(&a.out).map_err(err)?;
        crate::train::check_observation_extra(a, saved.obs_dim, ds.meta.observation_names.len())?;
        check_resume(
            &a.out,
            given,
            &[
                ("horizon", saved.chunk_size.to_string(), a.horizon.to_string()),
                ("dim_model", saved.dim_model.to_string(), a.dim_model.to_string()),
                (
                    "act_layers",
                    saved.n_encoder_layers.to_string(),
                    a.act_layers.to_string(),
                ),
                ("batch", saved_tc.batch_size.to_string(), a.batch.to_string()),
                ("lr", saved_tc.lr.to_string(), a.lr.to_string()),
            ],
        )?;
        if done >= a.steps {
            return Err(format!(
                "--steps {}: the saved run has already done {done} steps",
                a.steps
            ));
        }
        ActRun::resume(&ds, &a.out, None).map_err(err)?
    } else {
        cfg.validate().map_err(|e| format!("model configuration: {e}"))?;
        check_batch(a.batch, frames(&ds), "dataset frames")?;
        crate::limits::check_memory(
            &format!(
                "--dim-model {} with --act-layers {}, --batch {} and --horizon {}",
                a.dim_model, a.act_layers, a.batch, a.horizon
            ),
            act_bytes(a.dim_model, a.act_layers, a.batch, a.horizon),
        )?;
        let tc = ActTrainConfig {
            lr: a.lr,
            batch_size: a.batch,
            ..ActTrainConfig::default()
        };
        ActRun::new(&ds, cfg, tc, a.seed).map_err(|e| format!("training: {e}"))?
    };
    let batch = run.trainer.train_config().batch_size;
    let start = run.trainer.steps_done();
    let out = a.out.clone();
    let t0 = Instant::now();
    let params = run.trainer.policy().num_params();
    let log = LossLog::new(
        &a.out,
        "ACT",
        &a.dataset,
        "loss (L1 + KL weight x KL)",
        serde_json::json!({"policy": "act", "steps": a.steps, "batch": batch, "seed": a.seed, "resumed_at": start, "parameters": params}),
    );
    let mut progress = crate::train::TrainProgress::new(a.steps, start, &run.losses);
    let result = run.run_until(
        a.steps,
        |_, loss| progress.step(loss),
        Some((a.save_every, |r: &ActRun| {
            r.save(&out)?;
            if a.keep_checkpoints {
                crate::train::keep_checkpoint(&out, r.trainer.steps_done())?;
            }
            log.write_checkpoint(&r.losses)
        })),
    );
    progress.finish();
    result.map_err(|e| run_error(e, &a.out, saved_step))?;
    run.save(&a.out).map_err(|e| run_error(e, &a.out, saved_step))?;
    let policy = run.trainer.policy();
    let losses = run.losses.clone();
    let secs = t0.elapsed().as_secs_f64();
    log.write(&losses, serde_json::json!({}))?;
    Ok(format!(
        "trained ACT ({} parameters) {} steps{} (batch {batch}) in {:.1} s ({:.0} ms/step), final loss {:.4}; checkpoint in {}",
        policy.num_params(),
        a.steps - start,
        if start > 0 { format!(" after resuming at {start}") } else { String::new() },
        secs,
        1e3 * secs / (a.steps - start).max(1) as f64,
        crate::train::recent_mean(&losses),
        a.out.display()
    ))
}
