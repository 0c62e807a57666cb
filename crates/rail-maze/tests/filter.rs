//! The maze filter driven from the library alone (no CLI): the filtered D4RL expert never
//! breaks the runtime safety specification, judged by rail-env's independent monitor, while
//! the unfiltered one does.

use rail_env::MazeLayout;
use rail_maze::{evaluate, EvalConfig, MazePolicy};

#[test]
fn filtered_expert_never_violates_the_spec() {
    for (name, layout) in [
        ("u", MazeLayout::u_maze()),
        ("medium", MazeLayout::medium()),
        ("large", MazeLayout::large()),
    ] {
        let raw = evaluate(name, &layout, &EvalConfig::new(MazePolicy::Expert, false, 5), 40, None).unwrap();
        let safe = evaluate(name, &layout, &EvalConfig::new(MazePolicy::Expert, true, 5), 40, None).unwrap();
        assert!(
            raw.collision_rate > 0.0,
            "{name}: the unfiltered expert should break the spec sometimes"
        );
        assert_eq!(
            safe.collision_rate,
            0.0,
            "{name}: filtered expert broke the spec: {:?}",
            safe.episodes.iter().filter(|e| e.unsafe_steps > 0).collect::<Vec<_>>()
        );
        assert!(safe.interventions > 0);
        assert!(
            safe.success_rate > 50.0,
            "{name}: filtered success {}",
            safe.success_rate
        );
    }
}

/// The filter's plant model is the environment's: one set of constants.
#[test]
fn filter_model_is_the_environments_ball() {
    let params = rail_env::PointMassParams::default();
    assert_eq!(
        rail_maze::filter_model(&params),
        rail_plan::point_mass::PointMass::default()
    );
}

/// A refused head says why: a wall at the step it may be touched, or the speed limit.
#[test]
fn refusals_name_the_rule_and_the_step() {
    use rail_filter::{RefusalKind, SafetyModel};
    let layout = MazeLayout::medium();
    let params = rail_env::PointMassParams::default();
    let spec = rail_env::default_safety_spec();
    let model = rail_maze::MazeSafety::new(&layout, &params, &spec);
    let (fi, fj) = layout.free_cells()[0];
    let free = MazeLayout::cell_center(fi, fj);
    let rest = [[0.0, 0.0]; 4];
    assert_eq!(model.verify_head(&[free[0], free[1], 0.0, 0.0], &rest), Ok(()));
    // At rest in the middle of a wall cell.
    let wall = MazeLayout::cell_center(0, 0);
    assert!(layout.is_wall(0, 0));
    let r = model.verify_head(&[wall[0], wall[1], 0.0, 0.0], &rest).unwrap_err();
    assert_eq!((r.kind, r.step), (RefusalKind::Collision, Some(0)), "{r}");
    // Far faster than any speed limit, in the open.
    let strict = rail_env::SafetySpec {
        speed_limit: Some(0.01),
        ..spec
    };
    let slow = rail_maze::MazeSafety::new(&layout, &params, &strict);
    let r = slow
        .verify_head(&[free[0], free[1], 0.0, 0.0], &[[1.0, 0.0]; 4])
        .unwrap_err();
    assert_eq!(r.kind, RefusalKind::Limit, "{r}");
    assert!(r.detail.contains("speed"), "{r}");
    assert_eq!(
        model.verify_head(&[free[0], free[1], 0.0, 0.0], &[]).unwrap_err().kind,
        RefusalKind::InvalidPlan
    );
    let nan = model
        .verify_head(&[free[0], free[1], 0.0, 0.0], &[[f64::NAN, 0.0]])
        .unwrap_err();
    assert_eq!(nan.kind, RefusalKind::InvalidPlan);
}

/// Certified resampling with a sampling policy (an untrained, tiny Diffusion Policy: its
/// plans are random, so the filter refuses many): no violation with or without it, the
/// resampled plans are drawn and some run, and K = 0 is plain RAIL bit for bit.
#[test]
fn certified_resampling_is_safe_and_draws_plans() {
    use rail_policy::diffusion::{DiffusionConfig, DiffusionPolicy, MinMaxNormalizer};
    let mut c = DiffusionConfig::new(6, 2);
    (c.horizon, c.n_action_steps, c.down_dims, c.num_inference_steps) = (32, 16, vec![8, 16], 3);
    let norm = |min: Vec<f32>, max: Vec<f32>| MinMaxNormalizer { min, max, affine: None };
    let dp = DiffusionPolicy::new(
        c,
        norm(
            vec![0.0, 0.0, -5.0, -5.0, 0.0, 0.0],
            vec![7.0, 10.0, 5.0, 5.0, 7.0, 10.0],
        ),
        norm(vec![-1.0, -1.0], vec![1.0, 1.0]),
        3,
    )
    .unwrap();
    let model: std::sync::Arc<dyn rail_policy::ChunkPolicy> = std::sync::Arc::new(dp);
    let layout = MazeLayout::medium();
    let run = |resample: usize| {
        let cfg = EvalConfig {
            model: Some(model.clone()),
            max_steps: Some(160),
            resample,
            ..EvalConfig::new(MazePolicy::Learned { kind: "diffusion" }, true, 11)
        };
        evaluate("medium", &layout, &cfg, 3, None).unwrap()
    };
    let (plain, again, resampled) = (run(0), run(0), run(4));
    for r in [&plain, &resampled] {
        assert_eq!(r.collision_rate, 0.0);
    }
    assert_eq!(plain.resampled_plans, 0);
    assert_eq!(
        serde_json::to_string(&plain.episodes).unwrap(),
        serde_json::to_string(&again.episodes).unwrap()
    );
    assert!(resampled.resampled_plans > 0 && resampled.resampled_plans % 4 == 0);
    assert!(resampled.resamples_accepted > 0, "{:?}", resampled.episodes);
    assert!(resampled.resample_us_median.is_some());
}

/// The filter on its own thread beside the ball, 20 times faster than real time: whatever
/// the answers' latency on this machine, the monitor finds no violation.
#[test]
fn realtime_filter_never_violates() {
    let layout = MazeLayout::medium();
    let cfg = EvalConfig {
        max_steps: Some(200),
        ..EvalConfig::new(MazePolicy::Expert, true, 3)
    };
    let (r, rt) = rail_maze::evaluate_realtime("medium", &layout, &cfg, 2, 20.0, None).unwrap();
    assert_eq!(r.collision_rate, 0.0, "{:?}", r.episodes);
    assert!(rt.answers_on_time >= 2 && rt.latency_us_median.is_some(), "{rt:?}");
    assert!(rail_maze::evaluate_realtime("medium", &layout, &cfg, 1, 0.0, None).is_err());
}

/// Backup plans that follow the map's shortest path (the default) make progress while the
/// filter intervenes, where tracking the refused plan stalls: the filtered expert on the large
/// maze succeeds at least as often, and both stay certified.
#[test]
fn path_following_backups_make_progress() {
    use rail_maze::BackupObjective;
    let layout = MazeLayout::large();
    let run = |backup| {
        let cfg = EvalConfig {
            backup,
            ..EvalConfig::new(MazePolicy::Expert, true, 3)
        };
        evaluate("large", &layout, &cfg, 24, None).unwrap()
    };
    let (track, path) = (run(BackupObjective::Track), run(BackupObjective::Path));
    assert_eq!((track.collision_rate, path.collision_rate), (0.0, 0.0));
    assert!(
        path.success_rate >= track.success_rate && path.success_rate == 100.0,
        "path {} % against track {} %",
        path.success_rate,
        track.success_rate
    );
}
