//! Round trips, layout and errors of the dataset reader and writer.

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
    let stats: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("meta/stats.json")).unwrap()).unwrap();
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
    let stats: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("meta/stats.json")).unwrap()).unwrap();
    assert_eq!(stats["observation.joints"]["max"][1], 4.0);
    assert_eq!(stats["observation.joints"]["count"][0], 5);
    // Every feature, the index columns too, has LeRobot's statistics with quantiles; the
    // dataset's quantiles envelope the episodes' (episode 0: q = 0..2, episode 1: q = 0..1).
    for f in [
        "observation.state",
        "action",
        "observation.joints",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ] {
        for k in ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"] {
            assert!(stats[f][k].is_array(), "{f} {k}");
        }
    }
    let q = |k: &str| stats["observation.joints"][k][0].as_f64().unwrap();
    assert!((q("q01") - 0.01).abs() < 1e-12 && (q("q50") - 0.5).abs() < 1e-12 && (q("q99") - 1.98).abs() < 1e-12);
    assert_eq!(stats["index"]["max"][0], 4.0);
    // Per episode, in meta/episodes: stats/{feature}/{stat}.
    let file = std::fs::File::open(dir.join("meta/episodes/chunk-000/file-000.parquet")).unwrap();
    let batch = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .build()
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    let list = |name: &str, row: usize| -> Vec<f64> {
        let col = batch.column_by_name(name).unwrap_or_else(|| panic!("{name} missing"));
        let l = col
            .as_any()
            .downcast_ref::<arrow_array::ListArray>()
            .unwrap()
            .value(row);
        l.as_any()
            .downcast_ref::<arrow_array::Float64Array>()
            .unwrap()
            .values()
            .to_vec()
    };
    assert_eq!(list("stats/observation.joints/max", 0), vec![2.0, 4.0]);
    assert_eq!(list("stats/observation.joints/max", 1), vec![1.0, 2.0]);
    assert_eq!(list("stats/action/min", 0), vec![-2.0]);
    assert_eq!(list("stats/index/min", 1), vec![3.0]);
    assert!((list("stats/observation.state/q50", 0)[0] - 1.0).abs() < 1e-12);
    assert!(batch.column_by_name("stats/episode_index/count").is_some());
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
