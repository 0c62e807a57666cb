//! What every learned policy of this crate offers its caller (the RAIL filter's `Policy`
//! adapters in `rail-cli`): an observation history in, one action chunk out, in raw units.

use std::path::Path;

use crate::act::ActPolicy;
use crate::diffusion::{DiffusionPolicy, CONFIG_FILE};
use crate::error::PolicyError;

/// A learned policy that proposes an action chunk (the paper's "proposed plan") from the
/// last observations. Implementations are immutable at inference, so one model serves many
/// episodes in parallel.
pub trait ChunkPolicy: Send + Sync + std::fmt::Debug {
    /// What kind of policy this is (`"diffusion"`, `"guided"`, `"act"`), as in `config.json`.
    fn kind(&self) -> &'static str;
    /// Size of one observation vector.
    fn obs_dim(&self) -> usize;
    /// Size of one action vector.
    fn action_dim(&self) -> usize;
    /// Observations the policy is conditioned on (the caller keeps this many).
    fn n_obs_steps(&self) -> usize;
    /// Actions in the chunks [`predict_chunk`](Self::predict_chunk) returns.
    fn chunk_len(&self) -> usize;
    /// Actions the policy's own receding-horizon loop would execute before re-planning.
    fn n_action_steps(&self) -> usize;
    /// One action chunk for an observation history (oldest first; only the last
    /// [`n_obs_steps`](Self::n_obs_steps) are used, a shorter history is padded with its
    /// first observation). `chunk[0]` is the action at the time of the last observation.
    /// Deterministic for a fixed `seed` (policies without sampling ignore it).
    fn predict_chunk(&self, obs_history: &[Vec<f32>], seed: u64) -> Result<Vec<Vec<f32>>, PolicyError>;
    /// `seeds.len()` chunks from the same history, drawn independently and deterministic for
    /// the seeds (certified resampling draws several plans from one state). By default one
    /// [`predict_chunk`](Self::predict_chunk) per seed; a policy that samples in batches (the
    /// Diffusion Policy) draws them in one batched run from one noise stream instead.
    fn predict_chunks(&self, obs_history: &[Vec<f32>], seeds: &[u64]) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        seeds.iter().map(|&s| self.predict_chunk(obs_history, s)).collect()
    }
    /// Whether different seeds give different chunks (diffusion samples; ACT at inference
    /// does not: its latent is the prior's mean).
    fn is_stochastic(&self) -> bool {
        self.num_inference_steps().is_some()
    }
    /// Whether [`draw_chunks`](Self::draw_chunks) gives plans other than the proposal's: a
    /// sampling policy, or ACT with its CVAE (latents from the prior).
    fn can_draw(&self) -> bool {
        self.is_stochastic()
    }
    /// `seeds.len()` more plans from the same history for certified resampling, deterministic
    /// for the seeds: a sampling policy's [`predict_chunks`](Self::predict_chunks) (the
    /// default), ACT's decoder at latents drawn from its prior. Only meaningful where
    /// [`can_draw`](Self::can_draw).
    fn draw_chunks(&self, obs_history: &[Vec<f32>], seeds: &[u64]) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        self.predict_chunks(obs_history, seeds)
    }
    /// Sampling steps of a diffusion policy at inference; `None` for policies that do not
    /// sample.
    fn num_inference_steps(&self) -> Option<usize> {
        None
    }
    /// Changes the guidance scale `s` of a classifier-guided policy (an error for others).
    fn set_guidance_scale(&mut self, scale: f64) -> Result<(), PolicyError> {
        let _ = scale;
        Err(PolicyError::Config(format!(
            "a {} policy has no guidance scale",
            self.kind()
        )))
    }
    /// Changes the sampling steps (an error for policies that do not sample).
    fn set_num_inference_steps(&mut self, steps: usize) -> Result<(), PolicyError> {
        let _ = steps;
        Err(PolicyError::Config(format!(
            "a {} policy has no inference steps",
            self.kind()
        )))
    }
}

/// The `"type"` field of a checkpoint's `config.json`.
pub fn checkpoint_kind(dir: &Path) -> Result<String, PolicyError> {
    let json: serde_json::Value = crate::checkpoint::read_json(dir, CONFIG_FILE)?;
    json.get("type")
        .and_then(|t| t.as_str())
        .map(str::to_owned)
        .ok_or_else(|| {
            PolicyError::Checkpoint(format!("{}: no string field \"type\"", dir.join(CONFIG_FILE).display()))
        })
}

/// Loads any checkpoint this crate writes, by its `config.json` `"type"`, and LeRobot
/// Diffusion Policy directories ([`crate::lerobot`]).
pub fn load_policy(dir: &Path) -> Result<Box<dyn ChunkPolicy>, PolicyError> {
    Ok(load_policy_with_notes(dir)?.0)
}

/// [`load_policy`], with notes on how an imported checkpoint is run differently from the
/// framework that trained it (empty for rail's own checkpoints).
pub fn load_policy_with_notes(dir: &Path) -> Result<(Box<dyn ChunkPolicy>, Vec<String>), PolicyError> {
    if crate::lerobot::is_lerobot_checkpoint(dir) {
        let (p, notes) = crate::lerobot::load_lerobot_diffusion(dir)?;
        return Ok((Box::new(p), notes));
    }
    let none = Vec::new();
    match checkpoint_kind(dir)?.as_str() {
        "diffusion" => Ok((Box::new(DiffusionPolicy::load(dir)?), none)),
        "guided" => Ok((Box::new(crate::guided::GuidedDiffusionPolicy::load(dir)?), none)),
        "act" => Ok((Box::new(ActPolicy::load(dir)?), none)),
        other => Err(PolicyError::Checkpoint(format!(
            "{}: unknown policy type {other:?} (expected \"diffusion\", \"guided\" or \"act\")",
            dir.join(CONFIG_FILE).display()
        ))),
    }
}

/// LeRobot's `select_action` loop over any [`ChunkPolicy`]: an observation queue of
/// `n_obs_steps` (filled with the first observation after [`reset`](Self::reset)) and an
/// action queue refilled with the first `n_action_steps` actions of a new chunk when empty
/// (receding horizon: predict `chunk_len`, execute `n_action_steps`, re-plan).
#[derive(Debug)]
pub struct ActionQueue<P> {
    policy: P,
    observations: std::collections::VecDeque<Vec<f32>>,
    actions: std::collections::VecDeque<Vec<f32>>,
    seed: u64,
}

impl<P: std::ops::Deref<Target = dyn ChunkPolicy>> ActionQueue<P> {
    /// A queue over `policy`; chunk `k` after a reset is sampled with seed `seed + k`.
    pub fn new(policy: P, seed: u64) -> Self {
        Self {
            policy,
            observations: Default::default(),
            actions: Default::default(),
            seed,
        }
    }

    /// Empties both queues (call at the start of every episode).
    pub fn reset(&mut self) {
        self.observations.clear();
        self.actions.clear();
    }

    /// Records `obs` and returns the action to apply now.
    pub fn select_action(&mut self, obs: &[f32]) -> Result<Vec<f32>, PolicyError> {
        let n = self.policy.n_obs_steps();
        if self.observations.is_empty() {
            self.observations.extend(std::iter::repeat_n(obs.to_vec(), n));
        } else {
            self.observations.push_back(obs.to_vec());
            while self.observations.len() > n {
                self.observations.pop_front();
            }
        }
        if self.actions.is_empty() {
            let history: Vec<Vec<f32>> = self.observations.iter().cloned().collect();
            let chunk = self.policy.predict_chunk(&history, self.seed)?;
            self.seed = self.seed.wrapping_add(1);
            let k = self.policy.n_action_steps().min(chunk.len());
            self.actions.extend(chunk.into_iter().take(k));
        }
        Ok(self.actions.pop_front().expect("a chunk has at least one action"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A policy whose chunk encodes the history it saw: action i = [sum of history's first
    /// entries, i, seed].
    #[derive(Debug)]
    struct Echo;

    impl ChunkPolicy for Echo {
        fn kind(&self) -> &'static str {
            "echo"
        }
        fn obs_dim(&self) -> usize {
            1
        }
        fn action_dim(&self) -> usize {
            3
        }
        fn n_obs_steps(&self) -> usize {
            2
        }
        fn chunk_len(&self) -> usize {
            4
        }
        fn n_action_steps(&self) -> usize {
            3
        }
        fn predict_chunk(&self, h: &[Vec<f32>], seed: u64) -> Result<Vec<Vec<f32>>, PolicyError> {
            let s: f32 = h.iter().map(|o| o[0]).sum();
            Ok((0..4).map(|i| vec![s, i as f32, seed as f32]).collect())
        }
    }

    #[test]
    fn action_queue_replans_every_n_action_steps_on_the_last_observations() {
        let policy: Box<dyn ChunkPolicy> = Box::new(Echo);
        let mut q = ActionQueue::new(policy, 10);
        let acts: Vec<Vec<f32>> = (1..=7).map(|t| q.select_action(&[t as f32]).unwrap()).collect();
        // Step 1: history [1, 1] (padded); steps 2, 3 execute the same chunk.
        assert_eq!(acts[0], vec![2.0, 0.0, 10.0]);
        assert_eq!(acts[2], vec![2.0, 2.0, 10.0]);
        // Step 4 re-plans on [3, 4] with the next seed.
        assert_eq!(acts[3], vec![7.0, 0.0, 11.0]);
        assert_eq!(acts[6], vec![13.0, 0.0, 12.0]);
        q.reset();
        assert_eq!(q.select_action(&[5.0]).unwrap(), vec![10.0, 0.0, 13.0]);
    }
}
