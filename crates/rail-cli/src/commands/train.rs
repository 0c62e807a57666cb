//! `rail train`: Diffusion Policy, guided diffusion, ACT.

use super::{check_empty_out, refuse_unused};
use super::{OrBad, Result};
use crate::cli::{TrainCmdArgs, TrainPolicy};
use crate::output;
use crate::train::Given;
use std::process::ExitCode;

pub fn run(TrainCmdArgs { policy, args, guided }: TrainCmdArgs, given: &Given) -> Result<ExitCode> {
    // Each policy's own options; the others would be silently ignored.
    let unused: &[&str] = match policy {
        TrainPolicy::Diffusion => &[
            "dim_model",
            "act_layers",
            "base",
            "plans",
            "scale",
            "maze",
            "classifier_lr",
        ],
        TrainPolicy::Act => &[
            "n_obs_steps",
            "inference_steps",
            "down_dims",
            "base",
            "plans",
            "scale",
            "maze",
            "classifier_lr",
        ],
        // The guided checkpoint takes its architecture from --base; --lr is the classifier's --classifier-lr.
        TrainPolicy::Guided => &[
            "horizon",
            "n_obs_steps",
            "inference_steps",
            "down_dims",
            "dim_model",
            "act_layers",
            "lr",
            "save_every",
            "keep_checkpoints",
        ],
    };
    refuse_unused(given, policy.name(), unused)?;
    if !args.resume {
        check_empty_out(&args.out)?;
    }
    output::check_out_dir("out", &args.out).or_bad()?;
    let result = match policy {
        TrainPolicy::Guided => crate::train_guided::train_guided(&args, &guided, given),
        TrainPolicy::Act => crate::train_act::train_act_cmd(&args, given),
        TrainPolicy::Diffusion => crate::train::train_diffusion(&args, given),
    };
    match result {
        Ok(msg) => {
            println!("{msg}");
            Ok(ExitCode::SUCCESS)
        }
        // The run itself failed (diverged): not bad input.
        Err(e) if e.starts_with("training diverged") => {
            eprintln!("error: {e}");
            Ok(ExitCode::from(1))
        }
        Err(e) => Err(anyhow::anyhow!("{e}")),
    }
}
