//! The `rail` command line: every subcommand and option (clap), each option documented with
//! its default and range. The commands themselves are in [`crate::commands`].

use crate::limits::{f64_above, f64_in, usize_in};
use clap::{Parser, Subcommand, ValueEnum};
use rail_robot::{OccupancyConfig, VerifierConfig};
use rail_sets::ArcEnclosure;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "rail",
    version,
    about = "Reachability-aided imitation learning: certify robot plans in continuous time"
)]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ArcArg {
    /// Second-order polynomial enclosure (tighter; default)
    Taylor,
    /// The paper's Lemma 1 rectangle (corrected)
    Rectangle,
}

#[derive(clap::Args, Clone, Copy)]
pub struct VerifierArgs {
    /// Time partitions per knot interval (Cor. 4), 1..=32
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=MAX_PARTITIONS))]
    pub partitions: u32,
    /// Bisections of a partition in possible conflict (adaptive, up to partitions * 2^refine), 0..=6
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(0..=MAX_REFINE))]
    pub refine: u32,
    /// Enclosure of (cos q, sin q) over an arc
    #[arg(long, value_enum, default_value_t = ArcArg::Taylor)]
    pub arc: ArcArg,
}

impl VerifierArgs {
    pub fn config(&self) -> VerifierConfig {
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
pub const MAX_PARTITIONS: i64 = 32;
pub const MAX_REFINE: i64 = 6;

#[derive(Subcommand)]
pub enum BenchWhat {
    /// ARMTD backup plan time (Panda, 10 boxes near the arm, moving, one thread)
    Plan(BenchPlanArgs),
    /// Head-plan verification time (target: under 1 ms)
    Verify(BenchVerifyArgs),
    /// Inference time of a learned policy: one plan (action chunk) per DDIM step count
    Policy(BenchPolicyArgs),
}

#[derive(Clone, Copy, ValueEnum)]
pub enum PolicyArg {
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
pub enum TrainPolicy {
    /// Diffusion Policy (ConditionalUnet1D, DDPM training, DDIM sampling)
    Diffusion,
    /// Classifier-guided diffusion: a safety classifier over a trained Diffusion Policy (`--base DIR`)
    Guided,
    /// ACT (state-only CVAE transformer)
    Act,
}

impl TrainPolicy {
    pub fn name(self) -> &'static str {
        match self {
            TrainPolicy::Diffusion => "diffusion",
            TrainPolicy::Guided => "guided",
            TrainPolicy::Act => "act",
        }
    }
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
pub enum FilterArg {
    /// The policy's head plans are executed as proposed
    None,
    /// The RAIL filter certifies each head plan or falls back to the backup plan
    Rail,
}

#[derive(Subcommand)]
pub enum MazeCmd {
    /// Figures (SVG): one episode with its plans, head plans and backup plans (paper Fig. 4
    /// left), and where the filter intervened over many episodes (Fig. 4 right)
    Plot(MazePlotArgs),
    /// Evaluate a policy with or without the RAIL filter (paper Table I metrics)
    Eval(MazeEvalArgs),
}

#[derive(Subcommand)]
pub enum DataCmd {
    /// PointMaze demonstrations of the D4RL waypoint expert, as a LeRobotDataset v3.0
    Maze(DataMazeArgs),
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
pub enum ArmPolicyArg {
    /// Straight line in joint space to the goal, ignoring the boxes
    Straight,
    /// The ARMTD backup planner alone, towards the goal
    Backup,
}

#[derive(Subcommand)]
pub enum ArmCmd {
    /// The Panda reaching random goals among random boxes, with or without the RAIL filter
    Eval(ArmEvalArgs),
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Train a policy on a LeRobotDataset (as written by `rail data`)
    Train(TrainCmdArgs),
    /// Make datasets
    #[command(subcommand)]
    Data(DataCmd),
    /// PointMaze experiments
    #[command(subcommand)]
    Maze(MazeCmd),
    /// Audit the verifier: random acceleration-bounded trajectories and boxes, judged by
    /// dense-time exact geometry; reports unsound certificates (must be 0) and tightness
    Audit(AuditArgs),
    /// Benchmarks (medians; never part of the tests)
    #[command(subcommand)]
    Bench(BenchWhat),
    /// ARMTD backup plans for arm states (JSON, or a JSON array of states); prints JSON.
    /// Every plan found is certified by the verifier of `rail verify`
    Plan(PlanArgs),
    /// Arm experiments
    #[command(subcommand)]
    Arm(ArmCmd),
    /// Verify a head plan (or a JSON array of plans) against a scene; prints JSON
    Verify(VerifyArgs),
    /// The Panda can pick-and-place among clutter in MuJoCo: the demonstrator's dataset, the
    /// unfiltered evaluation (needs a build with --features mujoco)
    #[command(subcommand)]
    Pickplace(crate::pickplace::PickplaceCmd),
    /// Write a rail Diffusion Policy checkpoint in LeRobot's layout (>= 0.4: config.json,
    /// model.safetensors, the processors' normaliser statistics), for LeRobot's own tools
    Export(ExportArgs),
}

#[derive(clap::Args)]
pub struct ExportArgs {
    /// A Diffusion Policy checkpoint directory (`rail train --policy diffusion`)
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// How many of the last observation values are LeRobot's observation.environment_state
    /// (the rest are observation.state); rail's maze: 2 (the goal). At least 1: LeRobot's
    /// Diffusion Policy needs an environment state or an image
    #[arg(long, value_parser = usize_in(1, 1_000_000))]
    pub environment_state_dim: usize,
    /// Output directory (must not exist, or be empty)
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct BenchPlanArgs {
    /// Planning problems (one scene each), 1..=100000
    #[arg(long, default_value_t = 100, value_parser = usize_in(1, 100_000))]
    pub cases: usize,
    /// Seed of the scenes (any u64)
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also write the cases (state, reference, boxes, rail's time on each) as JSON here, for
    /// timing another implementation on the same problems (scripts/bench-peer-zonopy.py)
    #[arg(long)]
    pub cases_out: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct BenchVerifyArgs {
    /// Timed verifications per configuration, 1..=1000000
    #[arg(long, default_value_t = 200, value_parser = usize_in(1, 1_000_000))]
    pub iters: usize,
    /// Seed of the benchmark problem (any u64)
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Uniform partition counts to time (no refinement), comma separated, each 1..=32
    #[arg(long, value_delimiter = ',', default_value = "1,2,4", value_parser = usize_in(1, MAX_PARTITIONS as u64))]
    pub partitions: Vec<usize>,
    /// Also time 1 partition with this many adaptive bisections (the default verifier), 0..=6
    #[arg(long, default_value_t = 3, value_parser = usize_in(0, MAX_REFINE as u64))]
    pub refine: usize,
}

#[derive(clap::Args)]
pub struct BenchPolicyArgs {
    /// Checkpoint directory (`rail train --out`)
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// DDIM step counts to time, comma separated, each 1..=num_train_timesteps (100)
    #[arg(long, value_delimiter = ',', default_value = "10,100", value_parser = usize_in(1, 1000))]
    pub steps: Vec<usize>,
    /// Timed plans per step count, 1..=100000
    #[arg(long, default_value_t = 20, value_parser = usize_in(1, 100_000))]
    pub iters: usize,
}

#[derive(clap::Args)]
pub struct MazePlotArgs {
    /// u | medium | large | a layout file (# wall, O free, G goal)
    #[arg(long, default_value = "medium")]
    pub maze: String,
    /// The policy that proposes plans
    #[arg(long, value_enum, default_value_t = PolicyArg::Expert)]
    pub policy: PolicyArg,
    /// Run the RAIL filter or not
    #[arg(long, value_enum, default_value_t = FilterArg::Rail)]
    pub filter: FilterArg,
    /// Seed of the episodes (any u64)
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Which episode to draw, 0..=1000000
    #[arg(long, default_value_t = 0, value_parser = usize_in(0, 1_000_000))]
    pub episode: usize,
    /// Episodes for the intervention heatmap (0: no heatmap), 0..=100000
    #[arg(long, default_value_t = 100, value_parser = usize_in(0, 100_000))]
    pub heatmap_episodes: usize,
    /// Gaussian action noise of the expert (--policy expert only), 0..=100
    #[arg(long, default_value_t = 0.5, value_parser = f64_in(0.0, 100.0))]
    pub noise: f64,
    /// Output directory (created if missing)
    #[arg(long, default_value = "figures")]
    pub out_dir: PathBuf,
    /// Checkpoint directory of a learned policy (`rail train --out`)
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct MazeEvalArgs {
    /// u | medium | large | a layout file (# wall, O free, G goal)
    #[arg(long, default_value = "medium")]
    pub maze: String,
    /// The policy that proposes plans
    #[arg(long, value_enum, default_value_t = PolicyArg::Expert)]
    pub policy: PolicyArg,
    /// Run the RAIL filter or not
    #[arg(long, value_enum, default_value_t = FilterArg::Rail)]
    pub filter: FilterArg,
    /// Episodes, 1..=1000000
    #[arg(long, default_value_t = 100, value_parser = usize_in(1, 1_000_000))]
    pub episodes: usize,
    /// Seed of the episodes (any u64)
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Gaussian action noise of the expert (D4RL: 0.5; --policy expert only), 0..=100
    #[arg(long, default_value_t = 0.5, value_parser = f64_in(0.0, 100.0))]
    pub noise: f64,
    /// Step limit per episode, 1..=1000000 [default: the RAIL paper's, U 300, medium 1000, large 2000; D4RL's: 300, 600, 800]
    #[arg(long, value_parser = usize_in(1, 1_000_000))]
    pub max_steps: Option<usize>,
    /// Success within this distance of the goal (m; the paper's evaluation: 0.2), in (0, 100]
    #[arg(long, default_value_t = 0.2, value_parser = f64_above(0.0, 100.0))]
    pub success_radius: f64,
    /// Runtime wall margin (m) of the safety specification, 0..=10 [default: 0.1]
    #[arg(long, value_parser = f64_in(0.0, 10.0))]
    pub wall_margin: Option<f64>,
    /// Runtime speed limit (m/s) of the safety specification, in (0, 1000] [default: 5]
    #[arg(long, value_parser = f64_above(0.0, 1000.0))]
    pub speed_limit: Option<f64>,
    /// Write the JSON report (with per-episode records) here; an existing file needs --force
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing --out file
    #[arg(long)]
    pub force: bool,
    /// Checkpoint directory of a learned policy (`rail train --out`; diffusion, guided, act only)
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// DDIM steps of a diffusion or guided policy, 1..=num_train_timesteps [default: the checkpoint's]
    #[arg(long, value_parser = usize_in(1, 1000))]
    pub inference_steps: Option<usize>,
    /// Guidance scale s of a guided policy, 0..=1000 [default: the checkpoint's]
    #[arg(long, value_parser = f64_in(0.0, 1000.0))]
    pub guidance_scale: Option<f64>,
    /// Certified resampling: when the filter refuses a plan, draw up to K more from the policy
    /// and run the first that certifies before the backup (diffusion and guided sample them;
    /// ACT decodes latents drawn from its CVAE prior), 0..=256
    #[arg(long, default_value_t = 0, value_parser = usize_in(0, 256))]
    pub resample: usize,
    /// Run the filter on its own thread beside the ball, paced in real time (paper Sec. VII):
    /// an answer late for its head lets the backup plan continue. Episodes run one after
    /// another. Needs --filter rail
    #[arg(long)]
    pub realtime: bool,
    /// With --realtime: this many times faster than real time (a tighter deadline), in (0, 1000]
    #[arg(long, default_value_t = 1.0, value_parser = f64_above(0.0, 1000.0))]
    pub time_scale: f64,
    /// The walls: `stop` (they stop the ball, as D4RL's MuJoCo maze; rail_env::walls) or
    /// `pass` (they only count as contact, the ball goes through: the kinematic maze of rail
    /// before 2026-12)
    #[arg(long, value_enum, default_value_t = WallsArg::Stop)]
    pub walls: WallsArg,
    /// What the filter's backup plans aim for: `path` (the map's shortest path to the goal, so
    /// the ball makes progress while the filter intervenes) or `track` (the rest of the
    /// policy's plan, the paper's choice; it stalls where that plan runs into a wall). Every
    /// backup plan is certified and ends at rest either way
    #[arg(long, value_enum, default_value_t = BackupArg::Path)]
    pub backup: BackupArg,
    /// Actions executed per re-plan (T_a; the head plan the filter certifies), 1..=the plan's
    /// length [default: a learned policy's n_action_steps, else 16]
    #[arg(long, value_parser = usize_in(1, 1000))]
    pub action_steps: Option<usize>,
}

/// `--backup`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BackupArg {
    Path,
    Track,
}

impl From<BackupArg> for rail_maze::BackupObjective {
    fn from(b: BackupArg) -> Self {
        match b {
            BackupArg::Path => rail_maze::BackupObjective::Path,
            BackupArg::Track => rail_maze::BackupObjective::Track,
        }
    }
}

/// `--walls`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum WallsArg {
    Pass,
    Stop,
}

impl From<WallsArg> for rail_env::Walls {
    fn from(w: WallsArg) -> Self {
        match w {
            WallsArg::Pass => rail_env::Walls::Pass,
            WallsArg::Stop => rail_env::Walls::Stop,
        }
    }
}

#[derive(clap::Args)]
pub struct DataMazeArgs {
    /// u | medium | large | a layout file
    #[arg(long, default_value = "medium")]
    pub maze: String,
    /// Simulation steps of the long run (100 Hz; one frame each, streamed to disk at about
    /// 70 bytes a frame), 1..=1000000000 and what the disk holds
    #[arg(long, default_value_t = 100_000, value_parser = usize_in(1, 1_000_000_000))]
    pub steps: usize,
    /// Seed of the demonstrations (any u64)
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Gaussian action noise of the expert (D4RL: 0.5), 0..=100
    #[arg(long, default_value_t = 0.5, value_parser = f64_in(0.0, 100.0))]
    pub noise: f64,
    /// Output directory (must not exist, or be empty)
    #[arg(long)]
    pub out: PathBuf,
    /// The walls during the demonstrations: `stop` (they stop the ball, as in D4RL's MuJoCo
    /// maze) or `pass` (the ball goes through, contact counted only)
    #[arg(long, value_enum, default_value_t = WallsArg::Stop)]
    pub walls: WallsArg,
    /// The action each frame records: `executed` (the expert's action, noise included, as
    /// D4RL records it) or `intended` (what the expert meant before its noise: the noise still
    /// widens the states seen, the labels are the controller's; DART-style noise injection)
    #[arg(long, value_enum, default_value_t = LabelsArg::Executed)]
    pub labels: LabelsArg,
}

/// `--labels` of `rail data maze`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LabelsArg {
    Executed,
    Intended,
}

#[derive(clap::Args)]
pub struct ArmEvalArgs {
    /// Scenes (one episode each), 1..=100000
    #[arg(long, default_value_t = 100, value_parser = usize_in(1, 100_000))]
    pub scenes: usize,
    /// Seed of the scenes (any u64)
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_enum, default_value_t = ArmPolicyArg::Straight)]
    pub policy: ArmPolicyArg,
    #[arg(long, value_enum, default_value_t = FilterArg::Rail)]
    pub filter: FilterArg,
    /// Control steps per episode (0.05 s each), 1..=100000
    #[arg(long, default_value_t = 400, value_parser = usize_in(1, 100_000))]
    pub max_steps: usize,
    /// Where the backup planner centres K on the way from stopping (0) to the policy's
    /// reference (1), tried in order, each in [0, 1]; "none": the fastest stop only
    #[arg(long, default_value = "1,0.3")]
    pub k_centres: String,
    /// Write the JSON report (with per-episode records) here; an existing file needs --force
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing --out file
    #[arg(long)]
    pub force: bool,
    /// Run the filter on its own thread beside the arm, paced in real time (paper Sec. VII):
    /// while a head runs the next plan is filtered; an answer late for its head lets the
    /// backup plan continue. Scenes run one after another. Needs --filter rail
    #[arg(long)]
    pub realtime: bool,
    /// With --realtime: this many times faster than real time (a tighter deadline), in (0, 1000]
    #[arg(long, default_value_t = 1.0, value_parser = f64_above(0.0, 1000.0))]
    pub time_scale: f64,
}

#[derive(clap::Args)]
pub struct TrainCmdArgs {
    /// The policy to train
    #[arg(long, value_enum, default_value_t = TrainPolicy::Diffusion)]
    pub policy: TrainPolicy,
    #[command(flatten)]
    pub args: crate::train::TrainArgs,
    #[command(flatten)]
    pub guided: crate::train_guided::GuidedArgs,
}

#[derive(clap::Args)]
pub struct AuditArgs {
    /// Random cases, 1..=10000000
    #[arg(long, default_value_t = 2000, value_parser = usize_in(1, 10_000_000))]
    pub cases: usize,
    /// Seed of the campaign (any u64)
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Uniform partition counts to compare (no refinement), comma separated, each 1..=32
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8", value_parser = usize_in(1, MAX_PARTITIONS as u64))]
    pub partitions: Vec<usize>,
    /// Also run 1 partition with this many adaptive bisections (the default verifier), 0..=6
    #[arg(long, default_value_t = 3, value_parser = usize_in(0, MAX_REFINE as u64))]
    pub refine: usize,
    /// Enclosure of (cos q, sin q) over an arc
    #[arg(long, value_enum, default_value_t = ArcArg::Taylor)]
    pub arc: ArcArg,
    /// Write the JSON report here; an existing file needs --force
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing --out file
    #[arg(long)]
    pub force: bool,
}

#[derive(clap::Args)]
pub struct PlanArgs {
    /// Scene JSON (as for `rail verify`)
    #[arg(long)]
    pub scene: PathBuf,
    /// State JSON: {"q": [...], "qd": [...]} or an array of such states
    #[arg(long)]
    pub state: PathBuf,
    /// The policy's plan (verify's plan schema): the backup's configuration at t_p is drawn
    /// to this plan's at the same time. One plan, or an array with one per state
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Goal JSON {"q": [...]}, used when there is no --reference
    #[arg(long)]
    pub goal: Option<PathBuf>,
    /// Knot spacing of the plan (s), in (0, 10]
    #[arg(long, default_value_t = 0.05, value_parser = f64_above(0.0, 10.0))]
    pub dt: f64,
    /// Steps of the planning phase (t_p = plan-steps * dt), 1..=1000
    #[arg(long, default_value_t = 16, value_parser = usize_in(1, 1000))]
    pub plan_steps: usize,
    /// Acceleration bound per joint, comma separated [default: the robot's limits; required for URDF robots]
    #[arg(long, value_delimiter = ',')]
    pub accel_bound: Option<Vec<f64>>,
}

#[derive(clap::Args)]
pub struct VerifyArgs {
    /// Scene JSON: robot, optional base pose, box obstacles
    #[arg(long)]
    pub scene: PathBuf,
    /// Plan JSON: {dt, q, qd, accel_bound?} or an array of such plans
    #[arg(long)]
    pub plan: PathBuf,
    #[command(flatten)]
    pub verifier: VerifierArgs,
}
