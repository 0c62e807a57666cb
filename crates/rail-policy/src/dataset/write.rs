//! Writing a LeRobotDataset v3.0: frames streamed to parquet, statistics, metadata.

use super::*;
use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::stats::{episode_columns, EpisodeStats, RunningStats};

/// The index columns every frame has, after the vector features.
const INDEX_FEATURES: [&str; 5] = ["timestamp", "frame_index", "episode_index", "index", "task_index"];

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
    /// Extra vector features (name, value names) and their current file's values.
    extra: Vec<(String, Vec<String>)>,
    extra_vals: Vec<Vec<f32>>,
    /// Statistics over the dataset of every feature ([`DatasetWriter::feature_names`]'s order)
    /// and per episode.
    stats: Vec<RunningStats>,
    episode_stats: Vec<Vec<EpisodeStats>>,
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
            extra_vals: vec![Vec::new(); extra.len()],
            stats: [od, ad]
                .into_iter()
                .chain(extra.iter().map(|(_, n)| n.len()))
                .chain(INDEX_FEATURES.map(|_| 1))
                .map(RunningStats::new)
                .collect(),
            episode_stats: Vec::new(),
            extra,
        })
    }

    /// Every feature's name: `observation.state`, `action`, the extra features, the index columns.
    fn feature_names(&self) -> Vec<String> {
        ["observation.state", "action"]
            .into_iter()
            .map(String::from)
            .chain(self.extra.iter().map(|(n, _)| n.clone()))
            .chain(INDEX_FEATURES.map(String::from))
            .collect()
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
            self.stats[0].add(o);
            self.stats[1].add(a);
            let ne = self.extra.len();
            let index = [
                (f as f64 / self.meta.fps) as f32 as f64,
                f as f64,
                e as f64,
                (self.global + f) as f64,
                task as f64,
            ];
            for (k, v) in index.into_iter().enumerate() {
                self.stats[2 + ne + k].add_f64(std::iter::once(v));
            }
            self.ts.push((f as f64 / self.meta.fps) as f32);
            self.fi.push(f as i64);
            self.ei.push(e as i64);
            self.gi.push((self.global + f) as i64);
            self.ti.push(task as i64);
        }
        for (k, rows) in extra.iter().enumerate() {
            for v in rows {
                self.extra_vals[k].extend_from_slice(v);
                self.stats[2 + k].add(v);
            }
        }
        // This episode's statistics, feature by feature (the index columns as stored).
        let (od, ad) = (self.meta.observation_names.len(), self.meta.action_names.len());
        let mut eps = vec![
            EpisodeStats::of(od, ep.observation.iter().map(|r| &r[..])),
            EpisodeStats::of(ad, ep.action.iter().map(|r| &r[..])),
        ];
        for ((_, names), rows) in self.extra.iter().zip(extra) {
            eps.push(EpisodeStats::of(names.len(), rows.iter().map(|r| &r[..])));
        }
        let (fps, global) = (self.meta.fps, self.global);
        eps.push(EpisodeStats::of_scalars((0..n).map(|f| (f as f64 / fps) as f32 as f64)));
        eps.push(EpisodeStats::of_scalars((0..n).map(|f| f as f64)));
        eps.push(EpisodeStats::of_scalars((0..n).map(|_| e as f64)));
        eps.push(EpisodeStats::of_scalars((0..n).map(|f| (global + f) as f64)));
        eps.push(EpisodeStats::of_scalars((0..n).map(|_| task as f64)));
        for (st, es) in self.stats.iter_mut().zip(&eps) {
            st.add_episode(es);
        }
        self.episode_stats.push(eps);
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
        let stat_cols = episode_columns(&self.feature_names(), &self.episode_stats);
        let ep_cols = ep_cols.into_iter().map(|(k, v)| (k.to_string(), v)).chain(stat_cols);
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
        let mut stats_json = json!({});
        for (name, st) in self.feature_names().iter().zip(&self.stats) {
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
