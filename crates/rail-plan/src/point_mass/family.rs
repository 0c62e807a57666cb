//! The family of backup trajectories: from `(x0, v0)` the desired velocity ramps linearly to
//! the peak `k` over `n_plan` steps, then linearly to zero over `n_brake` steps, and stays
//! zero, so every member ends at rest; the point mass's exact dynamics, and the actions that
//! realise a member (the family's exact inverse dynamics, affine in `k`).

use super::{PlannerConfig, PointMassPlanner, MODEL_TOLERANCE};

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
    pub(crate) fn c(&self) -> f64 {
        self.dt * self.gear / self.mass
    }
    pub(crate) fn d(&self) -> f64 {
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

/// The family's coefficients: `v_n = av_n v0 + bv_n k`, `x_n = x0 + dt (a_n v0 + b_n k)`.
pub(crate) struct Family {
    pub(crate) av: Vec<f64>,
    pub(crate) bv: Vec<f64>,
    pub(crate) a: Vec<f64>,
    pub(crate) b: Vec<f64>,
}

pub(crate) fn family(cfg: &PlannerConfig) -> Family {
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

impl PointMassPlanner {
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
    pub(crate) fn admissible(&self, s: [f64; 4], k: [f64; 2]) -> bool {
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
}
