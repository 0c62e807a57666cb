//! The ARMTD NLP in `kappa` (the normalised `k`): minimise the separable quadratic
//! objective over the box `[lo, hi]` subject to the collision constraints
//! `g_i(kappa) <= 0`, solved by optimization_engine's augmented Lagrangian with PANOC inner
//! solves (`F1 = g`, `C = {y <= 0}`). Deterministic: fixed iteration limits, no time limit.

use super::constraints::CollisionConstraint;
use super::reach::LinkReach;
use nalgebra::Vector3;
use optimization_engine::alm::{AlmCache, AlmFactory, AlmOptimizer, AlmProblem, NO_JACOBIAN_MAPPING, NO_MAPPING};
use optimization_engine::constraints::Rectangle;
use optimization_engine::panoc::PANOCCache;
use optimization_engine::FunctionCallResult;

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
    let f1 = |u: &[f64], out: &mut [f64]| -> FunctionCallResult {
        nlp.constraints(u, out, None);
        Ok(())
    };
    let jf1_tr = |u: &[f64], d: &[f64], res: &mut [f64]| -> FunctionCallResult {
        let mut vals = vec![0.0; n1];
        let mut jac = vec![0.0; n1 * n];
        nlp.constraints(u, &mut vals, Some(&mut jac));
        for k in 0..n {
            res[k] = (0..n1).map(|i| jac[i * n + k] * d[i]).sum();
        }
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
