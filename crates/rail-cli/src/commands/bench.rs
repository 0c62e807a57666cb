//! `rail bench plan|verify|policy`: medians, never part of the tests.

use super::{OrBad, Result};
use crate::cli::{BenchPlanArgs, BenchPolicyArgs, BenchVerifyArgs};
use crate::{arm_cmd, bench};
use std::process::ExitCode;

pub fn policy(
    BenchPolicyArgs {
        checkpoint,
        steps,
        iters,
    }: BenchPolicyArgs,
) -> Result<ExitCode> {
    let base = rail_policy::load_policy(&checkpoint)
        .map_err(|e| format!("--checkpoint {}: {e}", checkpoint.display()))
        .or_bad()?;
    let history: Vec<Vec<f32>> = vec![vec![0.5; base.obs_dim()]; base.n_obs_steps()];
    println!(
        "policy: {} ({}), chunks of {} actions, one plan per call, one thread, {iters} runs each",
        base.kind(),
        checkpoint.display(),
        base.chunk_len()
    );
    println!(
        "{:>10} {:>11} {:>9} {:>9}",
        "DDIM steps", "median ms", "p10 ms", "p90 ms"
    );
    // Policies without sampling steps are timed once, whatever --steps says.
    let steps: Vec<Option<usize>> = match base.num_inference_steps() {
        Some(_) => steps.into_iter().map(Some).collect(),
        None => vec![None],
    };
    let mut p = base;
    for n in steps {
        if let Some(n) = n {
            p.set_num_inference_steps(n)
                .map_err(|e| format!("--steps {n}: {e}"))
                .or_bad()?;
        }
        // One untimed plan first: the first call of a process pays for allocations.
        p.predict_chunk(&history, u64::MAX).expect("shapes from the checkpoint");
        let mut t: Vec<f64> = (0..iters)
            .map(|i| {
                let t0 = std::time::Instant::now();
                std::hint::black_box(p.predict_chunk(&history, i as u64).expect("shapes from the checkpoint"));
                t0.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        t.sort_by(f64::total_cmp);
        let q = |f: f64| t[((t.len() - 1) as f64 * f).round() as usize];
        let label = n.map_or("-".to_string(), |n| n.to_string());
        println!("{:>10} {:>11.1} {:>9.1} {:>9.1}", label, q(0.5), q(0.1), q(0.9));
    }
    Ok(ExitCode::SUCCESS)
}

pub fn verify(
    BenchVerifyArgs {
        iters,
        seed,
        partitions,
        refine,
    }: BenchVerifyArgs,
) -> Result<ExitCode> {
    let mut configs: Vec<(usize, usize)> = partitions.iter().map(|&p| (p, 0)).collect();
    configs.push((1, refine));
    let rows = bench::bench_verify(
        seed,
        iters,
        &configs,
        &[rail_sets::ArcEnclosure::Taylor, rail_sets::ArcEnclosure::Rectangle],
    );
    println!("verify: Panda, 16 steps at dt = 0.05 s, 10 near-miss boxes, one thread, {iters} runs each");
    println!(
        "{:>10} {:>6} {:>10} {:>11} {:>9} {:>9} {:>10} {:>14}",
        "partitions", "refine", "arc", "median us", "p10 us", "p90 us", "certified", "x paper 0.42s"
    );
    for r in &rows {
        println!(
            "{:>10} {:>6} {:>10} {:>11.1} {:>9.1} {:>9.1} {:>10} {:>14.0}",
            r.partitions, r.refine, r.arc, r.median_us, r.p10_us, r.p90_us, r.certified, r.speedup_vs_paper
        );
    }
    Ok(ExitCode::SUCCESS)
}

pub fn plan(BenchPlanArgs { cases, seed, cases_out }: BenchPlanArgs) -> Result<ExitCode> {
    let (_, text) = arm_cmd::bench(cases, seed);
    println!("{text}");
    if let Some(path) = cases_out {
        let json = serde_json::to_string(&rail_arm::bench::bench_cases(cases, seed))?;
        std::fs::write(&path, json).map_err(|e| anyhow::anyhow!("--cases-out {}: {e}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
