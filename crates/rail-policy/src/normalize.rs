//! Per-dimension normalisers of observations and actions, fitted on dataset rows: min-max to
//! `[-1, 1]` (Diffusion Policy, [`MinMaxNormalizer`]) and mean/std (ACT, [`MeanStdNormalizer`]).
//! Both map flat buffers of consecutive rows in place.

use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::error::PolicyError;

/// Per-dimension min-max normalisation to `[-1, 1]`: `y = scale * x + offset` with
/// `scale = 2 / (max - min)`; a dimension whose range is below [`Self::RANGE_EPS`] is only
/// shifted (`scale = 1`, centred on its min), as in Diffusion Policy's `LinearNormalizer`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MinMaxNormalizer {
    /// Per-dimension minimum.
    pub min: Vec<f32>,
    /// Per-dimension maximum.
    pub max: Vec<f32>,
    /// Per-dimension `(scale, offset)` that replace the min-max rule: checkpoints imported from
    /// LeRobot, whose rules differ (an epsilon in the range, features left unnormalised).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub affine: Option<Affine>,
}

/// An explicit per-dimension affine map `y = scale * x + offset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Affine {
    /// Per-dimension scale (non-zero).
    pub scale: Vec<f32>,
    /// Per-dimension offset.
    pub offset: Vec<f32>,
}

impl MinMaxNormalizer {
    /// Range below which a dimension is left unscaled.
    pub const RANGE_EPS: f32 = 1e-4;

    /// Statistics over the given rows (each `dim` long).
    pub fn fit<'a>(dim: usize, rows: impl IntoIterator<Item = &'a [f32]>) -> Result<Self, PolicyError> {
        let mut min = vec![f32::INFINITY; dim];
        let mut max = vec![f32::NEG_INFINITY; dim];
        for_each_row(dim, rows, |row| {
            for (i, &v) in row.iter().enumerate() {
                min[i] = min[i].min(v);
                max[i] = max[i].max(v);
            }
        })?;
        Ok(Self { min, max, affine: None })
    }

    /// A normaliser given by its affine map (scales must be finite and non-zero).
    pub fn from_affine(scale: Vec<f32>, offset: Vec<f32>) -> Result<Self, PolicyError> {
        if scale.len() != offset.len() || scale.iter().chain(&offset).any(|v| !v.is_finite()) || scale.contains(&0.0) {
            return Err(PolicyError::Input(
                "affine normaliser: scale and offset must have one finite value per dimension, scales non-zero".into(),
            ));
        }
        // min/max describe the range mapped to [-1, 1], for callers that read them.
        let min = scale
            .iter()
            .zip(&offset)
            .map(|(s, o)| ((-1.0 - o) / s).min((1.0 - o) / s))
            .collect();
        let max = scale
            .iter()
            .zip(&offset)
            .map(|(s, o)| ((-1.0 - o) / s).max((1.0 - o) / s))
            .collect();
        Ok(Self {
            min,
            max,
            affine: Some(Affine { scale, offset }),
        })
    }

    /// Dimension count.
    pub fn dim(&self) -> usize {
        self.min.len()
    }

    /// Dimension `i`'s map `y = scale * x + offset`, as [`normalize`](Self::normalize) applies it.
    pub fn scale_offset(&self, i: usize) -> (f32, f32) {
        if let Some(a) = &self.affine {
            return (a.scale[i], a.offset[i]);
        }
        let range = self.max[i] - self.min[i];
        if range < Self::RANGE_EPS {
            (1.0, -self.min[i])
        } else {
            let scale = 2.0 / range;
            (scale, -1.0 - scale * self.min[i])
        }
    }

    /// Normalises a flat buffer of consecutive rows in place.
    pub fn normalize(&self, data: &mut [f32]) {
        map_rows(data, self.dim(), |i, v| {
            let (s, o) = self.scale_offset(i);
            v * s + o
        });
    }

    /// Inverse of [`normalize`](Self::normalize), in place.
    pub fn unnormalize(&self, data: &mut [f32]) {
        map_rows(data, self.dim(), |i, v| {
            let (s, o) = self.scale_offset(i);
            (v - o) / s
        });
    }
}

/// Per-dimension mean/std normalisation `y = (x - mean) / std` (LeRobot's `MEAN_STD`), with the
/// std clipped to at least [`Self::MIN_STD`] so that constant dimensions stay finite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeanStdNormalizer {
    /// Per-dimension mean.
    pub mean: Vec<f32>,
    /// Per-dimension standard deviation (population), `>= MIN_STD`.
    pub std: Vec<f32>,
}

impl MeanStdNormalizer {
    /// Lower bound of the std (spec: clipped >= 1e-2).
    pub const MIN_STD: f32 = 1e-2;

    /// Statistics over the given rows (each `dim` long).
    pub fn fit<'a>(dim: usize, rows: impl IntoIterator<Item = &'a [f32]>) -> Result<Self, PolicyError> {
        let (mut sum, mut sq) = (vec![0.0f64; dim], vec![0.0f64; dim]);
        let n = for_each_row(dim, rows, |row| {
            for (i, &v) in row.iter().enumerate() {
                sum[i] += v as f64;
                sq[i] += v as f64 * v as f64;
            }
        })?;
        let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
        let std = sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| ((q / n as f64 - m * m).max(0.0).sqrt() as f32).max(Self::MIN_STD))
            .collect();
        Ok(Self {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std,
        })
    }

    /// Dimension count.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Normalises a flat buffer of consecutive rows in place.
    pub fn normalize(&self, data: &mut [f32]) {
        map_rows(data, self.dim(), |i, v| (v - self.mean[i]) / self.std[i]);
    }

    /// Inverse of [`normalize`](Self::normalize), in place.
    pub fn unnormalize(&self, data: &mut [f32]) {
        map_rows(data, self.dim(), |i, v| v * self.std[i] + self.mean[i]);
    }

    pub(crate) fn check(&self, name: &str, dim: usize) -> Result<(), PolicyError> {
        if self.mean.len() != dim || self.std.len() != dim {
            return Err(PolicyError::Config(format!(
                "{name} normaliser has {} means and {} stds where {dim} expected",
                self.mean.len(),
                self.std.len()
            )));
        }
        if self.mean.iter().any(|m| !m.is_finite()) || self.std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(PolicyError::Config(format!(
                "{name} normaliser needs finite means and positive stds"
            )));
        }
        Ok(())
    }
}

/// Calls `f` on every row, each of which must be `dim` long; returns the row count (at least 1).
fn for_each_row<'a>(
    dim: usize,
    rows: impl IntoIterator<Item = &'a [f32]>,
    mut f: impl FnMut(&[f32]),
) -> Result<usize, PolicyError> {
    let mut n = 0;
    for row in rows {
        if row.len() != dim {
            return Err(PolicyError::Input(format!(
                "row of length {} where {dim} expected",
                row.len()
            )));
        }
        f(row);
        n += 1;
    }
    if n == 0 {
        return Err(PolicyError::Input("no rows to fit a normaliser".into()));
    }
    Ok(n)
}

/// `v = f(i, v)` for every value of a flat buffer of `dim`-long rows (`i` its dimension).
fn map_rows(data: &mut [f32], dim: usize, f: impl Fn(usize, f32) -> f32) {
    for (j, v) in data.iter_mut().enumerate() {
        *v = f(j % dim, *v);
    }
}

/// The observation of every frame of `dataset`, the rows its normalisers are fitted on.
pub(crate) fn observation_rows(dataset: &Dataset) -> impl Iterator<Item = &[f32]> {
    dataset
        .episodes
        .iter()
        .flat_map(|e| e.observation.iter().map(Vec::as_slice))
}

/// The action of every frame of `dataset`.
pub(crate) fn action_rows(dataset: &Dataset) -> impl Iterator<Item = &[f32]> {
    dataset.episodes.iter().flat_map(|e| e.action.iter().map(Vec::as_slice))
}
