//! `rail train --policy act`: ACT (state-only) on a LeRobotDataset, with a progress bar showing
//! the loss (L1 + KL), a loss curve, and a checkpoint that `rail maze eval --policy act
//! --checkpoint` loads. `--horizon` is ACT's `chunk_size`.

use crate::train::TrainArgs;
use rail_policy::act::{ActConfig, ActRun, ActTrainConfig};
use rail_policy::dataset::read_dataset;
use rail_policy::train_state::TRAIN_STATE_DIR;
use std::time::Instant;

/// Train and write `out/` (config.json, model.safetensors, loss.json, loss.svg); returns a
/// one-line summary.
pub fn train_act_cmd(a: &TrainArgs) -> Result<String, String> {
    let ds = read_dataset(&a.dataset).map_err(|e| format!("--dataset: {e}"))?;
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
    cfg.validate().map_err(|e| format!("model configuration: {e}"))?;
    let tc = ActTrainConfig {
        lr: a.lr,
        batch_size: a.batch,
        ..ActTrainConfig::default()
    };
    let mut run = if a.resume {
        if !a.out.join(TRAIN_STATE_DIR).is_dir() {
            return Err(format!(
                "--resume: {} has no {TRAIN_STATE_DIR}/ to resume from",
                a.out.display()
            ));
        }
        let run = ActRun::resume(&ds, &a.out, Some(tc)).map_err(|e| format!("--resume {}: {e}", a.out.display()))?;
        if run.trainer.steps_done() >= a.steps {
            return Err(format!(
                "--steps {}: the saved run has already done {} steps",
                a.steps,
                run.trainer.steps_done()
            ));
        }
        run
    } else {
        ActRun::new(&ds, cfg, tc, a.seed).map_err(|e| format!("training: {e}"))?
    };
    let start = run.trainer.steps_done();
    let out = a.out.clone();
    let t0 = Instant::now();
    let mut progress = crate::train::TrainProgress::new(a.steps, start, &run.losses);
    run.run_until(
        a.steps,
        |_, loss| progress.step(loss),
        Some((a.save_every, |r: &ActRun| r.save(&out))),
    )
    .map_err(|e| format!("training: {e}"))?;
    progress.finish();
    run.save(&a.out)
        .map_err(|e| format!("--out {}: {e}", a.out.display()))?;
    let policy = run.trainer.policy();
    let losses = run.losses.clone();
    let secs = t0.elapsed().as_secs_f64();
    let loss_json = serde_json::json!({
        "policy": "act", "steps": a.steps, "batch": a.batch, "seed": a.seed, "resumed_at": start,
        "seconds_this_run": secs,
        "parameters": policy.num_params(), "loss": losses,
    });
    std::fs::write(a.out.join("loss.json"), serde_json::to_string(&loss_json).unwrap())
        .map_err(|e| format!("--out: {e}"))?;
    crate::plot::plot_loss_curve(
        &losses,
        50,
        &format!("ACT on {} (L1 + KL)", a.dataset.display()),
        &a.out.join("loss.svg"),
    )
    .map_err(|e| format!("loss curve: {e}"))?;
    Ok(format!(
        "trained ACT ({} parameters) {} steps{} (batch {}) in {:.1} s ({:.0} ms/step), final loss {:.4}; checkpoint in {}",
        policy.num_params(),
        a.steps - start,
        if start > 0 { format!(" after resuming at {start}") } else { String::new() },
        a.batch,
        secs,
        1e3 * secs / (a.steps - start).max(1) as f64,
        crate::train::recent_mean(&losses),
        a.out.display()
    ))
}
