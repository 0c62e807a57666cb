//! `rail arm eval` and `rail bench plan`: thin over rail-arm.

use rail_arm::bench::{bench_plan, PlanBench};
use rail_arm::{evaluate, ArmPolicyKind, ArmReport, ArmTaskConfig, FilterKind};

/// `--k-centres`: `none` or a comma-separated list of numbers in [0, 1].
pub fn parse_k_centres(text: &str) -> Result<Vec<f64>, String> {
    if text.trim() == "none" {
        return Ok(Vec::new());
    }
    text.split(',')
        .enumerate()
        .map(|(i, x)| match x.trim().parse::<f64>() {
            Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
            _ => Err(format!(
                "--k-centres: item {i} ({x:?}) must be a number in [0, 1], or the whole value \"none\""
            )),
        })
        .collect()
}

/// Evaluate and format the one-line table.
pub fn eval(
    scenes: usize,
    seed: u64,
    policy: ArmPolicyKind,
    filter: FilterKind,
    max_steps: usize,
    k_centres: Vec<f64>,
    realtime: Option<f64>,
) -> Result<(ArmReport, Option<rail_arm::RealtimeSummary>, String), rail_arm::task::ArmTaskError> {
    let cfg = ArmTaskConfig {
        max_steps,
        k_centres,
        ..ArmTaskConfig::default()
    };
    let (r, realtime) = match realtime {
        Some(scale) => {
            let (r, rt) = rail_arm::evaluate_realtime(scenes, seed, policy, &cfg, scale)?;
            (r, Some(rt))
        }
        None => (evaluate(scenes, seed, policy, filter, &cfg)?, None),
    };
    let method = format!(
        "{}{}",
        match policy {
            ArmPolicyKind::Straight => "straight",
            ArmPolicyKind::Backup => "backup",
        },
        if filter == FilterKind::Rail { "+rail" } else { "" }
    );
    let us = |x: Option<u64>| x.map_or("-".to_string(), |v| v.to_string());
    let text = format!(
        "arm: Panda, {} boxes, {scenes} scenes, seed {seed}, max {max_steps} steps of {} s\n{:<14} {:>8} {:>8} {:>8} {:>9} {:>14} {:>18} {:>19} {:>13}\n{:<14} {:>8.1} {:>8.2} {:>8.1} {:>9.1} {:>14.1} {:>18} {:>19} {:>13}",
        cfg.n_boxes,
        cfg.dt,
        "method",
        "Succ %",
        "Col %",
        "SSucc %",
        "Horizon",
        "interventions",
        "filter us p50/p99",
        "planner us p50/p99",
        "planner NLP %",
        method,
        r.success_rate,
        r.collision_rate,
        r.safe_success_rate,
        r.mean_horizon,
        r.interventions_per_episode,
        format!("{}/{}", us(r.filter_step_us_median), us(r.filter_step_us_p99)),
        format!("{}/{}", us(r.planner_us_median), us(r.planner_us_p99)),
        r.planner_nlp_rate.map_or("-".to_string(), |v| format!("{v:.1}")),
    );
    let text = match &realtime {
        Some(rt) => format!(
            "{text}\nreal time x{}: the filter on its own thread, one action every {:.1} ms; answer latency (policy + filter) p50/p99 {}/{} us against a deadline of {} us per head; {} answers on time, {} chunks ran the backup plan because the answer was late (paper: 0.42 s per plan)",
            rt.time_scale,
            cfg.dt / rt.time_scale * 1e3,
            us(rt.latency_us_median),
            us(rt.latency_us_p99),
            rt.deadline_us,
            rt.answers_on_time,
            rt.late
        ),
        None => text,
    };
    Ok((r, realtime, text))
}

pub fn bench(cases: usize, seed: u64) -> (PlanBench, String) {
    let b = bench_plan(cases, seed);
    let text = format!(
        "plan: Panda, {} boxes near the straight path, moving state, reference at t_p, one thread, {} cases (seed {seed})\n\
         median {} us, p99 {} us (reachable sets {} us, constraints {} us ({} of them), NLP {} us, verifier {} us; medians)\n\
         found {:.1} % (braking certified {:.1} %, NLP plan certified {:.1} %); braking certified but nothing returned: {}; NLP answer clear but refused by the verifier: {}",
        b.boxes,
        b.cases,
        b.median_us,
        b.p99_us,
        b.median_reach_us,
        b.median_constraints_us,
        b.median_constraints,
        b.median_nlp_us,
        b.median_verify_us,
        b.found_rate,
        b.braking_rate,
        b.nlp_rate,
        b.braking_certified_but_none,
        b.nlp_refused_by_verifier
    );
    (b, text)
}
