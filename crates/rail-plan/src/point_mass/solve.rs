//! The solve: `k` is 2-D, so the planner searches a grid over the admissible `k`, orders the
//! candidates by the objective (the unconstrained optimum of the quadratic first), returns the
//! first one that passes the exact check and refines it by a compass search, every accepted
//! point re-checked.

use super::constraints::swept_radius;
use super::family::{family, Family};
use super::{swept_ball_hits, Constraints, PointMass, Wall};

/// What the backup plan should stay close to.
#[derive(Clone, Debug, PartialEq)]
pub enum Objective {
    /// Positions to track step by step (the policy's proposed plan, predicted).
    Track(Vec<[f64; 2]>),
    /// A point to approach: the plan's position at the end of the ramp.
    Target([f64; 2]),
    /// A point to come to rest at: the plan's final position.
    Rest([f64; 2]),
    /// A path to follow (a polyline, usually the map's shortest path from the ball's cell to
    /// the goal): come to rest at its carrot ([`PointMassPlanner::carrot`]), the farthest point
    /// along it that the ball sees in a straight line clear of the walls. Pure pursuit within
    /// the family: every plan still ends at rest and is certified as any other, and since
    /// the carrot always lies beyond a corner once the corner is in sight, the planner does not
    /// stall where a waypoint lies within its stopping distance.
    Path(Vec<[f64; 2]>),
}

/// Clearance (m) beyond the swept radius that the line of sight to a carrot keeps from the
/// walls, so that the family's curved members have room around corners.
pub const LOS_CLEARANCE: f64 = 0.05;
/// Spacing (m) of the points along a path at which the line of sight is tested.
pub const LOS_STEP: f64 = 0.05;

/// Planner settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannerConfig {
    /// Steps of the ramp to the peak velocity `k` (paper: t_plan = 0.5 s).
    pub n_plan: usize,
    /// Steps of the brake to rest (paper: t_total = 1 s).
    pub n_brake: usize,
    /// Bound on each component of `k` (the maze's |v| <= 5).
    pub k_max: f64,
    /// Grid points per axis of the candidate search.
    pub grid: usize,
    /// Compass-search iterations that refine the best grid member.
    pub refine_iters: usize,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            n_plan: 50,
            n_brake: 50,
            k_max: 5.0,
            grid: 25,
            refine_iters: 12,
        }
    }
}

/// A certified backup plan: its parameter, actions and states.
#[derive(Clone, Debug, PartialEq)]
pub struct BackupPlan {
    pub k: [f64; 2],
    pub actions: Vec<[f64; 2]>,
    pub states: Vec<[f64; 4]>,
}

/// The point-mass backup planner.
pub struct PointMassPlanner {
    pub pm: PointMass,
    pub cfg: PlannerConfig,
    pub constraints: Constraints,
    pub(crate) fam: Family,
}

impl PointMassPlanner {
    pub fn new(pm: PointMass, cfg: PlannerConfig, constraints: Constraints) -> Self {
        let fam = family(&cfg);
        PointMassPlanner {
            pm,
            cfg,
            constraints,
            fam,
        }
    }

    /// Steps of every backup plan.
    pub fn horizon(&self) -> usize {
        self.cfg.n_plan + self.cfg.n_brake
    }

    /// The objective of member `k` (a quadratic in `k`).
    pub(crate) fn cost(&self, s: [f64; 4], k: [f64; 2], obj: &Objective) -> f64 {
        let dt = self.pm.dt;
        let pos = |i: usize, ax: usize| s[ax] + dt * (self.fam.a[i] * s[2 + ax] + self.fam.b[i] * k[ax]);
        match obj {
            Objective::Track(ps) => ps
                .iter()
                .enumerate()
                .take(self.horizon())
                .map(|(i, p)| (pos(i + 1, 0) - p[0]).powi(2) + (pos(i + 1, 1) - p[1]).powi(2))
                .sum(),
            Objective::Target(t) => {
                let i = self.cfg.n_plan;
                (pos(i, 0) - t[0]).powi(2) + (pos(i, 1) - t[1]).powi(2)
            }
            Objective::Rest(t) => {
                let i = self.horizon();
                (pos(i, 0) - t[0]).powi(2) + (pos(i, 1) - t[1]).powi(2)
            }
            Objective::Path(p) => self.cost(s, k, &Objective::Rest(self.carrot(s, p))),
        }
    }

    /// The carrot of a path from `s`. The polyline is sampled every [`LOS_STEP`]; the walk
    /// enters it at the sample nearest to the ball that the ball sees in a straight line (its
    /// swept disc, plus [`LOS_CLEARANCE`], clear of every wall), then follows it forward and
    /// stops at the last sample before the first one out of sight, or beyond the distance any
    /// member can travel. With no sample in sight (or an empty path) the carrot is the ball's
    /// own position: come to rest.
    pub fn carrot(&self, s: [f64; 4], path: &[[f64; 2]]) -> [f64; 2] {
        let pos = [s[0], s[1]];
        let mut samples: Vec<[f64; 2]> = path.first().copied().into_iter().collect();
        for w in path.windows(2) {
            let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            let n = (len / LOS_STEP).ceil().max(1.0) as usize;
            samples.extend((1..=n).map(|j| {
                let t = j as f64 / n as f64;
                [w[0][0] + t * (w[1][0] - w[0][0]), w[0][1] + t * (w[1][1] - w[0][1])]
            }));
        }
        let walls = &self.constraints.walls;
        let d = |q: &[f64; 2]| (q[0] - pos[0]).hypot(q[1] - pos[1]);
        let mut order: Vec<usize> = (0..samples.len()).collect();
        order.sort_by(|&a, &b| d(&samples[a]).total_cmp(&d(&samples[b])));
        // A ball closer to a wall than the clearance sees with its swept radius alone.
        let mut found = None;
        for r in [swept_radius(&self.pm) + LOS_CLEARANCE, swept_radius(&self.pm)] {
            let sees = move |q: [f64; 2]| q.iter().all(|x| x.is_finite()) && !swept_ball_hits(pos, q, r, walls);
            if let Some(entry) = order.iter().copied().find(|&k| sees(samples[k])) {
                found = Some((entry, sees));
                break;
            }
        }
        let Some((entry, sees)) = found else {
            return pos;
        };
        // No member travels farther than this (speed at most max(|v0|, k_max) for the whole
        // horizon); a point beyond is never worth aiming at.
        let speed = s[2].hypot(s[3]).max(self.cfg.k_max);
        let reach = speed * self.pm.dt * self.horizon() as f64 + 2.0 * LOS_STEP;
        let mut best = samples[entry];
        for &q in &samples[entry + 1..] {
            if d(&q) > reach || !sees(q) {
                break;
            }
            best = q;
        }
        best
    }

    /// The unconstrained minimiser of the quadratic objective, per axis in closed form.
    fn unconstrained(&self, s: [f64; 4], obj: &Objective) -> [f64; 2] {
        let dt = self.pm.dt;
        std::array::from_fn(|ax| {
            let (mut num, mut den) = (0.0, 0.0);
            let mut add = |i: usize, p: f64| {
                let base = s[ax] + dt * self.fam.a[i] * s[2 + ax];
                let bi = dt * self.fam.b[i];
                num += bi * (p - base);
                den += bi * bi;
            };
            match obj {
                Objective::Track(ps) => ps
                    .iter()
                    .enumerate()
                    .take(self.horizon())
                    .for_each(|(i, p)| add(i + 1, p[ax])),
                Objective::Target(t) => add(self.cfg.n_plan, t[ax]),
                Objective::Rest(t) => add(self.horizon(), t[ax]),
                // (`plan` resolves a path to its carrot before it gets here.)
                Objective::Path(p) => add(self.horizon(), self.carrot(s, p)[ax]),
            }
            if den > 0.0 {
                (num / den).clamp(-self.cfg.k_max, self.cfg.k_max)
            } else {
                0.0
            }
        })
    }

    /// Solve for the best certified backup plan from `s`, or `None`.
    pub fn plan(&self, s: [f64; 4], obj: &Objective) -> Option<BackupPlan> {
        // A path is a target to rest at, its carrot, found once.
        let rest;
        let obj = match obj {
            Objective::Path(p) => {
                rest = Objective::Rest(self.carrot(s, p));
                &rest
            }
            o => o,
        };
        let walls = self.relevant_walls(s);
        let g = self.cfg.grid.max(2);
        let mut cands: Vec<([f64; 2], f64)> = Vec::with_capacity(g * g + 2);
        let best = self.unconstrained(s, obj);
        cands.push((best, f64::NEG_INFINITY));
        // Braking to a stop where we are is always a candidate.
        cands.push(([0.0, 0.0], self.cost(s, [0.0, 0.0], obj)));
        for i in 0..g {
            for j in 0..g {
                let k = [
                    -self.cfg.k_max + 2.0 * self.cfg.k_max * i as f64 / (g - 1) as f64,
                    -self.cfg.k_max + 2.0 * self.cfg.k_max * j as f64 / (g - 1) as f64,
                ];
                if self.admissible(s, k) {
                    cands.push((k, self.cost(s, k, obj)));
                }
            }
        }
        cands[1..].sort_by(|a, b| a.1.total_cmp(&b.1));
        let first = cands.into_iter().find_map(|(k, _)| self.member_safe(s, k, &walls))?;
        Some(self.refine(s, obj, first, &walls))
    }

    /// Local refinement below the grid's resolution: a compass search from the best grid
    /// member, halving the step when no neighbour improves; every accepted point passes
    /// the exact check, so the result stays certified.
    fn refine(&self, s: [f64; 4], obj: &Objective, mut best: BackupPlan, walls: &[Wall]) -> BackupPlan {
        let g = self.cfg.grid.max(2);
        let mut step = 2.0 * self.cfg.k_max / (g - 1) as f64 * 0.5;
        let mut cost = self.cost(s, best.k, obj);
        for _ in 0..self.cfg.refine_iters {
            let mut moved = false;
            for d in [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]] {
                let k = [best.k[0] + step * d[0], best.k[1] + step * d[1]];
                if k[0].abs() > self.cfg.k_max || k[1].abs() > self.cfg.k_max {
                    continue;
                }
                let c = self.cost(s, k, obj);
                if c < cost {
                    if let Some(p) = self.member_safe(s, k, walls) {
                        best = p;
                        cost = c;
                        moved = true;
                        break;
                    }
                }
            }
            if !moved {
                step *= 0.5;
            }
        }
        best
    }
}
