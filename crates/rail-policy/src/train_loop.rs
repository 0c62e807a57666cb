//! The loop every resumable training run shares: draw a batch from the run's own stream, take
//! one optimiser step, refuse a non-finite loss, record it, report progress, checkpoint.

use crate::dataset::Dataset;
use crate::error::PolicyError;

/// A training run driven by [`run_until`](Self::run_until).
pub(crate) trait TrainingRun: Sized {
    /// Optimiser steps done so far.
    fn steps_done(&self) -> usize;

    /// Draws one batch with the run's stream and takes one optimiser step; returns its loss.
    fn train_step(&mut self) -> Result<f32, PolicyError>;

    /// The loss of every step so far.
    fn losses_mut(&mut self) -> &mut Vec<f32>;

    /// Trains until `steps` steps are done in total, calling `progress(step, loss)` after each
    /// (`step` 0-based) and, with `checkpoint = Some((every, save))`, `save(self)` every `every`
    /// steps.
    fn run_until<F>(
        &mut self,
        steps: usize,
        mut progress: impl FnMut(usize, f32),
        mut checkpoint: Option<(usize, F)>,
    ) -> Result<(), PolicyError>
    where
        F: FnMut(&Self) -> Result<(), PolicyError>,
    {
        while self.steps_done() < steps {
            let loss = self.train_step()?;
            let done = self.steps_done();
            crate::checkpoint::check_loss(done, loss)?;
            self.losses_mut().push(loss);
            progress(done - 1, loss);
            if let Some((every, save)) = checkpoint.as_mut() {
                if *every > 0 && done.is_multiple_of(*every) {
                    save(self)?;
                }
            }
        }
        Ok(())
    }
}

/// One batch of training windows, kept by a run so that steps reuse its buffers: flattened
/// observations, flattened actions and (ACT) the actions' pad flags.
#[derive(Default)]
pub(crate) struct WindowBatch {
    pub(crate) obs: Vec<f32>,
    pub(crate) actions: Vec<f32>,
    pub(crate) is_pad: Vec<bool>,
}

impl WindowBatch {
    pub(crate) fn clear(&mut self) {
        self.obs.clear();
        self.actions.clear();
        self.is_pad.clear();
    }
}

/// The `(episode, frame)` window ends of `dataset`: every frame but the last `drop_last` of
/// each episode. An error when observation and action counts differ or no window is left.
pub(crate) fn window_ends(dataset: &Dataset, drop_last: usize) -> Result<Vec<(usize, usize)>, PolicyError> {
    let mut frames = Vec::new();
    for (e, ep) in dataset.episodes.iter().enumerate() {
        if ep.observation.len() != ep.action.len() {
            return Err(PolicyError::Input(format!(
                "episode {e}: observation and action counts differ"
            )));
        }
        frames.extend((0..ep.action.len().saturating_sub(drop_last)).map(|i| (e, i)));
    }
    if frames.is_empty() {
        return Err(PolicyError::Input(if drop_last == 0 {
            "dataset has no frames".into()
        } else {
            format!(
                "dataset has no training window: every episode has at most {drop_last} frames, the \
                 executed actions ({}) would all be padding",
                drop_last + 1
            )
        }));
    }
    Ok(frames)
}
