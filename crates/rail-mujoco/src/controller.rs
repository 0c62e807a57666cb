//! Joint impedance control: the policy gives desired joint positions at 20 Hz; at each 500 Hz
//! physics step the controller tracks the straight line from the previous target to the new
//! one (reached at the end of the 50 ms), with the line's velocity as feed-forward, and adds
//! the simulator's bias forces (gravity, Coriolis, centrifugal: MuJoCo's `qfrc_bias`):
//! `tau = Kp (q_des - q) + Kd (qd_des - qd) + qfrc_bias`, clipped to the actuators' range.

use serde::Serialize;

/// Control rate of the policy.
pub const CONTROL_HZ: f64 = 20.0;
/// Physics steps per control step (500 Hz / 20 Hz).
pub const SUBSTEPS: usize = 25;
/// Control period.
pub const CONTROL_DT: f64 = 1.0 / CONTROL_HZ;

/// Proportional and derivative gains per joint (N m / rad, N m s / rad).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Gains {
    pub kp: [f64; 7],
    pub kd: [f64; 7],
}

impl Default for Gains {
    /// Gains chosen for robosuite's Panda inertias (links of 0.5-3 kg with 0.05-0.3 kg m^2
    /// inertia): roughly critically damped, bandwidth 10-25 rad/s.
    fn default() -> Gains {
        Gains {
            kp: [400.0, 400.0, 400.0, 400.0, 250.0, 150.0, 60.0],
            kd: [40.0, 40.0, 40.0, 40.0, 25.0, 15.0, 6.0],
        }
    }
}

/// Torque limits of robosuite's Panda motors (their `ctrlrange`).
pub const TAU_MAX: [f64; 7] = [80.0, 80.0, 80.0, 80.0, 80.0, 12.0, 12.0];

/// The desired joint position and velocity at physics sub-step `k` (1..=SUBSTEPS) of a control
/// step going from `prev` to `next`.
pub fn interpolate(prev: &[f64; 7], next: &[f64; 7], k: usize) -> ([f64; 7], [f64; 7]) {
    let s = k as f64 / SUBSTEPS as f64;
    let mut q = [0.0; 7];
    let mut qd = [0.0; 7];
    for j in 0..7 {
        q[j] = prev[j] + s * (next[j] - prev[j]);
        qd[j] = (next[j] - prev[j]) / CONTROL_DT;
    }
    (q, qd)
}

/// The torque command for one physics step.
pub fn torque(g: &Gains, q: &[f64], qd: &[f64], q_des: &[f64; 7], qd_des: &[f64; 7], bias: &[f64]) -> [f64; 7] {
    let mut tau = [0.0; 7];
    for j in 0..7 {
        let t = g.kp[j] * (q_des[j] - q[j]) + g.kd[j] * (qd_des[j] - qd[j]) + bias[j];
        tau[j] = t.clamp(-TAU_MAX[j], TAU_MAX[j]);
    }
    tau
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_ends_on_the_target_with_the_line_velocity() {
        let a = [0.0; 7];
        let b = [0.05, -0.1, 0.0, 0.2, 0.0, 0.0, 1.0];
        let (q, qd) = interpolate(&a, &b, SUBSTEPS);
        assert_eq!(q, b);
        assert!((qd[1] + 2.0).abs() < 1e-12 && (qd[6] - 20.0).abs() < 1e-12);
        let (q, _) = interpolate(&a, &b, 5);
        assert!((q[3] - 0.04).abs() < 1e-12);
    }

    #[test]
    fn torque_is_pd_plus_bias_and_clipped() {
        let g = Gains::default();
        let t = torque(&g, &[0.0; 7], &[0.0; 7], &[0.01; 7], &[0.0; 7], &[1.0; 7]);
        for j in 0..7 {
            assert!((t[j] - (g.kp[j] * 0.01 + 1.0)).abs() < 1e-12);
        }
        let t = torque(&g, &[0.0; 7], &[0.0; 7], &[10.0; 7], &[0.0; 7], &[0.0; 7]);
        assert_eq!(t, TAU_MAX);
    }
}
