//! # rail-robot
//!
//! Robots as kinematic trees with box link volumes (built-in Panda, or URDF), forward
//! kinematics, and the continuous-time verification of a head plan (paper Sec. V, Thm. 3,
//! Cor. 4): sound joint bounds between knots under an acceleration bound, forward occupancy
//! of every link as polynomial zonotopes, exact tests against oriented-box obstacles, and
//! joint position/velocity limit checks.
//!
//! ```
//! use rail_robot::{HeadPlan, HeadPlanVerifier, SceneSpec, VerifierConfig};
//! // The Panda above a table, holding still for 0.2 s: certified.
//! let spec: SceneSpec = serde_json::from_str(
//!     r#"{"robot": "panda", "obstacles": [{"center": [0.5, 0, -0.05], "half_extents": [0.6, 0.6, 0.05]}]}"#,
//! ).unwrap();
//! let scene = spec.build(std::path::Path::new(".")).unwrap();
//! let q = vec![0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
//! let plan = HeadPlan::new(0.05, vec![q; 5], vec![vec![0.0; 7]; 5], vec![10.0; 7]).unwrap();
//! let verdict = HeadPlanVerifier::new(scene, VerifierConfig::default()).unwrap().verify(&plan);
//! assert!(verdict.safe);
//! ```

// Rounding rule 5: decisions are written as negated comparisons ("not certainly within")
// on purpose, so that a NaN, for which every comparison is false, lands on the safe side.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bounds;
pub mod cull;
pub mod error;
pub mod fk;
pub mod model;
pub mod occupancy;
pub mod panda;
pub mod robosuite_panda;
pub mod scene;
pub mod urdf;
pub mod verify;

pub use error::RobotError;
pub use model::{Joint, JointLimits, Link, LinkBox, Pose, RobotModel};
pub use occupancy::{forward_occupancy, forward_occupancy_of, OccupancyConfig};
pub use panda::panda;
pub use scene::{PlanSpec, SceneSpec};
pub use verify::{
    Conflict, HeadPlan, HeadPlanVerifier, LimitViolation, PlanParts, Scene, Verdict, VerifierConfig, ViolationKind,
};
