//! `rail data maze`: demonstrations of the D4RL waypoint expert written as a
//! LeRobotDataset v3.0 (`observation.state` `[x, y, vx, vy]`, the goal `[gx, gy]` as
//! `observation.environment_state`, LeRobot's low-dimensional environment input, action
//! `[fx, fy]`, 100 fps). `read_dataset` gives the goal-conditioned observation
//! `[x, y, vx, vy, gx, gy]` back.

use rail_env::{for_each_demonstration_with, MazeLayout};
use rail_policy::dataset::{DatasetError, DatasetMeta, DatasetWriter, EpisodeData, FRAMES_PER_FILE};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

pub const TASK: &str = "reach the goal";

/// Memory `data maze` needs (estimate): the demonstrations stream to disk, so one data file's
/// columns (about 70 bytes a frame, twice while it is encoded) and a few numbers per episode
/// (at most 2 bytes a frame).
pub fn memory_bytes(steps: usize) -> f64 {
    2.0 * 70.0 * FRAMES_PER_FILE.min(steps) as f64 + 2.0 * steps as f64 + 64e6
}

/// Disk `data maze` needs (estimate): the parquet columns, about 70 bytes a frame.
pub fn disk_bytes(steps: usize) -> f64 {
    70.0 * steps as f64
}

/// Generate `steps` steps of demonstrations and write them as they come; returns (episodes,
/// frames). `intended`: each frame's action is what the expert meant before its noise
/// ([`rail_env::Episode::intended`]) rather than the action executed; the states are the same.
#[allow(clippy::too_many_arguments)]
pub fn write_maze_dataset(
    layout: &MazeLayout,
    maze: &str,
    walls: rail_env::Walls,
    steps: usize,
    noise: f64,
    seed: u64,
    intended: bool,
    out: &Path,
) -> Result<(usize, usize), DatasetError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let meta = DatasetMeta {
        fps: 100.0,
        robot_type: format!("point_maze_{maze}"),
        observation_names: ["x", "y", "vx", "vy"].iter().map(|s| s.to_string()).collect(),
        action_names: vec!["fx".into(), "fy".into()],
    };
    let pb = crate::progress::Progress::new("writing", "frames", steps as u64);
    // Written into a temporary sibling, then renamed: a full disk or a kill leaves no
    // truncated parquet under `out`.
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = out.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let written = (|| {
        let env_state = vec![(
            rail_policy::dataset::ENVIRONMENT_STATE.to_string(),
            vec!["goal_x".to_string(), "goal_y".to_string()],
        )];
        let mut w = DatasetWriter::with_extra_features(&tmp, &meta, env_state)?;
        let mut failed = None;
        for_each_demonstration_with(layout, walls, steps, noise, &mut rng, |d| {
            if failed.is_some() || d.actions.is_empty() {
                return;
            }
            // The policy's observation `[x, y, vx, vy, gx, gy]`, split as LeRobot keeps it:
            // the ball's state, then the goal as the environment state.
            let obs: Vec<Vec<f32>> = d.states[..d.actions.len()]
                .iter()
                .map(|s| crate::maze::policy_observation(s, d.goal))
                .collect();
            let ep = EpisodeData {
                observation: obs.iter().map(|o| o[..4].to_vec()).collect(),
                action: if intended { &d.intended } else { &d.actions }
                    .iter()
                    .map(|a| vec![a[0] as f32, a[1] as f32])
                    .collect(),
                task: TASK.to_string(),
            };
            let goal: Vec<Vec<f32>> = obs.iter().map(|o| o[4..].to_vec()).collect();
            match w.push_with_extra(&ep, &[goal]) {
                Ok(()) => pb.set_position(w.frames() as u64),
                Err(e) => failed = Some(e),
            }
        });
        if let Some(e) = failed {
            return Err(e);
        }
        let counts = w.finish()?;
        // `out` may exist empty (checked by the caller); rename needs it gone.
        if out.is_dir() {
            std::fs::remove_dir(out).map_err(|e| DatasetError::Io {
                path: out.to_path_buf(),
                source: e,
            })?;
        }
        std::fs::rename(&tmp, out).map_err(|e| DatasetError::Io {
            path: out.to_path_buf(),
            source: e,
        })?;
        Ok(counts)
    })();
    pb.finish();
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    written
}
