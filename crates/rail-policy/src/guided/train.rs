//! Training the safety classifier: labelled plans, class-balanced BCE, the resumable run, accuracy.

use super::*;
use crate::train_loop::TrainingRun;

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
        let value = to_vec(loss.clone())[0];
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
    batch: Vec<&'a PlanExample>,
}

/// The `type` of a saved classifier run's state.
const KIND: &str = "guided";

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
            batch: Vec::new(),
        })
    }

    /// Steps done so far.
    pub fn steps_done(&self) -> usize {
        self.step
    }

    /// Trains until `steps` steps are done in total, calling `progress(step, loss)` after each.
    pub fn run_until(&mut self, steps: usize, progress: impl FnMut(usize, f32)) -> Result<(), PolicyError> {
        TrainingRun::run_until(
            self,
            steps,
            progress,
            None::<(usize, fn(&Self) -> Result<(), PolicyError>)>,
        )
    }

    /// Writes the training state into `dir/train_state/`.
    pub fn save_state(&self, dir: &Path) -> Result<(), PolicyError> {
        let t = &self.trainer;
        crate::checkpoint::check_weights(self.step, t.model.as_ref().expect("model present"))?;
        let state = ClassifierRunState {
            kind: KIND.into(),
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
        crate::train_state::check_kind(dir, &st.kind, KIND)?;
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

impl TrainingRun for ClassifierRun<'_> {
    fn steps_done(&self) -> usize {
        self.step
    }

    /// Class-balanced: each row is a safe or an unsafe plan with probability 1/2, then a
    /// uniformly drawn plan of that class.
    fn train_step(&mut self) -> Result<f32, PolicyError> {
        self.batch.clear();
        for _ in 0..self.trainer.train.batch_size {
            let class = if self.rng.gen_bool(0.5) {
                &self.safe
            } else {
                &self.unsafe_
            };
            self.batch.push(class[self.rng.gen_range(0..class.len())]);
        }
        let loss = self.trainer.step(&self.batch)?;
        self.step += 1;
        Ok(loss)
    }

    fn losses_mut(&mut self) -> &mut Vec<f32> {
        &mut self.losses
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
