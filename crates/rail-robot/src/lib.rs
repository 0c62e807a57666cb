//! # rail-robot
//!
//! Robots as kinematic trees with box link volumes (built-in Panda, or URDF), forward
//! kinematics, and the continuous-time verification of a head plan (paper Sec. V, Thm. 3,
//! Cor. 4): sound joint bounds between knots under an acceleration bound, forward occupancy
//! of every link as polynomial zonotopes, exact tests against oriented-box obstacles, and
//! joint position/velocity limit checks.

pub mod bounds;
pub mod cull;
pub mod error;
pub mod fk;
pub mod model;
pub mod occupancy;
pub mod panda;
pub mod scene;
pub mod urdf;
pub mod verify;

pub use error::RobotError;
pub use model::{Joint, JointLimits, Link, LinkBox, Pose, RobotModel};
pub use occupancy::{forward_occupancy, forward_occupancy_of, OccupancyConfig};
pub use panda::panda;
pub use scene::{PlanSpec, SceneSpec};
pub use verify::{Conflict, HeadPlan, HeadPlanVerifier, LimitViolation, Scene, Verdict, VerifierConfig, ViolationKind};
