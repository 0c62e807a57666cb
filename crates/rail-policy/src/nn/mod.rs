//! Network parts shared by the policies: layers in PyTorch's layouts ([`layers`]), LeRobot's
//! post-norm transformer ([`transformer`], ACT), the conditional 1-D U-Net of Diffusion Policy and
//! its diffusion-step embedding ([`unet`], the step embedding also in the guided classifier), and
//! the seeded Gaussian noise every policy draws.

use burn::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

pub mod layers;
pub mod transformer;
pub mod unet;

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

/// The values of a float tensor.
pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("float tensor")
}
