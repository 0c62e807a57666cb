//! The library behind the `rail` binary: command implementations that tests can call.

pub mod audit_run;
pub mod bench;
pub mod data;
pub mod input;
pub mod limits;
pub mod maze;
pub mod output;
pub mod plot;
pub mod train;
pub mod train_act;
pub mod train_guided;
pub mod verify_cmd;
pub mod plan_cmd;
pub mod arm_cmd;
