//! # rail-policy
//!
//! The imitation-learning side of rail. For now: datasets in the LeRobotDataset v3.0 layout
//! ([`dataset`]), written by `rail data` and readable by LeRobot. The policies themselves
//! (Diffusion Policy, classifier guidance, ACT) are not built yet.

pub mod dataset;
