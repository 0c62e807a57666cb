//! `rail pickplace data|eval`: the Panda can pick-and-place task among clutter in MuJoCo
//! (library: `rail-pickplace`). Needs the cargo feature `mujoco`; a build without it parses the
//! commands and exits 2 saying how to build with it.

use crate::limits::usize_in;
use std::path::PathBuf;
use std::process::ExitCode;

/// How to get a build that runs these commands.
pub const BUILD_HINT: &str = "this rail was built without MuJoCo: run scripts/setup-mujoco.sh, then \
     MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo build --release -p rail-cli --features mujoco";

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PickplacePolicy {
    /// The scripted demonstrator (open loop, replayed through the runner)
    Expert,
    /// A Diffusion Policy checkpoint (`rail train --policy diffusion`)
    Diffusion,
    /// An ACT checkpoint (`rail train --policy act`)
    Act,
}

/// What decides which actions of each proposal run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PickplaceFilter {
    /// No filter: the first T_a actions of every proposal
    #[value(name = "none")]
    NoFilter,
    /// The RAIL filter (rail-pickplace's safety model: certified heads, ARMTD backups, the
    /// measured tracking buffer); a plan whose gripper may push the free can must leave it room
    Rail,
    /// The RAIL filter with the paper's rule for the free can: the gripper-can pair is ignored,
    /// and so is where a pushed can goes
    #[value(name = "rail-paper")]
    RailPaper,
}

#[derive(Clone, Debug, clap::Subcommand)]
pub enum PickplaceCmd {
    /// The scripted demonstrator's safe, successful episodes as a LeRobotDataset v3.0 (20 fps):
    /// observation.state (76), observation.joints (14), action (8)
    Data {
        /// Episodes to keep, 1..=100000
        #[arg(long, default_value_t = 200, value_parser = usize_in(1, 100_000))]
        episodes: usize,
        /// Seed of the episodes' layouts (any u64)
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory (must not exist, or be empty)
        #[arg(long)]
        out: PathBuf,
    },
    /// Evaluate a policy (unfiltered, or `--filter rail`): Succ %, Col %, SSucc %, Horizon, records
    Eval {
        #[arg(long, value_enum, default_value_t = PickplacePolicy::Expert)]
        policy: PickplacePolicy,
        /// Checkpoint directory (diffusion, act)
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Episodes, 1..=100000
        #[arg(long, default_value_t = 50, value_parser = usize_in(1, 100_000))]
        episodes: usize,
        /// Seed of the episodes' layouts and the policy's sampling (any u64; the dataset's seed
        /// gives its layouts)
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// T_a: actions of each proposal executed before re-planning (default: the policy's own),
        /// 1..=1024 and at most the chunk
        #[arg(long, value_parser = usize_in(1, 1024))]
        action_steps: Option<usize>,
        /// Step limit per episode (robosuite: 1000), 1..=100000
        #[arg(long, default_value_t = 1000, value_parser = usize_in(1, 100_000))]
        max_steps: usize,
        /// DDIM steps of a diffusion policy (default: the checkpoint's), 1..=1000
        #[arg(long, value_parser = usize_in(1, 1000))]
        inference_steps: Option<usize>,
        /// Worker threads (default: all cores; the result does not depend on it), 1..=1024
        #[arg(long, value_parser = usize_in(1, 1024))]
        threads: Option<usize>,
        /// Safety filter between the policy and the robot
        #[arg(long, value_enum, default_value_t = PickplaceFilter::NoFilter)]
        filter: PickplaceFilter,
        /// Report file (JSON: settings, figures, every episode's record)
        #[arg(long)]
        out: PathBuf,
        /// Overwrite --out
        #[arg(long)]
        force: bool,
        /// Also write a picture of episode 0 (SVG: top and side views, the grip site's and the
        /// can's paths, steps in violation)
        #[arg(long)]
        svg: Option<PathBuf>,
        /// Run the filter on its own thread beside the policy, paced in real time (paper Sec.
        /// VII): while a head runs, the next plan is proposed and filtered; an answer late for
        /// its head lets the backup plan continue. Needs --filter rail or rail-paper
        #[arg(long)]
        realtime: bool,
        /// With --realtime: this many times faster than real time (a tighter deadline), in (0, 1000]
        #[arg(long, default_value_t = 1.0, value_parser = crate::limits::f64_above(0.0, 1000.0))]
        time_scale: f64,
        /// Certified resampling: when the filter refuses a plan, draw up to K more from the policy
        /// (one batched run: diffusion samples, or ACT's decoder at latents drawn from its CVAE
        /// prior) and run the first that certifies before the backup (--filter rail or
        /// rail-paper), 0..=256
        #[arg(long, default_value_t = 0, value_parser = usize_in(0, 256))]
        resample: usize,
        /// Bring every proposal of a learned policy onto the controller's target over its first
        /// N actions (the offset fading out), unfiltered and filtered alike: a chunk that jumps
        /// from where the arm is asks for accelerations the arm filter refuses. 0 runs the chunks
        /// as the policy made them (the paper's way); 0..=256, at most the chunk length
        /// [default: 8 for diffusion and act, 0 for the expert]
        #[arg(long, value_parser = usize_in(0, 256))]
        blend: Option<usize>,
    },
}

/// `--blend` of a learned policy when not given (the rows of the README's tables with "blend 8").
#[cfg(feature = "mujoco")]
const DEFAULT_BLEND: usize = 8;

/// Runs one command; an `Err` is bad input (exit code 2).
#[cfg(not(feature = "mujoco"))]
pub fn run(_: PickplaceCmd) -> Result<ExitCode, String> {
    Err(BUILD_HINT.to_string())
}

#[cfg(feature = "mujoco")]
pub fn run(cmd: PickplaceCmd) -> Result<ExitCode, String> {
    match cmd {
        PickplaceCmd::Data { episodes, seed, out } => data(episodes, seed, out),
        PickplaceCmd::Eval {
            policy,
            checkpoint,
            episodes,
            seed,
            action_steps,
            max_steps,
            inference_steps,
            threads,
            filter,
            out,
            force,
            svg,
            realtime,
            time_scale,
            resample,
            blend,
        } => {
            if blend.is_some_and(|b| b > 0) && policy == PickplacePolicy::Expert {
                return Err(
                    "--blend applies to --policy diffusion or act (the expert re-joins its demonstration itself)"
                        .into(),
                );
            }
            let blend = blend.unwrap_or(if policy == PickplacePolicy::Expert {
                0
            } else {
                DEFAULT_BLEND
            });
            if resample > 0 && filter == PickplaceFilter::NoFilter {
                return Err(
                    "--resample needs --filter rail or rail-paper (it draws plans when the filter refuses one)".into(),
                );
            }
            if resample > 0 && policy == PickplacePolicy::Expert {
                return Err("--resample applies to --policy diffusion or act (the expert has one plan)".into());
            }
            if realtime && filter == PickplaceFilter::NoFilter {
                return Err(
                    "--realtime needs --filter rail or rail-paper (it runs the filter beside the policy)".into(),
                );
            }
            if !realtime && time_scale != 1.0 {
                return Err("--time-scale applies only with --realtime".into());
            }
            if realtime && svg.is_some() {
                return Err("--svg does not apply with --realtime (a real-time episode depends on timing and is not run again for the picture)".into());
            }
            crate::output::check_out_file("out", &out, force)?;
            if let Some(svg) = &svg {
                crate::output::check_out_file("svg", svg, force)?;
            }
            let policy: Box<dyn rail_pickplace::eval::Policy> = match (policy, &checkpoint) {
                (PickplacePolicy::Expert, None) => {
                    if inference_steps.is_some() {
                        return Err("--inference-steps does not apply to --policy expert".into());
                    }
                    Box::new(rail_pickplace::policies::ExpertPolicy)
                }
                (PickplacePolicy::Expert, Some(_)) => {
                    return Err("--checkpoint does not apply to --policy expert".into())
                }
                (p, None) => return Err(format!("--policy {p:?}: --checkpoint is required").to_lowercase()),
                (p, Some(dir)) => {
                    let want = if p == PickplacePolicy::Act { "act" } else { "diffusion" };
                    if want == "act" && inference_steps.is_some() {
                        return Err("--inference-steps does not apply to --policy act".into());
                    }
                    let lp = rail_pickplace::policies::LearnedPolicy::load(dir, inference_steps)
                        .map_err(|e| e.to_string())?;
                    if rail_policy::ChunkPolicy::kind(lp.inner()) != want {
                        return Err(format!(
                            "--checkpoint {}: a {} policy, not {want}",
                            dir.display(),
                            rail_policy::ChunkPolicy::kind(lp.inner())
                        ));
                    }
                    if resample > 0 && !rail_policy::ChunkPolicy::can_draw(lp.inner()) {
                        return Err(format!(
                            "--resample: the policy in {} cannot draw other plans (an ACT trained without its VAE)",
                            dir.display()
                        ));
                    }
                    Box::new(lp)
                }
            };
            let t_a = action_steps.unwrap_or_else(|| policy.default_action_steps());
            if t_a > policy.chunk_len() {
                return Err(format!(
                    "--action-steps {t_a}: more than the policy's chunk of {}",
                    policy.chunk_len()
                ));
            }
            if blend > policy.chunk_len() {
                return Err(format!(
                    "--blend {blend}: more than the policy's chunk of {}",
                    policy.chunk_len()
                ));
            }
            let cfg = rail_pickplace::eval::EpisodeConfig {
                action_steps: t_a,
                max_steps,
                record_frames: false,
                resample,
                blend_steps: blend,
            };
            eval(
                policy.as_ref(),
                episodes,
                seed,
                &cfg,
                threads,
                filter,
                &out,
                svg.as_deref(),
                realtime.then_some(time_scale),
            )
        }
    }
}

#[cfg(feature = "mujoco")]
fn data(episodes: usize, seed: u64, out: PathBuf) -> Result<ExitCode, String> {
    // About 270 frames of 98 float32 (and the index columns) per episode.
    crate::limits::check_disk(&format!("--episodes {episodes}"), &out, 150e3 * episodes as f64)?;
    crate::output::check_out_dir(
        "out",
        out.parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(std::path::Path::new(".")),
    )?;
    let pb = crate::progress::Progress::new("demonstrating", "episodes", episodes as u64);
    let t0 = std::time::Instant::now();
    let r = rail_pickplace::data::write_dataset(&out, episodes, seed, |kept, tried| {
        pb.set_message(format!("{tried} candidates"));
        pb.set_position(kept as u64);
    });
    pb.finish();
    match r {
        Ok(s) => {
            println!(
                "wrote {} episodes, {} frames to {} (LeRobotDataset v3.0, 20 fps) in {:.1} s; {} of {} candidates skipped (not safe and successful)",
                s.episodes,
                s.frames,
                out.display(),
                t0.elapsed().as_secs_f64(),
                s.skipped.len(),
                s.candidates
            );
            Ok(ExitCode::SUCCESS)
        }
        Err(rail_pickplace::data::DataError::TooFew { kept, wanted, tried }) => {
            eprintln!("error: only {kept} of {wanted} episodes were safe and successful after {tried} candidates; nothing was written");
            Ok(ExitCode::from(1))
        }
        Err(e) => Err(e.to_string()),
    }
}

#[cfg(feature = "mujoco")]
#[allow(clippy::too_many_arguments)]
fn eval(
    policy: &dyn rail_pickplace::eval::Policy,
    episodes: usize,
    seed: u64,
    cfg: &rail_pickplace::eval::EpisodeConfig,
    threads: Option<usize>,
    filter: PickplaceFilter,
    out: &std::path::Path,
    svg: Option<&std::path::Path>,
    realtime: Option<f64>,
) -> Result<ExitCode, String> {
    use rail_pickplace::eval::{evaluate, run_episode, EvalError, Executor, Unfiltered, World};
    let unfiltered = |_: &World| -> Result<Box<dyn Executor>, EvalError> { Ok(Box::new(Unfiltered)) };
    let rail = |w: &World| -> Result<Box<dyn Executor>, EvalError> {
        Ok(Box::new(rail_pickplace::filtered::RailExecutor::new(w)))
    };
    let rail_paper = |w: &World| -> Result<Box<dyn Executor>, EvalError> {
        Ok(Box::new(rail_pickplace::filtered::RailExecutor::with_push_rule(
            w,
            rail_pickplace::safety::PushRule::Ignored,
        )))
    };
    /// What chooses the executed actions in each episode's world.
    type MakeExecutor = dyn Fn(&World) -> Result<Box<dyn Executor>, EvalError> + Sync;
    let make: &MakeExecutor = match filter {
        PickplaceFilter::NoFilter => &unfiltered,
        PickplaceFilter::Rail => &rail,
        PickplaceFilter::RailPaper => &rail_paper,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| format!("--threads: {e}"))?;
    let period = realtime.map(|scale| rail_pickplace::realtime::REAL_PERIOD.div_f64(scale));
    let pb = crate::progress::Progress::new("pickplace eval", "episodes", episodes as u64);
    let done = || pb.inc(1);
    let report = pool
        .install(|| match period {
            None => evaluate(policy, make, episodes, seed, cfg, Some(&done)),
            Some(period) => {
                let push = match filter {
                    PickplaceFilter::RailPaper => rail_pickplace::safety::PushRule::Ignored,
                    _ => rail_pickplace::safety::PushRule::Certified,
                };
                rail_pickplace::realtime::evaluate_realtime(policy, push, episodes, seed, cfg, period, Some(&done))
            }
        })
        .map_err(|e| e.to_string())?;
    pb.finish();
    let json = serde_json::to_string_pretty(&report).expect("the report serialises");
    crate::output::write_atomic(out, json.as_bytes()).map_err(|e| format!("--out {}: {e}", out.display()))?;
    let s = &report.summary;
    println!(
        "{}{} (T_p {}, T_a {}), {} episodes, seed {}: Succ {:.1} %, Col {:.2} %, SSucc {:.1} %, Horizon {:.1}; {:.2} s per episode, {:.1} s on {} threads; report in {}",
        report.policy,
        match filter {
            PickplaceFilter::NoFilter => "",
            PickplaceFilter::Rail => " + RAIL",
            PickplaceFilter::RailPaper => " + RAIL (paper's can rule)",
        },
        report.chunk_len,
        cfg.action_steps,
        s.episodes,
        seed,
        s.success_pct,
        s.collision_pct,
        s.safe_success_pct,
        s.horizon,
        s.seconds_per_episode,
        report.wall_seconds,
        report.threads,
        out.display()
    );
    // The filter's time per plan, beside what a head gives it (T_a x 50 ms).
    if let (None, Some((median, p99, max, n))) = (realtime, rail_pickplace::filtered::latency_ms(&report)) {
        println!(
            "filter latency per plan: median {median:.2} ms, p99 {p99:.2} ms, max {max:.2} ms over {n} plans (a head runs {} ms)",
            cfg.action_steps * 50
        );
    }
    if cfg.resample > 0 {
        let heads: u64 = report
            .episodes
            .iter()
            .filter_map(|e| e.executor.get("resampled_heads").and_then(|v| v.as_u64()))
            .sum();
        let draws = rail_pickplace::filtered::executor_values(&report, "draw_us");
        let median = draws.get(draws.len() / 2).map_or(0.0, |&v| v as f64 / 1e3);
        println!(
            "certified resampling (K = {}): {heads} heads ran from drawn plans; {} draws, median {median:.1} ms each",
            cfg.resample,
            draws.len()
        );
    }
    if let Some(rt) = rail_pickplace::realtime::realtime_summary(&report) {
        println!(
            "real time ({:.1} ms per control step, a head {:.0} ms): policy + filter answered in median {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} plans (the paper: 420 +- 50 ms per plan); heads in time {}, late {} (the backup plan ran), decided again as the world changed {}",
            rt.period_ms,
            rt.period_ms * cfg.action_steps as f64,
            rt.answer_median_ms,
            rt.answer_p99_ms,
            rt.answer_max_ms,
            rt.answers,
            rt.on_time,
            rt.late,
            rt.resynced
        );
    }
    if let Some(svg) = svg {
        // Episode 0 again, recorded (the same run: each episode depends on its seed alone).
        let mut world =
            rail_pickplace::eval::World::new(rail_pickplace::data::episode_seed(seed, 0)).map_err(|e| e.to_string())?;
        let rec_cfg = rail_pickplace::eval::EpisodeConfig {
            record_frames: true,
            ..cfg.clone()
        };
        let mut ex = make(&world).map_err(|e| e.to_string())?;
        let r = run_episode(&mut world, policy, ex.as_mut(), &rec_cfg, 0).map_err(|e| e.to_string())?;
        let text = rail_pickplace::eval::episode_svg(&world, &r, &report.policy);
        crate::output::write_atomic(svg, text.as_bytes()).map_err(|e| format!("--svg {}: {e}", svg.display()))?;
        println!("picture of episode 0 in {}", svg.display());
    }
    Ok(ExitCode::SUCCESS)
}
