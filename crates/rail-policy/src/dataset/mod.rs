//! LeRobotDataset v3.0 on disk (../shared/specs/policies.md):
//!
//! ```text
//! DIR/meta/info.json                          codebase_version "v3.0", fps, features, paths
//! DIR/meta/stats.json                         per feature (index columns too): min, max, mean,
//!                                             std, count, q01, q10, q50, q90, q99 (stats.rs)
//! DIR/meta/tasks.parquet                      task_index, task
//! DIR/meta/episodes/chunk-000/file-000.parquet episode_index, tasks, length, data/chunk_index,
//!                                             data/file_index, dataset_from_index, dataset_to_index,
//!                                             stats/{feature}/{stat} per episode
//! DIR/data/chunk-000/file-000.parquet         observation.state, action (fixed-size lists of
//!                                             float32), timestamp, frame_index, episode_index,
//!                                             index, task_index
//! ```
//! Many episodes share a data file; a new file starts after [`FRAMES_PER_FILE`] frames.

use arrow_array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use serde_json::Value;
use std::fs::File;
use std::path::{Path, PathBuf};

/// Frames per data file before a new file is started.
pub const FRAMES_PER_FILE: usize = 1_000_000;
/// Files per chunk directory (LeRobot's `chunks_size`).
pub const CHUNKS_SIZE: usize = 1000;

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn fmt(path: &Path, msg: impl std::fmt::Display) -> DatasetError {
    DatasetError::Format {
        path: path.to_path_buf(),
        msg: msg.to_string(),
    }
}

/// One episode: observations and actions per frame, and its task.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeData {
    pub observation: Vec<Vec<f32>>,
    pub action: Vec<Vec<f32>>,
    pub task: String,
}

/// What describes a dataset besides its frames.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetMeta {
    pub fps: f64,
    pub robot_type: String,
    pub observation_names: Vec<String>,
    pub action_names: Vec<String>,
}

/// A dataset read back: its meta and its episodes in index order.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    pub meta: DatasetMeta,
    pub info: Value,
    pub episodes: Vec<EpisodeData>,
}

fn data_path(chunk: usize, file: usize) -> String {
    format!("data/chunk-{chunk:03}/file-{file:03}.parquet")
}

fn write_batch(path: &Path, batch: &RecordBatch) -> Result<(), DatasetError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let f = File::create(path).map_err(io(path))?;
    let props = WriterProperties::builder().set_compression(Compression::SNAPPY).build();
    let mut w = ArrowWriter::try_new(f, batch.schema(), Some(props)).map_err(|e| fmt(path, e))?;
    w.write(batch).map_err(|e| fmt(path, e))?;
    w.close().map_err(|e| fmt(path, e))?;
    Ok(())
}

mod read;
mod stats;
#[cfg(test)]
mod tests;
mod write;

pub use read::*;
pub use write::*;
