//! `rail data maze`: demonstrations as a LeRobotDataset v3.0.

use super::check_empty_out;
use super::maze::load_layout;
use super::{OrBad, Result};
use crate::cli::DataMazeArgs;
use crate::output;
use std::process::ExitCode;

pub fn maze(
    DataMazeArgs {
        maze: name,
        steps,
        seed,
        noise,
        out,
        walls,
        labels,
    }: DataMazeArgs,
) -> Result<ExitCode> {
    let layout = load_layout(&name).or_bad()?;
    // The frames stream to disk: memory holds one data file's worth.
    crate::limits::check_memory(&format!("--steps {steps}"), crate::data::memory_bytes(steps)).or_bad()?;
    crate::limits::check_disk(&format!("--steps {steps}"), &out, crate::data::disk_bytes(steps)).or_bad()?;
    check_empty_out(&out)?;
    output::check_out_dir("out", &out).or_bad()?;
    let intended = labels == crate::cli::LabelsArg::Intended;
    match crate::data::write_maze_dataset(&layout, &name, walls.into(), steps, noise, seed, intended, &out) {
        Ok((episodes, frames)) => {
            let what = if intended { "intended" } else { "executed" };
            println!(
                "wrote {episodes} episodes, {frames} frames to {} (LeRobotDataset v3.0; actions: the expert's {what})",
                out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Err(anyhow::anyhow!("{e}")),
    }
}
