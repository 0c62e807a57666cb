//! `rail`: make learned robot policies safe to execute. See the README.

use rail_cli::{audit_run, bench, verify_cmd};

use clap::{Parser, Subcommand, ValueEnum};
use rail_robot::{OccupancyConfig, VerifierConfig};
use rail_sets::ArcEnclosure;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "rail",
    version,
    about = "Reachability-aided imitation learning: certify robot plans in continuous time"
)]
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
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    partitions: u32,
    /// Bisections of a partition in possible conflict (adaptive, up to partitions * 2^refine)
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(0..=8))]
    refine: u32,
    /// Enclosure of (cos q, sin q) over an arc
    #[arg(long, value_enum, default_value_t = Arc::Taylor)]
    arc: Arc,
}

impl VerifierArgs {
    fn config(&self) -> VerifierConfig {
        VerifierConfig {
            partitions: self.partitions as usize,
            refine: self.refine as usize,
            occupancy: OccupancyConfig {
                arc: self.arc.into(),
                ..OccupancyConfig::default()
            },
            stop_at_first: false,
        }
    }
}

impl From<Arc> for ArcEnclosure {
    fn from(a: Arc) -> Self {
        match a {
            Arc::Taylor => ArcEnclosure::Taylor,
            Arc::Rectangle => ArcEnclosure::Rectangle,
        }
    }
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Head-plan verification time (target: under 1 ms)
    Verify {
        #[arg(long, default_value_t = 200)]
        iters: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Uniform partition counts to time (no refinement), comma separated
        #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
        partitions: Vec<usize>,
        /// Also time 1 partition with this many adaptive bisections (the default verifier)
        #[arg(long, default_value_t = 3)]
        refine: usize,
    },
}

#[derive(Subcommand)]
enum Cmd {
    /// Audit the verifier: random acceleration-bounded trajectories and boxes, judged by
    /// dense-time exact geometry; reports unsound certificates (must be 0) and tightness
    Audit {
        #[arg(long, default_value_t = 2000)]
        cases: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Uniform partition counts to compare (no refinement), comma separated
        #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
        partitions: Vec<usize>,
        /// Also run 1 partition with this many adaptive bisections (the default verifier)
        #[arg(long, default_value_t = 3)]
        refine: usize,
        #[arg(long, value_enum, default_value_t = Arc::Taylor)]
        arc: Arc,
        /// Write the JSON report here
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Benchmarks (medians; never part of the tests)
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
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
        Cmd::Audit {
            cases,
            seed,
            partitions,
            refine,
            arc,
            out,
        } => {
            let mut configs: Vec<(usize, usize)> = partitions.iter().map(|&p| (p, 0)).collect();
            configs.push((1, refine));
            let cfg = rail_audit::CampaignConfig::default();
            let pb = indicatif::ProgressBar::new(cases as u64);
            pb.set_style(
                indicatif::ProgressStyle::with_template("audit {bar:40} {pos}/{len} cases, {elapsed} (eta {eta})")
                    .unwrap(),
            );
            let report = audit_run::run_campaign(seed, cases, &cfg, &configs, arc.into(), Some(&pb));
            pb.finish_and_clear();
            println!("audit: {} cases (seed {}), {} safe by the dense-time exact audit, {} colliding, {} out of limits; arc enclosure {}", report.cases, report.seed, report.audit_safe, report.audit_collisions, report.audit_limit_violations, report.arc);
            println!(
                "{:>10} {:>6} {:>10} {:>8} {:>12}",
                "partitions", "refine", "certified", "unsound", "tightness %"
            );
            for r in &report.per_partition {
                println!(
                    "{:>10} {:>6} {:>10} {:>8} {:>12.1}",
                    r.partitions, r.refine, r.certified, r.unsound, r.tightness_percent
                );
            }
            let json = serde_json::to_string_pretty(&report).expect("report serialises");
            if let Some(out) = out {
                if let Err(e) = std::fs::write(&out, json) {
                    eprintln!("error: cannot write {}: {e}", out.display());
                    return ExitCode::from(2);
                }
            }
            if report.per_partition.iter().any(|r| r.unsound > 0) {
                eprintln!("UNSOUND certificates found: see unsound_cases in the report");
                return ExitCode::from(1);
            }
            ExitCode::SUCCESS
        }
        Cmd::Bench {
            what:
                BenchWhat::Verify {
                    iters,
                    seed,
                    partitions,
                    refine,
                },
        } => {
            let mut configs: Vec<(usize, usize)> = partitions.iter().map(|&p| (p, 0)).collect();
            configs.push((1, refine));
            let rows = bench::bench_verify(
                seed,
                iters,
                &configs,
                &[rail_sets::ArcEnclosure::Taylor, rail_sets::ArcEnclosure::Rectangle],
            );
            println!("verify: Panda, 16 steps at dt = 0.05 s, 10 near-miss boxes, one thread, {iters} runs each");
            println!(
                "{:>10} {:>6} {:>10} {:>11} {:>9} {:>9} {:>10} {:>14}",
                "partitions", "refine", "arc", "median us", "p10 us", "p90 us", "certified", "x paper 0.42s"
            );
            for r in &rows {
                println!(
                    "{:>10} {:>6} {:>10} {:>11.1} {:>9.1} {:>9.1} {:>10} {:>14.0}",
                    r.partitions, r.refine, r.arc, r.median_us, r.p10_us, r.p90_us, r.certified, r.speedup_vs_paper
                );
            }
            ExitCode::SUCCESS
        }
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
