//! The trained ACT policy (checkpoint IO, inference) and LeRobot's temporal ensembler.

use super::*;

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
    pub(super) config: ActConfig,
    pub(super) norms: ActNormalizers,
    pub(super) module: ActModule,
    pub(super) device: Device,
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

    /// `seeds.len()` chunks for the last observation of a history, each decoded at a style
    /// latent drawn from the CVAE's prior `N(0, I)` with its seed (the proposal's `z = 0` is
    /// the prior's mean): other plans the policy deems likely, for certified resampling.
    /// Needs a model trained with the VAE.
    pub fn draw_chunks(&self, obs_history: &[Vec<f32>], seeds: &[u64]) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        let c = &self.config;
        if !c.use_vae {
            return Err(PolicyError::Config(
                "an ACT trained without the VAE has no latent to draw (use_vae = false)".into(),
            ));
        }
        let last = obs_history
            .last()
            .ok_or_else(|| PolicyError::Input("empty observation history".into()))?;
        if last.len() != c.obs_dim {
            return Err(PolicyError::Input(format!(
                "observation of length {} where {} expected",
                last.len(),
                c.obs_dim
            )));
        }
        if seeds.is_empty() {
            return Ok(Vec::new());
        }
        let b = seeds.len();
        let mut flat = last.clone();
        self.norms.state.normalize(&mut flat);
        let state = Tensor::<2>::from_data(TensorData::new(flat, [1, c.obs_dim]), &self.device).repeat_dim(0, b);
        let z: Vec<f32> = seeds
            .iter()
            .flat_map(|&s| gaussian(&mut ChaCha8Rng::seed_from_u64(s), c.latent_dim))
            .collect();
        let z = Tensor::from_data(TensorData::new(z, [b, c.latent_dim]), &self.device);
        let mut x = to_vec(self.module.model.decode(state, z, &mut Dropout::off()));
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
    fn can_draw(&self) -> bool {
        self.config.use_vae
    }
    /// Latents drawn from the CVAE prior ([`ActPolicy::draw_chunks`]).
    fn draw_chunks(&self, obs_history: &[Vec<f32>], seeds: &[u64]) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        ActPolicy::draw_chunks(self, obs_history, seeds)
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
