//! LeRobot's post-norm transformer (ACT's encoder and decoder) on the layers of [`super::layers`].

use burn::module::Param;
use burn::prelude::*;
use burn::tensor::activation::{relu, softmax};
use burn::tensor::module::linear;

use super::layers::{Dropout, LayerNorm, Linear};

/// `nn.MultiheadAttention(d, n_heads, dropout)` with the packed input projection
/// (`in_proj_weight` rows q, k, v) and scaled dot-product attention per head.
#[derive(Module, Debug)]
pub struct MultiheadAttention {
    /// `[3 d, d]`, rows `W_q; W_k; W_v`.
    pub in_proj_weight: Param<Tensor<2>>,
    /// `[3 d]`.
    pub in_proj_bias: Param<Tensor<1>>,
    /// Output projection.
    pub out_proj: Linear,
    /// Head count.
    pub n_heads: usize,
}

impl MultiheadAttention {
    /// `query` `[b, lq, d]`, `key` and `value` `[b, lk, d]`; `key_mask` an additive `[b, 1, 1, lk]`
    /// mask (0 to attend, a large negative number for LeRobot's `key_padding_mask`). Dropout acts
    /// on the attention weights, as in PyTorch. Returns `[b, lq, d]`.
    pub fn forward(
        &self,
        query: Tensor<3>,
        key: Tensor<3>,
        value: Tensor<3>,
        key_mask: Option<Tensor<4>>,
        drop: &mut Dropout,
    ) -> Tensor<3> {
        let [b, lq, d] = query.dims();
        let lk = key.dims()[1];
        let (h, hd) = (self.n_heads, d / self.n_heads);
        let (w, bias) = (self.in_proj_weight.val(), self.in_proj_bias.val());
        let proj = |x: Tensor<3>, i: usize, l: usize| {
            let wi = w.clone().narrow(0, i * d, d).transpose();
            linear(x, wi, Some(bias.clone().narrow(0, i * d, d)))
                .reshape([b, l, h, hd])
                .swap_dims(1, 2)
        };
        let q = proj(query, 0, lq).mul_scalar(1.0 / (hd as f64).sqrt());
        let k = proj(key, 1, lk);
        let v = proj(value, 2, lk);
        let mut scores = q.matmul(k.swap_dims(2, 3));
        if let Some(m) = key_mask {
            scores = scores + m.expand([b, h, lq, lk]);
        }
        let attn = drop.apply(softmax(scores, 3));
        let out = attn.matmul(v).swap_dims(1, 2).reshape([b, lq, d]);
        self.out_proj.forward(out)
    }
}

/// LeRobot's `ACTEncoderLayer`, post-norm: self-attention with `q = k = x + pos`, `v = x`, then
/// a ReLU feed-forward block, each `norm(x + dropout(branch))`.
#[derive(Module, Debug)]
pub struct EncoderLayer {
    /// Self-attention.
    pub self_attn: MultiheadAttention,
    /// `d -> dim_feedforward`.
    pub linear1: Linear,
    /// `dim_feedforward -> d`.
    pub linear2: Linear,
    /// After the attention residual.
    pub norm1: LayerNorm,
    /// After the feed-forward residual.
    pub norm2: LayerNorm,
}

impl EncoderLayer {
    /// `x`, `pos`: `[b, l, d]`.
    pub fn forward(&self, x: Tensor<3>, pos: Tensor<3>, key_mask: Option<Tensor<4>>, drop: &mut Dropout) -> Tensor<3> {
        let qk = x.clone() + pos;
        let a = self.self_attn.forward(qk.clone(), qk, x.clone(), key_mask, drop);
        let x = self.norm1.forward(x + drop.apply(a));
        let f = self.linear2.forward(drop.apply(relu(self.linear1.forward(x.clone()))));
        self.norm2.forward(x + drop.apply(f))
    }
}

/// LeRobot's `ACTEncoder` (post-norm: no final norm).
#[derive(Module, Debug)]
pub struct Encoder {
    /// The layers.
    pub layers: Vec<EncoderLayer>,
}

impl Encoder {
    /// Every layer with the same position embedding and mask.
    pub fn forward(
        &self,
        mut x: Tensor<3>,
        pos: Tensor<3>,
        key_mask: Option<Tensor<4>>,
        drop: &mut Dropout,
    ) -> Tensor<3> {
        for layer in &self.layers {
            x = layer.forward(x, pos.clone(), key_mask.clone(), drop);
        }
        x
    }
}

/// LeRobot's `ACTDecoderLayer`, post-norm: self-attention (`q = k = x + query_pos`, `v = x`),
/// cross-attention (query `x + query_pos`, key `memory + memory_pos`, value `memory`), ReLU
/// feed-forward.
#[derive(Module, Debug)]
pub struct DecoderLayer {
    /// Self-attention over the queries.
    pub self_attn: MultiheadAttention,
    /// Cross-attention to the encoder output.
    pub multihead_attn: MultiheadAttention,
    /// `d -> dim_feedforward`.
    pub linear1: Linear,
    /// `dim_feedforward -> d`.
    pub linear2: Linear,
    /// After self-attention.
    pub norm1: LayerNorm,
    /// After cross-attention.
    pub norm2: LayerNorm,
    /// After the feed-forward block.
    pub norm3: LayerNorm,
}

impl DecoderLayer {
    /// `x`, `query_pos`: `[b, lq, d]`; `memory`, `memory_pos`: `[b, lm, d]`.
    pub fn forward(
        &self,
        x: Tensor<3>,
        memory: Tensor<3>,
        query_pos: Tensor<3>,
        memory_pos: Tensor<3>,
        drop: &mut Dropout,
    ) -> Tensor<3> {
        let qk = x.clone() + query_pos.clone();
        let a = self.self_attn.forward(qk.clone(), qk, x.clone(), None, drop);
        let x = self.norm1.forward(x + drop.apply(a));
        let a = self
            .multihead_attn
            .forward(x.clone() + query_pos, memory.clone() + memory_pos, memory, None, drop);
        let x = self.norm2.forward(x + drop.apply(a));
        let f = self.linear2.forward(drop.apply(relu(self.linear1.forward(x.clone()))));
        self.norm3.forward(x + drop.apply(f))
    }
}

/// LeRobot's `ACTDecoder`: the layers and a final LayerNorm.
#[derive(Module, Debug)]
pub struct Decoder {
    /// The layers.
    pub layers: Vec<DecoderLayer>,
    /// Final norm (`model.decoder.norm`).
    pub norm: LayerNorm,
}

impl Decoder {
    /// Every layer, then the final norm.
    pub fn forward(
        &self,
        mut x: Tensor<3>,
        memory: Tensor<3>,
        query_pos: Tensor<3>,
        memory_pos: Tensor<3>,
        drop: &mut Dropout,
    ) -> Tensor<3> {
        for layer in &self.layers {
            x = layer.forward(x, memory.clone(), query_pos.clone(), memory_pos.clone(), drop);
        }
        self.norm.forward(x)
    }
}
