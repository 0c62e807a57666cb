//! `rail`: make learned robot policies safe to execute. See the README.

mod input;
mod verify_cmd;

use clap::{Parser, Subcommand, ValueEnum};
use rail_robot::{OccupancyConfig, VerifierConfig};
use rail_sets::ArcEnclosure;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "rail", version, about = "Reachability-aided imitation learning: certify robot plans in continuous time")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum Arc {
    /// Second-order polynomial enclosure (tighter; default)
    Taylor,
    /// The paper's Lemma 1 rectangle (corrected)
    Rectangle,
}

#[derive(clap::Args, Clone, Copy)]
struct VerifierArgs {
    /// Time partitions per knot interval (Cor. 4)
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=64))]
    partitions: u32,
    /// Enclosure of (cos q, sin q) over an arc
    #[arg(long, value_enum, default_value_t = Arc::Taylor)]
    arc: Arc,
}

impl VerifierArgs {
    fn config(&self) -> VerifierConfig {
        VerifierConfig {
            partitions: self.partitions as usize,
            occupancy: OccupancyConfig {
                arc: match self.arc {
                    Arc::Taylor => ArcEnclosure::Taylor,
                    Arc::Rectangle => ArcEnclosure::Rectangle,
                },
                ..OccupancyConfig::default()
            },
            stop_at_first: false,
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Verify a head plan (or a JSON array of plans) against a scene; prints JSON
    Verify {
        /// Scene JSON: robot, optional base pose, box obstacles
        #[arg(long)]
        scene: PathBuf,
        /// Plan JSON: {dt, q, qd, accel_bound?} or an array of such plans
        #[arg(long)]
        plan: PathBuf,
        #[command(flatten)]
        verifier: VerifierArgs,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Verify { scene, plan, verifier } => match verify_cmd::run(&scene, &plan, verifier.config()) {
            Ok(out) => {
                println!("{out}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(2)
            }
        },
    }
}
