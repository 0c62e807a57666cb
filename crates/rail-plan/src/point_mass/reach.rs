//! Reachable sets of the family over all admissible `k`: the ball centre is affine in `k`, so
//! each step's box is exact; the solve uses them to discard walls no member can reach.

use super::{PointMassPlanner, Wall};
use nalgebra::Vector2;
use rail_sets::{Interval, Zonotope};

impl PointMassPlanner {
    /// The reachable box of the ball centre at step `i` over all admissible `k` (the family's
    /// reachable set, `k` in `[-k_max, k_max]^2`): the centre is affine in `k`, so this box is
    /// exact; it prunes the walls a plan could reach before the solve checks a candidate `k`.
    pub(crate) fn reachable(&self, s: [f64; 4], i: usize) -> Zonotope<2> {
        let dt = self.pm.dt;
        let c = Vector2::new(s[0] + dt * self.fam.a[i] * s[2], s[1] + dt * self.fam.a[i] * s[3]);
        let g = dt * self.fam.b[i] * self.cfg.k_max;
        Zonotope::from_box(c, Vector2::new(g.abs(), g.abs()))
    }

    /// Walls that some member of the family can reach from `s`.
    pub fn relevant_walls(&self, s: [f64; 4]) -> Vec<Wall> {
        let n = self.horizon();
        let r = self.pm.radius + 0.01;
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for i in 0..=n {
            let h = self.reachable(s, i).interval_hull();
            for ax in 0..2 {
                lo[ax] = lo[ax].min(h[ax].lo());
                hi[ax] = hi[ax].max(h[ax].hi());
            }
        }
        // A state with no finite reach (NaN, overflow) may meet every wall.
        let reach = match (
            Interval::try_new(lo[0] - r, hi[0] + r),
            Interval::try_new(lo[1] - r, hi[1] + r),
        ) {
            (Ok(x), Ok(y)) => [x, y],
            _ => return self.constraints.walls.clone(),
        };
        self.constraints
            .walls
            .iter()
            .filter(|w| (0..2).all(|ax| reach[ax].intersects(&Interval::new(w.min[ax], w.max[ax]))))
            .copied()
            .collect()
    }
}
