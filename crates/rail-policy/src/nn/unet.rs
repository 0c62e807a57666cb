//! The conditional 1-D U-Net of Diffusion Policy (Chi et al. 2023), as in LeRobot's
//! `DiffusionConditionalUnet1d` (spec `policies.md`, "Diffusion Policy, low-dim").
//!
//! Module fields follow the PyTorch state-dict names where Rust allows it (`down_modules`,
//! `mid_modules`, `up_modules`, `final_conv`, `diffusion_step_encoder`, `conv1`, `conv2`,
//! `cond_encoder`, `residual_conv`). The remaining differences a LeRobot loader has to map are
//! positional names: `down_modules.i.{0,1,2}` are `res1`, `res2`, `downsample` here (and `upsample`
//! on the up path), `*.block.{0,1}` (Conv1d, GroupNorm) are `conv` and `norm`,
//! `diffusion_step_encoder.{1,3}` are `linear1`, `linear2`, `cond_encoder.1` is `cond_encoder`,
//! `final_conv.{0,1}` are `block` and `conv`; and, as everywhere in burn, Linear weights are stored
//! transposed (`[in, out]`) and GroupNorm's `weight`/`bias` are `gamma`/`beta`.

use burn::nn::conv::{Conv1d, Conv1dConfig, ConvTranspose1d, ConvTranspose1dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::prelude::*;
use burn::tensor::activation::mish;
use serde::{Deserialize, Serialize};

/// Hyper-parameters of [`ConditionalUnet1d`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnetConfig {
    /// Channels of the diffused signal (the action dimension).
    pub input_dim: usize,
    /// Size of the global conditioning vector (`n_obs_steps * obs_dim`).
    pub global_cond_dim: usize,
    /// Channels per U-Net level; the horizon must be divisible by `2^(len - 1)`.
    pub down_dims: Vec<usize>,
    /// Convolution kernel size (odd).
    pub kernel_size: usize,
    /// GroupNorm groups; must divide every entry of `down_dims`.
    pub n_groups: usize,
    /// Size of the diffusion-step embedding.
    pub diffusion_step_embed_dim: usize,
}

/// GroupNorm groups of the final conv block: the reference code (Diffusion Policy's
/// `ConditionalUnet1D` and LeRobot's port) builds it with the default 8, not `n_groups`.
pub const FINAL_CONV_GROUPS: usize = 8;

impl UnetConfig {
    /// A CPU-sized default: down_dims [64, 128], kernel 5, 8 groups, step embedding 64.
    pub fn small(input_dim: usize, global_cond_dim: usize) -> Self {
        Self {
            input_dim,
            global_cond_dim,
            down_dims: vec![64, 128],
            kernel_size: 5,
            n_groups: 8,
            diffusion_step_embed_dim: 64,
        }
    }

    /// Checks the constraints the architecture needs; `horizon` is the sequence length.
    pub fn validate(&self, horizon: usize) -> Result<(), String> {
        if self.down_dims.is_empty() {
            return Err("down_dims must not be empty".into());
        }
        if self.kernel_size.is_multiple_of(2) {
            return Err(format!("kernel_size must be odd, got {}", self.kernel_size));
        }
        if self.diffusion_step_embed_dim < 4 || !self.diffusion_step_embed_dim.is_multiple_of(2) {
            return Err("diffusion_step_embed_dim must be even and at least 4".into());
        }
        if let Some(d) = self
            .down_dims
            .iter()
            .find(|d| self.n_groups == 0 || *d % self.n_groups != 0)
        {
            return Err(format!("n_groups {} does not divide channel count {d}", self.n_groups));
        }
        if !self.down_dims[0].is_multiple_of(FINAL_CONV_GROUPS) {
            return Err(format!(
                "down_dims[0] = {} must be a multiple of {FINAL_CONV_GROUPS} (the final block's GroupNorm groups)",
                self.down_dims[0]
            ));
        }
        let factor = 1usize << (self.down_dims.len() - 1);
        if horizon == 0 || !horizon.is_multiple_of(factor) {
            return Err(format!("horizon {horizon} must be a positive multiple of {factor}"));
        }
        Ok(())
    }

    /// Builds the network with freshly initialised (PyTorch-style) weights.
    pub fn init(&self, device: &Device) -> ConditionalUnet1d {
        let dsed = self.diffusion_step_embed_dim;
        let cond_dim = dsed + self.global_cond_dim;
        let (k, g) = (self.kernel_size, self.n_groups);
        let mut dims = vec![self.input_dim];
        dims.extend(&self.down_dims);
        let pairs: Vec<(usize, usize)> = dims.windows(2).map(|w| (w[0], w[1])).collect();
        let res = |i, o| ConditionalResidualBlock1d::new(i, o, cond_dim, k, g, device);

        let down_modules = pairs
            .iter()
            .enumerate()
            .map(|(i, &(di, d))| DownBlock {
                res1: res(di, d),
                res2: res(d, d),
                downsample: (i + 1 < pairs.len()).then(|| {
                    Conv1dConfig::new(d, d, 3)
                        .with_stride(2)
                        .with_padding(PaddingConfig1d::Explicit(1, 1))
                        .init(device)
                }),
            })
            .collect();
        let top = *self.down_dims.last().expect("validated non-empty");
        let mid_modules = vec![res(top, top), res(top, top)];
        // LeRobot: `for (dim_out, dim_in) in reversed(in_out[1:])`; every up level upsamples.
        let up_modules = pairs[1..]
            .iter()
            .rev()
            .map(|&(a, b)| UpBlock {
                res1: res(2 * b, a),
                res2: res(a, a),
                upsample: ConvTranspose1dConfig::new([a, a], 4)
                    .with_stride(2)
                    .with_padding(1)
                    .init(device),
            })
            .collect();
        let d0 = self.down_dims[0];
        ConditionalUnet1d {
            diffusion_step_encoder: DiffusionStepEncoder {
                linear1: LinearConfig::new(dsed, 4 * dsed).init(device),
                linear2: LinearConfig::new(4 * dsed, dsed).init(device),
            },
            down_modules,
            mid_modules,
            up_modules,
            final_conv: FinalConv {
                block: Conv1dBlock::new(d0, d0, k, FINAL_CONV_GROUPS, device),
                conv: Conv1dConfig::new(d0, self.input_dim, 1).init(device),
            },
            diffusion_step_embed_dim: dsed,
        }
    }
}

/// `Conv1d(k, pad k/2) -> GroupNorm(n_groups) -> Mish`.
#[derive(Module, Debug)]
pub struct Conv1dBlock {
    /// The convolution (`block.0` in PyTorch).
    pub conv: Conv1d,
    /// The group norm (`block.1` in PyTorch).
    pub norm: GroupNorm,
}

impl Conv1dBlock {
    /// A block mapping `cin` to `cout` channels.
    pub fn new(cin: usize, cout: usize, k: usize, groups: usize, device: &Device) -> Self {
        Self {
            conv: Conv1dConfig::new(cin, cout, k)
                .with_padding(PaddingConfig1d::Explicit(k / 2, k / 2))
                .init(device),
            norm: GroupNormConfig::new(groups, cout).init(device),
        }
    }

    /// `x`: `[batch, cin, len]` -> `[batch, cout, len]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        mish(self.norm.forward(self.conv.forward(x)))
    }
}

/// Residual block with FiLM conditioning: `CB2(scale * CB1(x) + bias) + residual(x)`, where
/// `(scale, bias) = Linear(Mish(cond))`.
#[derive(Module, Debug)]
pub struct ConditionalResidualBlock1d {
    /// First conv block.
    pub conv1: Conv1dBlock,
    /// Second conv block.
    pub conv2: Conv1dBlock,
    /// FiLM encoder `Linear(cond_dim, 2 * cout)` (`cond_encoder.1` in PyTorch).
    pub cond_encoder: Linear,
    /// 1x1 convolution when the channel count changes.
    pub residual_conv: Option<Conv1d>,
}

impl ConditionalResidualBlock1d {
    /// A block mapping `cin` to `cout` channels, conditioned on a `cond_dim` vector.
    pub fn new(cin: usize, cout: usize, cond_dim: usize, k: usize, groups: usize, device: &Device) -> Self {
        Self {
            conv1: Conv1dBlock::new(cin, cout, k, groups, device),
            conv2: Conv1dBlock::new(cout, cout, k, groups, device),
            cond_encoder: LinearConfig::new(cond_dim, 2 * cout).init(device),
            residual_conv: (cin != cout).then(|| Conv1dConfig::new(cin, cout, 1).init(device)),
        }
    }

    /// `x`: `[batch, cin, len]`, `cond`: `[batch, cond_dim]` -> `[batch, cout, len]`.
    pub fn forward(&self, x: Tensor<3>, cond: Tensor<2>) -> Tensor<3> {
        let out = self.conv1.forward(x.clone());
        let [b, c, _] = out.dims();
        let film = self.cond_encoder.forward(mish(cond)).reshape([b, 2, c, 1]);
        let scale = film.clone().narrow(1, 0, 1).reshape([b, c, 1]);
        let bias = film.narrow(1, 1, 1).reshape([b, c, 1]);
        let out = self.conv2.forward(out * scale + bias);
        let residual = match &self.residual_conv {
            Some(conv) => conv.forward(x),
            None => x,
        };
        out + residual
    }
}

/// One encoder level: two residual blocks and an optional stride-2 downsampling convolution.
#[derive(Module, Debug)]
pub struct DownBlock {
    /// `down_modules.i.0`.
    pub res1: ConditionalResidualBlock1d,
    /// `down_modules.i.1`.
    pub res2: ConditionalResidualBlock1d,
    /// `down_modules.i.2`: `Conv1d(d, d, 3, stride 2, pad 1)`, absent at the last level.
    pub downsample: Option<Conv1d>,
}

/// One decoder level: two residual blocks (the first takes the skip concat) and an upsampling
/// transposed convolution.
#[derive(Module, Debug)]
pub struct UpBlock {
    /// `up_modules.i.0`.
    pub res1: ConditionalResidualBlock1d,
    /// `up_modules.i.1`.
    pub res2: ConditionalResidualBlock1d,
    /// `up_modules.i.2`: `ConvTranspose1d(d, d, 4, stride 2, pad 1)`.
    pub upsample: ConvTranspose1d,
}

/// `SinusoidalPosEmb -> Linear(dsed, 4 dsed) -> Mish -> Linear(4 dsed, dsed)`.
#[derive(Module, Debug)]
pub struct DiffusionStepEncoder {
    /// `diffusion_step_encoder.1`.
    pub linear1: Linear,
    /// `diffusion_step_encoder.3`.
    pub linear2: Linear,
}

/// `Conv1dBlock(d0, d0, k) -> Conv1d(d0, input_dim, 1)`.
#[derive(Module, Debug)]
pub struct FinalConv {
    /// `final_conv.0`.
    pub block: Conv1dBlock,
    /// `final_conv.1`.
    pub conv: Conv1d,
}

/// The noise-prediction network `eps_theta(x_t, t, global_cond)`.
#[derive(Module, Debug)]
pub struct ConditionalUnet1d {
    /// Diffusion-step embedding MLP.
    pub diffusion_step_encoder: DiffusionStepEncoder,
    /// Encoder levels.
    pub down_modules: Vec<DownBlock>,
    /// Two residual blocks at the bottom.
    pub mid_modules: Vec<ConditionalResidualBlock1d>,
    /// Decoder levels.
    pub up_modules: Vec<UpBlock>,
    /// Output head.
    pub final_conv: FinalConv,
    /// Size of the sinusoidal embedding.
    pub diffusion_step_embed_dim: usize,
}

/// `SinusoidalPosEmb(dim)` of each timestep: `half = dim / 2`, `f_i = exp(-i ln(10000) / (half - 1))`,
/// row = `[sin(t f), cos(t f)]`. Returns a `[timesteps.len(), dim]` tensor.
pub fn sinusoidal_pos_emb(timesteps: &[f32], dim: usize, device: &Device) -> Tensor<2> {
    let half = dim / 2;
    let scale = (10000f64).ln() / (half as f64 - 1.0);
    let freqs: Vec<f64> = (0..half).map(|i| (-(i as f64) * scale).exp()).collect();
    let mut data = Vec::with_capacity(timesteps.len() * dim);
    for &t in timesteps {
        data.extend(freqs.iter().map(|f| (t as f64 * f).sin() as f32));
        data.extend(freqs.iter().map(|f| (t as f64 * f).cos() as f32));
    }
    Tensor::from_data(TensorData::new(data, [timesteps.len(), dim]), device)
}

impl ConditionalUnet1d {
    /// Predicts the noise. `x`: `[batch, horizon, input_dim]` (LeRobot layout), `timesteps`: one
    /// diffusion step per batch row, `global_cond`: `[batch, global_cond_dim]`.
    /// Returns `[batch, horizon, input_dim]`.
    pub fn forward(&self, x: Tensor<3>, timesteps: &[f32], global_cond: Tensor<2>) -> Tensor<3> {
        let device = x.device();
        let mut x = x.swap_dims(1, 2);
        let emb = sinusoidal_pos_emb(timesteps, self.diffusion_step_embed_dim, &device);
        let enc = &self.diffusion_step_encoder;
        let emb = enc.linear2.forward(mish(enc.linear1.forward(emb)));
        let cond = Tensor::cat(vec![emb, global_cond], 1);

        let mut skips = Vec::with_capacity(self.down_modules.len());
        for level in &self.down_modules {
            x = level.res1.forward(x, cond.clone());
            x = level.res2.forward(x, cond.clone());
            skips.push(x.clone());
            if let Some(down) = &level.downsample {
                x = down.forward(x);
            }
        }
        for block in &self.mid_modules {
            x = block.forward(x, cond.clone());
        }
        for level in &self.up_modules {
            let skip = skips.pop().expect("one skip per level");
            x = Tensor::cat(vec![x, skip], 1);
            x = level.res1.forward(x, cond.clone());
            x = level.res2.forward(x, cond.clone());
            x = level.upsample.forward(x);
        }
        let x = self.final_conv.conv.forward(self.final_conv.block.forward(x));
        x.swap_dims(1, 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::{gradcheck, rand_vec, tensor, weighted_sum};
    use burn::module::Param;

    /// A seeded autodiff device: the layers here initialise from burn's device stream.
    fn dev() -> Device {
        let d = crate::test_util::dev();
        d.seed(7);
        d
    }

    #[test]
    fn gradcheck_conv1d() {
        let d = dev();
        let conv = Conv1dConfig::new(3, 4, 3)
            .with_padding(PaddingConfig1d::Explicit(1, 1))
            .init(&d);
        let x = rand_vec(2 * 3 * 6, 1);
        gradcheck(x.clone(), [2, 3, 6], |x| weighted_sum(conv.forward(x), 9));
        let shape = conv.weight.val().dims();
        let w = conv.weight.val().into_data().try_to_vec::<f32>().unwrap();
        gradcheck(w, shape, |w| {
            let mut c = conv.clone();
            c.weight = Param::from_tensor(w);
            weighted_sum(c.forward(tensor(x.clone(), [2, 3, 6], &d)), 9)
        });
        // The downsampling variant: stride 2.
        let down = Conv1dConfig::new(3, 3, 3)
            .with_stride(2)
            .with_padding(PaddingConfig1d::Explicit(1, 1))
            .init(&d);
        gradcheck(x, [2, 3, 6], |x| weighted_sum(down.forward(x), 10));
    }

    #[test]
    fn gradcheck_conv_transpose1d() {
        let d = dev();
        let up = ConvTranspose1dConfig::new([3, 3], 4)
            .with_stride(2)
            .with_padding(1)
            .init(&d);
        let x = rand_vec(2 * 3 * 4, 2);
        let y = up.forward(tensor(x.clone(), [2, 3, 4], &d));
        assert_eq!(y.dims(), [2, 3, 8]);
        gradcheck(x.clone(), [2, 3, 4], |x| weighted_sum(up.forward(x), 11));
        let shape = up.weight.val().dims();
        let w = up.weight.val().into_data().try_to_vec::<f32>().unwrap();
        gradcheck(w, shape, |w| {
            let mut c = up.clone();
            c.weight = Param::from_tensor(w);
            weighted_sum(c.forward(tensor(x.clone(), [2, 3, 4], &d)), 11)
        });
    }

    #[test]
    fn gradcheck_group_norm() {
        let d = dev();
        let norm = GroupNormConfig::new(2, 4).init(&d);
        let x = rand_vec(2 * 4 * 5, 3);
        gradcheck(x.clone(), [2, 4, 5], |x| weighted_sum(norm.forward(x), 12));
        gradcheck(rand_vec(4, 4), [4], |g| {
            let mut n = norm.clone();
            n.gamma = Some(Param::from_tensor(g));
            weighted_sum(n.forward(tensor(x.clone(), [2, 4, 5], &d)), 12)
        });
    }

    #[test]
    fn gradcheck_linear_and_mish() {
        let d = dev();
        let lin = LinearConfig::new(5, 3).init(&d);
        let x = rand_vec(2 * 5, 5);
        gradcheck(x.clone(), [2, 5], |x| weighted_sum(lin.forward(x), 13));
        let w = lin.weight.val().into_data().try_to_vec::<f32>().unwrap();
        gradcheck(w, [5, 3], |w| {
            let mut l = lin.clone();
            l.weight = Param::from_tensor(w);
            weighted_sum(l.forward(tensor(x.clone(), [2, 5], &d)), 13)
        });
        let wide: Vec<f32> = rand_vec(12, 6).iter().map(|v| v * 4.0).collect();
        gradcheck(wide, [12], |x| weighted_sum(mish(x), 14));
    }

    #[test]
    fn gradcheck_film_residual_block() {
        let d = dev();
        let block = ConditionalResidualBlock1d::new(2, 8, 3, 3, 4, &d);
        let x = rand_vec(2 * 2 * 4, 7);
        let cond = rand_vec(2 * 3, 8);
        gradcheck(x.clone(), [2, 2, 4], |x| {
            weighted_sum(block.forward(x, tensor(cond.clone(), [2, 3], &d)), 15)
        });
        gradcheck(cond.clone(), [2, 3], |c| {
            weighted_sum(block.forward(tensor(x.clone(), [2, 2, 4], &d), c), 15)
        });
        let w = block.cond_encoder.weight.val().into_data().try_to_vec::<f32>().unwrap();
        gradcheck(w, [3, 16], |w| {
            let mut b = block.clone();
            b.cond_encoder.weight = Param::from_tensor(w);
            weighted_sum(
                b.forward(tensor(x.clone(), [2, 2, 4], &d), tensor(cond.clone(), [2, 3], &d)),
                15,
            )
        });
    }

    #[test]
    fn gradcheck_whole_unet_input() {
        let d = dev();
        let cfg = UnetConfig {
            input_dim: 2,
            global_cond_dim: 3,
            down_dims: vec![8, 16],
            kernel_size: 3,
            n_groups: 4,
            diffusion_step_embed_dim: 8,
        };
        cfg.validate(4).unwrap();
        let net = cfg.init(&d);
        let cond = rand_vec(2 * 3, 9);
        gradcheck(rand_vec(2 * 4 * 2, 10), [2, 4, 2], |x| {
            weighted_sum(net.forward(x, &[3.0, 50.0], tensor(cond.clone(), [2, 3], &d)), 16)
        });
    }

    #[test]
    fn shapes_and_config_checks() {
        let d = Device::flex();
        let cfg = UnetConfig::small(3, 10);
        let net = cfg.init(&d);
        let y = net.forward(Tensor::zeros([2, 16, 3], &d), &[0.0, 99.0], Tensor::zeros([2, 10], &d));
        assert_eq!(y.dims(), [2, 16, 3]);
        assert!(cfg.validate(16).is_ok());
        assert!(cfg.validate(15).is_err());
        let three = UnetConfig {
            down_dims: vec![8, 16, 32],
            ..cfg.clone()
        };
        assert!(three.validate(6).is_err() && three.validate(8).is_ok());
        assert!(UnetConfig {
            n_groups: 5,
            ..cfg.clone()
        }
        .validate(16)
        .is_err());
        assert!(UnetConfig { kernel_size: 4, ..cfg }.validate(16).is_err());
        // SinusoidalPosEmb: t = 0 gives [0..., 1...]; f_(half-1) = 1e-4.
        let e = sinusoidal_pos_emb(&[0.0, 10000.0], 8, &d)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(&e[..8], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        assert!((e[8 + 3] - 1f32.sin()).abs() < 1e-5);
    }

    #[test]
    fn parameter_names_follow_lerobot() {
        use burn::store::{ModuleSnapshot, SafetensorsStore};
        let d = Device::flex();
        let net = UnetConfig::small(2, 4).init(&d);
        let mut store = SafetensorsStore::from_bytes(None);
        net.save_into(&mut store).unwrap();
        assert!(!store.get_bytes().unwrap().is_empty());
        let names: Vec<String> = net.collect(None, None, false).into_iter().map(|t| t.name).collect();
        for want in [
            "down_modules.0.res1.conv1.conv.weight",
            "down_modules.0.res1.cond_encoder.weight",
            "down_modules.0.res1.residual_conv.weight",
            "down_modules.0.downsample.weight",
            "mid_modules.1.conv2.norm.gamma",
            "up_modules.0.upsample.weight",
            "diffusion_step_encoder.linear1.weight",
            "final_conv.block.conv.weight",
            "final_conv.conv.bias",
        ] {
            assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
        }
        assert!(!names.iter().any(|n| n.starts_with("down_modules.1.downsample")));
    }
}
