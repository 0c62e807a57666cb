//! `rail train --policy act`: ACT (state-only) on a LeRobotDataset, with a progress bar showing
//! the loss (L1 + KL), a loss curve, and a checkpoint that `rail maze eval --policy act
//! --checkpoint` loads. `--horizon` is ACT's `chunk_size`.

use crate::train::TrainArgs;
use indicatif::{ProgressBar, ProgressStyle};
use rail_policy::act::{train_act, ActConfig, ActTrainConfig};
use rail_policy::dataset::read_dataset;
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
        ..ActConfig::new(ds.meta.observation_names.len(), ds.meta.action_names.len())
    };
    cfg.validate().map_err(|e| format!("model configuration: {e}"))?;
    let tc = ActTrainConfig {
        lr: a.lr,
        batch_size: a.batch,
        ..ActTrainConfig::default()
    };
    let pb = ProgressBar::new(a.steps as u64);
    pb.set_style(
        ProgressStyle::with_template("train {bar:40} {pos}/{len} steps, loss {msg} ({elapsed}, eta {eta})").unwrap(),
    );
    let mut losses = Vec::with_capacity(a.steps);
    let t0 = Instant::now();
    let policy = train_act(&ds, cfg, tc, a.steps, a.seed, |_, loss| {
        losses.push(loss);
        let n = losses.len();
        let recent = &losses[n.saturating_sub(50)..];
        pb.set_message(format!("{:.4}", recent.iter().sum::<f32>() / recent.len() as f32));
        pb.inc(1);
    })
    .map_err(|e| format!("training: {e}"))?;
    pb.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    policy
        .save(&a.out)
        .map_err(|e| format!("--out {}: {e}", a.out.display()))?;
    let loss_json = serde_json::json!({
        "policy": "act", "steps": a.steps, "batch": a.batch, "seed": a.seed, "seconds": secs,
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
    let tail = &losses[losses.len().saturating_sub(50)..];
    Ok(format!(
        "trained ACT ({} parameters) {} steps (batch {}) in {:.1} s ({:.0} ms/step), final loss {:.4}; checkpoint in {}",
        policy.num_params(),
        a.steps,
        a.batch,
        secs,
        1e3 * secs / a.steps as f64,
        tail.iter().sum::<f32>() / tail.len() as f32,
        a.out.display()
    ))
}
