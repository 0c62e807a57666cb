//! The library behind the `rail` binary: command implementations that tests can call.

pub mod audit_run;
pub mod bench;
pub mod cli;
pub mod commands;
pub mod data;
pub mod input;
pub mod limits;
/// The maze task lives in its own crate; re-exported under its old path.
pub use rail_maze as maze;
pub mod arm_cmd;
pub mod output;
pub mod pickplace;
pub mod plan_cmd;
pub mod plot;
pub mod progress;
pub mod train;
pub mod train_act;
pub mod train_guided;
pub mod verify_cmd;
