//! The runtime specification a backup plan must meet, checked in continuous time: every swept
//! segment of the ball (inflated by its radius and the bounded-acceleration deviation) clear of
//! the inflated walls, every speed under the limit.

use super::{BackupPlan, PointMass, PointMassPlanner};

/// An axis-aligned wall box (already inflated by any safety margin).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wall {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

/// Distance from the segment `p -> q` to the box (0 if they touch).
pub fn segment_box_distance(p: [f64; 2], q: [f64; 2], w: &Wall) -> f64 {
    // The distance to a convex box along a segment is convex in the segment parameter:
    // ternary search to a fixed tolerance, then the exact value at the best point and ends.
    let dist = |s: f64| {
        let x = [p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1])];
        let dx = (w.min[0] - x[0]).max(0.0).max(x[0] - w.max[0]);
        let dy = (w.min[1] - x[1]).max(0.0).max(x[1] - w.max[1]);
        (dx * dx + dy * dy).sqrt()
    };
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..40 {
        let m1 = lo + (hi - lo) / 3.0;
        let m2 = hi - (hi - lo) / 3.0;
        if dist(m1) <= dist(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    dist(0.5 * (lo + hi)).min(dist(0.0)).min(dist(1.0))
}

/// Does a ball of radius `r` moving along `p -> q` touch any wall? Conservative: a
/// distance within `1e-9` of `r` counts as contact (the ternary search is accurate to far
/// better than that, since 40 steps shrink the bracket by (2/3)^40 < 1e-7 of the segment and
/// the distance is 1-Lipschitz; the slack covers the rest of a 10 cm ball's segment length).
pub fn swept_ball_hits(p: [f64; 2], q: [f64; 2], r: f64, walls: &[Wall]) -> bool {
    let seg_len = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
    let slack = 1e-9 + seg_len * 1e-7;
    let lo = [p[0].min(q[0]) - r, p[1].min(q[1]) - r];
    let hi = [p[0].max(q[0]) + r, p[1].max(q[1]) + r];
    walls.iter().any(|w| {
        w.max[0] >= lo[0]
            && w.min[0] <= hi[0]
            && w.max[1] >= lo[1]
            && w.min[1] <= hi[1]
            && segment_box_distance(p, q, w) <= r + slack
    })
}

/// The runtime safety specification the planner enforces.
#[derive(Clone, Debug, PartialEq)]
pub struct Constraints {
    /// Walls, inflated by the specification's margin.
    pub walls: Vec<Wall>,
    /// Speed limit (norm), if any.
    pub speed_limit: Option<f64>,
}

/// Margin (m and m/s) by which the filter's model keeps clear of the specification: the
/// plant may evaluate the same dynamics with another order of floating-point operations
/// (seen: a plan at exactly 5.0 m/s in the model ran at 5.000000000000001 in the simulator
/// and broke a 5 m/s limit). Rounding differences over a 1 s plan are around 1e-13; this
/// covers them with a wide margin and costs nothing measurable.
pub const MODEL_TOLERANCE: f64 = 1e-6;

/// The radius a swept segment of the discrete model is checked with: the ball's, plus the
/// deviation `a_max dt^2 / 8` of a trajectory with the same knots and bounded accelerations,
/// plus [`MODEL_TOLERANCE`].
pub fn swept_radius(pm: &PointMass) -> f64 {
    pm.radius + pm.max_accel(pm.v_clip) * pm.dt * pm.dt / 8.0 + MODEL_TOLERANCE
}

impl Constraints {
    /// Continuous-time check of a sequence of states from `s`: every swept segment clear of
    /// the walls (ball radius plus the bounded-acceleration deviation), every speed under the
    /// limit.
    pub fn states_safe(&self, pm: &PointMass, s: [f64; 4], states: &[[f64; 4]]) -> bool {
        let r = swept_radius(pm);
        let mut prev = s;
        for x in states {
            if let Some(vmax) = self.speed_limit {
                if x[2].hypot(x[3]) > vmax - MODEL_TOLERANCE {
                    return false;
                }
            }
            if swept_ball_hits([prev[0], prev[1]], [x[0], x[1]], r, &self.walls) {
                return false;
            }
            prev = *x;
        }
        true
    }
}

impl PointMassPlanner {
    /// The exact check of one member, with the walls pre-filtered by the reachable sets.
    pub fn member_safe(&self, s: [f64; 4], k: [f64; 2], walls: &[Wall]) -> Option<BackupPlan> {
        if !self.admissible(s, k) {
            return None;
        }
        let actions = self.actions(s, k);
        let states = self.pm.rollout(s, &actions);
        let c = Constraints {
            walls: walls.to_vec(),
            speed_limit: self.constraints.speed_limit,
        };
        c.states_safe(&self.pm, s, &states)
            .then_some(BackupPlan { k, actions, states })
    }
}
