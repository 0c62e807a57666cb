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

/// `cases` planning problems from `seed`: scene `i`, the straight-line policy driven for a
/// few steps towards the goal (so the arm moves), its plan's configuration at `t_p` as the
/// reference. Each case is planned once untimed, then timed (cold start, deterministic).
pub fn bench_plan(cases: usize, seed: u64) -> PlanBench {
    let cfg = ArmTaskConfig::default();
    let robot = panda();
    let a = robot.limits.qdd_max.clone().expect("the Panda has acceleration limits");
    let (mut total, mut reach, mut cons, mut nlp, mut ver, mut ncons) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut found, mut nlp_found, mut brake, mut brake_none, mut refused) = (0, 0, 0, 0, 0);
    for i in 0..cases as u64 {
        let scene = TaskScene::generate(seed, i, &cfg);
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
