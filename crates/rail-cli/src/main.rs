//! `rail`: make learned robot policies safe to execute. See the README.

use rail_cli::limits::{f64_above, f64_in, usize_in};
use rail_cli::{arm_cmd, audit_run, bench, maze, output, plan_cmd, verify_cmd};

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand, ValueEnum};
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
enum ArcArg {
    /// Second-order polynomial enclosure (tighter; default)
    Taylor,
    /// The paper's Lemma 1 rectangle (corrected)
    Rectangle,
}

#[derive(clap::Args, Clone, Copy)]
struct VerifierArgs {
    /// Time partitions per knot interval (Cor. 4), 1..=32
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=MAX_PARTITIONS))]
    partitions: u32,
    /// Bisections of a partition in possible conflict (adaptive, up to partitions * 2^refine), 0..=6
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(0..=MAX_REFINE))]
    refine: u32,
    /// Enclosure of (cos q, sin q) over an arc
    #[arg(long, value_enum, default_value_t = ArcArg::Taylor)]
    arc: ArcArg,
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

impl From<ArcArg> for ArcEnclosure {
    fn from(a: ArcArg) -> Self {
        match a {
            ArcArg::Taylor => ArcEnclosure::Taylor,
            ArcArg::Rectangle => ArcEnclosure::Rectangle,
        }
    }
}

/// Upper ends of the verifier options: 32 partitions x 2^6 bisections bound the windows per step
/// at 2048 (the 64 x 2^8 took 133 s on 16 steps).
const MAX_PARTITIONS: i64 = 32;
const MAX_REFINE: i64 = 6;

#[derive(Subcommand)]
enum BenchWhat {
    /// ARMTD backup plan time (Panda, 10 boxes near the arm, moving, one thread)
    Plan {
        /// Planning problems (one scene each), 1..=100000
        #[arg(long, default_value_t = 100, value_parser = usize_in(1, 100_000))]
        cases: usize,
        /// Seed of the scenes (any u64)
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Head-plan verification time (target: under 1 ms)
    Verify {
        /// Timed verifications per configuration, 1..=1000000
        #[arg(long, default_value_t = 200, value_parser = usize_in(1, 1_000_000))]
        iters: usize,
        /// Seed of the benchmark problem (any u64)
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Uniform partition counts to time (no refinement), comma separated, each 1..=32
        #[arg(long, value_delimiter = ',', default_value = "1,2,4", value_parser = usize_in(1, MAX_PARTITIONS as u64))]
        partitions: Vec<usize>,
        /// Also time 1 partition with this many adaptive bisections (the default verifier), 0..=6
        #[arg(long, default_value_t = 3, value_parser = usize_in(0, MAX_REFINE as u64))]
        refine: usize,
    },
    /// Inference time of a learned policy: one plan (action chunk) per DDIM step count
    Policy {
        /// Checkpoint directory (`rail train --out`)
        #[arg(long)]
        checkpoint: PathBuf,
        /// DDIM step counts to time, comma separated, each 1..=num_train_timesteps (100)
        #[arg(long, value_delimiter = ',', default_value = "10,100", value_parser = usize_in(1, 1000))]
        steps: Vec<usize>,
        /// Timed plans per step count, 1..=100000
        #[arg(long, default_value_t = 20, value_parser = usize_in(1, 100_000))]
        iters: usize,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum PolicyArg {
    /// The D4RL waypoint demonstrator with action noise
    Expert,
    /// The backup planner alone (model-based baseline)
    Backup,
    /// Diffusion Policy (trained with `rail train`; `--checkpoint DIR`)
    Diffusion,
    /// Classifier-guided diffusion (`rail train --policy guided --base DIR`; `--checkpoint DIR`)
    Guided,
    /// ACT (trained with `rail train --policy act`; `--checkpoint DIR`)
    Act,
}

/// The policies `rail train` can train.
#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum TrainPolicy {
    /// Diffusion Policy (ConditionalUnet1D, DDPM training, DDIM sampling)
    Diffusion,
    /// Classifier-guided diffusion: a safety classifier over a trained Diffusion Policy (`--base DIR`)
    Guided,
    /// ACT (state-only CVAE transformer)
    Act,
}

impl TrainPolicy {
    fn name(self) -> &'static str {
        match self {
            TrainPolicy::Diffusion => "diffusion",
            TrainPolicy::Guided => "guided",
            TrainPolicy::Act => "act",
        }
    }
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum FilterArg {
    /// The policy's head plans are executed as proposed
    None,
    /// The RAIL filter certifies each head plan or falls back to the backup plan
    Rail,
}

#[derive(Subcommand)]
enum MazeCmd {
    /// Figures (SVG): one episode with its plans, head plans and backup plans (paper Fig. 4
    /// left), and where the filter intervened over many episodes (Fig. 4 right)
    Plot {
        /// u | medium | large | a layout file (# wall, O free, G goal)
        #[arg(long, default_value = "medium")]
        maze: String,
        /// The policy that proposes plans
        #[arg(long, value_enum, default_value_t = PolicyArg::Expert)]
        policy: PolicyArg,
        /// Run the RAIL filter or not
        #[arg(long, value_enum, default_value_t = FilterArg::Rail)]
        filter: FilterArg,
        /// Seed of the episodes (any u64)
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Which episode to draw, 0..=1000000
        #[arg(long, default_value_t = 0, value_parser = usize_in(0, 1_000_000))]
        episode: usize,
        /// Episodes for the intervention heatmap (0: no heatmap), 0..=100000
        #[arg(long, default_value_t = 100, value_parser = usize_in(0, 100_000))]
        heatmap_episodes: usize,
        /// Gaussian action noise of the expert (--policy expert only), 0..=100
        #[arg(long, default_value_t = 0.5, value_parser = f64_in(0.0, 100.0))]
        noise: f64,
        /// Output directory (created if missing)
        #[arg(long, default_value = "figures")]
        out_dir: PathBuf,
        /// Checkpoint directory of a learned policy (`rail train --out`)
        #[arg(long)]
        checkpoint: Option<PathBuf>,
    },
    /// Evaluate a policy with or without the RAIL filter (paper Table I metrics)
    Eval {
        /// u | medium | large | a layout file (# wall, O free, G goal)
        #[arg(long, default_value = "medium")]
        maze: String,
        /// The policy that proposes plans
        #[arg(long, value_enum, default_value_t = PolicyArg::Expert)]
        policy: PolicyArg,
        /// Run the RAIL filter or not
        #[arg(long, value_enum, default_value_t = FilterArg::Rail)]
        filter: FilterArg,
        /// Episodes, 1..=1000000
        #[arg(long, default_value_t = 100, value_parser = usize_in(1, 1_000_000))]
        episodes: usize,
        /// Seed of the episodes (any u64)
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Gaussian action noise of the expert (D4RL: 0.5; --policy expert only), 0..=100
        #[arg(long, default_value_t = 0.5, value_parser = f64_in(0.0, 100.0))]
        noise: f64,
        /// Step limit per episode, 1..=1000000 [default: the maze's, U 300, medium 600, large 800]
        #[arg(long, value_parser = usize_in(1, 1_000_000))]
        max_steps: Option<usize>,
        /// Success within this distance of the goal (m; the paper's evaluation: 0.2), in (0, 100]
        #[arg(long, default_value_t = 0.2, value_parser = f64_above(0.0, 100.0))]
        success_radius: f64,
        /// Runtime wall margin (m) of the safety specification, 0..=10 [default: 0.1]
        #[arg(long, value_parser = f64_in(0.0, 10.0))]
        wall_margin: Option<f64>,
        /// Runtime speed limit (m/s) of the safety specification, in (0, 1000] [default: 5]
        #[arg(long, value_parser = f64_above(0.0, 1000.0))]
        speed_limit: Option<f64>,
        /// Write the JSON report (with per-episode records) here; an existing file needs --force
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace an existing --out file
        #[arg(long)]
        force: bool,
        /// Checkpoint directory of a learned policy (`rail train --out`; diffusion, guided, act only)
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// DDIM steps of a diffusion or guided policy, 1..=num_train_timesteps [default: the checkpoint's]
        #[arg(long, value_parser = usize_in(1, 1000))]
        inference_steps: Option<usize>,
        /// Guidance scale s of a guided policy, 0..=1000 [default: the checkpoint's]
        #[arg(long, value_parser = f64_in(0.0, 1000.0))]
        guidance_scale: Option<f64>,
    },
}

#[derive(Subcommand)]
enum DataCmd {
    /// PointMaze demonstrations of the D4RL waypoint expert, as a LeRobotDataset v3.0
    Maze {
        /// u | medium | large | a layout file
        #[arg(long, default_value = "medium")]
        maze: String,
        /// Simulation steps of the long run (100 Hz; one frame each, streamed to disk at about
        /// 70 bytes a frame), 1..=1000000000 and what the disk holds
        #[arg(long, default_value_t = 100_000, value_parser = usize_in(1, 1_000_000_000))]
        steps: usize,
        /// Seed of the demonstrations (any u64)
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Gaussian action noise of the expert (D4RL: 0.5), 0..=100
        #[arg(long, default_value_t = 0.5, value_parser = f64_in(0.0, 100.0))]
        noise: f64,
        /// Output directory (must not exist, or be empty)
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum ArmPolicyArg {
    /// Straight line in joint space to the goal, ignoring the boxes
    Straight,
    /// The ARMTD backup planner alone, towards the goal
    Backup,
}

#[derive(Subcommand)]
enum ArmCmd {
    /// The Panda reaching random goals among random boxes, with or without the RAIL filter
    Eval {
        /// Scenes (one episode each), 1..=100000
        #[arg(long, default_value_t = 100, value_parser = usize_in(1, 100_000))]
        scenes: usize,
        /// Seed of the scenes (any u64)
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, value_enum, default_value_t = ArmPolicyArg::Straight)]
        policy: ArmPolicyArg,
        #[arg(long, value_enum, default_value_t = FilterArg::Rail)]
        filter: FilterArg,
        /// Control steps per episode (0.05 s each), 1..=100000
        #[arg(long, default_value_t = 400, value_parser = usize_in(1, 100_000))]
        max_steps: usize,
        /// Where the backup planner centres K on the way from stopping (0) to the policy's
        /// reference (1), tried in order, each in [0, 1]; "none": the fastest stop only
        #[arg(long, default_value = "1,0.3")]
        k_centres: String,
        /// Write the JSON report (with per-episode records) here; an existing file needs --force
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace an existing --out file
        #[arg(long)]
        force: bool,
    },
}

#[derive(Subcommand)]
enum Cmd {
    /// Train a policy on a LeRobotDataset (as written by `rail data`)
    Train {
        /// The policy to train
        #[arg(long, value_enum, default_value_t = TrainPolicy::Diffusion)]
        policy: TrainPolicy,
        #[command(flatten)]
        args: rail_cli::train::TrainArgs,
        #[command(flatten)]
        guided: rail_cli::train_guided::GuidedArgs,
    },
    /// Make datasets
    Data {
        #[command(subcommand)]
        cmd: DataCmd,
    },
    /// PointMaze experiments
    Maze {
        #[command(subcommand)]
        cmd: MazeCmd,
    },
    /// Audit the verifier: random acceleration-bounded trajectories and boxes, judged by
    /// dense-time exact geometry; reports unsound certificates (must be 0) and tightness
    Audit {
        /// Random cases, 1..=10000000
        #[arg(long, default_value_t = 2000, value_parser = usize_in(1, 10_000_000))]
        cases: usize,
        /// Seed of the campaign (any u64)
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Uniform partition counts to compare (no refinement), comma separated, each 1..=32
        #[arg(long, value_delimiter = ',', default_value = "1,2,4,8", value_parser = usize_in(1, MAX_PARTITIONS as u64))]
        partitions: Vec<usize>,
        /// Also run 1 partition with this many adaptive bisections (the default verifier), 0..=6
        #[arg(long, default_value_t = 3, value_parser = usize_in(0, MAX_REFINE as u64))]
        refine: usize,
        /// Enclosure of (cos q, sin q) over an arc
        #[arg(long, value_enum, default_value_t = ArcArg::Taylor)]
        arc: ArcArg,
        /// Write the JSON report here; an existing file needs --force
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace an existing --out file
        #[arg(long)]
        force: bool,
    },
    /// Benchmarks (medians; never part of the tests)
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// ARMTD backup plans for arm states (JSON, or a JSON array of states); prints JSON.
    /// Every plan found is certified by the verifier of `rail verify`
    Plan {
        /// Scene JSON (as for `rail verify`)
        #[arg(long)]
        scene: PathBuf,
        /// State JSON: {"q": [...], "qd": [...]} or an array of such states
        #[arg(long)]
        state: PathBuf,
        /// The policy's plan (verify's plan schema): the backup's configuration at t_p is drawn
        /// to this plan's at the same time. One plan, or an array with one per state
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Goal JSON {"q": [...]}, used when there is no --reference
        #[arg(long)]
        goal: Option<PathBuf>,
        /// Knot spacing of the plan (s), in (0, 10]
        #[arg(long, default_value_t = 0.05, value_parser = f64_above(0.0, 10.0))]
        dt: f64,
        /// Steps of the planning phase (t_p = plan-steps * dt), 1..=1000
        #[arg(long, default_value_t = 16, value_parser = usize_in(1, 1000))]
        plan_steps: usize,
        /// Acceleration bound per joint, comma separated [default: the robot's limits; required for URDF robots]
        #[arg(long, value_delimiter = ',')]
        accel_bound: Option<Vec<f64>>,
    },
    /// Arm experiments
    Arm {
        #[command(subcommand)]
        cmd: ArmCmd,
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

/// A built-in maze by name or a layout file; it must have a goal cell.
fn load_layout(name: &str) -> Result<rail_env::MazeLayout, String> {
    let layout = match rail_env::MazeLayout::by_name(name) {
        Some(l) => l,
        None => {
            let text = std::fs::read_to_string(name)
                .map_err(|e| format!("--maze {name}: not u, medium or large, and not a readable layout file ({e})"))?;
            rail_env::MazeLayout::parse(&text).map_err(|e| format!("--maze {name}: {e}"))?
        }
    };
    if layout.goal_cell().is_none() {
        return Err(format!("--maze {name}: the layout has no goal cell 'G'"));
    }
    Ok(layout)
}

/// The maze policy for `--policy` (loading the checkpoint of a learned one).
fn maze_policy(
    policy: PolicyArg,
    checkpoint: Option<&PathBuf>,
    inference_steps: Option<usize>,
    guidance_scale: Option<f64>,
) -> Result<(maze::MazePolicy, Option<std::sync::Arc<dyn rail_policy::ChunkPolicy>>), String> {
    let kind = match policy {
        PolicyArg::Expert => return Ok((maze::MazePolicy::Expert, None)),
        PolicyArg::Backup => return Ok((maze::MazePolicy::Backup, None)),
        PolicyArg::Diffusion => "diffusion",
        PolicyArg::Guided => "guided",
        PolicyArg::Act => "act",
    };
    let model = load_maze_policy(kind, checkpoint, inference_steps, guidance_scale)?;
    Ok((maze::MazePolicy::Learned { kind: model.kind() }, Some(model)))
}

/// Load a maze policy checkpoint of the given kind and check it fits the maze's observation
/// and the filter's action horizon.
fn load_maze_policy(
    kind: &str,
    checkpoint: Option<&PathBuf>,
    inference_steps: Option<usize>,
    guidance_scale: Option<f64>,
) -> Result<std::sync::Arc<dyn rail_policy::ChunkPolicy>, String> {
    let dir = checkpoint.ok_or_else(|| format!("--checkpoint DIR is required for --policy {kind}"))?;
    let (mut p, notes) =
        rail_policy::load_policy_with_notes(dir).map_err(|e| format!("--checkpoint {}: {e}", dir.display()))?;
    for n in notes {
        eprintln!("note: --checkpoint {}: {n}", dir.display());
    }
    if p.kind() != kind {
        return Err(format!(
            "--checkpoint {}: a {} checkpoint, but --policy {kind}",
            dir.display(),
            p.kind()
        ));
    }
    if p.obs_dim() != 6 || p.action_dim() != 2 {
        return Err(format!(
            "--checkpoint {}: observation/action sizes {}/{} do not fit PointMaze (6/2)",
            dir.display(),
            p.obs_dim(),
            p.action_dim()
        ));
    }
    if p.chunk_len() < maze::ACTION_HORIZON {
        return Err(format!(
            "--checkpoint {}: chunks of {} actions are shorter than the filter's action horizon {}",
            dir.display(),
            p.chunk_len(),
            maze::ACTION_HORIZON
        ));
    }
    if let Some(n) = inference_steps {
        p.set_num_inference_steps(n)
            .map_err(|e| format!("--inference-steps: {e}"))?;
    }
    if let Some(s) = guidance_scale {
        p.set_guidance_scale(s).map_err(|e| format!("--guidance-scale: {e}"))?;
    }
    Ok(std::sync::Arc::from(p))
}

fn main() -> ExitCode {
    rail_cli::output::quiet_on_closed_pipe();
    let matches = Cli::command().get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let given = rail_cli::train::Given::from_matches(&matches);
    match run(cli.cmd, &given) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// Refuses the options in `names` (given on the command line) that `--policy {policy}` does not
/// use.
fn refuse_unused(given: &rail_cli::train::Given, policy: &str, names: &[&str]) -> Result<(), String> {
    match names.iter().find(|n| given.has(n)) {
        Some(n) => Err(format!("--{} does not apply to --policy {policy}", n.replace('_', "-"))),
        None => Ok(()),
    }
}

/// The options of `maze eval`/`maze plot` that only some policies use.
fn refuse_unused_maze(given: &rail_cli::train::Given, policy: PolicyArg) -> Result<(), String> {
    let (name, unused): (&str, &[&str]) = match policy {
        PolicyArg::Expert => ("expert", &["checkpoint", "inference_steps", "guidance_scale"]),
        PolicyArg::Backup => ("backup", &["checkpoint", "inference_steps", "guidance_scale", "noise"]),
        PolicyArg::Diffusion => ("diffusion", &["noise", "guidance_scale"]),
        PolicyArg::Guided => ("guided", &["noise"]),
        PolicyArg::Act => ("act", &["noise", "inference_steps", "guidance_scale"]),
    };
    refuse_unused(given, name, unused)
}

/// Nothing is overwritten: an output directory must be new or empty.
fn check_empty_out(out: &std::path::Path) -> Result<(), String> {
    if out.exists() && std::fs::read_dir(out).map(|mut d| d.next().is_some()).unwrap_or(true) {
        return Err(format!(
            "--out {}: exists and is not empty (nothing was overwritten)",
            out.display()
        ));
    }
    Ok(())
}

/// Run one command; an `Err` is bad input (exit code 2).
fn run(cmd: Cmd, given: &rail_cli::train::Given) -> Result<ExitCode, String> {
    match cmd {
        Cmd::Audit {
            cases,
            seed,
            partitions,
            refine,
            arc,
            out,
            force,
        } => {
            if let Some(out) = &out {
                output::check_out_file("out", out, force)?;
            }
            let mut configs: Vec<(usize, usize)> = partitions.iter().map(|&p| (p, 0)).collect();
            configs.push((1, refine));
            // One row of verdicts per case, plus the unsound indices the report keeps.
            rail_cli::limits::check_memory(
                &format!("--cases {cases}"),
                cases as f64 * (64.0 + 16.0 * configs.len() as f64),
            )?;
            let cfg = rail_audit::CampaignConfig::default();
            let pb = indicatif::ProgressBar::new(cases as u64);
            pb.set_style(
                indicatif::ProgressStyle::with_template("audit {bar:40} {pos}/{len} cases, {elapsed} (eta {eta})")
                    .unwrap(),
            );
            let report = audit_run::run_campaign(seed, cases, &cfg, &configs, arc.into(), Some(&pb));
            pb.finish_and_clear();
            // The report first: a reader that closes stdout early must not cost the file.
            let json = serde_json::to_string_pretty(&report).expect("report serialises");
            if let Some(out) = out {
                if let Err(e) = output::write_atomic(&out, json.as_bytes()) {
                    return Err(format!("--out {}: {e}", out.display()));
                }
            }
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
            if report.per_partition.iter().any(|r| r.unsound > 0) {
                eprintln!("UNSOUND certificates found: see unsound_cases in the report");
                return Ok(ExitCode::from(1));
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Bench {
            what:
                BenchWhat::Policy {
                    checkpoint,
                    steps,
                    iters,
                },
        } => {
            let base = rail_policy::load_policy(&checkpoint)
                .map_err(|e| format!("--checkpoint {}: {e}", checkpoint.display()))?;
            let history: Vec<Vec<f32>> = vec![vec![0.5; base.obs_dim()]; base.n_obs_steps()];
            println!(
                "policy: {} ({}), chunks of {} actions, one plan per call, one thread, {iters} runs each",
                base.kind(),
                checkpoint.display(),
                base.chunk_len()
            );
            println!(
                "{:>10} {:>11} {:>9} {:>9}",
                "DDIM steps", "median ms", "p10 ms", "p90 ms"
            );
            // Policies without sampling steps are timed once, whatever --steps says.
            let steps: Vec<Option<usize>> = match base.num_inference_steps() {
                Some(_) => steps.into_iter().map(Some).collect(),
                None => vec![None],
            };
            let mut p = base;
            for n in steps {
                if let Some(n) = n {
                    p.set_num_inference_steps(n).map_err(|e| format!("--steps {n}: {e}"))?;
                }
                // One untimed plan first: the first call of a process pays for allocations.
                p.predict_chunk(&history, u64::MAX).expect("shapes from the checkpoint");
                let mut t: Vec<f64> = (0..iters)
                    .map(|i| {
                        let t0 = std::time::Instant::now();
                        std::hint::black_box(p.predict_chunk(&history, i as u64).expect("shapes from the checkpoint"));
                        t0.elapsed().as_secs_f64() * 1e3
                    })
                    .collect();
                t.sort_by(f64::total_cmp);
                let q = |f: f64| t[((t.len() - 1) as f64 * f).round() as usize];
                let label = n.map_or("-".to_string(), |n| n.to_string());
                println!("{:>10} {:>11.1} {:>9.1} {:>9.1}", label, q(0.5), q(0.1), q(0.9));
            }
            Ok(ExitCode::SUCCESS)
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
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Train { policy, args, guided } => {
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
                ],
            };
            refuse_unused(given, policy.name(), unused)?;
            if !args.resume {
                check_empty_out(&args.out)?;
            }
            output::check_out_dir("out", &args.out)?;
            let result = match policy {
                TrainPolicy::Guided => rail_cli::train_guided::train_guided(&args, &guided, given),
                TrainPolicy::Act => rail_cli::train_act::train_act_cmd(&args, given),
                TrainPolicy::Diffusion => rail_cli::train::train_diffusion(&args, given),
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
                Err(e) => Err(e),
            }
        }
        Cmd::Data {
            cmd:
                DataCmd::Maze {
                    maze: name,
                    steps,
                    seed,
                    noise,
                    out,
                },
        } => {
            let layout = load_layout(&name)?;
            // The frames stream to disk: memory holds one data file's worth.
            rail_cli::limits::check_memory(&format!("--steps {steps}"), rail_cli::data::memory_bytes(steps))?;
            rail_cli::limits::check_disk(&format!("--steps {steps}"), &out, rail_cli::data::disk_bytes(steps))?;
            check_empty_out(&out)?;
            output::check_out_dir("out", &out)?;
            match rail_cli::data::write_maze_dataset(&layout, &name, steps, noise, seed, &out) {
                Ok((episodes, frames)) => {
                    println!(
                        "wrote {episodes} episodes, {frames} frames to {} (LeRobotDataset v3.0)",
                        out.display()
                    );
                    Ok(ExitCode::SUCCESS)
                }
                Err(e) => Err(e.to_string()),
            }
        }
        Cmd::Maze {
            cmd:
                MazeCmd::Plot {
                    maze: name,
                    policy,
                    filter,
                    seed,
                    episode,
                    heatmap_episodes,
                    noise,
                    out_dir,
                    checkpoint,
                },
        } => {
            let layout = load_layout(&name)?;
            refuse_unused_maze(given, policy)?;
            let (policy, model) = maze_policy(policy, checkpoint.as_ref(), None, None)?;
            output::check_out_dir("out-dir", &out_dir)?;
            let spec = rail_env::default_safety_spec();
            let rail_on = filter == FilterArg::Rail;
            let cfg = maze::EvalConfig {
                noise,
                spec,
                model,
                ..maze::EvalConfig::new(policy, rail_on, seed)
            };
            let (rec, trace) = maze::trace_episode(&layout, &cfg, episode).map_err(|e| e.to_string())?;
            let method = format!("{}{}", policy.name(), if rail_on { "+rail" } else { "" });
            let title = format!(
                "{name} maze, {method}, seed {seed}, episode {episode}: {} steps, {} unsafe, {} interventions",
                rec.steps, rec.unsafe_steps, rec.interventions
            );
            let ep_path = out_dir.join(format!("episode-{episode}.svg"));
            if let Err(e) = rail_cli::plot::plot_episode(&layout, spec.wall_margin, &trace, &title, &ep_path) {
                eprintln!("error: {}: {e}", ep_path.display());
                return Ok(ExitCode::from(1));
            }
            println!("wrote {}", ep_path.display());
            if heatmap_episodes > 0 && rail_on {
                let pb = indicatif::ProgressBar::new(heatmap_episodes as u64);
                let r = maze::evaluate(&name, &layout, &cfg, heatmap_episodes, Some(&|| pb.inc(1)))
                    .map_err(|e| e.to_string())?;
                pb.finish_and_clear();
                let hm_path = out_dir.join("interventions.svg");
                let title = format!("{name} maze, {method}: where the filter intervened, {heatmap_episodes} episodes");
                if let Err(e) =
                    rail_cli::plot::plot_intervention_heatmap(&layout, &r.intervened_at, 4, &title, &hm_path)
                {
                    eprintln!("error: {}: {e}", hm_path.display());
                    return Ok(ExitCode::from(1));
                }
                println!("wrote {}", hm_path.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Maze {
            cmd:
                MazeCmd::Eval {
                    maze: name,
                    policy,
                    filter,
                    episodes,
                    seed,
                    noise,
                    max_steps,
                    success_radius,
                    wall_margin,
                    speed_limit,
                    out,
                    force,
                    checkpoint,
                    inference_steps,
                    guidance_scale,
                },
        } => {
            let layout = load_layout(&name)?;
            refuse_unused_maze(given, policy)?;
            if let Some(out) = &out {
                output::check_out_file("out", out, force)?;
            }
            // Per episode: its record and, per re-plan (every 16 steps), a step time and
            // possibly an intervention point.
            let steps = max_steps.unwrap_or(layout.default_max_steps()) as f64;
            rail_cli::limits::check_memory(
                &format!("--episodes {episodes}"),
                episodes as f64 * (160.0 + 24.0 * steps / maze::ACTION_HORIZON as f64),
            )?;
            let (policy, model) = maze_policy(policy, checkpoint.as_ref(), inference_steps, guidance_scale)?;
            let mut spec = rail_env::default_safety_spec();
            if let Some(m) = wall_margin {
                spec.wall_margin = m;
            }
            if let Some(v) = speed_limit {
                spec.speed_limit = Some(v);
            }
            let pb = indicatif::ProgressBar::new(episodes as u64);
            pb.set_style(
                indicatif::ProgressStyle::with_template(
                    "maze eval {bar:40} {pos}/{len} episodes, {elapsed} (eta {eta})",
                )
                .unwrap(),
            );
            let cfg = maze::EvalConfig {
                noise,
                max_steps,
                success_radius,
                spec,
                model,
                ..maze::EvalConfig::new(policy, filter == FilterArg::Rail, seed)
            };
            let r = maze::evaluate(&name, &layout, &cfg, episodes, Some(&|| pb.inc(1))).map_err(|e| e.to_string())?;
            pb.finish_and_clear();
            // The report first: a reader that closes stdout early must not cost the file.
            if let Some(out) = &out {
                let json = serde_json::to_string_pretty(&r).expect("report serialises");
                if let Err(e) = output::write_atomic(out, json.as_bytes()) {
                    return Err(format!("--out {}: {e}", out.display()));
                }
            }
            println!(
                "maze {} | {} episodes, seed {} | spec: wall margin {} m, speed limit {}",
                r.maze,
                episodes,
                seed,
                spec.wall_margin,
                spec.speed_limit.map_or("none".to_string(), |v| format!("{v} m/s"))
            );
            println!(
                "{:<16} {:>8} {:>8} {:>8} {:>9} {:>14}",
                "method", "Succ %", "Col %", "SSucc %", "Horizon", "interventions"
            );
            let method = format!(
                "{}{}",
                r.config.policy.name(),
                if r.config.filter { "+rail" } else { "" }
            );
            println!(
                "{:<16} {:>8.1} {:>8.2} {:>8.1} {:>9.1} {:>14}",
                method, r.success_rate, r.collision_rate, r.safe_success_rate, r.mean_horizon, r.interventions
            );
            if let Some(t) = r.filter_step_us_median {
                println!(
                    "filter step (head verification + backup plan), median: {t:.0} us over {} re-plans",
                    r.replans
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Plan {
            scene,
            state,
            reference,
            goal,
            dt,
            plan_steps,
            accel_bound,
        } => {
            let cfg = rail_plan::arm::ArmPlannerConfig {
                dt,
                plan_steps,
                accel_bound,
                warm_start: false,
                ..Default::default()
            };
            match plan_cmd::run(&scene, &state, reference.as_deref(), goal.as_deref(), cfg) {
                Ok(out) => {
                    println!("{out}");
                    Ok(ExitCode::SUCCESS)
                }
                Err(e) => Err(e.to_string()),
            }
        }
        Cmd::Bench {
            what: BenchWhat::Plan { cases, seed },
        } => {
            let (_, text) = arm_cmd::bench(cases, seed);
            println!("{text}");
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Arm {
            cmd:
                ArmCmd::Eval {
                    scenes,
                    seed,
                    policy,
                    filter,
                    max_steps,
                    k_centres,
                    out,
                    force,
                },
        } => {
            let k_centres = arm_cmd::parse_k_centres(&k_centres)?;
            if let Some(out) = &out {
                output::check_out_file("out", out, force)?;
            }
            let policy = match policy {
                ArmPolicyArg::Straight => rail_arm::ArmPolicyKind::Straight,
                ArmPolicyArg::Backup => rail_arm::ArmPolicyKind::Backup,
            };
            let filter = match filter {
                FilterArg::Rail => rail_arm::FilterKind::Rail,
                FilterArg::None => rail_arm::FilterKind::None,
            };
            let (r, text) =
                arm_cmd::eval(scenes, seed, policy, filter, max_steps, k_centres).map_err(|e| e.to_string())?;
            if let Some(out) = &out {
                let json = serde_json::to_string_pretty(&r).expect("report serialises");
                if let Err(e) = output::write_atomic(out, json.as_bytes()) {
                    return Err(format!("--out {}: {e}", out.display()));
                }
            }
            println!("{text}");
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Verify { scene, plan, verifier } => match verify_cmd::run(&scene, &plan, verifier.config()) {
            Ok(out) => {
                println!("{out}");
                Ok(ExitCode::SUCCESS)
            }
            Err(e) => Err(e.to_string()),
        },
    }
}
