//! Independent exact-geometry audit of rail's safety certificates.
//!
//! The verifier reasons with set-based over-approximations; this crate checks
//! its claims the slow, obvious way. It draws random acceleration-bounded
//! joint trajectories for a Franka Panda and random oriented-box obstacles
//! close to the arm, then samples the motion densely and tests every link box
//! against every obstacle with an exact separating-axis test, and checks the
//! joint position and velocity limits exactly.
//!
//! To be a meaningful second opinion it shares no code with the rest of the
//! workspace: no `rail-sets`, no `rail-robot`, no linear-algebra crate, just
//! `[f64; 3]` arrays and hand-written 3x3 math. All randomness goes through
//! the caller's [`rand::Rng`], so a seeded `rand_chacha::ChaCha8Rng` makes
//! every run reproducible.

#![warn(missing_docs)]

mod audit;
mod campaign;
mod geom;
mod panda;
mod trajectory;

pub use audit::{audit, random_obstacles_near, AuditVerdict};
pub use campaign::{make_case, CampaignConfig, Case};
pub use geom::{obb_from_quaternion, obb_overlap, Obb};
pub use panda::{panda_flange_position, panda_limits, panda_link_obbs, Limits, LINK_NAMES};
pub use trajectory::{random_trajectory, Trajectory, TrajectoryConfig};
