//! Classifier-guided diffusion, the RAIL paper's soft-constraint baseline (spec `policies.md`,
//! "Classifier-guided diffusion"): a noisy-input safety classifier `f(x_t, t, obs)` (the logit
//! of `p(safe)`) is trained with BCE on plans labelled by executing them, and steers the DDIM
//! sampler of a trained [`DiffusionPolicy`] with
//! `eps' = eps - sqrt(1 - ab_t) * s * grad_{x_t} log sigmoid(f(x_t, t, obs))`; the DDIM step
//! recomputes `x0_hat` from `eps'`. Guidance only biases sampling: nothing is certified.

use std::path::Path;

use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::diffusion::{load_weights, DiffusionConfig, DiffusionPolicy, CONFIG_FILE};
use crate::error::PolicyError;
use crate::nn::{gaussian, to_vec};
use crate::train_state::RngState;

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
}

mod model;
mod policy;
#[cfg(test)]
mod tests;
mod train;

pub use model::*;
pub use policy::*;
pub use train::*;
