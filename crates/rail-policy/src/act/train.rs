//! ACT training: the trainer, the dataset windows and the resumable run.

use super::*;
use crate::train_loop::{window_ends, TrainingRun, WindowBatch};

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
        Ok(Self {
            dataset,
            frames: window_ends(dataset, 0)?,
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
    batch: WindowBatch,
}

/// The `type` of a saved ACT run's state.
const KIND: &str = "act";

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
            batch: WindowBatch::default(),
        })
    }

    /// Trains until `steps` steps are done in total, calling `progress(step, loss)` after each
    /// and, with `checkpoint = Some((every, save))`, `save(self)` every `every` steps.
    pub fn run_until<F>(
        &mut self,
        steps: usize,
        progress: impl FnMut(usize, f32),
        checkpoint: Option<(usize, F)>,
    ) -> Result<(), PolicyError>
    where
        F: FnMut(&Self) -> Result<(), PolicyError>,
    {
        TrainingRun::run_until(self, steps, progress, checkpoint)
    }

    /// Writes the policy (`config.json`, `model.safetensors`) and the training state
    /// (`train_state/`) into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        let t = &self.trainer;
        let model = t.model.as_ref().expect("model is always put back");
        crate::checkpoint::check_weights(t.step, model)?;
        t.policy().save(dir)?;
        let state = ActRunState {
            kind: KIND.into(),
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
        crate::train_state::check_kind(dir, &st.kind, KIND)?;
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
            batch: WindowBatch::default(),
        })
    }
}

impl TrainingRun for ActRun<'_> {
    fn steps_done(&self) -> usize {
        self.trainer.steps_done()
    }

    fn train_step(&mut self) -> Result<f32, PolicyError> {
        let b = &mut self.batch;
        b.clear();
        for _ in 0..self.trainer.train.batch_size.max(1) {
            let k = self.rng.gen_range(0..self.windows.len());
            self.windows.window_into(k, &mut b.obs, &mut b.actions, &mut b.is_pad);
        }
        self.trainer.step_masked(&b.obs, &b.actions, &b.is_pad)
    }

    fn losses_mut(&mut self) -> &mut Vec<f32> {
        &mut self.losses
    }
}
