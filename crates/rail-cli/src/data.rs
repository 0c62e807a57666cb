//! `rail data maze`: demonstrations of the D4RL waypoint expert written as a
//! LeRobotDataset v3.0 (goal-conditioned observation `[x, y, vx, vy, gx, gy]`, action
//! `[fx, fy]`, 100 fps).

use indicatif::{ProgressBar, ProgressStyle};
use rail_env::{generate_demonstrations, MazeLayout};
use rail_policy::dataset::{write_dataset, DatasetError, DatasetMeta, EpisodeData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

pub const TASK: &str = "reach the goal";

/// Memory one frame costs while a dataset is generated and written (estimate: the simulated
/// state and action, the episode's observation and action vectors, the parquet columns and
/// their encoded buffer).
pub const BYTES_PER_FRAME: f64 = 320.0;

/// Generate `steps` steps of demonstrations and write them; returns (episodes, frames).
pub fn write_maze_dataset(
    layout: &MazeLayout,
    maze: &str,
    steps: usize,
    noise: f64,
    seed: u64,
    out: &Path,
) -> Result<(usize, usize), DatasetError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let demos = generate_demonstrations(layout, steps, noise, &mut rng);
    let episodes: Vec<EpisodeData> = demos
        .iter()
        .filter(|d| !d.actions.is_empty())
        .map(|d| EpisodeData {
            observation: d.states[..d.actions.len()]
                .iter()
                .map(|s| crate::maze::policy_observation(s, d.goal))
                .collect(),
            action: d.actions.iter().map(|a| vec![a[0] as f32, a[1] as f32]).collect(),
            task: TASK.to_string(),
        })
        .collect();
    let frames: usize = episodes.iter().map(|e| e.action.len()).sum();
    let meta = DatasetMeta {
        fps: 100.0,
        robot_type: format!("point_maze_{maze}"),
        observation_names: ["x", "y", "vx", "vy", "goal_x", "goal_y"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        action_names: vec!["fx".into(), "fy".into()],
    };
    let pb = ProgressBar::new(frames as u64);
    pb.set_style(ProgressStyle::with_template("writing {bar:40} {pos}/{len} frames ({elapsed})").unwrap());
    // Written into a temporary sibling, then renamed: a full disk or a kill leaves no
    // truncated parquet under `out`.
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = out.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let written = write_dataset(&tmp, &meta, &episodes, |n| pb.set_position(n as u64)).and_then(|()| {
        // `out` may exist empty (checked by the caller); rename needs it gone.
        if out.is_dir() {
            std::fs::remove_dir(out).map_err(|e| DatasetError::Io { path: out.to_path_buf(), source: e })?;
        }
        std::fs::rename(&tmp, out).map_err(|e| DatasetError::Io { path: out.to_path_buf(), source: e })
    });
    pb.finish_and_clear();
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    written?;
    Ok((episodes.len(), frames))
}
