use super::*;
use crate::dataset::EpisodeData;
use crate::test_util::{dev, gradcheck, gradcheck_h, rand_vec, tensor, values, weighted_sum};
use burn::store::ModuleSnapshot;

fn tiny() -> ActConfig {
    ActConfig {
        obs_dim: 2,
        action_dim: 2,
        chunk_size: 8,
        n_action_steps: 4,
        dim_model: 16,
        n_heads: 2,
        dim_feedforward: 32,
        n_encoder_layers: 1,
        n_decoder_layers: 1,
        n_vae_encoder_layers: 1,
        latent_dim: 4,
        dropout: 0.1,
        kl_weight: 10.0,
        use_vae: true,
        temporal_ensemble_coeff: None,
    }
}

fn unit(dim: usize) -> MeanStdNormalizer {
    MeanStdNormalizer {
        mean: vec![0.0; dim],
        std: vec![1.0; dim],
    }
}

fn unit_norms(c: &ActConfig) -> ActNormalizers {
    ActNormalizers {
        state: unit(c.obs_dim),
        action: unit(c.action_dim),
    }
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rail-policy-act-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Finite-difference step for everything behind a ReLU or the L1 loss.
const RELU_H: f32 = 1e-3;

fn attention(d: usize, heads: usize, seed: u64, device: &Device) -> MultiheadAttention {
    Init {
        rng: ChaCha8Rng::seed_from_u64(seed),
        device,
    }
    .attention(d, heads, false)
}

#[test]
fn resumed_act_run_equals_an_uninterrupted_one() {
    let ds = toy_dataset_for_resume();
    let cfg = tiny();
    let tc = ActTrainConfig {
        batch_size: 4,
        ..ActTrainConfig::default()
    };
    let none = None::<(usize, fn(&ActRun) -> Result<(), PolicyError>)>;
    let mut straight = ActRun::new(&ds, cfg.clone(), tc.clone(), 3).unwrap();
    straight.run_until(6, |_, _| {}, none).unwrap();
    let dir = std::env::temp_dir().join(format!("rail-act-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut first = ActRun::new(&ds, cfg, tc, 3).unwrap();
    first
        .run_until(3, |_, _| {}, Some((3, |r: &ActRun| r.save(&dir))))
        .unwrap();
    drop(first);
    let mut resumed = ActRun::resume(&ds, &dir, None).unwrap();
    assert_eq!(resumed.trainer.steps_done(), 3);
    resumed.run_until(6, |_, _| {}, none).unwrap();
    assert_eq!(resumed.losses, straight.losses);
    let h = vec![vec![0.5, -0.5]];
    assert_eq!(
        resumed.trainer.policy().predict_chunk(&h).unwrap(),
        straight.trainer.policy().predict_chunk(&h).unwrap()
    );
    std::fs::remove_file(dir.join(crate::train_state::TRAIN_STATE_DIR).join("model.bpk")).unwrap();
    assert!(matches!(
        ActRun::resume(&ds, &dir, None),
        Err(PolicyError::Checkpoint(_))
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

fn toy_dataset_for_resume() -> Dataset {
    let ep = |off: f32| EpisodeData {
        observation: (0..12).map(|i| vec![i as f32 * 0.1 + off, -off]).collect(),
        action: (0..12).map(|i| vec![(i as f32 * 0.3).sin() + off, 0.5 * off]).collect(),
        task: "toy".into(),
    };
    crate::test_util::toy_dataset_of(vec![ep(0.0), ep(1.0)])
}

#[test]
fn act_gradcheck_attention() {
    let d = dev();
    let mut attn = attention(8, 2, 1, &d);
    // Non-zero biases so their paths are exercised too.
    attn.in_proj_bias = Param::from_tensor(tensor(rand_vec(24, 2), [24], &d));
    let (q, k, v) = (rand_vec(2 * 3 * 8, 3), rand_vec(2 * 4 * 8, 4), rand_vec(2 * 4 * 8, 5));
    // Batch row 1 cannot attend to its last key.
    let mask = || {
        let mut m = vec![0.0; 8];
        m[7] = -1e9;
        tensor(m, [2, 1, 1, 4], &d)
    };
    let run = |a: &MultiheadAttention, q: Tensor<3>, k: Tensor<3>, v: Tensor<3>| {
        weighted_sum(a.forward(q, k, v, Some(mask()), &mut Dropout::off()), 20)
    };
    let t = |x: &Vec<f32>, l: usize| tensor(x.clone(), [2, l, 8], &d);
    gradcheck(q.clone(), [2, 3, 8], |x| run(&attn, x, t(&k, 4), t(&v, 4)));
    gradcheck(k.clone(), [2, 4, 8], |x| run(&attn, t(&q, 3), x, t(&v, 4)));
    gradcheck(v.clone(), [2, 4, 8], |x| run(&attn, t(&q, 3), t(&k, 4), x));
    let w = values(attn.in_proj_weight.val());
    gradcheck(w, [24, 8], |w| {
        let mut a = attn.clone();
        a.in_proj_weight = Param::from_tensor(w);
        run(&a, t(&q, 3), t(&k, 4), t(&v, 4))
    });
    // The masked key has no influence on row 1; it does on row 0.
    let out = |k: Vec<f32>| values(attn.forward(t(&q, 3), t(&k, 4), t(&v, 4), Some(mask()), &mut Dropout::off()));
    let mut k2 = k.clone();
    for x in &mut k2[4 * 8 + 3 * 8..] {
        *x += 5.0;
    }
    k2[3 * 8] += 5.0;
    let (a, b) = (out(k.clone()), out(k2));
    assert_eq!(&a[24..], &b[24..], "masked key changed batch row 1");
    assert_ne!(&a[..24], &b[..24]);
}

#[test]
fn act_gradcheck_layer_norm() {
    let d = dev();
    let norm = LayerNorm {
        weight: Param::from_tensor(tensor(rand_vec(6, 6), [6], &d)),
        bias: Param::from_tensor(tensor(rand_vec(6, 7), [6], &d)),
    };
    let x = rand_vec(2 * 3 * 6, 8);
    gradcheck(x.clone(), [2, 3, 6], |x| weighted_sum(norm.forward(x), 21));
    gradcheck(rand_vec(6, 9), [6], |w| {
        let mut n = norm.clone();
        n.weight = Param::from_tensor(w);
        weighted_sum(n.forward(tensor(x.clone(), [2, 3, 6], &d)), 21)
    });
    // Zero mean, unit variance per row with weight 1, bias 0.
    let plain = Init {
        rng: ChaCha8Rng::seed_from_u64(0),
        device: &d,
    }
    .norm(6);
    let y = values(plain.forward(tensor(x, [6, 6], &d)));
    for row in y.chunks(6) {
        let m = row.iter().sum::<f32>() / 6.0;
        let v = row.iter().map(|r| (r - m) * (r - m)).sum::<f32>() / 6.0;
        assert!(m.abs() < 1e-5 && (v - 1.0).abs() < 1e-3, "mean {m}, var {v}");
    }
}

#[test]
fn act_gradcheck_encoder_layer() {
    let d = dev();
    let mut c = tiny();
    c.dim_model = 8;
    let layer = Init {
        rng: ChaCha8Rng::seed_from_u64(3),
        device: &d,
    }
    .encoder_layer(&c, true);
    let (x, pos) = (rand_vec(2 * 3 * 8, 10), rand_vec(2 * 3 * 8, 11));
    let t = |v: &Vec<f32>| tensor(v.clone(), [2, 3, 8], &d);
    let run = |l: &EncoderLayer, x, p| weighted_sum(l.forward(x, p, None, &mut Dropout::off()), 22);
    gradcheck_h(x.clone(), [2, 3, 8], RELU_H, |x| run(&layer, x, t(&pos)));
    gradcheck_h(pos.clone(), [2, 3, 8], RELU_H, |p| run(&layer, t(&x), p));
    let w = values(layer.linear1.weight.val());
    gradcheck_h(w, [32, 8], RELU_H, |w| {
        let mut l = layer.clone();
        l.linear1.weight = Param::from_tensor(w);
        run(&l, t(&x), t(&pos))
    });
}

#[test]
fn act_gradcheck_decoder_layer() {
    let d = dev();
    let mut c = tiny();
    c.dim_model = 8;
    let layer = Init {
        rng: ChaCha8Rng::seed_from_u64(4),
        device: &d,
    }
    .decoder_layer(&c);
    let (x, mem) = (rand_vec(2 * 4 * 8, 12), rand_vec(2 * 2 * 8, 13));
    let (qp, mp) = (rand_vec(2 * 4 * 8, 14), rand_vec(2 * 2 * 8, 15));
    let t = |v: &Vec<f32>, l: usize| tensor(v.clone(), [2, l, 8], &d);
    let run = |l: &DecoderLayer, x, m, qp, mp| weighted_sum(l.forward(x, m, qp, mp, &mut Dropout::off()), 23);
    gradcheck_h(x.clone(), [2, 4, 8], RELU_H, |x| {
        run(&layer, x, t(&mem, 2), t(&qp, 4), t(&mp, 2))
    });
    gradcheck_h(mem.clone(), [2, 2, 8], RELU_H, |m| {
        run(&layer, t(&x, 4), m, t(&qp, 4), t(&mp, 2))
    });
    gradcheck_h(mp.clone(), [2, 2, 8], RELU_H, |p| {
        run(&layer, t(&x, 4), t(&mem, 2), t(&qp, 4), p)
    });
    let w = values(layer.multihead_attn.in_proj_weight.val());
    gradcheck_h(w, [24, 8], RELU_H, |w| {
        let mut l = layer.clone();
        l.multihead_attn.in_proj_weight = Param::from_tensor(w);
        run(&l, t(&x, 4), t(&mem, 2), t(&qp, 4), t(&mp, 2))
    });
}

/// A tiny VAE batch: states, actions (normalised), pad flags (row 1 ends early), noise.
fn tiny_batch(c: &ActConfig) -> (Vec<f32>, Vec<f32>, Vec<bool>, Vec<f32>) {
    let b = 2;
    let mut pad = vec![false; b * c.chunk_size];
    for p in &mut pad[2 * c.chunk_size - 3..] {
        *p = true;
    }
    (
        rand_vec(b * c.obs_dim, 30),
        rand_vec(b * c.chunk_size * c.action_dim, 31)
            .iter()
            .map(|v| 2.0 * v)
            .collect(),
        pad,
        rand_vec(b * c.latent_dim, 32),
    )
}

#[test]
fn act_gradcheck_embeddings_and_whole_loss() {
    let d = dev();
    let mut c = tiny();
    c.dropout = 0.0;
    let m = init_module(&c, 5, &d).model;
    let (s, a, pad, eps) = tiny_batch(&c);
    let loss = |m: &ActModel, s: Tensor<2>| {
        let a = tensor(a.clone(), [2, c.chunk_size, c.action_dim], &d);
        act_loss(m, &c, s, a, &pad, eps.clone(), &mut Dropout::off()).total
    };
    let st = || tensor(s.clone(), [2, c.obs_dim], &d);
    // The whole loss (L1 + 10 KL through the CVAE, encoder and decoder) w.r.t. the state.
    gradcheck_h(s.clone(), [2, c.obs_dim], RELU_H, |s| loss(&m, s));
    // Embedding rows used as CLS token and as position embeddings.
    let cls = m.vae_encoder_cls_embed.as_ref().unwrap().weight.val();
    gradcheck_h(values(cls), [1, 16], RELU_H, |w| {
        let mut m = m.clone();
        m.vae_encoder_cls_embed = Some(Embedding {
            weight: Param::from_tensor(w),
        });
        loss(&m, st())
    });
    gradcheck_h(
        values(m.encoder_1d_feature_pos_embed.weight.val()),
        [2, 16],
        RELU_H,
        |w| {
            let mut m = m.clone();
            m.encoder_1d_feature_pos_embed = Embedding {
                weight: Param::from_tensor(w),
            };
            weighted_sum(m.forward(st(), None, &mut Dropout::off()).0, 24)
        },
    );
    gradcheck_h(values(m.decoder_pos_embed.weight.val()), [8, 16], RELU_H, |w| {
        let mut m = m.clone();
        m.decoder_pos_embed = Embedding {
            weight: Param::from_tensor(w),
        };
        weighted_sum(m.forward(st(), None, &mut Dropout::off()).0, 25)
    });
}

#[test]
fn act_loss_parts_match_their_formulas() {
    let d = Device::flex();
    let c = tiny();
    let m = init_module(&c, 6, &d).model;
    let (s, a, pad, eps) = tiny_batch(&c);
    let parts = act_loss(
        &m,
        &c,
        tensor(s.clone(), [2, 2], &d),
        tensor(a.clone(), [2, 8, 2], &d),
        &pad,
        eps.clone(),
        &mut Dropout::off(),
    );
    let (total, l1, kld) = (values(parts.total)[0], values(parts.l1)[0], values(parts.kld)[0]);
    assert!((total - (l1 + 10.0 * kld)).abs() < 1e-4 * total.abs().max(1.0));
    assert!(kld > 0.0);
    // L1 by hand from the inference prediction: z = 0 differs from the VAE's z, so compare
    // against a model without VAE, where both paths use z = 0.
    let mut c0 = c.clone();
    c0.use_vae = false;
    let m0 = init_module(&c0, 6, &d).model;
    let p0 = act_loss(
        &m0,
        &c0,
        tensor(s.clone(), [2, 2], &d),
        tensor(a.clone(), [2, 8, 2], &d),
        &pad,
        vec![],
        &mut Dropout::off(),
    );
    let pred = values(m0.forward(tensor(s, [2, 2], &d), None, &mut Dropout::off()).0);
    let by_hand: f32 = pred
        .iter()
        .zip(&a)
        .enumerate()
        .filter(|(i, _)| !pad[i / 2])
        .map(|(_, (p, t))| (p - t).abs())
        .sum::<f32>()
        / 32.0;
    assert!((values(p0.l1)[0] - by_hand).abs() < 1e-5);
    assert_eq!(values(p0.kld)[0], 0.0);
}

/// Four states, each with its own action chunk (raw units, range [-2, 2]).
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

fn toy_norms() -> ActNormalizers {
    let (obs, chunks) = toy();
    let actions: Vec<Vec<f32>> = chunks.concat();
    ActNormalizers {
        state: MeanStdNormalizer::fit(2, obs.iter().map(Vec::as_slice)).unwrap(),
        action: MeanStdNormalizer::fit(2, actions.iter().map(Vec::as_slice)).unwrap(),
    }
}

#[test]
fn act_tiny_model_overfits_four_chunks() {
    let (obs, chunks) = toy();
    let mut c = tiny();
    c.dropout = 0.0;
    let train = ActTrainConfig {
        lr: 1e-3,
        ..ActTrainConfig::default()
    };
    let mut trainer = ActTrainer::new(c, train, toy_norms(), 1).unwrap();
    let batch = 16;
    let o: Vec<f32> = (0..batch).flat_map(|i| obs[i % 4].clone()).collect();
    let a: Vec<f32> = (0..batch).flat_map(|i| chunks[i % 4].concat()).collect();
    let first = trainer.step(&o, &a).unwrap();
    let mut last = 0.0;
    for _ in 0..1500 {
        last = trainer.step(&o, &a).unwrap();
        assert!(last.is_finite());
    }
    let preds = trainer.policy().predict_chunks(&obs).unwrap();
    let errs: Vec<f32> = preds
        .iter()
        .zip(&chunks)
        .map(|(p, w)| {
            p.concat()
                .iter()
                .zip(w.concat())
                .map(|(p, w)| (p - w).abs())
                .fold(0.0, f32::max)
        })
        .collect();
    eprintln!("overfit: loss {first} -> {last}, max abs errors {errs:?}");
    // Measured: loss 8.14 -> 0.0125, max abs errors 0.017, 0.026, 0.024, 0.033 (~6 s).
    assert!(last < 0.01 * first, "loss {first} -> {last}");
    for (k, e) in errs.iter().enumerate() {
        assert!(*e < 0.1, "chunk {k}: max abs error {e} (actions in [-2, 2])");
    }
}

#[test]
fn act_training_is_deterministic_for_a_seed() {
    let (obs, chunks) = toy();
    let o = obs.concat();
    let a: Vec<f32> = chunks.iter().map(|c| c.concat()).collect::<Vec<_>>().concat();
    let mut pad = vec![false; 32];
    pad[30] = true;
    pad[31] = true;
    let run = |seed| {
        let mut t = ActTrainer::new(tiny(), ActTrainConfig::default(), toy_norms(), seed).unwrap();
        let losses: Vec<f32> = (0..3).map(|_| t.step_masked(&o, &a, &pad).unwrap()).collect();
        (losses, t.policy().predict_chunks(&obs).unwrap())
    };
    let (l1, p1) = run(5);
    let (l2, p2) = run(5);
    let (l3, p3) = run(6);
    assert_eq!(l1, l2);
    assert_eq!(p1, p2);
    assert_ne!(l1, l3);
    assert_ne!(p1, p3);
    // Dropout and the latent noise are drawn anew every step: the same batch gives a
    // different loss even before the weights change much.
    assert_ne!(l1[0], l1[1]);
}

#[test]
fn act_checkpoint_round_trip_and_mismatch() {
    let (obs, chunks) = toy();
    let mut trainer = ActTrainer::new(tiny(), ActTrainConfig::default(), toy_norms(), 2).unwrap();
    let o = obs.concat();
    let a: Vec<f32> = chunks.iter().map(|c| c.concat()).collect::<Vec<_>>().concat();
    for _ in 0..3 {
        trainer.step(&o, &a).unwrap();
    }
    let policy = trainer.policy();
    let dir = temp_dir("ckpt");
    policy.save(&dir).unwrap();
    let loaded = ActPolicy::load(&dir).unwrap();
    assert_eq!(loaded.config(), policy.config());
    assert_eq!(loaded.normalizers(), policy.normalizers());
    assert_eq!(
        loaded.predict_chunks(&obs).unwrap(),
        policy.predict_chunks(&obs).unwrap()
    );
    let any = crate::load_policy(&dir).unwrap();
    assert_eq!(
        (any.kind(), any.n_obs_steps(), any.chunk_len(), any.n_action_steps()),
        ("act", 1, 8, 4)
    );
    assert_eq!(
        any.predict_chunk(&obs[..2], 7).unwrap(),
        policy.predict_chunk(&obs[1..2]).unwrap()
    );
    let fresh = ActPolicy::new(tiny(), toy_norms(), 2).unwrap();
    assert_ne!(
        fresh.predict_chunks(&obs).unwrap(),
        policy.predict_chunks(&obs).unwrap()
    );

    let text = std::fs::read_to_string(dir.join(CONFIG_FILE)).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json["type"], "act");
    let with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut j = json.clone();
        edit(&mut j);
        std::fs::write(dir.join(CONFIG_FILE), j.to_string()).unwrap();
        ActPolicy::load(&dir)
    };
    // Mis-shaped tensors.
    let err = with(&|j| j["config"]["dim_feedforward"] = 48.into()).unwrap_err();
    assert!(matches!(err, PolicyError::Checkpoint(_)), "{err}");
    eprintln!("mismatch error: {err}");
    // Unexpected tensors (the CVAE encoder is in the file, not in the config).
    let err = with(&|j| j["config"]["use_vae"] = false.into()).unwrap_err();
    assert!(
        matches!(err, PolicyError::Checkpoint(ref m) if m.contains("unexpected tensor")),
        "{err}"
    );
    // Missing tensors.
    let err = with(&|j| j["config"]["n_encoder_layers"] = 2.into()).unwrap_err();
    assert!(
        matches!(err, PolicyError::Checkpoint(ref m) if m.contains("missing tensor")),
        "{err}"
    );
    let err = with(&|j| j["type"] = "diffusion".into()).unwrap_err();
    assert!(matches!(err, PolicyError::Checkpoint(_)), "{err}");
    let err = with(&|j| j["normalizers"]["state"]["std"] = serde_json::json!([1.0])).unwrap_err();
    assert!(matches!(err, PolicyError::Config(_)), "{err}");
    with(&|_| {}).unwrap();
    std::fs::remove_file(dir.join(WEIGHTS_FILE)).unwrap();
    assert!(matches!(ActPolicy::load(&dir), Err(PolicyError::NotFound(_))));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn act_parameter_names_and_count_follow_lerobot() {
    let c = tiny();
    let p = ActPolicy::new(c.clone(), unit_norms(&c), 0).unwrap();
    let tensors = p.module().collect(None, None, false);
    let shape = |name: &str| {
        tensors
            .iter()
            .find(|t| t.name == name)
            .unwrap_or_else(|| {
                panic!(
                    "{name} not in {:?}",
                    tensors.iter().map(|t| &t.name).collect::<Vec<_>>()
                )
            })
            .shape
            .to_vec()
    };
    let (d, ff) = (16, 32);
    for (name, want) in [
        ("model.vae_encoder.layers.0.self_attn.in_proj_weight", vec![3 * d, d]),
        ("model.vae_encoder.layers.0.self_attn.in_proj_bias", vec![3 * d]),
        ("model.vae_encoder.layers.0.self_attn.out_proj.weight", vec![d, d]),
        ("model.vae_encoder.layers.0.linear1.weight", vec![ff, d]),
        ("model.vae_encoder.layers.0.norm2.bias", vec![d]),
        ("model.encoder.layers.0.linear2.weight", vec![d, ff]),
        ("model.encoder.layers.0.norm1.weight", vec![d]),
        ("model.decoder.layers.0.self_attn.out_proj.bias", vec![d]),
        ("model.decoder.layers.0.multihead_attn.in_proj_weight", vec![3 * d, d]),
        ("model.decoder.layers.0.norm3.weight", vec![d]),
        ("model.decoder.norm.weight", vec![d]),
        ("model.vae_encoder_cls_embed.weight", vec![1, d]),
        ("model.vae_encoder_robot_state_input_proj.weight", vec![d, 2]),
        ("model.vae_encoder_action_input_proj.weight", vec![d, 2]),
        ("model.vae_encoder_latent_output_proj.weight", vec![8, d]),
        ("model.encoder_robot_state_input_proj.weight", vec![d, 2]),
        ("model.encoder_latent_input_proj.weight", vec![d, 4]),
        ("model.encoder_1d_feature_pos_embed.weight", vec![2, d]),
        ("model.decoder_pos_embed.weight", vec![8, d]),
        ("model.action_head.weight", vec![2, d]),
        ("model.action_head.bias", vec![2]),
    ] {
        assert_eq!(shape(name), want, "{name}");
    }
    // PyTorch's parameter count of the same modules.
    let lin = |i: usize, o: usize| i * o + o;
    let mha = 4 * d * d + 4 * d;
    let enc = mha + lin(d, ff) + lin(ff, d) + 4 * d;
    let dec = 2 * mha + lin(d, ff) + lin(ff, d) + 6 * d;
    let vae = enc + d + lin(2, d) + lin(2, d) + lin(d, 8);
    let want = vae + enc + dec + 2 * d + lin(2, d) + lin(4, d) + 2 * d + 8 * d + lin(d, 2);
    assert_eq!(p.num_params(), want);
    // Tensors: 12 per encoder layer (VAE and main), 18 per decoder layer, 2 per Linear/LayerNorm,
    // 1 per Embedding.
    assert_eq!(tensors.len(), (12 + 1 + 3 * 2) + 12 + (18 + 2) + (2 * 2 + 2 + 2));
}

#[test]
fn act_config_validation_names_the_field() {
    assert!(tiny().validate().is_ok());
    assert!(ActConfig::new(6, 2).validate().is_ok());
    type Edit = Box<dyn Fn(&mut ActConfig)>;
    let cases: Vec<(&str, Edit)> = vec![
        ("obs_dim", Box::new(|c| c.obs_dim = 0)),
        ("action_dim", Box::new(|c| c.action_dim = 0)),
        ("chunk_size", Box::new(|c| c.chunk_size = 0)),
        ("n_action_steps", Box::new(|c| c.n_action_steps = 9)),
        ("n_action_steps", Box::new(|c| c.n_action_steps = 0)),
        ("n_heads", Box::new(|c| c.n_heads = 3)),
        ("n_heads", Box::new(|c| c.n_heads = 0)),
        ("dim_model", Box::new(|c| c.dim_model = 0)),
        ("dim_feedforward", Box::new(|c| c.dim_feedforward = 0)),
        ("n_encoder_layers", Box::new(|c| c.n_encoder_layers = 0)),
        ("n_decoder_layers", Box::new(|c| c.n_decoder_layers = 0)),
        ("n_vae_encoder_layers", Box::new(|c| c.n_vae_encoder_layers = 0)),
        ("latent_dim", Box::new(|c| c.latent_dim = 0)),
        ("dropout", Box::new(|c| c.dropout = 1.0)),
        ("dropout", Box::new(|c| c.dropout = -0.1)),
        ("kl_weight", Box::new(|c| c.kl_weight = f64::NAN)),
        (
            "temporal_ensemble_coeff",
            Box::new(|c| c.temporal_ensemble_coeff = Some(0.01)),
        ),
        (
            "temporal_ensemble_coeff",
            Box::new(|c| c.temporal_ensemble_coeff = Some(f64::INFINITY)),
        ),
    ];
    for (field, edit) in cases {
        let mut c = tiny();
        edit(&mut c);
        match c.validate() {
            Err(PolicyError::Config(m)) => assert!(m.contains(field), "{field}: {m}"),
            other => panic!("{field}: {other:?}"),
        }
    }
    let mut c = tiny();
    c.use_vae = false;
    c.n_vae_encoder_layers = 0;
    assert!(c.validate().is_ok());
    c.temporal_ensemble_coeff = Some(0.01);
    c.n_action_steps = 1;
    assert!(c.validate().is_ok());
    assert!(ActPolicy::new(tiny(), unit_norms(&ActConfig::new(3, 2)), 0).is_err());
    let bad_lr = ActTrainConfig {
        lr: 0.0,
        ..ActTrainConfig::default()
    };
    let err = ActTrainer::new(tiny(), bad_lr, unit_norms(&tiny()), 0);
    assert!(matches!(err, Err(PolicyError::Config(m)) if m.contains("lr")));
}

#[test]
fn act_temporal_ensembler_weights() {
    let coeff = 0.5;
    let mut te = TemporalEnsembler::new(coeff, 3).unwrap();
    let w: Vec<f64> = (0..3).map(|i| (-coeff * i as f64).exp()).collect();
    assert_eq!(te.weights(), &w[..]);
    let chunk = |base: f32| vec![vec![base], vec![base + 1.0], vec![base + 2.0]];
    let (a, b, c, e) = (chunk(0.0), chunk(10.0), chunk(100.0), chunk(1000.0));
    let close = |x: f32, y: f64| assert!((x as f64 - y).abs() < 1e-3 * y.abs().max(1.0), "{x} vs {y}");
    // t = 0: only chunk a predicts it.
    close(te.update(&a).unwrap()[0], 0.0);
    // t = 1: a (oldest, w0) says 1, b (w1) says 10.
    close(te.update(&b).unwrap()[0], (w[0] * 1.0 + w[1] * 10.0) / (w[0] + w[1]));
    // t = 2: a says 2, b 11, c 100.
    close(
        te.update(&c).unwrap()[0],
        (w[0] * 2.0 + w[1] * 11.0 + w[2] * 100.0) / (w[0] + w[1] + w[2]),
    );
    // t = 3: a has run out; b (now oldest) 12, c 101, e 1000.
    close(
        te.update(&e).unwrap()[0],
        (w[0] * 12.0 + w[1] * 101.0 + w[2] * 1000.0) / (w[0] + w[1] + w[2]),
    );
    assert!(te.update(&a[..2]).is_err());
    te.reset();
    close(te.update(&c).unwrap()[0], 100.0);
    // coeff 0 is the plain mean.
    let mut flat = TemporalEnsembler::new(0.0, 3).unwrap();
    flat.update(&a).unwrap();
    close(flat.update(&b).unwrap()[0], 5.5);
    let mut cfg = tiny();
    cfg.n_action_steps = 1;
    cfg.temporal_ensemble_coeff = Some(0.01);
    let p = ActPolicy::new(cfg.clone(), unit_norms(&cfg), 0).unwrap();
    assert_eq!(p.temporal_ensembler().unwrap().weights().len(), 8);
    assert!(ActPolicy::new(tiny(), unit_norms(&cfg), 0)
        .unwrap()
        .temporal_ensembler()
        .is_none());
}

#[test]
fn act_normalizer_and_sinusoid() {
    let rows: Vec<Vec<f32>> = vec![vec![0.0, 5.0], vec![2.0, 5.0]];
    let n = MeanStdNormalizer::fit(2, rows.iter().map(Vec::as_slice)).unwrap();
    assert_eq!(n.mean, vec![1.0, 5.0]);
    assert_eq!(n.std, vec![1.0, MeanStdNormalizer::MIN_STD]);
    let mut flat = rows.concat();
    n.normalize(&mut flat);
    assert_eq!(flat, vec![-1.0, 0.0, 1.0, 0.0]);
    n.unnormalize(&mut flat);
    assert_eq!(flat, rows.concat());
    assert!(MeanStdNormalizer::fit(2, [&[1.0f32][..]]).is_err());
    let t = sinusoidal_table(3, 4);
    assert_eq!(&t[..4], &[0.0, 1.0, 0.0, 1.0]);
    assert!((t[4] - 1f32.sin()).abs() < 1e-6 && (t[5] - 1f32.cos()).abs() < 1e-6);
    assert!((t[6] - 0.01f32.sin()).abs() < 1e-6 && (t[11] - 0.02f32.cos()).abs() < 1e-6);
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
fn act_windows_pad_and_flag_the_episode_end() {
    let ds = toy_dataset();
    let w = ActWindows::new(&ds, 4).unwrap();
    assert_eq!(w.len(), 10);
    let (mut o, mut a, mut p) = (Vec::new(), Vec::new(), Vec::new());
    w.window_into(0, &mut o, &mut a, &mut p);
    assert_eq!(o, vec![0.0, 0.0]);
    assert_eq!(
        a.iter().step_by(2).copied().collect::<Vec<_>>(),
        vec![0.0, 10.0, 20.0, 30.0]
    );
    assert_eq!(p, vec![false; 4]);
    let (mut o, mut a, mut p) = (Vec::new(), Vec::new(), Vec::new());
    w.window_into(8, &mut o, &mut a, &mut p); // episode 1, frame 3
    assert_eq!(o, vec![103.0, 0.0]);
    assert_eq!(
        a.iter().step_by(2).copied().collect::<Vec<_>>(),
        vec![130.0, 140.0, 140.0, 140.0]
    );
    assert_eq!(p, vec![false, false, true, true]);
}

#[test]
fn act_train_entry_point_runs() {
    let ds = toy_dataset();
    let mut seen = Vec::new();
    let tc = ActTrainConfig {
        batch_size: 4,
        ..ActTrainConfig::default()
    };
    let p = train_act(&ds, tiny(), tc, 3, 0, |s, l| seen.push((s, l))).unwrap();
    assert_eq!(seen.iter().map(|x| x.0).collect::<Vec<_>>(), vec![0, 1, 2]);
    assert!(seen.iter().all(|x| x.1.is_finite()));
    assert_eq!(p.normalizers().state.mean, vec![52.0, 0.0]);
    assert_eq!(p.normalizers().state.std[1], MeanStdNormalizer::MIN_STD);
    assert_eq!(p.normalizers().action.mean, vec![70.0, 1.0]);
    assert_eq!(p.predict_chunk(&[vec![1.0, 0.0]]).unwrap().len(), 8);
    assert!(p.predict_chunk(&[vec![1.0]]).is_err());
    assert!(p.predict_chunk(&[]).is_err());
}

#[test]
fn act_draws_decode_latents_from_the_prior() {
    use crate::policy::ChunkPolicy;
    let c = tiny();
    let p = ActPolicy::new(c.clone(), unit_norms(&c), 3).unwrap();
    let obs = vec![vec![0.3, -0.7]];
    let proposal = p.predict_chunk(&obs).unwrap();
    // The proposal is the decoder at the prior's mean.
    let mut s = obs[0].clone();
    p.normalizers().state.normalize(&mut s);
    let z0 = Tensor::<2>::zeros([1, c.latent_dim], &p.device);
    let state = Tensor::<2>::from_data(TensorData::new(s, [1, c.obs_dim]), &p.device);
    let mut at_mean = to_vec(p.module().model.decode(state, z0, &mut Dropout::off()));
    p.normalizers().action.unnormalize(&mut at_mean);
    assert_eq!(proposal.concat(), at_mean);
    assert!(p.can_draw() && !p.is_stochastic());
    let drawn = ChunkPolicy::draw_chunks(&p, &obs, &[1, 2, 3]).unwrap();
    assert_eq!(drawn.len(), 3);
    assert!(drawn
        .iter()
        .all(|d| d.len() == c.chunk_size && d.iter().all(|a| a.len() == c.action_dim)));
    // Deterministic for the seeds, independent of the batch, different per seed and from the mean.
    assert_eq!(drawn, p.draw_chunks(&obs, &[1, 2, 3]).unwrap());
    // (A batch of one rounds its products differently: equal to float precision.)
    let alone = p.draw_chunks(&obs, &[2]).unwrap().remove(0);
    assert!(drawn[1]
        .concat()
        .iter()
        .zip(alone.concat())
        .all(|(a, b)| (a - b).abs() < 1e-5));
    assert_ne!(drawn[0], drawn[1]);
    assert!(drawn.iter().all(|d| *d != proposal));
    assert!(p.draw_chunks(&obs, &[]).unwrap().is_empty());
    assert!(matches!(p.draw_chunks(&[], &[1]), Err(PolicyError::Input(_))));
    assert!(matches!(
        p.draw_chunks(&[vec![0.0; 3]], &[1]),
        Err(PolicyError::Input(_))
    ));
    // Without the VAE there is no latent to draw.
    let flat = ActConfig {
        use_vae: false,
        ..c.clone()
    };
    let q = ActPolicy::new(flat.clone(), unit_norms(&flat), 3).unwrap();
    assert!(!q.can_draw());
    assert!(matches!(q.draw_chunks(&obs, &[1]), Err(PolicyError::Config(_))));
}
