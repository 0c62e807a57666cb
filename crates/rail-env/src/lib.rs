//! # rail-env
//!
//! PointMaze (D4RL maze2d) for the RAIL experiments: the three maze layouts, the point-mass
//! dynamics stepped exactly as MuJoCo steps them, a runtime [`SafetySpec`] with an exact
//! ground-truth [`Monitor`], the D4RL waypoint demonstrator ([`WaypointExpert`]), a
//! demonstration generator, and the paper's metrics ([`summarize`]).
//!
//! ## Conventions
//! * Row index `i` of a layout is the world x axis, column index `j` the y axis, 1 m per
//!   cell. Cell `(i, j)` is centred at `(x, y) = (i, j)` (integer coordinates; no 0.2 offset
//!   as in some D4RL code paths), and a wall cell is the square `[i-0.5, i+0.5] x [j-0.5, j+0.5]`.
//! * Observations are `[x, y, vx, vy]`, goal-conditioned ones `[x, y, vx, vy, gx, gy]`;
//!   actions are forces `[fx, fy]` in `[-1, 1]^2`.
//! * Walls stop the ball by default ([`Walls::Stop`], D4RL's frictionless contact made hard,
//!   checked against MuJoCo's model of the same layout); with [`Walls::Pass`] the ball passes
//!   through them, as in rail before 2026-12. Either way contact is judged by the
//!   [`Monitor`], and every transition that ends in contact (or over the speed limit) counts
//!   as unsafe, which is how the paper counts collision %. The filter's model is the free
//!   step: a certified motion keeps clear of the walls, where the two agree exactly.
//! * All randomness is drawn from the caller's [`rand::Rng`], so a seeded generator
//!   reproduces every episode and dataset.

pub mod demos;
pub mod dynamics;
pub mod env;
pub mod error;
pub mod expert;
pub mod layout;
pub mod metrics;
pub mod safety;
pub mod walls;

pub use demos::{for_each_demonstration, for_each_demonstration_with, generate_demonstrations, Episode};
pub use dynamics::{step, PointMassParams, CTRL_LIMIT};
pub use env::{random_start, PointMaze, StepOutcome};
pub use error::EnvError;
pub use expert::WaypointExpert;
pub use layout::{Cell, MazeLayout, WallBox};
pub use metrics::{summarize, EpisodeMetrics, Summary};
pub use safety::{default_safety_spec, paper_safety_spec, Monitor, SafetySpec, Violation};
pub use walls::{stop_at_walls, Walls};
