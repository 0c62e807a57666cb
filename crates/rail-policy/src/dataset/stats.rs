//! The statistics a LeRobotDataset v3.0 carries, as LeRobot writes them, for every feature
//! (the index columns too): `min`, `max`, `mean`, `std`, `count` and the quantiles `q01`,
//! `q10`, `q50`, `q90`, `q99` (LeRobot's quantile normalisation reads them). Per episode they
//! go into `meta/episodes` as columns `stats/{feature}/{stat}`; over the dataset into
//! `meta/stats.json`.
//!
//! - Per episode the quantiles are exact (linear interpolation between the sorted values, as
//!   `numpy.quantile`); LeRobot estimates them from a 5000-bin histogram.
//! - Over the dataset, min, max, mean, std and count are exact (streamed); the quantiles are
//!   LeRobot's envelope of the episodes' (the least of them for q <= 50, the greatest above),
//!   since a streamed dataset keeps no frames to sort.

use arrow_array::builder::{Float64Builder, Int64Builder, ListBuilder};
use arrow_array::ArrayRef;
use serde_json::{json, Value};
use std::sync::Arc;

/// The quantiles LeRobot records, with their keys.
pub(super) const QUANTILES: [(f64, &str); 5] = [
    (0.01, "q01"),
    (0.10, "q10"),
    (0.50, "q50"),
    (0.90, "q90"),
    (0.99, "q99"),
];

/// One feature's statistics over one episode.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct EpisodeStats {
    pub(super) min: Vec<f64>,
    pub(super) max: Vec<f64>,
    pub(super) mean: Vec<f64>,
    pub(super) std: Vec<f64>,
    pub(super) count: u64,
    pub(super) quantiles: [Vec<f64>; 5],
}

/// The `q`-quantile of sorted values, interpolated linearly (numpy's default).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos - pos.floor());
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + f * (sorted[j] - sorted[i])
}

impl EpisodeStats {
    /// Statistics of `rows` (each `dim` values; at least one row).
    pub(super) fn of<'a>(dim: usize, rows: impl Iterator<Item = &'a [f32]> + Clone) -> EpisodeStats {
        let mut columns: Vec<Vec<f64>> = vec![Vec::new(); dim];
        for r in rows {
            for (k, &v) in r.iter().enumerate() {
                columns[k].push(v as f64);
            }
        }
        Self::of_columns(columns)
    }

    /// Statistics of one value per frame.
    pub(super) fn of_scalars(values: impl Iterator<Item = f64>) -> EpisodeStats {
        Self::of_columns(vec![values.collect()])
    }

    fn of_columns(mut columns: Vec<Vec<f64>>) -> EpisodeStats {
        let count = columns.first().map_or(0, |c| c.len()) as u64;
        let n = count.max(1) as f64;
        let mean: Vec<f64> = columns.iter().map(|c| c.iter().sum::<f64>() / n).collect();
        let std = columns
            .iter()
            .zip(&mean)
            .map(|(c, m)| (c.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n).sqrt())
            .collect();
        for c in &mut columns {
            c.sort_by(f64::total_cmp);
        }
        let pick = |f: &dyn Fn(&[f64]) -> f64| columns.iter().map(|c| if c.is_empty() { 0.0 } else { f(c) }).collect();
        let quantiles = QUANTILES.map(|(q, _)| pick(&|c: &[f64]| quantile(c, q)));
        EpisodeStats {
            min: pick(&|c: &[f64]| c[0]),
            max: pick(&|c: &[f64]| c[c.len() - 1]),
            mean,
            std,
            count,
            quantiles,
        }
    }

    /// The statistic named `key` (count as one value).
    fn get(&self, key: &str) -> Vec<f64> {
        match key {
            "min" => self.min.clone(),
            "max" => self.max.clone(),
            "mean" => self.mean.clone(),
            "std" => self.std.clone(),
            "count" => vec![self.count as f64],
            q => QUANTILES
                .iter()
                .position(|(_, k)| *k == q)
                .map(|i| self.quantiles[i].clone())
                .unwrap_or_default(),
        }
    }
}

/// Every statistic's key, in LeRobot's order.
pub(super) const STAT_KEYS: [&str; 10] = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"];

/// Per-dimension running statistics of one feature over the dataset (Welford), and the
/// episodes' quantile envelope.
#[derive(Clone, Debug)]
pub(super) struct RunningStats {
    n: u64,
    min: Vec<f64>,
    max: Vec<f64>,
    mean: Vec<f64>,
    m2: Vec<f64>,
    quantiles: Option<[Vec<f64>; 5]>,
}

impl RunningStats {
    pub(super) fn new(dim: usize) -> Self {
        Self {
            n: 0,
            min: vec![f64::INFINITY; dim],
            max: vec![f64::NEG_INFINITY; dim],
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
            quantiles: None,
        }
    }

    pub(super) fn add(&mut self, row: &[f32]) {
        self.add_f64(row.iter().map(|&x| x as f64));
    }

    pub(super) fn add_f64(&mut self, row: impl Iterator<Item = f64>) {
        self.n += 1;
        let n = self.n as f64;
        for (k, x) in row.enumerate() {
            self.min[k] = self.min[k].min(x);
            self.max[k] = self.max[k].max(x);
            let d = x - self.mean[k];
            self.mean[k] += d / n;
            self.m2[k] += d * (x - self.mean[k]);
        }
    }

    /// Widens the quantile envelope by an episode's.
    pub(super) fn add_episode(&mut self, e: &EpisodeStats) {
        match &mut self.quantiles {
            None => self.quantiles = Some(e.quantiles.clone()),
            Some(qs) => {
                for (i, (q, _)) in QUANTILES.iter().enumerate() {
                    for (a, &b) in qs[i].iter_mut().zip(&e.quantiles[i]) {
                        *a = if *q <= 0.5 { a.min(b) } else { a.max(b) };
                    }
                }
            }
        }
    }

    pub(super) fn json(&self) -> Value {
        let n = self.n.max(1) as f64;
        let std: Vec<f64> = self.m2.iter().map(|v| (v / n).sqrt()).collect();
        let mut j = json!({"min": self.min, "max": self.max, "mean": self.mean, "std": std, "count": [self.n]});
        if let Some(qs) = &self.quantiles {
            for (i, (_, key)) in QUANTILES.iter().enumerate() {
                j[*key] = json!(qs[i]);
            }
        }
        j
    }
}

/// The `meta/episodes` columns of the per-episode statistics: `stats/{feature}/{stat}`, lists
/// of float64 (`count`: int64), one row per episode (`per_episode[e][f]` is feature `f`'s).
pub(super) fn episode_columns(features: &[String], per_episode: &[Vec<EpisodeStats>]) -> Vec<(String, ArrayRef)> {
    let mut out = Vec::new();
    for (f, name) in features.iter().enumerate() {
        for key in STAT_KEYS {
            let column: ArrayRef = if key == "count" {
                let mut b = ListBuilder::new(Int64Builder::new());
                for ep in per_episode {
                    b.values().append_value(ep[f].count as i64);
                    b.append(true);
                }
                Arc::new(b.finish())
            } else {
                let mut b = ListBuilder::new(Float64Builder::new());
                for ep in per_episode {
                    b.values().append_slice(&ep[f].get(key));
                    b.append(true);
                }
                Arc::new(b.finish())
            };
            out.push((format!("stats/{name}/{key}"), column));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_quantiles_are_numpy_s() {
        // numpy.quantile([0, 1, ..., 10], [0.01, 0.1, 0.5, 0.9, 0.99]) = [0.1, 1, 5, 9, 9.9]
        let rows: Vec<Vec<f32>> = (0..=10).rev().map(|i| vec![i as f32, 2.0]).collect();
        let s = EpisodeStats::of(2, rows.iter().map(|r| &r[..]));
        let want = [0.1, 1.0, 5.0, 9.0, 9.9];
        for (i, w) in want.iter().enumerate() {
            assert!(
                (s.quantiles[i][0] - w).abs() < 1e-12,
                "{}: {}",
                QUANTILES[i].1,
                s.quantiles[i][0]
            );
            assert_eq!(s.quantiles[i][1], 2.0);
        }
        assert_eq!((s.min[0], s.max[0], s.mean[0], s.count), (0.0, 10.0, 5.0, 11));
        assert!((s.std[0] - 10f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn the_dataset_envelope_holds_every_episode_s_quantiles() {
        let a = EpisodeStats::of_scalars([1.0, 2.0, 3.0].into_iter());
        let b = EpisodeStats::of_scalars([10.0, 20.0].into_iter());
        let mut r = RunningStats::new(1);
        r.add_episode(&a);
        r.add_episode(&b);
        let j = r.json();
        assert_eq!(j["q01"][0].as_f64().unwrap(), a.quantiles[0][0].min(b.quantiles[0][0]));
        assert_eq!(j["q50"][0].as_f64().unwrap(), 2.0);
        assert_eq!(j["q99"][0].as_f64().unwrap(), b.quantiles[4][0]);
    }
}
