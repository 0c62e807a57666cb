//! # rail-arm
//!
//! RAIL on an arm (paper Sec. IV-B): the arm [`rail_filter::SafetyModel`] (state `(q, qd)`,
//! action = desired joint positions and velocities one `dt` later, perfect tracking within
//! the acceleration bound, head plans certified by rail-robot's verifier, backup plans from
//! the ARMTD planner of rail-plan), and a kinematic task to measure the loop: the Panda
//! reaching random goal configurations among random boxes, judged by a ground-truth monitor
//! built only on rail-audit (its own kinematics and exact box test, dense in time).

pub mod bench;
pub mod model;
pub mod monitor;
pub mod task;

pub use model::{ArmAction, ArmModel, ArmState};
pub use monitor::Monitor;
pub use task::{
    evaluate, evaluate_realtime, run_episode, run_episode_realtime, ArmPolicyKind, ArmReport, ArmTaskConfig,
    EpisodeRecord, FilterKind, RealtimeSummary, TaskScene,
};
