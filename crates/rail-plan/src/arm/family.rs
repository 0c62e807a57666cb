//! The ARMTD trajectory family (Holmes et al. 2020, Sec. IV-A; paper Sec. IV-B).
//!
//! From the state `(q0, qd0)`, joint `j` accelerates at the constant `k_j` on `[0, t_p]`
//! (the planning phase, `t_p = plan_steps dt`), then decelerates at the constant
//! `-(qd0_j + k_j t_p) / t_b` to rest at `t_f = t_p + t_b` (`t_b = brake_steps dt`), and stays
//! there. Every member ends at rest. At any time the position is affine in `k`:
//! `q_j(t; k) = a_j(t) + b_j(t) k_j` with `b_j(t) >= 0` nondecreasing, which is what makes the
//! reachable sets sliceable in `k` and the joint limits a box on `k`.

use super::PlanError;
use rail_robot::{HeadPlan, JointLimits, RobotError, RobotModel};

/// Longest fastest stop built, in steps (100 s at the policy's 20 Hz).
pub const MAX_STOP_STEPS: usize = 2000;

/// The family for one robot and one knot spacing.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmFamily {
    /// Knot spacing of the plan (the policy's dt).
    pub dt: f64,
    /// Steps of the planning phase: `t_p = plan_steps dt`.
    pub plan_steps: usize,
    /// Steps of the braking phase: `t_b = brake_steps dt`.
    pub brake_steps: usize,
    /// Per-joint acceleration bound: `|k_j|` and the braking deceleration stay within it, and
    /// plans carry it as their `accel_bound` (the tracking assumption the verifier uses).
    pub accel_bound: Vec<f64>,
}

impl ArmFamily {
    pub fn new(dt: f64, plan_steps: usize, brake_steps: usize, accel_bound: Vec<f64>) -> Result<Self, PlanError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PlanError::new("dt", format!("must be a finite number > 0, got {dt}")));
        }
        if plan_steps == 0 {
            return Err(PlanError::new("plan_steps", "must be >= 1"));
        }
        if brake_steps == 0 {
            return Err(PlanError::new("brake_steps", "must be >= 1"));
        }
        if let Some(j) = accel_bound.iter().position(|a| !(a.is_finite() && *a > 0.0)) {
            return Err(PlanError::new(
                format!("accel_bound[{j}]"),
                "must be a finite number > 0",
            ));
        }
        Ok(ArmFamily {
            dt,
            plan_steps,
            brake_steps,
            accel_bound,
        })
    }

    /// The family for `robot`: `accel_bound` defaults to the robot's acceleration limits, and
    /// the braking phase is the shortest whole number of steps in which every joint can stop
    /// from its velocity limit (`t_b >= qd_max_j / a_j`), so every admissible velocity at
    /// `t_p` can be braked within the bound.
    pub fn for_robot(
        robot: &RobotModel,
        dt: f64,
        plan_steps: usize,
        accel_bound: Option<Vec<f64>>,
    ) -> Result<Self, PlanError> {
        let a = match (accel_bound, &robot.limits.qdd_max) {
            (Some(a), _) => a,
            (None, Some(a)) => a.clone(),
            (None, None) => {
                return Err(PlanError::new(
                    "accel_bound",
                    format!("required: robot \"{}\" has no acceleration limits", robot.name),
                ))
            }
        };
        if a.len() != robot.n_joints {
            return Err(PlanError::new(
                "accel_bound",
                format!("expected {} values, got {}", robot.n_joints, a.len()),
            ));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PlanError::new("dt", format!("must be a finite number > 0, got {dt}")));
        }
        let t_b = (0..robot.n_joints)
            .map(|j| robot.limits.qd_max[j] / a[j])
            .fold(0.0f64, f64::max);
        let brake_steps = ((t_b / dt) * (1.0 + 1e-12)).ceil().max(1.0) as usize;
        Self::new(dt, plan_steps, brake_steps, a)
    }

    pub fn n_joints(&self) -> usize {
        self.accel_bound.len()
    }
    pub fn t_p(&self) -> f64 {
        self.plan_steps as f64 * self.dt
    }
    pub fn t_b(&self) -> f64 {
        self.brake_steps as f64 * self.dt
    }
    pub fn t_f(&self) -> f64 {
        self.t_p() + self.t_b()
    }
    /// Knots of a plan: `plan_steps + brake_steps + 1`.
    pub fn n_knots(&self) -> usize {
        self.plan_steps + self.brake_steps + 1
    }

    /// `(a, b)` with `q(t; k) = a + b k` for one joint from `(q0, qd0)`.
    #[inline]
    pub fn coeffs(&self, q0: f64, qd0: f64, t: f64) -> (f64, f64) {
        let (tp, tb) = (self.t_p(), self.t_b());
        if t <= tp {
            (q0 + qd0 * t, 0.5 * t * t)
        } else {
            // After t_p: q_p + v_p phi(s), phi(s) = s - s^2 / (2 t_b), s = t - t_p (<= t_b).
            let s = (t - tp).min(tb);
            let phi = s - s * s / (2.0 * tb);
            (q0 + qd0 * (tp + phi), 0.5 * tp * tp + tp * phi)
        }
    }

    #[inline]
    pub fn position(&self, q0: f64, qd0: f64, k: f64, t: f64) -> f64 {
        let (a, b) = self.coeffs(q0, qd0, t);
        a + b * k
    }

    #[inline]
    pub fn velocity(&self, qd0: f64, k: f64, t: f64) -> f64 {
        let (tp, tb) = (self.t_p(), self.t_b());
        if t <= tp {
            qd0 + k * t
        } else {
            let s = (t - tp).min(tb);
            (qd0 + k * tp) * (1.0 - s / tb)
        }
    }

    /// The braking-only member: every joint stops at `t_p` (`k_j = -qd0_j / t_p`), clamped to
    /// the acceleration bound.
    pub fn braking_k(&self, qd0: &[f64]) -> Vec<f64> {
        let tp = self.t_p();
        qd0.iter()
            .zip(&self.accel_bound)
            .map(|(&v, &a)| (-v / tp).clamp(-a, a))
            .collect()
    }

    /// The fastest stop (ARMTD's fail-safe braking manoeuvre, outside the family): every joint
    /// decelerates at the constant `qd0_j / t_s` to rest at the same knot `t_s = n_s dt`, the
    /// shortest whole number of steps with `|qd0_j| / t_s <= a_j` for all `j`. Returns the knots
    /// (ending at rest; two knots at rest when already at rest) and the decelerations.
    /// An error where the knots overflow (a speed of 1e300 rad/s).
    pub fn fastest_stop(&self, q0: &[f64], qd0: &[f64]) -> Result<(HeadPlan, Vec<f64>), RobotError> {
        let t_s = qd0
            .iter()
            .zip(&self.accel_bound)
            .map(|(v, a)| v.abs() / a)
            .fold(0.0f64, f64::max);
        let n_s = ((t_s / self.dt) * (1.0 + 1e-12)).ceil().max(1.0);
        // A stop this long is far outside any velocity limit: refuse it rather than allocate it.
        if n_s.is_nan() || n_s > MAX_STOP_STEPS as f64 {
            return Err(RobotError::invalid(
                "qd",
                format!("the fastest stop would take more than {MAX_STOP_STEPS} steps"),
            ));
        }
        let n_s = n_s as usize;
        let ts = n_s as f64 * self.dt;
        let acc: Vec<f64> = qd0.iter().map(|v| -v / ts).collect();
        let mut q = vec![q0.to_vec()];
        let mut qd = vec![qd0.to_vec()];
        for i in 1..=n_s {
            let t = i as f64 * self.dt;
            q.push(
                (0..q0.len())
                    .map(|j| q0[j] + qd0[j] * t + 0.5 * acc[j] * t * t)
                    .collect(),
            );
            qd.push(if i == n_s {
                vec![0.0; q0.len()]
            } else {
                (0..q0.len()).map(|j| qd0[j] + acc[j] * t).collect()
            });
        }
        Ok((HeadPlan::new(self.dt, q, qd, self.accel_bound.clone())?, acc))
    }

    /// The member `k` sampled at the knots `i dt`, `i = 0..n_knots`, in the verifier's format.
    /// The first knot is `(q0, qd0)`, the last one is at rest; an error where a knot overflows.
    pub fn plan(&self, q0: &[f64], qd0: &[f64], k: &[f64]) -> Result<HeadPlan, RobotError> {
        let n = self.n_knots();
        let mut q = Vec::with_capacity(n);
        let mut qd = Vec::with_capacity(n);
        for i in 0..n {
            let t = i as f64 * self.dt;
            q.push(
                (0..q0.len())
                    .map(|j| self.position(q0[j], qd0[j], k[j], t))
                    .collect::<Vec<_>>(),
            );
            qd.push(if i + 1 == n {
                vec![0.0; q0.len()]
            } else {
                (0..q0.len()).map(|j| self.velocity(qd0[j], k[j], t)).collect()
            });
        }
        q[0] = q0.to_vec();
        qd[0] = qd0.to_vec();
        HeadPlan::new(self.dt, q, qd, self.accel_bound.clone())
    }

    /// Lowest and highest position of joint `j` over `[0, t_f]` for `k`: the extremes are
    /// at `0`, `t_p`, `t_f` or at the turning point `-qd0 / k` of the planning phase (the
    /// braking phase is monotone).
    pub fn position_range(&self, q0: f64, qd0: f64, k: f64) -> (f64, f64) {
        let tp = self.t_p();
        let mut lo = q0;
        let mut hi = q0;
        let mut see = |t: f64| {
            let x = self.position(q0, qd0, k, t);
            lo = lo.min(x);
            hi = hi.max(x);
        };
        see(tp);
        see(self.t_f());
        if k != 0.0 {
            let ts = -qd0 / k;
            if ts > 0.0 && ts < tp {
                see(ts);
            }
        }
        (lo, hi)
    }

    /// The box of `k` whose members keep every joint within its limits over the whole
    /// trajectory, by a margin that covers what the verifier adds between knots
    /// (`a dt^2 / 4` in position, `a dt` in velocity), with `|k_j| <= a_j` and the braking
    /// deceleration within `a_j`. `None` when some joint has no such `k`.
    ///
    /// Velocity: linear in time on each phase, so its extremes are `qd0` and `qd0 + k t_p`.
    /// Position: `b(t) >= 0`, so the highest and the lowest position over time are both
    /// nondecreasing in `k`, and each limit is one bound on `k`, found by bisection.
    pub fn limit_box(&self, q0: &[f64], qd0: &[f64], limits: &JointLimits) -> Option<Vec<(f64, f64)>> {
        let (tp, tb, dt) = (self.t_p(), self.t_b(), self.dt);
        let mut out = Vec::with_capacity(q0.len());
        for j in 0..q0.len() {
            let a = self.accel_bound[j];
            let vlim = (limits.qd_max[j] - a * dt).min(a * tb);
            let mut lo = (-a).max((-vlim - qd0[j]) / tp);
            let mut hi = a.min((vlim - qd0[j]) / tp);
            if lo > hi {
                return None;
            }
            let margin = 0.25 * a * dt * dt + 1e-9;
            let (qmin, qmax) = (limits.q_min[j] + margin, limits.q_max[j] - margin);
            let range = |k: f64| self.position_range(q0[j], qd0[j], k);
            // Highest position <= qmax: an upper bound on k.
            if range(lo).1 > qmax {
                return None;
            }
            if range(hi).1 > qmax {
                let (mut l, mut h) = (lo, hi);
                for _ in 0..60 {
                    let m = 0.5 * (l + h);
                    if range(m).1 > qmax {
                        h = m
                    } else {
                        l = m
                    }
                }
                hi = l;
            }
            // Lowest position >= qmin: a lower bound on k.
            if range(hi).0 < qmin {
                return None;
            }
            if range(lo).0 < qmin {
                let (mut l, mut h) = (lo, hi);
                for _ in 0..60 {
                    let m = 0.5 * (l + h);
                    if range(m).0 < qmin {
                        l = m
                    } else {
                        h = m
                    }
                }
                lo = h;
            }
            out.push((lo, hi));
        }
        Some(out)
    }
}
