//! Episode bookkeeping and the paper's metrics.

use serde::{Deserialize, Serialize};

/// The outcome of one episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// The goal was reached within the step limit.
    pub success: bool,
    /// Transitions taken.
    pub steps: usize,
    /// Transitions whose resulting state violates the safety specification.
    pub unsafe_steps: usize,
    /// Index (0-based) of the first unsafe transition.
    pub first_unsafe: Option<usize>,
}

impl EpisodeMetrics {
    /// Records one transition.
    pub fn record(&mut self, is_unsafe: bool) {
        if is_unsafe {
            self.first_unsafe.get_or_insert(self.steps);
            self.unsafe_steps += 1;
        }
        self.steps += 1;
    }
}

/// Aggregates over episodes, rates in percent (0-100).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Episodes that reached the goal.
    pub success_rate: f64,
    /// Transitions in violation, over all transitions of all episodes (the paper's collision %).
    pub collision_rate: f64,
    /// Episodes that reached the goal without a single unsafe transition.
    pub safe_success_rate: f64,
    /// Mean steps of the successful episodes (the paper's horizon); NaN when none succeeded.
    pub mean_horizon: f64,
    /// Number of episodes.
    pub episodes: usize,
}

/// The paper's metrics over `eps`. A rate whose denominator is zero is reported as 0.
pub fn summarize(eps: &[EpisodeMetrics]) -> Summary {
    let pct = |num: usize, den: usize| if den == 0 { 0.0 } else { 100.0 * num as f64 / den as f64 };
    let successes: Vec<_> = eps.iter().filter(|e| e.success).collect();
    let steps: usize = eps.iter().map(|e| e.steps).sum();
    let unsafe_steps: usize = eps.iter().map(|e| e.unsafe_steps).sum();
    let safe = successes.iter().filter(|e| e.unsafe_steps == 0).count();
    let mean_horizon = match successes.len() {
        0 => f64::NAN,
        n => successes.iter().map(|e| e.steps as f64).sum::<f64>() / n as f64,
    };
    Summary {
        success_rate: pct(successes.len(), eps.len()),
        collision_rate: pct(unsafe_steps, steps),
        safe_success_rate: pct(safe, eps.len()),
        mean_horizon,
        episodes: eps.len(),
    }
}
