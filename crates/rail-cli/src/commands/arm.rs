//! `rail verify`, `rail plan` and `rail arm eval`: the arm verifier, the ARMTD backup
//! planner and the arm task (libraries: rail-robot, rail-plan, rail-arm).

use super::{OrBad, Result};
use crate::cli::{ArmEvalArgs, ArmPolicyArg, FilterArg, PlanArgs, VerifyArgs};
use crate::{arm_cmd, output, plan_cmd, verify_cmd};
use std::process::ExitCode;

pub fn plan(
    PlanArgs {
        scene,
        state,
        reference,
        goal,
        dt,
        plan_steps,
        accel_bound,
    }: PlanArgs,
) -> Result<ExitCode> {
    let cfg = rail_plan::arm::ArmPlannerConfig {
        dt,
        plan_steps,
        accel_bound,
        warm_start: false,
        ..Default::default()
    };
    match plan_cmd::run(&scene, &state, reference.as_deref(), goal.as_deref(), cfg) {
        Ok(out) => {
            println!("{out}");
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Err(anyhow::anyhow!("{e}")),
    }
}

pub fn eval(
    ArmEvalArgs {
        scenes,
        seed,
        policy,
        filter,
        max_steps,
        k_centres,
        out,
        force,
        realtime,
        time_scale,
    }: ArmEvalArgs,
) -> Result<ExitCode> {
    let k_centres = arm_cmd::parse_k_centres(&k_centres).or_bad()?;
    if let Some(out) = &out {
        output::check_out_file("out", out, force).or_bad()?;
    }
    let policy = match policy {
        ArmPolicyArg::Straight => rail_arm::ArmPolicyKind::Straight,
        ArmPolicyArg::Backup => rail_arm::ArmPolicyKind::Backup,
    };
    let filter = match filter {
        FilterArg::Rail => rail_arm::FilterKind::Rail,
        FilterArg::None => rail_arm::FilterKind::None,
    };
    if !realtime && time_scale != 1.0 {
        anyhow::bail!("--time-scale applies to --realtime only");
    }
    if realtime && filter != rail_arm::FilterKind::Rail {
        anyhow::bail!("--realtime runs the RAIL filter beside the arm: it needs --filter rail");
    }
    let scale = realtime.then_some(time_scale);
    let (r, rt, text) = arm_cmd::eval(scenes, seed, policy, filter, max_steps, k_centres, scale).or_bad()?;
    if let Some(out) = &out {
        let json = match rt {
            Some(rt) => serde_json::to_string_pretty(&serde_json::json!({"report": r, "realtime": rt})),
            None => serde_json::to_string_pretty(&r),
        }
        .expect("report serialises");
        if let Err(e) = output::write_atomic(out, json.as_bytes()) {
            anyhow::bail!("--out {}: {e}", out.display());
        }
    }
    println!("{text}");
    Ok(ExitCode::SUCCESS)
}

pub fn verify(VerifyArgs { scene, plan, verifier }: VerifyArgs) -> Result<ExitCode> {
    match verify_cmd::run(&scene, &plan, verifier.config()) {
        Ok(out) => {
            println!("{out}");
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Err(anyhow::anyhow!("{e}")),
    }
}
