//! Diffusion Policy training: DDPM loss with AdamW and EMA, the window sampler, the resumable run.

use super::*;
use crate::normalize::{action_rows, observation_rows};
use crate::train_loop::{window_ends, TrainingRun, WindowBatch};
use crate::train_state::RngState;
pub use crate::train_state::TRAIN_STATE_DIR;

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
///
/// Training uses [`for_training`](Self::for_training), which leaves out the window ends whose
/// executed actions would be padding (LeRobot's `drop_n_last_frames`); [`new`](Self::new) keeps
/// every frame (for callers that want every demonstrated state, such as plan labelling).
pub struct WindowSampler<'a> {
    dataset: &'a Dataset,
    frames: Vec<(usize, usize)>,
    n_obs_steps: usize,
    horizon: usize,
}

/// Frames at the end of each episode that are not training-window ends for `config`: a window
/// ending at frame `i` executes the actions of frames `i + action_start ..= i + action_start +
/// n_action_steps - 1`, so the last `action_start + n_action_steps - 1` window ends of an
/// episode would execute padded copies of its last action. For rail's windows (`action_start`
/// 0) that is `n_action_steps - 1`: 15 with the CLI's horizon 32 and 16 executed actions, the
/// same count as LeRobot's `horizon - n_action_steps - n_obs_steps + 1` for its own windows
/// there (and at its defaults 16 / 8 / 2: 7).
pub fn drop_n_last_frames(config: &DiffusionConfig) -> usize {
    (config.action_start + config.n_action_steps).saturating_sub(1)
}

impl<'a> WindowSampler<'a> {
    /// All frames of all non-empty episodes are window ends.
    pub fn new(dataset: &'a Dataset, n_obs_steps: usize, horizon: usize) -> Result<Self, PolicyError> {
        Self::dropping(dataset, n_obs_steps, horizon, 0)
    }

    /// The training windows of `config`: every frame but the last
    /// [`drop_n_last_frames`]`(config)` of each episode is a window end, so no executed action of
    /// a window is padding. An episode no longer than that contributes no window.
    pub fn for_training(dataset: &'a Dataset, config: &DiffusionConfig) -> Result<Self, PolicyError> {
        Self::dropping(dataset, config.n_obs_steps, config.horizon, drop_n_last_frames(config))
    }

    /// Window ends: every frame of every episode but its last `drop_last`.
    pub fn dropping(
        dataset: &'a Dataset,
        n_obs_steps: usize,
        horizon: usize,
        drop_last: usize,
    ) -> Result<Self, PolicyError> {
        Ok(Self {
            dataset,
            frames: window_ends(dataset, drop_last)?,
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
    batch: WindowBatch,
}

/// The `type` of a saved Diffusion Policy run's state.
const KIND: &str = "diffusion";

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
        let obs_norm = MinMaxNormalizer::fit(config.obs_dim, observation_rows(dataset))?;
        let action_norm = MinMaxNormalizer::fit(config.action_dim, action_rows(dataset))?;
        let sampler = WindowSampler::for_training(dataset, &config)?;
        let trainer = DiffusionTrainer::new(config, train, obs_norm, action_norm, seed)?;
        Ok(Self {
            trainer,
            sampler,
            rng: ChaCha8Rng::seed_from_u64(seed.wrapping_add(1)),
            losses: Vec::new(),
            frames: crate::train_state::dataset_frames(dataset),
            batch: WindowBatch::default(),
        })
    }

    /// Training windows the run draws from (see [`WindowSampler::for_training`]).
    pub fn windows(&self) -> usize {
        self.sampler.len()
    }

    /// Trains until `steps` optimiser steps are done in total, calling `progress(step, loss)`
    /// after each and, with `checkpoint = Some((every, save))`, `save(self)` every `every` steps.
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
            kind: KIND.into(),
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
        crate::train_state::check_kind(dir, &st.kind, KIND)?;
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
            sampler: WindowSampler::for_training(dataset, &st.config)?,
            rng: st.sampler_rng.restore()?,
            losses: st.losses,
            frames: st.dataset_frames,
            batch: WindowBatch::default(),
        })
    }
}

impl TrainingRun for DiffusionRun<'_> {
    fn steps_done(&self) -> usize {
        self.trainer.steps_done()
    }

    fn train_step(&mut self) -> Result<f32, PolicyError> {
        let b = &mut self.batch;
        b.clear();
        for _ in 0..self.trainer.train.batch_size.max(1) {
            let k = self.rng.gen_range(0..self.sampler.len());
            self.sampler.window_into(k, &mut b.obs, &mut b.actions);
        }
        self.trainer.step(&b.obs, &b.actions)
    }

    fn losses_mut(&mut self) -> &mut Vec<f32> {
        &mut self.losses
    }
}
