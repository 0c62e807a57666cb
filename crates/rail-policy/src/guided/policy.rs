//! The guided policy: the base Diffusion Policy steered by the classifier's gradient at every DDIM step.

use burn::tensor::activation::log_sigmoid;

use super::*;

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
