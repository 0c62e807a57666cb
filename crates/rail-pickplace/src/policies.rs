//! The policies of `rail pickplace eval` (feature `mujoco`): the scripted expert and any learned
//! [`rail_policy::ChunkPolicy`] (Diffusion Policy, ACT) trained on the `data` dataset.

use crate::eval::{proposal_seed, Action, EpisodePolicy, EvalError, Policy};
use rail_mujoco::sim::{Frame, World, STATE_DIM};
use rail_policy::ChunkPolicy;
use std::path::Path;

/// Proposal length of the expert (the learned policies' `T_p`).
pub const EXPERT_CHUNK: usize = 32;

/// The scripted demonstrator as a policy: at the episode's start it demonstrates on its own
/// copy of the world (same seed, so the same initial state) and then proposes the next
/// [`EXPERT_CHUNK`] of those actions at every step (holding the last one past the end). Open
/// loop: executed unfiltered it reproduces the demonstration exactly (the simulation is
/// deterministic), which the tests check.
#[derive(Clone, Copy, Debug, Default)]
pub struct ExpertPolicy;

struct ExpertEpisode {
    actions: Vec<Action>,
}

impl Policy for ExpertPolicy {
    fn name(&self) -> String {
        "expert".into()
    }
    fn chunk_len(&self) -> usize {
        EXPERT_CHUNK
    }
    fn default_action_steps(&self) -> usize {
        8
    }
    fn begin(&self, world: &World, _seed: u64) -> Result<Box<dyn EpisodePolicy + '_>, EvalError> {
        let mut own = World::with_layout(world.layout().clone(), &rail_mujoco::mjcf::default_asset_dir())?;
        let d = rail_mujoco::demo::demonstrate(&mut own)?;
        let actions: Vec<Action> = d.frames.iter().map(|f| std::array::from_fn(|j| f.action[j])).collect();
        if actions.is_empty() {
            return Err(EvalError::Policy(format!(
                "the demonstrator produced no action for seed {}: {}",
                world.layout().seed,
                d.failure.unwrap_or_default()
            )));
        }
        Ok(Box::new(ExpertEpisode { actions }))
    }
}

impl EpisodePolicy for ExpertEpisode {
    fn propose(&mut self, step: usize, _: &[Frame]) -> Result<Vec<Action>, EvalError> {
        let last = *self.actions.last().expect("checked non-empty");
        Ok((step..step + EXPERT_CHUNK)
            .map(|t| self.actions.get(t).copied().unwrap_or(last))
            .collect())
    }
}

/// What a learned policy is conditioned on, from its observation size: `observation.state`
/// (76 numbers) or `observation.state` followed by `observation.joints` (76 + 14).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObservationInput {
    State,
    StateJoints,
}

impl ObservationInput {
    pub fn of_dim(dim: usize) -> Option<ObservationInput> {
        match dim {
            d if d == STATE_DIM => Some(ObservationInput::State),
            d if d == STATE_DIM + 14 => Some(ObservationInput::StateJoints),
            _ => None,
        }
    }

    pub fn vector(self, f: &Frame) -> Vec<f32> {
        let s = f.state.iter().map(|&x| x as f32);
        match self {
            ObservationInput::State => s.collect(),
            ObservationInput::StateJoints => s.chain(f.joints.iter().map(|&x| x as f32)).collect(),
        }
    }
}

/// A learned chunk policy (any checkpoint [`rail_policy::load_policy`] opens) whose actions are
/// the dataset's (desired q1..q7, gripper). Proposal `k` of an episode is sampled with seed
/// [`proposal_seed`]`(world seed, k)`.
#[derive(Debug)]
pub struct LearnedPolicy {
    policy: Box<dyn ChunkPolicy>,
    input: ObservationInput,
    name: String,
}

impl LearnedPolicy {
    /// Wraps `policy`, checking its sizes against the task's.
    pub fn new(policy: Box<dyn ChunkPolicy>, field: &str) -> Result<LearnedPolicy, EvalError> {
        let input = ObservationInput::of_dim(policy.obs_dim()).ok_or_else(|| EvalError::Input {
            field: field.into(),
            message: format!(
                "the policy takes {} observation values; this task gives {STATE_DIM} (observation.state) or {} (with observation.joints)",
                policy.obs_dim(),
                STATE_DIM + 14
            ),
        })?;
        if policy.action_dim() != 8 {
            return Err(EvalError::Input {
                field: field.into(),
                message: format!(
                    "the policy gives {} action values; this task takes 8 (desired q1..q7, gripper)",
                    policy.action_dim()
                ),
            });
        }
        let name = policy.kind().to_string();
        Ok(LearnedPolicy { policy, input, name })
    }

    /// Loads a checkpoint directory; `inference_steps` changes a diffusion policy's DDIM steps.
    pub fn load(dir: &Path, inference_steps: Option<usize>) -> Result<LearnedPolicy, EvalError> {
        let field = "--checkpoint";
        let mut p = rail_policy::load_policy(dir).map_err(|e| EvalError::Input {
            field: field.into(),
            message: format!("{}: {e}", dir.display()),
        })?;
        if let Some(k) = inference_steps {
            p.set_num_inference_steps(k).map_err(|e| EvalError::Input {
                field: "--inference-steps".into(),
                message: e.to_string(),
            })?;
        }
        LearnedPolicy::new(p, field)
    }

    pub fn inner(&self) -> &dyn ChunkPolicy {
        self.policy.as_ref()
    }
}

struct LearnedEpisode<'a> {
    p: &'a LearnedPolicy,
    seed: u64,
    k: u64,
}

impl Policy for LearnedPolicy {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn chunk_len(&self) -> usize {
        self.policy.chunk_len()
    }
    fn default_action_steps(&self) -> usize {
        self.policy.n_action_steps()
    }
    fn begin(&self, _: &World, seed: u64) -> Result<Box<dyn EpisodePolicy + '_>, EvalError> {
        Ok(Box::new(LearnedEpisode { p: self, seed, k: 0 }))
    }
}

impl EpisodePolicy for LearnedEpisode<'_> {
    fn propose(&mut self, step: usize, history: &[Frame]) -> Result<Vec<Action>, EvalError> {
        let n = self.p.policy.n_obs_steps();
        let from = history.len().saturating_sub(n);
        let obs: Vec<Vec<f32>> = history[from..].iter().map(|f| self.p.input.vector(f)).collect();
        let chunk = self
            .p
            .policy
            .predict_chunk(&obs, proposal_seed(self.seed, self.k))
            .map_err(|e| EvalError::Policy(format!("step {step}: {e}")))?;
        self.k += 1;
        chunk
            .iter()
            .map(|a| {
                if a.len() != 8 {
                    return Err(EvalError::Policy(format!(
                        "step {step}: an action of {} values",
                        a.len()
                    )));
                }
                Ok(std::array::from_fn(|j| a[j] as f64))
            })
            .collect()
    }
}
