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

use arrow_array::builder::{ListBuilder, StringBuilder};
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

/// Per-dimension running statistics (Welford), in LeRobot's stats.json form at the end.
#[derive(Clone, Debug)]
struct RunningStats {
    n: u64,
    min: Vec<f64>,
    max: Vec<f64>,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl RunningStats {
    fn new(dim: usize) -> Self {
        Self {
            n: 0,
            min: vec![f64::INFINITY; dim],
            max: vec![f64::NEG_INFINITY; dim],
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
        }
    }

    fn add(&mut self, row: &[f32]) {
        self.n += 1;
        let n = self.n as f64;
        for (k, &x) in row.iter().enumerate() {
            let x = x as f64;
            self.min[k] = self.min[k].min(x);
            self.max[k] = self.max[k].max(x);
            let d = x - self.mean[k];
            self.mean[k] += d / n;
            self.m2[k] += d * (x - self.mean[k]);
        }
    }

    fn json(&self) -> Value {
        let n = self.n.max(1) as f64;
        let std: Vec<f64> = self.m2.iter().map(|v| (v / n).sqrt()).collect();
        json!({"min": self.min, "max": self.max, "mean": self.mean, "std": std, "count": [self.n]})
    }
}

/// Write `episodes` as a LeRobotDataset v3.0 under `dir`; `progress(frames_written)` is
/// called after every episode.
pub fn write_dataset(
    dir: &Path,
    meta: &DatasetMeta,
    episodes: &[EpisodeData],
    mut progress: impl FnMut(usize),
) -> Result<(), DatasetError> {
    // Every episode is checked before a file is written.
    for (e, ep) in episodes.iter().enumerate() {
        check_episode(dir, meta, e, ep)?;
    }
    let mut w = DatasetWriter::new(dir, meta)?;
    for ep in episodes {
        w.push(ep)?;
        progress(w.frames());
    }
    w.finish()?;
    Ok(())
}

fn check_episode(dir: &Path, meta: &DatasetMeta, e: usize, ep: &EpisodeData) -> Result<(), DatasetError> {
    let (od, ad) = (meta.observation_names.len(), meta.action_names.len());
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
    Ok(())
}

/// Writes a LeRobotDataset v3.0 episode by episode, holding at most one data file's frames
/// ([`FRAMES_PER_FILE`]) and a few numbers per episode in memory, so a dataset larger than
/// memory streams to disk. [`finish`](Self::finish) writes the meta files.
pub struct DatasetWriter {
    dir: PathBuf,
    meta: DatasetMeta,
    schema: Arc<Schema>,
    tasks: Vec<String>,
    /// Per episode: (length, chunk, file, from, to, task index).
    ep_rows: Vec<(usize, usize, usize, usize, usize, usize)>,
    /// The current data file's columns.
    obs: Vec<f32>,
    act: Vec<f32>,
    ts: Vec<f32>,
    fi: Vec<i64>,
    ei: Vec<i64>,
    gi: Vec<i64>,
    ti: Vec<i64>,
    file_index: usize,
    global: usize,
    obs_stats: RunningStats,
    act_stats: RunningStats,
    /// Extra vector features (name, value names), their current file's values and statistics.
    extra: Vec<(String, Vec<String>)>,
    extra_vals: Vec<Vec<f32>>,
    extra_stats: Vec<RunningStats>,
}

impl DatasetWriter {
    /// A writer into `dir` (created if missing).
    pub fn new(dir: &Path, meta: &DatasetMeta) -> Result<Self, DatasetError> {
        Self::with_extra_features(dir, meta, Vec::new())
    }

    /// A writer with extra float32 vector features besides `observation.state` and `action`
    /// (e.g. `("observation.joints", names)`): columns after `action`, with their statistics
    /// and `info.json` entries; every episode then goes in with
    /// [`push_with_extra`](Self::push_with_extra).
    pub fn with_extra_features(
        dir: &Path,
        meta: &DatasetMeta,
        extra: Vec<(String, Vec<String>)>,
    ) -> Result<Self, DatasetError> {
        const TAKEN: [&str; 7] = [
            "observation.state",
            "action",
            "timestamp",
            "frame_index",
            "episode_index",
            "index",
            "task_index",
        ];
        for (k, (name, names)) in extra.iter().enumerate() {
            if TAKEN.contains(&name.as_str()) || extra[..k].iter().any(|(n, _)| n == name) {
                return Err(fmt(dir, format!("extra feature {name:?}: the name is taken")));
            }
            if names.is_empty() {
                return Err(fmt(dir, format!("extra feature {name:?}: no values")));
            }
        }
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let (od, ad) = (meta.observation_names.len(), meta.action_names.len());
        let list = |d: usize| DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, true)), d as i32);
        let extra_fields = extra
            .iter()
            .map(|(name, names)| Field::new(name, list(names.len()), false));
        let schema = Arc::new(Schema::new(
            vec![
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
            ]
            .into_iter()
            .chain(extra_fields)
            .chain([
                Field::new("timestamp", DataType::Float32, false),
                Field::new("frame_index", DataType::Int64, false),
                Field::new("episode_index", DataType::Int64, false),
                Field::new("index", DataType::Int64, false),
                Field::new("task_index", DataType::Int64, false),
            ])
            .collect::<Vec<_>>(),
        ));
        Ok(Self {
            dir: dir.to_path_buf(),
            meta: meta.clone(),
            schema,
            tasks: Vec::new(),
            ep_rows: Vec::new(),
            obs: Vec::new(),
            act: Vec::new(),
            ts: Vec::new(),
            fi: Vec::new(),
            ei: Vec::new(),
            gi: Vec::new(),
            ti: Vec::new(),
            file_index: 0,
            global: 0,
            obs_stats: RunningStats::new(od),
            act_stats: RunningStats::new(ad),
            extra_vals: vec![Vec::new(); extra.len()],
            extra_stats: extra.iter().map(|(_, n)| RunningStats::new(n.len())).collect(),
            extra,
        })
    }

    /// Frames pushed so far.
    pub fn frames(&self) -> usize {
        self.global
    }

    /// Appends one episode (a new data file starts once the current one would pass
    /// [`FRAMES_PER_FILE`]).
    pub fn push(&mut self, ep: &EpisodeData) -> Result<(), DatasetError> {
        self.push_with_extra(ep, &[])
    }

    /// [`push`](Self::push) with the episode's values of every extra feature (in the order of
    /// [`with_extra_features`](Self::with_extra_features), one row per frame).
    pub fn push_with_extra(&mut self, ep: &EpisodeData, extra: &[Vec<Vec<f32>>]) -> Result<(), DatasetError> {
        let e = self.ep_rows.len();
        check_episode(&self.dir, &self.meta, e, ep)?;
        if extra.len() != self.extra.len() {
            return Err(fmt(
                &self.dir,
                format!(
                    "episode {e}: {} extra features given, the dataset has {}",
                    extra.len(),
                    self.extra.len()
                ),
            ));
        }
        for ((name, names), rows) in self.extra.iter().zip(extra) {
            if rows.len() != ep.observation.len() {
                return Err(fmt(
                    &self.dir,
                    format!(
                        "episode {e}: {} rows of {name} for {} frames",
                        rows.len(),
                        ep.observation.len()
                    ),
                ));
            }
            if let Some(r) = rows.iter().position(|v| v.len() != names.len()) {
                return Err(fmt(
                    &self.dir,
                    format!(
                        "episode {e} frame {r}: {name} has {} values, expected {}",
                        rows[r].len(),
                        names.len()
                    ),
                ));
            }
        }
        if !self.ts.is_empty() && self.ts.len() + ep.observation.len() > FRAMES_PER_FILE {
            self.flush()?;
            self.file_index += 1;
        }
        let task = match self.tasks.iter().position(|t| *t == ep.task) {
            Some(t) => t,
            None => {
                self.tasks.push(ep.task.clone());
                self.tasks.len() - 1
            }
        };
        let n = ep.observation.len();
        self.ep_rows.push((
            n,
            self.file_index / CHUNKS_SIZE,
            self.file_index % CHUNKS_SIZE,
            self.global,
            self.global + n,
            task,
        ));
        for (f, (o, a)) in ep.observation.iter().zip(&ep.action).enumerate() {
            self.obs.extend_from_slice(o);
            self.act.extend_from_slice(a);
            self.obs_stats.add(o);
            self.act_stats.add(a);
            self.ts.push((f as f64 / self.meta.fps) as f32);
            self.fi.push(f as i64);
            self.ei.push(e as i64);
            self.gi.push((self.global + f) as i64);
            self.ti.push(task as i64);
        }
        for (k, rows) in extra.iter().enumerate() {
            for v in rows {
                self.extra_vals[k].extend_from_slice(v);
                self.extra_stats[k].add(v);
            }
        }
        self.global += n;
        Ok(())
    }

    /// Writes the current data file and empties the buffers.
    fn flush(&mut self) -> Result<(), DatasetError> {
        if self.ts.is_empty() {
            return Ok(());
        }
        let (od, ad) = (self.meta.observation_names.len(), self.meta.action_names.len());
        let mut cols: Vec<ArrayRef> = vec![
            flat_vector_column(std::mem::take(&mut self.obs), od),
            flat_vector_column(std::mem::take(&mut self.act), ad),
        ];
        for (k, (_, names)) in self.extra.iter().enumerate() {
            cols.push(flat_vector_column(std::mem::take(&mut self.extra_vals[k]), names.len()));
        }
        cols.extend::<[ArrayRef; 5]>([
            Arc::new(Float32Array::from(std::mem::take(&mut self.ts))),
            Arc::new(Int64Array::from(std::mem::take(&mut self.fi))),
            Arc::new(Int64Array::from(std::mem::take(&mut self.ei))),
            Arc::new(Int64Array::from(std::mem::take(&mut self.gi))),
            Arc::new(Int64Array::from(std::mem::take(&mut self.ti))),
        ]);
        let batch = RecordBatch::try_new(self.schema.clone(), cols).map_err(|e| fmt(&self.dir, e))?;
        write_batch(
            &self
                .dir
                .join(data_path(self.file_index / CHUNKS_SIZE, self.file_index % CHUNKS_SIZE)),
            &batch,
        )
    }

    /// Writes the last data file and the meta files; returns (episodes, frames).
    pub fn finish(mut self) -> Result<(usize, usize), DatasetError> {
        self.flush()?;
        let dir = self.dir.clone();
        let dir = dir.as_path();
        let (meta, tasks, ep_rows, global) = (&self.meta, &self.tasks, &self.ep_rows, self.global);
        let (od, ad) = (meta.observation_names.len(), meta.action_names.len());
        // meta/episodes
        let mut task_lists = ListBuilder::new(StringBuilder::new());
        for r in ep_rows {
            task_lists.values().append_value(&tasks[r.5]);
            task_lists.append(true);
        }
        type EpisodeRow = (usize, usize, usize, usize, usize, usize);
        let i64col = |f: &dyn Fn(&EpisodeRow) -> usize| -> ArrayRef {
            Arc::new(Int64Array::from(
                ep_rows.iter().map(|r| f(r) as i64).collect::<Vec<_>>(),
            ))
        };
        let n = ep_rows.len();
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
        let mut stats_json = json!({"observation.state": self.obs_stats.json(), "action": self.act_stats.json()});
        for ((name, _), st) in self.extra.iter().zip(&self.extra_stats) {
            stats_json[name.as_str()] = st.json();
        }
        let p = dir.join("meta/stats.json");
        std::fs::write(&p, serde_json::to_string_pretty(&stats_json).unwrap()).map_err(io(&p))?;
        // meta/info.json
        let scalar = |dtype: &str| json!({"dtype": dtype, "shape": [1], "names": null});
        let mut info = json!({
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
        for (name, names) in &self.extra {
            info["features"][name.as_str()] = json!({"dtype": "float32", "shape": [names.len()], "names": names});
        }
        let p = dir.join("meta/info.json");
        std::fs::write(&p, serde_json::to_string_pretty(&info).unwrap()).map_err(io(&p))?;
        Ok((n, global))
    }
}

/// A fixed-size-list float32 column from rows of `dim` values laid end to end.
fn flat_vector_column(values: Vec<f32>, dim: usize) -> ArrayRef {
    let field = Arc::new(Field::new("item", DataType::Float32, true));
    let values: ArrayRef = Arc::new(Float32Array::from(values));
    Arc::new(FixedSizeListArray::try_new(field, dim as i32, values, None).expect("the buffers hold whole rows"))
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

/// The rows of one vector feature (e.g. an extra feature of
/// [`DatasetWriter::with_extra_features`]) per episode, in index order.
pub fn read_feature(dir: &Path, feature: &str) -> Result<Vec<Vec<Vec<f32>>>, DatasetError> {
    let data = dir.join("data");
    let mut files: Vec<PathBuf> = Vec::new();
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
    let mut out: Vec<Vec<Vec<f32>>> = Vec::new();
    for path in &files {
        for b in read_batches(path)? {
            let rows = vector_rows(&b, feature, path)?;
            let ei = column::<Int64Array>(&b, "episode_index", path)?;
            for (r, row) in rows.into_iter().enumerate() {
                let e = ei.value(r) as usize;
                while out.len() <= e {
                    out.push(Vec::new());
                }
                out[e].push(row);
            }
        }
    }
    Ok(out)
}

/// LeRobot's low-dimensional environment input (the maze's goal): a dataset that has it reads
/// with each observation as `observation.state` followed by it.
pub const ENVIRONMENT_STATE: &str = "observation.environment_state";

/// Read a LeRobotDataset v3.0 directory (the layout [`write_dataset`] writes; also data
/// files whose vectors are variable-length lists). A dataset with an
/// [`ENVIRONMENT_STATE`] feature reads with every observation (and `observation_names`) as
/// `observation.state` followed by it, the input order of LeRobot's policies and of rail's
/// LeRobot checkpoint import.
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
    let mut meta = meta;
    if info["features"].get(ENVIRONMENT_STATE).is_some() {
        let env = read_feature(dir, ENVIRONMENT_STATE)?;
        let env_names = names(&info, ENVIRONMENT_STATE, &info_path)?;
        for (e, ep) in episodes.iter_mut().enumerate() {
            let rows = env.get(e).map_or(&[][..], Vec::as_slice);
            if rows.len() != ep.observation.len() {
                return Err(fmt(
                    dir,
                    format!(
                        "episode {e}: {} rows of {ENVIRONMENT_STATE} for {} frames",
                        rows.len(),
                        ep.observation.len()
                    ),
                ));
            }
            for (o, extra) in ep.observation.iter_mut().zip(rows) {
                if extra.len() != env_names.len() {
                    return Err(fmt(
                        dir,
                        format!(
                            "episode {e}: {ENVIRONMENT_STATE} rows of {} values, expected {}",
                            extra.len(),
                            env_names.len()
                        ),
                    ));
                }
                o.extend_from_slice(extra);
            }
        }
        meta.observation_names.extend(env_names);
    }
    Ok(Dataset { meta, info, episodes })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A dataset larger than one data file is split at [`FRAMES_PER_FILE`] and reads back whole.
    #[test]
    fn streamed_dataset_splits_files_and_reads_back() {
        let dir = std::env::temp_dir().join(format!("rail-dataset-stream-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let meta = DatasetMeta {
            fps: 10.0,
            robot_type: "toy".into(),
            observation_names: vec!["x".into()],
            action_names: vec!["u".into()],
        };
        let n = FRAMES_PER_FILE / 2 + 7;
        let ep = |k: usize| EpisodeData {
            observation: (0..n).map(|i| vec![(i + k) as f32]).collect(),
            action: (0..n).map(|i| vec![-((i * k) as f32)]).collect(),
            task: "t".into(),
        };
        let episodes: Vec<EpisodeData> = (0..3).map(ep).collect();
        let mut w = DatasetWriter::new(&dir, &meta).unwrap();
        for e in &episodes {
            w.push(e).unwrap();
        }
        assert_eq!(w.finish().unwrap(), (3, 3 * n));
        assert!(dir.join(data_path(0, 1)).is_file(), "a second data file");
        let back = read_dataset(&dir).unwrap();
        assert_eq!(back.episodes, episodes);
        std::fs::remove_dir_all(&dir).unwrap();
    }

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
    fn extra_features_round_trip_with_stats_and_info() {
        let dir = std::env::temp_dir().join(format!("rail-dataset-extra-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let meta = DatasetMeta {
            fps: 20.0,
            robot_type: "toy".into(),
            observation_names: vec!["x".into()],
            action_names: vec!["u".into()],
        };
        let extra = vec![(
            "observation.joints".to_string(),
            vec!["q".to_string(), "qd".to_string()],
        )];
        let ep = |n: usize| EpisodeData {
            observation: (0..n).map(|i| vec![i as f32]).collect(),
            action: (0..n).map(|i| vec![-(i as f32)]).collect(),
            task: "t".into(),
        };
        let joints = |n: usize| -> Vec<Vec<f32>> { (0..n).map(|i| vec![i as f32, 2.0 * i as f32]).collect() };
        let mut w = DatasetWriter::with_extra_features(&dir, &meta, extra.clone()).unwrap();
        // A missing or misshapen extra feature is refused.
        assert!(w.push(&ep(2)).unwrap_err().to_string().contains("extra features"));
        let e = w.push_with_extra(&ep(2), &[joints(3)]).unwrap_err().to_string();
        assert!(e.contains("3 rows of observation.joints for 2 frames"), "{e}");
        w.push_with_extra(&ep(3), &[joints(3)]).unwrap();
        w.push_with_extra(&ep(2), &[joints(2)]).unwrap();
        w.finish().unwrap();
        let back = read_dataset(&dir).unwrap();
        assert_eq!(back.episodes, vec![ep(3), ep(2)]);
        assert_eq!(
            read_feature(&dir, "observation.joints").unwrap(),
            vec![joints(3), joints(2)]
        );
        assert_eq!(back.info["features"]["observation.joints"]["shape"][0], 2);
        assert_eq!(back.info["features"]["observation.joints"]["names"][1], "qd");
        let stats: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("meta/stats.json")).unwrap()).unwrap();
        assert_eq!(stats["observation.joints"]["max"][1], 4.0);
        assert_eq!(stats["observation.joints"]["count"][0], 5);
        let taken = vec![("action".to_string(), vec!["a".to_string()])];
        assert!(DatasetWriter::with_extra_features(&dir, &meta, taken).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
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
