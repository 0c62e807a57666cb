//! `rail maze eval|plot`: PointMaze with or without the filter (library: rail-maze).

use super::refuse_unused;
use super::{OrBad, Result};
use crate::cli::{FilterArg, MazeEvalArgs, MazePlotArgs, PolicyArg};
use crate::train::Given;
use crate::{maze, output};
use std::path::PathBuf;
use std::process::ExitCode;

pub fn plot(
    MazePlotArgs {
        maze: name,
        policy,
        filter,
        seed,
        episode,
        heatmap_episodes,
        noise,
        out_dir,
        checkpoint,
    }: MazePlotArgs,
    given: &Given,
) -> Result<ExitCode> {
    let layout = load_layout(&name).or_bad()?;
    refuse_unused_maze(given, policy).or_bad()?;
    let (policy, model) = maze_policy(policy, checkpoint.as_ref(), None, None).or_bad()?;
    output::check_out_dir("out-dir", &out_dir).or_bad()?;
    let spec = rail_env::default_safety_spec();
    let rail_on = filter == FilterArg::Rail;
    let action_steps = resolve_action_steps(None, model.as_deref()).or_bad()?;
    let cfg = maze::EvalConfig {
        noise,
        spec,
        model,
        action_steps,
        ..maze::EvalConfig::new(policy, rail_on, seed)
    };
    let (rec, trace) = maze::trace_episode(&layout, &cfg, episode).or_bad()?;
    let method = format!("{}{}", policy.name(), if rail_on { "+rail" } else { "" });
    let title = format!(
        "{name} maze, {method}, seed {seed}, episode {episode}: {} steps, {} unsafe, {} interventions",
        rec.steps, rec.unsafe_steps, rec.interventions
    );
    let ep_path = out_dir.join(format!("episode-{episode}.svg"));
    if let Err(e) = crate::plot::plot_episode(&layout, spec.wall_margin, &trace, &title, &ep_path) {
        eprintln!("error: {}: {e}", ep_path.display());
        return Ok(ExitCode::from(1));
    }
    println!("wrote {}", ep_path.display());
    if heatmap_episodes > 0 && rail_on {
        let pb = crate::progress::Progress::new("heatmap episodes", "episodes", heatmap_episodes as u64);
        let r = maze::evaluate(&name, &layout, &cfg, heatmap_episodes, Some(&|| pb.inc(1))).or_bad()?;
        pb.finish();
        let hm_path = out_dir.join("interventions.svg");
        let title = format!("{name} maze, {method}: where the filter intervened, {heatmap_episodes} episodes");
        if let Err(e) = crate::plot::plot_intervention_heatmap(&layout, &r.intervened_at, 4, &title, &hm_path) {
            eprintln!("error: {}: {e}", hm_path.display());
            return Ok(ExitCode::from(1));
        }
        println!("wrote {}", hm_path.display());
    }
    Ok(ExitCode::SUCCESS)
}

pub fn eval(
    MazeEvalArgs {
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
        resample,
        realtime,
        time_scale,
        walls,
        backup,
        action_steps,
    }: MazeEvalArgs,
    given: &Given,
) -> Result<ExitCode> {
    let layout = load_layout(&name).or_bad()?;
    refuse_unused_maze(given, policy).or_bad()?;
    if !realtime && time_scale != 1.0 {
        anyhow::bail!("--time-scale applies to --realtime only");
    }
    if realtime && (filter != FilterArg::Rail || resample > 0) {
        anyhow::bail!("--realtime runs the RAIL filter beside the ball: it needs --filter rail and no --resample");
    }
    if given.has("backup") && filter != FilterArg::Rail {
        anyhow::bail!("--backup chooses the RAIL filter's backup plans: it needs --filter rail");
    }
    if resample > 0 && filter != FilterArg::Rail {
        anyhow::bail!("--resample {resample} needs --filter rail (it resamples refused plans)");
    }
    if let Some(out) = &out {
        output::check_out_file("out", out, force).or_bad()?;
    }
    let (policy, model) = maze_policy(policy, checkpoint.as_ref(), inference_steps, guidance_scale).or_bad()?;
    let action_steps = resolve_action_steps(action_steps, model.as_deref()).or_bad()?;
    // Per episode: its record and, per re-plan (every T_a steps), a step time and
    // possibly an intervention point.
    let steps = max_steps.unwrap_or(layout.default_max_steps()) as f64;
    crate::limits::check_memory(
        &format!("--episodes {episodes}"),
        episodes as f64 * (160.0 + 24.0 * steps / action_steps as f64),
    )
    .or_bad()?;
    let mut spec = rail_env::default_safety_spec();
    if let Some(m) = wall_margin {
        spec.wall_margin = m;
    }
    if let Some(v) = speed_limit {
        spec.speed_limit = Some(v);
    }
    let pb = crate::progress::Progress::new("maze eval", "episodes", episodes as u64);
    let cfg = maze::EvalConfig {
        noise,
        max_steps,
        success_radius,
        spec,
        model,
        resample,
        walls: walls.into(),
        backup: backup.into(),
        action_steps,
        ..maze::EvalConfig::new(policy, filter == FilterArg::Rail, seed)
    };
    let (r, rt) = if realtime {
        let (r, rt) =
            maze::evaluate_realtime(&name, &layout, &cfg, episodes, time_scale, Some(&|| pb.inc(1))).or_bad()?;
        (r, Some(rt))
    } else {
        (
            maze::evaluate(&name, &layout, &cfg, episodes, Some(&|| pb.inc(1))).or_bad()?,
            None,
        )
    };
    pb.finish();
    // The report first: a reader that closes stdout early must not cost the file.
    if let Some(out) = &out {
        let json = match &rt {
            Some(rt) => serde_json::to_string_pretty(&serde_json::json!({"report": r, "realtime": rt})),
            None => serde_json::to_string_pretty(&r),
        }
        .expect("report serialises");
        if let Err(e) = output::write_atomic(out, json.as_bytes()) {
            anyhow::bail!("--out {}: {e}", out.display());
        }
    }
    println!(
        "maze {} | {} episodes, seed {} | T_a {} | walls {} | spec: wall margin {} m, speed limit {} | paper Col/SSucc: the RAIL paper's spec (wall contact, 5 m/s)",
        r.maze,
        episodes,
        seed,
        action_steps,
        match walls {
            crate::cli::WallsArg::Pass => "pass (contact counted only)",
            crate::cli::WallsArg::Stop => "stop the ball",
        },
        spec.wall_margin,
        spec.speed_limit.map_or("none".to_string(), |v| format!("{v} m/s"))
    );
    println!(
        "{:<16} {:>8} {:>8} {:>8} {:>9} {:>14} {:>12} {:>14}",
        "method", "Succ %", "Col %", "SSucc %", "Horizon", "interv./ep.", "paper Col %", "paper SSucc %"
    );
    let method = format!(
        "{}{}",
        r.config.policy.name(),
        if r.config.filter { "+rail" } else { "" }
    );
    // The horizon is a mean over successful episodes: none, no number.
    let horizon = if r.mean_horizon.is_finite() {
        format!("{:.1}", r.mean_horizon)
    } else {
        "-".to_string()
    };
    println!(
        "{:<16} {:>8.1} {:>8.2} {:>8.1} {:>9} {:>14.2} {:>12.2} {:>14.1}",
        method,
        r.success_rate,
        r.collision_rate,
        r.safe_success_rate,
        horizon,
        r.interventions_per_episode,
        r.paper_collision_rate,
        r.paper_safe_success_rate
    );
    println!(
        "Col by cause: wall contact (margin {} m) {:.2} %, speed only {:.2} %; paper spec: wall contact {:.2} %, speed only {:.2} %",
        cfg.spec.wall_margin,
        r.collision_rate - r.collision_speed_rate,
        r.collision_speed_rate,
        r.paper_collision_rate - r.paper_collision_speed_rate,
        r.paper_collision_speed_rate
    );
    println!(
        "{} interventions in all; {} of {episodes} episodes started within the success radius ({} m) of the goal (successes at step 0)",
        r.interventions, r.episodes_started_inside, cfg.success_radius
    );
    if let Some(t) = r.filter_step_us_median {
        println!(
            "filter step (head verification + backup plan), median: {t:.0} us over {} re-plans",
            r.replans
        );
    }
    if let Some(rt) = &rt {
        let us = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.0}"));
        println!(
            "real time x{}: the filter on its own thread, one action every {:.2} ms; answer latency (policy + filter) p50/p99 {}/{} us against a deadline of {:.0} us per head; {} answers on time, {} chunks ran the backup plan because the answer was late",
            rt.time_scale,
            rt.deadline_us / action_steps as f64 / 1e3,
            us(rt.latency_us_median),
            us(rt.latency_us_p99),
            rt.deadline_us,
            rt.answers_on_time,
            rt.late
        );
    }
    if resample > 0 {
        println!(
            "certified resampling (K = {resample}): {} plans drawn, a resampled plan ran in {} re-plans; drawing them took {} us (median per re-plan)",
            r.resampled_plans,
            r.resamples_accepted,
            r.resample_us_median.map_or("-".to_string(), |t| format!("{t:.0}"))
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// A built-in maze by name or a layout file; it must have a goal cell.
pub(crate) fn load_layout(name: &str) -> Result<rail_env::MazeLayout> {
    let layout = match rail_env::MazeLayout::by_name(name) {
        Some(l) => l,
        None => {
            let text = std::fs::read_to_string(name).map_err(|e| {
                anyhow::anyhow!("--maze {name}: not u, medium or large, and not a readable layout file ({e})")
            })?;
            rail_env::MazeLayout::parse(&text).map_err(|e| anyhow::anyhow!("--maze {name}: {e}"))?
        }
    };
    if layout.goal_cell().is_none() {
        anyhow::bail!("--maze {name}: the layout has no goal cell 'G'");
    }
    Ok(layout)
}

/// The maze policy for `--policy` (loading the checkpoint of a learned one).
fn maze_policy(
    policy: PolicyArg,
    checkpoint: Option<&PathBuf>,
    inference_steps: Option<usize>,
    guidance_scale: Option<f64>,
) -> Result<(maze::MazePolicy, Option<std::sync::Arc<dyn rail_policy::ChunkPolicy>>)> {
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
) -> Result<std::sync::Arc<dyn rail_policy::ChunkPolicy>> {
    let dir = checkpoint.ok_or_else(|| anyhow::anyhow!("--checkpoint DIR is required for --policy {kind}"))?;
    let (mut p, notes) =
        rail_policy::load_policy_with_notes(dir).map_err(|e| anyhow::anyhow!("--checkpoint {}: {e}", dir.display()))?;
    for n in notes {
        eprintln!("note: --checkpoint {}: {n}", dir.display());
    }
    if p.kind() != kind {
        return Err(anyhow::anyhow!(
            "--checkpoint {}: a {} checkpoint, but --policy {kind}",
            dir.display(),
            p.kind()
        ));
    }
    if p.obs_dim() != 6 || p.action_dim() != 2 {
        return Err(anyhow::anyhow!(
            "--checkpoint {}: observation/action sizes {}/{} do not fit PointMaze (6/2)",
            dir.display(),
            p.obs_dim(),
            p.action_dim()
        ));
    }
    if let Some(n) = inference_steps {
        p.set_num_inference_steps(n)
            .map_err(|e| anyhow::anyhow!("--inference-steps: {e}"))?;
    }
    if let Some(s) = guidance_scale {
        p.set_guidance_scale(s)
            .map_err(|e| anyhow::anyhow!("--guidance-scale: {e}"))?;
    }
    Ok(std::sync::Arc::from(p))
}

/// T_a: `--action-steps` if given, else a learned policy's `n_action_steps`, else the maze's
/// default; at most the policy's plan length.
fn resolve_action_steps(given: Option<usize>, model: Option<&dyn rail_policy::ChunkPolicy>) -> Result<usize> {
    let (t_a, max, what) = match model {
        Some(p) => (
            given.unwrap_or(p.n_action_steps()),
            p.chunk_len(),
            "the checkpoint's chunk",
        ),
        None => (
            given.unwrap_or(maze::ACTION_HORIZON),
            maze::PREDICTION_HORIZON,
            "the plan",
        ),
    };
    if t_a == 0 || t_a > max {
        anyhow::bail!("--action-steps {t_a}: must be in 1..={max} ({what} of {max} actions)");
    }
    Ok(t_a)
}

/// The options of `maze eval`/`maze plot` that only some policies use.
fn refuse_unused_maze(given: &Given, policy: PolicyArg) -> Result<()> {
    let (name, unused): (&str, &[&str]) = match policy {
        PolicyArg::Expert => (
            "expert",
            &["checkpoint", "inference_steps", "guidance_scale", "resample"],
        ),
        PolicyArg::Backup => (
            "backup",
            &["checkpoint", "inference_steps", "guidance_scale", "noise", "resample"],
        ),
        PolicyArg::Diffusion => ("diffusion", &["noise", "guidance_scale"]),
        PolicyArg::Guided => ("guided", &["noise"]),
        // ACT resamples by drawing latents from its CVAE prior.
        PolicyArg::Act => ("act", &["noise", "inference_steps", "guidance_scale"]),
    };
    refuse_unused(given, name, unused)
}
