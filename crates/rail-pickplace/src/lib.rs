//! The Panda can pick-and-place task among clutter (paper Sec. VI-B) with the RAIL filter.
//!
//! `rail-mujoco` is the world and its ground-truth monitor and never imports the verifier;
//! this crate is the task built on top of it, as `rail-maze` is for the maze: the dataset the
//! demonstrator writes, the policy adapters, the arm safety model over the simulated robot
//! (head plans certified by `rail-robot`, backup plans by `rail-plan`'s ARMTD), and the
//! evaluation with or without the filter. Parts that step the simulator need the cargo
//! feature `mujoco` (see `rail-mujoco`).

pub mod blend;
#[cfg(feature = "mujoco")]
pub mod data;
#[cfg(feature = "mujoco")]
pub mod eval;
#[cfg(feature = "mujoco")]
pub mod filtered;
#[cfg(feature = "mujoco")]
pub mod policies;
pub mod push;
#[cfg(feature = "mujoco")]
pub mod realtime;
pub mod safety;
