//! Test policies shared by the simulator tests.
#![cfg(feature = "mujoco")]

use rail_mujoco::sim::{Frame, World};
use rail_pickplace::eval::{Action, EpisodePolicy, EvalError, Policy};

/// A policy whose every chunk holds the arm 20 mrad off where it started (each joint): smooth,
/// but never starting where the controller's target is, as a learned chunk seldom does.
pub struct OffsetHold;

struct OffsetHoldEpisode([f64; 7]);

impl Policy for OffsetHold {
    fn name(&self) -> String {
        "offset-hold".into()
    }
    fn chunk_len(&self) -> usize {
        32
    }
    fn default_action_steps(&self) -> usize {
        8
    }
    fn begin(&self, world: &World, _: u64) -> Result<Box<dyn EpisodePolicy + '_>, EvalError> {
        Ok(Box::new(OffsetHoldEpisode(world.q())))
    }
}

impl EpisodePolicy for OffsetHoldEpisode {
    fn propose(&mut self, _: usize, _: &[Frame]) -> Result<Vec<Action>, EvalError> {
        Ok(vec![
            std::array::from_fn(|j| if j < 7 { self.0[j] + 0.02 } else { 0.04 });
            32
        ])
    }
}
