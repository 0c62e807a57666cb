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

/// One labelled plan: an observation window and an action chunk in raw units, and whether
/// executing the chunk from the window's last state stayed safe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanExample {
    /// `n_obs_steps * obs_dim` values, oldest observation first (as the base policy sees them).
    pub obs: Vec<f32>,
    /// `horizon * action_dim` values.
    pub chunk: Vec<f32>,
    /// Ground-truth label.
    pub safe: bool,
}

/// Optimisation settings of the classifier (AdamW, constant learning rate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassifierTrainConfig {
    /// Learning rate.
    pub lr: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f32,
    /// Examples per step.
    pub batch_size: usize,
}

impl Default for ClassifierTrainConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            weight_decay: 1e-6,
            batch_size: 64,
        }
    }
}

/// Training state of a [`SafetyClassifier`] against a base policy's schedule and normalisers.
pub struct ClassifierTrainer {
    config: ClassifierConfig,
    train: ClassifierTrainConfig,
    base: DiffusionPolicy,
    model: Option<SafetyClassifier>,
    optim: ModuleOptimizer,
    rng: ChaCha8Rng,
    device: Device,
}

impl ClassifierTrainer {
    /// A trainer with freshly initialised weights; `seed` fixes initialisation and the
    /// timestep/noise draws.
    pub fn new(
        config: ClassifierConfig,
        train: ClassifierTrainConfig,
        base: &DiffusionPolicy,
        seed: u64,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        config.check_fits(base.config())?;
        if !(train.lr.is_finite() && train.lr > 0.0) || train.batch_size == 0 {
            return Err(PolicyError::Config(
                "classifier lr must be > 0 and batch_size > 0".into(),
            ));
        }
        let device = Device::flex().autodiff();
        let model = config.init(&device, seed);
        let optim = AdamWConfig::new().with_weight_decay(train.weight_decay).init();
        Ok(Self {
            config,
            train,
            base: base.clone(),
            model: Some(model),
            optim,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5AFE_C1A5_51F1_E500),
            device,
        })
    }

    /// One BCE step on `batch`: for each plan draw `t ~ U{0..T-1}` and `eps ~ N(0, I)`, set
    /// `x_t = add_noise(normalise(chunk), eps, t)` with the base policy's schedule and
    /// normaliser, and minimise BCE-with-logits of `f(x_t, t, obs)` against the labels.
    /// Returns the loss.
    pub fn step(&mut self, batch: &[&PlanExample]) -> Result<f32, PolicyError> {
        let c = &self.config;
        let (aw, b) = (c.horizon * c.action_dim, batch.len());
        if b == 0 {
            return Err(PolicyError::Input("empty classifier batch".into()));
        }
        let mut xt = Vec::with_capacity(b * aw);
        let mut obs = Vec::with_capacity(b * c.cond_dim);
        let mut ts = Vec::with_capacity(b);
        for ex in batch {
            check_example(self.base.config(), ex)?;
            let mut x0 = ex.chunk.clone();
            self.base.action_normalizer().normalize(&mut x0);
            let eps = gaussian(&mut self.rng, aw);
            let t = self.rng.gen_range(0..c.num_train_timesteps);
            xt.extend(self.base.schedule().add_noise(&x0, &eps, t));
            obs.extend_from_slice(&ex.obs);
            ts.push(t as f32);
        }
        self.base.obs_normalizer().normalize(&mut obs);
        let labels: Vec<f32> = batch.iter().map(|e| if e.safe { 1.0 } else { 0.0 }).collect();
        let xt = Tensor::from_data(TensorData::new(xt, [b, c.horizon, c.action_dim]), &self.device);
        let obs = Tensor::from_data(TensorData::new(obs, [b, c.cond_dim]), &self.device);
        let labels = Tensor::from_data(TensorData::new(labels, [b]), &self.device);
        let model = self.model.take().expect("model is always put back");
        let loss = bce_with_logits(model.forward(xt, &ts, obs), labels);
        let value = loss.clone().into_data().try_to_vec::<f32>().expect("float")[0];
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        self.model = Some(self.optim.step(self.train.lr, model, grads));
        Ok(value)
    }

    /// The classifier for inference (no autodiff).
    pub fn classifier(&self) -> SafetyClassifier {
        self.model.as_ref().expect("model present").valid()
    }
}

/// Checks a plan's sizes against a base policy's windows and chunks.
fn check_example(c: &DiffusionConfig, ex: &PlanExample) -> Result<(), PolicyError> {
    let (ow, aw) = (c.n_obs_steps * c.obs_dim, c.horizon * c.action_dim);
    if ex.chunk.len() != aw || ex.obs.len() != ow {
        return Err(PolicyError::Input(format!(
            "plan example with {} observation and {} action values, expected {ow} and {aw}",
            ex.obs.len(),
            ex.chunk.len(),
        )));
    }
    Ok(())
}

/// Trains a classifier on `examples` for `steps` steps. Labels are usually imbalanced, so
/// batches are class-balanced: each batch row is a safe plan or an unsafe plan with
/// probability 1/2, then a uniformly drawn plan of that class. Both classes must occur.
/// `progress(step, loss)` is called after every step. Deterministic for a fixed `seed`.
pub fn train_classifier(
    base: &DiffusionPolicy,
    examples: &[PlanExample],
    config: ClassifierConfig,
    train: ClassifierTrainConfig,
    steps: usize,
    seed: u64,
    progress: impl FnMut(usize, f32),
) -> Result<SafetyClassifier, PolicyError> {
    let mut run = ClassifierRun::new(base, examples, config, train, seed)?;
    run.run_until(steps, progress)?;
    Ok(run.trainer.classifier())
}

/// A classifier training run ([`train_classifier`]'s loop) that can be saved and resumed
/// exactly: weights, AdamW moments and both random streams.
pub struct ClassifierRun<'a> {
    /// The trainer.
    pub trainer: ClassifierTrainer,
    safe: Vec<&'a PlanExample>,
    unsafe_: Vec<&'a PlanExample>,
    rng: ChaCha8Rng,
    step: usize,
    /// Loss of every step so far.
    pub losses: Vec<f32>,
}

/// `train_state/state.json` of a saved classifier run.
#[derive(Serialize, Deserialize)]
struct ClassifierRunState {
    #[serde(rename = "type")]
    kind: String,
    step: usize,
    config: ClassifierConfig,
    train: ClassifierTrainConfig,
    trainer_rng: RngState,
    batch_rng: RngState,
    examples: usize,
    losses: Vec<f32>,
}

impl<'a> ClassifierRun<'a> {
    /// A fresh run on `examples` (both classes must occur).
    pub fn new(
        base: &DiffusionPolicy,
        examples: &'a [PlanExample],
        config: ClassifierConfig,
        train: ClassifierTrainConfig,
        seed: u64,
    ) -> Result<Self, PolicyError> {
        let (safe, unsafe_): (Vec<&PlanExample>, Vec<&PlanExample>) = examples.iter().partition(|e| e.safe);
        if safe.is_empty() || unsafe_.is_empty() {
            return Err(PolicyError::Input(format!(
                "the classifier needs safe and unsafe plans, got {} safe and {} unsafe",
                safe.len(),
                unsafe_.len()
            )));
        }
        Ok(Self {
            trainer: ClassifierTrainer::new(config, train, base, seed)?,
            safe,
            unsafe_,
            rng: ChaCha8Rng::seed_from_u64(seed.wrapping_add(1)),
            step: 0,
            losses: Vec::new(),
        })
    }

    /// Steps done so far.
    pub fn steps_done(&self) -> usize {
        self.step
    }

    /// Trains until `steps` steps are done in total.
    pub fn run_until(&mut self, steps: usize, mut progress: impl FnMut(usize, f32)) -> Result<(), PolicyError> {
        let batch_size = self.trainer.train.batch_size;
        let mut batch = Vec::with_capacity(batch_size);
        while self.step < steps {
            batch.clear();
            for _ in 0..batch_size {
                let class = if self.rng.gen_bool(0.5) {
                    &self.safe
                } else {
                    &self.unsafe_
                };
                batch.push(class[self.rng.gen_range(0..class.len())]);
            }
            let loss = self.trainer.step(&batch)?;
            crate::checkpoint::check_loss(self.step + 1, loss)?;
            self.losses.push(loss);
            progress(self.step, loss);
            self.step += 1;
        }
        Ok(())
    }

    /// Writes the training state into `dir/train_state/`.
    pub fn save_state(&self, dir: &Path) -> Result<(), PolicyError> {
        let t = &self.trainer;
        crate::checkpoint::check_weights(self.step, t.model.as_ref().expect("model present"))?;
        let state = ClassifierRunState {
            kind: "guided".into(),
            step: self.step,
            config: t.config.clone(),
            train: t.train.clone(),
            trainer_rng: RngState::of(&t.rng),
            batch_rng: RngState::of(&self.rng),
            examples: self.safe.len() + self.unsafe_.len(),
            losses: self.losses.clone(),
        };
        crate::train_state::save(dir, t.model.as_ref().expect("model present"), &t.optim, &state)
    }

    /// The classifier and optimisation settings and the steps done of the run saved in `dir`.
    pub fn saved_settings(dir: &Path) -> Result<(ClassifierConfig, ClassifierTrainConfig, usize), PolicyError> {
        let st: ClassifierRunState = crate::train_state::read_state(dir)?;
        Ok((st.config, st.train, st.step))
    }

    /// Continues a run saved by [`save_state`](Self::save_state) on the same examples.
    pub fn resume(base: &DiffusionPolicy, examples: &'a [PlanExample], dir: &Path) -> Result<Self, PolicyError> {
        let st: ClassifierRunState = crate::train_state::read_state(dir)?;
        if st.kind != "guided" {
            return Err(PolicyError::Checkpoint(format!(
                "{}: a {:?} run, not guided",
                dir.display(),
                st.kind
            )));
        }
        if st.examples != examples.len() {
            return Err(PolicyError::Input(format!(
                "{} labelled plans, the saved run was trained on {}",
                examples.len(),
                st.examples
            )));
        }
        let mut run = Self::new(base, examples, st.config, st.train, 0)?;
        crate::train_state::restore(dir, &mut run.trainer.model, &mut run.trainer.optim)?;
        run.trainer.rng = st.trainer_rng.restore()?;
        run.rng = st.batch_rng.restore()?;
        run.step = st.step;
        run.losses = st.losses;
        Ok(run)
    }
}

/// Per-class accuracy of a classifier (logit > 0 means "safe").
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClassifierAccuracy {
    /// Fraction of safe plans classified safe (`NaN` without safe plans).
    pub safe: f64,
    /// Fraction of unsafe plans classified unsafe (`NaN` without unsafe plans).
    pub unsafe_: f64,
}

/// Logits of `classifier` on `examples` noised to diffusion step `t` (noise seeded by `seed`;
/// `t = 0` is nearly clean).
pub fn classifier_logits(
    classifier: &SafetyClassifier,
    base: &DiffusionPolicy,
    examples: &[PlanExample],
    t: usize,
    seed: u64,
) -> Result<Vec<f32>, PolicyError> {
    let c = base.config();
    if t >= c.num_train_timesteps {
        return Err(PolicyError::Input(format!(
            "diffusion step {t} outside 0..{}",
            c.num_train_timesteps
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut xt, mut obs) = (Vec::new(), Vec::new());
    for ex in examples {
        check_example(c, ex)?;
        let mut x0 = ex.chunk.clone();
        base.action_normalizer().normalize(&mut x0);
        let eps = gaussian(&mut rng, x0.len());
        xt.extend(base.schedule().add_noise(&x0, &eps, t));
        obs.extend_from_slice(&ex.obs);
    }
    base.obs_normalizer().normalize(&mut obs);
    let (b, device) = (examples.len(), Device::flex());
    let xt = Tensor::from_data(TensorData::new(xt, [b, c.horizon, c.action_dim]), &device);
    let obs = Tensor::from_data(TensorData::new(obs, [b, c.n_obs_steps * c.obs_dim]), &device);
    let logits = classifier.forward(xt, &vec![t as f32; b], obs);
    Ok(logits.into_data().try_to_vec::<f32>().expect("float"))
}

/// Per-class accuracy of `classifier` on `examples` at diffusion step `t`.
pub fn classifier_accuracy(
    classifier: &SafetyClassifier,
    base: &DiffusionPolicy,
    examples: &[PlanExample],
    t: usize,
    seed: u64,
) -> Result<ClassifierAccuracy, PolicyError> {
    let logits = classifier_logits(classifier, base, examples, t, seed)?;
    let (mut hit, mut n) = ([0usize; 2], [0usize; 2]);
    for (ex, z) in examples.iter().zip(logits) {
        let k = ex.safe as usize;
        n[k] += 1;
        hit[k] += ((z > 0.0) == ex.safe) as usize;
    }
    Ok(ClassifierAccuracy {
        safe: hit[1] as f64 / n[1] as f64,
        unsafe_: hit[0] as f64 / n[0] as f64,
    })
}

/// What `config.json` of a saved guided policy holds.
#[derive(Serialize, Deserialize)]
struct SavedConfig {
    #[serde(rename = "type")]
    kind: String,
    scale: f64,
    classifier: ClassifierConfig,
    /// Subdirectory of the base Diffusion Policy.
    base: String,
}

/// A Diffusion Policy sampled with classifier guidance of scale `s` (`s = 0`: the base policy).
#[derive(Debug, Clone)]
pub struct GuidedDiffusionPolicy {
    base: DiffusionPolicy,
    classifier_config: ClassifierConfig,
    classifier: SafetyClassifier,
    /// The classifier on an autodiff device, for `grad_{x_t}` at inference.
    grad_classifier: SafetyClassifier,
    scale: f64,
}

fn check_scale(scale: f64) -> Result<(), PolicyError> {
    if scale.is_finite() && scale >= 0.0 {
        Ok(())
    } else {
        Err(PolicyError::Config(format!(
            "guidance scale {scale} must be finite and >= 0"
        )))
    }
}

impl GuidedDiffusionPolicy {
    /// Guides `base` with `classifier` (built from `classifier_config`) at scale `scale`.
    pub fn new(
        base: DiffusionPolicy,
        classifier_config: ClassifierConfig,
        classifier: SafetyClassifier,
        scale: f64,
    ) -> Result<Self, PolicyError> {
        classifier_config.validate()?;
        classifier_config.check_fits(base.config())?;
        check_scale(scale)?;
        let classifier = classifier.valid();
        let grad_classifier = classifier.clone().to_device(&Device::flex().autodiff());
        Ok(Self {
            base,
            classifier_config,
            classifier,
            grad_classifier,
            scale,
        })
    }

    /// The guided Diffusion Policy.
    pub fn base(&self) -> &DiffusionPolicy {
        &self.base
    }

    /// The safety classifier.
    pub fn classifier(&self) -> &SafetyClassifier {
        &self.classifier
    }

    /// The classifier's configuration.
    pub fn classifier_config(&self) -> &ClassifierConfig {
        &self.classifier_config
    }

    /// The guidance scale `s`.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Changes the guidance scale (for sweeps over `s`).
    pub fn set_scale(&mut self, scale: f64) -> Result<(), PolicyError> {
        check_scale(scale)?;
        self.scale = scale;
        Ok(())
    }

    /// `grad_{x_t} log sigmoid(f(x_t, t, obs))` for a batch (flattened as `x_t`).
    fn log_safe_grad(&self, t: usize, x_t: &[f32], cond: &[f32]) -> Result<Vec<f32>, PolicyError> {
        let c = &self.classifier_config;
        let b = x_t.len() / (c.horizon * c.action_dim);
        let device = Device::flex().autodiff();
        let x =
            Tensor::<3>::from_data(TensorData::new(x_t.to_vec(), [b, c.horizon, c.action_dim]), &device).require_grad();
        let obs = Tensor::from_data(TensorData::new(cond.to_vec(), [b, c.cond_dim]), &device);
        // Rows are independent, so the gradient of the sum is each row's gradient.
        let objective = log_sigmoid(self.grad_classifier.forward(x.clone(), &vec![t as f32; b], obs)).sum();
        let grads = objective.backward();
        let g = x
            .grad(&grads)
            .ok_or_else(|| PolicyError::Input("no gradient with respect to x_t".into()))?;
        Ok(g.into_data().try_to_vec::<f32>().expect("float"))
    }

    /// Batched guided sampling: one chunk (raw units) per history, one noise stream, as
    /// [`DiffusionPolicy::predict_chunks`].
    pub fn predict_chunks(&self, histories: &[Vec<Vec<f32>>], seed: u64) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        if self.scale == 0.0 {
            return self.base.predict_chunks(histories, seed);
        }
        let ac = self.base.schedule().alphas_cumprod();
        self.base.sample_with(histories, seed, |t, x_t, cond, mut eps| {
            // Spec: eps' = eps - sqrt(1 - ab_t) * s * grad_{x_t} log sigmoid(f(x_t, t)).
            let k = (1.0 - ac[t]).sqrt() * self.scale;
            let g = self.log_safe_grad(t, x_t, cond)?;
            for (e, g) in eps.iter_mut().zip(g) {
                *e = (*e as f64 - k * g as f64) as f32;
            }
            Ok(eps)
        })
    }

    /// One guided action chunk; see [`DiffusionPolicy::predict_chunk`].
    pub fn predict_chunk(&self, obs_history: &[Vec<f32>], seed: u64) -> Result<Vec<Vec<f32>>, PolicyError> {
        Ok(self.predict_chunks(&[obs_history.to_vec()], seed)?.remove(0))
    }

    /// Writes a self-contained checkpoint: `config.json` (type "guided", scale, classifier
    /// config), `classifier.safetensors`, and the base policy in `base/`.
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        self.base.save(&dir.join(BASE_DIR))?;
        let saved = SavedConfig {
            kind: "guided".into(),
            scale: self.scale,
            classifier: self.classifier_config.clone(),
            base: BASE_DIR.into(),
        };
        crate::diffusion::save_checkpoint(dir, &saved, &self.classifier, CLASSIFIER_FILE)
    }

    /// Reads a directory written by [`save`](Self::save). Every classifier tensor must be
    /// present with the shape the config implies, and no other tensor may be there.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let saved: SavedConfig = crate::checkpoint::read_json(dir, CONFIG_FILE)?;
        if saved.kind != "guided" {
            return Err(PolicyError::Config(format!(
                "policy type {:?}, expected \"guided\"",
                saved.kind
            )));
        }
        let base_dir = dir.join(&saved.base);
        if !base_dir.join(CONFIG_FILE).is_file() {
            return Err(PolicyError::Checkpoint(format!(
                "{}: no base policy",
                base_dir.join(CONFIG_FILE).display()
            )));
        }
        let base = DiffusionPolicy::load(&base_dir)?;
        saved.classifier.validate()?;
        saved
            .classifier
            .check_fits(base.config())
            .map_err(|e| PolicyError::Checkpoint(e.to_string()))?;
        let mut classifier = saved.classifier.init(&Device::flex(), 0);
        load_weights(&mut classifier, &dir.join(CLASSIFIER_FILE))?;
        Self::new(base, saved.classifier, classifier, saved.scale)
    }
}

impl crate::policy::ChunkPolicy for GuidedDiffusionPolicy {
    fn kind(&self) -> &'static str {
        "guided"
    }
    fn set_guidance_scale(&mut self, scale: f64) -> Result<(), PolicyError> {
        self.set_scale(scale)
    }
    fn obs_dim(&self) -> usize {
        self.base.config().obs_dim
    }
    fn action_dim(&self) -> usize {
        self.base.config().action_dim
    }
    fn n_obs_steps(&self) -> usize {
        self.base.config().n_obs_steps
    }
    fn chunk_len(&self) -> usize {
        self.base.config().horizon
    }
    fn n_action_steps(&self) -> usize {
        self.base.config().n_action_steps
    }
    fn predict_chunk(&self, obs_history: &[Vec<f32>], seed: u64) -> Result<Vec<Vec<f32>>, PolicyError> {
        GuidedDiffusionPolicy::predict_chunk(self, obs_history, seed)
    }
    fn num_inference_steps(&self) -> Option<usize> {
        Some(self.base.config().num_inference_steps)
    }
    fn set_num_inference_steps(&mut self, steps: usize) -> Result<(), PolicyError> {
        self.base.set_num_inference_steps(steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::MinMaxNormalizer;
    use crate::policy::{load_policy, ChunkPolicy};
    use std::sync::OnceLock;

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

    /// An untrained tiny Diffusion Policy: observations in [0, 1]^2, actions in [-2, 2]^2.
    fn tiny_base() -> DiffusionPolicy {
        DiffusionPolicy::new(tiny_config(), norm(2, 0.0, 1.0), norm(2, -2.0, 2.0), 3).unwrap()
    }

    fn small_classifier_config() -> ClassifierConfig {
        ClassifierConfig {
            hidden_dims: vec![64, 64],
            time_embed_dim: 16,
            ..ClassifierConfig::for_policy(&tiny_config())
        }
    }

    fn rand_vec(rng: &mut ChaCha8Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| rng.gen_range(lo..hi)).collect()
    }

    /// The toy rule: a chunk is unsafe iff the mean of its first action coordinate exceeds
    /// `threshold` (raw units).
    fn toy_unsafe(chunk: &[f32], threshold: f32) -> bool {
        let first: Vec<f32> = chunk.iter().step_by(2).copied().collect();
        first.iter().sum::<f32>() / first.len() as f32 > threshold
    }

    /// Toy plans: the first action coordinate from U(-2, 1), so that with a threshold near 0
    /// a minority is unsafe (imbalanced, as real labels are), the other from U(-2, 2).
    fn toy_examples(n: usize, seed: u64, threshold: f32) -> Vec<PlanExample> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let obs = rand_vec(&mut rng, 2, 0.0, 1.0);
                let chunk: Vec<f32> = (0..16)
                    .map(|i| {
                        if i % 2 == 0 {
                            rng.gen_range(-2.0..1.0)
                        } else {
                            rng.gen_range(-2.0..2.0)
                        }
                    })
                    .collect();
                let safe = !toy_unsafe(&chunk, threshold);
                PlanExample { obs, chunk, safe }
            })
            .collect()
    }

    struct Toy {
        base: DiffusionPolicy,
        classifier: SafetyClassifier,
        losses: Vec<f32>,
        threshold: f32,
    }

    /// The toy base policy and classifier, trained once for all tests that need them. burn
    /// initialises the base from its device-wide generator, which concurrent tests share, so
    /// the base's weights differ from run to run; the threshold is therefore set from the
    /// base's own unguided samples (about 40% of them above it, clamped to [-0.5, 0.5]).
    fn toy() -> &'static Toy {
        static CELL: OnceLock<Toy> = OnceLock::new();
        CELL.get_or_init(|| {
            let base = tiny_base();
            let mut means: Vec<f32> = base
                .predict_chunks(&toy_histories(64), 17)
                .unwrap()
                .iter()
                .map(|c| c.iter().map(|a| a[0]).sum::<f32>() / c.len() as f32)
                .collect();
            means.sort_by(f32::total_cmp);
            let threshold = means[38].clamp(-0.5, 0.5);
            let examples = toy_examples(2000, 1, threshold);
            let mut losses = Vec::new();
            let train = ClassifierTrainConfig {
                batch_size: 64,
                ..ClassifierTrainConfig::default()
            };
            let classifier = train_classifier(&base, &examples, small_classifier_config(), train, 3000, 7, |_, l| {
                losses.push(l)
            })
            .unwrap();
            Toy {
                base,
                classifier,
                losses,
                threshold,
            }
        })
    }

    fn tensor<const D: usize>(data: Vec<f32>, shape: [usize; D], d: &Device) -> Tensor<D> {
        Tensor::from_data(TensorData::new(data, shape), d)
    }

    fn scalar(t: Tensor<1>) -> f64 {
        t.into_data().try_to_vec::<f32>().unwrap()[0] as f64
    }

    /// Central finite differences of `loss` at `p` against autodiff (as `unet.rs`'s gradcheck:
    /// h = 1e-2, error <= 2e-2 * max(1, |grad|) per element, 1e-2 relative overall).
    fn gradcheck<const D: usize>(p: Vec<f32>, shape: [usize; D], d: &Device, loss: impl Fn(Tensor<D>) -> Tensor<1>) {
        let t = tensor(p.clone(), shape, d).require_grad();
        let grads = loss(t.clone()).backward();
        let analytic = t
            .grad(&grads)
            .expect("gradient")
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let h = 1e-2f32;
        let (mut err2, mut norm2) = (0.0f64, 0.0f64);
        for i in 0..p.len() {
            let eval = |delta: f32| {
                let mut q = p.clone();
                q[i] += delta;
                scalar(loss(tensor(q, shape, d)))
            };
            let numeric = (eval(h) - eval(-h)) / (2.0 * h as f64);
            let a = analytic[i] as f64;
            assert!(
                (numeric - a).abs() <= 2e-2 * a.abs().max(1.0),
                "element {i}: numeric {numeric}, autodiff {a}"
            );
            err2 += (numeric - a).powi(2);
            norm2 += a * a;
        }
        assert!(norm2 > 0.0, "gradient is identically zero");
        assert!((err2 / norm2).sqrt() < 1e-2, "relative error {}", (err2 / norm2).sqrt());
    }

    #[test]
    fn guided_classifier_gradcheck_input_and_parameters() {
        let d = Device::flex().autodiff();
        let cfg = ClassifierConfig {
            horizon: 4,
            action_dim: 2,
            cond_dim: 3,
            num_train_timesteps: 100,
            time_embed_dim: 8,
            hidden_dims: vec![8, 6],
        };
        let f = cfg.init(&d, 11);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let x = rand_vec(&mut rng, 2 * 4 * 2, -1.0, 1.0);
        let obs = rand_vec(&mut rng, 2 * 3, -1.0, 1.0);
        let ts = [3.0f32, 71.0];
        // d logit / d x_t, two rows weighted differently so rows cannot cancel.
        let w = tensor(vec![1.0, -0.7], [2], &d);
        let logit_sum =
            |f: &SafetyClassifier, x: Tensor<3>| (f.forward(x, &ts, tensor(obs.clone(), [2, 3], &d)) * w.clone()).sum();
        gradcheck(x.clone(), [2, 4, 2], &d, |x| logit_sum(&f, x));
        // The guidance objective itself: sum log sigmoid(f).
        gradcheck(x.clone(), [2, 4, 2], &d, |x| {
            log_sigmoid(f.forward(x, &ts, tensor(obs.clone(), [2, 3], &d))).sum()
        });
        // Parameters: the first hidden layer's weight and the head's weight, through the BCE loss.
        let labels = tensor(vec![1.0, 0.0], [2], &d);
        let shape = f.hidden[0].weight.val().dims();
        let w0 = f.hidden[0].weight.val().into_data().try_to_vec::<f32>().unwrap();
        gradcheck(w0, shape, &d, |w| {
            let mut g = f.clone();
            g.hidden[0].weight = Param::from_tensor(w);
            bce_with_logits(
                g.forward(tensor(x.clone(), [2, 4, 2], &d), &ts, tensor(obs.clone(), [2, 3], &d)),
                labels.clone(),
            )
        });
        let shape = f.head.weight.val().dims();
        let wh = f.head.weight.val().into_data().try_to_vec::<f32>().unwrap();
        gradcheck(wh, shape, &d, |w| {
            let mut g = f.clone();
            g.head.weight = Param::from_tensor(w);
            logit_sum(&g, tensor(x.clone(), [2, 4, 2], &d))
        });
    }

    #[test]
    fn guided_bce_matches_formula_and_is_stable() {
        let d = Device::flex();
        let z = tensor(vec![2.0, -1.0, 80.0, -80.0], [4], &d);
        let y = tensor(vec![1.0, 0.0, 0.0, 1.0], [4], &d);
        let loss = scalar(bce_with_logits(z, y));
        let sp = |v: f64| (1.0 + v.exp()).ln(); // softplus
        let want = (sp(-2.0) + sp(-1.0) + 80.0 + 80.0) / 4.0;
        assert!((loss - want).abs() < 1e-3 * want, "{loss} vs {want}");
    }

    #[test]
    fn guided_classifier_learns_toy_rule() {
        let Toy {
            base,
            classifier: c,
            losses,
            threshold,
        } = toy();
        let th = *threshold;
        let early = losses[..100].iter().sum::<f32>() / 100.0;
        let late = losses[losses.len() - 100..].iter().sum::<f32>() / 100.0;
        eprintln!("classifier BCE: first 100 steps {early:.3}, last 100 {late:.3}");
        assert!(late < 0.9 * early, "loss {early} -> {late}");
        let held_out = toy_examples(1000, 99, th);
        let n_unsafe = held_out.iter().filter(|e| !e.safe).count();
        assert!(
            (50..400).contains(&n_unsafe),
            "toy labels (threshold {th}) are not imbalanced as intended: {n_unsafe} unsafe of 1000"
        );
        let acc = classifier_accuracy(c, base, &held_out, 0, 3).unwrap();
        eprintln!("held-out accuracy at t = 0: {acc:?}");
        assert!(acc.safe > 0.9 && acc.unsafe_ > 0.9, "{acc:?}");
        // Deterministic for a seed.
        let again = train_classifier(
            base,
            &toy_examples(200, 1, th),
            small_classifier_config(),
            ClassifierTrainConfig::default(),
            3,
            7,
            |_, _| {},
        )
        .unwrap();
        let again2 = train_classifier(
            base,
            &toy_examples(200, 1, th),
            small_classifier_config(),
            ClassifierTrainConfig::default(),
            3,
            7,
            |_, _| {},
        )
        .unwrap();
        let ex = toy_examples(8, 4, th);
        assert_eq!(
            classifier_logits(&again, base, &ex, 5, 0).unwrap(),
            classifier_logits(&again2, base, &ex, 5, 0).unwrap()
        );
        // One class alone is refused.
        let all_safe: Vec<PlanExample> = held_out.iter().filter(|e| e.safe).cloned().collect();
        let r = train_classifier(
            base,
            &all_safe,
            small_classifier_config(),
            Default::default(),
            1,
            0,
            |_, _| {},
        );
        assert!(matches!(r, Err(PolicyError::Input(_))));
    }

    fn toy_histories(n: usize) -> Vec<Vec<Vec<f32>>> {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        (0..n).map(|_| vec![rand_vec(&mut rng, 2, 0.0, 1.0)]).collect()
    }

    fn unsafe_fraction(chunks: &[Vec<Vec<f32>>], threshold: f32) -> f64 {
        chunks.iter().filter(|c| toy_unsafe(&c.concat(), threshold)).count() as f64 / chunks.len() as f64
    }

    #[test]
    fn guided_guidance_moves_samples_to_the_safe_side() {
        let toy = toy();
        let (base, c) = (&toy.base, &toy.classifier);
        let mut g = GuidedDiffusionPolicy::new(base.clone(), small_classifier_config(), c.clone(), 0.0).unwrap();
        let h = toy_histories(64);
        let mut fractions = Vec::new();
        let scales = [0.0, 0.5, 1.0, 2.0, 5.0, 10.0];
        for s in scales {
            g.set_scale(s).unwrap();
            fractions.push(unsafe_fraction(&g.predict_chunks(&h, 17).unwrap(), toy.threshold));
        }
        eprintln!(
            "toy-unsafe fraction (threshold {}) at s = {scales:?}: {fractions:?}",
            toy.threshold
        );
        assert!(
            fractions[0] >= 0.2,
            "the base policy must propose unsafe toy plans: {fractions:?}"
        );
        assert!(fractions[2] <= 0.5 * fractions[0], "s = 1 did not help: {fractions:?}");
        assert!(fractions[3] <= 0.25 * fractions[0], "s = 2 did not help: {fractions:?}");
        assert!(g.set_scale(-1.0).is_err() && g.set_scale(f64::NAN).is_err());
    }

    #[test]
    fn guided_scale_zero_is_the_base_policy() {
        let base = tiny_base();
        let cfg = small_classifier_config();
        let d = Device::flex();
        let g = GuidedDiffusionPolicy::new(base.clone(), cfg.clone(), cfg.init(&d, 1), 0.0).unwrap();
        let h = toy_histories(5);
        assert_eq!(g.predict_chunks(&h, 4).unwrap(), base.predict_chunks(&h, 4).unwrap());
        let one = vec![vec![0.3, 0.8]];
        assert_eq!(
            ChunkPolicy::predict_chunk(&g, &one, 9).unwrap(),
            ChunkPolicy::predict_chunk(&base, &one, 9).unwrap()
        );
        // The identity hook is the plain sampler, and a nonzero scale changes the samples.
        let hooked = base.sample_with(&h, 4, |_, _, _, eps| Ok(eps)).unwrap();
        assert_eq!(hooked, base.predict_chunks(&h, 4).unwrap());
        let mut g2 = g.clone();
        g2.set_scale(5.0).unwrap();
        assert_ne!(g2.predict_chunks(&h, 4).unwrap(), base.predict_chunks(&h, 4).unwrap());
        // A classifier that does not fit the base is refused.
        let bad = ClassifierConfig {
            horizon: 16,
            ..cfg.clone()
        };
        assert!(GuidedDiffusionPolicy::new(base, bad.clone(), bad.init(&d, 1), 1.0).is_err());
    }

    #[test]
    fn guided_resumed_classifier_run_equals_an_uninterrupted_one() {
        let base = tiny_base();
        let examples = toy_examples(64, 4, 0.0);
        let cfg = small_classifier_config();
        let tc = ClassifierTrainConfig {
            batch_size: 8,
            ..ClassifierTrainConfig::default()
        };
        let mut straight = ClassifierRun::new(&base, &examples, cfg.clone(), tc.clone(), 9).unwrap();
        straight.run_until(6, |_, _| {}).unwrap();
        let dir = temp_dir("classifier-resume");
        let mut first = ClassifierRun::new(&base, &examples, cfg, tc, 9).unwrap();
        first.run_until(3, |_, _| {}).unwrap();
        first.save_state(&dir).unwrap();
        drop(first);
        let mut resumed = ClassifierRun::resume(&base, &examples, &dir).unwrap();
        resumed.run_until(6, |_, _| {}).unwrap();
        assert_eq!(resumed.losses, straight.losses);
        assert!(matches!(
            ClassifierRun::resume(&base, &examples[..10], &dir),
            Err(PolicyError::Input(_))
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn temp_dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("rail-guided-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn guided_checkpoint_round_trip_and_mismatch() {
        let base = tiny_base();
        let cfg = small_classifier_config();
        let d = Device::flex();
        let g = GuidedDiffusionPolicy::new(base, cfg.clone(), cfg.init(&d, 2), 3.0).unwrap();
        let dir = temp_dir("ckpt");
        g.save(&dir).unwrap();
        for f in [
            CONFIG_FILE,
            CLASSIFIER_FILE,
            "base/config.json",
            "base/model.safetensors",
        ] {
            assert!(dir.join(f).is_file(), "{f} missing");
        }
        let loaded = GuidedDiffusionPolicy::load(&dir).unwrap();
        assert_eq!(loaded.scale(), 3.0);
        assert_eq!(loaded.classifier_config(), &cfg);
        let h = toy_histories(3);
        assert_eq!(loaded.predict_chunks(&h, 8).unwrap(), g.predict_chunks(&h, 8).unwrap());
        let mut any = load_policy(&dir).unwrap();
        assert_eq!(any.kind(), "guided");
        assert_eq!((any.obs_dim(), any.action_dim(), any.chunk_len()), (2, 2, 8));
        assert_eq!(any.predict_chunk(&h[0], 8).unwrap(), g.predict_chunk(&h[0], 8).unwrap());
        any.set_num_inference_steps(5).unwrap();
        assert_eq!(any.num_inference_steps(), Some(5));

        let text = std::fs::read_to_string(dir.join(CONFIG_FILE)).unwrap();
        let json: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(json["type"], "guided");
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut j = json.clone();
            f(&mut j);
            std::fs::write(dir.join(CONFIG_FILE), j.to_string()).unwrap();
            GuidedDiffusionPolicy::load(&dir)
        };
        // Mis-shaped (a wider first layer), missing (an extra layer) and extra tensors (one
        // layer fewer) are checkpoint errors, and so is a classifier for another horizon.
        for hidden in [
            serde_json::json!([32, 64]),
            serde_json::json!([64, 64, 64]),
            serde_json::json!([64]),
        ] {
            let err = edit(&|j| j["classifier"]["hidden_dims"] = hidden.clone()).unwrap_err();
            assert!(matches!(err, PolicyError::Checkpoint(_)), "{hidden}: {err}");
            eprintln!("{hidden}: {err}");
        }
        let err = edit(&|j| j["classifier"]["horizon"] = serde_json::json!(16)).unwrap_err();
        assert!(matches!(err, PolicyError::Checkpoint(_)), "{err}");
        assert!(edit(&|j| j["scale"] = serde_json::json!(-2.0)).is_err());
        edit(&|_| {}).unwrap();
        std::fs::remove_file(dir.join(CLASSIFIER_FILE)).unwrap();
        assert!(matches!(
            GuidedDiffusionPolicy::load(&dir),
            Err(PolicyError::NotFound(_))
        ));
        g.save(&dir).unwrap();
        std::fs::remove_dir_all(dir.join(BASE_DIR)).unwrap();
        assert!(matches!(
            GuidedDiffusionPolicy::load(&dir),
            Err(PolicyError::Checkpoint(_))
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
