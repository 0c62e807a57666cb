//! Joint impedance control: the policy gives desired joint positions at 20 Hz; at each 500 Hz
//! physics step the controller tracks a cubic (Hermite) from the previous target to the new one
//! (reached at the end of the 50 ms) that starts with the previous segment's end velocity and
//! ends with the velocity of the straight line between the two targets (continuous desired
//! velocity: a linear ramp would jump in velocity at every target), and computes the torque
//! with the cubic's velocity and acceleration as feed-forward, the simulator's joint-space
//! inertia (MuJoCo's `qM`, armature included) and bias forces (gravity, Coriolis, centrifugal:
//! `qfrc_bias`):
//! `tau = M(q) qdd_des + Kp (q_des - q) + Kd (qd_des - qd) + qfrc_bias`, clipped to the
//! actuators' range.
//!
//! Why the inertia term: without it the PD error is what accelerates the arm, so the lag grows
//! in proportion to the demanded acceleration (measured: 8.3 mm at the hand at 0.1 of the
//! Panda's acceleration limits, 48 mm at 0.5), and the arm filter could only certify slow
//! plans. With it the PD terms only correct model error and contact.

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

/// The desired joint position and velocity at physics sub-step `k` (1..=SUBSTEPS) of a control
/// step from `prev` (left with velocity `v_prev`) to `next`, on the cubic Hermite whose end
/// velocity is the line's `(next - prev) / CONTROL_DT`; returns that end velocity too.
pub fn hermite(prev: &[f64; 7], v_prev: &[f64; 7], next: &[f64; 7], k: usize) -> ([f64; 7], [f64; 7], [f64; 7]) {
    let t = CONTROL_DT;
    let s = k as f64 / SUBSTEPS as f64;
    let (s2, s3) = (s * s, s * s * s);
    let (h00, h10, h01, h11) = (
        2.0 * s3 - 3.0 * s2 + 1.0,
        s3 - 2.0 * s2 + s,
        -2.0 * s3 + 3.0 * s2,
        s3 - s2,
    );
    let (d00, d10, d01, d11) = (
        6.0 * s2 - 6.0 * s,
        3.0 * s2 - 4.0 * s + 1.0,
        -6.0 * s2 + 6.0 * s,
        3.0 * s2 - 2.0 * s,
    );
    let mut q = [0.0; 7];
    let mut qd = [0.0; 7];
    let mut v1 = [0.0; 7];
    for j in 0..7 {
        v1[j] = (next[j] - prev[j]) / t;
        q[j] = h00 * prev[j] + h10 * t * v_prev[j] + h01 * next[j] + h11 * t * v1[j];
        qd[j] = (d00 * prev[j] + d10 * t * v_prev[j] + d01 * next[j] + d11 * t * v1[j]) / t;
    }
    (q, qd, v1)
}

/// The desired joint acceleration at (fractional) physics sub-step `k` (0..=SUBSTEPS) on the
/// cubic of [`hermite`]: its second derivative, linear in time.
pub fn hermite_acc(prev: &[f64; 7], v_prev: &[f64; 7], next: &[f64; 7], k: f64) -> [f64; 7] {
    let t = CONTROL_DT;
    let s = k / SUBSTEPS as f64;
    // Second derivatives of the Hermite basis in s, divided by T^2 below.
    let (a00, a10, a01, a11) = (12.0 * s - 6.0, 6.0 * s - 4.0, -12.0 * s + 6.0, 6.0 * s - 2.0);
    std::array::from_fn(|j| {
        let v1 = (next[j] - prev[j]) / t;
        (a00 * prev[j] + a10 * t * v_prev[j] + a01 * next[j] + a11 * t * v1) / (t * t)
    })
}

/// The torque command for one physics step; `inertia_acc` is `M(q) qdd_des` on the arm's
/// joints (zeros: no acceleration feed-forward).
pub fn torque(
    g: &Gains,
    q: &[f64],
    qd: &[f64],
    q_des: &[f64; 7],
    qd_des: &[f64; 7],
    inertia_acc: &[f64; 7],
    bias: &[f64],
) -> [f64; 7] {
    let mut tau = [0.0; 7];
    for j in 0..7 {
        let t = inertia_acc[j] + g.kp[j] * (q_des[j] - q[j]) + g.kd[j] * (qd_des[j] - qd[j]) + bias[j];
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
    fn hermite_hits_the_targets_with_continuous_velocity() {
        let a = [0.0; 7];
        let b = [0.05, -0.1, 0.0, 0.2, 0.0, 0.0, 1.0];
        let v0 = [0.3; 7];
        let (q0, qd0, _) = hermite(&a, &v0, &b, 0);
        assert_eq!(q0, a);
        for v in qd0 {
            assert!((v - 0.3).abs() < 1e-12, "starts with the previous velocity");
        }
        let (q, qd, v1) = hermite(&a, &v0, &b, SUBSTEPS);
        for j in 0..7 {
            assert!((q[j] - b[j]).abs() < 1e-15, "ends on the target");
            assert!((qd[j] - v1[j]).abs() < 1e-12 && (v1[j] - b[j] / CONTROL_DT).abs() < 1e-12);
        }
        // From rest along a line at constant speed, the cubic is the line itself once v_prev
        // equals the line's velocity.
        let v = std::array::from_fn(|j| b[j] / CONTROL_DT);
        let (l, _) = interpolate(&a, &b, 10);
        let (h, _, _) = hermite(&a, &v, &b, 10);
        for j in 0..7 {
            assert!((l[j] - h[j]).abs() < 1e-12);
        }
    }

    #[test]
    fn hermite_acc_is_the_second_difference_of_the_cubic() {
        let a = [0.0, 0.1, -0.2, 0.3, 0.0, 0.05, 1.0];
        let b = [0.05, -0.1, 0.0, 0.2, 0.0, 0.0, 1.0];
        let v0 = [0.3, -0.2, 0.0, 1.0, 0.5, 0.0, -0.4];
        let h = CONTROL_DT / SUBSTEPS as f64;
        for k in 1..SUBSTEPS {
            let (q_m, _, _) = hermite(&a, &v0, &b, k - 1);
            let (q_0, _, _) = hermite(&a, &v0, &b, k);
            let (q_p, _, _) = hermite(&a, &v0, &b, k + 1);
            let acc = hermite_acc(&a, &v0, &b, k as f64);
            for j in 0..7 {
                let fd = (q_p[j] - 2.0 * q_0[j] + q_m[j]) / (h * h);
                // The cubic's second difference equals its second derivative at the middle.
                assert!(
                    (fd - acc[j]).abs() < 1e-6 * (1.0 + acc[j].abs()),
                    "k {k} j {j}: {fd} vs {}",
                    acc[j]
                );
            }
        }
    }

    #[test]
    fn torque_is_pd_plus_bias_and_clipped() {
        let g = Gains::default();
        let t = torque(&g, &[0.0; 7], &[0.0; 7], &[0.01; 7], &[0.0; 7], &[0.5; 7], &[1.0; 7]);
        for (tj, kp) in t.iter().zip(g.kp) {
            assert!((tj - (kp * 0.01 + 1.5)).abs() < 1e-12);
        }
        let t = torque(&g, &[0.0; 7], &[0.0; 7], &[10.0; 7], &[0.0; 7], &[0.0; 7], &[0.0; 7]);
        assert_eq!(t, TAU_MAX);
    }
}
