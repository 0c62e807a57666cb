//! `rail train --policy diffusion`: Diffusion Policy on a LeRobotDataset, with a progress bar
//! showing the loss, a loss curve, and a checkpoint that `rail maze eval --checkpoint` loads.

use crate::limits::{f64_above, usize_in};
use indicatif::{ProgressBar, ProgressStyle};
use rail_policy::dataset::{read_dataset, Dataset};
use rail_policy::diffusion::{DiffusionConfig, DiffusionRun, TrainConfig, TRAIN_STATE_DIR};
use rail_policy::PolicyError;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The options given on the command line (by clap id, e.g. `down_dims`), as opposed to left at
/// their defaults: what `--resume` compares with the saved run, and what a policy that does not
/// use an option refuses.
#[derive(Clone, Debug, Default)]
pub struct Given(BTreeSet<String>);

impl Given {
    /// The options of the innermost subcommand of `m` that were given on the command line.
    pub fn from_matches(m: &clap::ArgMatches) -> Self {
        let mut m = m;
        while let Some((_, sub)) = m.subcommand() {
            m = sub;
        }
        Given(
            m.ids()
                .filter(|id| m.value_source(id.as_str()) == Some(clap::parser::ValueSource::CommandLine))
                .map(|id| id.to_string())
                .collect(),
        )
    }

    /// These options, as if given on the command line (for callers without clap).
    pub fn of(ids: &[&str]) -> Self {
        Given(ids.iter().map(|s| s.to_string()).collect())
    }

    /// Whether option `id` (clap id: the field name) was given.
    pub fn has(&self, id: &str) -> bool {
        self.0.contains(id)
    }
}

/// Refuses to resume with options that change the saved run: each `(id, saved, asked)` whose
/// option was given and differs. Options left out keep the saved values.
pub fn check_resume(out: &Path, given: &Given, options: &[(&str, String, String)]) -> Result<(), String> {
    let changed: Vec<String> = options
        .iter()
        .filter(|(id, saved, asked)| given.has(id) && saved != asked)
        .map(|(id, saved, asked)| format!("--{} {asked} (saved: {saved})", id.replace('_', "-")))
        .collect();
    if changed.is_empty() {
        return Ok(());
    }
    Err(format!(
        "--resume {}: the saved run cannot change its architecture or optimisation: {} (leave these options out to keep the saved values)",
        out.display(),
        changed.join(", ")
    ))
}

/// Frames of a dataset, for the `--batch` check.
pub fn frames(ds: &Dataset) -> usize {
    ds.episodes.iter().map(|e| e.action.len()).sum()
}

/// Refuses a batch larger than the data it is drawn from (windows are drawn with replacement,
/// so such a batch only repeats windows, at a memory cost that grows with it).
pub fn check_batch(batch: usize, available: usize, what: &str) -> Result<(), String> {
    if batch > available {
        return Err(format!(
            "--batch {batch} exceeds the {available} {what} it is drawn from"
        ));
    }
    Ok(())
}

/// The message for a failed run: a divergence says what is kept on disk.
pub fn run_error(e: PolicyError, out: &Path, saved_step: impl Fn() -> Option<usize>) -> String {
    match e {
        PolicyError::Diverged { .. } => match saved_step() {
            Some(step) => format!(
                "{e}; the last good checkpoint (step {step}) is kept in {}",
                out.display()
            ),
            None => format!("{e}; no checkpoint was written (lower the learning rate)"),
        },
        e => format!("training: {e}"),
    }
}

/// The options of `rail train`.
#[derive(clap::Args, Clone, Debug)]
pub struct TrainArgs {
    /// Dataset directory (LeRobotDataset v3.0)
    #[arg(long)]
    pub dataset: PathBuf,
    /// Checkpoint directory to write (config.json, model.safetensors, loss.json, loss.svg)
    #[arg(long)]
    pub out: PathBuf,
    /// Optimiser steps in total (with --resume: including the saved run's), 1..=10000000
    #[arg(long, default_value_t = 2000, value_parser = usize_in(1, 10_000_000))]
    pub steps: usize,
    /// Seed of initialisation and sampling (any u64)
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training windows per step, 1..=4096 and at most the dataset's frames (guided: labelled plans)
    #[arg(long, default_value_t = 64, value_parser = usize_in(1, 4096))]
    pub batch: usize,
    /// Predicted actions per chunk (the paper's maze: 32; ACT's chunk_size), 1..=1024
    #[arg(long, default_value_t = 32, value_parser = usize_in(1, 1024))]
    pub horizon: usize,
    /// Observations conditioned on (diffusion; ACT uses the current one), 1..=64
    #[arg(long, default_value_t = 2, value_parser = usize_in(1, 64))]
    pub n_obs_steps: usize,
    /// DDIM steps stored in the checkpoint for inference (diffusion; the paper: 100), 1..=100
    #[arg(long, default_value_t = 10, value_parser = usize_in(1, 100))]
    pub inference_steps: usize,
    /// Peak learning rate (diffusion, act; guided: --classifier-lr), in (0, 1e30]
    #[arg(long, default_value_t = 1e-4, value_parser = f64_above(0.0, 1e30))]
    pub lr: f64,
    /// U-Net channels per level, comma separated (diffusion), each 1..=4096, multiples of 8
    #[arg(long, value_delimiter = ',', default_value = "64,128", value_parser = usize_in(1, 4096))]
    pub down_dims: Vec<usize>,
    /// ACT only: transformer width (the published 512 is too slow for a CPU), 1..=4096, a multiple of 8
    #[arg(long, default_value_t = 128, value_parser = usize_in(1, 4096))]
    pub dim_model: usize,
    /// ACT only: layers of the transformer encoder and of the CVAE encoder, 1..=32
    #[arg(long, default_value_t = 4, value_parser = usize_in(1, 32))]
    pub act_layers: usize,
    /// Continue the run saved in --out (its train_state/) up to --steps steps in total; options
    /// left out keep the saved run's values, changed ones are refused
    #[arg(long)]
    pub resume: bool,
    /// Save the checkpoint and training state every N steps (0: only at the end), 0..=10000000
    #[arg(long, default_value_t = 500, value_parser = usize_in(0, 10_000_000))]
    pub save_every: usize,
    /// Also keep every periodic checkpoint (its config.json and model.safetensors) in
    /// OUT/checkpoints/STEP/ (diffusion, act), e.g. an early and a late policy of one run
    #[arg(long)]
    pub keep_checkpoints: bool,
    /// A dataset feature appended to observation.state in the policy's input (repeatable, in
    /// order; e.g. observation.joints for the pick-and-place arm's q and qd). Default: none
    #[arg(long = "observation-extra", value_name = "FEATURE")]
    pub observation_extra: Vec<String>,
}

/// On `--resume`: the saved policy's input size must be what `--dataset` with
/// `--observation-extra` gives now.
pub fn check_observation_extra(a: &TrainArgs, saved: usize, now: usize) -> Result<(), String> {
    if saved == now {
        return Ok(());
    }
    Err(format!(
        "--observation-extra: the saved run's policy sees {saved} observation numbers, --dataset with {} gives {now} (give the saved run's --observation-extra)",
        if a.observation_extra.is_empty() {
            "no extra feature".to_string()
        } else {
            a.observation_extra.join(", ")
        }
    ))
}

/// The training data: `--dataset`, with each `--observation-extra` feature appended to every
/// frame's observation (the names get the feature's name and index).
pub fn read_training_data(a: &TrainArgs) -> Result<Dataset, String> {
    let mut ds = read_dataset(&a.dataset).map_err(|e| format!("--dataset: {e}"))?;
    for f in &a.observation_extra {
        let extra =
            rail_policy::dataset::read_feature(&a.dataset, f).map_err(|e| format!("--observation-extra {f}: {e}"))?;
        if extra.len() != ds.episodes.len() {
            return Err(format!(
                "--observation-extra {f}: {} episodes, the dataset has {}",
                extra.len(),
                ds.episodes.len()
            ));
        }
        let mut width = None;
        for (e, (ep, x)) in ds.episodes.iter_mut().zip(&extra).enumerate() {
            if x.len() != ep.observation.len() {
                return Err(format!(
                    "--observation-extra {f}: episode {e} has {} frames of it and {} of observation.state",
                    x.len(),
                    ep.observation.len()
                ));
            }
            for (o, v) in ep.observation.iter_mut().zip(x) {
                if *width.get_or_insert(v.len()) != v.len() {
                    return Err(format!("--observation-extra {f}: frames of different sizes"));
                }
                o.extend_from_slice(v);
            }
        }
        let n = width.unwrap_or(0);
        ds.meta.observation_names.extend((0..n).map(|i| format!("{f}[{i}]")));
    }
    Ok(ds)
}

/// Memory of a Diffusion Policy run (estimate): the U-Net's weights five times (weights,
/// gradients, two AdamW moments, EMA; about 12 kernel-5 convolutions of c x c per level) and the
/// activations the backward pass keeps (about 16 floats per window, step and channel, twice
/// what the issue measured for `--batch 100000`).
pub fn diffusion_bytes(down_dims: &[usize], batch: usize, horizon: usize) -> f64 {
    let sq: f64 = down_dims.iter().map(|&c| (c as f64).powi(2)).sum();
    let lin: f64 = down_dims.iter().map(|&c| c as f64).sum();
    5.0 * 4.0 * 12.0 * 5.0 * sq + 64.0 * batch as f64 * horizon as f64 * lin
}

/// Train and write `out/` (config.json, model.safetensors, loss.json, loss.svg); returns a
/// one-line summary. `given`: the options given on the command line (for `--resume`).
pub fn train_diffusion(a: &TrainArgs, given: &Given) -> Result<String, String> {
    let ds = read_training_data(a)?;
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
    let mut run = if a.resume {
        if !a.out.join(TRAIN_STATE_DIR).is_dir() {
            return Err(format!(
                "--resume: {} has no {TRAIN_STATE_DIR}/ to resume from",
                a.out.display()
            ));
        }
        let err = |e: PolicyError| format!("--resume {}: {e}", a.out.display());
        let (saved, saved_tc, done) = DiffusionRun::saved_settings(&a.out).map_err(err)?;
        check_observation_extra(a, saved.obs_dim, ds.meta.observation_names.len())?;
        let dims = |d: &[usize]| d.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
        check_resume(
            &a.out,
            given,
            &[
                ("horizon", saved.horizon.to_string(), a.horizon.to_string()),
                ("n_obs_steps", saved.n_obs_steps.to_string(), a.n_obs_steps.to_string()),
                (
                    "inference_steps",
                    saved.num_inference_steps.to_string(),
                    a.inference_steps.to_string(),
                ),
                ("down_dims", dims(&saved.down_dims), dims(&a.down_dims)),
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
        // The saved settings, with the schedule stretched to the new total.
        let tc = TrainConfig {
            total_steps: Some(a.steps),
            ..saved_tc
        };
        DiffusionRun::resume(&ds, &a.out, Some(tc)).map_err(err)?
    } else {
        cfg.validate().map_err(|e| format!("model configuration: {e}"))?;
        check_batch(a.batch, frames(&ds), "dataset frames")?;
        crate::limits::check_memory(
            &format!(
                "--down-dims {} with --batch {} and --horizon {}",
                a.down_dims.iter().map(usize::to_string).collect::<Vec<_>>().join(","),
                a.batch,
                a.horizon
            ),
            diffusion_bytes(&a.down_dims, a.batch, a.horizon),
        )?;
        let tc = TrainConfig {
            lr: a.lr,
            batch_size: a.batch,
            total_steps: Some(a.steps),
            warmup_steps: (a.steps / 10).min(500),
            ..TrainConfig::default()
        };
        DiffusionRun::new(&ds, cfg, tc, a.seed).map_err(|e| format!("training: {e}"))?
    };
    let batch = run.trainer.train_config().batch_size;
    let t0 = Instant::now();
    let start = run.trainer.steps_done();
    let out = a.out.clone();
    let log = LossLog::new(
        &a.out,
        "Diffusion Policy",
        &a.dataset,
        "loss (MSE on the noise)",
        serde_json::json!({"policy": "diffusion", "steps": a.steps, "batch": batch, "seed": a.seed, "resumed_at": start}),
    );
    let mut progress = crate::train::TrainProgress::new(a.steps, start, &run.losses);
    let result = run.run_until(
        a.steps,
        |_, loss| progress.step(loss),
        Some((a.save_every, |r: &DiffusionRun| {
            r.save(&out)?;
            if a.keep_checkpoints {
                keep_checkpoint(&out, r.trainer.steps_done())?;
            }
            log.write_checkpoint(&r.losses)
        })),
    );
    progress.finish();
    result.map_err(|e| run_error(e, &a.out, || DiffusionRun::saved_settings(&a.out).ok().map(|s| s.2)))?;
    let losses = run.losses.clone();
    let secs = t0.elapsed().as_secs_f64();
    run.save(&a.out)
        .map_err(|e| run_error(e, &a.out, || DiffusionRun::saved_settings(&a.out).ok().map(|s| s.2)))?;
    log.write(&losses, serde_json::json!({}))?;
    let done = a.steps - start;
    Ok(format!(
        "trained {done} steps{} (batch {batch}) in {:.1} s ({:.0} ms/step), final loss {:.4}; checkpoint in {}",
        if start > 0 {
            format!(" after resuming at {start}")
        } else {
            String::new()
        },
        secs,
        1e3 * secs / done.max(1) as f64,
        crate::train::recent_mean(&losses),
        a.out.display()
    ))
}

/// What a training run writes as `loss.json` and `loss.svg`: its settings, the loss of every
/// step, and a curve titled by the policy and the dataset's name (not its machine path), its
/// y-axis naming the loss the policy minimises.
pub struct LossLog {
    out: PathBuf,
    meta: serde_json::Map<String, serde_json::Value>,
    title: String,
    y_desc: &'static str,
    started: Instant,
}

impl LossLog {
    /// A log into `out` for `policy` (e.g. "Diffusion Policy") trained on `dataset`; `meta` (a
    /// JSON object) is written beside the losses, `y_desc` labels the curve's loss axis.
    pub fn new(out: &Path, policy: &str, dataset: &Path, y_desc: &'static str, meta: serde_json::Value) -> Self {
        let name = dataset
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| dataset.display().to_string());
        let meta = match meta {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        };
        Self {
            out: out.to_path_buf(),
            meta,
            title: format!("{policy} on {name}"),
            y_desc,
            started: Instant::now(),
        }
    }

    /// Writes `loss.json` (with `seconds_this_run` so far and `extra` merged in) and `loss.svg`,
    /// each whole or not at all.
    pub fn write(&self, losses: &[f32], extra: serde_json::Value) -> Result<(), String> {
        let mut json = self.meta.clone();
        json.insert("seconds_this_run".into(), self.started.elapsed().as_secs_f64().into());
        if let serde_json::Value::Object(m) = extra {
            json.extend(m);
        }
        json.insert("loss".into(), losses.into());
        let out = &self.out;
        crate::output::write_atomic(
            &out.join("loss.json"),
            serde_json::Value::Object(json).to_string().as_bytes(),
        )
        .map_err(|e| format!("--out {}: loss.json: {e}", out.display()))?;
        crate::plot::plot_loss_curve(losses, LOSS_WINDOW, &self.title, self.y_desc, &out.join("loss.svg"))
            .map_err(|e| format!("loss curve: {e}"))
    }

    /// [`write`](Self::write) from inside a training loop's checkpoint, so that `loss.json`
    /// grows as the run goes.
    pub fn write_checkpoint(&self, losses: &[f32]) -> Result<(), PolicyError> {
        self.write(losses, serde_json::json!({}))
            .map_err(|e| PolicyError::Io(std::io::Error::other(e)))
    }
}

/// With `--keep-checkpoints`: copies the policy just saved in `out` (config.json,
/// model.safetensors) to `out/checkpoints/{step:06}/`, whole or not at all (written beside
/// and renamed).
pub fn keep_checkpoint(out: &Path, step: usize) -> Result<(), PolicyError> {
    let dir = out.join("checkpoints");
    let tmp = dir.join(format!(".{step:06}.partial"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp)?;
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(out.join(f), tmp.join(f))?;
    }
    let dest = dir.join(format!("{step:06}"));
    let _ = std::fs::remove_dir_all(&dest);
    std::fs::rename(&tmp, &dest)?;
    Ok(())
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
    /// Plain log lines instead of the bar, when stderr is not a terminal (a log file, CI).
    plain: Option<PlainLog>,
}

/// When the last plain progress line was written, and how fast the run has gone since it began.
struct PlainLog {
    steps: usize,
    start_step: usize,
    started: Instant,
    last: Option<Instant>,
}

use crate::progress::{hms, PLAIN_EVERY_S};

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
        use std::io::IsTerminal;
        let plain = (!std::io::stderr().is_terminal()).then(|| PlainLog {
            steps,
            start_step: done,
            started: Instant::now(),
            last: None,
        });
        Self { pb, recent, plain }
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
        if let Some(log) = self.plain.as_mut() {
            let step = self.pb.position() as usize;
            let now = Instant::now();
            let due = log
                .last
                .is_none_or(|t| now.duration_since(t).as_secs_f64() >= PLAIN_EVERY_S);
            if due || step >= log.steps {
                log.last = Some(now);
                let secs = now.duration_since(log.started).as_secs_f64();
                let rate = (step - log.start_step) as f64 / secs.max(1e-9);
                let eta = (log.steps - step.min(log.steps)) as f64 / rate.max(1e-9);
                crate::progress::plain_log(&format!(
                    "train step {step}/{}: loss {mean:.4} (mean of the last {}), {rate:.2} steps/s, elapsed {}, eta {}",
                    log.steps,
                    self.recent.len(),
                    hms(secs),
                    hms(eta)
                ));
            }
        }
    }

    /// Removes the bar.
    pub fn finish(self) {
        self.pb.finish_and_clear();
    }
}
