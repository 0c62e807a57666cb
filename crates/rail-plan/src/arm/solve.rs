//! The ARMTD NLP in `kappa` (the normalised `k`): minimise the separable quadratic
//! objective over the box `[lo, hi]` subject to the collision constraints
//! `g_i(kappa) <= 0`, solved by optimization_engine's augmented Lagrangian with PANOC inner
//! solves (`F1 = g`, `C = {y <= 0}`). Deterministic: fixed iteration limits, no time limit.

use super::constraints::CollisionConstraint;
use super::reach::{KappaPowers, LinkReach};
use nalgebra::Vector3;
use optimization_engine::alm::{AlmCache, AlmFactory, AlmOptimizer, AlmProblem, NO_JACOBIAN_MAPPING, NO_MAPPING};
use optimization_engine::constraints::Rectangle;
use optimization_engine::panoc::PANOCCache;
use optimization_engine::FunctionCallResult;
use std::cell::RefCell;

/// The problem: objective `sum_j w_j (a_j + b_j kappa_j - target_j)^2`.
pub struct Nlp<'a> {
    pub obj_a: Vec<f64>,
    pub obj_b: Vec<f64>,
    pub target: Vec<f64>,
    pub weights: Vec<f64>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub reach: &'a [LinkReach],
    pub cons: &'a [CollisionConstraint],
}

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveConfig {
    pub tolerance: f64,
    pub max_outer: usize,
    pub max_inner: usize,
    pub initial_penalty: f64,
    /// A solution counts as feasible for the planner's own model up to this violation (m).
    pub feasibility_tol: f64,
}

impl Default for SolveConfig {
    fn default() -> Self {
        SolveConfig {
            tolerance: 1e-3,
            max_outer: 4,
            max_inner: 40,
            initial_penalty: 50.0,
            feasibility_tol: 1e-3,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct SolveResult {
    pub kappa: Vec<f64>,
    pub cost: f64,
    /// Largest constraint value at `kappa` (<= 0: feasible for the planner's sets).
    pub max_violation: f64,
    pub outer_iterations: usize,
    pub inner_iterations: usize,
}

impl<'a> Nlp<'a> {
    pub fn n(&self) -> usize {
        self.obj_a.len()
    }

    pub fn cost(&self, u: &[f64]) -> f64 {
        (0..u.len())
            .map(|j| {
                let r = self.obj_a[j] + self.obj_b[j] * u[j] - self.target[j];
                self.weights[j] * r * r
            })
            .sum()
    }

    fn cost_grad(&self, u: &[f64], g: &mut [f64]) {
        for j in 0..u.len() {
            let r = self.obj_a[j] + self.obj_b[j] * u[j] - self.target[j];
            g[j] = 2.0 * self.weights[j] * r * self.obj_b[j];
        }
    }

    /// Constraint values (and, with `jac`, row-major subgradients `n1 x n`).
    pub fn constraints(&self, u: &[f64], vals: &mut [f64], mut jac: Option<&mut [f64]>) {
        let n = u.len();
        // Slice each reachable set used once.
        type Sliced = Option<(Vector3<f64>, Vec<Vector3<f64>>)>;
        let mut cache: Vec<Sliced> = vec![None; self.reach.len()];
        let mut dc = vec![Vector3::zeros(); n];
        for (i, c) in self.cons.iter().enumerate() {
            let entry = cache[c.reach].get_or_insert_with(|| {
                let x = self.reach[c.reach].slice_center_jacobian(u, &mut dc);
                (x, dc.clone())
            });
            let (v, gx) = c.value_at(&entry.0);
            vals[i] = v;
            if let Some(j) = jac.as_deref_mut() {
                for k in 0..n {
                    j[i * n + k] = gx.dot(&entry.1[k]);
                }
            }
        }
    }

    pub fn max_violation(&self, u: &[f64]) -> f64 {
        let mut v = vec![0.0; self.cons.len()];
        self.constraints(u, &mut v, None);
        v.into_iter().fold(f64::NEG_INFINITY, f64::max)
    }
}

/// The constraint map and its transposed Jacobian for the solver, sharing the slices: the
/// solver asks for `F1(u)` and `JF1(u)^T d` at the same `u` again and again, so the slice
/// centres `c(kappa)` of every reachable set in use are kept for the last `u`, and the
/// Jacobian of a set's centre is computed only when a constraint on it has `d_i != 0`
/// (in the augmented Lagrangian `d_i` is zero for every inactive constraint, and a zero
/// term adds nothing to `JF1^T d`).
pub(super) struct Evaluator<'n, 'a> {
    nlp: &'n Nlp<'a>,
    /// Slot of each reachable set in use (`usize::MAX`: unused).
    slot: Vec<usize>,
    /// The reachable set of each slot.
    reach_of: Vec<usize>,
    /// Largest exponent of any set in use.
    max_exp: u8,
    cache: RefCell<EvalCache>,
}

struct EvalCache {
    u: Vec<f64>,
    valid: bool,
    pw: KappaPowers,
    centres: Vec<Vector3<f64>>,
    /// `n` columns per slot, valid where `jac_valid`.
    jac: Vec<Vector3<f64>>,
    jac_valid: Vec<bool>,
}

impl<'n, 'a> Evaluator<'n, 'a> {
    pub(super) fn new(nlp: &'n Nlp<'a>) -> Self {
        let mut slot = vec![usize::MAX; nlp.reach.len()];
        let mut reach_of = Vec::new();
        for c in nlp.cons {
            if slot[c.reach] == usize::MAX {
                slot[c.reach] = reach_of.len();
                reach_of.push(c.reach);
            }
        }
        let n = nlp.n();
        let m = reach_of.len();
        let max_exp = reach_of.iter().map(|&r| nlp.reach[r].max_exp()).max().unwrap_or(0);
        Evaluator {
            nlp,
            slot,
            reach_of,
            max_exp,
            cache: RefCell::new(EvalCache {
                u: vec![0.0; n],
                valid: false,
                pw: KappaPowers::default(),
                centres: vec![Vector3::zeros(); m],
                jac: vec![Vector3::zeros(); m * n],
                jac_valid: vec![false; m],
            }),
        }
    }

    fn refresh(&self, c: &mut EvalCache, u: &[f64]) {
        if c.valid && c.u == u {
            return;
        }
        c.u.copy_from_slice(u);
        c.pw.fill(u, self.max_exp);
        let EvalCache { centres, pw, .. } = c;
        for (s, &r) in self.reach_of.iter().enumerate() {
            centres[s] = self.nlp.reach[r].slice_center_pw(pw);
        }
        c.jac_valid.iter_mut().for_each(|v| *v = false);
        c.valid = true;
    }

    pub(super) fn values(&self, u: &[f64], out: &mut [f64]) {
        let mut c = self.cache.borrow_mut();
        self.refresh(&mut c, u);
        for (o, con) in out.iter_mut().zip(self.nlp.cons) {
            *o = con.value(&c.centres[self.slot[con.reach]]);
        }
    }

    pub(super) fn jac_tr(&self, u: &[f64], d: &[f64], res: &mut [f64]) {
        let n = u.len();
        let mut c = self.cache.borrow_mut();
        self.refresh(&mut c, u);
        res.iter_mut().for_each(|r| *r = 0.0);
        for (con, &di) in self.nlp.cons.iter().zip(d) {
            if di == 0.0 {
                continue;
            }
            let s = self.slot[con.reach];
            if !c.jac_valid[s] {
                let EvalCache { jac, jac_valid, pw, .. } = &mut *c;
                self.nlp.reach[con.reach].slice_center_jacobian_pw(u, pw, &mut jac[s * n..(s + 1) * n]);
                jac_valid[s] = true;
            }
            let (_, gx) = con.value_at(&c.centres[s]);
            for (k, r) in res.iter_mut().enumerate() {
                *r += di * gx.dot(&c.jac[s * n + k]);
            }
        }
    }
}

/// Solve from `init` (clamped into the box). With no constraints the minimiser is the
/// clamped unconstrained one.
pub fn solve(nlp: &Nlp, init: &[f64], cfg: &SolveConfig) -> SolveResult {
    let n = nlp.n();
    let mut u: Vec<f64> = (0..n).map(|j| init[j].clamp(nlp.lo[j], nlp.hi[j])).collect();
    if nlp.cons.is_empty() {
        for (j, uj) in u.iter_mut().enumerate() {
            if nlp.obj_b[j] != 0.0 {
                *uj = ((nlp.target[j] - nlp.obj_a[j]) / nlp.obj_b[j]).clamp(nlp.lo[j], nlp.hi[j]);
            }
        }
        return SolveResult {
            cost: nlp.cost(&u),
            kappa: u,
            max_violation: f64::NEG_INFINITY,
            outer_iterations: 0,
            inner_iterations: 0,
        };
    }
    let n1 = nlp.cons.len();
    let f = |u: &[f64], c: &mut f64| -> FunctionCallResult {
        *c = nlp.cost(u);
        Ok(())
    };
    let df = |u: &[f64], g: &mut [f64]| -> FunctionCallResult {
        nlp.cost_grad(u, g);
        Ok(())
    };
    let ev = Evaluator::new(nlp);
    let f1 = |u: &[f64], out: &mut [f64]| -> FunctionCallResult {
        ev.values(u, out);
        Ok(())
    };
    let jf1_tr = |u: &[f64], d: &[f64], res: &mut [f64]| -> FunctionCallResult {
        ev.jac_tr(u, d, res);
        Ok(())
    };
    let c_max = vec![0.0; n1];
    let set_c = Rectangle::new(None, Some(&c_max[..]));
    let y_min = vec![0.0; n1];
    let y_max = vec![1e9; n1];
    let set_y = Rectangle::new(Some(&y_min[..]), Some(&y_max[..]));
    let factory = AlmFactory::new(
        f,
        df,
        Some(f1),
        Some(jf1_tr),
        NO_MAPPING,
        NO_JACOBIAN_MAPPING,
        Some(Rectangle::new(None, Some(&c_max[..]))),
        0,
    );
    let bounds = Rectangle::new(Some(&nlp.lo[..]), Some(&nlp.hi[..]));
    let problem = AlmProblem::new(
        bounds,
        Some(set_c),
        Some(set_y),
        |u: &[f64], xi: &[f64], c: &mut f64| factory.psi(u, xi, c),
        |u: &[f64], xi: &[f64], g: &mut [f64]| factory.d_psi(u, xi, g),
        Some(f1),
        NO_MAPPING,
        n1,
        0,
    );
    let panoc_cache = PANOCCache::new(n, cfg.tolerance, 5);
    let mut cache = AlmCache::new(panoc_cache, n1, 0);
    let mut opt = AlmOptimizer::new(&mut cache, problem)
        .with_max_outer_iterations(cfg.max_outer)
        .with_max_inner_iterations(cfg.max_inner)
        .with_delta_tolerance(cfg.feasibility_tol)
        .with_epsilon_tolerance(cfg.tolerance)
        .with_initial_inner_tolerance(1e-2)
        .with_initial_penalty(cfg.initial_penalty)
        .with_penalty_update_factor(5.0);
    let (outer, inner) = match opt.solve(&mut u) {
        Ok(st) => (st.num_outer_iterations(), st.num_inner_iterations()),
        Err(_) => (cfg.max_outer, 0),
    };
    // PANOC keeps u in the box; clamp against rounding all the same.
    for (j, uj) in u.iter_mut().enumerate() {
        *uj = uj.clamp(nlp.lo[j], nlp.hi[j]);
    }
    SolveResult {
        cost: nlp.cost(&u),
        max_violation: nlp.max_violation(&u),
        kappa: u,
        outer_iterations: outer,
        inner_iterations: inner,
    }
}
