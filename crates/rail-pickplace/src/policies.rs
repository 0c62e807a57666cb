//! The policies of `rail pickplace eval` (feature `mujoco`): the scripted expert and any learned
//! [`rail_policy::ChunkPolicy`] (Diffusion Policy, ACT) trained on the `data` dataset.

use crate::eval::{proposal_seed, Action, EpisodePolicy, EvalError, Policy};
use rail_mujoco::sim::{Frame, World, STATE_DIM};
use rail_policy::ChunkPolicy;
use std::path::Path;

/// Proposal length of the expert (the learned policies' `T_p`).
pub const EXPERT_CHUNK: usize = 32;

/// Steps over which the expert re-joins its demonstration when off it.
pub const REJOIN_STEPS: usize = 24;

/// Off the demonstration: the measured joints this far (rad, any joint) from the last
/// executed target (the tracking error is a few mrad).
const OFF_TRACK: f64 = 0.01;

/// The scripted demonstrator as a policy: at the episode's start it demonstrates on its own
/// copy of the world (same seed, so the same initial state) and then proposes the next
/// [`EXPERT_CHUNK`] of those actions at every step (holding the last one past the end).
/// Executed unfiltered it reproduces the demonstration exactly (the simulation is
/// deterministic), which the tests check.
///
/// Closed loop where it must be: when the measured joints are off the demonstration (a filter
/// ran something else), it re-joins it from where the arm is: the nearest demonstration
/// configuration ahead (never behind), the offset fading out and the demonstration's time
/// speeding up from the arm's own speed along it over [`REJOIN_STEPS`] (smoothstep), so that
/// the proposal starts where the arm is, as a learned policy's would.
#[derive(Clone, Copy, Debug, Default)]
pub struct ExpertPolicy;

struct ExpertEpisode {
    actions: Vec<Action>,
    /// Still replaying the demonstration exactly.
    on_track: bool,
    /// Demonstration time of each action of the last proposal, and its step.
    last_tau: Vec<f64>,
    last_step: usize,
    /// Where the last re-join started (re-joins never go back in the demonstration).
    anchor: f64,
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

impl ExpertEpisode {
    /// The demonstration's action at time `tau` (linear between steps, held past the end).
    fn at(&self, tau: f64) -> Action {
        let n = self.actions.len();
        let t = tau.clamp(0.0, (n - 1) as f64);
        let i = (t.floor() as usize).min(n - 1);
        let f = t - i as f64;
        let a = self.actions[i];
        let b = self.actions[(i + 1).min(n - 1)];
        let mut out: Action = std::array::from_fn(|j| a[j] + f * (b[j] - a[j]));
        out[7] = if f < 0.5 { a[7] } else { b[7] };
        out
    }

    fn rejoin(&mut self, step: usize, q: &[f64], qd: &[f64]) -> Vec<Action> {
        let n = self.actions.len();
        let since = step.saturating_sub(self.last_step);
        let expected = self.last_tau.get(since.wrapping_sub(1)).copied().unwrap_or(self.anchor);
        let lo = self.anchor.floor() as usize;
        let hi = (lo + 2 * REJOIN_STEPS).min(n - 1);
        let gap = |j: usize| (0..7).map(|k| (self.actions[j][k] - q[k]).abs()).fold(0.0, f64::max);
        let dmin = (lo..=hi).map(gap).fold(f64::INFINITY, f64::min);
        // Of the configurations as near as the nearest (a still arm matches a whole hold), the
        // one nearest the time the last proposal had reached.
        let j0 = (lo..=hi)
            .filter(|&j| gap(j) <= dmin + 2e-3)
            .min_by(|&a, &b| (a as f64 - expected).abs().total_cmp(&(b as f64 - expected).abs()))
            .unwrap_or(lo);
        let offset: Vec<f64> = (0..7).map(|k| q[k] - self.actions[j0][k]).collect();
        // The arm's speed along the demonstration, as a fraction of the demonstration's.
        let v: Vec<f64> = (0..7)
            .map(|k| (self.actions[(j0 + 1).min(n - 1)][k] - self.actions[j0][k]) / crate::safety::DT)
            .collect();
        let vv: f64 = v.iter().map(|x| x * x).sum();
        let r0 = if vv < 1e-8 {
            1.0
        } else {
            ((0..7).map(|k| qd[k] * v[k]).sum::<f64>() / vv).clamp(0.0, 1.0)
        };
        // The offset from the demonstration fades out (a cubic ease) over REJOIN_STEPS. The
        // arm's velocity off the demonstration is not carried into the plan: measured with the
        // filter (50 episodes, seed 1), carrying it in over 8 or 24 steps lowered the filtered
        // expert's success from 88 % to 74 % and 64 % (its plans bulge towards where a backup
        // was heading); a plan the controller cannot start is refused and the backup runs.
        let mut tau = j0 as f64;
        let mut plan = Vec::with_capacity(EXPERT_CHUNK);
        let mut taus = Vec::with_capacity(EXPERT_CHUNK);
        for k in 1..=EXPERT_CHUNK {
            let u = (k as f64 / REJOIN_STEPS as f64).min(1.0);
            let s = smoothstep(u);
            tau += r0 + (1.0 - r0) * s;
            let mut a = self.at(tau);
            let h00 = 2.0 * u * u * u - 3.0 * u * u + 1.0;
            for j in 0..7 {
                a[j] += h00 * offset[j];
            }
            plan.push(a);
            taus.push(tau);
        }
        self.anchor = j0 as f64;
        self.last_tau = taus;
        self.last_step = step;
        plan
    }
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
        Ok(Box::new(ExpertEpisode {
            actions,
            on_track: true,
            last_tau: Vec::new(),
            last_step: 0,
            anchor: 0.0,
        }))
    }
}

impl EpisodePolicy for ExpertEpisode {
    // A NaN gap must count as off track: a negated comparison.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    fn propose(&mut self, step: usize, history: &[Frame]) -> Result<Vec<Action>, EvalError> {
        let joints = history.last().map(|f| &f.joints[..]).unwrap_or(&[]);
        if self.on_track && step > 0 && joints.len() >= 14 {
            let e = (step - 1).min(self.actions.len() - 1);
            let gap = (0..7)
                .map(|k| (self.actions[e][k] - joints[k]).abs())
                .fold(0.0, f64::max);
            // A NaN gap is off track too.
            if !(gap < OFF_TRACK) {
                self.on_track = false;
            }
        }
        if !self.on_track {
            if joints.len() < 14 {
                return Err(EvalError::Policy(
                    "the expert needs observation.joints (q, qd) to re-join".into(),
                ));
            }
            return Ok(self.rejoin(step, &joints[..7], &joints[7..14]));
        }
        let last = *self.actions.last().expect("checked non-empty");
        self.anchor = step.saturating_sub(1) as f64;
        self.last_step = step;
        self.last_tau = (step..step + EXPERT_CHUNK).map(|t| t as f64).collect();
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

impl LearnedEpisode<'_> {
    /// The policy's input: its last `n_obs_steps` observations.
    fn observations(&self, history: &[Frame]) -> Vec<Vec<f32>> {
        let n = self.p.policy.n_obs_steps();
        let from = history.len().saturating_sub(n);
        history[from..].iter().map(|f| self.p.input.vector(f)).collect()
    }
}

/// A predicted chunk as the task's actions (8 values each).
fn chunk_actions(step: usize, chunk: &[Vec<f32>]) -> Result<Vec<Action>, EvalError> {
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

impl EpisodePolicy for LearnedEpisode<'_> {
    fn propose(&mut self, step: usize, history: &[Frame]) -> Result<Vec<Action>, EvalError> {
        let obs = self.observations(history);
        let chunk = self
            .p
            .policy
            .predict_chunk(&obs, proposal_seed(self.seed, self.k))
            .map_err(|e| EvalError::Policy(format!("step {step}: {e}")))?;
        self.k += 1;
        chunk_actions(step, &chunk)
    }

    fn propose_more(&mut self, step: usize, history: &[Frame], k: usize) -> Result<Vec<Vec<Action>>, EvalError> {
        if !self.p.policy.can_draw() || k == 0 {
            return Ok(Vec::new());
        }
        let obs = self.observations(history);
        // Seeds off the proposals' stream (proposal k's seed is that of the last propose).
        let base = proposal_seed(self.seed, self.k.wrapping_sub(1));
        let seeds: Vec<u64> = (1..=k as u64)
            .map(|i| base ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            .collect();
        let chunks = self
            .p
            .policy
            .draw_chunks(&obs, &seeds)
            .map_err(|e| EvalError::Policy(format!("step {step}: {e}")))?;
        chunks.iter().map(|c| chunk_actions(step, c)).collect()
    }
}
