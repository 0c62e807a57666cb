//! LeRobotDataset v3.0 on disk (../shared/specs/policies.md):
//!
//! ```text
//! DIR/meta/info.json                          codebase_version "v3.0", fps, features, paths
//! DIR/meta/stats.json                         per feature: min, max, mean, std, count
//! DIR/meta/tasks.parquet                      task_index, task
//! DIR/meta/episodes/chunk-000/file-000.parquet episode_index, tasks, length, data/chunk_index,
//!                                             data/file_index, dataset_from_index, dataset_to_index
//! DIR/data/chunk-000/file-000.parquet         observation.state, action (fixed-size lists of
//!                                             float32), timestamp, frame_index, episode_index,
//!                                             index, task_index
//! ```
//! Many episodes share a data file; a new file starts after [`FRAMES_PER_FILE`] frames.

use arrow_array::builder::{FixedSizeListBuilder, Float32Builder, ListBuilder, StringBuilder};
use arrow_array::{Array, ArrayRef, FixedSizeListArray, Float32Array, Int64Array, ListArray, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use serde_json::{json, Value};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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

fn vector_column(rows: &[&Vec<f32>], dim: usize) -> ArrayRef {
    let mut b = FixedSizeListBuilder::new(Float32Builder::with_capacity(rows.len() * dim), dim as i32)
        .with_field(Arc::new(Field::new("item", DataType::Float32, true)));
    for r in rows {
        b.values().append_slice(r);
        b.append(true);
    }
    Arc::new(b.finish())
}

/// Per-dimension statistics in LeRobot's stats.json form.
fn stats(rows: impl Iterator<Item = Vec<f64>> + Clone, dim: usize) -> Value {
    let n = rows.clone().count().max(1) as f64;
    let mut min = vec![f64::INFINITY; dim];
    let mut max = vec![f64::NEG_INFINITY; dim];
    let mut mean = vec![0.0; dim];
    for r in rows.clone() {
        for k in 0..dim {
            min[k] = min[k].min(r[k]);
            max[k] = max[k].max(r[k]);
            mean[k] += r[k] / n;
        }
    }
    let mut var = vec![0.0; dim];
    for r in rows.clone() {
        for k in 0..dim {
            var[k] += (r[k] - mean[k]).powi(2) / n;
        }
    }
    let std: Vec<f64> = var.iter().map(|v| v.sqrt()).collect();
    json!({"min": min, "max": max, "mean": mean, "std": std, "count": [rows.count()]})
}

/// Write `episodes` as a LeRobotDataset v3.0 under `dir`; `progress(frames_written)` is
/// called after every episode.
pub fn write_dataset(
    dir: &Path,
    meta: &DatasetMeta,
    episodes: &[EpisodeData],
    mut progress: impl FnMut(usize),
) -> Result<(), DatasetError> {
    let (od, ad) = (meta.observation_names.len(), meta.action_names.len());
    for (e, ep) in episodes.iter().enumerate() {
        if ep.observation.len() != ep.action.len() {
            return Err(fmt(
                dir,
                format!(
                    "episode {e}: {} observations but {} actions",
                    ep.observation.len(),
                    ep.action.len()
                ),
            ));
        }
        if let Some(r) = ep.observation.iter().position(|o| o.len() != od) {
            return Err(fmt(
                dir,
                format!(
                    "episode {e} frame {r}: observation has {} values, expected {od}",
                    ep.observation[r].len()
                ),
            ));
        }
        if let Some(r) = ep.action.iter().position(|a| a.len() != ad) {
            return Err(fmt(
                dir,
                format!(
                    "episode {e} frame {r}: action has {} values, expected {ad}",
                    ep.action[r].len()
                ),
            ));
        }
    }
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut tasks: Vec<String> = Vec::new();
    for ep in episodes {
        if !tasks.contains(&ep.task) {
            tasks.push(ep.task.clone());
        }
    }
    let schema = Arc::new(Schema::new(vec![
        Field::new(
            "observation.state",
            DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, true)), od as i32),
            false,
        ),
        Field::new(
            "action",
            DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, true)), ad as i32),
            false,
        ),
        Field::new("timestamp", DataType::Float32, false),
        Field::new("frame_index", DataType::Int64, false),
        Field::new("episode_index", DataType::Int64, false),
        Field::new("index", DataType::Int64, false),
        Field::new("task_index", DataType::Int64, false),
    ]));
    // Episode rows of the meta table.
    let mut ep_rows: Vec<(usize, usize, usize, usize, usize)> = Vec::new(); // (len, chunk, file, from, to)
    let mut file_eps: Vec<usize> = Vec::new();
    let (mut file_index, mut global, mut written) = (0usize, 0usize, 0usize);
    let flush = |file_index: usize, eps: &[usize], start: usize| -> Result<(), DatasetError> {
        if eps.is_empty() {
            return Ok(());
        }
        let (mut obs, mut act) = (Vec::new(), Vec::new());
        let (mut ts, mut fi, mut ei, mut gi, mut ti) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut g = start;
        for &e in eps {
            let ep = &episodes[e];
            let task = tasks.iter().position(|t| *t == ep.task).unwrap() as i64;
            for f in 0..ep.observation.len() {
                obs.push(&ep.observation[f]);
                act.push(&ep.action[f]);
                ts.push((f as f64 / meta.fps) as f32);
                fi.push(f as i64);
                ei.push(e as i64);
                gi.push(g as i64);
                ti.push(task);
                g += 1;
            }
        }
        let cols: Vec<ArrayRef> = vec![
            vector_column(&obs, od),
            vector_column(&act, ad),
            Arc::new(Float32Array::from(ts)),
            Arc::new(Int64Array::from(fi)),
            Arc::new(Int64Array::from(ei)),
            Arc::new(Int64Array::from(gi)),
            Arc::new(Int64Array::from(ti)),
        ];
        let batch = RecordBatch::try_new(schema.clone(), cols).map_err(|e| fmt(dir, e))?;
        write_batch(
            &dir.join(data_path(file_index / CHUNKS_SIZE, file_index % CHUNKS_SIZE)),
            &batch,
        )
    };
    let mut file_start = 0;
    for (e, ep) in episodes.iter().enumerate() {
        if written > 0 && written + ep.observation.len() > FRAMES_PER_FILE {
            flush(file_index, &file_eps, file_start)?;
            file_eps.clear();
            file_index += 1;
            written = 0;
            file_start = global;
        }
        ep_rows.push((
            ep.observation.len(),
            file_index / CHUNKS_SIZE,
            file_index % CHUNKS_SIZE,
            global,
            global + ep.observation.len(),
        ));
        file_eps.push(e);
        global += ep.observation.len();
        written += ep.observation.len();
        progress(global);
    }
    flush(file_index, &file_eps, file_start)?;

    // meta/episodes
    let mut task_lists = ListBuilder::new(StringBuilder::new());
    for ep in episodes {
        task_lists.values().append_value(&ep.task);
        task_lists.append(true);
    }
    type EpisodeRow = (usize, usize, usize, usize, usize);
    let i64col = |f: &dyn Fn(&EpisodeRow) -> usize| -> ArrayRef {
        Arc::new(Int64Array::from(
            ep_rows.iter().map(|r| f(r) as i64).collect::<Vec<_>>(),
        ))
    };
    let n = episodes.len();
    let ep_cols: Vec<(&str, ArrayRef)> = vec![
        (
            "episode_index",
            Arc::new(Int64Array::from((0..n as i64).collect::<Vec<_>>())),
        ),
        ("tasks", Arc::new(task_lists.finish())),
        ("length", i64col(&|r| r.0)),
        ("data/chunk_index", i64col(&|r| r.1)),
        ("data/file_index", i64col(&|r| r.2)),
        ("dataset_from_index", i64col(&|r| r.3)),
        ("dataset_to_index", i64col(&|r| r.4)),
        ("meta/episodes/chunk_index", i64col(&|_| 0)),
        ("meta/episodes/file_index", i64col(&|_| 0)),
    ];
    let batch = RecordBatch::try_from_iter(ep_cols).map_err(|e| fmt(dir, e))?;
    write_batch(&dir.join("meta/episodes/chunk-000/file-000.parquet"), &batch)?;
    // meta/tasks: LeRobot reads it with pandas and looks tasks up by the row's index label,
    // so the pandas metadata makes `task` the index.
    let pandas_meta = json!({
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "rail", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.0.0"
    });
    let task_schema = Arc::new(
        Schema::new(vec![
            Field::new("task_index", DataType::Int64, false),
            Field::new("task", DataType::Utf8, false),
        ])
        .with_metadata(std::collections::HashMap::from([(
            "pandas".to_string(),
            pandas_meta.to_string(),
        )])),
    );
    let batch = RecordBatch::try_new(
        task_schema,
        vec![
            Arc::new(Int64Array::from((0..tasks.len() as i64).collect::<Vec<_>>())) as ArrayRef,
            Arc::new(StringArray::from(tasks.clone())) as ArrayRef,
        ],
    )
    .map_err(|e| fmt(dir, e))?;
    write_batch(&dir.join("meta/tasks.parquet"), &batch)?;
    // meta/stats.json
    let frames = || episodes.iter().flat_map(|e| e.observation.iter().zip(&e.action));
    let obs_stats = stats(frames().map(|(o, _)| o.iter().map(|&x| x as f64).collect()), od);
    let act_stats = stats(frames().map(|(_, a)| a.iter().map(|&x| x as f64).collect()), ad);
    let stats_json = json!({"observation.state": obs_stats, "action": act_stats});
    let p = dir.join("meta/stats.json");
    std::fs::write(&p, serde_json::to_string_pretty(&stats_json).unwrap()).map_err(io(&p))?;
    // meta/info.json
    let scalar = |dtype: &str| json!({"dtype": dtype, "shape": [1], "names": null});
    let info = json!({
        "codebase_version": "v3.0",
        "robot_type": meta.robot_type,
        "total_episodes": n,
        "total_frames": global,
        "total_tasks": tasks.len(),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": meta.fps,
        "splits": {"train": format!("0:{n}")},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": null,
        "features": {
            "observation.state": {"dtype": "float32", "shape": [od], "names": meta.observation_names},
            "action": {"dtype": "float32", "shape": [ad], "names": meta.action_names},
            "timestamp": scalar("float32"),
            "frame_index": scalar("int64"),
            "episode_index": scalar("int64"),
            "index": scalar("int64"),
            "task_index": scalar("int64"),
        }
    });
    let p = dir.join("meta/info.json");
    std::fs::write(&p, serde_json::to_string_pretty(&info).unwrap()).map_err(io(&p))?;
    Ok(())
}

fn read_batches(path: &Path) -> Result<Vec<RecordBatch>, DatasetError> {
    let f = File::open(path).map_err(io(path))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(f)
        .map_err(|e| fmt(path, e))?
        .build()
        .map_err(|e| fmt(path, e))?;
    reader.collect::<Result<Vec<_>, _>>().map_err(|e| fmt(path, e))
}

fn column<'a, T: 'static>(b: &'a RecordBatch, name: &str, path: &Path) -> Result<&'a T, DatasetError> {
    b.column_by_name(name)
        .ok_or_else(|| fmt(path, format!("missing column {name}")))?
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| fmt(path, format!("column {name} has an unexpected type")))
}

/// Rows of a vector column (fixed-size or variable lists of float32).
fn vector_rows(b: &RecordBatch, name: &str, path: &Path) -> Result<Vec<Vec<f32>>, DatasetError> {
    let col = b
        .column_by_name(name)
        .ok_or_else(|| fmt(path, format!("missing column {name}")))?;
    let rows = |values: &dyn Array, offsets: Vec<(usize, usize)>| -> Result<Vec<Vec<f32>>, DatasetError> {
        let v = values
            .as_any()
            .downcast_ref::<Float32Array>()
            .ok_or_else(|| fmt(path, format!("column {name}: expected float32 values")))?;
        Ok(offsets
            .into_iter()
            .map(|(s, l)| v.values()[s..s + l].to_vec())
            .collect())
    };
    if let Some(a) = col.as_any().downcast_ref::<FixedSizeListArray>() {
        let l = a.value_length() as usize;
        return rows(
            a.values().as_ref(),
            (0..a.len()).map(|i| ((a.offset() + i) * l, l)).collect(),
        );
    }
    if let Some(a) = col.as_any().downcast_ref::<ListArray>() {
        let o = a.value_offsets();
        return rows(
            a.values().as_ref(),
            (0..a.len())
                .map(|i| (o[i] as usize, (o[i + 1] - o[i]) as usize))
                .collect(),
        );
    }
    Err(fmt(path, format!("column {name} is not a list of float32")))
}

fn names(info: &Value, feature: &str, path: &Path) -> Result<Vec<String>, DatasetError> {
    let f = &info["features"][feature];
    let dim = f["shape"][0]
        .as_u64()
        .ok_or_else(|| fmt(path, format!("features.{feature}.shape missing")))? as usize;
    Ok(match f["names"].as_array() {
        Some(a) => a.iter().map(|n| n.as_str().unwrap_or("").to_string()).collect(),
        None => (0..dim).map(|i| format!("{feature}_{i}")).collect(),
    })
}

/// Read a LeRobotDataset v3.0 directory (the layout [`write_dataset`] writes; also data
/// files whose vectors are variable-length lists).
pub fn read_dataset(dir: &Path) -> Result<Dataset, DatasetError> {
    let info_path = dir.join("meta/info.json");
    let text = std::fs::read_to_string(&info_path).map_err(io(&info_path))?;
    let info: Value = serde_json::from_str(&text).map_err(|e| fmt(&info_path, e))?;
    match info["codebase_version"].as_str() {
        Some(v) if v.starts_with("v3") => {}
        other => {
            return Err(fmt(
                &info_path,
                format!(
                    "codebase_version {}: only v3.x datasets are supported",
                    other.unwrap_or("(missing)")
                ),
            ))
        }
    }
    let meta = DatasetMeta {
        fps: info["fps"].as_f64().ok_or_else(|| fmt(&info_path, "fps missing"))?,
        robot_type: info["robot_type"].as_str().unwrap_or("").to_string(),
        observation_names: names(&info, "observation.state", &info_path)?,
        action_names: names(&info, "action", &info_path)?,
    };
    let tasks_path = dir.join("meta/tasks.parquet");
    let mut tasks: Vec<(i64, String)> = Vec::new();
    for b in read_batches(&tasks_path)? {
        let ti = column::<Int64Array>(&b, "task_index", &tasks_path)?;
        let t = column::<StringArray>(&b, "task", &tasks_path)?;
        tasks.extend((0..b.num_rows()).map(|i| (ti.value(i), t.value(i).to_string())));
    }
    // Data files in order.
    let mut files: Vec<PathBuf> = Vec::new();
    let data = dir.join("data");
    let mut chunks: Vec<PathBuf> = std::fs::read_dir(&data)
        .map_err(io(&data))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    chunks.sort();
    for c in chunks {
        let mut fs: Vec<PathBuf> = std::fs::read_dir(&c)
            .map_err(io(&c))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "parquet"))
            .collect();
        fs.sort();
        files.extend(fs);
    }
    let mut episodes: Vec<EpisodeData> = Vec::new();
    for path in &files {
        for b in read_batches(path)? {
            let obs = vector_rows(&b, "observation.state", path)?;
            let act = vector_rows(&b, "action", path)?;
            let ei = column::<Int64Array>(&b, "episode_index", path)?;
            let ti = column::<Int64Array>(&b, "task_index", path)?;
            for r in 0..b.num_rows() {
                let e = ei.value(r) as usize;
                while episodes.len() <= e {
                    episodes.push(EpisodeData {
                        observation: Vec::new(),
                        action: Vec::new(),
                        task: String::new(),
                    });
                }
                let ep = &mut episodes[e];
                if ep.observation.is_empty() {
                    ep.task = tasks
                        .iter()
                        .find(|t| t.0 == ti.value(r))
                        .map(|t| t.1.clone())
                        .unwrap_or_default();
                }
                ep.observation.push(obs[r].clone());
                ep.action.push(act[r].clone());
            }
        }
    }
    Ok(Dataset { meta, info, episodes })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let dir = std::env::temp_dir().join(format!("rail-dataset-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let meta = DatasetMeta {
            fps: 100.0,
            robot_type: "point_maze".into(),
            observation_names: vec!["x".into(), "y".into(), "vx".into()],
            action_names: vec!["fx".into(), "fy".into()],
        };
        let ep = |n: usize, s: f32, task: &str| EpisodeData {
            observation: (0..n).map(|i| vec![s + i as f32, -(i as f32), 0.5]).collect(),
            action: (0..n).map(|i| vec![i as f32 * 0.1, 1.0]).collect(),
            task: task.into(),
        };
        let eps = vec![ep(5, 0.0, "reach a"), ep(3, 10.0, "reach b"), ep(4, 20.0, "reach a")];
        let mut calls = 0;
        write_dataset(&dir, &meta, &eps, |_| calls += 1).unwrap();
        assert_eq!(calls, 3);
        let back = read_dataset(&dir).unwrap();
        assert_eq!(back.meta, meta);
        assert_eq!(back.episodes, eps);
        assert_eq!(back.info["total_frames"], 12);
        assert_eq!(back.info["total_tasks"], 2);
        let stats: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("meta/stats.json")).unwrap()).unwrap();
        assert_eq!(stats["action"]["max"][1], 1.0);
        assert_eq!(stats["observation.state"]["count"][0], 12);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bad_shapes_and_missing_dirs_are_errors() {
        let meta = DatasetMeta {
            fps: 10.0,
            robot_type: "x".into(),
            observation_names: vec!["a".into()],
            action_names: vec!["b".into()],
        };
        let bad = vec![EpisodeData {
            observation: vec![vec![1.0, 2.0]],
            action: vec![vec![0.0]],
            task: "t".into(),
        }];
        let dir = std::env::temp_dir().join(format!("rail-dataset-bad-{}", std::process::id()));
        let e = write_dataset(&dir, &meta, &bad, |_| {}).unwrap_err().to_string();
        assert!(e.contains("observation has 2 values"), "{e}");
        let e = read_dataset(Path::new("/no/such/dataset")).unwrap_err().to_string();
        assert!(e.contains("info.json"), "{e}");
    }
}
