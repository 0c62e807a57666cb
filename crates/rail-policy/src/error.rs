//! The error type shared by every policy of this crate.

use thiserror::Error;

/// Errors of building, running, training, saving and loading a policy.
#[derive(Debug, Error)]
pub enum PolicyError {
    /// A configuration value the architecture cannot use.
    #[error("invalid policy config: {0}")]
    Config(String),
    /// Input data of the wrong size or content.
    #[error("invalid input: {0}")]
    Input(String),
    /// A checkpoint that does not match its config (missing, extra or mis-shaped tensors).
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// Reading or writing a file.
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    /// A malformed `config.json`.
    #[error("config.json: {0}")]
    Json(#[from] serde_json::Error),
    /// A checkpoint directory or file that does not exist.
    #[error("{0}: not found")]
    NotFound(String),
    /// The loss or the weights became NaN or infinite at optimiser step `step` (1-based), so
    /// nothing from that step on is saved.
    #[error("training diverged at step {step} ({detail})")]
    Diverged {
        /// The step whose loss or weights were not finite.
        step: usize,
        /// What was not finite.
        detail: String,
    },
}
