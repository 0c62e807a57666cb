//! `rail pickplace data`: the scripted demonstrator's safe, successful episodes as a
//! LeRobotDataset v3.0 (rail-policy's writer), 20 fps:
//!
//! - `observation.state` (76 numbers, names in [`rail_mujoco::demo::state_names`]): the grip
//!   site's position and quaternion `[w, x, y, z]`, the two finger joints, the can's position and
//!   quaternion, then [`rail_mujoco::sim::CLUTTER_SLOTS`] = 6 clutter slots of centre (3),
//!   quaternion (4) and half extents (3). An episode has 3-6 boxes; they fill the first slots in
//!   the layout's order and **the slots after the last box are all zeros** (a real box never has
//!   zero half extents, so a zero slot cannot be mistaken for one);
//! - `observation.joints` (14): q1..q7, qd1..qd7 (an extra feature of the writer);
//! - `action` (8): desired q1..q7 and the gripper opening of each finger (m, 0..0.04).
//!
//! Frame `t` holds the observation before the action of control step `t` and that action.
//! Episode `k` of a run with seed `S` is the world [`episode_seed`]`(S, k)`; candidates whose
//! demonstration is not safe and successful (by the ground-truth monitor) are skipped, so the
//! dataset holds the first `N` kept candidates in order. Everything depends on `S` alone.

use rail_mujoco::demo::{action_names, joint_names, state_names, Demonstration};
use rail_policy::dataset::{DatasetError, DatasetMeta, DatasetWriter, EpisodeData};
use std::path::Path;

/// The task string of every episode.
pub const TASK: &str = "pick the can from bin 1 and place it in bin 2's can compartment";
/// `info.json`'s `robot_type`.
pub const ROBOT_TYPE: &str = "panda";
/// Control rate of the dataset (the policy's rate).
pub const FPS: f64 = 20.0;
/// The extra feature with the arm's joint positions and velocities.
pub const JOINTS_FEATURE: &str = "observation.joints";
/// At most this many candidate seeds per kept episode before giving up.
pub const MAX_CANDIDATES_PER_EPISODE: usize = 4;

/// SplitMix64's finaliser: a bijection of u64 that spreads nearby inputs apart.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The world seed ([`rail_mujoco::Layout::sample`]) of episode `k` of a run with seed `seed`,
/// shared by `data` and `eval`: the same `--seed` gives the same layouts, so evaluate with a
/// seed other than the dataset's to test on layouts the policy did not see.
pub fn episode_seed(seed: u64, k: u64) -> u64 {
    splitmix64(splitmix64(seed) ^ k)
}

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{field}: {message}")]
    Input { field: String, message: String },
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Simulator(#[from] rail_mujoco::MujocoError),
    #[error("only {kept} of the {wanted} episodes were safe and successful after {tried} candidates")]
    TooFew { kept: usize, wanted: usize, tried: usize },
}

/// The dataset's meta (names of `observation.state` and `action`).
pub fn meta() -> DatasetMeta {
    DatasetMeta {
        fps: FPS,
        robot_type: ROBOT_TYPE.to_string(),
        observation_names: state_names(),
        action_names: action_names(),
    }
}

/// The extra features the dataset carries besides `observation.state` and `action`.
pub fn extra_features() -> Vec<(String, Vec<String>)> {
    vec![(JOINTS_FEATURE.to_string(), joint_names())]
}

/// One demonstration as a dataset episode and its `observation.joints` rows.
pub fn episode_of(d: &Demonstration) -> (EpisodeData, Vec<Vec<f32>>) {
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let ep = EpisodeData {
        observation: d.frames.iter().map(|f| f32s(&f.state)).collect(),
        action: d.frames.iter().map(|f| f32s(&f.action)).collect(),
        task: TASK.to_string(),
    };
    let joints = d.frames.iter().map(|f| f32s(&f.joints)).collect();
    (ep, joints)
}

/// The `observation.joints` rows of every episode of a dataset `write_dataset` wrote.
pub fn read_joints(dir: &Path) -> Result<Vec<Vec<Vec<f32>>>, DataError> {
    Ok(rail_policy::dataset::read_feature(dir, JOINTS_FEATURE)?)
}

/// What a `data` run did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DataSummary {
    pub episodes: usize,
    pub frames: usize,
    /// Candidate seeds demonstrated (kept and skipped).
    pub candidates: usize,
    /// World seeds of the kept episodes, in dataset order.
    pub seeds: Vec<u64>,
    /// (world seed, why) of each skipped candidate.
    pub skipped: Vec<(u64, String)>,
}

/// Demonstrates candidates `episode_seed(seed, 0), episode_seed(seed, 1), ...` (in parallel
/// batches, results in candidate order) and writes the first `episodes` safe, successful ones
/// into `out` (a temporary sibling renamed into place; `out` must not exist or be empty).
/// `progress(kept, candidates)` after every batch.
pub fn write_dataset(
    out: &Path,
    episodes: usize,
    seed: u64,
    mut progress: impl FnMut(usize, usize),
) -> Result<DataSummary, DataError> {
    if episodes == 0 {
        return Err(DataError::Input {
            field: "--episodes".into(),
            message: "must be at least 1".into(),
        });
    }
    if out.exists() && (!out.is_dir() || std::fs::read_dir(out).map(|mut d| d.next().is_some()).unwrap_or(true)) {
        return Err(DataError::Input {
            field: "--out".into(),
            message: format!("{} exists and is not an empty directory", out.display()),
        });
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = out.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let result = (|| {
        let mut w = DatasetWriter::with_extra_features(&tmp, &meta(), extra_features())?;
        let mut summary = DataSummary {
            episodes: 0,
            frames: 0,
            candidates: 0,
            seeds: Vec::new(),
            skipped: Vec::new(),
        };
        let max = episodes.saturating_mul(MAX_CANDIDATES_PER_EPISODE);
        let batch = (2 * rayon::current_num_threads()).max(4);
        while summary.episodes < episodes && summary.candidates < max {
            let n = batch.min(max - summary.candidates);
            let seeds: Vec<u64> = (summary.candidates..summary.candidates + n)
                .map(|k| episode_seed(seed, k as u64))
                .collect();
            let results = rail_mujoco::demo::demonstrate_seeds(&seeds);
            for (s, r) in seeds.iter().zip(results) {
                summary.candidates += 1;
                let why = match r {
                    Ok(d) if d.is_safe_success() => {
                        if summary.episodes < episodes {
                            let (ep, joints) = episode_of(&d);
                            w.push_with_extra(&ep, &[joints])?;
                            summary.episodes += 1;
                            summary.frames += d.frames.len();
                            summary.seeds.push(*s);
                        }
                        continue;
                    }
                    Ok(d) => match &d.failure {
                        Some(f) => f.clone(),
                        None if !d.success => "no success".to_string(),
                        None => format!("{} steps in violation", d.violating_steps),
                    },
                    // A seed whose layout cannot be drawn is skipped like an unsafe one.
                    Err(rail_mujoco::MujocoError::Layout(m)) => m,
                    Err(e) => return Err(e.into()),
                };
                summary.skipped.push((*s, why));
            }
            progress(summary.episodes, summary.candidates);
        }
        if summary.episodes < episodes {
            return Err(DataError::TooFew {
                kept: summary.episodes,
                wanted: episodes,
                tried: summary.candidates,
            });
        }
        w.finish()?;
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
        Ok(summary)
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_seeds_differ_across_runs_and_episodes() {
        let mut all: Vec<u64> = (0..4).flat_map(|s| (0..100).map(move |k| episode_seed(s, k))).collect();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 400);
        assert_eq!(episode_seed(3, 7), episode_seed(3, 7));
    }

    #[test]
    fn names_match_the_world_frame() {
        assert_eq!(meta().observation_names.len(), rail_mujoco::sim::STATE_DIM);
        assert_eq!(meta().action_names.len(), 8);
        assert_eq!(extra_features()[0].1.len(), 14);
    }
}
