//! Diffusion Policy, low-dim variant (Chi et al. 2023; spec `policies.md`): a conditional 1-D
//! U-Net predicts the noise of a normalised action chunk given the last `n_obs_steps`
//! observations; DDPM training, EMA weights for evaluation, DDIM sampling.
//!
//! Everything runs on burn's pure-Rust Flex CPU backend ([`Device::flex`]).

use std::path::Path;

use burn::module::{ModuleMapper, ModuleVisitor, Param};
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::nn::unet::{ConditionalUnet1d, UnetConfig};
use crate::nn::{gaussian, to_vec};
use crate::schedule::{Ddim, NoiseSchedule};

/// File names of a saved policy directory.
pub const CONFIG_FILE: &str = "config.json";
/// Weights file of a saved policy directory (EMA weights, SafeTensors).
pub const WEIGHTS_FILE: &str = "model.safetensors";

pub use crate::error::PolicyError;

/// Architecture and sampling configuration of a [`DiffusionPolicy`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiffusionConfig {
    /// Length of the predicted action chunk.
    pub horizon: usize,
    /// Observations the policy is conditioned on.
    pub n_obs_steps: usize,
    /// Actions the caller executes before re-planning (receding horizon).
    pub n_action_steps: usize,
    /// Size of one observation vector.
    pub obs_dim: usize,
    /// Size of one action vector.
    pub action_dim: usize,
    /// DDPM training steps `T` (the spec: 100).
    pub num_train_timesteps: usize,
    /// DDIM steps at inference (the RAIL paper samples with 100).
    pub num_inference_steps: usize,
    /// U-Net channels per level.
    pub down_dims: Vec<usize>,
    /// U-Net kernel size.
    pub kernel_size: usize,
    /// GroupNorm groups.
    pub n_groups: usize,
    /// Diffusion-step embedding size.
    pub diffusion_step_embed_dim: usize,
    /// Index, in the denoised horizon, of the action taken at the last observation: 0 for
    /// rail's own training windows, `n_obs_steps - 1` for LeRobot checkpoints (whose windows
    /// start at the first observation). Chunks returned to callers start here.
    #[serde(default)]
    pub action_start: usize,
}

impl DiffusionConfig {
    /// Published low-dim defaults (horizon 16, 2 observations, 8 executed actions, T = 100,
    /// kernel 5) with a CPU-sized U-Net (down_dims [64, 128], step embedding 64) and the paper's
    /// 100 DDIM steps.
    pub fn new(obs_dim: usize, action_dim: usize) -> Self {
        Self {
            horizon: 16,
            n_obs_steps: 2,
            n_action_steps: 8,
            obs_dim,
            action_dim,
            num_train_timesteps: crate::schedule::NUM_TRAIN_TIMESTEPS,
            num_inference_steps: 100,
            down_dims: vec![64, 128],
            kernel_size: 5,
            n_groups: 8,
            diffusion_step_embed_dim: 64,
            action_start: 0,
        }
    }

    /// The U-Net this config describes.
    pub fn unet(&self) -> UnetConfig {
        UnetConfig {
            input_dim: self.action_dim,
            global_cond_dim: self.n_obs_steps * self.obs_dim,
            down_dims: self.down_dims.clone(),
            kernel_size: self.kernel_size,
            n_groups: self.n_groups,
            diffusion_step_embed_dim: self.diffusion_step_embed_dim,
        }
    }

    /// Checks every constraint; called by all constructors.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let err = |m: String| Err(PolicyError::Config(m));
        if self.obs_dim == 0 || self.action_dim == 0 || self.n_obs_steps == 0 {
            return err("obs_dim, action_dim and n_obs_steps must be positive".into());
        }
        if self.action_start >= self.horizon {
            return err(format!(
                "action_start {} must be below horizon {}",
                self.action_start, self.horizon
            ));
        }
        if self.n_action_steps == 0 || self.n_action_steps > self.horizon - self.action_start {
            return err(format!(
                "n_action_steps {} must be in 1..=horizon - action_start ({})",
                self.n_action_steps,
                self.horizon - self.action_start
            ));
        }
        if self.num_train_timesteps == 0 || !(1..=self.num_train_timesteps).contains(&self.num_inference_steps) {
            return err(format!(
                "num_inference_steps {} must be in 1..=num_train_timesteps {}",
                self.num_inference_steps, self.num_train_timesteps
            ));
        }
        self.unet().validate(self.horizon).map_err(PolicyError::Config)
    }
}

/// Optimisation settings (spec: AdamW lr 1e-4, betas (0.95, 0.999), wd 1e-6, cosine schedule
/// with 500 warm-up steps, EMA power 0.75 capped at 0.9999).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW beta_1.
    pub beta_1: f32,
    /// AdamW beta_2.
    pub beta_2: f32,
    /// AdamW epsilon.
    pub epsilon: f32,
    /// AdamW decoupled weight decay.
    pub weight_decay: f32,
    /// Linear warm-up steps from 0 to `lr`.
    pub warmup_steps: usize,
    /// Steps of the cosine decay to 0 after warm-up; `None` keeps `lr` constant.
    pub total_steps: Option<usize>,
    /// Windows per training step (used by [`train`]).
    pub batch_size: usize,
    /// EMA decay `1 - (1 + s)^-power`.
    pub ema_power: f64,
    /// Upper bound of the EMA decay.
    pub ema_max_decay: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            lr: 1e-4,
            beta_1: 0.95,
            beta_2: 0.999,
            epsilon: 1e-8,
            weight_decay: 1e-6,
            warmup_steps: 500,
            total_steps: None,
            batch_size: 64,
            ema_power: 0.75,
            ema_max_decay: 0.9999,
        }
    }
}

impl TrainConfig {
    /// Learning rate of optimiser step `step` (0-based): linear warm-up, then cosine decay
    /// (diffusers' `get_cosine_schedule_with_warmup`) when `total_steps` is set.
    pub fn lr_at(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        match self.total_steps {
            Some(total) if total > self.warmup_steps => {
                let p = ((step - self.warmup_steps) as f64 / (total - self.warmup_steps) as f64).min(1.0);
                self.lr * 0.5 * (1.0 + (std::f64::consts::PI * p).cos())
            }
            _ => self.lr,
        }
    }

    /// EMA decay after `step` (0-based) updates: `min(1 - (1 + step)^-power, max_decay)`.
    pub fn ema_decay(&self, step: usize) -> f64 {
        (1.0 - (1.0 + step as f64).powf(-self.ema_power)).clamp(0.0, self.ema_max_decay)
    }
}

fn tensor3(data: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

mod policy;
#[cfg(test)]
mod tests;
mod train;

// The normaliser lives in the shared module; this keeps its `diffusion::` path.
pub use crate::normalize::{Affine, MinMaxNormalizer};
pub use policy::*;
pub use train::*;
