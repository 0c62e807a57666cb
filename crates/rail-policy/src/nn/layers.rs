//! Layers in PyTorch's layouts and parameter names (so LeRobot state dicts map on by name),
//! and a dropout with its own seeded stream.

use burn::module::Param;
use burn::prelude::*;
use burn::tensor::module::{layer_norm, linear};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Dropout driven by its own seeded stream, so that training is deterministic for a seed
/// whatever else draws from burn's global generator. [`Dropout::off`] is the identity
/// (inference, gradient checks).
pub struct Dropout {
    prob: f64,
    pub(crate) rng: Option<ChaCha8Rng>,
}

impl Dropout {
    /// No dropout.
    pub fn off() -> Self {
        Self { prob: 0.0, rng: None }
    }

    /// Dropout with probability `prob`, masks drawn from a stream seeded with `seed`.
    pub fn new(prob: f64, seed: u64) -> Self {
        Self {
            prob,
            rng: (prob > 0.0).then(|| ChaCha8Rng::seed_from_u64(seed)),
        }
    }

    /// Zeroes each element with probability `prob` and scales the rest by `1 / (1 - prob)`.
    pub fn apply<const D: usize>(&mut self, x: Tensor<D>) -> Tensor<D> {
        let Some(rng) = self.rng.as_mut() else {
            return x;
        };
        let dims = x.dims();
        let keep = 1.0 - self.prob;
        let scale = (1.0 / keep) as f32;
        let mask: Vec<f32> = (0..dims.iter().product::<usize>())
            .map(|_| if rng.gen::<f64>() < keep { scale } else { 0.0 })
            .collect();
        let mask = Tensor::from_data(TensorData::new(mask, dims), &x.device());
        x * mask
    }
}

/// `nn.Linear` in PyTorch's layout: `weight` `[out, in]`, `bias` `[out]`.
#[derive(Module, Debug)]
pub struct Linear {
    /// `[out, in]`.
    pub weight: Param<Tensor<2>>,
    /// `[out]`.
    pub bias: Param<Tensor<1>>,
}

impl Linear {
    /// `x W^T + b` over the last dimension.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        linear(x, self.weight.val().transpose(), Some(self.bias.val()))
    }
}

/// `nn.LayerNorm(d)` (eps 1e-5) with PyTorch's parameter names.
#[derive(Module, Debug)]
pub struct LayerNorm {
    /// Scale, `[d]`.
    pub weight: Param<Tensor<1>>,
    /// Shift, `[d]`.
    pub bias: Param<Tensor<1>>,
}

impl LayerNorm {
    /// Normalises over the last dimension.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        layer_norm(x, self.weight.val(), Some(self.bias.val()), 1e-5)
    }
}

/// `nn.Embedding(n, d)`; ACT uses its rows directly as learned position embeddings / the CLS
/// token (`.weight`), never by index lookup.
#[derive(Module, Debug)]
pub struct Embedding {
    /// `[n, d]`.
    pub weight: Param<Tensor<2>>,
}

impl Embedding {
    /// The rows repeated over a batch: `[batch, n, d]`.
    pub fn batched(&self, batch: usize) -> Tensor<3> {
        let [n, d] = self.weight.dims();
        self.weight.val().unsqueeze::<3>().expand([batch, n, d])
    }
}
