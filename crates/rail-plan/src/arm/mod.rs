//! The arm backup planner: ARMTD (Holmes et al. 2020, "Reachable Sets for Safe, Real-Time
//! Manipulator Trajectory Design"; paper Sec. IV-B), split as the point-mass planner is:
//!
//! - [`family`]: per joint, constant acceleration `k_j` on `[0, t_p]`, then constant
//!   deceleration to rest at `t_f`; sampled as knots at the policy's `dt`.
//! - [`reach`]: reachable sets of every link over each time window with `k` kept as
//!   dependent (sliceable) factors through the forward occupancy (Thm. 3).
//! - [`constraints`]: ARMTD's collision constraints `-max(A c(k) - b) <= 0` (obstacle
//!   buffered by the non-sliceable generators) with subgradients; joint limits in closed form
//!   as a box on `k`.
//! - [`solve`]: the NLP, PANOC inside an augmented Lagrangian (optimization_engine).
//! - [`planner`]: objective, braking fallback, and the one contract: every plan returned is
//!   certified by rail-robot's [`rail_robot::HeadPlanVerifier`] on the same scene.
//!
//! Self-collision is not modelled (neither by the planner nor by the verifier).

pub mod constraints;
pub mod family;
pub mod planner;
pub mod reach;
pub mod solve;

#[cfg(test)]
mod tests;

pub use family::ArmFamily;
pub use planner::{ArmBackup, ArmPlanner, ArmPlannerConfig, ArmTarget, PlanOutcome};

/// Bad planner input; `field` names what is wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlanError {
    pub field: String,
    pub msg: String,
}

impl PlanError {
    pub fn new(field: impl Into<String>, msg: impl Into<String>) -> Self {
        PlanError {
            field: field.into(),
            msg: msg.into(),
        }
    }
}

impl std::fmt::Display for PlanError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.msg)
    }
}

impl std::error::Error for PlanError {}
