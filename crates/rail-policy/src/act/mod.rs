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
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::diffusion::{CONFIG_FILE, WEIGHTS_FILE};
use crate::error::PolicyError;
use crate::nn::{gaussian, to_vec};
use crate::normalize::{action_rows, observation_rows};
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
        Ok(Self {
            state: MeanStdNormalizer::fit(obs_dim, observation_rows(dataset))?,
            action: MeanStdNormalizer::fit(action_dim, action_rows(dataset))?,
        })
    }

    fn check(&self, c: &ActConfig) -> Result<(), PolicyError> {
        self.state.check("state", c.obs_dim)?;
        self.action.check("action", c.action_dim)
    }
}

mod model;
mod policy;
#[cfg(test)]
mod tests;
mod train;

// ACT's layers and normaliser live in the shared modules; these keep their `act::` paths.
pub use crate::nn::layers::*;
pub use crate::nn::transformer::*;
pub use crate::normalize::MeanStdNormalizer;
pub use model::*;
pub use policy::*;
pub use train::*;
