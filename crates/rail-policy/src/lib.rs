//! # rail-policy
//!
//! The imitation-learning side of rail: datasets in the LeRobotDataset v3.0 layout
//! ([`dataset`]), written by `rail data` and readable by LeRobot, and the policies RAIL
//! filters, on burn's pure-Rust Flex CPU backend: Diffusion Policy ([`diffusion`], with its
//! noise [`schedule`] and conditional U-Net [`nn::unet`]), including checkpoints trained with LeRobot
//! ([`lerobot`]), its classifier-guided variant ([`guided`]) and ACT ([`act`], state-only).
//! Every policy implements [`ChunkPolicy`]; [`load_policy`] opens any checkpoint by its
//! `config.json` type. The policies share their layers ([`nn`]), their normalisers
//! ([`normalize`]) and one training loop.

pub mod act;
pub(crate) mod checkpoint;
pub mod dataset;
pub mod diffusion;
pub mod error;
pub mod guided;
pub mod lerobot;
pub mod lerobot_export;
pub mod nn;
pub mod normalize;
pub mod policy;
pub mod schedule;
#[cfg(test)]
pub(crate) mod test_util;
pub(crate) mod train_loop;
pub mod train_state;

// The U-Net's path before it moved under nn/.
pub use nn::unet;

pub use error::PolicyError;
pub use policy::{load_policy, load_policy_with_notes, ActionQueue, ChunkPolicy};

/// Runs `init` with burn's device random stream seeded with `seed`, holding a lock: the stream
/// is process-global, so two threads initialising models at once would interleave their draws
/// and the same seed could give different weights. Every seeded initialisation of this crate
/// goes through here.
pub(crate) fn seeded_init<T>(device: &burn::prelude::Device, seed: u64, init: impl FnOnce() -> T) -> T {
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
    device.seed(seed);
    init()
}
