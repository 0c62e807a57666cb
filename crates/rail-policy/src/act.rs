//! ACT, Action Chunking with Transformers (Zhao et al. 2023, "Learning Fine-Grained Bimanual
//! Manipulation with Low-Cost Hardware"), state-only, built as LeRobot's `modeling_act.py` builds
//! it (spec `policies.md`, "ACT"): a CVAE encoder over `[CLS, state, action chunk]` gives
//! `(mu, log_var)` of a style latent `z`; a post-norm transformer encoder over
//! `[latent_proj(z), state_proj(state)]` and a decoder over `chunk_size` learned queries predict
//! the whole normalised action chunk at once. `z = 0` at inference, so prediction is
//! deterministic.
//!
//! Parameter paths follow LeRobot's state dict (`model.encoder.layers.0.self_attn.in_proj_weight`,
//! `model.decoder.norm.weight`, `model.action_head.bias`, ...), and every weight is stored in
//! PyTorch's layout (`Linear.weight` is `[out, in]`, `in_proj_weight` `[3 d, d]` with rows q, k, v),
//! so a LeRobot state-only ACT checkpoint maps onto this module by name. What a loader has to
//! skip is LeRobot's non-trainable `model.vae_encoder_pos_enc` buffer (recomputed here) and its
//! normalisation buffers. Activations are batch-first here (`[batch, seq, d]`) where LeRobot is
//! sequence-first; the weights do not depend on it.

use std::collections::VecDeque;
use std::path::Path;

use burn::module::Param;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::{relu, softmax};
use burn::tensor::module::{layer_norm, linear};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::diffusion::{CONFIG_FILE, WEIGHTS_FILE};
use crate::error::PolicyError;
use crate::train_state::RngState;

/// Architecture of an [`ActPolicy`].
///
/// [`ActConfig::new`] is sized for a CPU (dim_model 128, 8 heads, feed-forward 512, 4 encoder,
/// 4 VAE-encoder and 1 decoder layers, chunks of 32); the published ACT is dim_model 512,
/// 8 heads, feed-forward 3200 (4 encoder layers, 1 effective decoder layer, chunk_size 100).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActConfig {
    /// Size of the robot state (the only observation of this state-only ACT).
    pub obs_dim: usize,
    /// Size of one action vector.
    pub action_dim: usize,
    /// Actions predicted per chunk (decoder queries).
    pub chunk_size: usize,
    /// Actions the caller executes before re-planning (LeRobot's `n_action_steps`).
    pub n_action_steps: usize,
    /// Transformer width.
    pub dim_model: usize,
    /// Attention heads; must divide `dim_model`.
    pub n_heads: usize,
    /// Hidden size of the ReLU feed-forward blocks.
    pub dim_feedforward: usize,
    /// Layers of the transformer encoder.
    pub n_encoder_layers: usize,
    /// Layers of the transformer decoder (LeRobot: 1, what the original code effectively used).
    pub n_decoder_layers: usize,
    /// Layers of the CVAE encoder.
    pub n_vae_encoder_layers: usize,
    /// Size of the latent `z`.
    pub latent_dim: usize,
    /// Dropout probability in every transformer layer (attention weights, residual branches,
    /// feed-forward hidden layer), active only in training.
    pub dropout: f64,
    /// Weight of the KL term of the loss.
    pub kl_weight: f64,
    /// Train with the CVAE encoder (else `z = 0` always and the loss is L1 alone).
    pub use_vae: bool,
    /// Temporal ensembling coefficient (`w_i = exp(-coeff i)`); LeRobot requires
    /// `n_action_steps == 1` with it. The ACT paper uses 0.01.
    pub temporal_ensemble_coeff: Option<f64>,
}

impl ActConfig {
    /// The CPU-sized defaults (see the type's documentation) with LeRobot's remaining values:
    /// latent 32, dropout 0.1, KL weight 10, VAE on, no temporal ensembling.
    pub fn new(obs_dim: usize, action_dim: usize) -> Self {
        Self {
            obs_dim,
            action_dim,
            chunk_size: 32,
            n_action_steps: 16,
            dim_model: 128,
            n_heads: 8,
            dim_feedforward: 512,
            n_encoder_layers: 4,
            n_decoder_layers: 1,
            n_vae_encoder_layers: 4,
            latent_dim: 32,
            dropout: 0.1,
            kl_weight: 10.0,
            use_vae: true,
            temporal_ensemble_coeff: None,
        }
    }

    /// Checks every constraint; called by all constructors and by [`ActPolicy::load`].
    pub fn validate(&self) -> Result<(), PolicyError> {
        let err = |m: String| Err(PolicyError::Config(m));
        for (name, v) in [
            ("obs_dim", self.obs_dim),
            ("action_dim", self.action_dim),
            ("chunk_size", self.chunk_size),
            ("dim_model", self.dim_model),
            ("n_heads", self.n_heads),
            ("dim_feedforward", self.dim_feedforward),
            ("n_encoder_layers", self.n_encoder_layers),
            ("n_decoder_layers", self.n_decoder_layers),
            ("latent_dim", self.latent_dim),
        ] {
            if v == 0 {
                return err(format!("{name} must be positive"));
            }
        }
        if self.use_vae && self.n_vae_encoder_layers == 0 {
            return err("n_vae_encoder_layers must be positive when use_vae is set".into());
        }
        if self.n_action_steps == 0 || self.n_action_steps > self.chunk_size {
            return err(format!(
                "n_action_steps {} must be in 1..=chunk_size ({})",
                self.n_action_steps, self.chunk_size
            ));
        }
        if !self.dim_model.is_multiple_of(self.n_heads) {
            return err(format!(
                "n_heads {} must divide dim_model {}",
                self.n_heads, self.dim_model
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return err(format!("dropout {} must be in [0, 1)", self.dropout));
        }
        if !(self.kl_weight.is_finite() && self.kl_weight >= 0.0) {
            return err(format!("kl_weight {} must be finite and >= 0", self.kl_weight));
        }
        if let Some(c) = self.temporal_ensemble_coeff {
            if !c.is_finite() {
                return err(format!("temporal_ensemble_coeff {c} must be finite"));
            }
            if self.n_action_steps != 1 {
                return err(format!(
                    "temporal_ensemble_coeff needs n_action_steps 1 (a new chunk every step), got {}",
                    self.n_action_steps
                ));
            }
        }
        Ok(())
    }
}

/// Optimisation settings of [`ActTrainer`]: AdamW with betas (0.9, 0.999) and weight decay 1e-4
/// as in LeRobot's ACT preset. The spec's lr 1e-5 belongs to ACT's ~100k-step ALOHA runs at
/// dim_model 512; a CPU budget is a few thousand steps (about 1.3 s each at batch 64 and the
/// default size here), so the default is 1e-4, the usual AdamW rate for a post-norm transformer
/// of width 128 without warm-up. (The tiny test model overfits at 1e-3 in 1500 steps.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActTrainConfig {
    /// Learning rate (constant, as LeRobot's ACT preset has no scheduler).
    pub lr: f64,
    /// AdamW beta_1.
    pub beta_1: f32,
    /// AdamW beta_2.
    pub beta_2: f32,
    /// AdamW epsilon.
    pub epsilon: f32,
    /// AdamW decoupled weight decay.
    pub weight_decay: f32,
    /// Windows per training step (used by [`train_act`]).
    pub batch_size: usize,
}

impl Default for ActTrainConfig {
    fn default() -> Self {
        Self {
            lr: 1e-4,
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon: 1e-8,
            weight_decay: 1e-4,
            batch_size: 64,
        }
    }
}

/// Per-dimension mean/std normalisation `y = (x - mean) / std` (LeRobot's `MEAN_STD`), with the
/// std clipped to at least [`Self::MIN_STD`] so that constant dimensions stay finite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeanStdNormalizer {
    /// Per-dimension mean.
    pub mean: Vec<f32>,
    /// Per-dimension standard deviation (population), `>= MIN_STD`.
    pub std: Vec<f32>,
}

impl MeanStdNormalizer {
    /// Lower bound of the std (spec: clipped >= 1e-2).
    pub const MIN_STD: f32 = 1e-2;

    /// Statistics over the given rows (each `dim` long).
    pub fn fit<'a>(dim: usize, rows: impl IntoIterator<Item = &'a [f32]>) -> Result<Self, PolicyError> {
        let (mut sum, mut sq, mut n) = (vec![0.0f64; dim], vec![0.0f64; dim], 0usize);
        for row in rows {
            if row.len() != dim {
                return Err(PolicyError::Input(format!(
                    "row of length {} where {dim} expected",
                    row.len()
                )));
            }
            for (i, &v) in row.iter().enumerate() {
                sum[i] += v as f64;
                sq[i] += v as f64 * v as f64;
            }
            n += 1;
        }
        if n == 0 {
            return Err(PolicyError::Input("no rows to fit a normaliser".into()));
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
        let std = sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| ((q / n as f64 - m * m).max(0.0).sqrt() as f32).max(Self::MIN_STD))
            .collect();
        Ok(Self {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std,
        })
    }

    /// Dimension count.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Normalises a flat buffer of consecutive rows in place.
    pub fn normalize(&self, data: &mut [f32]) {
        for (j, v) in data.iter_mut().enumerate() {
            let i = j % self.dim();
            *v = (*v - self.mean[i]) / self.std[i];
        }
    }

    /// Inverse of [`normalize`](Self::normalize), in place.
    pub fn unnormalize(&self, data: &mut [f32]) {
        for (j, v) in data.iter_mut().enumerate() {
            let i = j % self.dim();
            *v = *v * self.std[i] + self.mean[i];
        }
    }

    fn check(&self, name: &str, dim: usize) -> Result<(), PolicyError> {
        if self.mean.len() != dim || self.std.len() != dim {
            return Err(PolicyError::Config(format!(
                "{name} normaliser has {} means and {} stds where {dim} expected",
                self.mean.len(),
                self.std.len()
            )));
        }
        if self.mean.iter().any(|m| !m.is_finite()) || self.std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(PolicyError::Config(format!(
                "{name} normaliser needs finite means and positive stds"
            )));
        }
        Ok(())
    }
}

/// The state and action normalisers of an ACT policy, fitted on its training set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActNormalizers {
    /// Robot-state normaliser (`obs_dim`).
    pub state: MeanStdNormalizer,
    /// Action normaliser (`action_dim`).
    pub action: MeanStdNormalizer,
}

impl ActNormalizers {
    /// Fits both on every frame of `dataset`.
    pub fn fit(dataset: &Dataset, obs_dim: usize, action_dim: usize) -> Result<Self, PolicyError> {
        let eps = || dataset.episodes.iter();
        Ok(Self {
            state: MeanStdNormalizer::fit(obs_dim, eps().flat_map(|e| e.observation.iter().map(Vec::as_slice)))?,
            action: MeanStdNormalizer::fit(action_dim, eps().flat_map(|e| e.action.iter().map(Vec::as_slice)))?,
        })
    }

    fn check(&self, c: &ActConfig) -> Result<(), PolicyError> {
        self.state.check("state", c.obs_dim)?;
        self.action.check("action", c.action_dim)
    }
}

// ---------------------------------------------------------------------------------------------
// Layers.

/// Dropout driven by its own seeded stream, so that training is deterministic for a seed
/// whatever else draws from burn's global generator. [`Dropout::off`] is the identity
/// (inference, gradient checks).
pub struct Dropout {
    prob: f64,
    rng: Option<ChaCha8Rng>,
}

impl Dropout {
    /// No dropout.
    pub fn off() -> Self {
        Self { prob: 0.0, rng: None }
    }

    /// Dropout with probability `prob`, masks drawn from a stream seeded with `seed`.
    pub fn new(prob: f64, seed: u64) -> Self {
        Self {
            prob,
            rng: (prob > 0.0).then(|| ChaCha8Rng::seed_from_u64(seed)),
        }
    }

    /// Zeroes each element with probability `prob` and scales the rest by `1 / (1 - prob)`.
    pub fn apply<const D: usize>(&mut self, x: Tensor<D>) -> Tensor<D> {
        let Some(rng) = self.rng.as_mut() else {
            return x;
        };
        let dims = x.dims();
        let keep = 1.0 - self.prob;
        let scale = (1.0 / keep) as f32;
        let mask: Vec<f32> = (0..dims.iter().product::<usize>())
            .map(|_| if rng.gen::<f64>() < keep { scale } else { 0.0 })
            .collect();
        let mask = Tensor::from_data(TensorData::new(mask, dims), &x.device());
        x * mask
    }
}

/// `nn.Linear` in PyTorch's layout: `weight` `[out, in]`, `bias` `[out]`.
#[derive(Module, Debug)]
pub struct Linear {
    /// `[out, in]`.
    pub weight: Param<Tensor<2>>,
    /// `[out]`.
    pub bias: Param<Tensor<1>>,
}

impl Linear {
    /// `x W^T + b` over the last dimension.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        linear(x, self.weight.val().transpose(), Some(self.bias.val()))
    }
}

/// `nn.LayerNorm(d)` (eps 1e-5) with PyTorch's parameter names.
#[derive(Module, Debug)]
pub struct LayerNorm {
    /// Scale, `[d]`.
    pub weight: Param<Tensor<1>>,
    /// Shift, `[d]`.
    pub bias: Param<Tensor<1>>,
}

impl LayerNorm {
    /// Normalises over the last dimension.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        layer_norm(x, self.weight.val(), Some(self.bias.val()), 1e-5)
    }
}

/// `nn.Embedding(n, d)`; ACT uses its rows directly as learned position embeddings / the CLS
/// token (`.weight`), never by index lookup.
#[derive(Module, Debug)]
pub struct Embedding {
    /// `[n, d]`.
    pub weight: Param<Tensor<2>>,
}

impl Embedding {
    /// The rows repeated over a batch: `[batch, n, d]`.
    pub fn batched(&self, batch: usize) -> Tensor<3> {
        let [n, d] = self.weight.dims();
        self.weight.val().unsqueeze::<3>().expand([batch, n, d])
    }
}

/// `nn.MultiheadAttention(d, n_heads, dropout)` with the packed input projection
/// (`in_proj_weight` rows q, k, v) and scaled dot-product attention per head.
#[derive(Module, Debug)]
pub struct MultiheadAttention {
    /// `[3 d, d]`, rows `W_q; W_k; W_v`.
    pub in_proj_weight: Param<Tensor<2>>,
    /// `[3 d]`.
    pub in_proj_bias: Param<Tensor<1>>,
    /// Output projection.
    pub out_proj: Linear,
    /// Head count.
    pub n_heads: usize,
}

impl MultiheadAttention {
    /// `query` `[b, lq, d]`, `key` and `value` `[b, lk, d]`; `key_mask` an additive `[b, 1, 1, lk]`
    /// mask (0 to attend, a large negative number for LeRobot's `key_padding_mask`). Dropout acts
    /// on the attention weights, as in PyTorch. Returns `[b, lq, d]`.
    pub fn forward(
        &self,
        query: Tensor<3>,
        key: Tensor<3>,
        value: Tensor<3>,
        key_mask: Option<Tensor<4>>,
        drop: &mut Dropout,
    ) -> Tensor<3> {
        let [b, lq, d] = query.dims();
        let lk = key.dims()[1];
        let (h, hd) = (self.n_heads, d / self.n_heads);
        let (w, bias) = (self.in_proj_weight.val(), self.in_proj_bias.val());
        let proj = |x: Tensor<3>, i: usize, l: usize| {
            let wi = w.clone().narrow(0, i * d, d).transpose();
            linear(x, wi, Some(bias.clone().narrow(0, i * d, d)))
                .reshape([b, l, h, hd])
                .swap_dims(1, 2)
        };
        let q = proj(query, 0, lq).mul_scalar(1.0 / (hd as f64).sqrt());
        let k = proj(key, 1, lk);
        let v = proj(value, 2, lk);
        let mut scores = q.matmul(k.swap_dims(2, 3));
        if let Some(m) = key_mask {
            scores = scores + m.expand([b, h, lq, lk]);
        }
        let attn = drop.apply(softmax(scores, 3));
        let out = attn.matmul(v).swap_dims(1, 2).reshape([b, lq, d]);
        self.out_proj.forward(out)
    }
}

/// LeRobot's `ACTEncoderLayer`, post-norm: self-attention with `q = k = x + pos`, `v = x`, then
/// a ReLU feed-forward block, each `norm(x + dropout(branch))`.
#[derive(Module, Debug)]
pub struct EncoderLayer {
    /// Self-attention.
    pub self_attn: MultiheadAttention,
    /// `d -> dim_feedforward`.
    pub linear1: Linear,
    /// `dim_feedforward -> d`.
    pub linear2: Linear,
    /// After the attention residual.
    pub norm1: LayerNorm,
    /// After the feed-forward residual.
    pub norm2: LayerNorm,
}

impl EncoderLayer {
    /// `x`, `pos`: `[b, l, d]`.
    pub fn forward(&self, x: Tensor<3>, pos: Tensor<3>, key_mask: Option<Tensor<4>>, drop: &mut Dropout) -> Tensor<3> {
        let qk = x.clone() + pos;
        let a = self.self_attn.forward(qk.clone(), qk, x.clone(), key_mask, drop);
        let x = self.norm1.forward(x + drop.apply(a));
        let f = self.linear2.forward(drop.apply(relu(self.linear1.forward(x.clone()))));
        self.norm2.forward(x + drop.apply(f))
    }
}

/// LeRobot's `ACTEncoder` (post-norm: no final norm).
#[derive(Module, Debug)]
pub struct Encoder {
    /// The layers.
    pub layers: Vec<EncoderLayer>,
}

impl Encoder {
    /// Every layer with the same position embedding and mask.
    pub fn forward(
        &self,
        mut x: Tensor<3>,
        pos: Tensor<3>,
        key_mask: Option<Tensor<4>>,
        drop: &mut Dropout,
    ) -> Tensor<3> {
        for layer in &self.layers {
            x = layer.forward(x, pos.clone(), key_mask.clone(), drop);
        }
        x
    }
}

/// LeRobot's `ACTDecoderLayer`, post-norm: self-attention (`q = k = x + query_pos`, `v = x`),
/// cross-attention (query `x + query_pos`, key `memory + memory_pos`, value `memory`), ReLU
/// feed-forward.
#[derive(Module, Debug)]
pub struct DecoderLayer {
    /// Self-attention over the queries.
    pub self_attn: MultiheadAttention,
    /// Cross-attention to the encoder output.
    pub multihead_attn: MultiheadAttention,
    /// `d -> dim_feedforward`.
    pub linear1: Linear,
    /// `dim_feedforward -> d`.
    pub linear2: Linear,
    /// After self-attention.
    pub norm1: LayerNorm,
    /// After cross-attention.
    pub norm2: LayerNorm,
    /// After the feed-forward block.
    pub norm3: LayerNorm,
}

impl DecoderLayer {
    /// `x`, `query_pos`: `[b, lq, d]`; `memory`, `memory_pos`: `[b, lm, d]`.
    pub fn forward(
        &self,
        x: Tensor<3>,
        memory: Tensor<3>,
        query_pos: Tensor<3>,
        memory_pos: Tensor<3>,
        drop: &mut Dropout,
    ) -> Tensor<3> {
        let qk = x.clone() + query_pos.clone();
        let a = self.self_attn.forward(qk.clone(), qk, x.clone(), None, drop);
        let x = self.norm1.forward(x + drop.apply(a));
        let a = self
            .multihead_attn
            .forward(x.clone() + query_pos, memory.clone() + memory_pos, memory, None, drop);
        let x = self.norm2.forward(x + drop.apply(a));
        let f = self.linear2.forward(drop.apply(relu(self.linear1.forward(x.clone()))));
        self.norm3.forward(x + drop.apply(f))
    }
}

/// LeRobot's `ACTDecoder`: the layers and a final LayerNorm.
#[derive(Module, Debug)]
pub struct Decoder {
    /// The layers.
    pub layers: Vec<DecoderLayer>,
    /// Final norm (`model.decoder.norm`).
    pub norm: LayerNorm,
}

impl Decoder {
    /// Every layer, then the final norm.
    pub fn forward(
        &self,
        mut x: Tensor<3>,
        memory: Tensor<3>,
        query_pos: Tensor<3>,
        memory_pos: Tensor<3>,
        drop: &mut Dropout,
    ) -> Tensor<3> {
        for layer in &self.layers {
            x = layer.forward(x, memory.clone(), query_pos.clone(), memory_pos.clone(), drop);
        }
        self.norm.forward(x)
    }
}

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
        let chunk = self.decoder_pos_embed.weight.dims()[0];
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
        (self.action_head.forward(out), stats)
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
struct Init<'a> {
    rng: ChaCha8Rng,
    device: &'a Device,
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

    fn xavier(&mut self, out: usize, inp: usize) -> Param<Tensor<2>> {
        self.uniform([out, inp], (6.0 / (inp + out) as f64).sqrt())
    }

    fn linear(&mut self, inp: usize, out: usize, xavier: bool) -> Linear {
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

    fn norm(&self, d: usize) -> LayerNorm {
        LayerNorm {
            weight: self.param(vec![1.0; d], [d]),
            bias: self.param(vec![0.0; d], [d]),
        }
    }

    fn embedding(&mut self, n: usize, d: usize) -> Embedding {
        let data = gaussian(&mut self.rng, n * d);
        Embedding {
            weight: self.param(data, [n, d]),
        }
    }

    fn attention(&mut self, d: usize, heads: usize, xavier: bool) -> MultiheadAttention {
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

    fn encoder_layer(&mut self, c: &ActConfig, xavier: bool) -> EncoderLayer {
        let (d, ff) = (c.dim_model, c.dim_feedforward);
        EncoderLayer {
            self_attn: self.attention(d, c.n_heads, xavier),
            linear1: self.linear(d, ff, xavier),
            linear2: self.linear(ff, d, xavier),
            norm1: self.norm(d),
            norm2: self.norm(d),
        }
    }

    fn decoder_layer(&mut self, c: &ActConfig) -> DecoderLayer {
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

    fn model(&mut self, c: &ActConfig) -> ActModule {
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

/// Standard normal samples from a seeded ChaCha8 stream (Box-Muller).
fn gaussian(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1: f64 = 1.0 - rng.gen::<f64>();
        let u2: f64 = rng.gen();
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        out.push((r * a.cos()) as f32);
        out.push((r * a.sin()) as f32);
    }
    out.truncate(n);
    out
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("float tensor")
}

/// Additive key mask `[b, 1, 1, 2 + chunk]` of the CVAE encoder from `is_pad` (`b * chunk`):
/// CLS and state always attend, padded actions never (LeRobot's `key_padding_mask`).
fn vae_key_mask(is_pad: &[bool], chunk: usize, device: &Device) -> Tensor<4> {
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

// ---------------------------------------------------------------------------------------------
// Policy.

/// What `config.json` of a saved ACT policy holds.
#[derive(Serialize, Deserialize)]
struct SavedConfig {
    #[serde(rename = "type")]
    kind: String,
    config: ActConfig,
    normalizers: ActNormalizers,
}

/// A trained (or freshly initialised) ACT policy ready for inference.
#[derive(Debug, Clone)]
pub struct ActPolicy {
    config: ActConfig,
    norms: ActNormalizers,
    module: ActModule,
    device: Device,
}

impl ActPolicy {
    /// A policy with random weights (deterministic for `seed`).
    pub fn new(config: ActConfig, norms: ActNormalizers, seed: u64) -> Result<Self, PolicyError> {
        config.validate()?;
        norms.check(&config)?;
        let device = Device::flex();
        let module = init_module(&config, seed, &device);
        Ok(Self {
            config,
            norms,
            module,
            device,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ActConfig {
        &self.config
    }

    /// The state and action normalisers.
    pub fn normalizers(&self) -> &ActNormalizers {
        &self.norms
    }

    /// The network (`model.*`).
    pub fn module(&self) -> &ActModule {
        &self.module
    }

    /// Trainable parameter count.
    pub fn num_params(&self) -> usize {
        self.module.num_params()
    }

    /// A temporal ensembler for this policy's chunks, when the config asks for one.
    pub fn temporal_ensembler(&self) -> Option<TemporalEnsembler> {
        self.config
            .temporal_ensemble_coeff
            .map(|c| TemporalEnsembler::new(c, self.config.chunk_size).expect("config validated"))
    }

    /// One chunk of `chunk_size` actions (raw units) for the last observation of a history;
    /// `chunk[0]` is the action at that observation. Deterministic (`z = 0`).
    pub fn predict_chunk(&self, obs_history: &[Vec<f32>]) -> Result<Vec<Vec<f32>>, PolicyError> {
        let last = obs_history
            .last()
            .ok_or_else(|| PolicyError::Input("empty observation history".into()))?;
        Ok(self.predict_chunks(std::slice::from_ref(last))?.remove(0))
    }

    /// Batched prediction: one chunk per state.
    pub fn predict_chunks(&self, states: &[Vec<f32>]) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        let c = &self.config;
        if states.is_empty() {
            return Err(PolicyError::Input("no states to predict from".into()));
        }
        let mut flat = Vec::with_capacity(states.len() * c.obs_dim);
        for s in states {
            if s.len() != c.obs_dim {
                return Err(PolicyError::Input(format!(
                    "observation of length {} where {} expected",
                    s.len(),
                    c.obs_dim
                )));
            }
            flat.extend_from_slice(s);
        }
        self.norms.state.normalize(&mut flat);
        let state = Tensor::from_data(TensorData::new(flat, [states.len(), c.obs_dim]), &self.device);
        let (pred, _) = self.module.model.forward(state, None, &mut Dropout::off());
        let mut x = to_vec(pred);
        self.norms.action.unnormalize(&mut x);
        Ok(x.chunks(c.chunk_size * c.action_dim)
            .map(|chunk| chunk.chunks(c.action_dim).map(<[f32]>::to_vec).collect())
            .collect())
    }

    /// Writes `config.json` (`"type": "act"`, config, normalisers) and `model.safetensors`.
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        let saved = SavedConfig {
            kind: "act".into(),
            config: self.config.clone(),
            normalizers: self.norms.clone(),
        };
        crate::diffusion::save_checkpoint(dir, &saved, &self.module, WEIGHTS_FILE)
    }

    /// Reads a directory written by [`save`](Self::save). Every tensor must be present with the
    /// shape the config implies, and no other tensor may be there.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let saved: SavedConfig = crate::checkpoint::read_json(dir, CONFIG_FILE)?;
        if saved.kind != "act" {
            return Err(PolicyError::Checkpoint(format!(
                "policy type {:?}, expected \"act\"",
                saved.kind
            )));
        }
        saved.config.validate()?;
        saved.normalizers.check(&saved.config)?;
        let device = Device::flex();
        let mut module = init_module(&saved.config, 0, &device);
        crate::diffusion::load_weights(&mut module, &dir.join(WEIGHTS_FILE))?;
        Ok(Self {
            config: saved.config,
            norms: saved.normalizers,
            module,
            device,
        })
    }
}

impl crate::policy::ChunkPolicy for ActPolicy {
    fn kind(&self) -> &'static str {
        "act"
    }
    fn obs_dim(&self) -> usize {
        self.config.obs_dim
    }
    fn action_dim(&self) -> usize {
        self.config.action_dim
    }
    fn n_obs_steps(&self) -> usize {
        1
    }
    fn chunk_len(&self) -> usize {
        self.config.chunk_size
    }
    fn n_action_steps(&self) -> usize {
        self.config.n_action_steps
    }
    /// ACT does not sample at inference (`z = 0`): `seed` is ignored.
    fn predict_chunk(&self, obs_history: &[Vec<f32>], _seed: u64) -> Result<Vec<Vec<f32>>, PolicyError> {
        ActPolicy::predict_chunk(self, obs_history)
    }
}

/// LeRobot's `ACTTemporalEnsembler` for one stream: a chunk is predicted every step, and the
/// action executed at time `t` is the weighted mean of every prediction for `t`, with weight
/// `w_i = exp(-coeff i)` where `i = 0` is the oldest chunk (ACT paper, section IV). Kept as a
/// running weighted average, as LeRobot does.
#[derive(Debug, Clone)]
pub struct TemporalEnsembler {
    weights: Vec<f64>,
    cumsum: Vec<f64>,
    /// Running averages for the next `chunk_size - 1` steps, with their prediction counts.
    pending: VecDeque<(Vec<f64>, usize)>,
}

impl TemporalEnsembler {
    /// An ensembler for chunks of `chunk_size` actions.
    pub fn new(coeff: f64, chunk_size: usize) -> Result<Self, PolicyError> {
        if !coeff.is_finite() || chunk_size == 0 {
            return Err(PolicyError::Config(format!(
                "temporal ensembling needs a finite coefficient ({coeff}) and chunk_size > 0 ({chunk_size})"
            )));
        }
        let weights: Vec<f64> = (0..chunk_size).map(|i| (-coeff * i as f64).exp()).collect();
        let cumsum = weights
            .iter()
            .scan(0.0, |s, w| {
                *s += w;
                Some(*s)
            })
            .collect();
        Ok(Self {
            weights,
            cumsum,
            pending: VecDeque::new(),
        })
    }

    /// The weights `w_i`, oldest chunk first.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Forgets all pending predictions (a new episode).
    pub fn reset(&mut self) {
        self.pending.clear();
    }

    /// Adds the chunk predicted at this step and returns the action to execute now.
    pub fn update(&mut self, chunk: &[Vec<f32>]) -> Result<Vec<f32>, PolicyError> {
        let n = self.weights.len();
        if chunk.len() != n {
            return Err(PolicyError::Input(format!(
                "chunk of {} actions where {n} expected",
                chunk.len()
            )));
        }
        let dim = chunk[0].len();
        if chunk.iter().any(|a| a.len() != dim) || self.pending.front().is_some_and(|(a, _)| a.len() != dim) {
            return Err(PolicyError::Input("actions of different sizes".into()));
        }
        // avg_k = sum_{i<k} w_i a_i / cumsum_{k-1}, updated with the k-th (newest) prediction.
        for ((avg, count), new) in self.pending.iter_mut().zip(chunk) {
            let k = *count;
            for (v, &x) in avg.iter_mut().zip(new) {
                *v = (*v * self.cumsum[k - 1] + x as f64 * self.weights[k]) / self.cumsum[k];
            }
            *count = (k + 1).min(n);
        }
        for a in &chunk[self.pending.len()..] {
            self.pending.push_back((a.iter().map(|&v| v as f64).collect(), 1));
        }
        let (now, _) = self.pending.pop_front().expect("chunk_size > 0");
        Ok(now.iter().map(|&v| v as f32).collect())
    }
}

// ---------------------------------------------------------------------------------------------
// Training.

/// ACT training state: the autodiff network, its AdamW state and the seeded streams of the
/// reparameterisation noise and the dropout masks.
pub struct ActTrainer {
    config: ActConfig,
    train: ActTrainConfig,
    norms: ActNormalizers,
    model: Option<ActModule>,
    optim: ModuleOptimizer,
    rng: ChaCha8Rng,
    drop: Dropout,
    step: usize,
    device: Device,
}

impl ActTrainer {
    /// A trainer with freshly initialised weights; `seed` fixes initialisation, noise and dropout.
    pub fn new(
        config: ActConfig,
        train: ActTrainConfig,
        norms: ActNormalizers,
        seed: u64,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        norms.check(&config)?;
        if !(train.lr.is_finite() && train.lr > 0.0) {
            return Err(PolicyError::Config(format!("lr {} must be finite and > 0", train.lr)));
        }
        let device = Device::flex().autodiff();
        let model = init_module(&config, seed, &device);
        let optim = AdamWConfig::new()
            .with_beta_1(train.beta_1)
            .with_beta_2(train.beta_2)
            .with_epsilon(train.epsilon)
            .with_weight_decay(train.weight_decay)
            .init();
        Ok(Self {
            drop: Dropout::new(config.dropout, seed ^ 0xD1B5_4A32_D192_ED03),
            config,
            train,
            norms,
            model: Some(model),
            optim,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15),
            step: 0,
            device,
        })
    }

    /// Optimiser steps taken so far.
    pub fn steps_done(&self) -> usize {
        self.step
    }

    /// The optimisation settings in use.
    pub fn train_config(&self) -> &ActTrainConfig {
        &self.train
    }

    /// One step on a batch in raw units without padding: `obs` `batch * obs_dim` values,
    /// `actions` `batch * chunk_size * action_dim`. Returns the loss.
    pub fn step(&mut self, obs: &[f32], actions: &[f32]) -> Result<f32, PolicyError> {
        let chunk = self.config.chunk_size;
        let b = obs.len() / self.config.obs_dim.max(1);
        self.step_masked(obs, actions, &vec![false; b * chunk])
    }

    /// One step where `is_pad` (`batch * chunk_size`) marks actions past the episode's end:
    /// they are left out of the L1 term and masked out of the CVAE encoder's attention.
    pub fn step_masked(&mut self, obs: &[f32], actions: &[f32], is_pad: &[bool]) -> Result<f32, PolicyError> {
        let c = &self.config;
        let aw = c.chunk_size * c.action_dim;
        let b = obs.len() / c.obs_dim;
        if b == 0 || obs.len() != b * c.obs_dim || actions.len() != b * aw || is_pad.len() != b * c.chunk_size {
            return Err(PolicyError::Input(format!(
                "batch sizes disagree: {} state values (of {}), {} action values (chunks of {aw}), {} pad flags",
                obs.len(),
                c.obs_dim,
                actions.len(),
                is_pad.len()
            )));
        }
        let mut state = obs.to_vec();
        self.norms.state.normalize(&mut state);
        let mut target = actions.to_vec();
        self.norms.action.normalize(&mut target);
        let state = Tensor::from_data(TensorData::new(state, [b, c.obs_dim]), &self.device);
        let target = Tensor::from_data(TensorData::new(target, [b, c.chunk_size, c.action_dim]), &self.device);
        let eps = if c.use_vae {
            gaussian(&mut self.rng, b * c.latent_dim)
        } else {
            Vec::new()
        };
        let module = self.model.take().expect("model is always put back");
        let loss = act_loss(&module.model, c, state, target, is_pad, eps, &mut self.drop).total;
        let loss_value = to_vec(loss.clone())[0];
        let grads = GradientsParams::from_grads(loss.backward(), &module);
        self.model = Some(self.optim.step(self.train.lr, module, grads));
        self.step += 1;
        Ok(loss_value)
    }

    /// The current weights as an inference policy.
    pub fn policy(&self) -> ActPolicy {
        ActPolicy {
            config: self.config.clone(),
            norms: self.norms.clone(),
            module: self.model.as_ref().expect("model present").valid(),
            device: Device::flex(),
        }
    }
}

/// Training windows of a dataset: the state at frame `i` and the actions `i..i + chunk_size`,
/// padded past the episode's end with its last action and flagged (LeRobot's `action_is_pad`).
pub struct ActWindows<'a> {
    dataset: &'a Dataset,
    frames: Vec<(usize, usize)>,
    chunk_size: usize,
}

impl<'a> ActWindows<'a> {
    /// Every frame of every episode starts a window.
    pub fn new(dataset: &'a Dataset, chunk_size: usize) -> Result<Self, PolicyError> {
        let mut frames = Vec::new();
        for (e, ep) in dataset.episodes.iter().enumerate() {
            if ep.observation.len() != ep.action.len() {
                return Err(PolicyError::Input(format!(
                    "episode {e}: observation and action counts differ"
                )));
            }
            frames.extend((0..ep.action.len()).map(|i| (e, i)));
        }
        if frames.is_empty() {
            return Err(PolicyError::Input("dataset has no frames".into()));
        }
        Ok(Self {
            dataset,
            frames,
            chunk_size,
        })
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether there are no windows (never true for a constructed sampler).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Appends window `k` to the buffers (state, flattened actions, pad flags).
    pub fn window_into(&self, k: usize, obs: &mut Vec<f32>, actions: &mut Vec<f32>, is_pad: &mut Vec<bool>) {
        let (e, i) = self.frames[k];
        let ep = &self.dataset.episodes[e];
        let last = ep.action.len() - 1;
        obs.extend_from_slice(&ep.observation[i]);
        for j in i..i + self.chunk_size {
            actions.extend_from_slice(&ep.action[j.min(last)]);
            is_pad.push(j > last);
        }
    }
}

/// Fits the normalisers on `dataset`, trains for `steps` steps of `train.batch_size` random
/// windows and returns the policy. `progress(step, loss)` is called after every step.
pub fn train_act(
    dataset: &Dataset,
    config: ActConfig,
    train: ActTrainConfig,
    steps: usize,
    seed: u64,
    progress: impl FnMut(usize, f32),
) -> Result<ActPolicy, PolicyError> {
    let mut run = ActRun::new(dataset, config, train, seed)?;
    run.run_until(steps, progress, None::<(usize, fn(&ActRun) -> Result<(), PolicyError>)>)?;
    Ok(run.trainer.policy())
}

/// A training run that can be saved and resumed exactly (weights, AdamW moments, the latent,
/// dropout and window streams): resuming and training on gives the weights of never stopping.
pub struct ActRun<'a> {
    /// The trainer.
    pub trainer: ActTrainer,
    windows: ActWindows<'a>,
    rng: ChaCha8Rng,
    /// Loss of every step so far.
    pub losses: Vec<f32>,
    frames: usize,
}

/// `train_state/state.json` of a saved ACT run.
#[derive(Serialize, Deserialize)]
struct ActRunState {
    #[serde(rename = "type")]
    kind: String,
    step: usize,
    config: ActConfig,
    train: ActTrainConfig,
    normalizers: ActNormalizers,
    trainer_rng: RngState,
    dropout_rng: Option<RngState>,
    window_rng: RngState,
    dataset_frames: usize,
    losses: Vec<f32>,
}

impl<'a> ActRun<'a> {
    /// A fresh run: fits the normalisers on `dataset` and initialises the trainer with `seed`.
    pub fn new(dataset: &'a Dataset, config: ActConfig, train: ActTrainConfig, seed: u64) -> Result<Self, PolicyError> {
        config.validate()?;
        let norms = ActNormalizers::fit(dataset, config.obs_dim, config.action_dim)?;
        let windows = ActWindows::new(dataset, config.chunk_size)?;
        Ok(Self {
            trainer: ActTrainer::new(config, train, norms, seed)?,
            windows,
            rng: ChaCha8Rng::seed_from_u64(seed.wrapping_add(1)),
            losses: Vec::new(),
            frames: crate::train_state::dataset_frames(dataset),
        })
    }

    /// Trains until `steps` steps are done in total, calling `progress(step, loss)` after each
    /// and, with `checkpoint = Some((every, save))`, `save(self)` every `every` steps.
    pub fn run_until<F>(
        &mut self,
        steps: usize,
        mut progress: impl FnMut(usize, f32),
        mut checkpoint: Option<(usize, F)>,
    ) -> Result<(), PolicyError>
    where
        F: FnMut(&Self) -> Result<(), PolicyError>,
    {
        let batch = self.trainer.train.batch_size.max(1);
        let (mut obs, mut actions, mut pad) = (Vec::new(), Vec::new(), Vec::new());
        while self.trainer.steps_done() < steps {
            obs.clear();
            actions.clear();
            pad.clear();
            for _ in 0..batch {
                let k = self.rng.gen_range(0..self.windows.len());
                self.windows.window_into(k, &mut obs, &mut actions, &mut pad);
            }
            let loss = self.trainer.step_masked(&obs, &actions, &pad)?;
            crate::checkpoint::check_loss(self.trainer.steps_done(), loss)?;
            self.losses.push(loss);
            progress(self.trainer.steps_done() - 1, loss);
            if let Some((every, save)) = checkpoint.as_mut() {
                if *every > 0 && self.trainer.steps_done().is_multiple_of(*every) {
                    save(self)?;
                }
            }
        }
        Ok(())
    }

    /// Writes the policy (`config.json`, `model.safetensors`) and the training state
    /// (`train_state/`) into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        let t = &self.trainer;
        let model = t.model.as_ref().expect("model is always put back");
        crate::checkpoint::check_weights(t.step, model)?;
        t.policy().save(dir)?;
        let state = ActRunState {
            kind: "act".into(),
            step: t.step,
            config: t.config.clone(),
            train: t.train.clone(),
            normalizers: t.norms.clone(),
            trainer_rng: RngState::of(&t.rng),
            dropout_rng: t.drop.rng.as_ref().map(RngState::of),
            window_rng: RngState::of(&self.rng),
            dataset_frames: self.frames,
            losses: self.losses.clone(),
        };
        crate::train_state::save(dir, model, &t.optim, &state)
    }

    /// The model and optimisation settings and the steps done of the run saved in `dir`.
    pub fn saved_settings(dir: &Path) -> Result<(ActConfig, ActTrainConfig, usize), PolicyError> {
        let st: ActRunState = crate::train_state::read_state(dir)?;
        Ok((st.config, st.train, st.step))
    }

    /// Continues a run saved by [`save`](Self::save) in `dir` on the same dataset (checked by
    /// its frame count); `train` replaces the saved optimisation settings.
    pub fn resume(dataset: &'a Dataset, dir: &Path, train: Option<ActTrainConfig>) -> Result<Self, PolicyError> {
        let st: ActRunState = crate::train_state::read_state(dir)?;
        if st.kind != "act" {
            return Err(PolicyError::Checkpoint(format!(
                "{}: a {:?} run, not act",
                dir.display(),
                st.kind
            )));
        }
        crate::train_state::check_dataset(dataset, st.dataset_frames)?;
        let mut trainer = ActTrainer::new(st.config.clone(), train.unwrap_or(st.train), st.normalizers, 0)?;
        crate::train_state::restore(dir, &mut trainer.model, &mut trainer.optim)?;
        trainer.rng = st.trainer_rng.restore()?;
        trainer.drop.rng = st.dropout_rng.as_ref().map(RngState::restore).transpose()?;
        trainer.step = st.step;
        Ok(Self {
            trainer,
            windows: ActWindows::new(dataset, st.config.chunk_size)?,
            rng: st.window_rng.restore()?,
            losses: st.losses,
            frames: st.dataset_frames,
        })
    }
}

#[cfg(test)]
mod tests {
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
}
