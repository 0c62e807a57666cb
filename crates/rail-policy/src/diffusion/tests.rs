use super::*;
use crate::dataset::EpisodeData;

fn tiny_config() -> DiffusionConfig {
    DiffusionConfig {
        horizon: 8,
        n_obs_steps: 1,
        n_action_steps: 4,
        obs_dim: 2,
        action_dim: 2,
        num_train_timesteps: 100,
        num_inference_steps: 10,
        down_dims: vec![16, 32],
        kernel_size: 3,
        n_groups: 8,
        diffusion_step_embed_dim: 16,
        action_start: 0,
    }
}

fn norm(dim: usize, lo: f32, hi: f32) -> MinMaxNormalizer {
    MinMaxNormalizer {
        min: vec![lo; dim],
        max: vec![hi; dim],
        affine: None,
    }
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rail-policy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Four observations, each with its own action chunk (raw units, range [-2, 2]).
fn toy() -> (Vec<Vec<f32>>, Vec<Vec<Vec<f32>>>) {
    let obs: Vec<Vec<f32>> = vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![0.0, 1.0], vec![1.0, 1.0]];
    let chunks = (0..4)
        .map(|k| {
            (0..8)
                .map(|i| {
                    let p = i as f32 / 7.0;
                    vec![
                        2.0 * ((k as f32 + 1.0) * p * 1.5).sin(),
                        if k % 2 == 0 { 1.5 - 3.0 * p } else { -1.0 + p },
                    ]
                })
                .collect()
        })
        .collect();
    (obs, chunks)
}

#[test]
fn normalizer_maps_to_unit_range_and_back() {
    let rows: Vec<Vec<f32>> = vec![vec![0.0, 5.0, 3.0], vec![10.0, 5.00001, -1.0]];
    let n = MinMaxNormalizer::fit(3, rows.iter().map(Vec::as_slice)).unwrap();
    let mut flat: Vec<f32> = rows.concat();
    n.normalize(&mut flat);
    assert_eq!(&flat[..3], &[-1.0, 0.0, 1.0]);
    assert!((flat[3] - 1.0).abs() < 1e-6 && (flat[5] + 1.0).abs() < 1e-6);
    assert!((flat[4] - 1e-5).abs() < 1e-6, "constant dim is only shifted");
    n.unnormalize(&mut flat);
    for (a, b) in flat.iter().zip(rows.concat()) {
        assert!((a - b).abs() < 1e-5);
    }
    assert!(MinMaxNormalizer::fit(3, [&[1.0f32][..]]).is_err());
}

#[test]
fn lr_and_ema_schedules() {
    let t = TrainConfig {
        total_steps: Some(1500),
        ..TrainConfig::default()
    };
    assert!((t.lr_at(0) - 1e-4 / 500.0).abs() < 1e-12);
    assert!((t.lr_at(499) - 1e-4).abs() < 1e-12);
    assert!((t.lr_at(1000) - 0.5e-4).abs() < 1e-9);
    assert!(t.lr_at(1500) < 1e-12);
    assert_eq!(t.ema_decay(0), 0.0);
    assert!((t.ema_decay(15) - (1.0 - 16f64.powf(-0.75))).abs() < 1e-12);
    assert_eq!(t.ema_decay(100_000_000), 0.9999);
}

#[test]
fn ddim_sampling_is_deterministic_for_a_seed() {
    let cfg = tiny_config();
    let p = DiffusionPolicy::new(cfg, norm(2, -1.0, 1.0), norm(2, -2.0, 2.0), 3).unwrap();
    let hist = vec![vec![0.2, -0.3], vec![0.5, 0.1]];
    let a = p.predict_chunk(&hist, 42).unwrap();
    let b = p.predict_chunk(&hist, 42).unwrap();
    let c = p.predict_chunk(&hist, 43).unwrap();
    assert_eq!(a.len(), 8);
    assert!(a
        .iter()
        .all(|r| r.len() == 2 && r.iter().all(|v| v.is_finite() && v.abs() <= 2.0 + 1e-4)));
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert!(p.predict_chunk(&[vec![1.0]], 0).is_err());
    assert!(p.predict_chunk(&[], 0).is_err());
}

#[test]
fn config_validation() {
    let mut c = tiny_config();
    c.horizon = 7;
    assert!(matches!(c.validate(), Err(PolicyError::Config(_))));
    let mut c = tiny_config();
    c.num_inference_steps = 101;
    assert!(c.validate().is_err());
    assert!(DiffusionPolicy::new(tiny_config(), norm(3, 0.0, 1.0), norm(2, 0.0, 1.0), 0).is_err());
    assert!(DiffusionConfig::new(10, 7).validate().is_ok());
}

/// Trains the tiny model on the four toy pairs; returns the final mean loss and the worst
/// absolute error of an EMA DDIM sample per chunk.
fn overfit(steps: usize, batch: usize, lr: f64, seed: u64) -> (f32, Vec<f32>) {
    let (obs, chunks) = toy();
    let train = TrainConfig {
        lr,
        warmup_steps: 100,
        total_steps: Some(steps),
        ..TrainConfig::default()
    };
    let mut trainer = DiffusionTrainer::new(tiny_config(), train, norm(2, 0.0, 1.0), norm(2, -2.0, 2.0), seed).unwrap();
    let o: Vec<f32> = (0..batch).flat_map(|i| obs[i % 4].clone()).collect();
    let a: Vec<f32> = (0..batch).flat_map(|i| chunks[i % 4].concat()).collect();
    let mut last = Vec::new();
    for s in 0..steps {
        let loss = trainer.step(&o, &a).unwrap();
        assert!(loss.is_finite());
        if s + 100 >= steps {
            last.push(loss);
        }
    }
    let mean_loss = last.iter().sum::<f32>() / last.len() as f32;
    let histories: Vec<Vec<Vec<f32>>> = obs.iter().map(|o| vec![o.clone()]).collect();
    let preds = trainer.policy().predict_chunks(&histories, 5).unwrap();
    let errs = preds
        .iter()
        .zip(&chunks)
        .map(|(p, w)| {
            p.concat()
                .iter()
                .zip(w.concat())
                .map(|(p, w)| (p - w).abs())
                .fold(0.0f32, f32::max)
        })
        .collect();
    (mean_loss, errs)
}

#[test]
fn tiny_model_overfits_four_chunks() {
    // ~35 s in the test profile; measured max errors 0.11, 0.01, 0.10, 0.06.
    let (loss, errs) = overfit(2500, 32, 3e-3, 1);
    eprintln!("overfit: final loss {loss}, max abs errors {errs:?}");
    assert!(loss < 0.02, "loss {loss}");
    for (k, e) in errs.iter().enumerate() {
        assert!(*e < 0.25, "chunk {k}: max abs error {e} (actions in [-2, 2])");
    }
}

#[test]
fn checkpoint_round_trip_and_mismatch() {
    let (obs, chunks) = toy();
    let mut trainer = DiffusionTrainer::new(
        tiny_config(),
        TrainConfig::default(),
        norm(2, 0.0, 1.0),
        norm(2, -2.0, 2.0),
        2,
    )
    .unwrap();
    let o: Vec<f32> = obs.concat();
    let a: Vec<f32> = chunks.iter().map(|c| c.concat()).collect::<Vec<_>>().concat();
    for _ in 0..3 {
        trainer.step(&o, &a).unwrap();
    }
    let policy = trainer.policy();
    let dir = temp_dir("ckpt");
    policy.save(&dir).unwrap();
    let loaded = DiffusionPolicy::load(&dir).unwrap();
    assert_eq!(loaded.config(), policy.config());
    assert_eq!(loaded.action_normalizer(), policy.action_normalizer());
    let h = vec![obs[1].clone()];
    assert_eq!(
        loaded.predict_chunk(&h, 9).unwrap(),
        policy.predict_chunk(&h, 9).unwrap()
    );

    // A config whose U-Net differs from the weights is refused with a checkpoint error.
    let text = std::fs::read_to_string(dir.join(CONFIG_FILE)).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json["config"]["down_dims"] = serde_json::json!([16, 48]);
    std::fs::write(dir.join(CONFIG_FILE), json.to_string()).unwrap();
    let err = DiffusionPolicy::load(&dir).unwrap_err();
    assert!(matches!(err, PolicyError::Checkpoint(_)), "{err}");
    eprintln!("mismatch error: {err}");
    json["config"]["down_dims"] = serde_json::json!([16, 32, 64]);
    std::fs::write(dir.join(CONFIG_FILE), json.to_string()).unwrap();
    assert!(matches!(DiffusionPolicy::load(&dir), Err(PolicyError::Checkpoint(_))));
    std::fs::remove_file(dir.join(WEIGHTS_FILE)).unwrap();
    assert!(matches!(DiffusionPolicy::load(&dir), Err(PolicyError::NotFound(_))));
    std::fs::remove_dir_all(&dir).unwrap();
    let err = DiffusionPolicy::load(&dir).unwrap_err();
    assert!(
        matches!(err, PolicyError::NotFound(_)) && err.to_string().ends_with("not found"),
        "{err}"
    );
}

fn toy_dataset() -> Dataset {
    let ep = |off: f32| EpisodeData {
        observation: (0..5).map(|i| vec![i as f32 + off, 0.0]).collect(),
        action: (0..5).map(|i| vec![10.0 * i as f32 + off, 1.0]).collect(),
        task: "toy".into(),
    };
    crate::test_util::toy_dataset_of(vec![ep(0.0), ep(100.0)])
}

#[test]
fn windows_pad_with_edge_frames() {
    let ds = toy_dataset();
    let s = WindowSampler::new(&ds, 2, 4).unwrap();
    assert_eq!(s.len(), 10);
    let (mut o, mut a) = (Vec::new(), Vec::new());
    s.window_into(0, &mut o, &mut a); // episode 0, frame 0
    assert_eq!(o, vec![0.0, 0.0, 0.0, 0.0]);
    assert_eq!(
        a.iter().step_by(2).copied().collect::<Vec<_>>(),
        vec![0.0, 10.0, 20.0, 30.0]
    );
    let (mut o, mut a) = (Vec::new(), Vec::new());
    s.window_into(8, &mut o, &mut a); // episode 1, frame 3
    assert_eq!(o, vec![102.0, 0.0, 103.0, 0.0]);
    assert_eq!(
        a.iter().step_by(2).copied().collect::<Vec<_>>(),
        vec![130.0, 140.0, 140.0, 140.0]
    );
}

/// Issue 14: training windows never execute padded actions. Every window end whose executed
/// actions (`chunk[0..n_action_steps]`) would run past the episode is left out, and no other.
#[test]
fn training_windows_drop_the_ends_whose_executed_actions_are_padding() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
    // Episodes of 1..40 frames whose actions count up from a distinct offset, so a padded
    // action is recognisable as a repeat.
    let eps: Vec<EpisodeData> = (0..30)
        .map(|e| {
            let n = rng.gen_range(1..40);
            EpisodeData {
                observation: (0..n).map(|i| vec![i as f32, e as f32]).collect(),
                action: (0..n).map(|i| vec![(1000 * e + i) as f32, 0.0]).collect(),
                task: "toy".into(),
            }
        })
        .collect();
    let lens: Vec<usize> = eps.iter().map(|e| e.action.len()).collect();
    let ds = crate::test_util::toy_dataset_of(eps);
    for (horizon, n_action_steps) in [(32, 16), (16, 8), (8, 1), (8, 8)] {
        let cfg = DiffusionConfig {
            horizon,
            n_obs_steps: 2,
            n_action_steps,
            ..tiny_config()
        };
        let drop = drop_n_last_frames(&cfg);
        assert_eq!(drop, n_action_steps - 1);
        let s = WindowSampler::for_training(&ds, &cfg).unwrap();
        let all = WindowSampler::new(&ds, 2, horizon).unwrap();
        assert_eq!(all.len(), lens.iter().sum::<usize>());
        assert_eq!(s.len(), lens.iter().map(|n| n.saturating_sub(drop)).sum::<usize>());
        let mut kept = 0;
        for k in 0..all.len() {
            let (mut o, mut a) = (Vec::new(), Vec::new());
            all.window_into(k, &mut o, &mut a);
            let exec: Vec<f32> = a.iter().step_by(2).take(n_action_steps).copied().collect();
            if exec.windows(2).all(|w| w[1] == w[0] + 1.0) {
                kept += 1; // no executed action is a repeat of the last one
            }
        }
        assert_eq!(kept, s.len(), "horizon {horizon}, {n_action_steps} executed");
        for k in 0..s.len() {
            let (mut o, mut a) = (Vec::new(), Vec::new());
            s.window_into(k, &mut o, &mut a);
            let exec: Vec<f32> = a.iter().step_by(2).take(n_action_steps).copied().collect();
            assert!(exec.windows(2).all(|w| w[1] == w[0] + 1.0), "window {k}: {exec:?}");
        }
    }
    // LeRobot's count for its own windows (`horizon - n_action_steps - n_obs_steps + 1`) agrees
    // at the CLI's 32 / 16 / 2 and LeRobot's defaults 16 / 8 / 2.
    for (h, na) in [(32usize, 16usize), (16, 8)] {
        let cfg = DiffusionConfig {
            horizon: h,
            n_obs_steps: 2,
            n_action_steps: na,
            ..tiny_config()
        };
        assert_eq!(drop_n_last_frames(&cfg), h - na - 2 + 1);
    }
    // A run trains on exactly these windows; a dataset of too-short episodes is an error.
    let toy = toy_dataset();
    let run = DiffusionRun::new(&toy, tiny_config(), TrainConfig::default(), 0).unwrap();
    assert_eq!(run.windows(), 2 * (5 - 3));
    let short = crate::test_util::toy_dataset_of(vec![EpisodeData {
        observation: vec![vec![0.0, 0.0]; 3],
        action: vec![vec![0.0, 0.0]; 3],
        task: "toy".into(),
    }]);
    let e = DiffusionRun::new(&short, tiny_config(), TrainConfig::default(), 0)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no training window"), "{e}");
}

#[test]
fn train_entry_point_runs() {
    let ds = toy_dataset();
    let mut cfg = tiny_config();
    cfg.n_obs_steps = 2;
    let mut seen = Vec::new();
    let tc = TrainConfig {
        batch_size: 4,
        ..TrainConfig::default()
    };
    let p = train(&ds, cfg, tc, 3, 0, |s, l| seen.push((s, l))).unwrap();
    assert_eq!(seen.iter().map(|x| x.0).collect::<Vec<_>>(), vec![0, 1, 2]);
    assert!(seen.iter().all(|x| x.1.is_finite()));
    assert_eq!(p.obs_normalizer().max, vec![104.0, 0.0]);
    assert_eq!(p.action_normalizer().min, vec![0.0, 1.0]);
    assert_eq!(p.predict_chunk(&[vec![1.0, 0.0]], 0).unwrap().len(), 8);
}

#[test]
fn resumed_run_equals_an_uninterrupted_one() {
    let ds = toy_dataset();
    let mut cfg = tiny_config();
    cfg.n_obs_steps = 2;
    let tc = TrainConfig {
        batch_size: 4,
        warmup_steps: 2,
        total_steps: Some(6),
        ..TrainConfig::default()
    };
    let mut straight = DiffusionRun::new(&ds, cfg.clone(), tc.clone(), 5).unwrap();
    straight
        .run_until(
            6,
            |_, _| {},
            None::<(usize, fn(&DiffusionRun) -> Result<(), PolicyError>)>,
        )
        .unwrap();

    let dir = temp_dir("resume");
    let mut first = DiffusionRun::new(&ds, cfg, tc, 5).unwrap();
    let mut saves = 0;
    first
        .run_until(
            3,
            |_, _| {},
            Some((3, |r: &DiffusionRun| {
                saves += 1;
                r.save(&dir)
            })),
        )
        .unwrap();
    assert_eq!(saves, 1);
    drop(first);
    let mut resumed = DiffusionRun::resume(&ds, &dir, None).unwrap();
    assert_eq!(resumed.trainer.steps_done(), 3);
    resumed
        .run_until(
            6,
            |_, _| {},
            None::<(usize, fn(&DiffusionRun) -> Result<(), PolicyError>)>,
        )
        .unwrap();
    assert_eq!(
        resumed.losses, straight.losses,
        "same draws and same updates after resuming"
    );
    let h = vec![vec![1.0, 0.0], vec![2.0, 0.0]];
    assert_eq!(
        resumed.trainer.raw_policy().predict_chunk(&h, 1).unwrap(),
        straight.trainer.raw_policy().predict_chunk(&h, 1).unwrap()
    );
    assert_eq!(
        resumed.trainer.policy().predict_chunk(&h, 1).unwrap(),
        straight.trainer.policy().predict_chunk(&h, 1).unwrap()
    );

    // Another dataset, or a damaged state, is refused.
    let mut other = toy_dataset();
    other.episodes.pop();
    assert!(matches!(
        DiffusionRun::resume(&other, &dir, None),
        Err(PolicyError::Input(_))
    ));
    std::fs::remove_file(dir.join(TRAIN_STATE_DIR).join("optimizer.bpk")).unwrap();
    assert!(matches!(
        DiffusionRun::resume(&ds, &dir, None),
        Err(PolicyError::Checkpoint(_))
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Damaged checkpoints are refused at load with one short line each: NaN weights, an
/// inconsistent normaliser, a changed architecture, a missing directory, a corrupt
/// training state.
#[test]
fn damaged_checkpoints_are_refused_with_a_short_message() {
    let ds = toy_dataset();
    let mut cfg = tiny_config();
    cfg.n_obs_steps = 2;
    let tc = TrainConfig {
        batch_size: 4,
        ..TrainConfig::default()
    };
    let dir = temp_dir("damaged");
    let mut run = DiffusionRun::new(&ds, cfg, tc, 1).unwrap();
    run.run_until(2, |_, _| {}, Some((2, |r: &DiffusionRun| r.save(&dir))))
        .unwrap();
    DiffusionPolicy::load(&dir).unwrap();
    let config = std::fs::read_to_string(dir.join(CONFIG_FILE)).unwrap();
    let with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut j: serde_json::Value = serde_json::from_str(&config).unwrap();
        edit(&mut j);
        std::fs::write(dir.join(CONFIG_FILE), j.to_string()).unwrap();
        let r = DiffusionPolicy::load(&dir).map(|_| ());
        std::fs::write(dir.join(CONFIG_FILE), &config).unwrap();
        r
    };
    let err = with(&|j| j["config"]["down_dims"] = serde_json::json!([16, 48])).unwrap_err();
    assert!(err.to_string().len() < 600, "{} chars: {err}", err.to_string().len());
    let err = with(&|j| j["action_normalizer"]["min"][0] = serde_json::json!(1e9)).unwrap_err();
    assert!(err.to_string().contains("action_normalizer: dimension 0"), "{err}");
    let err = with(&|j| j["obs_normalizer"]["max"][1] = serde_json::Value::Null).unwrap_err();
    assert!(err.to_string().contains("config.json"), "{err}");
    // A NaN in the weights (the file's last f32).
    let weights = dir.join(WEIGHTS_FILE);
    let good = std::fs::read(&weights).unwrap();
    let mut bad = good.clone();
    let n = bad.len();
    bad[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&weights, &bad).unwrap();
    let err = DiffusionPolicy::load(&dir).unwrap_err();
    assert!(err.to_string().contains("NaN or infinite"), "{err}");
    std::fs::write(&weights, &good).unwrap();
    // A corrupt training state is named as such.
    let state = dir.join(TRAIN_STATE_DIR).join("state.json");
    std::fs::write(&state, "{\"type\": \"diffusion\", \"st").unwrap();
    let err = DiffusionRun::resume(&ds, &dir, None).err().unwrap();
    assert!(err.to_string().contains("state.json is corrupt"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
    let err = DiffusionPolicy::load(&dir).unwrap_err();
    assert!(matches!(err, PolicyError::NotFound(_)), "{err}");
}

/// A learning rate that blows the weights up stops the run at the first non-finite loss and
/// saves nothing from it: the checkpoint on disk is the last good one.
#[test]
fn divergence_stops_the_run_and_keeps_the_last_good_checkpoint() {
    let ds = toy_dataset();
    let mut cfg = tiny_config();
    cfg.n_obs_steps = 2;
    let tc = TrainConfig {
        batch_size: 4,
        warmup_steps: 0,
        lr: 1e30,
        ..TrainConfig::default()
    };
    let dir = temp_dir("diverge");
    let mut run = DiffusionRun::new(&ds, cfg, tc, 1).unwrap();
    let mut saved = 0;
    let err = run
        .run_until(
            50,
            |_, _| {},
            Some((1, |r: &DiffusionRun| {
                r.save(&dir)?;
                saved += 1;
                Ok(())
            })),
        )
        .unwrap_err();
    let PolicyError::Diverged { step, .. } = err else {
        panic!("{err}")
    };
    let err = PolicyError::Diverged {
        step,
        detail: String::new(),
    };
    assert!(step < 50 && saved < step, "diverged at {step}, {saved} saves");
    assert!(
        err.to_string()
            .starts_with(&format!("training diverged at step {step}")),
        "{err}"
    );
    assert!(run.losses.iter().all(|l| l.is_finite()));
    if saved > 0 {
        DiffusionPolicy::load(&dir).unwrap();
    }
    let _ = std::fs::remove_dir_all(&dir);
}
