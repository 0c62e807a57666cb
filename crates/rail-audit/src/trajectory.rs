//! Piecewise-constant-acceleration joint trajectories and their random generation.

use crate::panda::Limits;
use rand::Rng;

/// Joint vector.
pub(crate) type Q = [f64; 7];

/// A joint trajectory with piecewise-constant accelerations, starting at `t = 0`.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// Initial joint positions.
    pub q0: [f64; 7],
    /// Initial joint velocities.
    pub qd0: [f64; 7],
    /// `(acceleration, duration)` of each segment, played back to back.
    pub segments: Vec<([f64; 7], f64)>,
}

/// Start time and state of one segment.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SegStart {
    pub t: f64,
    pub q: Q,
    pub qd: Q,
}

/// Closed-form state after holding `acc` for `tau` seconds from `(q, qd)`.
pub(crate) fn advance(q: &Q, qd: &Q, acc: &Q, tau: f64) -> (Q, Q) {
    (
        std::array::from_fn(|j| q[j] + qd[j] * tau + 0.5 * acc[j] * tau * tau),
        std::array::from_fn(|j| qd[j] + acc[j] * tau),
    )
}

impl Trajectory {
    /// Total duration: the sum of segment durations.
    pub fn duration(&self) -> f64 {
        self.segments.iter().map(|s| s.1).sum()
    }

    /// Start time and state of every segment, integrated exactly segment by
    /// segment so that the state is continuous across boundaries.
    pub(crate) fn seg_starts(&self) -> Vec<SegStart> {
        let mut cur = SegStart {
            t: 0.0,
            q: self.q0,
            qd: self.qd0,
        };
        self.segments
            .iter()
            .map(|(acc, dur)| {
                let start = cur;
                let (q, qd) = advance(&cur.q, &cur.qd, acc, *dur);
                cur = SegStart { t: cur.t + dur, q, qd };
                start
            })
            .collect()
    }

    /// State at `t` given precomputed [`Self::seg_starts`]; `t` is clamped to `[0, duration]`.
    pub(crate) fn state_with(&self, starts: &[SegStart], t: f64) -> (Q, Q) {
        if self.segments.is_empty() {
            return (self.q0, self.qd0);
        }
        // Last segment starting at or before t (the first one if t < 0).
        let k = starts.partition_point(|s| s.t <= t).saturating_sub(1);
        let (acc, dur) = &self.segments[k];
        let s = &starts[k];
        advance(&s.q, &s.qd, acc, (t - s.t).clamp(0.0, *dur))
    }

    /// Exact `(q, qd)` at time `t`, clamped to `[0, duration]`.
    pub fn state_at(&self, t: f64) -> ([f64; 7], [f64; 7]) {
        self.state_with(&self.seg_starts(), t)
    }

    /// Positions and velocities at `t = i * dt` for `i = 0..=n_steps`
    /// (times past the end are clamped to the final state).
    pub fn knots(&self, dt: f64, n_steps: usize) -> (Vec<[f64; 7]>, Vec<[f64; 7]>) {
        let starts = self.seg_starts();
        (0..=n_steps).map(|i| self.state_with(&starts, i as f64 * dt)).unzip()
    }
}

/// Parameters of [`random_trajectory`].
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryConfig {
    /// Number of knot intervals; the trajectory lasts `n_steps * dt`.
    pub n_steps: usize,
    /// Knot spacing (s), positive.
    pub dt: f64,
    /// Per-joint acceleration bound; every segment satisfies `|acc| <= accel_bound`.
    pub accel_bound: [f64; 7],
    /// Acceleration switches strictly inside each knot interval (at least 1).
    pub switches_per_step: usize,
    /// Probability that a segment is bang-bang (every joint at `+-accel_bound` exactly).
    pub bang_bang_prob: f64,
    /// Initial speeds are uniform in `[-speed_scale * qd_max, speed_scale * qd_max]`.
    pub speed_scale: f64,
}

/// Fraction of each joint's range kept clear at both ends when drawing `q0`.
const Q0_MARGIN: f64 = 0.05;

/// Draws a random trajectory lasting `cfg.n_steps * cfg.dt`.
///
/// Each knot interval `[i dt, (i+1) dt)` receives `switches_per_step` switch
/// times drawn uniformly inside it, and segments run between consecutive
/// switches (the first from 0, the last to the end). Switches are placed off
/// the knots on purpose: a verifier that only reasons about the knots must
/// still cover every acceleration profile within the bound. Switch times are
/// absolute (`(i + u) * dt`) and durations are their differences, so the
/// accumulated time stays on the knot grid up to rounding instead of drifting.
///
/// # Panics
/// If `dt` is not positive or `switches_per_step` is 0.
pub fn random_trajectory(rng: &mut impl Rng, cfg: &TrajectoryConfig, limits: &Limits) -> Trajectory {
    assert!(cfg.dt > 0.0, "dt must be positive");
    assert!(cfg.switches_per_step >= 1, "switches_per_step must be at least 1");
    let q0 = std::array::from_fn(|j| {
        let margin = Q0_MARGIN * (limits.q_max[j] - limits.q_min[j]);
        limits.q_min[j] + margin + rng.gen::<f64>() * (limits.q_max[j] - limits.q_min[j] - 2.0 * margin)
    });
    let qd0 = std::array::from_fn(|j| cfg.speed_scale * limits.qd_max[j] * symmetric_unit(rng));
    let bang_p = cfg.bang_bang_prob.clamp(0.0, 1.0);

    let mut switches = Vec::with_capacity(cfg.n_steps * cfg.switches_per_step + 1);
    for i in 0..cfg.n_steps {
        let mut u: Vec<f64> = (0..cfg.switches_per_step).map(|_| rng.gen()).collect();
        u.sort_by(f64::total_cmp);
        switches.extend(u.iter().map(|u| (i as f64 + u) * cfg.dt));
    }
    switches.push(cfg.n_steps as f64 * cfg.dt);

    let mut prev = 0.0;
    let segments = switches
        .into_iter()
        .map(|t| {
            let dur = t - prev;
            prev = t;
            let bang = rng.gen_bool(bang_p);
            let acc = std::array::from_fn(|j| {
                let b = cfg.accel_bound[j];
                if bang {
                    if rng.gen() {
                        b
                    } else {
                        -b
                    }
                } else {
                    b * symmetric_unit(rng)
                }
            });
            (acc, dur)
        })
        .collect();
    Trajectory { q0, qd0, segments }
}

/// Uniform in `[-1, 1)`; computed exactly, so `b * symmetric_unit()` never exceeds `|b|`.
fn symmetric_unit(rng: &mut impl Rng) -> f64 {
    2.0 * rng.gen::<f64>() - 1.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::panda::panda_limits;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn cfg() -> TrajectoryConfig {
        TrajectoryConfig {
            n_steps: 40,
            dt: 0.05,
            accel_bound: panda_limits().qdd_max,
            switches_per_step: 3,
            bang_bang_prob: 0.3,
            speed_scale: 0.5,
        }
    }

    fn draw(seed: u64) -> Trajectory {
        random_trajectory(&mut ChaCha8Rng::seed_from_u64(seed), &cfg(), &panda_limits())
    }

    #[test]
    fn accelerations_within_bound_and_bang_bang_present() {
        let c = cfg();
        let mut bang = 0;
        for seed in 0..20 {
            let tr = draw(seed);
            assert_eq!(tr.segments.len(), c.n_steps * c.switches_per_step + 1);
            for (acc, dur) in &tr.segments {
                assert!(*dur >= 0.0);
                assert!((0..7).all(|j| acc[j].abs() <= c.accel_bound[j]));
                bang += (0..7).all(|j| acc[j].abs() == c.accel_bound[j]) as usize;
            }
        }
        assert!(bang > 0, "bang-bang segments expected");
    }

    #[test]
    fn q0_inside_limits() {
        let l = panda_limits();
        for seed in 0..20 {
            let tr = draw(seed);
            assert!((0..7).all(|j| tr.q0[j] > l.q_min[j] && tr.q0[j] < l.q_max[j]));
            assert!((0..7).all(|j| tr.qd0[j].abs() <= 0.5 * l.qd_max[j]));
        }
    }

    #[test]
    fn duration_is_n_steps_dt() {
        let c = cfg();
        // Durations are differences of absolute switch times, so the sum lands
        // on n_steps * dt exactly for these seeds rather than drifting.
        for seed in 0..20 {
            assert_eq!(draw(seed).duration(), c.n_steps as f64 * c.dt);
        }
    }

    #[test]
    fn continuous_across_boundaries() {
        let tr = draw(3);
        let starts = tr.seg_starts();
        for (k, s) in starts.iter().enumerate().skip(1) {
            let eps = 1e-9;
            let (qa, qda) = tr.state_at(s.t - eps);
            let (qb, qdb) = tr.state_at(s.t + eps);
            for j in 0..7 {
                assert!((qa[j] - qb[j]).abs() < 1e-7, "q jump at segment {k}");
                assert!((qda[j] - qdb[j]).abs() < 1e-7, "qd jump at segment {k}");
            }
            assert_eq!(tr.state_at(s.t), (s.q, s.qd));
        }
    }

    #[test]
    fn state_matches_closed_form_single_segment() {
        let acc = [1.0, -2.0, 0.5, 0.0, 3.0, -1.0, 2.0];
        let tr = Trajectory {
            q0: [0.1; 7],
            qd0: [-0.2; 7],
            segments: vec![(acc, 2.0)],
        };
        let (q, qd) = tr.state_at(1.5);
        for j in 0..7 {
            assert!((q[j] - (0.1 - 0.2 * 1.5 + 0.5 * acc[j] * 2.25)).abs() < 1e-14);
            assert!((qd[j] - (-0.2 + acc[j] * 1.5)).abs() < 1e-14);
        }
        assert_eq!(tr.state_at(5.0), tr.state_at(2.0), "clamped past the end");
        assert_eq!(tr.state_at(-1.0), (tr.q0, tr.qd0), "clamped before the start");
    }

    #[test]
    fn knots_at_the_right_times() {
        let (c, tr) = (cfg(), draw(4));
        let (q, qd) = tr.knots(c.dt, c.n_steps);
        assert_eq!(q.len(), c.n_steps + 1);
        assert_eq!((q[0], qd[0]), (tr.q0, tr.qd0));
        for i in 0..=c.n_steps {
            assert_eq!((q[i], qd[i]), tr.state_at(i as f64 * c.dt));
        }
        // Independent check of the last knot: integrate every segment in one pass.
        let (mut qe, mut qde) = (tr.q0, tr.qd0);
        for (acc, dur) in &tr.segments {
            (qe, qde) = advance(&qe, &qde, acc, *dur);
        }
        for j in 0..7 {
            assert!((q[c.n_steps][j] - qe[j]).abs() < 1e-9 && (qd[c.n_steps][j] - qde[j]).abs() < 1e-9);
        }
    }

    #[test]
    fn same_seed_same_trajectory() {
        assert_eq!(draw(11), draw(11));
        assert_ne!(draw(11), draw(12));
    }
}
