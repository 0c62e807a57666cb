//! The safety classifier: its seeded initialisation, forward pass and BCE loss.

use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::activation::{log_sigmoid, mish};

use super::*;
use crate::nn::unet::sinusoidal_pos_emb;

impl ClassifierConfig {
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
pub(super) fn bce_with_logits(logits: Tensor<1>, labels: Tensor<1>) -> Tensor<1> {
    let pos = log_sigmoid(logits.clone()) * labels.clone();
    let neg = log_sigmoid(logits.neg()) * labels.neg().add_scalar(1.0);
    (pos + neg).neg().mean()
}
