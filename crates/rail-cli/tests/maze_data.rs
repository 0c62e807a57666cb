//! `rail data maze` writes the goal as `observation.environment_state` (LeRobot's
//! low-dimensional environment input, which its Diffusion Policy needs when there is no image),
//! and rail reads the goal-conditioned observation `[x, y, vx, vy, gx, gy]` back (issue 14).

mod common;
use common::rail;

#[test]
fn maze_dataset_writes_the_goal_as_environment_state() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rail-maze-data-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let ds = dir.join("ds");
    let (code, _, err) = rail(&[
        "data",
        "maze",
        "--maze",
        "u",
        "--steps",
        "2000",
        "--seed",
        "2",
        "--out",
        ds.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let read_json =
        |p: &str| -> serde_json::Value { serde_json::from_str(&std::fs::read_to_string(ds.join(p)).unwrap()).unwrap() };
    let info = read_json("meta/info.json");
    let f = &info["features"];
    assert_eq!(f["observation.state"]["shape"], serde_json::json!([4]));
    assert_eq!(
        f["observation.state"]["names"],
        serde_json::json!(["x", "y", "vx", "vy"])
    );
    assert_eq!(f["observation.environment_state"]["shape"], serde_json::json!([2]));
    assert_eq!(
        f["observation.environment_state"]["names"],
        serde_json::json!(["goal_x", "goal_y"])
    );
    let stats = read_json("meta/stats.json");
    assert_eq!(stats["observation.environment_state"]["count"][0], 2000);
    // Read back: the goal follows the state, and it is a cell centre of the U-maze held for
    // a whole episode.
    let back = rail_policy::dataset::read_dataset(&ds).unwrap();
    assert_eq!(back.meta.observation_names, ["x", "y", "vx", "vy", "goal_x", "goal_y"]);
    assert_eq!(back.episodes.iter().map(|e| e.observation.len()).sum::<usize>(), 2000);
    let free = rail_env::MazeLayout::u_maze().free_cells();
    for ep in &back.episodes {
        let g = &ep.observation[0][4..];
        assert!(free.contains(&(g[0] as usize, g[1] as usize)) && g[0].fract() == 0.0 && g[1].fract() == 0.0);
        assert!(ep.observation.iter().all(|o| o.len() == 6 && &o[4..] == g));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--labels intended` records the expert's action before its noise: the same draws give the
/// same frames (states, goals, episodes), only the actions differ, and they are the PD law's.
#[test]
fn intended_labels_keep_the_frames_and_change_only_the_actions() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rail-maze-labels-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let write = |labels: &str| {
        let ds = dir.join(labels);
        let (code, out, err) = rail(&[
            "data",
            "maze",
            "--maze",
            "u",
            "--steps",
            "1500",
            "--seed",
            "4",
            "--labels",
            labels,
            "--out",
            ds.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{err}");
        assert!(out.contains(&format!("the expert's {labels}")), "{out}");
        rail_policy::dataset::read_dataset(&ds).unwrap()
    };
    let (executed, intended) = (write("executed"), write("intended"));
    assert_eq!(executed.episodes.len(), intended.episodes.len());
    let (mut frames, mut differ) = (0, 0);
    for (e, i) in executed.episodes.iter().zip(&intended.episodes) {
        assert_eq!(e.observation, i.observation);
        for ((a, b), o) in e.action.iter().zip(&i.action).zip(&i.observation) {
            frames += 1;
            differ += usize::from(a != b);
            // The noise-free law cannot exceed the control limit, and nor can the noisy one.
            assert!(b.iter().chain(a).all(|u| u.abs() <= 1.0), "{a:?} {b:?} at {o:?}");
        }
    }
    assert_eq!(frames, 1500);
    assert!(differ * 10 >= frames * 9, "{differ} of {frames} actions differ");
    let _ = std::fs::remove_dir_all(&dir);
}
