//! The trained Diffusion Policy: checkpoint IO, DDIM sampling, the chunk interface.

use super::*;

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
    pub(super) config: DiffusionConfig,
    pub(super) obs_norm: MinMaxNormalizer,
    pub(super) action_norm: MinMaxNormalizer,
    pub(super) unet: ConditionalUnet1d,
    pub(super) ddim: Ddim,
    pub(super) device: Device,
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
    /// One batched DDIM run for all the chunks (the noise stream seeded by the first seed):
    /// one U-Net pass per step for the whole batch instead of one per chunk.
    fn predict_chunks(&self, obs_history: &[Vec<f32>], seeds: &[u64]) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        match seeds.first() {
            None => Ok(Vec::new()),
            Some(&seed) => DiffusionPolicy::predict_chunks(self, &vec![obs_history.to_vec(); seeds.len()], seed),
        }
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

pub(super) fn check_norms(
    c: &DiffusionConfig,
    obs: &MinMaxNormalizer,
    act: &MinMaxNormalizer,
) -> Result<(), PolicyError> {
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
