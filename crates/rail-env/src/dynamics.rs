//! The point-mass dynamics of D4RL maze2d, stepped as MuJoCo does.

use serde::{Deserialize, Serialize};

/// Physical constants of the maze2d ball (`point.xml`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointMassParams {
    /// Ball radius (m).
    pub radius: f64,
    /// Ball mass (kg): a sphere of radius 0.1 at density 1000, `4/3 pi 0.1^3 * 1000`.
    pub mass: f64,
    /// Joint damping (N s/m).
    pub damping: f64,
    /// Actuator gear (N per unit control).
    pub gear: f64,
    /// Time step (s).
    pub dt: f64,
    /// Per-axis velocity clip applied before each step (m/s), as maze2d's `step` does.
    pub v_clip: f64,
}

impl Default for PointMassParams {
    fn default() -> Self {
        Self {
            radius: 0.1,
            mass: 4.18879,
            damping: 1.0,
            gear: 100.0,
            dt: 0.01,
            v_clip: 5.0,
        }
    }
}

/// Control bound per axis: the actuators' `ctrlrange` is `[-1, 1]`.
pub const CTRL_LIMIT: f64 = 1.0;

/// One step of `state = [x, y, vx, vy]` under control `u`: clip `u` to `[-1, 1]` and the
/// velocity to `[-v_clip, v_clip]` per axis, then MuJoCo's implicit-damping Euler step
/// `v' = (v + dt gear u / m) / (1 + dt damping / m)`, `x' = x + dt v'`.
/// Walls are not modelled: contact is the [`Monitor`](crate::Monitor)'s business.
pub fn step(params: &PointMassParams, state: [f64; 4], u: [f64; 2]) -> [f64; 4] {
    let PointMassParams {
        mass,
        damping,
        gear,
        dt,
        v_clip,
        ..
    } = *params;
    let mut next = [0.0; 4];
    for k in 0..2 {
        let u = u[k].clamp(-CTRL_LIMIT, CTRL_LIMIT);
        let v = state[2 + k].clamp(-v_clip, v_clip);
        let v_next = (v + dt * gear * u / mass) / (1.0 + dt * damping / mass);
        next[k] = state[k] + dt * v_next;
        next[2 + k] = v_next;
    }
    next
}
