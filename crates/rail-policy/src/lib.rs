//! # rail-policy
//!
//! The imitation-learning side of rail: datasets in the LeRobotDataset v3.0 layout
//! ([`dataset`]), written by `rail data` and readable by LeRobot, and Diffusion Policy
//! ([`diffusion`], with its noise [`schedule`] and conditional [`unet`]) on burn's pure-Rust
//! Flex CPU backend. Classifier guidance and ACT are not built yet.

pub mod dataset;
pub mod diffusion;
pub mod schedule;
pub mod unet;
