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
use crate::schedule::{Ddim, NoiseSchedule};
use crate::unet::{ConditionalUnet1d, UnetConfig};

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

/// Per-dimension min-max normalisation to `[-1, 1]`: `y = scale * x + offset` with
/// `scale = 2 / (max - min)`; a dimension whose range is below [`Self::RANGE_EPS`] is only
/// shifted (`scale = 1`, centred on its min), as in Diffusion Policy's `LinearNormalizer`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MinMaxNormalizer {
    /// Per-dimension minimum.
    pub min: Vec<f32>,
    /// Per-dimension maximum.
    pub max: Vec<f32>,
    /// Per-dimension `(scale, offset)` that replace the min-max rule: checkpoints imported from
    /// LeRobot, whose rules differ (an epsilon in the range, features left unnormalised).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub affine: Option<Affine>,
}

/// An explicit per-dimension affine map `y = scale * x + offset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Affine {
    /// Per-dimension scale (non-zero).
    pub scale: Vec<f32>,
    /// Per-dimension offset.
    pub offset: Vec<f32>,
}

impl MinMaxNormalizer {
    /// Range below which a dimension is left unscaled.
    pub const RANGE_EPS: f32 = 1e-4;

    /// Statistics over the given rows (each `dim` long).
    pub fn fit<'a>(dim: usize, rows: impl IntoIterator<Item = &'a [f32]>) -> Result<Self, PolicyError> {
        let mut min = vec![f32::INFINITY; dim];
        let mut max = vec![f32::NEG_INFINITY; dim];
        let mut n = 0;
        for row in rows {
            if row.len() != dim {
                return Err(PolicyError::Input(format!(
                    "row of length {} where {dim} expected",
                    row.len()
                )));
            }
            for (i, &v) in row.iter().enumerate() {
                min[i] = min[i].min(v);
                max[i] = max[i].max(v);
            }
            n += 1;
        }
        if n == 0 {
            return Err(PolicyError::Input("no rows to fit a normaliser".into()));
        }
        Ok(Self { min, max, affine: None })
    }

    /// A normaliser given by its affine map (scales must be finite and non-zero).
    pub fn from_affine(scale: Vec<f32>, offset: Vec<f32>) -> Result<Self, PolicyError> {
        if scale.len() != offset.len() || scale.iter().chain(&offset).any(|v| !v.is_finite()) || scale.contains(&0.0) {
            return Err(PolicyError::Input(
                "affine normaliser: scale and offset must have one finite value per dimension, scales non-zero".into(),
            ));
        }
        // min/max describe the range mapped to [-1, 1], for callers that read them.
        let min = scale
            .iter()
            .zip(&offset)
            .map(|(s, o)| ((-1.0 - o) / s).min((1.0 - o) / s))
            .collect();
        let max = scale
            .iter()
            .zip(&offset)
            .map(|(s, o)| ((-1.0 - o) / s).max((1.0 - o) / s))
            .collect();
        Ok(Self {
            min,
            max,
            affine: Some(Affine { scale, offset }),
        })
    }

    /// Dimension count.
    pub fn dim(&self) -> usize {
        self.min.len()
    }

    fn scale_offset(&self, i: usize) -> (f32, f32) {
        if let Some(a) = &self.affine {
            return (a.scale[i], a.offset[i]);
        }
        let range = self.max[i] - self.min[i];
        if range < Self::RANGE_EPS {
            (1.0, -self.min[i])
        } else {
            let scale = 2.0 / range;
            (scale, -1.0 - scale * self.min[i])
        }
    }

    /// Normalises a flat buffer of consecutive rows in place.
    pub fn normalize(&self, data: &mut [f32]) {
        for (j, v) in data.iter_mut().enumerate() {
            let (s, o) = self.scale_offset(j % self.dim());
            *v = *v * s + o;
        }
    }

    /// Inverse of [`normalize`](Self::normalize), in place.
    pub fn unnormalize(&self, data: &mut [f32]) {
        for (j, v) in data.iter_mut().enumerate() {
            let (s, o) = self.scale_offset(j % self.dim());
            *v = (*v - o) / s;
        }
    }
}

/// Standard normal samples from a seeded ChaCha8 stream (Box-Muller).
pub(crate) fn gaussian(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1: f64 = 1.0 - rng.gen::<f64>(); // (0, 1]
        let u2: f64 = rng.gen();
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        out.push((r * a.cos()) as f32);
        out.push((r * a.sin()) as f32);
    }
    out.truncate(n);
    out
}

fn tensor3(data: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("float tensor")
}

/// What `config.json` of a saved policy holds.
#[derive(Serialize, Deserialize)]
struct SavedConfig {
    #[serde(rename = "type")]
    kind: String,
    config: DiffusionConfig,
    obs_normalizer: MinMaxNormalizer,
    action_normalizer: MinMaxNormalizer,
}

/// A trained (or freshly initialised) Diffusion Policy ready for inference.
#[derive(Debug, Clone)]
pub struct DiffusionPolicy {
    config: DiffusionConfig,
    obs_norm: MinMaxNormalizer,
    action_norm: MinMaxNormalizer,
    unet: ConditionalUnet1d,
    ddim: Ddim,
    device: Device,
}

impl DiffusionPolicy {
    /// A policy with random weights (burn's initialisers seeded with `seed`).
    pub fn new(
        config: DiffusionConfig,
        obs_norm: MinMaxNormalizer,
        action_norm: MinMaxNormalizer,
        seed: u64,
    ) -> Result<Self, PolicyError> {
        let device = Device::flex();
        check_norms(&config, &obs_norm, &action_norm)?;
        let unet = crate::seeded_init(&device, seed, || config.unet().init(&device));
        Self::from_parts(config, obs_norm, action_norm, unet, device)
    }

    pub(crate) fn from_parts(
        config: DiffusionConfig,
        obs_norm: MinMaxNormalizer,
        action_norm: MinMaxNormalizer,
        unet: ConditionalUnet1d,
        device: Device,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        let ddim = Ddim::new(
            NoiseSchedule::squaredcos_cap_v2(config.num_train_timesteps),
            config.num_inference_steps,
        );
        Ok(Self {
            config,
            obs_norm,
            action_norm,
            unet,
            ddim,
            device,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DiffusionConfig {
        &self.config
    }

    /// Observation normaliser.
    pub fn obs_normalizer(&self) -> &MinMaxNormalizer {
        &self.obs_norm
    }

    /// Action normaliser.
    pub fn action_normalizer(&self) -> &MinMaxNormalizer {
        &self.action_norm
    }

    /// The noise-prediction network.
    pub fn unet(&self) -> &ConditionalUnet1d {
        &self.unet
    }

    /// Changes the number of DDIM steps used by [`predict_chunk`](Self::predict_chunk).
    pub fn set_num_inference_steps(&mut self, steps: usize) -> Result<(), PolicyError> {
        let mut config = self.config.clone();
        config.num_inference_steps = steps;
        config.validate()?;
        self.ddim = Ddim::new(self.ddim.schedule().clone(), steps);
        self.config = config;
        Ok(())
    }

    /// Samples one action chunk (raw units) for an observation history (oldest first). The
    /// last `n_obs_steps` observations are used; a shorter history is padded by repeating its
    /// first observation (as LeRobot's queue does after `reset`). `chunk[0]` is the action at
    /// the time of the last observation (denoised index `action_start`), and the chunk runs to
    /// the end of the horizon; the caller executes the first `n_action_steps` and re-plans.
    /// Deterministic for a fixed `seed`.
    pub fn predict_chunk(&self, obs_history: &[Vec<f32>], seed: u64) -> Result<Vec<Vec<f32>>, PolicyError> {
        Ok(self.predict_chunks(&[obs_history.to_vec()], seed)?.remove(0))
    }

    /// Batched [`predict_chunk`](Self::predict_chunk): one chunk per history, one noise stream.
    pub fn predict_chunks(&self, histories: &[Vec<Vec<f32>>], seed: u64) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        self.sample_with(histories, seed, |_, _, _, eps| Ok(eps))
    }

    /// The DDIM loop of [`predict_chunks`](Self::predict_chunks) with a hook on the predicted
    /// noise: before each step, `adjust(t, x_t, cond, eps)` returns the noise the step uses
    /// (`x_t` and `eps` are `[batch, horizon, action_dim]` flattened, `cond` the normalised
    /// `[batch, n_obs_steps * obs_dim]` windows). Classifier guidance (`guided.rs`) plugs in
    /// here; the identity hook is the plain sampler.
    pub(crate) fn sample_with(
        &self,
        histories: &[Vec<Vec<f32>>],
        seed: u64,
        mut adjust: impl FnMut(usize, &[f32], &[f32], Vec<f32>) -> Result<Vec<f32>, PolicyError>,
    ) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        let c = &self.config;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = gaussian(&mut rng, histories.len() * c.horizon * c.action_dim);
        let horizons = self.denoise_horizons(histories, noise, &mut adjust)?;
        Ok(horizons.into_iter().map(|h| h[c.action_start..].to_vec()).collect())
    }

    /// The whole denoised horizon (raw units, `horizon` actions, from the first observation's
    /// time for LeRobot checkpoints) for one history and a given initial noise `x_T`
    /// (`horizon * action_dim` values, normalised space): what LeRobot's `conditional_sample`
    /// returns for the same noise, unnormalised.
    pub fn denoise_horizon(&self, obs_history: &[Vec<f32>], noise: &[f32]) -> Result<Vec<Vec<f32>>, PolicyError> {
        let c = &self.config;
        if noise.len() != c.horizon * c.action_dim {
            return Err(PolicyError::Input(format!(
                "initial noise of {} values where horizon * action_dim = {} expected",
                noise.len(),
                c.horizon * c.action_dim
            )));
        }
        Ok(self
            .denoise_horizons(&[obs_history.to_vec()], noise.to_vec(), &mut |_, _, _, eps| Ok(eps))?
            .remove(0))
    }

    #[allow(clippy::type_complexity)]
    fn denoise_horizons(
        &self,
        histories: &[Vec<Vec<f32>>],
        mut x: Vec<f32>,
        adjust: &mut dyn FnMut(usize, &[f32], &[f32], Vec<f32>) -> Result<Vec<f32>, PolicyError>,
    ) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        let c = &self.config;
        let b = histories.len();
        let mut cond_flat = Vec::with_capacity(b * c.n_obs_steps * c.obs_dim);
        for h in histories {
            cond_flat.extend(self.obs_window(h)?);
        }
        let cond = Tensor::from_data(
            TensorData::new(cond_flat.clone(), [b, c.n_obs_steps * c.obs_dim]),
            &self.device,
        );
        let shape = [b, c.horizon, c.action_dim];
        for &t in self.ddim.timesteps() {
            let eps = self.unet.forward(
                tensor3(x.clone(), shape, &self.device),
                &vec![t as f32; b],
                cond.clone(),
            );
            let eps = adjust(t, &x, &cond_flat, to_vec(eps))?;
            x = self.ddim.step(t, &x, &eps);
        }
        self.action_norm.unnormalize(&mut x);
        Ok(x.chunks(c.horizon * c.action_dim)
            .map(|chunk| chunk.chunks(c.action_dim).map(<[f32]>::to_vec).collect())
            .collect())
    }

    /// The DDPM schedule the policy was trained with and samples on.
    pub fn schedule(&self) -> &NoiseSchedule {
        self.ddim.schedule()
    }

    /// The normalised, flattened conditioning window of one history.
    pub(crate) fn obs_window(&self, history: &[Vec<f32>]) -> Result<Vec<f32>, PolicyError> {
        let c = &self.config;
        let first = history
            .first()
            .ok_or_else(|| PolicyError::Input("empty observation history".into()))?;
        let mut out = Vec::with_capacity(c.n_obs_steps * c.obs_dim);
        for k in 0..c.n_obs_steps {
            let idx = (history.len() + k).checked_sub(c.n_obs_steps);
            let obs = idx.map_or(first, |i| &history[i]);
            if obs.len() != c.obs_dim {
                return Err(PolicyError::Input(format!(
                    "observation of length {} where {} expected",
                    obs.len(),
                    c.obs_dim
                )));
            }
            out.extend_from_slice(obs);
        }
        self.obs_norm.normalize(&mut out);
        Ok(out)
    }

    /// Writes `config.json` (config and normaliser statistics) and `model.safetensors` into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        let saved = SavedConfig {
            kind: "diffusion".into(),
            config: self.config.clone(),
            obs_normalizer: self.obs_norm.clone(),
            action_normalizer: self.action_norm.clone(),
        };
        save_checkpoint(dir, &saved, &self.unet, WEIGHTS_FILE)
    }

    /// Reads a directory written by [`save`](Self::save). Every tensor must be present with the
    /// shape the config implies; extra tensors are an error too.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let saved: SavedConfig = crate::checkpoint::read_json(dir, CONFIG_FILE)?;
        if saved.kind != "diffusion" {
            return Err(PolicyError::Config(format!(
                "policy type {:?}, expected \"diffusion\"",
                saved.kind
            )));
        }
        saved.config.validate()?;
        check_norms(&saved.config, &saved.obs_normalizer, &saved.action_normalizer)?;
        let device = Device::flex();
        let mut unet = saved.config.unet().init(&device);
        load_weights(&mut unet, &dir.join(WEIGHTS_FILE))?;
        Self::from_parts(
            saved.config,
            saved.obs_normalizer,
            saved.action_normalizer,
            unet,
            device,
        )
    }
}

impl crate::policy::ChunkPolicy for DiffusionPolicy {
    fn kind(&self) -> &'static str {
        "diffusion"
    }
    fn obs_dim(&self) -> usize {
        self.config.obs_dim
    }
    fn action_dim(&self) -> usize {
        self.config.action_dim
    }
    fn n_obs_steps(&self) -> usize {
        self.config.n_obs_steps
    }
    fn chunk_len(&self) -> usize {
        self.config.horizon - self.config.action_start
    }
    fn n_action_steps(&self) -> usize {
        self.config.n_action_steps
    }
    fn predict_chunk(&self, obs_history: &[Vec<f32>], seed: u64) -> Result<Vec<Vec<f32>>, PolicyError> {
        DiffusionPolicy::predict_chunk(self, obs_history, seed)
    }
    fn num_inference_steps(&self) -> Option<usize> {
        Some(self.config.num_inference_steps)
    }
    fn set_num_inference_steps(&mut self, steps: usize) -> Result<(), PolicyError> {
        DiffusionPolicy::set_num_inference_steps(self, steps)
    }
}

/// Loads SafeTensors weights into `module`: every tensor must be present with the module's
/// shape, and extra tensors are an error too ([`PolicyError::Checkpoint`]).
/// Writes `config.json` (`saved`, pretty JSON) and the module's tensors as `weights_file`
/// (SafeTensors, named by module path) into `dir`: every policy's checkpoint layout.
pub(crate) fn save_checkpoint<M: Module>(
    dir: &Path,
    saved: &impl Serialize,
    module: &M,
    weights_file: &str,
) -> Result<(), PolicyError> {
    std::fs::create_dir_all(dir)?;
    // Weights first, config last: a config.json always describes complete weights.
    crate::checkpoint::write_then_rename(&dir.join(weights_file), |tmp| {
        let mut store = SafetensorsStore::from_file(tmp).overwrite(true);
        module
            .save_into(&mut store)
            .map_err(|e| PolicyError::Checkpoint(format!("writing {weights_file}: {e}")))
    })?;
    let json = serde_json::to_string_pretty(saved)?;
    crate::checkpoint::write_then_rename(&dir.join(CONFIG_FILE), |tmp| Ok(std::fs::write(tmp, &json)?))
}

/// Loads `path` into `module`: every tensor must be present with the module's shape, no
/// other tensor may be there, and every value must be finite (a NaN weight would make every
/// plan NaN).
pub(crate) fn load_weights<M: Module>(module: &mut M, path: &Path) -> Result<(), PolicyError> {
    if !path.is_file() {
        return Err(PolicyError::NotFound(path.display().to_string()));
    }
    // Collect every problem (not the store's own error, which lists every tensor on one line).
    let mut store = SafetensorsStore::from_file(path).validate(false).allow_partial(true);
    let result = module
        .load_from(&mut store)
        .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", path.display())))?;
    if let Some(m) = crate::checkpoint::mismatch_summary(&result) {
        return Err(PolicyError::Checkpoint(format!("{} {m}", path.display())));
    }
    if let Some(p) = crate::checkpoint::first_non_finite(module) {
        return Err(PolicyError::Checkpoint(format!(
            "{}: tensor {p} holds NaN or infinite values",
            path.display()
        )));
    }
    Ok(())
}

fn check_norms(c: &DiffusionConfig, obs: &MinMaxNormalizer, act: &MinMaxNormalizer) -> Result<(), PolicyError> {
    let ok = |n: &MinMaxNormalizer, d| n.min.len() == d && n.max.len() == d;
    if !ok(obs, c.obs_dim) || !ok(act, c.action_dim) {
        return Err(PolicyError::Config(format!(
            "normaliser sizes (obs {}, action {}) differ from obs_dim {} / action_dim {}",
            obs.dim(),
            act.dim(),
            c.obs_dim,
            c.action_dim
        )));
    }
    for (name, n) in [("obs_normalizer", obs), ("action_normalizer", act)] {
        if let Some(i) = (0..n.dim()).find(|&i| !(n.min[i].is_finite() && n.max[i].is_finite() && n.min[i] <= n.max[i]))
        {
            return Err(PolicyError::Config(format!(
                "{name}: dimension {i} has min {} and max {} (finite, min <= max required)",
                n.min[i], n.max[i]
            )));
        }
    }
    Ok(())
}

/// Collects a module's float parameters, flattened, in visiting order.
struct CollectParams(Vec<Tensor<1>>);

impl ModuleVisitor for CollectParams {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val().without_autodiff();
        let n = t.shape().num_elements();
        self.0.push(t.reshape([n]));
    }
}

/// `ema = decay * ema + (1 - decay) * current`, parameter by parameter.
struct EmaUpdate {
    current: std::vec::IntoIter<Tensor<1>>,
    decay: f64,
}

impl ModuleMapper for EmaUpdate {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let cur = self.current.next().expect("EMA and model share one structure");
        let decay = self.decay;
        param.map(|ema| {
            let shape = ema.shape();
            ema.mul_scalar(decay) + cur.reshape(shape).mul_scalar(1.0 - decay)
        })
    }
}

/// DDPM training state: the autodiff model, its AdamW state and the EMA copy.
pub struct DiffusionTrainer {
    config: DiffusionConfig,
    train: TrainConfig,
    obs_norm: MinMaxNormalizer,
    action_norm: MinMaxNormalizer,
    model: Option<ConditionalUnet1d>,
    ema: ConditionalUnet1d,
    optim: ModuleOptimizer,
    schedule: NoiseSchedule,
    rng: ChaCha8Rng,
    step: usize,
    device: Device,
}

impl DiffusionTrainer {
    /// A trainer with freshly initialised weights; `seed` fixes initialisation and the
    /// timestep/noise draws.
    pub fn new(
        config: DiffusionConfig,
        train: TrainConfig,
        obs_norm: MinMaxNormalizer,
        action_norm: MinMaxNormalizer,
        seed: u64,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        check_norms(&config, &obs_norm, &action_norm)?;
        let device = Device::flex().autodiff();
        let model = crate::seeded_init(&device, seed, || config.unet().init(&device));
        let ema = model.valid();
        let optim = AdamWConfig::new()
            .with_beta_1(train.beta_1)
            .with_beta_2(train.beta_2)
            .with_epsilon(train.epsilon)
            .with_weight_decay(train.weight_decay)
            .init();
        Ok(Self {
            schedule: NoiseSchedule::squaredcos_cap_v2(config.num_train_timesteps),
            config,
            train,
            obs_norm,
            action_norm,
            model: Some(model),
            ema,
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
    pub fn train_config(&self) -> &TrainConfig {
        &self.train
    }

    /// One DDPM step on a batch in raw units: `obs` holds `batch * n_obs_steps * obs_dim` values
    /// (windows oldest first), `actions` `batch * horizon * action_dim`. Draws `t` uniformly and
    /// `eps ~ N(0, I)`, minimises `MSE(eps_theta(x_t, t, obs), eps)`, then updates the EMA.
    /// Returns the loss.
    pub fn step(&mut self, obs: &[f32], actions: &[f32]) -> Result<f32, PolicyError> {
        let c = &self.config;
        let (ow, aw) = (c.n_obs_steps * c.obs_dim, c.horizon * c.action_dim);
        if actions.is_empty() || !actions.len().is_multiple_of(aw) || obs.len() * aw != actions.len() * ow {
            return Err(PolicyError::Input(format!(
                "batch sizes disagree: {} observation values (windows of {ow}), {} action values (chunks of {aw})",
                obs.len(),
                actions.len()
            )));
        }
        let b = actions.len() / aw;
        let mut cond = obs.to_vec();
        self.obs_norm.normalize(&mut cond);
        let mut x0 = actions.to_vec();
        self.action_norm.normalize(&mut x0);

        let eps = gaussian(&mut self.rng, x0.len());
        let t: Vec<usize> = (0..b)
            .map(|_| self.rng.gen_range(0..self.schedule.num_train_timesteps()))
            .collect();
        let mut xt = Vec::with_capacity(x0.len());
        for (i, &ti) in t.iter().enumerate() {
            let r = i * aw..(i + 1) * aw;
            xt.extend(self.schedule.add_noise(&x0[r.clone()], &eps[r], ti));
        }
        let shape = [b, c.horizon, c.action_dim];
        let xt = tensor3(xt, shape, &self.device);
        let target = tensor3(eps, shape, &self.device);
        let cond = Tensor::from_data(TensorData::new(cond, [b, ow]), &self.device);
        let ts: Vec<f32> = t.iter().map(|&v| v as f32).collect();

        let model = self.model.take().expect("model is always put back");
        let pred = model.forward(xt, &ts, cond);
        let loss = (pred - target).powf_scalar(2.0).mean();
        let loss_value = to_vec(loss.clone())[0];
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let model = self.optim.step(self.train.lr_at(self.step), model, grads);

        let mut collect = CollectParams(Vec::new());
        model.visit(&mut collect);
        let ema = self.ema.clone();
        self.ema = ema.map(&mut EmaUpdate {
            current: collect.0.into_iter(),
            decay: self.train.ema_decay(self.step),
        });
        self.model = Some(model);
        self.step += 1;
        Ok(loss_value)
    }

    /// The policy with the EMA weights (what the spec evaluates).
    pub fn policy(&self) -> DiffusionPolicy {
        DiffusionPolicy::from_parts(
            self.config.clone(),
            self.obs_norm.clone(),
            self.action_norm.clone(),
            self.ema.clone(),
            Device::flex(),
        )
        .expect("config validated in new")
    }

    /// The policy with the raw (non-EMA) weights.
    pub fn raw_policy(&self) -> DiffusionPolicy {
        let unet = self.model.as_ref().expect("model present").valid();
        DiffusionPolicy::from_parts(
            self.config.clone(),
            self.obs_norm.clone(),
            self.action_norm.clone(),
            unet,
            Device::flex(),
        )
        .expect("config validated in new")
    }
}

/// Training windows of a dataset: `n_obs_steps` observations ending at frame `i` and `horizon`
/// actions starting at frame `i`, edges padded by repeating the episode's first/last frame (as
/// LeRobot pads). Note: LeRobot's own diffusion windows start the actions `n_obs_steps - 1` frames
/// earlier (at the first observation); here `chunk[0]` is the action at the current frame.
pub struct WindowSampler<'a> {
    dataset: &'a Dataset,
    frames: Vec<(usize, usize)>,
    n_obs_steps: usize,
    horizon: usize,
}

impl<'a> WindowSampler<'a> {
    /// All frames of all non-empty episodes are window ends.
    pub fn new(dataset: &'a Dataset, n_obs_steps: usize, horizon: usize) -> Result<Self, PolicyError> {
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
            n_obs_steps,
            horizon,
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

    /// Appends window `k` (flattened observations, flattened actions) to the buffers.
    pub fn window_into(&self, k: usize, obs: &mut Vec<f32>, actions: &mut Vec<f32>) {
        let (e, i) = self.frames[k];
        let ep = &self.dataset.episodes[e];
        let last = ep.action.len() - 1;
        for j in 0..self.n_obs_steps {
            let idx = (i + j + 1).saturating_sub(self.n_obs_steps);
            obs.extend_from_slice(&ep.observation[idx]);
        }
        for j in 0..self.horizon {
            actions.extend_from_slice(&ep.action[(i + j).min(last)]);
        }
    }
}

/// Fits the normalisers on `dataset`, trains for `steps` steps of `train.batch_size` random
/// windows and returns the EMA policy. `progress(step, loss)` is called after every step.
pub fn train(
    dataset: &Dataset,
    config: DiffusionConfig,
    train: TrainConfig,
    steps: usize,
    seed: u64,
    progress: impl FnMut(usize, f32),
) -> Result<DiffusionPolicy, PolicyError> {
    let mut run = DiffusionRun::new(dataset, config, train, seed)?;
    run.run_until(
        steps,
        progress,
        None::<(usize, fn(&DiffusionRun) -> Result<(), PolicyError>)>,
    )?;
    Ok(run.trainer.policy())
}

use crate::train_state::RngState;
pub use crate::train_state::TRAIN_STATE_DIR;

/// A training run that can be saved and resumed exactly: the trainer (weights, AdamW moments,
/// EMA, noise stream) and the stream that draws training windows. Resuming a saved run and
/// training on gives bit-identical weights to never having stopped.
pub struct DiffusionRun<'a> {
    /// The DDPM trainer.
    pub trainer: DiffusionTrainer,
    sampler: WindowSampler<'a>,
    rng: ChaCha8Rng,
    /// Loss of every step so far.
    pub losses: Vec<f32>,
    frames: usize,
}

/// `state.json` of a saved run.
#[derive(Serialize, Deserialize)]
struct RunState {
    #[serde(rename = "type")]
    kind: String,
    step: usize,
    config: DiffusionConfig,
    train: TrainConfig,
    obs_normalizer: MinMaxNormalizer,
    action_normalizer: MinMaxNormalizer,
    trainer_rng: RngState,
    sampler_rng: RngState,
    dataset_frames: usize,
    losses: Vec<f32>,
}

impl<'a> DiffusionRun<'a> {
    /// A fresh run: fits the normalisers on `dataset` and initialises the trainer with `seed`.
    pub fn new(
        dataset: &'a Dataset,
        config: DiffusionConfig,
        train: TrainConfig,
        seed: u64,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        let frames = || dataset.episodes.iter();
        let obs_norm = MinMaxNormalizer::fit(
            config.obs_dim,
            frames().flat_map(|e| e.observation.iter().map(Vec::as_slice)),
        )?;
        let action_norm = MinMaxNormalizer::fit(
            config.action_dim,
            frames().flat_map(|e| e.action.iter().map(Vec::as_slice)),
        )?;
        let sampler = WindowSampler::new(dataset, config.n_obs_steps, config.horizon)?;
        let trainer = DiffusionTrainer::new(config, train, obs_norm, action_norm, seed)?;
        Ok(Self {
            trainer,
            sampler,
            rng: ChaCha8Rng::seed_from_u64(seed.wrapping_add(1)),
            losses: Vec::new(),
            frames: crate::train_state::dataset_frames(dataset),
        })
    }

    /// Trains until `steps` optimiser steps are done in total, calling `progress(step, loss)`
    /// after each and, with `checkpoint = Some((every, save))`, `save(self)` every `every` steps.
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
        let (mut obs, mut actions) = (Vec::new(), Vec::new());
        while self.trainer.steps_done() < steps {
            obs.clear();
            actions.clear();
            for _ in 0..batch {
                let k = self.rng.gen_range(0..self.sampler.len());
                self.sampler.window_into(k, &mut obs, &mut actions);
            }
            let loss = self.trainer.step(&obs, &actions)?;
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

    /// Writes the EMA policy (`config.json`, `model.safetensors`) and the training state
    /// (`train_state/`: raw weights and AdamW moments in burnpack, which keeps parameter ids,
    /// and `state.json`) into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        let t = &self.trainer;
        let model = t.model.as_ref().expect("model is always put back");
        crate::checkpoint::check_weights(t.step, model)?;
        crate::checkpoint::check_weights(t.step, &t.ema)?;
        t.policy().save(dir)?;
        let state = RunState {
            kind: "diffusion".into(),
            step: t.step,
            config: t.config.clone(),
            train: t.train.clone(),
            obs_normalizer: t.obs_norm.clone(),
            action_normalizer: t.action_norm.clone(),
            trainer_rng: RngState::of(&t.rng),
            sampler_rng: RngState::of(&self.rng),
            dataset_frames: self.frames,
            losses: self.losses.clone(),
        };
        crate::train_state::save(dir, model, &t.optim, &state)?;
        Ok(())
    }

    /// The model and optimisation settings and the steps done of the run saved in `dir`, for a
    /// caller to compare with what it would resume with.
    pub fn saved_settings(dir: &Path) -> Result<(DiffusionConfig, TrainConfig, usize), PolicyError> {
        let st: RunState = crate::train_state::read_state(dir)?;
        Ok((st.config, st.train, st.step))
    }

    /// Continues a run saved by [`save`](Self::save) in `dir`, on the same dataset (checked by
    /// its frame count). `train` replaces the saved optimisation settings (e.g. a longer
    /// `total_steps`); `None` keeps them.
    pub fn resume(dataset: &'a Dataset, dir: &Path, train: Option<TrainConfig>) -> Result<Self, PolicyError> {
        let st: RunState = crate::train_state::read_state(dir)?;
        if st.kind != "diffusion" {
            return Err(PolicyError::Checkpoint(format!(
                "{}: a {:?} run, not diffusion",
                dir.display(),
                st.kind
            )));
        }
        crate::train_state::check_dataset(dataset, st.dataset_frames)?;
        let mut trainer = DiffusionTrainer::new(
            st.config.clone(),
            train.unwrap_or(st.train),
            st.obs_normalizer,
            st.action_normalizer,
            0,
        )?;
        crate::train_state::restore(dir, &mut trainer.model, &mut trainer.optim)?;
        trainer.ema = DiffusionPolicy::load(dir)?.unet;
        trainer.rng = st.trainer_rng.restore()?;
        trainer.step = st.step;
        Ok(Self {
            trainer,
            sampler: WindowSampler::new(dataset, st.config.n_obs_steps, st.config.horizon)?,
            rng: st.sampler_rng.restore()?,
            losses: st.losses,
            frames: st.dataset_frames,
        })
    }
}

#[cfg(test)]
mod tests {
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
        let mut trainer =
            DiffusionTrainer::new(tiny_config(), train, norm(2, 0.0, 1.0), norm(2, -2.0, 2.0), seed).unwrap();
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
}
