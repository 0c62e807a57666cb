//! PointMaze through the CLI's library path: the model tolerance at the speed limit, results
//! that do not depend on the thread count, bad arguments exit with code 2. (The filter driven
//! from rail-maze alone is tested in rail-maze.)

use rail_cli::maze::{evaluate, EvalConfig, MazePolicy};
use rail_env::MazeLayout;
use std::process::Command;

/// Found by `rail maze eval --maze large --seed 3`: a backup plan at exactly the 5 m/s limit
/// in the filter's model ran at 5.000000000000001 m/s in the simulator (another order of
/// floating-point operations). The filter now keeps a model tolerance.
#[test]
fn regression_rounding_at_the_speed_limit() {
    let (r, t) =
        rail_cli::maze::trace_episode(&MazeLayout::large(), &EvalConfig::new(MazePolicy::Expert, true, 3), 24).unwrap();
    assert_eq!(r.unsafe_steps, 0, "{:?}", t.unsafe_at);
}

#[test]
fn backup_planner_alone_is_safe() {
    let cfg = EvalConfig {
        noise: 0.0,
        max_steps: Some(300),
        ..EvalConfig::new(MazePolicy::Backup, false, 3)
    };
    let r = evaluate("medium", &MazeLayout::medium(), &cfg, 8, None).unwrap();
    assert_eq!(r.collision_rate, 0.0, "{:?}", r.episodes);
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                evaluate(
                    "u",
                    &MazeLayout::u_maze(),
                    &EvalConfig::new(MazePolicy::Expert, true, 9),
                    6,
                    None,
                )
                .unwrap()
            })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(
        serde_json::to_string(&a.episodes).unwrap(),
        serde_json::to_string(&b.episodes).unwrap()
    );
}

#[test]
fn bad_maze_arguments_exit_2() {
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-maze-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.txt");
    std::fs::write(&bad, "#####\n#OXO#\n#####\n").unwrap();
    let nogoal = dir.join("nogoal.txt");
    std::fs::write(&nogoal, "#####\n#OOO#\n#####\n").unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--maze".into(), bad.to_string_lossy().into()], "--maze"),
        (vec!["--maze".into(), nogoal.to_string_lossy().into()], "goal"),
        (vec!["--maze".into(), "no/such/file".into()], "--maze"),
        (vec!["--policy".into(), "diffusion".into()], "--policy"),
        (vec!["--noise=-1".into()], "--noise"),
        (vec!["--speed-limit".into(), "0".into()], "--speed-limit"),
        (
            vec!["--filter".into(), "none".into(), "--backup".into(), "track".into()],
            "--backup",
        ),
        (vec!["--backup".into(), "stall".into()], "--backup"),
    ];
    for (extra, needle) in cases {
        let mut args = vec!["maze".to_string(), "eval".into(), "--episodes".into(), "1".into()];
        args.extend(extra);
        let out = Command::new(env!("CARGO_BIN_EXE_rail")).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// With physical walls the unfiltered noisy expert is stopped by them (it touches them, but its
/// ball never overlaps one), and the filter still certifies every filtered step.
#[test]
fn walls_that_stop_the_ball() {
    let layout = MazeLayout::medium();
    let stop = |filter| EvalConfig {
        max_steps: Some(400),
        walls: rail_env::Walls::Stop,
        ..EvalConfig::new(MazePolicy::Expert, filter, 5)
    };
    let (r, t) = rail_cli::maze::trace_episode(&layout, &stop(false), 1).unwrap();
    let boxes = layout.wall_boxes(0.0);
    for p in &t.path {
        let d = boxes
            .iter()
            .map(|b| b.sq_distance(*p).sqrt())
            .fold(f64::INFINITY, f64::min);
        assert!(d >= 0.1 - 1e-9, "the ball overlaps a wall at {p:?}");
    }
    assert!(r.steps > 0);
    let filtered = evaluate("medium", &layout, &stop(true), 6, None).unwrap();
    assert_eq!(filtered.collision_rate, 0.0);
    // The CLI takes the option and names it.
    let out = Command::new(env!("CARGO_BIN_EXE_rail"))
        .args(["maze", "eval", "--maze", "u", "--episodes", "2", "--walls", "stop"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("walls stop the ball"));
    // Without a terminal the progress is plain lines on stderr, the last one at the end.
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.lines().any(|l| l.starts_with("maze eval: 2/2 episodes (elapsed ")),
        "{err}"
    );
    let bad = Command::new(env!("CARGO_BIN_EXE_rail"))
        .args(["maze", "eval", "--walls", "soft"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--walls"));
}

/// T_a (`EvalConfig::action_steps`, `--action-steps`): every re-plan runs that many actions
/// (the last one of an episode maybe fewer), the filter certifies heads of that length, and a
/// learned policy's own `n_action_steps` is the CLI's default.
#[test]
fn action_steps_set_the_head_length() {
    let layout = MazeLayout::medium();
    for t_a in [4, 16] {
        let cfg = EvalConfig {
            max_steps: Some(200),
            action_steps: t_a,
            ..EvalConfig::new(MazePolicy::Expert, true, 11)
        };
        let r = evaluate("medium", &layout, &cfg, 3, None).unwrap();
        assert_eq!(r.collision_rate, 0.0);
        for e in &r.episodes {
            assert_eq!(e.replans, e.steps.div_ceil(t_a), "T_a {t_a}: {e:?}");
        }
    }
    for bad in [0, 33] {
        let cfg = EvalConfig {
            action_steps: bad,
            ..EvalConfig::new(MazePolicy::Expert, true, 11)
        };
        let e = evaluate("medium", &layout, &cfg, 1, None).unwrap_err();
        assert!(e.to_string().contains("action_steps"), "{e}");
    }
    // A checkpoint whose config asks for 8 actions per re-plan runs 8 unless told otherwise.
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-ta-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/diffusion-medium");
    for f in ["model.safetensors", "config.json"] {
        std::fs::copy(shipped.join(f), dir.join(f)).unwrap();
    }
    let config = std::fs::read_to_string(dir.join("config.json")).unwrap();
    assert!(config.contains("\"n_action_steps\": 16"));
    std::fs::write(
        dir.join("config.json"),
        config.replace("\"n_action_steps\": 16", "\"n_action_steps\": 8"),
    )
    .unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec![
            "maze",
            "eval",
            "--policy",
            "diffusion",
            "--checkpoint",
            dir.to_str().unwrap(),
            "--filter",
            "none",
            "--episodes",
            "1",
            "--max-steps",
            "24",
            "--inference-steps",
            "2",
        ];
        args.extend_from_slice(extra);
        Command::new(env!("CARGO_BIN_EXE_rail")).args(&args).output().unwrap()
    };
    for (extra, t_a) in [(&[][..], 8), (&["--action-steps", "12"][..], 12)] {
        let out = run(extra);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(String::from_utf8_lossy(&out.stdout).contains(&format!("| T_a {t_a} |")));
    }
    let bad = run(&["--action-steps", "40"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--action-steps 40"));
    let _ = std::fs::remove_dir_all(&dir);
}
