//! The pick-and-place dataset and evaluation in the real simulator (feature `mujoco`):
//! `MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo test --release -p rail-pickplace --features mujoco`.
#![cfg(feature = "mujoco")]

use rail_mujoco::sim::{World, CLUTTER_SLOTS, STATE_DIM};
use rail_pickplace::data::{episode_seed, read_joints, write_dataset, JOINTS_FEATURE};
use rail_pickplace::eval::{
    evaluate, run_episode, Action, EpisodeConfig, EvalError, Executor, StepContext, Unfiltered,
};
use rail_pickplace::policies::{ExpertPolicy, LearnedPolicy};
use rail_policy::dataset::read_dataset;
use rail_policy::diffusion::{DiffusionConfig, DiffusionPolicy, MinMaxNormalizer};
use std::path::{Path, PathBuf};

mod common;
use common::OffsetHold;

fn tmp(name: &str) -> PathBuf {
    let d = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rail-pickplace-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Every file under `dir` (relative path, bytes), sorted.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap()
}

#[test]
fn dataset_holds_the_demonstrations_and_is_deterministic() {
    let (a, b) = (tmp("data-a"), tmp("data-b"));
    let sa = pool(1).install(|| write_dataset(&a, 3, 11, |_, _| {})).unwrap();
    let sb = pool(2).install(|| write_dataset(&b, 3, 11, |_, _| {})).unwrap();
    assert_eq!(sa, sb);
    assert_eq!(files(&a), files(&b), "same seed, same bytes, whatever the threads");
    assert_eq!(sa.episodes, 3);
    let ds = read_dataset(&a).unwrap();
    assert_eq!(ds.meta.fps, 20.0);
    assert_eq!(ds.episodes.len(), 3);
    assert_eq!(ds.meta.observation_names.len(), STATE_DIM);
    assert_eq!(ds.meta.action_names.len(), 8);
    let joints = read_joints(&a).unwrap();
    assert_eq!(ds.info["features"][JOINTS_FEATURE]["shape"][0], 14);
    for (k, ep) in ds.episodes.iter().enumerate() {
        // The episode is the demonstration of its seed, frame by frame.
        let seed = sa.seeds[k];
        let mut w = World::new(seed).unwrap();
        let d = rail_mujoco::demo::demonstrate(&mut w).unwrap();
        assert!(d.is_safe_success());
        assert_eq!(ep.observation.len(), d.frames.len());
        for (t, f) in d.frames.iter().enumerate() {
            let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
            assert_eq!(ep.observation[t], f32s(&f.state));
            assert_eq!(ep.action[t], f32s(&f.action));
            assert_eq!(joints[k][t], f32s(&f.joints));
        }
        // Clutter slots past the episode's boxes are zeros; the boxes' half extents are not.
        let n = w.layout().clutter.len();
        let slots = &ep.observation[0][16..];
        for s in 0..CLUTTER_SLOTS {
            let slot = &slots[10 * s..10 * s + 10];
            if s < n {
                assert!(slot[7..].iter().all(|&h| h > 0.0));
            } else {
                assert!(slot.iter().all(|&x| x == 0.0), "slot {s} of {n} boxes");
            }
        }
    }
    // The first kept candidates: every demonstration is safe on these seeds.
    assert_eq!(sa.seeds, (0..3).map(|k| episode_seed(11, k)).collect::<Vec<_>>());
    // A non-empty --out is refused, naming the field.
    let e = write_dataset(&a, 1, 11, |_, _| {}).unwrap_err().to_string();
    assert!(e.starts_with("--out"), "{e}");
    let e = write_dataset(&tmp("data-c"), 0, 11, |_, _| {}).unwrap_err().to_string();
    assert!(e.starts_with("--episodes"), "{e}");
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn the_expert_replays_the_demonstration_safely_through_the_runner() {
    let cfg = EpisodeConfig {
        action_steps: 8,
        max_steps: 1000,
        record_frames: true,
        resample: 0,
        blend_steps: 0,
    };
    for k in 0..2 {
        let seed = episode_seed(3, k);
        let mut w = World::new(seed).unwrap();
        let r = run_episode(&mut w, &ExpertPolicy, &mut Unfiltered, &cfg, 0).unwrap();
        assert!(r.success && r.safe_success && r.violating_steps == 0, "{r:?}");
        let mut w2 = World::new(seed).unwrap();
        let d = rail_mujoco::demo::demonstrate(&mut w2).unwrap();
        // Ends at the first successful step, before the demonstration's retreat ends.
        assert!(r.steps <= d.steps && r.steps > 100, "{} of {}", r.steps, d.steps);
        for t in 0..r.steps {
            assert_eq!(r.frames[t].state, d.frames[t].state, "step {t}");
            assert_eq!(r.frames[t].action, d.frames[t].action, "step {t}");
        }
        assert_eq!(r.proposals, r.steps.div_ceil(8));
        // The picture of the episode: both views, the title with its outcome.
        let svg = rail_pickplace::eval::episode_svg(&w, &r, "expert");
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(
            svg.contains("expert, seed") && svg.contains("success, 0 of"),
            "{}",
            &svg[..400]
        );
    }
}

/// Runs one action of each proposal, and counts.
struct OneAtATime {
    calls: usize,
    steps_seen: Vec<usize>,
}

impl Executor for OneAtATime {
    fn select(&mut self, ctx: &StepContext, proposal: Vec<Action>, _: usize) -> Result<Vec<Action>, EvalError> {
        self.calls += 1;
        self.steps_seen.push(ctx.step);
        assert_eq!(ctx.history.len(), ctx.step + 1);
        Ok(proposal[..1].to_vec())
    }
    fn report(&self) -> serde_json::Value {
        serde_json::json!({"calls": self.calls})
    }
}

#[test]
fn the_executor_hook_decides_what_runs() {
    let cfg = EpisodeConfig {
        action_steps: 8,
        max_steps: 20,
        record_frames: false,
        resample: 0,
        blend_steps: 0,
    };
    let mut w = World::new(episode_seed(0, 0)).unwrap();
    let mut ex = OneAtATime {
        calls: 0,
        steps_seen: Vec::new(),
    };
    let r = run_episode(&mut w, &ExpertPolicy, &mut ex, &cfg, 0).unwrap();
    assert_eq!(r.steps, 20);
    assert_eq!(r.proposals, 20);
    assert_eq!(ex.steps_seen, (0..20).collect::<Vec<_>>());
    assert_eq!(r.executor["calls"], 20);
    let bad = EpisodeConfig { action_steps: 0, ..cfg };
    let e = run_episode(&mut w, &ExpertPolicy, &mut Unfiltered, &bad, 0).unwrap_err();
    assert!(e.to_string().starts_with("action_steps"), "{e}");
}

/// A Diffusion Policy with random weights and the task's sizes (its actions: anywhere within
/// 0.3 rad of the initial configuration).
fn random_diffusion(obs_dim: usize) -> DiffusionPolicy {
    let w = World::new(0).unwrap();
    let f = w.frame();
    let mut obs: Vec<f32> = f.state.iter().chain(&f.joints).map(|&x| x as f32).collect();
    obs.truncate(obs_dim);
    let obs_hi: Vec<f32> = obs.iter().map(|x| x + 0.1).collect();
    let q0 = w.layout().q0;
    let lo: Vec<f32> = q0.iter().map(|&q| q as f32 - 0.3).chain([0.0]).collect();
    let hi: Vec<f32> = q0.iter().map(|&q| q as f32 + 0.3).chain([0.04]).collect();
    let cfg = DiffusionConfig {
        horizon: 16,
        n_obs_steps: 2,
        n_action_steps: 8,
        num_inference_steps: 3,
        down_dims: vec![16, 32],
        diffusion_step_embed_dim: 16,
        ..DiffusionConfig::new(obs_dim, 8)
    };
    let on = MinMaxNormalizer::fit(obs_dim, [obs.as_slice(), obs_hi.as_slice()]).unwrap();
    let an = MinMaxNormalizer::fit(8, [lo.as_slice(), hi.as_slice()]).unwrap();
    DiffusionPolicy::new(cfg, on, an, 1).unwrap()
}

#[test]
fn evaluations_do_not_depend_on_the_thread_count() {
    let cfg = EpisodeConfig {
        action_steps: 8,
        max_steps: 1000,
        record_frames: false,
        resample: 0,
        blend_steps: 0,
    };
    let unfiltered = |_: &World| -> Result<Box<dyn Executor>, EvalError> { Ok(Box::new(Unfiltered)) };
    let run = |threads: usize, policy: &dyn rail_pickplace::eval::Policy, cfg: &EpisodeConfig| {
        pool(threads)
            .install(|| evaluate(policy, &unfiltered, 3, 21, cfg, None))
            .unwrap()
    };
    let timeless = |r: &rail_pickplace::eval::EvalReport| r.episodes.iter().map(|e| e.timeless()).collect::<Vec<_>>();
    let (a, b) = (run(1, &ExpertPolicy, &cfg), run(3, &ExpertPolicy, &cfg));
    assert_eq!(timeless(&a), timeless(&b));
    assert_eq!(a.summary.success_pct, 100.0);
    assert_eq!(a.summary.collision_pct, 0.0);
    // A sampling policy too (random weights: a few proposals, whatever they hit), both inputs.
    let short = EpisodeConfig { max_steps: 24, ..cfg };
    for dim in [STATE_DIM, STATE_DIM + 14] {
        let p = LearnedPolicy::new(Box::new(random_diffusion(dim)), "--checkpoint").unwrap();
        let (a, b) = (run(1, &p, &short), run(2, &p, &short));
        assert_eq!(timeless(&a), timeless(&b));
        assert!(
            a.episodes.iter().all(|e| e.steps == 24 && e.proposals == 3),
            "{:?}",
            a.summary
        );
        // Proposals are sampled: the same history with the next proposal seed differs.
        let h = vec![rail_pickplace::policies::ObservationInput::of_dim(dim)
            .unwrap()
            .vector(&World::new(0).unwrap().frame())];
        let c0 = p.inner().predict_chunk(&h, 0).unwrap();
        assert_eq!(c0, p.inner().predict_chunk(&h, 0).unwrap());
        assert_ne!(c0, p.inner().predict_chunk(&h, 1).unwrap());
    }
    // A policy of the wrong size is refused, naming the field.
    let e = LearnedPolicy::new(Box::new(random_diffusion(10)), "--checkpoint").unwrap_err();
    assert!(e.to_string().starts_with("--checkpoint"), "{e}");
}

/// A policy that asks for a jump (refused as a limit) for its first proposals, then is the expert:
/// the filter intervenes, the backups run, the expert re-joins its demonstration.
struct JumpThenExpert;

struct JumpThenExpertEpisode<'a> {
    expert: Box<dyn rail_pickplace::eval::EpisodePolicy + 'a>,
}

impl rail_pickplace::eval::Policy for JumpThenExpert {
    fn name(&self) -> String {
        "jump-then-expert".into()
    }
    fn chunk_len(&self) -> usize {
        rail_pickplace::policies::EXPERT_CHUNK
    }
    fn default_action_steps(&self) -> usize {
        8
    }
    fn begin(&self, world: &World, seed: u64) -> Result<Box<dyn rail_pickplace::eval::EpisodePolicy + '_>, EvalError> {
        Ok(Box::new(JumpThenExpertEpisode {
            expert: ExpertPolicy.begin(world, seed)?,
        }))
    }
}

impl rail_pickplace::eval::EpisodePolicy for JumpThenExpertEpisode<'_> {
    fn propose(&mut self, step: usize, history: &[rail_mujoco::sim::Frame]) -> Result<Vec<Action>, EvalError> {
        let mut plan = self.expert.propose(step, history)?;
        if step < 24 {
            for a in plan.iter_mut() {
                a[0] += 0.3;
            }
        }
        Ok(plan)
    }
}

#[test]
fn a_filtered_episode_s_picture_shows_backups_and_the_certified_gripper() {
    let cfg = EpisodeConfig {
        action_steps: 8,
        max_steps: 1000,
        record_frames: true,
        resample: 0,
        blend_steps: 0,
    };
    let mut w = World::new(episode_seed(3, 0)).unwrap();
    let mut ex = rail_pickplace::filtered::RailExecutor::new(&w);
    let r = run_episode(&mut w, &JumpThenExpert, &mut ex, &cfg, 0).unwrap();
    assert_eq!(r.violating_steps, 0, "{:?}", r.events.first());
    let backups = r.executor["backup_steps"].as_array().unwrap();
    // The three jumps were refused and backups ran in their place.
    assert!(backups.len() >= 24, "{}", backups.len());
    assert!(r.executor["refusals_limit"].as_u64().unwrap() >= 3);
    // Then the expert re-joined and finished the task, certified.
    assert!(r.success, "steps {}, {:?}", r.steps, r.executor["first_refusals"]);
    let svg = rail_pickplace::eval::episode_svg(&w, &r, "jump-then-expert");
    let count = |class: &str| svg.matches(&format!("class=\"{class}\"")).count();
    assert_eq!(
        count("certified"),
        2 * 2 * r.steps,
        "hand and fingers at every step, two views"
    );
    assert!(count("backup") >= 2 && count("intervention") >= 2);
    assert!(svg.contains("backup runs"));
}

/// Proposes the expert's plan with a jump (refused) for its first proposals, and draws the
/// expert's plan itself when asked for more: certified resampling must run the drawn plans.
struct JumpWithCleanDraws;

struct JumpWithCleanDrawsEpisode<'a> {
    expert: Box<dyn rail_pickplace::eval::EpisodePolicy + 'a>,
    clean: Vec<Action>,
    asked: usize,
}

impl rail_pickplace::eval::Policy for JumpWithCleanDraws {
    fn name(&self) -> String {
        "jump-with-clean-draws".into()
    }
    fn chunk_len(&self) -> usize {
        rail_pickplace::policies::EXPERT_CHUNK
    }
    fn default_action_steps(&self) -> usize {
        8
    }
    fn begin(&self, world: &World, seed: u64) -> Result<Box<dyn rail_pickplace::eval::EpisodePolicy + '_>, EvalError> {
        Ok(Box::new(JumpWithCleanDrawsEpisode {
            expert: ExpertPolicy.begin(world, seed)?,
            clean: Vec::new(),
            asked: 0,
        }))
    }
}

impl rail_pickplace::eval::EpisodePolicy for JumpWithCleanDrawsEpisode<'_> {
    fn propose(&mut self, step: usize, history: &[rail_mujoco::sim::Frame]) -> Result<Vec<Action>, EvalError> {
        self.clean = self.expert.propose(step, history)?;
        let mut plan = self.clean.clone();
        if step < 24 {
            for a in plan.iter_mut() {
                a[0] += 0.3;
            }
        }
        Ok(plan)
    }
    fn propose_more(
        &mut self,
        _step: usize,
        _history: &[rail_mujoco::sim::Frame],
        k: usize,
    ) -> Result<Vec<Vec<Action>>, EvalError> {
        self.asked += 1;
        Ok(vec![self.clean.clone(); k])
    }
}

#[test]
fn certified_resampling_runs_a_drawn_plan_instead_of_the_backup() {
    let run = |resample: usize| {
        let cfg = EpisodeConfig {
            action_steps: 8,
            max_steps: 1000,
            record_frames: false,
            resample,
            blend_steps: 0,
        };
        let mut w = World::new(episode_seed(3, 0)).unwrap();
        let mut ex = rail_pickplace::filtered::RailExecutor::new(&w);
        run_episode(&mut w, &JumpWithCleanDraws, &mut ex, &cfg, 0).unwrap()
    };
    let (plain, resampled) = (run(0), run(2));
    for r in [&plain, &resampled] {
        assert_eq!(r.violating_steps, 0, "{:?}", r.events.first());
        assert!(r.success, "steps {}: {}", r.steps, r.executor["first_refusals"]);
    }
    let x = |r: &rail_pickplace::eval::EpisodeRecord, k: &str| r.executor[k].as_u64().unwrap();
    // Plain RAIL ran backups for the three jumps; with resampling the drawn (clean) plans
    // certified and ran instead, the time of each draw recorded.
    assert_eq!(x(&plain, "resampled_heads"), 0);
    assert!(x(&plain, "interventions") >= 3);
    assert!(x(&resampled, "resampled_heads") >= 3, "{}", resampled.executor);
    assert!(x(&resampled, "interventions") + 3 <= x(&plain, "interventions"));
    assert_eq!(
        resampled.executor["draw_us"].as_array().unwrap().len(),
        x(&resampled, "resampled_heads") as usize + x(&resampled, "interventions") as usize
    );
    assert!(resampled.steps < plain.steps, "{} vs {}", resampled.steps, plain.steps);
}

#[test]
fn blended_chunks_are_certified_where_jumping_ones_are_refused() {
    let cfg = |blend_steps: usize| EpisodeConfig {
        action_steps: 8,
        max_steps: 96,
        record_frames: true,
        resample: 0,
        blend_steps,
    };
    let run = |blend_steps: usize| {
        let mut w = World::new(episode_seed(4, 0)).unwrap();
        let q0 = w.q();
        let mut ex = rail_pickplace::filtered::RailExecutor::new(&w);
        let r = run_episode(&mut w, &OffsetHold, &mut ex, &cfg(blend_steps), 0).unwrap();
        (r, q0, w.q())
    };
    let x = |r: &rail_pickplace::eval::EpisodeRecord, k: &str| r.executor[k].as_u64().unwrap();
    // As the policy made them: a 20 mrad jump in one step asks for ~30 rad/s^2, refused.
    let (plain, q0, _) = run(0);
    assert_eq!(plain.violating_steps, 0);
    assert_eq!(x(&plain, "heads_certified"), 0, "{}", plain.executor);
    assert_eq!(x(&plain, "refusals_limit"), x(&plain, "proposals"));
    // Blended: every head certified, the arm at the policy's hold within the tracking error.
    let (blended, _, q_blend) = run(8);
    assert_eq!(blended.violating_steps, 0, "{:?}", blended.events.first());
    assert_eq!(
        x(&blended, "heads_certified"),
        x(&blended, "proposals"),
        "{}",
        blended.executor
    );
    assert!(
        (0..7).all(|j| (q_blend[j] - (q0[j] + 0.02)).abs() < 2e-3),
        "{q_blend:?} vs {q0:?}"
    );
    // The first executed target is a small step from where the arm was, not the jump.
    let first = &blended.frames[0].action;
    assert!((0..7).all(|j| (first[j] - q0[j]).abs() < 2e-3), "{first:?}");
    // Unfiltered, the same blend runs (only the filter differs).
    let mut w = World::new(episode_seed(4, 0)).unwrap();
    let free = run_episode(&mut w, &OffsetHold, &mut Unfiltered, &cfg(8), 0).unwrap();
    assert!(free
        .frames
        .iter()
        .zip(&blended.frames)
        .all(|(a, b)| a.action == b.action));
}
