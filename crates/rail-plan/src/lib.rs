//! # rail-plan
//!
//! Backup planners in the style of reachability-based trajectory design (RTD / ARMTD,
//! paper Sec. IV-B): a family of trajectories from the current state that all end at rest,
//! parameterised by a low-dimensional `k`; reachable sets over all `k` (used to discard
//! obstacles no member can reach), sliced by `k` for the exact check; an objective (closeness
//! to the policy's plan, or to a target); and a solve whose answer is re-verified before use.

pub mod arm;
pub mod point_mass;
