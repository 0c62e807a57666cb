//! The ACT network, its seeded PyTorch-style initialisation and the CVAE loss.

use super::*;

/// LeRobot's `ACT` module (state-only). The five `vae_*` parts exist iff `use_vae`.
#[derive(Module, Debug)]
pub struct ActModel {
    /// CVAE encoder over `[CLS, state, actions]`.
    pub vae_encoder: Option<Encoder>,
    /// The CLS token, `[1, d]`.
    pub vae_encoder_cls_embed: Option<Embedding>,
    /// `obs_dim -> d` for the CVAE encoder.
    pub vae_encoder_robot_state_input_proj: Option<Linear>,
    /// `action_dim -> d` for the CVAE encoder.
    pub vae_encoder_action_input_proj: Option<Linear>,
    /// `d -> 2 latent_dim` (`mu`, then `log_var`).
    pub vae_encoder_latent_output_proj: Option<Linear>,
    /// Transformer encoder.
    pub encoder: Encoder,
    /// Transformer decoder.
    pub decoder: Decoder,
    /// `obs_dim -> d`.
    pub encoder_robot_state_input_proj: Linear,
    /// `latent_dim -> d`.
    pub encoder_latent_input_proj: Linear,
    /// Learned position embeddings of the two encoder tokens (latent, state), `[2, d]`.
    pub encoder_1d_feature_pos_embed: Embedding,
    /// Learned decoder queries' position embeddings, `[chunk_size, d]`.
    pub decoder_pos_embed: Embedding,
    /// `d -> action_dim`.
    pub action_head: Linear,
}

/// What the CVAE encoder needs in training.
pub struct VaeInput {
    /// Normalised action chunk, `[b, chunk, action_dim]`.
    pub actions: Tensor<3>,
    /// Additive key mask of `[CLS, state, actions]`, `[b, 1, 1, 2 + chunk]`.
    pub key_mask: Tensor<4>,
    /// Standard normal noise of the reparameterisation, `[b, latent_dim]`.
    pub eps: Tensor<2>,
}

/// ACT's fixed sinusoidal table (`create_sinusoidal_pos_embedding`): angle
/// `pos / 10000^(2 (j / 2) / d)`, sin on even `j`, cos on odd `j`. `[n, d]`.
pub fn sinusoidal_table(n: usize, d: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n * d);
    for pos in 0..n {
        for j in 0..d {
            let angle = pos as f64 / 10000f64.powf(2.0 * (j / 2) as f64 / d as f64);
            out.push(if j % 2 == 0 { angle.sin() } else { angle.cos() } as f32);
        }
    }
    out
}

impl ActModel {
    /// Predicted normalised chunks `[b, chunk, action_dim]` for normalised states `[b, obs_dim]`,
    /// and `(mu, log_var)` when `vae` is given (training). Without it `z = 0` (inference, or a
    /// model without VAE).
    pub fn forward(
        &self,
        state: Tensor<2>,
        vae: Option<VaeInput>,
        drop: &mut Dropout,
    ) -> (Tensor<3>, Option<(Tensor<2>, Tensor<2>)>) {
        let device = state.device();
        let [b, _] = state.dims();
        let d = self.decoder.norm.weight.dims()[0];
        let latent_dim = self.encoder_latent_input_proj.weight.dims()[1];
        let (z, stats) = match (vae, &self.vae_encoder) {
            (Some(v), Some(enc)) => {
                let (cls, sp, ap, op) = (
                    self.vae_encoder_cls_embed.as_ref().expect("VAE parts exist together"),
                    self.vae_encoder_robot_state_input_proj.as_ref().expect("VAE parts"),
                    self.vae_encoder_action_input_proj.as_ref().expect("VAE parts"),
                    self.vae_encoder_latent_output_proj.as_ref().expect("VAE parts"),
                );
                let tokens = Tensor::cat(
                    vec![
                        cls.batched(b),
                        sp.forward(state.clone()).unsqueeze_dim(1),
                        ap.forward(v.actions),
                    ],
                    1,
                );
                let l = tokens.dims()[1];
                let pos = Tensor::<2>::from_data(TensorData::new(sinusoidal_table(l, d), [l, d]), &device)
                    .unsqueeze::<3>()
                    .expand([b, l, d]);
                let out = enc.forward(tokens, pos, Some(v.key_mask), drop);
                let params = op.forward(out.narrow(1, 0, 1).reshape([b, d]));
                let mu = params.clone().narrow(1, 0, latent_dim);
                let log_var = params.narrow(1, latent_dim, latent_dim);
                // Reparameterisation: z = mu + sigma * eps, sigma = exp(log_var / 2).
                let z = mu.clone() + log_var.clone().mul_scalar(0.5).exp() * v.eps;
                (z, Some((mu, log_var)))
            }
            _ => (Tensor::zeros([b, latent_dim], &device), None),
        };
        (self.decode(state, z, drop), stats)
    }

    /// Predicted normalised chunks `[b, chunk, action_dim]` for normalised states `[b, obs_dim]`
    /// at the style latents `z` `[b, latent_dim]` (the CVAE's decoder side).
    pub fn decode(&self, state: Tensor<2>, z: Tensor<2>, drop: &mut Dropout) -> Tensor<3> {
        let device = state.device();
        let [b, _] = state.dims();
        let d = self.decoder.norm.weight.dims()[0];
        let chunk = self.decoder_pos_embed.weight.dims()[0];
        let tokens = Tensor::cat(
            vec![
                self.encoder_latent_input_proj.forward(z).unsqueeze_dim(1),
                self.encoder_robot_state_input_proj.forward(state).unsqueeze_dim(1),
            ],
            1,
        );
        let pos = self.encoder_1d_feature_pos_embed.batched(b);
        let memory = self.encoder.forward(tokens, pos.clone(), None, drop);
        let query_pos = self.decoder_pos_embed.batched(b);
        let x = Tensor::zeros([b, chunk, d], &device);
        let out = self.decoder.forward(x, memory, query_pos, pos, drop);
        self.action_head.forward(out)
    }
}

/// The saved module: `model.*` as in LeRobot's `ACTPolicy` state dict.
#[derive(Module, Debug)]
pub struct ActModule {
    /// The ACT network.
    pub model: ActModel,
}

/// PyTorch-style initialisation from one seeded stream: Linear `U(+-1/sqrt(in))` (weight and
/// bias), MultiheadAttention Xavier-uniform `in_proj_weight` and zero biases, LayerNorm (1, 0),
/// Embedding `N(0, 1)`; then, as LeRobot's `ACT._reset_parameters`, Xavier-uniform for every
/// matrix of the transformer encoder and decoder (not the CVAE encoder).
pub(super) struct Init<'a> {
    pub(super) rng: ChaCha8Rng,
    pub(super) device: &'a Device,
}

impl Init<'_> {
    fn param<const D: usize>(&self, data: Vec<f32>, shape: [usize; D]) -> Param<Tensor<D>> {
        Param::from_tensor(Tensor::from_data(TensorData::new(data, shape), self.device))
    }

    fn uniform<const D: usize>(&mut self, shape: [usize; D], bound: f64) -> Param<Tensor<D>> {
        let n = shape.iter().product();
        let data = (0..n)
            .map(|_| ((self.rng.gen::<f64>() * 2.0 - 1.0) * bound) as f32)
            .collect();
        self.param(data, shape)
    }

    pub(super) fn xavier(&mut self, out: usize, inp: usize) -> Param<Tensor<2>> {
        self.uniform([out, inp], (6.0 / (inp + out) as f64).sqrt())
    }

    pub(super) fn linear(&mut self, inp: usize, out: usize, xavier: bool) -> Linear {
        let bound = 1.0 / (inp as f64).sqrt();
        let weight = if xavier {
            self.xavier(out, inp)
        } else {
            self.uniform([out, inp], bound)
        };
        Linear {
            weight,
            bias: self.uniform([out], bound),
        }
    }

    pub(super) fn norm(&self, d: usize) -> LayerNorm {
        LayerNorm {
            weight: self.param(vec![1.0; d], [d]),
            bias: self.param(vec![0.0; d], [d]),
        }
    }

    pub(super) fn embedding(&mut self, n: usize, d: usize) -> Embedding {
        let data = gaussian(&mut self.rng, n * d);
        Embedding {
            weight: self.param(data, [n, d]),
        }
    }

    pub(super) fn attention(&mut self, d: usize, heads: usize, xavier: bool) -> MultiheadAttention {
        let in_proj_weight = self.xavier(3 * d, d);
        let mut out_proj = self.linear(d, d, xavier);
        out_proj.bias = self.param(vec![0.0; d], [d]);
        MultiheadAttention {
            in_proj_weight,
            in_proj_bias: self.param(vec![0.0; 3 * d], [3 * d]),
            out_proj,
            n_heads: heads,
        }
    }

    pub(super) fn encoder_layer(&mut self, c: &ActConfig, xavier: bool) -> EncoderLayer {
        let (d, ff) = (c.dim_model, c.dim_feedforward);
        EncoderLayer {
            self_attn: self.attention(d, c.n_heads, xavier),
            linear1: self.linear(d, ff, xavier),
            linear2: self.linear(ff, d, xavier),
            norm1: self.norm(d),
            norm2: self.norm(d),
        }
    }

    pub(super) fn decoder_layer(&mut self, c: &ActConfig) -> DecoderLayer {
        let (d, ff) = (c.dim_model, c.dim_feedforward);
        DecoderLayer {
            self_attn: self.attention(d, c.n_heads, true),
            multihead_attn: self.attention(d, c.n_heads, true),
            linear1: self.linear(d, ff, true),
            linear2: self.linear(ff, d, true),
            norm1: self.norm(d),
            norm2: self.norm(d),
            norm3: self.norm(d),
        }
    }

    pub(super) fn model(&mut self, c: &ActConfig) -> ActModule {
        let d = c.dim_model;
        let vae = c.use_vae;
        let model = ActModel {
            vae_encoder: vae.then(|| Encoder {
                layers: (0..c.n_vae_encoder_layers)
                    .map(|_| self.encoder_layer(c, false))
                    .collect(),
            }),
            vae_encoder_cls_embed: vae.then(|| self.embedding(1, d)),
            vae_encoder_robot_state_input_proj: vae.then(|| self.linear(c.obs_dim, d, false)),
            vae_encoder_action_input_proj: vae.then(|| self.linear(c.action_dim, d, false)),
            vae_encoder_latent_output_proj: vae.then(|| self.linear(d, 2 * c.latent_dim, false)),
            encoder: Encoder {
                layers: (0..c.n_encoder_layers).map(|_| self.encoder_layer(c, true)).collect(),
            },
            decoder: Decoder {
                layers: (0..c.n_decoder_layers).map(|_| self.decoder_layer(c)).collect(),
                norm: self.norm(d),
            },
            encoder_robot_state_input_proj: self.linear(c.obs_dim, d, false),
            encoder_latent_input_proj: self.linear(c.latent_dim, d, false),
            encoder_1d_feature_pos_embed: self.embedding(2, d),
            decoder_pos_embed: self.embedding(c.chunk_size, d),
            action_head: self.linear(d, c.action_dim, false),
        };
        ActModule { model }
    }
}

/// A freshly initialised network for `config` on `device`, deterministic for `seed`.
pub fn init_module(config: &ActConfig, seed: u64, device: &Device) -> ActModule {
    Init {
        rng: ChaCha8Rng::seed_from_u64(seed),
        device,
    }
    .model(config)
}

/// Additive key mask `[b, 1, 1, 2 + chunk]` of the CVAE encoder from `is_pad` (`b * chunk`):
/// CLS and state always attend, padded actions never (LeRobot's `key_padding_mask`).
pub(super) fn vae_key_mask(is_pad: &[bool], chunk: usize, device: &Device) -> Tensor<4> {
    let b = is_pad.len() / chunk;
    let mut data = Vec::with_capacity(b * (chunk + 2));
    for row in is_pad.chunks(chunk) {
        data.extend([0.0, 0.0]);
        data.extend(row.iter().map(|&p| if p { -1e9f32 } else { 0.0 }));
    }
    Tensor::from_data(TensorData::new(data, [b, 1, 1, chunk + 2]), device)
}

/// The parts of the ACT loss.
pub struct ActLoss {
    /// `l1 + kl_weight * kld`.
    pub total: Tensor<1>,
    /// Masked L1: `mean(|a - a_hat| * !is_pad)` over all elements, as LeRobot.
    pub l1: Tensor<1>,
    /// `mean_b sum_latent -0.5 (1 + log_var - mu^2 - exp(log_var))`; zero without VAE.
    pub kld: Tensor<1>,
}

/// ACT's training loss for a normalised batch: `state` `[b, obs_dim]`, `actions`
/// `[b, chunk, action_dim]`, `is_pad` `b * chunk` flags, `eps` the `b * latent_dim` noise.
pub fn act_loss(
    model: &ActModel,
    config: &ActConfig,
    state: Tensor<2>,
    actions: Tensor<3>,
    is_pad: &[bool],
    eps: Vec<f32>,
    drop: &mut Dropout,
) -> ActLoss {
    let device = state.device();
    let [b, chunk, a] = actions.dims();
    let vae = config.use_vae.then(|| VaeInput {
        actions: actions.clone(),
        key_mask: vae_key_mask(is_pad, chunk, &device),
        eps: Tensor::from_data(TensorData::new(eps, [b, config.latent_dim]), &device),
    });
    let (pred, stats) = model.forward(state, vae, drop);
    let keep: Vec<f32> = is_pad.iter().map(|&p| if p { 0.0 } else { 1.0 }).collect();
    let keep = Tensor::<3>::from_data(TensorData::new(keep, [b, chunk, 1]), &device).expand([b, chunk, a]);
    let l1 = ((actions - pred).abs() * keep).mean();
    let kld = match stats {
        Some((mu, log_var)) => {
            let terms = log_var.clone().add_scalar(1.0) - mu.powf_scalar(2.0) - log_var.exp();
            terms.sum_dim(1).mul_scalar(-0.5).mean()
        }
        None => Tensor::zeros([1], &device),
    };
    ActLoss {
        total: l1.clone() + kld.clone().mul_scalar(config.kl_weight),
        l1,
        kld,
    }
}
