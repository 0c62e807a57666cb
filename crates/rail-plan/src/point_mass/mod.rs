//! The point-mass backup planner for PointMaze, split as DESIGN.md describes: [`family`]
//! (trajectories that end at rest), [`reach`] (their reachable sets over `k`),
//! [`constraints`] (the runtime specification, checked in continuous time), [`solve`] (the
//! objective and the search).
//!
//! **Dynamics** (MuJoCo's, exactly): `v' = (v + c u) / (1 + d)`, `x' = x + dt v'` with
//! `c = dt gear / m`, `d = dt damping / m`, `|u_i| <= 1`.
//!
//! **Family.** From `(x0, v0)` the desired velocity ramps linearly to the peak `k` over
//! `n_plan` steps, then linearly to zero over `n_brake` steps, and stays zero: every member
//! ends at rest. The actions that realise it are `u_n = ((1 + d) v_{n+1} - v_n) / c`, affine in
//! `k`, so the control limit is a set of linear constraints on `k`; the positions
//! `x_n = x0 + dt (a_n v0 + b_n k)` are affine in `k` too.
//!
//! **Safety of a member.** Between steps the ball moves on the segment `x_n -> x_{n+1}`
//! (the discrete model), and a trajectory with the same knots and accelerations bounded by
//! `a_max` stays within `a_max dt^2 / 8` of it; every segment, inflated by the ball radius
//! and that margin, must miss every (inflated) wall box, and `|k| <= speed limit` keeps every
//! velocity (a convex combination of `v0`, `k` and 0) under the limit.
//!
//! **Solve.** `k` is 2-D, so the planner searches a grid over the admissible `k`, orders the
//! candidates by the objective (the unconstrained optimum of the quadratic first) and returns
//! the first one that passes the exact check: the global optimum to grid resolution, with no
//! local minima to get stuck in among the non-convex wall constraints. The reachable set of
//! each step over all `k` (a box) is computed first to discard walls no member can reach.

pub mod constraints;
pub mod family;
pub mod reach;
pub mod solve;

#[cfg(test)]
mod tests;

pub use constraints::{segment_box_distance, swept_ball_hits, swept_radius, Constraints, Wall, MODEL_TOLERANCE};
pub use family::PointMass;
pub use solve::{BackupPlan, Objective, PlannerConfig, PointMassPlanner, LOS_CLEARANCE, LOS_STEP};
