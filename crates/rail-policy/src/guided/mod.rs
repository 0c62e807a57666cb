//! Classifier-guided diffusion, the RAIL paper's soft-constraint baseline (spec `policies.md`,
//! "Classifier-guided diffusion"): a noisy-input safety classifier `f(x_t, t, obs)` (the logit
//! of `p(safe)`) is trained with BCE on plans labelled by executing them, and steers the DDIM
//! sampler of a trained [`DiffusionPolicy`] with
//! `eps' = eps - sqrt(1 - ab_t) * s * grad_{x_t} log sigmoid(f(x_t, t, obs))`; the DDIM step
//! recomputes `x0_hat` from `eps'`. Guidance only biases sampling: nothing is certified.

use std::path::Path;

use burn::module::Param;
use burn::nn::Linear;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::{log_sigmoid, mish};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::diffusion::{gaussian, load_weights, DiffusionConfig, DiffusionPolicy, CONFIG_FILE};
use crate::error::PolicyError;
use crate::train_state::RngState;
use crate::unet::sinusoidal_pos_emb;

/// Classifier weights of a saved guided policy (SafeTensors).
pub const CLASSIFIER_FILE: &str = "classifier.safetensors";
/// Subdirectory of a saved guided policy holding its base Diffusion Policy.
pub const BASE_DIR: &str = "base";

/// Architecture of a [`SafetyClassifier`]: an MLP over
/// `[flatten(x_t), sinusoidal(t), obs]` with Mish activations and one logit out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassifierConfig {
    /// Actions per chunk (the base policy's horizon).
    pub horizon: usize,
    /// Size of one action vector.
    pub action_dim: usize,
    /// Size of the flattened observation window (`n_obs_steps * obs_dim`).
    pub cond_dim: usize,
    /// DDPM steps `T` of the base policy (the classifier sees `t` in `0..T`).
    pub num_train_timesteps: usize,
    /// Size of the sinusoidal diffusion-step embedding.
    pub time_embed_dim: usize,
    /// Widths of the hidden layers.
    pub hidden_dims: Vec<usize>,
}

impl ClassifierConfig {
    /// A CPU-sized classifier for `base`: step embedding 32, hidden layers [256, 256].
    pub fn for_policy(base: &DiffusionConfig) -> Self {
        Self {
            horizon: base.horizon,
            action_dim: base.action_dim,
            cond_dim: base.n_obs_steps * base.obs_dim,
            num_train_timesteps: base.num_train_timesteps,
            time_embed_dim: 32,
            hidden_dims: vec![256, 256],
        }
    }

    /// Size of the MLP's input.
    pub fn input_dim(&self) -> usize {
        self.horizon * self.action_dim + self.time_embed_dim + self.cond_dim
    }

    /// Checks every constraint.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let err = |m: String| Err(PolicyError::Config(m));
        if self.horizon == 0 || self.action_dim == 0 || self.cond_dim == 0 || self.num_train_timesteps == 0 {
            return err("classifier horizon, action_dim, cond_dim and num_train_timesteps must be positive".into());
        }
        if self.time_embed_dim < 4 || !self.time_embed_dim.is_multiple_of(2) {
            return err(format!(
                "classifier time_embed_dim {} must be even and at least 4",
                self.time_embed_dim
            ));
        }
        if self.hidden_dims.contains(&0) {
            return err("classifier hidden_dims must be positive".into());
        }
        Ok(())
    }

    /// Checks that the classifier reads the chunks and windows of `base`.
    pub fn check_fits(&self, base: &DiffusionConfig) -> Result<(), PolicyError> {
        let want = (
            base.horizon,
            base.action_dim,
            base.n_obs_steps * base.obs_dim,
            base.num_train_timesteps,
        );
        let have = (self.horizon, self.action_dim, self.cond_dim, self.num_train_timesteps);
        if want != have {
            let show = |(h, a, c, t): (usize, usize, usize, usize)| {
                format!("horizon {h}, action_dim {a}, cond_dim {c}, T {t}")
            };
            return Err(PolicyError::Config(format!(
                "the classifier ({}) does not fit the base policy ({})",
                show(have),
                show(want)
            )));
        }
        Ok(())
    }

    /// Builds the network with PyTorch's default `Linear` initialisation, `U(-k, k)` with
    /// `k = 1 / sqrt(fan_in)`, drawn from a ChaCha8 stream seeded with `seed` (not burn's
    /// device-wide generator, which other threads share), so training is reproducible.
    pub fn init(&self, device: &Device, seed: u64) -> SafetyClassifier {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut linear = |d_in: usize, d_out: usize| {
            let k = 1.0 / (d_in as f32).sqrt();
            let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.gen_range(-k..k)).collect() };
            let w = Tensor::from_data(TensorData::new(draw(d_in * d_out), [d_in, d_out]), device);
            let b = Tensor::from_data(TensorData::new(draw(d_out), [d_out]), device);
            Linear {
                weight: Param::from_tensor(w),
                bias: Some(Param::from_tensor(b)),
            }
        };
        let mut dims = vec![self.input_dim()];
        dims.extend(&self.hidden_dims);
        let hidden = dims.windows(2).map(|w| linear(w[0], w[1])).collect();
        let head = linear(*dims.last().expect("input dim"), 1);
        SafetyClassifier {
            hidden,
            head,
            time_embed_dim: self.time_embed_dim,
        }
    }
}

/// The noisy-input safety classifier `f(x_t, t, obs)`, the logit of `p(safe)`.
#[derive(Module, Debug)]
pub struct SafetyClassifier {
    /// Hidden layers (each followed by Mish).
    pub hidden: Vec<Linear>,
    /// Output layer (one logit).
    pub head: Linear,
    /// Size of the sinusoidal step embedding.
    pub time_embed_dim: usize,
}

impl SafetyClassifier {
    /// Number of trained parameters.
    pub fn parameter_count(&self) -> usize {
        burn::module::Module::num_params(self)
    }

    /// Logits `[batch]` for noisy normalised chunks `x_t` `[batch, horizon, action_dim]`, one
    /// diffusion step per row, and normalised observation windows `obs` `[batch, cond_dim]`.
    pub fn forward(&self, x_t: Tensor<3>, timesteps: &[f32], obs: Tensor<2>) -> Tensor<1> {
        let [b, h, a] = x_t.dims();
        let emb = sinusoidal_pos_emb(timesteps, self.time_embed_dim, &x_t.device());
        let mut z = Tensor::cat(vec![x_t.reshape([b, h * a]), emb, obs], 1);
        for layer in &self.hidden {
            z = mish(layer.forward(z));
        }
        self.head.forward(z).reshape([b])
    }
}

/// Mean BCE-with-logits of `logits` against `labels` (1 = safe):
/// `-(y log sigmoid(z) + (1 - y) log sigmoid(-z))`, stable for large `|z|`.
fn bce_with_logits(logits: Tensor<1>, labels: Tensor<1>) -> Tensor<1> {
    let pos = log_sigmoid(logits.clone()) * labels.clone();
    let neg = log_sigmoid(logits.neg()) * labels.neg().add_scalar(1.0);
    (pos + neg).neg().mean()
}

mod policy;
#[cfg(test)]
mod tests;
mod train;

pub use policy::*;
pub use train::*;
