//! One function per subcommand: take the parsed options, make one library call, print.
//! An `Err` is bad input (exit code 2), printed once by `main` with its causes; a run that
//! fails for another reason (a figure that cannot be written, a training that diverged)
//! prints its error and returns exit code 1.

pub mod arm;
pub mod audit;
pub mod bench;
pub mod data;
pub mod maze;
pub mod train;

use crate::cli::{ArmCmd, BenchWhat, Cmd, DataCmd, MazeCmd};
use crate::train::Given;
pub use anyhow::Result;
use std::process::ExitCode;

/// Run one command.
pub fn run(cmd: Cmd, given: &Given) -> Result<ExitCode> {
    match cmd {
        Cmd::Train(a) => train::run(a, given),
        Cmd::Data(DataCmd::Maze(a)) => data::maze(a),
        Cmd::Maze(MazeCmd::Plot(a)) => maze::plot(a, given),
        Cmd::Maze(MazeCmd::Eval(a)) => maze::eval(a, given),
        Cmd::Audit(a) => audit::run(a),
        Cmd::Bench(BenchWhat::Plan(a)) => bench::plan(a),
        Cmd::Bench(BenchWhat::Verify(a)) => bench::verify(a),
        Cmd::Bench(BenchWhat::Policy(a)) => bench::policy(a),
        Cmd::Plan(a) => arm::plan(a),
        Cmd::Arm(ArmCmd::Eval(a)) => arm::eval(a),
        Cmd::Verify(a) => arm::verify(a),
        Cmd::Pickplace(c) => crate::pickplace::run(c).or_bad(),
        Cmd::Export(a) => export(a),
    }
}

/// `rail export`: a rail Diffusion Policy in LeRobot's layout.
fn export(a: crate::cli::ExportArgs) -> Result<ExitCode> {
    let policy = rail_policy::diffusion::DiffusionPolicy::load(&a.checkpoint)
        .map_err(|e| anyhow::anyhow!("--checkpoint {}: {e}", a.checkpoint.display()))?;
    let obs_dim = policy.config().obs_dim;
    if a.environment_state_dim >= obs_dim {
        anyhow::bail!(
            "--environment-state-dim {}: the policy observes {obs_dim} values, and observation.state needs at least one",
            a.environment_state_dim
        );
    }
    check_empty_out(&a.out)?;
    let notes = rail_policy::lerobot_export::export_lerobot_diffusion(&policy, a.environment_state_dim, &a.out)
        .map_err(|e| anyhow::anyhow!("--out {}: {e}", a.out.display()))?;
    for n in &notes {
        eprintln!("note: {n}");
    }
    println!(
        "wrote {} as a LeRobot Diffusion Policy (observation.state {}, observation.environment_state {}, action {}) to {}",
        a.checkpoint.display(),
        obs_dim - a.environment_state_dim,
        a.environment_state_dim,
        policy.config().action_dim,
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The library's errors (messages that already name the file or field: `Result<_, String>`
/// of the CLI helpers, thiserror types of the crates) as anyhow errors.
pub(crate) trait OrBad<T> {
    fn or_bad(self) -> Result<T>;
}

impl<T, E: std::fmt::Display> OrBad<T> for std::result::Result<T, E> {
    fn or_bad(self) -> Result<T> {
        self.map_err(|e| anyhow::anyhow!("{e}"))
    }
}

/// Refuses the options in `names` (given on the command line) that `--policy {policy}` does not
/// use.
pub(crate) fn refuse_unused(given: &Given, policy: &str, names: &[&str]) -> Result<()> {
    match names.iter().find(|n| given.has(n)) {
        Some(n) => Err(anyhow::anyhow!(
            "--{} does not apply to --policy {policy}",
            n.replace('_', "-")
        )),
        None => Ok(()),
    }
}

/// Nothing is overwritten: an output directory must be new or empty.
pub(crate) fn check_empty_out(out: &std::path::Path) -> Result<()> {
    if out.exists() && std::fs::read_dir(out).map(|mut d| d.next().is_some()).unwrap_or(true) {
        anyhow::bail!(
            "--out {}: exists and is not empty (nothing was overwritten)",
            out.display()
        );
    }
    Ok(())
}
