//! The Panda can pick-and-place world among clutter (robosuite's PickPlaceCan with 3-6 clutter
//! boxes), simulated by MuJoCo 3.17 through `mujoco-rs` behind the cargo feature `mujoco`.
//!
//! Without the feature this crate holds the parts that need no simulator: the per-seed
//! [`layout`], the scene's MJCF text ([`mjcf`]), the joint impedance law ([`controller`]), the
//! ground-truth monitor's rules ([`monitor`]) and the obstacle-box export format
//! ([`obstacles`]). With it, [`sim::World`] runs the scene.
//!
//! Set up once with `scripts/setup-mujoco.sh` (MuJoCo's library from the PyPI wheel
//! `mujoco==3.17.0`, robosuite's Panda, gripper, mount and bins from the wheel
//! `robosuite==1.5.2`, both into the ignored `.deps/`), then
//! `MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo test --release -p rail-mujoco --features mujoco`.

pub mod controller;
#[cfg(feature = "mujoco")]
pub mod demo;
pub mod layout;
pub mod mjcf;
pub mod monitor;
pub mod obstacles;
pub mod picture;
pub mod point_maze;
#[cfg(feature = "mujoco")]
pub mod script;
#[cfg(feature = "mujoco")]
pub mod sim;
#[cfg(feature = "mujoco")]
pub mod tracking;

pub use layout::{ClutterBox, Layout};
pub use monitor::{GeomClass, Monitor, Phase, Violation};
pub use obstacles::ObstacleBox;

/// Errors of this crate; each names what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum MujocoError {
    #[error("assets: {0}")]
    Assets(String),
    #[error("layout: {0}")]
    Layout(String),
    #[error("MuJoCo: {0}")]
    Simulator(String),
    #[error("{field}: {message}")]
    Input { field: String, message: String },
}
