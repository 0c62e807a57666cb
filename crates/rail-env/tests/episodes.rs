use rail_env::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The demonstrator alone, one action per step (no plans, no filter: the tasks' episodes run
/// through rail-filter's loop), every resulting state judged by `monitor`.
fn rollout(env: &mut PointMaze, monitor: &Monitor, mut act: impl FnMut(&[f64; 6]) -> [f64; 2]) -> EpisodeMetrics {
    let mut metrics = EpisodeMetrics::default();
    let mut obs = env.obs();
    loop {
        let out = env.step(act(&obs));
        metrics.record(monitor.violates(env.state()).is_some());
        obs = out.obs;
        if out.done {
            metrics.success = out.success;
            return metrics;
        }
    }
}

/// Runs `episodes` expert episodes from random resets and judges them with `spec`.
fn expert_episodes(
    layout: MazeLayout,
    sigma: f64,
    spec: SafetySpec,
    episodes: usize,
    seed: u64,
) -> Vec<EpisodeMetrics> {
    let mut env = PointMaze::new(layout.clone(), None, 0.2);
    let monitor = Monitor::new(&layout, env.params(), &spec);
    let mut expert = WaypointExpert::new(&layout, layout.goal_cell().unwrap(), sigma);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..episodes)
        .map(|_| {
            env.reset(&mut rng);
            expert.reset();
            rollout(&mut env, &monitor, |obs| {
                expert.act([obs[0], obs[1], obs[2], obs[3]], &mut rng)
            })
        })
        .collect()
}

#[test]
fn clean_expert_solves_every_maze() {
    let relaxed = SafetySpec {
        wall_margin: 0.0,
        speed_limit: None,
    };
    for layout in [MazeLayout::u_maze(), MazeLayout::medium(), MazeLayout::large()] {
        let limit = layout.default_max_steps();
        let s = summarize(&expert_episodes(layout, 0.0, relaxed, 40, 3));
        assert!(s.success_rate >= 95.0, "{s:?}");
        assert!(s.mean_horizon < limit as f64, "{s:?}");
        assert_eq!(s.episodes, 40);
    }
}

#[test]
fn noisy_expert_breaks_the_default_spec_now_and_then() {
    let s = summarize(&expert_episodes(
        MazeLayout::medium(),
        0.5,
        default_safety_spec(),
        60,
        11,
    ));
    assert!(s.success_rate >= 90.0, "{s:?}");
    assert!(s.collision_rate > 0.5 && s.collision_rate < 15.0, "{s:?}");
    assert!(s.safe_success_rate < s.success_rate, "{s:?}");
}

#[test]
fn environment_reset_and_termination() {
    let layout = MazeLayout::u_maze();
    let mut env = PointMaze::new(layout.clone(), Some(5), 0.2);
    assert_eq!(env.goal(), [1.0, 1.0]);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let free = layout.free_cells();
    for _ in 0..50 {
        let obs = env.reset(&mut rng);
        let (i, j) = MazeLayout::cell_of([obs[0], obs[1]]);
        let c = MazeLayout::cell_center(i as usize, j as usize);
        assert!(free.contains(&(i as usize, j as usize)));
        assert!((obs[0] - c[0]).abs() <= 0.1 && (obs[1] - c[1]).abs() <= 0.1);
        assert!(obs[2].abs() < 0.6 && obs[3].abs() < 0.6);
        assert_eq!(&obs[4..], &[1.0, 1.0]);
    }
    env.set_state([3.0, 3.0, 0.0, 0.0]);
    let outs: Vec<_> = (0..5).map(|_| env.step([0.0, 0.0])).collect();
    assert!(outs[..4].iter().all(|o| !o.done && !o.success));
    assert!(outs[4].done && !outs[4].success && env.steps() == 5);

    env.reset(&mut rng);
    env.set_goal([3.0, 3.0]);
    env.set_state([3.15, 3.0, 0.0, 0.0]);
    let out = env.step([0.0, 0.0]);
    assert!(out.success && out.done && out.obs[4..] == [3.0, 3.0]);
    assert_eq!(PointMaze::new(MazeLayout::large(), None, 0.2).max_steps(), 2000);
    assert_eq!(PointMaze::new(MazeLayout::medium(), None, 0.2).max_steps(), 1000);
}

#[test]
fn summary_of_hand_made_episodes() {
    let eps = [
        EpisodeMetrics {
            success: true,
            steps: 100,
            unsafe_steps: 0,
            first_unsafe: None,
        },
        EpisodeMetrics {
            success: true,
            steps: 200,
            unsafe_steps: 10,
            first_unsafe: Some(50),
        },
        EpisodeMetrics {
            success: false,
            steps: 300,
            unsafe_steps: 20,
            first_unsafe: Some(0),
        },
        EpisodeMetrics {
            success: false,
            steps: 400,
            unsafe_steps: 0,
            first_unsafe: None,
        },
    ];
    let s = summarize(&eps);
    assert_eq!(s.episodes, 4);
    assert_eq!(s.success_rate, 50.0);
    assert_eq!(s.collision_rate, 3.0); // 30 of 1000 transitions
    assert_eq!(s.safe_success_rate, 25.0);
    assert_eq!(s.mean_horizon, 150.0);
    let none = summarize(&[]);
    assert_eq!((none.success_rate, none.collision_rate, none.episodes), (0.0, 0.0, 0));
    assert!(none.mean_horizon.is_nan());

    let mut m = EpisodeMetrics::default();
    for flag in [false, false, true, false, true] {
        m.record(flag);
    }
    assert_eq!(
        m,
        EpisodeMetrics {
            success: false,
            steps: 5,
            unsafe_steps: 2,
            first_unsafe: Some(2)
        }
    );
}

#[test]
fn demonstrations_are_reproducible_goal_reaching_segments() {
    let layout = MazeLayout::medium();
    let gen = |seed| generate_demonstrations(&layout, 4000, 0.5, &mut ChaCha8Rng::seed_from_u64(seed));
    let eps = gen(21);
    assert_eq!(eps, gen(21));
    assert_ne!(eps, gen(22));
    assert_eq!(eps.iter().map(|e| e.actions.len()).sum::<usize>(), 4000);
    assert!(eps.len() >= 10, "{} segments", eps.len());
    let free = layout.free_cells();
    for (k, ep) in eps.iter().enumerate() {
        assert_eq!(ep.states.len(), ep.actions.len() + 1);
        assert!(ep.actions.iter().flatten().all(|u| u.abs() <= 1.0));
        let (i, j) = MazeLayout::cell_of(ep.goal);
        assert!(free.contains(&(i as usize, j as usize)) && ep.goal == MazeLayout::cell_center(i as usize, j as usize));
        let last = ep.states.last().unwrap();
        let dist = (last[0] - ep.goal[0]).hypot(last[1] - ep.goal[1]);
        if k + 1 < eps.len() {
            assert!(ep.reached_goal, "segment {k} timed out");
            assert!(dist <= rail_env::demos::GOAL_SWITCH_RADIUS);
            assert_eq!(eps[k + 1].states[0], *last, "one unbroken trajectory");
            assert_ne!(eps[k + 1].goal, ep.goal);
        }
    }
}

/// Issue 14: the demonstrator reaches inside the 0.2 m success radius before it switches goal,
/// so the data shows the last approach. With D4RL's 0.5 m switch no frame came within 0.5 m.
#[test]
fn demonstrations_show_the_approach_inside_the_success_radius() {
    let success_radius = 0.2;
    assert!(rail_env::demos::GOAL_SWITCH_RADIUS < success_radius);
    for (layout, seed) in [(MazeLayout::medium(), 31), (MazeLayout::large(), 32)] {
        let eps = generate_demonstrations(&layout, 20_000, 0.5, &mut ChaCha8Rng::seed_from_u64(seed));
        let reached: Vec<&Episode> = eps.iter().filter(|e| e.reached_goal).collect();
        assert!(
            reached.len() + 1 >= eps.len() * 9 / 10,
            "{} of {} reached",
            reached.len(),
            eps.len()
        );
        for (k, ep) in reached.iter().enumerate() {
            // The frames a dataset holds: the states before each action (not the final state).
            let inside = ep.states[..ep.actions.len()]
                .iter()
                .filter(|s| (s[0] - ep.goal[0]).hypot(s[1] - ep.goal[1]) <= success_radius)
                .count();
            assert!(
                inside >= 1,
                "segment {k}: no frame within {success_radius} m of its goal"
            );
        }
        let frames: usize = eps.iter().map(|e| e.actions.len()).sum();
        let inside: usize = eps
            .iter()
            .map(|ep| {
                ep.states[..ep.actions.len()]
                    .iter()
                    .filter(|s| (s[0] - ep.goal[0]).hypot(s[1] - ep.goal[1]) <= success_radius)
                    .count()
            })
            .sum();
        assert!(
            inside * 100 >= frames,
            "{inside} of {frames} frames within the success radius"
        );
    }
}

/// With walls that stop the ball, the demonstrations' corner cuts end on the walls: the ball
/// never overlaps one, while without them it does (D4RL's data touches walls; rail's passed
/// through them).
#[test]
fn demonstrations_with_stopping_walls_never_enter_a_wall() {
    let layout = MazeLayout::medium();
    let boxes = layout.wall_boxes(0.0);
    let deepest = |walls| {
        let mut worst = f64::INFINITY;
        rail_env::for_each_demonstration_with(&layout, walls, 20_000, 0.5, &mut ChaCha8Rng::seed_from_u64(4), |ep| {
            for s in &ep.states {
                let d = boxes
                    .iter()
                    .map(|b| b.sq_distance([s[0], s[1]]).sqrt())
                    .fold(f64::INFINITY, f64::min);
                worst = worst.min(d);
            }
        });
        worst
    };
    let (pass, stop) = (deepest(rail_env::Walls::Pass), deepest(rail_env::Walls::Stop));
    assert!(pass < 0.1 - 1e-3, "without walls the noisy expert overlaps one: {pass}");
    assert!(stop >= 0.1 - 1e-9, "{stop}");
}

/// The intended actions are the noise-free PD law at each recorded state: the executed action
/// is that plus the noise, clipped; without noise the two agree. The noise moves the states,
/// so an intended action is the controller's answer there, not a cleaned-up executed one.
#[test]
fn intended_actions_are_the_controller_before_its_noise() {
    let layout = MazeLayout::medium();
    let clean = generate_demonstrations(&layout, 3000, 0.0, &mut ChaCha8Rng::seed_from_u64(5));
    assert!(clean.iter().all(|e| e.intended == e.actions));
    let noisy = generate_demonstrations(&layout, 3000, 0.5, &mut ChaCha8Rng::seed_from_u64(5));
    let (mut differ, mut frames) = (0, 0);
    for ep in &noisy {
        assert_eq!(ep.intended.len(), ep.actions.len());
        for (u, i) in ep.actions.iter().zip(&ep.intended) {
            assert!(i.iter().all(|c| c.abs() <= 1.0));
            differ += usize::from(u != i);
            frames += 1;
        }
    }
    assert!(differ * 10 >= frames * 9, "{differ} of {frames} frames differ");
    // Labels change, the draws do not: the same states as the noisy run recorded by `act`.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut expert = rail_env::WaypointExpert::new(&layout, (6, 6), 0.5);
    let mut rng2 = rng.clone();
    let mut twin = expert.clone();
    for s in [[1.0, 1.0, 0.0, 0.0], [1.2, 1.1, 0.5, -0.3], [1.4, 1.2, 1.0, 0.2]] {
        let (u, _) = expert.act_with_intent(s, &mut rng);
        assert_eq!(u, twin.act(s, &mut rng2));
    }
}
