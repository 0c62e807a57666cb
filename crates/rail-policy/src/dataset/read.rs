//! Reading a LeRobotDataset v3.0 (rail's own and LeRobot's).

use super::*;
use arrow_array::{Array, FixedSizeListArray, Float32Array, Int64Array, ListArray, RecordBatch, StringArray};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;
use std::fs::File;
use std::path::{Path, PathBuf};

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

/// The dataset's data files in order (chunk directories, then files, by name).
fn data_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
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
    Ok(files)
}

/// The rows of one vector feature (e.g. an extra feature of
/// [`DatasetWriter::with_extra_features`]) per episode, in index order.
pub fn read_feature(dir: &Path, feature: &str) -> Result<Vec<Vec<Vec<f32>>>, DatasetError> {
    let files = data_files(dir)?;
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
    let files = data_files(dir)?;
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
