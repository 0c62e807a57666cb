//! The point-mass backup planner for PointMaze.
//!
//! **Dynamics** (MuJoCo's, exactly): `v' = (v + c u) / (1 + d)`, `x' = x + dt v'` with
//! `c = dt gear / m`, `d = dt damping / m`, `|u_i| <= 1`.
//!
//! **Family.** From `(x0, v0)` the desired velocity ramps linearly to the peak `k` over
//! `n_plan` steps, then linearly to zero over `n_brake` steps, and stays zero: every member
//! ends at rest. The actions that realise it are `u_n = ((1 + d) v_{n+1} - v_n) / c`, affine in
//! `k`, so the control limit is a set of linear constraints on `k`; the positions
//! `x_n = x0 + dt (a_n v0 + b_n k)` are affine in `k` too.
//!
//! **Safety of a member.** Between steps the ball moves on the segment `x_n -> x_{n+1}`
//! (the discrete model), and a trajectory with the same knots and accelerations bounded by
//! `a_max` stays within `a_max dt^2 / 8` of it; every segment, inflated by the ball radius
//! and that margin, must miss every (inflated) wall box, and `|k| <= speed limit` keeps every
//! velocity (a convex combination of `v0`, `k` and 0) under the limit.
//!
//! **Solve.** `k` is 2-D, so the planner searches a grid over the admissible `k`, orders the
//! candidates by the objective (the unconstrained optimum of the quadratic first) and returns
//! the first one that passes the exact check: the global optimum to grid resolution, with no
//! local minima to get stuck in among the non-convex wall constraints. The reachable set of
//! each step over all `k` (a box) is computed first to discard walls no member can reach.

use nalgebra::Vector2;
use rail_sets::{Interval, Zonotope};

/// Point-mass parameters (PointMaze defaults).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointMass {
    pub radius: f64,
    pub mass: f64,
    pub damping: f64,
    pub gear: f64,
    pub dt: f64,
    pub v_clip: f64,
}

/// D4RL maze2d's ball (rail-env's `PointMassParams::default()`; a task builds its model from
/// its environment's parameters, as `rail_maze::filter_model` does, and a test there keeps
/// the two equal).
impl Default for PointMass {
    fn default() -> Self {
        PointMass {
            radius: 0.1,
            mass: 4.18879,
            damping: 1.0,
            gear: 100.0,
            dt: 0.01,
            v_clip: 5.0,
        }
    }
}

impl PointMass {
    fn c(&self) -> f64 {
        self.dt * self.gear / self.mass
    }
    fn d(&self) -> f64 {
        self.dt * self.damping / self.mass
    }
    /// One exact step (with MuJoCo's clipping of `u` and `v`).
    pub fn step(&self, s: [f64; 4], u: [f64; 2]) -> [f64; 4] {
        let mut out = s;
        for i in 0..2 {
            let ui = u[i].clamp(-1.0, 1.0);
            let v = s[2 + i].clamp(-self.v_clip, self.v_clip);
            let v1 = (v + self.c() * ui) / (1.0 + self.d());
            out[2 + i] = v1;
            out[i] = s[i] + self.dt * v1;
        }
        out
    }
    /// The states after each action.
    pub fn rollout(&self, s: [f64; 4], actions: &[[f64; 2]]) -> Vec<[f64; 4]> {
        let mut x = s;
        actions
            .iter()
            .map(|u| {
                x = self.step(x, *u);
                x
            })
            .collect()
    }
    /// Largest acceleration magnitude per axis at speeds up to `v`: `(c + d v) / ((1 + d) dt)`.
    pub fn max_accel(&self, v: f64) -> f64 {
        (self.c() + self.d() * v) / ((1.0 + self.d()) * self.dt)
    }
}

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

impl Constraints {
    /// Continuous-time check of a sequence of states from `s`: every swept segment clear of
    /// the walls (ball radius plus the bounded-acceleration deviation), every speed under the
    /// limit.
    pub fn states_safe(&self, pm: &PointMass, s: [f64; 4], states: &[[f64; 4]]) -> bool {
        let margin = pm.max_accel(pm.v_clip) * pm.dt * pm.dt / 8.0;
        let r = pm.radius + margin + MODEL_TOLERANCE;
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

/// What the backup plan should stay close to.
#[derive(Clone, Debug, PartialEq)]
pub enum Objective {
    /// Positions to track step by step (the policy's proposed plan, predicted).
    Track(Vec<[f64; 2]>),
    /// A point to approach: the plan's position at the end of the ramp.
    Target([f64; 2]),
}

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

/// The family's coefficients: `v_n = av_n v0 + bv_n k`, `x_n = x0 + dt (a_n v0 + b_n k)`.
struct Family {
    av: Vec<f64>,
    bv: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
}

fn family(cfg: &PlannerConfig) -> Family {
    let n = cfg.n_plan + cfg.n_brake;
    let (mut av, mut bv) = (Vec::with_capacity(n + 1), Vec::with_capacity(n + 1));
    for i in 0..=n {
        if i <= cfg.n_plan {
            let s = i as f64 / cfg.n_plan as f64;
            av.push(1.0 - s);
            bv.push(s);
        } else {
            av.push(0.0);
            bv.push(1.0 - (i - cfg.n_plan) as f64 / cfg.n_brake as f64);
        }
    }
    let (mut a, mut b) = (vec![0.0], vec![0.0]);
    for i in 1..=n {
        a.push(a[i - 1] + av[i]);
        b.push(b[i - 1] + bv[i]);
    }
    Family { av, bv, a, b }
}

/// The point-mass backup planner.
pub struct PointMassPlanner {
    pub pm: PointMass,
    pub cfg: PlannerConfig,
    pub constraints: Constraints,
    fam: Family,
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

    /// The actions of member `k` from `s` (the family's exact inverse dynamics).
    pub fn actions(&self, s: [f64; 4], k: [f64; 2]) -> Vec<[f64; 2]> {
        let (c, d) = (self.pm.c(), self.pm.d());
        let n = self.horizon();
        // The first step starts from the true velocity v0.
        (0..n)
            .map(|i| {
                std::array::from_fn(|ax| {
                    let v_next = self.fam.av[i + 1] * s[2 + ax] + self.fam.bv[i + 1] * k[ax];
                    let v_now = self.fam.av[i] * s[2 + ax] + self.fam.bv[i] * k[ax];
                    ((1.0 + d) * v_next - v_now) / c
                })
            })
            .collect()
    }

    /// Is `k` admissible: control limits (with a 1e-9 margin) and the speed limit?
    fn admissible(&self, s: [f64; 4], k: [f64; 2]) -> bool {
        if let Some(vmax) = self.constraints.speed_limit {
            if k[0].hypot(k[1]) > vmax - MODEL_TOLERANCE || s[2].hypot(s[3]) > vmax {
                return false;
            }
        }
        // Actions are affine in n within each phase: the extremes are at the phase ends.
        let (c, d) = (self.pm.c(), self.pm.d());
        let n = self.horizon();
        let idx = [0, self.cfg.n_plan - 1, self.cfg.n_plan, n - 1];
        idx.iter().all(|&i| {
            (0..2).all(|ax| {
                let vn = self.fam.av[i + 1] * s[2 + ax] + self.fam.bv[i + 1] * k[ax];
                let vc = self.fam.av[i] * s[2 + ax] + self.fam.bv[i] * k[ax];
                (((1.0 + d) * vn - vc) / c).abs() <= 1.0 - 1e-9
            })
        })
    }

    /// The reachable box of the ball centre at step `i` over all admissible `k` (the family's
    /// reachable set, `k` in `[-k_max, k_max]^2`): the centre is affine in `k`, so this box is
    /// exact; it prunes the walls a plan could reach before the solve checks a candidate `k`.
    fn reachable(&self, s: [f64; 4], i: usize) -> Zonotope<2> {
        let dt = self.pm.dt;
        let c = Vector2::new(s[0] + dt * self.fam.a[i] * s[2], s[1] + dt * self.fam.a[i] * s[3]);
        let g = dt * self.fam.b[i] * self.cfg.k_max;
        Zonotope::from_box(c, Vector2::new(g.abs(), g.abs()))
    }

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

    /// The objective of member `k` (a quadratic in `k`).
    fn cost(&self, s: [f64; 4], k: [f64; 2], obj: &Objective) -> f64 {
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
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn box_walls() -> Vec<Wall> {
        // A 4 x 4 room with walls of thickness 1 around [0, 4]^2 (cell centres 0..=3).
        vec![
            Wall {
                min: [-1.5, -1.5],
                max: [-0.5, 4.5],
            },
            Wall {
                min: [3.5, -1.5],
                max: [4.5, 4.5],
            },
            Wall {
                min: [-1.5, -1.5],
                max: [4.5, -0.5],
            },
            Wall {
                min: [-1.5, 3.5],
                max: [4.5, 4.5],
            },
        ]
    }

    #[test]
    fn members_end_at_rest_and_follow_the_family() {
        let p = PointMassPlanner::new(
            PointMass::default(),
            PlannerConfig::default(),
            Constraints {
                walls: vec![],
                speed_limit: Some(3.0),
            },
        );
        let s = [1.0, 1.0, 0.5, -0.3];
        let k = [1.2, 0.4];
        let plan = p.member_safe(s, k, &[]).expect("admissible");
        let last = plan.states.last().unwrap();
        assert!(last[2].abs() < 1e-12 && last[3].abs() < 1e-12, "{last:?}");
        // Peak velocity k reached at the end of the ramp.
        let mid = plan.states[p.cfg.n_plan - 1];
        assert!((mid[2] - k[0]).abs() < 1e-9 && (mid[3] - k[1]).abs() < 1e-9);
        assert!(plan.actions.iter().all(|u| u[0].abs() <= 1.0 && u[1].abs() <= 1.0));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Every plan the planner returns re-verifies under the exact simulation.
        #[test]
        fn returned_plans_reverify(x in 0.2f64..2.8, y in 0.2f64..2.8, vx in -1.5f64..1.5, vy in -1.5f64..1.5, tx in 0.0f64..3.0, ty in 0.0f64..3.0) {
            let c = Constraints { walls: box_walls(), speed_limit: Some(3.0) };
            let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), c.clone());
            let s = [x, y, vx, vy];
            if let Some(plan) = p.plan(s, &Objective::Target([tx, ty])) {
                let states = p.pm.rollout(s, &plan.actions);
                prop_assert_eq!(&states, &plan.states);
                prop_assert!(c.states_safe(&p.pm, s, &states));
                let last = states.last().unwrap();
                prop_assert!(last[2].abs() < 1e-9 && last[3].abs() < 1e-9);
            }
        }

        /// The reachable set over all k contains every member's positions.
        #[test]
        fn reachable_sets_contain_members(vx in -2.0f64..2.0, vy in -2.0f64..2.0, kx in -5.0f64..5.0, ky in -5.0f64..5.0) {
            let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), Constraints { walls: vec![], speed_limit: None });
            let s = [0.0, 0.0, vx, vy];
            let states = p.pm.rollout(s, &p.actions(s, [kx, ky]));
            for (i, x) in states.iter().enumerate() {
                let h = p.reachable(s, i + 1).interval_hull();
                prop_assert!(h[0].inflate(1e-9).contains(x[0]) && h[1].inflate(1e-9).contains(x[1]));
            }
        }
    }

    /// Cross-check of the solve: on a grid four times finer, no certified member has a
    /// lower cost than the planner's answer (beyond the coarse grid's resolution).
    #[test]
    fn no_finer_grid_member_beats_the_solution() {
        use rand::{Rng, SeedableRng};
        let c = Constraints {
            walls: box_walls(),
            speed_limit: Some(3.0),
        };
        let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), c.clone());
        let fine = PointMassPlanner::new(
            PointMass::default(),
            PlannerConfig {
                grid: 97,
                refine_iters: 0,
                ..PlannerConfig::default()
            },
            c,
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let (mut solved, mut close) = (0, 0);
        for _ in 0..40 {
            let s = [
                rng.gen_range(0.3..2.7),
                rng.gen_range(0.3..2.7),
                rng.gen_range(-1.5..1.5),
                rng.gen_range(-1.5..1.5),
            ];
            let obj = Objective::Target([rng.gen_range(-1.0..4.0), rng.gen_range(-1.0..4.0)]);
            let (Some(a), Some(b)) = (p.plan(s, &obj), fine.plan(s, &obj)) else {
                assert!(p.plan(s, &obj).is_none() || fine.plan(s, &obj).is_some());
                continue;
            };
            solved += 1;
            let (ca, cb) = (p.cost(s, a.k, &obj), fine.cost(s, b.k, &obj));
            // The objective is |x0 + dt(a v0 + b k) - t|^2 with slope 2 dt b |residual| and
            // curvature (dt b)^2 in k: moving k by one coarse cell diagonal h costs at most
            // slope * h + curvature * h^2 relative to the fine optimum.
            let db = p.pm.dt * p.fam.b[p.cfg.n_plan];
            let h = 2.0 * p.cfg.k_max / (p.cfg.grid - 1) as f64 * 2f64.sqrt();
            let bound = 2.0 * db * cb.sqrt() * h + db * db * h * h;
            assert!(
                ca <= cb + bound,
                "coarse {ca} at {:?} vs fine {cb} at {:?} (bound {bound})",
                a.k,
                b.k
            );
            if ca <= cb * 1.01 + 1e-9 {
                close += 1;
            }
        }
        assert!(solved > 30, "{solved}");
        // Usually the refined coarse answer is as good as the fine grid's.
        assert!(close * 4 >= solved * 3, "{close} of {solved} within 1%");
    }

    #[test]
    fn stops_before_a_wall_it_is_heading_to() {
        let c = Constraints {
            walls: box_walls(),
            speed_limit: Some(3.0),
        };
        let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), c.clone());
        // Moving right at 2 m/s, 1.2 m from the right wall's face: the target beyond the wall
        // is out of reach; the plan must stop short.
        let s = [2.0, 1.5, 2.0, 0.0];
        let plan = p.plan(s, &Objective::Target([6.0, 1.5])).expect("a stop exists");
        assert!(plan.states.iter().all(|x| x[0] <= 3.5 - 0.1));
        // Too fast to stop: 0.15 m from the wall at 3 m/s has no backup.
        let s = [3.25, 1.5, 3.0, 0.0];
        assert!(p.plan(s, &Objective::Target([0.0, 1.5])).is_none());
    }

    #[test]
    fn segment_distance_is_exact_on_simple_cases() {
        let w = Wall {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
        };
        assert!((segment_box_distance([-1.0, 2.0], [2.0, 2.0], &w) - 1.0).abs() < 1e-9);
        assert!(segment_box_distance([-1.0, 0.5], [2.0, 0.5], &w) < 1e-12);
        // Diagonal past a corner: the nearest point (2, 2) of the line x + y = 4 to (1, 1).
        let d = segment_box_distance([1.5, 2.5], [2.5, 1.5], &w);
        assert!((d - 2.0f64.sqrt()).abs() < 1e-9, "{d}");
        assert!(swept_ball_hits([1.5, 2.5], [2.5, 1.5], 1.5, &[w]));
        assert!(!swept_ball_hits([1.5, 2.5], [2.5, 1.5], 1.4, &[w]));
    }
}
