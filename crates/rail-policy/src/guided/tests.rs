use super::*;
use crate::diffusion::MinMaxNormalizer;
use crate::policy::{load_policy, ChunkPolicy};
use crate::test_util::{gradcheck, tensor};
use burn::module::Param;
use burn::tensor::activation::log_sigmoid;
use std::sync::OnceLock;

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

/// An untrained tiny Diffusion Policy: observations in [0, 1]^2, actions in [-2, 2]^2.
fn tiny_base() -> DiffusionPolicy {
    DiffusionPolicy::new(tiny_config(), norm(2, 0.0, 1.0), norm(2, -2.0, 2.0), 3).unwrap()
}

fn small_classifier_config() -> ClassifierConfig {
    ClassifierConfig {
        hidden_dims: vec![64, 64],
        time_embed_dim: 16,
        ..ClassifierConfig::for_policy(&tiny_config())
    }
}

fn rand_vec(rng: &mut ChaCha8Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.gen_range(lo..hi)).collect()
}

/// The toy rule: a chunk is unsafe iff the mean of its first action coordinate exceeds
/// `threshold` (raw units).
fn toy_unsafe(chunk: &[f32], threshold: f32) -> bool {
    let first: Vec<f32> = chunk.iter().step_by(2).copied().collect();
    first.iter().sum::<f32>() / first.len() as f32 > threshold
}

/// Toy plans: the first action coordinate from U(-2, 1), so that with a threshold near 0
/// a minority is unsafe (imbalanced, as real labels are), the other from U(-2, 2).
fn toy_examples(n: usize, seed: u64, threshold: f32) -> Vec<PlanExample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let obs = rand_vec(&mut rng, 2, 0.0, 1.0);
            let chunk: Vec<f32> = (0..16)
                .map(|i| {
                    if i % 2 == 0 {
                        rng.gen_range(-2.0..1.0)
                    } else {
                        rng.gen_range(-2.0..2.0)
                    }
                })
                .collect();
            let safe = !toy_unsafe(&chunk, threshold);
            PlanExample { obs, chunk, safe }
        })
        .collect()
}

struct Toy {
    base: DiffusionPolicy,
    classifier: SafetyClassifier,
    losses: Vec<f32>,
    threshold: f32,
}

/// The toy base policy and classifier, trained once for all tests that need them. burn
/// initialises the base from its device-wide generator, which concurrent tests share, so
/// the base's weights differ from run to run; the threshold is therefore set from the
/// base's own unguided samples (about 40% of them above it, clamped to [-0.5, 0.5]).
fn toy() -> &'static Toy {
    static CELL: OnceLock<Toy> = OnceLock::new();
    CELL.get_or_init(|| {
        let base = tiny_base();
        let mut means: Vec<f32> = base
            .predict_chunks(&toy_histories(64), 17)
            .unwrap()
            .iter()
            .map(|c| c.iter().map(|a| a[0]).sum::<f32>() / c.len() as f32)
            .collect();
        means.sort_by(f32::total_cmp);
        let threshold = means[38].clamp(-0.5, 0.5);
        let examples = toy_examples(2000, 1, threshold);
        let mut losses = Vec::new();
        let train = ClassifierTrainConfig {
            batch_size: 64,
            ..ClassifierTrainConfig::default()
        };
        let classifier = train_classifier(&base, &examples, small_classifier_config(), train, 3000, 7, |_, l| {
            losses.push(l)
        })
        .unwrap();
        Toy {
            base,
            classifier,
            losses,
            threshold,
        }
    })
}

fn scalar(t: Tensor<1>) -> f64 {
    crate::test_util::values(t)[0] as f64
}

#[test]
fn guided_classifier_gradcheck_input_and_parameters() {
    let d = Device::flex().autodiff();
    let cfg = ClassifierConfig {
        horizon: 4,
        action_dim: 2,
        cond_dim: 3,
        num_train_timesteps: 100,
        time_embed_dim: 8,
        hidden_dims: vec![8, 6],
    };
    let f = cfg.init(&d, 11);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let x = rand_vec(&mut rng, 2 * 4 * 2, -1.0, 1.0);
    let obs = rand_vec(&mut rng, 2 * 3, -1.0, 1.0);
    let ts = [3.0f32, 71.0];
    // d logit / d x_t, two rows weighted differently so rows cannot cancel.
    let w = tensor(vec![1.0, -0.7], [2], &d);
    let logit_sum =
        |f: &SafetyClassifier, x: Tensor<3>| (f.forward(x, &ts, tensor(obs.clone(), [2, 3], &d)) * w.clone()).sum();
    gradcheck(x.clone(), [2, 4, 2], |x| logit_sum(&f, x));
    // The guidance objective itself: sum log sigmoid(f).
    gradcheck(x.clone(), [2, 4, 2], |x| {
        log_sigmoid(f.forward(x, &ts, tensor(obs.clone(), [2, 3], &d))).sum()
    });
    // Parameters: the first hidden layer's weight and the head's weight, through the BCE loss.
    let labels = tensor(vec![1.0, 0.0], [2], &d);
    let shape = f.hidden[0].weight.val().dims();
    let w0 = f.hidden[0].weight.val().into_data().try_to_vec::<f32>().unwrap();
    gradcheck(w0, shape, |w| {
        let mut g = f.clone();
        g.hidden[0].weight = Param::from_tensor(w);
        bce_with_logits(
            g.forward(tensor(x.clone(), [2, 4, 2], &d), &ts, tensor(obs.clone(), [2, 3], &d)),
            labels.clone(),
        )
    });
    let shape = f.head.weight.val().dims();
    let wh = f.head.weight.val().into_data().try_to_vec::<f32>().unwrap();
    gradcheck(wh, shape, |w| {
        let mut g = f.clone();
        g.head.weight = Param::from_tensor(w);
        logit_sum(&g, tensor(x.clone(), [2, 4, 2], &d))
    });
}

#[test]
fn guided_bce_matches_formula_and_is_stable() {
    let d = Device::flex();
    let z = tensor(vec![2.0, -1.0, 80.0, -80.0], [4], &d);
    let y = tensor(vec![1.0, 0.0, 0.0, 1.0], [4], &d);
    let loss = scalar(bce_with_logits(z, y));
    let sp = |v: f64| (1.0 + v.exp()).ln(); // softplus
    let want = (sp(-2.0) + sp(-1.0) + 80.0 + 80.0) / 4.0;
    assert!((loss - want).abs() < 1e-3 * want, "{loss} vs {want}");
}

#[test]
fn guided_classifier_learns_toy_rule() {
    let Toy {
        base,
        classifier: c,
        losses,
        threshold,
    } = toy();
    let th = *threshold;
    let early = losses[..100].iter().sum::<f32>() / 100.0;
    let late = losses[losses.len() - 100..].iter().sum::<f32>() / 100.0;
    eprintln!("classifier BCE: first 100 steps {early:.3}, last 100 {late:.3}");
    assert!(late < 0.9 * early, "loss {early} -> {late}");
    let held_out = toy_examples(1000, 99, th);
    let n_unsafe = held_out.iter().filter(|e| !e.safe).count();
    assert!(
        (50..400).contains(&n_unsafe),
        "toy labels (threshold {th}) are not imbalanced as intended: {n_unsafe} unsafe of 1000"
    );
    let acc = classifier_accuracy(c, base, &held_out, 0, 3).unwrap();
    eprintln!("held-out accuracy at t = 0: {acc:?}");
    assert!(acc.safe > 0.9 && acc.unsafe_ > 0.9, "{acc:?}");
    // Deterministic for a seed.
    let again = train_classifier(
        base,
        &toy_examples(200, 1, th),
        small_classifier_config(),
        ClassifierTrainConfig::default(),
        3,
        7,
        |_, _| {},
    )
    .unwrap();
    let again2 = train_classifier(
        base,
        &toy_examples(200, 1, th),
        small_classifier_config(),
        ClassifierTrainConfig::default(),
        3,
        7,
        |_, _| {},
    )
    .unwrap();
    let ex = toy_examples(8, 4, th);
    assert_eq!(
        classifier_logits(&again, base, &ex, 5, 0).unwrap(),
        classifier_logits(&again2, base, &ex, 5, 0).unwrap()
    );
    // One class alone is refused.
    let all_safe: Vec<PlanExample> = held_out.iter().filter(|e| e.safe).cloned().collect();
    let r = train_classifier(
        base,
        &all_safe,
        small_classifier_config(),
        Default::default(),
        1,
        0,
        |_, _| {},
    );
    assert!(matches!(r, Err(PolicyError::Input(_))));
}

fn toy_histories(n: usize) -> Vec<Vec<Vec<f32>>> {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    (0..n).map(|_| vec![rand_vec(&mut rng, 2, 0.0, 1.0)]).collect()
}

fn unsafe_fraction(chunks: &[Vec<Vec<f32>>], threshold: f32) -> f64 {
    chunks.iter().filter(|c| toy_unsafe(&c.concat(), threshold)).count() as f64 / chunks.len() as f64
}

#[test]
fn guided_guidance_moves_samples_to_the_safe_side() {
    let toy = toy();
    let (base, c) = (&toy.base, &toy.classifier);
    let mut g = GuidedDiffusionPolicy::new(base.clone(), small_classifier_config(), c.clone(), 0.0).unwrap();
    let h = toy_histories(64);
    let mut fractions = Vec::new();
    let scales = [0.0, 0.5, 1.0, 2.0, 5.0, 10.0];
    for s in scales {
        g.set_scale(s).unwrap();
        fractions.push(unsafe_fraction(&g.predict_chunks(&h, 17).unwrap(), toy.threshold));
    }
    eprintln!(
        "toy-unsafe fraction (threshold {}) at s = {scales:?}: {fractions:?}",
        toy.threshold
    );
    assert!(
        fractions[0] >= 0.2,
        "the base policy must propose unsafe toy plans: {fractions:?}"
    );
    assert!(fractions[2] <= 0.5 * fractions[0], "s = 1 did not help: {fractions:?}");
    assert!(fractions[3] <= 0.25 * fractions[0], "s = 2 did not help: {fractions:?}");
    assert!(g.set_scale(-1.0).is_err() && g.set_scale(f64::NAN).is_err());
}

#[test]
fn guided_scale_zero_is_the_base_policy() {
    let base = tiny_base();
    let cfg = small_classifier_config();
    let d = Device::flex();
    let g = GuidedDiffusionPolicy::new(base.clone(), cfg.clone(), cfg.init(&d, 1), 0.0).unwrap();
    let h = toy_histories(5);
    assert_eq!(g.predict_chunks(&h, 4).unwrap(), base.predict_chunks(&h, 4).unwrap());
    let one = vec![vec![0.3, 0.8]];
    assert_eq!(
        ChunkPolicy::predict_chunk(&g, &one, 9).unwrap(),
        ChunkPolicy::predict_chunk(&base, &one, 9).unwrap()
    );
    // The identity hook is the plain sampler, and a nonzero scale changes the samples.
    let hooked = base.sample_with(&h, 4, |_, _, _, eps| Ok(eps)).unwrap();
    assert_eq!(hooked, base.predict_chunks(&h, 4).unwrap());
    let mut g2 = g.clone();
    g2.set_scale(5.0).unwrap();
    assert_ne!(g2.predict_chunks(&h, 4).unwrap(), base.predict_chunks(&h, 4).unwrap());
    // A classifier that does not fit the base is refused.
    let bad = ClassifierConfig {
        horizon: 16,
        ..cfg.clone()
    };
    assert!(GuidedDiffusionPolicy::new(base, bad.clone(), bad.init(&d, 1), 1.0).is_err());
}

#[test]
fn guided_resumed_classifier_run_equals_an_uninterrupted_one() {
    let base = tiny_base();
    let examples = toy_examples(64, 4, 0.0);
    let cfg = small_classifier_config();
    let tc = ClassifierTrainConfig {
        batch_size: 8,
        ..ClassifierTrainConfig::default()
    };
    let mut straight = ClassifierRun::new(&base, &examples, cfg.clone(), tc.clone(), 9).unwrap();
    straight.run_until(6, |_, _| {}).unwrap();
    let dir = temp_dir("classifier-resume");
    let mut first = ClassifierRun::new(&base, &examples, cfg, tc, 9).unwrap();
    first.run_until(3, |_, _| {}).unwrap();
    first.save_state(&dir).unwrap();
    drop(first);
    let mut resumed = ClassifierRun::resume(&base, &examples, &dir).unwrap();
    resumed.run_until(6, |_, _| {}).unwrap();
    assert_eq!(resumed.losses, straight.losses);
    assert!(matches!(
        ClassifierRun::resume(&base, &examples[..10], &dir),
        Err(PolicyError::Input(_))
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rail-guided-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn guided_checkpoint_round_trip_and_mismatch() {
    let base = tiny_base();
    let cfg = small_classifier_config();
    let d = Device::flex();
    let g = GuidedDiffusionPolicy::new(base, cfg.clone(), cfg.init(&d, 2), 3.0).unwrap();
    let dir = temp_dir("ckpt");
    g.save(&dir).unwrap();
    for f in [
        CONFIG_FILE,
        CLASSIFIER_FILE,
        "base/config.json",
        "base/model.safetensors",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let loaded = GuidedDiffusionPolicy::load(&dir).unwrap();
    assert_eq!(loaded.scale(), 3.0);
    assert_eq!(loaded.classifier_config(), &cfg);
    let h = toy_histories(3);
    assert_eq!(loaded.predict_chunks(&h, 8).unwrap(), g.predict_chunks(&h, 8).unwrap());
    let mut any = load_policy(&dir).unwrap();
    assert_eq!(any.kind(), "guided");
    assert_eq!((any.obs_dim(), any.action_dim(), any.chunk_len()), (2, 2, 8));
    assert_eq!(any.predict_chunk(&h[0], 8).unwrap(), g.predict_chunk(&h[0], 8).unwrap());
    any.set_num_inference_steps(5).unwrap();
    assert_eq!(any.num_inference_steps(), Some(5));

    let text = std::fs::read_to_string(dir.join(CONFIG_FILE)).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json["type"], "guided");
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut j = json.clone();
        f(&mut j);
        std::fs::write(dir.join(CONFIG_FILE), j.to_string()).unwrap();
        GuidedDiffusionPolicy::load(&dir)
    };
    // Mis-shaped (a wider first layer), missing (an extra layer) and extra tensors (one
    // layer fewer) are checkpoint errors, and so is a classifier for another horizon.
    for hidden in [
        serde_json::json!([32, 64]),
        serde_json::json!([64, 64, 64]),
        serde_json::json!([64]),
    ] {
        let err = edit(&|j| j["classifier"]["hidden_dims"] = hidden.clone()).unwrap_err();
        assert!(matches!(err, PolicyError::Checkpoint(_)), "{hidden}: {err}");
        eprintln!("{hidden}: {err}");
    }
    let err = edit(&|j| j["classifier"]["horizon"] = serde_json::json!(16)).unwrap_err();
    assert!(matches!(err, PolicyError::Checkpoint(_)), "{err}");
    assert!(edit(&|j| j["scale"] = serde_json::json!(-2.0)).is_err());
    edit(&|_| {}).unwrap();
    std::fs::remove_file(dir.join(CLASSIFIER_FILE)).unwrap();
    assert!(matches!(
        GuidedDiffusionPolicy::load(&dir),
        Err(PolicyError::NotFound(_))
    ));
    g.save(&dir).unwrap();
    std::fs::remove_dir_all(dir.join(BASE_DIR)).unwrap();
    assert!(matches!(
        GuidedDiffusionPolicy::load(&dir),
        Err(PolicyError::Checkpoint(_))
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}
