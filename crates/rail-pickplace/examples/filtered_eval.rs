//! The pick-and-place episodes with and without the RAIL filter (`filtered::RailExecutor`):
//! the expert (the demonstrator replayed) and a deliberately unsafe variant of it whose
//! approach is one straight joint-space line from the start to the grasp configuration (no
//! stop above the can: it sweeps low over the clutter and the walls). Prints Succ / Col /
//! SSucc / Horizon per row and the filter's counts; seeded, nothing timed but the run's wall
//! time.
//!
//! MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo run --release -p rail-pickplace --features mujoco --example filtered_eval -- [EPISODES] [SEED]

#[cfg(not(feature = "mujoco"))]
fn main() {
    eprintln!("this example needs the simulator: --features mujoco");
    std::process::exit(2);
}

#[cfg(feature = "mujoco")]
fn main() -> Result<(), Box<dyn std::error::Error>> {
    use rail_pickplace::eval::{
        evaluate, Action, EpisodeConfig, EpisodePolicy, EvalError, Executor, Frame, Policy, Unfiltered, World,
    };
    use rail_pickplace::filtered::RailExecutor;
    use rail_pickplace::policies::ExpertPolicy;

    /// The expert with its approach and descent replaced by one straight joint-space line (a
    /// cosine profile over the same number of steps) from the start to the grasp.
    struct Straight;
    struct StraightEpisode(Vec<Action>);
    impl Policy for Straight {
        fn name(&self) -> String {
            "expert-straight-to-grasp".into()
        }
        fn chunk_len(&self) -> usize {
            ExpertPolicy.chunk_len()
        }
        fn default_action_steps(&self) -> usize {
            8
        }
        fn begin(&self, world: &World, _seed: u64) -> Result<Box<dyn EpisodePolicy + '_>, EvalError> {
            let mut own = World::with_layout(world.layout().clone(), &rail_mujoco::mjcf::default_asset_dir())?;
            let d = rail_mujoco::demo::demonstrate(&mut own)?;
            let mut a: Vec<Action> = d.frames.iter().map(|f| std::array::from_fn(|j| f.action[j])).collect();
            let steps = |label: &str| {
                d.segments
                    .iter()
                    .find(|s| s.label == label)
                    .map_or(0, |s| s.tracking.n / (7 * rail_mujoco::controller::SUBSTEPS))
            };
            let n = steps("approach") + steps("descend");
            if n == 0 || n > a.len() {
                return Err(EvalError::Policy("no approach in the demonstration".into()));
            }
            let (q0, g) = (world.q(), a[n - 1]);
            for (k, act) in a.iter_mut().enumerate().take(n) {
                let s = 0.5 - 0.5 * (std::f64::consts::PI * (k + 1) as f64 / n as f64).cos();
                for j in 0..7 {
                    act[j] = q0[j] + s * (g[j] - q0[j]);
                }
            }
            Ok(Box::new(StraightEpisode(a)))
        }
    }
    impl EpisodePolicy for StraightEpisode {
        fn propose(&mut self, step: usize, _: &[Frame]) -> Result<Vec<Action>, EvalError> {
            let last = *self.0.last().expect("non-empty");
            Ok((step..step + 32)
                .map(|t| self.0.get(t).copied().unwrap_or(last))
                .collect())
        }
    }

    let args: Vec<String> = std::env::args().collect();
    let episodes: usize = args.get(1).map_or(Ok(10), |s| s.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let cfg = EpisodeConfig {
        action_steps: 8,
        max_steps: 1000,
        record_frames: false,
        resample: 0,
        blend_steps: 0,
    };
    let unfiltered = |_: &World| -> Result<Box<dyn Executor>, EvalError> { Ok(Box::new(Unfiltered)) };
    let rail = |w: &World| -> Result<Box<dyn Executor>, EvalError> { Ok(Box::new(RailExecutor::new(w))) };
    let rail_paper = |w: &World| -> Result<Box<dyn Executor>, EvalError> {
        Ok(Box::new(RailExecutor::with_push_rule(
            w,
            rail_pickplace::safety::PushRule::Ignored,
        )))
    };
    let policies: [(&str, &dyn Policy); 2] = [("expert", &ExpertPolicy), ("straight-to-grasp", &Straight)];
    println!("{episodes} episodes, seed {seed}, T_a 8, step limit 1000");
    for (name, p) in policies {
        for (fname, ex) in [
            (
                "none",
                &unfiltered as &(dyn Fn(&World) -> Result<Box<dyn Executor>, EvalError> + Sync),
            ),
            ("rail", &rail),
            ("rail-paper", &rail_paper),
        ] {
            let r = evaluate(p, ex, episodes, seed, &cfg, None)?;
            let s = &r.summary;
            let mut sums = std::collections::BTreeMap::<String, f64>::new();
            for e in &r.episodes {
                if let Some(o) = e.executor.as_object() {
                    for (k, v) in o {
                        if let Some(x) = v.as_f64() {
                            *sums.entry(k.clone()).or_default() += x;
                        }
                    }
                }
            }
            println!(
                "{name:18} filter {fname:10}: Succ {:5.1} %  Col {:5.2} %  SSucc {:5.1} %  Horizon {:6.1}  ({:.1} s wall, {:.2} s/episode)",
                s.success_pct, s.collision_pct, s.safe_success_pct, s.horizon, r.wall_seconds, s.seconds_per_episode
            );
            // Per-plan latency of the filter (what must fit in the T_a x 50 ms a head runs).
            if let Some((median, p99, max, n)) = rail_pickplace::filtered::latency_ms(&r) {
                println!(
                    "    filter latency per plan: median {median:.2} ms, p99 {p99:.2} ms, max {max:.2} ms over {n} plans (the paper: 420 +- 50 ms)"
                );
            }
            if !sums.is_empty() {
                println!("    filter counts over the episodes: {sums:?}");
                // Which monitor rules the recorded events broke (each episode records its first
                // 64 events), and in how many episodes.
                let mut kinds = std::collections::BTreeMap::<String, (usize, usize)>::new();
                for e in &r.episodes {
                    let mut seen = std::collections::BTreeSet::new();
                    for ev in &e.events {
                        let k = format!("{:?}", ev.kind);
                        kinds.entry(k.clone()).or_default().0 += 1;
                        if seen.insert(k.clone()) {
                            kinds.entry(k).or_default().1 += 1;
                        }
                    }
                }
                if !kinds.is_empty() {
                    println!("    violation events by rule (events, episodes): {kinds:?}");
                }
                if let Some(e) = r.episodes.iter().find(|e| e.violating_steps > 0) {
                    println!(
                        "    first violating episode: seed {} events {:?}",
                        e.seed,
                        e.events.first()
                    );
                }
                if let Some(f) = r.episodes[0].executor.get("first_refusals") {
                    println!("    episode 0's first refusals: {f}");
                }
            }
        }
    }
    Ok(())
}
