//! `rail train --policy diffusion`: Diffusion Policy on a LeRobotDataset, with a progress bar
//! showing the loss, a loss curve, and a checkpoint that `rail maze eval --checkpoint` loads.

use indicatif::{ProgressBar, ProgressStyle};
use rail_policy::dataset::read_dataset;
use rail_policy::diffusion::{DiffusionConfig, DiffusionRun, TrainConfig, TRAIN_STATE_DIR};
use std::path::PathBuf;
use std::time::Instant;

/// The options of `rail train`.
#[derive(clap::Args, Clone, Debug)]
pub struct TrainArgs {
    /// Dataset directory (LeRobotDataset v3.0)
    #[arg(long)]
    pub dataset: PathBuf,
    /// Checkpoint directory to write (config.json, model.safetensors, loss.json, loss.svg)
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Predicted actions per chunk (the paper's maze: 32; ACT's chunk_size)
    #[arg(long, default_value_t = 32)]
    pub horizon: usize,
    /// Observations conditioned on (diffusion; ACT uses the current one)
    #[arg(long, default_value_t = 2)]
    pub n_obs_steps: usize,
    /// DDIM steps stored in the checkpoint for inference (diffusion; the paper: 100)
    #[arg(long, default_value_t = 10)]
    pub inference_steps: usize,
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// U-Net channels per level, comma separated (diffusion)
    #[arg(long, value_delimiter = ',', default_value = "64,128")]
    pub down_dims: Vec<usize>,
    /// ACT only: transformer width (the published 512 is too slow for a CPU)
    #[arg(long, default_value_t = 128)]
    pub dim_model: usize,
    /// ACT only: layers of the transformer encoder and of the CVAE encoder
    #[arg(long, default_value_t = 4)]
    pub act_layers: usize,
    /// Continue the run saved in --out (its train_state/) up to --steps steps in total
    #[arg(long)]
    pub resume: bool,
    /// Save the checkpoint and training state every N steps (0: only at the end)
    #[arg(long, default_value_t = 500)]
    pub save_every: usize,
}

/// Train and write `out/` (config.json, model.safetensors, loss.json, loss.svg); returns a
/// one-line summary.
pub fn train_diffusion(a: &TrainArgs) -> Result<String, String> {
    let ds = read_dataset(&a.dataset).map_err(|e| format!("--dataset: {e}"))?;
    if ds.episodes.is_empty() {
        return Err(format!("--dataset {}: no episodes", a.dataset.display()));
    }
    let obs_dim = ds.meta.observation_names.len();
    let action_dim = ds.meta.action_names.len();
    let cfg = DiffusionConfig {
        horizon: a.horizon,
        n_obs_steps: a.n_obs_steps,
        n_action_steps: a.horizon.min(16),
        num_inference_steps: a.inference_steps,
        down_dims: a.down_dims.clone(),
        ..DiffusionConfig::new(obs_dim, action_dim)
    };
    cfg.validate().map_err(|e| format!("model configuration: {e}"))?;
    let tc = TrainConfig {
        lr: a.lr,
        batch_size: a.batch,
        total_steps: Some(a.steps),
        warmup_steps: (a.steps / 10).min(500),
        ..TrainConfig::default()
    };
    let mut run = if a.resume {
        if !a.out.join(TRAIN_STATE_DIR).is_dir() {
            return Err(format!(
                "--resume: {} has no {TRAIN_STATE_DIR}/ to resume from",
                a.out.display()
            ));
        }
        let run =
            DiffusionRun::resume(&ds, &a.out, Some(tc)).map_err(|e| format!("--resume {}: {e}", a.out.display()))?;
        if run.trainer.steps_done() >= a.steps {
            return Err(format!(
                "--steps {}: the saved run has already done {} steps",
                a.steps,
                run.trainer.steps_done()
            ));
        }
        run
    } else {
        DiffusionRun::new(&ds, cfg, tc, a.seed).map_err(|e| format!("training: {e}"))?
    };
    let t0 = Instant::now();
    let start = run.trainer.steps_done();
    let out = a.out.clone();
    let mut progress = crate::train::TrainProgress::new(a.steps, start, &run.losses);
    run.run_until(
        a.steps,
        |_, loss| progress.step(loss),
        Some((a.save_every, |r: &DiffusionRun| r.save(&out))),
    )
    .map_err(|e| format!("training: {e}"))?;
    progress.finish();
    let losses = run.losses.clone();
    let secs = t0.elapsed().as_secs_f64();
    run.save(&a.out)
        .map_err(|e| format!("--out {}: {e}", a.out.display()))?;
    let loss_json = serde_json::json!({"steps": a.steps, "batch": a.batch, "seed": a.seed, "resumed_at": start, "seconds_this_run": secs, "loss": losses});
    std::fs::write(a.out.join("loss.json"), serde_json::to_string(&loss_json).unwrap())
        .map_err(|e| format!("--out: {e}"))?;
    crate::plot::plot_loss_curve(
        &losses,
        50,
        &format!("Diffusion Policy on {}", a.dataset.display()),
        &a.out.join("loss.svg"),
    )
    .map_err(|e| format!("loss curve: {e}"))?;
    let done = a.steps - start;
    Ok(format!(
        "trained {done} steps{} (batch {}) in {:.1} s ({:.0} ms/step), final loss {:.4}; checkpoint in {}",
        if start > 0 {
            format!(" after resuming at {start}")
        } else {
            String::new()
        },
        a.batch,
        secs,
        1e3 * secs / done.max(1) as f64,
        crate::train::recent_mean(&losses),
        a.out.display()
    ))
}

/// Losses averaged for the progress bar and the summary line.
const LOSS_WINDOW: usize = 50;

/// Mean of the last [`LOSS_WINDOW`] losses (0 for none).
pub fn recent_mean(losses: &[f32]) -> f32 {
    let tail = &losses[losses.len().saturating_sub(LOSS_WINDOW)..];
    tail.iter().sum::<f32>() / tail.len().max(1) as f32
}

/// The training progress bar (steps done, running mean loss, elapsed, eta), starting where a
/// resumed run stands.
pub struct TrainProgress {
    pb: ProgressBar,
    recent: std::collections::VecDeque<f32>,
}

impl TrainProgress {
    /// A bar over `steps` steps, `done` of them (with losses `previous`) already done.
    pub fn new(steps: usize, done: usize, previous: &[f32]) -> Self {
        let pb = ProgressBar::new(steps as u64);
        pb.set_style(
            ProgressStyle::with_template("train {bar:40} {pos}/{len} steps, loss {msg} ({elapsed}, eta {eta})")
                .unwrap(),
        );
        pb.set_position(done as u64);
        let recent = previous[previous.len().saturating_sub(LOSS_WINDOW)..]
            .iter()
            .copied()
            .collect();
        Self { pb, recent }
    }

    /// Records one step's loss.
    pub fn step(&mut self, loss: f32) {
        self.recent.push_back(loss);
        if self.recent.len() > LOSS_WINDOW {
            self.recent.pop_front();
        }
        let mean = self.recent.iter().sum::<f32>() / self.recent.len() as f32;
        self.pb.set_message(format!("{mean:.4}"));
        self.pb.inc(1);
    }

    /// Removes the bar.
    pub fn finish(self) {
        self.pb.finish_and_clear();
    }
}
