//! # rail-policy
//!
//! The imitation-learning side of rail: datasets in the LeRobotDataset v3.0 layout
//! ([`dataset`]), written by `rail data` and readable by LeRobot, and the policies RAIL
//! filters, on burn's pure-Rust Flex CPU backend: Diffusion Policy ([`diffusion`], with its
//! noise [`schedule`] and conditional [`unet`]) and ACT ([`act`], state-only). Every policy
//! implements [`ChunkPolicy`]; [`load_policy`] opens any checkpoint by its `config.json` type.

pub mod act;
pub mod dataset;
pub mod diffusion;
pub mod error;
pub mod policy;
pub mod schedule;
#[cfg(test)]
pub(crate) mod test_util;
pub mod unet;

pub use error::PolicyError;
pub use policy::{load_policy, ChunkPolicy};
