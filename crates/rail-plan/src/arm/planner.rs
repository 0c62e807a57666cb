//! The ARMTD backup planner: objective, braking fallback, the NLP, and the one contract.
//!
//! **Objective** (paper Sec. IV-B, the projection RAIL uses): the backup plan's configuration
//! at `t_p` as close as possible to the policy's plan at the same time (`Reference`); with
//! no reference, to a goal configuration (`Goal`); with neither, stop as fast as the family
//! allows (`Stop`: the braking-only member).
//!
//! **One contract.** Every plan returned has been certified by rail-robot's
//! [`HeadPlanVerifier`] on the same scene; anything else is refused. The braking-only member
//! (`k = -qd0 / t_p`, stop at `t_p`) is always tried first, so whenever braking at once is
//! certified a plan is returned. The braking plan is ARMTD's fail-safe manoeuvre: every joint
//! decelerates at once to rest at the same knot, as fast as the acceleration bound allows
//! ([`ArmFamily::fastest_stop`]); its `k` is reported as those decelerations. The reachable
//! sets and the NLP only guide the search.

use super::constraints::constraints_from;
use super::family::ArmFamily;
use super::reach::{inflated_obstacles, KBox, NearReach, ReachConfig};
use super::solve::{solve, Nlp, SolveConfig};
use super::PlanError;
use rail_robot::cull::Cull;
use rail_robot::{HeadPlan, HeadPlanVerifier, Scene, VerifierConfig};
use rail_sets::OrientedBox;
use std::sync::Arc;
use std::time::Instant;

/// What the backup plan should approach at `t_p`.
#[derive(Clone, Debug, PartialEq)]
pub enum ArmTarget {
    /// Stop as fast as possible.
    Stop,
    /// The policy's planned configuration at `t_p` (RAIL's projection).
    Reference(Vec<f64>),
    /// A goal configuration.
    Goal(Vec<f64>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct ArmPlannerConfig {
    /// Knot spacing (the policy's dt).
    pub dt: f64,
    /// Steps of the planning phase (`t_p = plan_steps dt`; default the filter's T_a = 16).
    pub plan_steps: usize,
    /// Steps of the braking phase; `None`: the shortest that stops every joint from its
    /// velocity limit.
    pub brake_steps: Option<usize>,
    /// Acceleration bound of the family and of the plans; `None`: the robot's limits.
    pub accel_bound: Option<Vec<f64>>,
    /// Half width of `K` per joint, as the joint displacement it allows at `t_f` (rad):
    /// the sliceable factor's span (ARMTD keeps it small so the sets stay tight).
    pub k_span: f64,
    /// Where K is centred, tried in order: `k_stop + lambda (k* - k_stop)` for each lambda
    /// (1: at k*, the member that reaches the target at t_p; 0: at the member that stops at
    /// t_p). The first certified plan is returned.
    pub k_centres: Vec<f64>,
    /// Clearance the NLP asks of the planner's own sets (m).
    pub margin: f64,
    pub reach: ReachConfig,
    pub solve: SolveConfig,
    pub verifier: VerifierConfig,
    /// Start the NLP from the previous solution (the filter's re-plans); off for one-shot use.
    pub warm_start: bool,
}

impl Default for ArmPlannerConfig {
    fn default() -> Self {
        ArmPlannerConfig {
            dt: 0.05,
            plan_steps: 16,
            brake_steps: None,
            accel_bound: None,
            k_span: 0.05,
            k_centres: vec![1.0, 0.3],
            margin: 0.005,
            reach: ReachConfig::default(),
            solve: SolveConfig::default(),
            verifier: VerifierConfig {
                stop_at_first: true,
                ..VerifierConfig::default()
            },
            warm_start: true,
        }
    }
}

/// A certified backup plan.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmBackup {
    /// Knots from the given state to rest, certified by the verifier.
    pub plan: HeadPlan,
    pub k: Vec<f64>,
    /// The braking-only member (the NLP's plan was not found or not certified).
    pub braking: bool,
}

/// What one call did, for telemetry and the benchmarks.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlanOutcome {
    pub backup: Option<ArmBackup>,
    /// Was the braking-only member certified?
    pub braking_certified: bool,
    /// Did the NLP run, and was its plan certified?
    pub nlp_ran: bool,
    pub nlp_certified: bool,
    /// Constraints after culling (of the last attempt).
    pub n_constraints: usize,
    /// K boxes tried (see [`ArmPlannerConfig::k_centres`]).
    pub nlp_attempts: usize,
    /// Largest constraint value at the NLP's answer (<= 0: clear in the planner's sets).
    pub nlp_violation: f64,
    /// Time in reachable sets + constraints + NLP (us), and in the whole call.
    pub solve_us: u64,
    /// Parts of `solve_us` (summed over the attempts): reachable sets, constraint set-up, the
    /// NLP itself.
    pub reach_us: u64,
    pub constraints_us: u64,
    pub nlp_us: u64,
    /// Time in the verifier (us).
    pub verify_us: u64,
    pub elapsed_us: u64,
}

/// The planner bound to one scene.
#[derive(Clone)]
pub struct ArmPlanner {
    /// The verifier that certifies every plan returned; it owns the scene.
    verifier: HeadPlanVerifier,
    family: ArmFamily,
    cfg: ArmPlannerConfig,
    last_k: Option<Vec<f64>>,
    /// rail-robot's cull for this robot and the obstacles grown by the margin: which links
    /// get reachable sets in which window ([`reachable_sets_near`]).
    cull: Cull,
    inflated: Vec<OrientedBox>,
}

/// The verifier on `scene` (one place, so the contract has one checker).
fn verifier(scene: Arc<Scene>, cfg: &VerifierConfig) -> Result<HeadPlanVerifier, PlanError> {
    HeadPlanVerifier::new(scene, *cfg).map_err(|e| PlanError::new("verifier", e.to_string()))
}

impl ArmPlanner {
    /// A planner on `scene` (a `Scene` or a shared `Arc<Scene>`).
    pub fn new(scene: impl Into<Arc<Scene>>, cfg: ArmPlannerConfig) -> Result<Self, PlanError> {
        let scene: Arc<Scene> = scene.into();
        let mut family = ArmFamily::for_robot(&scene.robot, cfg.dt, cfg.plan_steps, cfg.accel_bound.clone())?;
        if let Some(b) = cfg.brake_steps {
            family = ArmFamily::new(cfg.dt, cfg.plan_steps, b, family.accel_bound)?;
        }
        if !(cfg.k_span.is_finite() && cfg.k_span >= 0.0) {
            return Err(PlanError::new("k_span", "must be a finite number >= 0"));
        }
        if let Some(i) = cfg
            .k_centres
            .iter()
            .position(|l| !(l.is_finite() && (0.0..=1.0).contains(l)))
        {
            return Err(PlanError::new(format!("k_centres[{i}]"), "must be in [0, 1]"));
        }
        if !(cfg.margin.is_finite() && cfg.margin >= 0.0) {
            return Err(PlanError::new("margin", "must be a finite number >= 0"));
        }
        let cull = Cull::new(&scene.robot, &scene.base);
        let inflated = inflated_obstacles(&scene.obstacles, cfg.margin);
        Ok(ArmPlanner {
            verifier: verifier(scene, &cfg.verifier)?,
            family,
            cfg,
            last_k: None,
            cull,
            inflated,
        })
    }

    pub fn scene(&self) -> &Scene {
        self.verifier.scene()
    }
    /// The verifier every returned plan passed (the planner's `cfg.verifier` on its scene).
    pub fn verifier(&self) -> &HeadPlanVerifier {
        &self.verifier
    }
    pub fn family(&self) -> &ArmFamily {
        &self.family
    }
    pub fn config(&self) -> &ArmPlannerConfig {
        &self.cfg
    }
    /// Forget the warm start.
    pub fn reset(&mut self) {
        self.last_k = None;
    }

    /// Is `plan` certified on this planner's scene?
    pub fn certified(&self, plan: &HeadPlan) -> bool {
        self.verifier.verify(plan).safe
    }

    /// The braking-only member from `(q0, qd0)` (the plan [`ArmPlanner::plan`] tries first), for
    /// callers that want to know why it was refused.
    /// `None` where its knots are not a valid plan (an overflow).
    pub fn braking_plan(&self, q0: &[f64], qd0: &[f64]) -> Option<HeadPlan> {
        self.family.fastest_stop(q0, qd0).ok().map(|p| p.0)
    }

    fn check_state(&self, q0: &[f64], qd0: &[f64], target: &ArmTarget) -> Result<(), PlanError> {
        let n = self.scene().robot.n_joints;
        let target_vec = match target {
            ArmTarget::Stop => None,
            ArmTarget::Reference(r) => Some(("reference", r)),
            ArmTarget::Goal(g) => Some(("goal", g)),
        };
        for (name, v) in [("q", q0), ("qd", qd0)]
            .into_iter()
            .chain(target_vec.map(|(n, v)| (n, &v[..])))
        {
            if v.len() != n {
                return Err(PlanError::new(
                    name,
                    format!("expected {n} joint values, got {}", v.len()),
                ));
            }
            if let Some(j) = v.iter().position(|x| !x.is_finite()) {
                return Err(PlanError::new(format!("{name}[{j}]"), "must be a finite number"));
            }
        }
        Ok(())
    }

    /// A certified backup plan from `(q0, qd0)` towards `target`, or none.
    pub fn plan(&mut self, q0: &[f64], qd0: &[f64], target: &ArmTarget) -> Result<PlanOutcome, PlanError> {
        self.check_state(q0, qd0, target)?;
        let t_start = Instant::now();
        let ver = &self.verifier;
        let scene = ver.scene();
        let fam = &self.family;
        let mut out = PlanOutcome::default();
        // 1. Braking at once, always tried first (knots that overflow are not a plan).
        let brake = fam.fastest_stop(q0, qd0).ok();
        let t_v = Instant::now();
        out.braking_certified = brake.as_ref().is_some_and(|(p, _)| ver.verify(p).safe);
        out.verify_us += t_v.elapsed().as_micros() as u64;
        let q_target = match target {
            ArmTarget::Stop => None,
            ArmTarget::Reference(r) | ArmTarget::Goal(r) => Some(r.clone()),
        };
        // 2. The NLP towards the target, inside the joint-limit box. K is a small box (its
        // span keeps the sets tight, as ARMTD's) centred on the way from the stopping member
        // (`k = -qd0 / t_p`) to k* (the member whose q(t_p) is the target): at k* first, then
        // nearer the stop, until a plan is certified.
        if let (Some(qt), Some(lbox)) = (q_target, fam.limit_box(q0, qd0, &scene.robot.limits)) {
            out.nlp_ran = true;
            let t_solve = Instant::now();
            let n = q0.len();
            let tp = fam.t_p();
            let b_tf = fam.coeffs(0.0, 0.0, fam.t_f()).1;
            let r = if b_tf > 0.0 { self.cfg.k_span / b_tf } else { 0.0 };
            let k_star: Vec<f64> = (0..n)
                .map(|j| (2.0 * (qt[j] - q0[j] - qd0[j] * tp) / (tp * tp)).clamp(lbox[j].0, lbox[j].1))
                .collect();
            let k_stop: Vec<f64> = (0..n).map(|j| (-qd0[j] / tp).clamp(lbox[j].0, lbox[j].1)).collect();
            for (attempt, &lambda) in self.cfg.k_centres.iter().enumerate() {
                let mut kbox = KBox {
                    center: vec![0.0; n],
                    radius: vec![0.0; n],
                };
                for j in 0..n {
                    let c = k_stop[j] + lambda * (k_star[j] - k_stop[j]);
                    let (lo, hi) = ((c - r).max(lbox[j].0), (c + r).min(lbox[j].1));
                    kbox.center[j] = 0.5 * (lo + hi);
                    kbox.radius[j] = 0.5 * (hi - lo);
                }
                // Window by window: the sets of the links the cull flags, then their
                // constraints; a constraint no kappa in K satisfies ends the attempt (the NLP
                // has no solution in this K: try the next).
                let mut builder = NearReach::new(
                    &scene.robot,
                    &scene.base,
                    fam,
                    q0,
                    qd0,
                    &kbox,
                    &self.cfg.reach,
                    &self.cull,
                    &self.inflated,
                );
                let (mut reach, mut cons) = (Vec::new(), Vec::new());
                let mut feasible = true;
                for w in 0..builder.n_windows() {
                    let t_r = Instant::now();
                    let from = reach.len();
                    builder.window(w, &mut reach);
                    let t_c = Instant::now();
                    out.reach_us += (t_c - t_r).as_micros() as u64;
                    feasible = constraints_from(
                        &reach,
                        from,
                        &scene.obstacles,
                        &self.inflated,
                        self.cfg.margin,
                        true,
                        &mut cons,
                    );
                    out.constraints_us += t_c.elapsed().as_micros() as u64;
                    if !feasible {
                        break;
                    }
                }
                out.n_constraints = cons.len();
                if !feasible {
                    out.nlp_attempts += 1;
                    out.nlp_violation = f64::INFINITY;
                    continue;
                }
                // q(t_p) = q0 + qd0 t_p + (c + r kappa) t_p^2 / 2.
                let nlp = Nlp {
                    obj_a: (0..n)
                        .map(|j| q0[j] + qd0[j] * tp + kbox.center[j] * tp * tp / 2.0)
                        .collect(),
                    obj_b: (0..n).map(|j| kbox.radius[j] * tp * tp / 2.0).collect(),
                    target: qt.clone(),
                    weights: vec![1.0; n],
                    lo: vec![-1.0; n],
                    hi: vec![1.0; n],
                    reach: &reach,
                    cons: &cons,
                };
                let init = match (&self.last_k, self.cfg.warm_start && attempt == 0) {
                    (Some(k), true) => kbox.kappa_of(k),
                    // Cold: the point of K nearest k*.
                    _ => kbox.kappa_of(&k_star),
                };
                let t_n = Instant::now();
                let sol = solve(&nlp, &init, &self.cfg.solve);
                out.nlp_us += t_n.elapsed().as_micros() as u64;
                out.nlp_attempts += 1;
                out.nlp_violation = sol.max_violation;
                if sol.max_violation > self.cfg.solve.feasibility_tol {
                    continue;
                }
                let k = kbox.k_of(&sol.kappa);
                let Ok(plan) = fam.plan(q0, qd0, &k) else {
                    continue;
                };
                let t_v = Instant::now();
                let safe = ver.verify(&plan).safe;
                out.verify_us += t_v.elapsed().as_micros() as u64;
                if safe {
                    out.nlp_certified = true;
                    self.last_k = Some(k.clone());
                    out.backup = Some(ArmBackup {
                        plan,
                        k,
                        braking: false,
                    });
                    break;
                }
            }
            out.solve_us = t_solve.elapsed().as_micros() as u64;
        }
        if out.backup.is_none() && out.braking_certified {
            if let Some((plan, k)) = brake {
                out.backup = Some(ArmBackup { plan, k, braking: true });
            }
        }
        out.elapsed_us = t_start.elapsed().as_micros() as u64;
        Ok(out)
    }
}
