//! # rail-plan
//!
//! Backup planners in the style of reachability-based trajectory design (RTD / ARMTD,
//! paper Sec. IV-B): a family of trajectories from the current state that all end at rest,
//! parameterised by a low-dimensional `k`; reachable sets over all `k` (the point-mass planner
//! uses its boxes only to discard walls no member can reach; the arm planner keeps `k` as
//! sliceable factors and slices the sets at each candidate); an objective (closeness to the
//! policy's plan, or to a target); and a solve whose answer is re-verified before use.

pub mod arm;
pub mod point_mass;
