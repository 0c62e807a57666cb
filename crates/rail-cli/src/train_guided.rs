//! `rail train --policy guided`: the paper's soft-constraint baseline. Plans (the base
//! Diffusion Policy's chunks and the demonstrated action windows at random dataset frames) are
//! labelled by executing them with the exact point-mass simulator and checking every
//! transition with the ground-truth [`Monitor`] under the runtime [`SafetySpec`] of
//! `rail maze eval`; a noisy-input classifier is trained on them (spec `policies.md`,
//! "Classifier-guided diffusion") and saved with the base as a guided checkpoint.

use rail_env::MazeLayout;
use rail_maze::label::{label_plans, Balance};
use rail_policy::dataset::Dataset;
use rail_policy::diffusion::DiffusionPolicy;
use rail_policy::guided::{
    classifier_accuracy, ClassifierConfig, ClassifierRun, ClassifierTrainConfig, GuidedDiffusionPolicy, PlanExample,
};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;

use crate::train::{check_batch, check_resume, run_error, Given, TrainArgs};
use rail_policy::train_state::TRAIN_STATE_DIR;

/// The options `rail train --policy guided` adds to [`TrainArgs`].
#[derive(clap::Args, Clone, Debug)]
pub struct GuidedArgs {
    /// Base Diffusion Policy checkpoint to guide (--policy guided)
    #[arg(long)]
    pub base: Option<PathBuf>,
    /// Labelled plans for the classifier, half the base policy's, half demonstrated (--policy
    /// guided), 2..=10000000
    #[arg(long, default_value_t = 2000, value_parser = crate::limits::usize_in(2, 10_000_000))]
    pub plans: usize,
    /// Guidance scale s stored in the guided checkpoint (--policy guided), 0..=1000
    #[arg(long, default_value_t = 1.0, value_parser = crate::limits::f64_in(0.0, 1000.0))]
    pub scale: f64,
    /// Maze the dataset was recorded in, for labelling (default: from its robot_type point_maze_NAME)
    #[arg(long)]
    pub maze: Option<String>,
    /// Learning rate of the safety classifier (--policy guided), in (0, 1e30]
    #[arg(long, default_value_t = 1e-3, value_parser = crate::limits::f64_above(0.0, 1e30))]
    pub classifier_lr: f64,
}

/// File of the labelled plans under `train_state/`.
pub const PLANS_FILE: &str = "plans.json";

/// Labelled plans and the balance of each source, as kept for `--resume`.
#[derive(Serialize, Deserialize)]
struct Labelled {
    plans: Vec<PlanExample>,
    policy: Balance,
    demonstrations: Balance,
}

/// The maze a dataset was recorded in: `--maze`, or its `robot_type` `point_maze_{name}`.
fn dataset_maze(ds: &Dataset, flag: Option<&str>) -> Result<(String, MazeLayout), String> {
    let name = match flag {
        Some(n) => n.to_string(),
        None => ds
            .meta
            .robot_type
            .strip_prefix("point_maze_")
            .map(str::to_string)
            .ok_or_else(|| {
                format!(
                    "--maze NAME is required: the dataset's robot_type \"{}\" does not name a maze (point_maze_NAME)",
                    ds.meta.robot_type
                )
            })?,
    };
    let layout = match MazeLayout::by_name(&name) {
        Some(l) => l,
        None => {
            let text = std::fs::read_to_string(&name)
                .map_err(|e| format!("--maze {name}: not u, medium or large, and not a readable layout file ({e})"))?;
            MazeLayout::parse(&text).map_err(|e| format!("--maze {name}: {e}"))?
        }
    };
    Ok((name, layout))
}

/// Label, train and write `out/` (config.json, classifier.safetensors, base/, loss.json,
/// loss.svg); returns a summary.
pub fn train_guided(a: &TrainArgs, g: &GuidedArgs, given: &Given) -> Result<String, String> {
    let base_dir = g
        .base
        .as_ref()
        .ok_or("--base DIR (a Diffusion Policy checkpoint) is required for --policy guided")?;
    let base = DiffusionPolicy::load(base_dir).map_err(|e| format!("--base {}: {e}", base_dir.display()))?;
    let ds = crate::train::read_training_data(a)?;
    if ds.episodes.is_empty() {
        return Err(format!("--dataset {}: no episodes", a.dataset.display()));
    }
    let (obs_dim, action_dim) = (ds.meta.observation_names.len(), ds.meta.action_names.len());
    let bc = base.config();
    if (obs_dim, action_dim) != (bc.obs_dim, bc.action_dim) || (obs_dim, action_dim) != (6, 2) {
        return Err(format!(
            "--dataset {} has observation/action sizes {obs_dim}/{action_dim}, the base policy {}/{}; labelling needs PointMaze's 6/2",
            a.dataset.display(),
            bc.obs_dim,
            bc.action_dim
        ));
    }
    let (maze, layout) = dataset_maze(&ds, g.maze.as_deref())?;
    let spec = rail_env::default_safety_spec();

    // The labelled plans are kept in train_state/ (labelling is the long part), so --resume
    // continues the classifier on the same plans.
    let plans_file = a.out.join(TRAIN_STATE_DIR).join(PLANS_FILE);
    let saved = if a.resume {
        let (_, saved_tc, done) =
            ClassifierRun::saved_settings(&a.out).map_err(|e| format!("--resume {}: {e}", a.out.display()))?;
        check_resume(
            &a.out,
            given,
            &[
                ("batch", saved_tc.batch_size.to_string(), a.batch.to_string()),
                ("classifier_lr", saved_tc.lr.to_string(), g.classifier_lr.to_string()),
            ],
        )?;
        if done >= a.steps {
            return Err(format!(
                "--steps {}: the saved run has already done {done} steps",
                a.steps
            ));
        }
        Some(saved_tc)
    } else {
        check_batch(a.batch, g.plans, "labelled plans (--plans)")?;
        None
    };
    let t0 = Instant::now();
    let Labelled {
        plans,
        policy: policy_bal,
        demonstrations: demo_bal,
    } = if a.resume {
        let text = std::fs::read_to_string(&plans_file).map_err(|e| {
            format!(
                "--resume: {}: {e} (was it written by rail train --policy guided?)",
                plans_file.display()
            )
        })?;
        let labelled: Labelled =
            serde_json::from_str(&text).map_err(|e| format!("--resume: {} is corrupt: {e}", plans_file.display()))?;
        if given.has("plans") && labelled.plans.len() != 2 * g.plans.div_ceil(2) {
            return Err(format!(
                "--resume {}: --plans {} (saved: {} labelled plans; leave it out to keep them)",
                a.out.display(),
                g.plans,
                labelled.plans.len()
            ));
        }
        labelled
    } else {
        let n_frames = g.plans.div_ceil(2);
        let pb = crate::progress::Progress::new("label", "plans", 2 * n_frames as u64);
        let (plans, policy, demonstrations) =
            label_plans(&ds, &base, &layout, &spec, n_frames, a.seed, Some(&|n| pb.inc(n)))
                .map_err(|e| format!("labelling plans (--dataset, --base): {e}"))?;
        pb.finish();
        let labelled = Labelled {
            plans,
            policy,
            demonstrations,
        };
        std::fs::create_dir_all(plans_file.parent().unwrap()).map_err(|e| format!("--out: {e}"))?;
        crate::output::write_atomic(&plans_file, serde_json::to_string(&labelled).unwrap().as_bytes())
            .map_err(|e| format!("--out: {e}"))?;
        labelled
    };
    let label_secs = t0.elapsed().as_secs_f64();
    let safe = policy_bal.safe + demo_bal.safe;
    let balance = format!(
        "{} plans, {safe} safe / {} unsafe (base policy {} / {}, demonstrations {} / {})",
        plans.len(),
        plans.len() - safe,
        policy_bal.safe,
        policy_bal.unsafe_,
        demo_bal.safe,
        demo_bal.unsafe_
    );
    eprintln!(
        "labelled on maze {maze} (wall margin {} m, speed limit {}) in {label_secs:.1} s: {balance}",
        spec.wall_margin,
        spec.speed_limit.map_or("none".to_string(), |v| format!("{v} m/s"))
    );

    let ccfg = ClassifierConfig::for_policy(bc);
    let tc = saved.unwrap_or(ClassifierTrainConfig {
        lr: g.classifier_lr,
        batch_size: a.batch,
        ..ClassifierTrainConfig::default()
    });
    let batch = tc.batch_size;
    let mut run = if a.resume {
        let run =
            ClassifierRun::resume(&base, &plans, &a.out).map_err(|e| format!("--resume {}: {e}", a.out.display()))?;
        if run.steps_done() >= a.steps {
            return Err(format!(
                "--steps {}: the saved run has already done {} steps",
                a.steps,
                run.steps_done()
            ));
        }
        run
    } else {
        ClassifierRun::new(&base, &plans, ccfg.clone(), tc, a.seed)
            .map_err(|e| format!("training the classifier ({balance}): {e}"))?
    };
    let start = run.steps_done();
    let t0 = Instant::now();
    let mut progress = crate::train::TrainProgress::new(a.steps, start, &run.losses);
    let result = run.run_until(a.steps, |_, loss| progress.step(loss));
    progress.finish();
    // The classifier is saved only at the end: a divergence keeps whatever an earlier run saved.
    let saved_step = || ClassifierRun::saved_settings(&a.out).ok().map(|s| s.2);
    result.map_err(|e| run_error(e, &a.out, saved_step))?;
    run.save_state(&a.out).map_err(|e| run_error(e, &a.out, saved_step))?;
    let losses = run.losses.clone();
    let classifier = run.trainer.classifier();
    let secs = t0.elapsed().as_secs_f64();
    let acc = classifier_accuracy(&classifier, &base, &plans, 0, a.seed).map_err(|e| e.to_string())?;
    let params = classifier.parameter_count();
    let policy = GuidedDiffusionPolicy::new(base, ccfg, classifier, g.scale).map_err(|e| e.to_string())?;
    policy
        .save(&a.out)
        .map_err(|e| format!("--out {}: {e}", a.out.display()))?;
    let log = crate::train::LossLog::new(
        &a.out,
        "Safety classifier",
        &a.dataset,
        "loss (binary cross-entropy)",
        serde_json::json!({"policy": "guided", "steps": a.steps, "batch": batch, "seed": a.seed, "resumed_at": start}),
    );
    log.write(
        &losses,
        serde_json::json!({
            "seconds_this_run": secs,
            "maze": maze, "plans": plans.len(), "label_seconds": label_secs,
            "labels": {"base_policy": policy_bal, "demonstrations": demo_bal},
            "train_accuracy_t0": acc, "classifier_parameters": params, "scale": g.scale,
        }),
    )?;
    Ok(format!(
        "labelled {balance}; trained the classifier ({params} parameters) {} steps{} (batch {}) in {:.1} s ({:.1} ms/step), final BCE {:.4}, accuracy on its plans at t = 0: safe {:.1}%, unsafe {:.1}%; guided checkpoint (scale {}) in {}",
        a.steps - start,
        if start > 0 { format!(" after resuming at {start}") } else { String::new() },
        batch,
        secs,
        1e3 * secs / (a.steps - start).max(1) as f64,
        crate::train::recent_mean(&losses),
        100.0 * acc.safe,
        100.0 * acc.unsafe_,
        g.scale,
        a.out.display()
    ))
}
