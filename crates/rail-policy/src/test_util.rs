//! Test helpers shared by the model tests: seeded random inputs and a finite-difference
//! gradient check against burn's autodiff.

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An autodiff Flex device.
pub(crate) fn dev() -> Device {
    Device::flex().autodiff()
}

/// `n` values uniform in `[-1, 1)` from a seeded stream.
pub(crate) fn rand_vec(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.gen_range(-1.0f32..1.0)).collect()
}

/// A float tensor of `shape` holding `data`.
pub(crate) fn tensor<const D: usize>(data: Vec<f32>, shape: [usize; D], d: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(data, shape), d)
}

/// The values of a float tensor.
pub(crate) fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("float tensor")
}

/// `sum(out * w)` for a fixed random `w`, a scalar whose gradient is `w` back-propagated.
pub(crate) fn weighted_sum<const D: usize>(out: Tensor<D>, seed: u64) -> Tensor<1> {
    let dims = out.dims();
    let n = dims.iter().product();
    let w = tensor(rand_vec(n, seed), dims, &out.device());
    (out * w).sum()
}

/// Central finite differences of `loss` at `p` against autodiff, in f32 with a tolerance
/// suited to it (h = 1e-2, error <= 2e-2 * max(1, |grad|) per element, 1e-2 relative overall).
pub(crate) fn gradcheck<const D: usize>(p: Vec<f32>, shape: [usize; D], loss: impl Fn(Tensor<D>) -> Tensor<1>) {
    gradcheck_h(p, shape, 1e-2, loss)
}

/// [`gradcheck`] with step `h`: a smaller step for functions with kinks (ReLU, L1), where a
/// step of 1e-2 can straddle one and average the two one-sided slopes.
pub(crate) fn gradcheck_h<const D: usize>(
    p: Vec<f32>,
    shape: [usize; D],
    h: f32,
    loss: impl Fn(Tensor<D>) -> Tensor<1>,
) {
    let d = dev();
    let t = tensor(p.clone(), shape, &d).require_grad();
    let grads = loss(t.clone()).backward();
    let analytic = values(t.grad(&grads).expect("gradient"));
    let (mut err2, mut norm2) = (0.0f64, 0.0f64);
    for i in 0..p.len() {
        let eval = |delta: f32| {
            let mut q = p.clone();
            q[i] += delta;
            values(loss(tensor(q, shape, &d)))[0] as f64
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

/// A two-dimensional toy dataset (observation and action names `a`, `b`, 10 fps) of the
/// given episodes.
pub(crate) fn toy_dataset_of(episodes: Vec<crate::dataset::EpisodeData>) -> crate::dataset::Dataset {
    crate::dataset::Dataset {
        meta: crate::dataset::DatasetMeta {
            fps: 10.0,
            robot_type: "toy".into(),
            observation_names: vec!["a".into(), "b".into()],
            action_names: vec!["a".into(), "b".into()],
        },
        info: serde_json::Value::Null,
        episodes,
    }
}
