//! `rail bench plan`: time one backup plan on the Panda among 10 boxes near the arm, one
//! thread, in the situation the filter calls it in (moving, with the policy's reference).

use crate::model::ArmState;
use crate::task::{ArmTaskConfig, StraightPolicy, TaskScene};
use rail_plan::arm::{ArmPlanner, ArmPlannerConfig, ArmTarget};
use rail_robot::panda;
use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanBench {
    pub cases: usize,
    pub boxes: usize,
    /// Whole planner call (braking check, sets, constraints, NLP, verification), us.
    pub median_us: u64,
    pub p99_us: u64,
    pub median_reach_us: u64,
    pub median_constraints_us: u64,
    pub median_nlp_us: u64,
    pub median_verify_us: u64,
    pub median_constraints: usize,
    /// % of cases with a certified plan; with the NLP's plan; with braking certified.
    pub found_rate: f64,
    pub nlp_rate: f64,
    pub braking_rate: f64,
    /// Cases where braking was certified but nothing was returned (must be 0).
    pub braking_certified_but_none: usize,
    /// Cases where the NLP's answer was clear in the planner's own sets but the verifier
    /// refused it.
    pub nlp_refused_by_verifier: usize,
}

fn median<T: Copy + Ord>(v: &mut [T]) -> T {
    v.sort_unstable();
    v[v.len() / 2]
}

/// Case `i` of `seed`: scene `i`, the straight-line policy driven for a few steps towards
/// the goal (so the arm moves), its plan's configuration at `t_p` as the reference.
fn bench_case(seed: u64, i: u64, cfg: &ArmTaskConfig) -> (TaskScene, ArmState, ArmTarget) {
    let robot = panda();
    let a = robot.limits.qdd_max.clone().expect("the Panda has acceleration limits");
    let scene = TaskScene::generate(seed, i, cfg);
    let pol = StraightPolicy {
        goal: scene.goal.clone(),
        dt: cfg.dt,
        horizon: cfg.plan_horizon,
        vmax: robot.limits.qd_max.iter().map(|v| v * cfg.speed_fraction).collect(),
        amax: a.iter().map(|x| x * cfg.accel_fraction).collect(),
    };
    let start = ArmState {
        q: scene.start.clone(),
        qd: vec![0.0; 7],
    };
    let s = pol.rollout(&start)[4].clone();
    let plan = pol.rollout(&s);
    let target = ArmTarget::Reference(plan[cfg.action_horizon - 1].q.clone());
    (scene, s, target)
}

/// One case of [`bench_plan`] as data, for timing another implementation on the same
/// problem (scripts/bench-peer-zonopy.py): the state, the reference, the boxes, the family's
/// times, and rail's planner time on it (median of 11 calls after one untimed).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanCase {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub reference: Vec<f64>,
    /// Boxes: centre, half extents, rotation matrix rows.
    pub obstacles: Vec<CaseBox>,
    pub dt: f64,
    pub t_p: f64,
    pub t_f: f64,
    pub k_span: f64,
    pub rail_us_median: u64,
    pub found: bool,
    pub nlp_certified: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CaseBox {
    pub center: [f64; 3],
    pub half: [f64; 3],
    pub rot: [[f64; 3]; 3],
}

/// The first `cases` cases of [`bench_plan`] with `seed`, as data.
pub fn bench_cases(cases: usize, seed: u64) -> Vec<PlanCase> {
    let cfg = ArmTaskConfig::default();
    (0..cases as u64)
        .map(|i| {
            let (scene, s, target) = bench_case(seed, i, &cfg);
            let pcfg = ArmPlannerConfig {
                warm_start: false,
                ..ArmPlannerConfig::default()
            };
            let vs = scene.verifier_scene();
            let mut planner = ArmPlanner::new(vs.clone(), pcfg).expect("valid planner config");
            let _ = planner.plan(&s.q, &s.qd, &target);
            let mut t: Vec<u64> = (0..11)
                .map(|_| planner.plan(&s.q, &s.qd, &target).expect("valid state").elapsed_us)
                .collect();
            let out = planner.plan(&s.q, &s.qd, &target).expect("valid state");
            let fam = planner.family();
            let ArmTarget::Reference(reference) = target else {
                unreachable!("bench cases carry a reference")
            };
            PlanCase {
                q: s.q.clone(),
                qd: s.qd.clone(),
                reference,
                obstacles: vs
                    .obstacles
                    .iter()
                    .map(|b| CaseBox {
                        center: (*b.center()).into(),
                        half: (*b.half_extents()).into(),
                        rot: std::array::from_fn(|r| std::array::from_fn(|c| b.rotation()[(r, c)])),
                    })
                    .collect(),
                dt: fam.dt,
                t_p: fam.t_p(),
                t_f: fam.t_f(),
                k_span: planner.config().k_span,
                rail_us_median: median(&mut t),
                found: out.backup.is_some(),
                nlp_certified: out.nlp_certified,
            }
        })
        .collect()
}

/// `cases` planning problems from `seed` ([`bench_case`]). Each case is planned once
/// untimed, then timed (cold start, deterministic).
pub fn bench_plan(cases: usize, seed: u64) -> PlanBench {
    let cfg = ArmTaskConfig::default();
    let (mut total, mut reach, mut cons, mut nlp, mut ver, mut ncons) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut found, mut nlp_found, mut brake, mut brake_none, mut refused) = (0, 0, 0, 0, 0);
    for i in 0..cases as u64 {
        let (scene, s, target) = bench_case(seed, i, &cfg);
        let pcfg = ArmPlannerConfig {
            warm_start: false,
            ..ArmPlannerConfig::default()
        };
        let mut planner = ArmPlanner::new(scene.verifier_scene(), pcfg).expect("valid planner config");
        let _ = planner.plan(&s.q, &s.qd, &target);
        let out = planner.plan(&s.q, &s.qd, &target).expect("valid state");
        total.push(out.elapsed_us);
        reach.push(out.reach_us);
        cons.push(out.constraints_us);
        nlp.push(out.nlp_us);
        ver.push(out.verify_us);
        ncons.push(out.n_constraints);
        found += usize::from(out.backup.is_some());
        nlp_found += usize::from(out.nlp_certified);
        brake += usize::from(out.braking_certified);
        brake_none += usize::from(out.braking_certified && out.backup.is_none());
        refused += usize::from(
            out.nlp_ran && !out.nlp_certified && out.nlp_violation <= planner.config().solve.feasibility_tol,
        );
    }
    let pct = |x: usize| 100.0 * x as f64 / cases.max(1) as f64;
    let p99 = {
        let mut t = total.clone();
        t.sort_unstable();
        t[((0.99 * (t.len() - 1) as f64).round() as usize).min(t.len() - 1)]
    };
    PlanBench {
        cases,
        boxes: cfg.n_boxes,
        median_us: median(&mut total),
        p99_us: p99,
        median_reach_us: median(&mut reach),
        median_constraints_us: median(&mut cons),
        median_nlp_us: median(&mut nlp),
        median_verify_us: median(&mut ver),
        median_constraints: median(&mut ncons),
        found_rate: pct(found),
        nlp_rate: pct(nlp_found),
        braking_rate: pct(brake),
        braking_certified_but_none: brake_none,
        nlp_refused_by_verifier: refused,
    }
}
