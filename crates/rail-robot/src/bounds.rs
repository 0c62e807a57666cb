//! Sound joint position and velocity bounds between two knots under the tracking assumption
//! `|qdd| <= a` (paper Sec. V, "the standard kinematic equation", tightened by using both
//! knots).
//!
//! On a knot interval `[0, T]` with `(q0, v0)` at 0 and `(q1, v1)` at `T`, every admissible
//! velocity satisfies `vmin(s) <= qd(s) <= vmax(s)` with
//! `vmax(s) = min(v0 + a s, v1 + a (T - s))`, `vmin(s) = max(v0 - a s, v1 - a (T - s))`.
//! Integrating from either knot bounds the position:
//! `q(t) <= min(q0 + int_0^t vmax, q1 - int_t^T vmin)` and
//! `q(t) >= max(q0 + int_0^t vmin, q1 - int_t^T vmax)`.
//! Over a sub-interval `[ta, tb]` the maximum of each integral is at an end or where its
//! integrand changes sign from + to -, which is found in closed form.

use rail_sets::rounding::EPS;
use rail_sets::Interval;

/// One knot interval of one joint.
#[derive(Clone, Copy, Debug)]
pub struct KnotInterval {
    pub q0: f64,
    pub v0: f64,
    pub q1: f64,
    pub v1: f64,
    pub duration: f64,
    pub accel: f64,
}

/// A piecewise-linear function `f(s) = a1 + b1 s` for `s <= sb`, `a2 + b2 s` after.
#[derive(Clone, Copy, Debug)]
struct Kinked {
    a1: f64,
    b1: f64,
    a2: f64,
    b2: f64,
    sb: f64,
}

impl Kinked {
    fn at(&self, s: f64) -> f64 {
        if s <= self.sb {
            self.a1 + self.b1 * s
        } else {
            self.a2 + self.b2 * s
        }
    }
    /// `int_0^t f`.
    fn integral(&self, t: f64) -> f64 {
        let lin = |a: f64, b: f64, s0: f64, s1: f64| a * (s1 - s0) + 0.5 * b * (s1 * s1 - s0 * s0);
        if t <= self.sb {
            lin(self.a1, self.b1, 0.0, t)
        } else {
            lin(self.a1, self.b1, 0.0, self.sb) + lin(self.a2, self.b2, self.sb, t)
        }
    }
    /// The zero of each piece of `f` where `f` has slope sign `slope_sign`, if it lies on that
    /// piece (NaN otherwise, which no window comparison admits). Fixed by the knots, so
    /// [`PreparedKnot`] finds them once per knot interval, not once per window.
    fn piece_zeros(&self, slope_sign: f64) -> [f64; 2] {
        [
            (self.a1, self.b1, f64::NEG_INFINITY, self.sb),
            (self.a2, self.b2, self.sb, f64::INFINITY),
        ]
        .map(|(a, b, lo, hi)| {
            if b * slope_sign > 0.0 {
                let z = -a / b;
                if z >= lo && z <= hi {
                    return z;
                }
            }
            f64::NAN
        })
    }
}

/// Candidate times of an extremum: the window's ends and at most one zero per piece (on the
/// stack: this runs for every joint of every window).
struct Candidates {
    t: [f64; 4],
    n: usize,
}

impl Candidates {
    fn ends(ta: f64, tb: f64) -> Self {
        Candidates {
            t: [ta, tb, 0.0, 0.0],
            n: 2,
        }
    }
    /// The window's ends and the zeros inside `(ta, tb)`.
    fn with_zeros(ta: f64, tb: f64, zeros: &[f64; 2]) -> Self {
        let mut c = Self::ends(ta, tb);
        for &z in zeros {
            if z > ta && z < tb {
                c.t[c.n] = z;
                c.n += 1;
            }
        }
        c
    }
    fn as_slice(&self) -> &[f64] {
        &self.t[..self.n]
    }
}

impl KnotInterval {
    fn vmax(&self) -> Kinked {
        let (a, t) = (self.accel, self.duration);
        let sb = ((self.v1 - self.v0 + a * t) / (2.0 * a)).max(0.0).min(t);
        Kinked {
            a1: self.v0,
            b1: a,
            a2: self.v1 + a * t,
            b2: -a,
            sb,
        }
    }
    fn vmin(&self) -> Kinked {
        let (a, t) = (self.accel, self.duration);
        let sb = ((self.v0 - self.v1 + a * t) / (2.0 * a)).max(0.0).min(t);
        Kinked {
            a1: self.v0,
            b1: -a,
            a2: self.v1 - a * t,
            b2: a,
            sb,
        }
    }

    /// Magnitude of the quantities involved, for the rounding slack.
    fn magnitude(&self) -> f64 {
        let t = self.duration;
        self.q0.abs() + self.q1.abs() + t * (self.v0.abs() + self.v1.abs()) + self.accel * t * t + 1.0
    }

    /// How far the knots are from being connectable under the acceleration bound (0 if they
    /// are): the velocity change beyond `a T`, or the displacement outside the reachable range.
    pub fn infeasibility(&self) -> f64 {
        let t = self.duration;
        let dv = ((self.v1 - self.v0).abs() - self.accel * t).max(0.0);
        let disp = self.q1 - self.q0;
        let lo = self.vmin().integral(t);
        let hi = self.vmax().integral(t);
        dv.max(lo - disp).max(disp - hi).max(0.0)
    }

    /// Is this knot pair connectable (up to a relative tolerance of 1e-9)? Knots whose
    /// arithmetic overflows are not (rule 5: nothing is certified on them).
    pub fn feasible(&self) -> bool {
        let m = self.magnitude();
        m.is_finite() && self.infeasibility() <= 1e-9 * m
    }

    /// Sound bounds of `q(t)` for `t in [ta, tb]` (times from the start of the interval).
    /// When the knots' magnitudes overflow binary64 nothing is known: the whole line (rule 5).
    pub fn position_bounds(&self, ta: f64, tb: f64) -> Interval {
        self.prepare().position_bounds(ta, tb)
    }

    /// Sound bounds of `qd(t)` for `t in [ta, tb]`.
    pub fn velocity_bounds(&self, ta: f64, tb: f64) -> Interval {
        self.prepare().velocity_bounds(ta, tb)
    }

    /// What the bounds of every window of this knot interval share: the velocity envelopes,
    /// their integrals over the interval, the zeros where extrema can be and the slacks.
    pub fn prepare(&self) -> PreparedKnot {
        let (vmax, vmin) = (self.vmax(), self.vmin());
        let t = self.duration;
        PreparedKnot {
            q0: self.q0,
            q1: self.q1,
            vmax,
            vmin,
            vmin_t: vmin.integral(t),
            vmax_t: vmax.integral(t),
            zeros: [
                vmax.piece_zeros(-1.0),
                vmin.piece_zeros(-1.0),
                vmin.piece_zeros(1.0),
                vmax.piece_zeros(1.0),
            ],
            finite: self.magnitude().is_finite(),
            q_slack: 64.0 * EPS * self.magnitude(),
            v_slack: 64.0 * EPS * (self.v0.abs() + self.v1.abs() + self.accel * self.duration + 1.0),
        }
    }
}

/// A knot interval ready for the bounds of many windows ([`KnotInterval::prepare`]); the
/// bounds are the same numbers, bit for bit, as [`KnotInterval`]'s own.
#[derive(Clone, Copy, Debug)]
pub struct PreparedKnot {
    q0: f64,
    q1: f64,
    vmax: Kinked,
    vmin: Kinked,
    vmin_t: f64,
    vmax_t: f64,
    /// Zeros of: vmax's decreasing piece, vmin's decreasing piece, vmin's increasing piece,
    /// vmax's increasing piece (NaN where a piece has none).
    zeros: [[f64; 2]; 4],
    finite: bool,
    q_slack: f64,
    v_slack: f64,
}

impl PreparedKnot {
    /// Sound bounds of `q(t)` for `t in [ta, tb]` ([`KnotInterval::position_bounds`]).
    pub fn position_bounds(&self, ta: f64, tb: f64) -> Interval {
        if !self.finite || !(ta <= tb) {
            return Interval::ENTIRE;
        }
        let (vmax, vmin) = (&self.vmax, &self.vmin);
        // Generic, not `&dyn Fn`: this runs for every joint of every window and sub-window,
        // and the four closures inline into it.
        fn eval_max(f: impl Fn(f64) -> f64, c: &Candidates) -> f64 {
            c.as_slice().iter().map(|&s| f(s)).fold(f64::NEG_INFINITY, f64::max)
        }
        fn eval_min(f: impl Fn(f64) -> f64, c: &Candidates) -> f64 {
            c.as_slice().iter().map(|&s| f(s)).fold(f64::INFINITY, f64::min)
        }
        let (vmin_t, vmax_t) = (self.vmin_t, self.vmax_t);
        let fwd_hi = |s: f64| self.q0 + vmax.integral(s);
        let bwd_hi = |s: f64| self.q1 - (vmin_t - vmin.integral(s));
        let fwd_lo = |s: f64| self.q0 + vmin.integral(s);
        let bwd_lo = |s: f64| self.q1 - (vmax_t - vmax.integral(s));
        // Maxima of fwd_hi where vmax goes + -> - (its decreasing piece), of bwd_hi where
        // vmin does; minima of fwd_lo where vmin goes - -> +, of bwd_lo where vmax does.
        let u1 = eval_max(fwd_hi, &Candidates::with_zeros(ta, tb, &self.zeros[0]));
        let u2 = eval_max(bwd_hi, &Candidates::with_zeros(ta, tb, &self.zeros[1]));
        let l1 = eval_min(fwd_lo, &Candidates::with_zeros(ta, tb, &self.zeros[2]));
        let l2 = eval_min(bwd_lo, &Candidates::with_zeros(ta, tb, &self.zeros[3]));
        let (hi, lo) = (u1.min(u2), l1.max(l2));
        // Nearly infeasible knots can cross the bounds by rounding: keep their hull.
        Interval::hull_of(lo, hi).inflate(self.q_slack)
    }

    /// Sound bounds of `qd(t)` for `t in [ta, tb]` ([`KnotInterval::velocity_bounds`]).
    pub fn velocity_bounds(&self, ta: f64, tb: f64) -> Interval {
        if !self.finite || !(ta <= tb) {
            return Interval::ENTIRE;
        }
        let (vmax, vmin) = (&self.vmax, &self.vmin);
        // max/min rather than clamp: clamp panics on NaN bounds.
        let hi = vmax.at(vmax.sb.max(ta).min(tb));
        let lo = vmin.at(vmin.sb.max(ta).min(tb));
        Interval::hull_of(lo, hi).inflate(self.v_slack)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A random admissible trajectory on [0, T]: piecewise-constant accelerations.
    fn traj() -> impl Strategy<Value = (f64, f64, f64, Vec<(f64, f64)>)> {
        (
            -3.0f64..3.0,
            -2.0f64..2.0,
            0.5f64..20.0,
            proptest::collection::vec((-1.0f64..=1.0, 0.01f64..1.0), 1..5),
            proptest::bool::ANY,
        )
            .prop_map(|(q0, v0, a, segs, bang)| {
                let segs = segs
                    .into_iter()
                    .map(|(u, w)| (if bang { u.signum() * a } else { u * a }, w))
                    .collect();
                (q0, v0, a, segs)
            })
    }

    fn state(q0: f64, v0: f64, segs: &[(f64, f64)], scale: f64, t: f64) -> (f64, f64) {
        let (mut q, mut v, mut s) = (q0, v0, 0.0);
        for &(acc, w) in segs {
            let d = w * scale;
            let dt = (t - s).clamp(0.0, d);
            q += v * dt + 0.5 * acc * dt * dt;
            v += acc * dt;
            s += d;
        }
        (q, v)
    }

    proptest! {
        #[test]
        fn bounds_contain_admissible_trajectories((q0, v0, a, segs) in traj(), dur in 0.01f64..0.5, ta in 0.0f64..=1.0, tb in 0.0f64..=1.0, probe in 0.0f64..=1.0) {
            let total: f64 = segs.iter().map(|s| s.1).sum();
            let scale = dur / total;
            let (q1, v1) = state(q0, v0, &segs, scale, dur);
            let k = KnotInterval { q0, v0, q1, v1, duration: dur, accel: a };
            prop_assert!(k.feasible(), "infeasibility {}", k.infeasibility());
            let (ta, tb) = (ta.min(tb) * dur, ta.max(tb) * dur);
            let t = ta + probe * (tb - ta);
            let (q, v) = state(q0, v0, &segs, scale, t);
            let pb = k.position_bounds(ta, tb);
            let vb = k.velocity_bounds(ta, tb);
            prop_assert!(pb.contains(q), "q {q} not in {pb:?}");
            prop_assert!(vb.contains(v), "v {v} not in {vb:?}");
        }
    }

    fn knots(q0: f64, v0: f64, q1: f64, v1: f64) -> KnotInterval {
        KnotInterval {
            q0,
            v0,
            q1,
            v1,
            duration: 0.1,
            accel: 10.0,
        }
    }

    #[test]
    fn infeasible_knots_are_detected() {
        // Velocity jump larger than a T.
        let k = knots(0.0, 0.0, 0.0, 2.0);
        assert!(!k.feasible());
        // Displacement too large for the velocities.
        let k = knots(0.0, 0.0, 1.0, 0.0);
        assert!(!k.feasible());
        let k = knots(0.0, 1.0, 0.1, 1.0);
        assert!(k.feasible());
        let b = k.position_bounds(0.0, 0.1);
        assert!(b.contains(0.0) && b.contains(0.1));
    }

    #[test]
    fn both_knots_tighten_the_paper_bound() {
        // Constant velocity 1 over 0.1 s with a = 10: the forward-only bound at the end is
        // 0.1 +- 0.05; using the end knot pins q(T) to 0.1.
        let k = knots(0.0, 1.0, 0.1, 1.0);
        let b = k.position_bounds(0.1, 0.1);
        assert!(b.width() < 1e-12, "{b:?}");
        let mid = k.position_bounds(0.05, 0.05);
        assert!(mid.width() <= 10.0 * 0.05 * 0.05 + 1e-12, "{mid:?}");
    }
}
