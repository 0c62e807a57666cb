//! `rail plan`: ARMTD backup plans for arm states, JSON in, JSON out. Every plan printed
//! with `"found": true` was certified by the same verifier `rail verify` runs.

use crate::input::{one_or_many, read_json, InputError};
use crate::verify_cmd::load_scene;
use rail_plan::arm::{ArmPlanner, ArmPlannerConfig, ArmTarget};
use rail_robot::PlanSpec;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `{"q": [...], "qd": [...]}`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSpec {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
}

/// `{"q": [...]}`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalSpec {
    pub q: Vec<f64>,
}

#[derive(Serialize)]
pub struct PlanOut {
    pub found: bool,
    pub plan: Option<PlanSpec>,
    pub k: Option<Vec<f64>>,
    /// The braking plan (the NLP's plan was not found or not certified).
    pub braking: bool,
    pub solve_us: u64,
    pub elapsed_us: u64,
}

/// The reference plan's configuration at `t_p` (its knot nearest to `t_p`, the last one if it
/// is shorter).
fn reference_at(spec: &PlanSpec, n: usize, t_p: f64, path: &Path, prefix: &str) -> Result<Vec<f64>, InputError> {
    if !(spec.dt.is_finite() && spec.dt > 0.0) {
        return Err(InputError::new(
            path,
            format!("{prefix}dt: must be a finite number > 0"),
        ));
    }
    if spec.q.is_empty() {
        return Err(InputError::new(path, format!("{prefix}q: needs at least one knot")));
    }
    for (i, row) in spec.q.iter().enumerate() {
        if row.len() != n {
            return Err(InputError::new(
                path,
                format!("{prefix}q[{i}]: expected {n} joint values, got {}", row.len()),
            ));
        }
        if let Some(j) = row.iter().position(|x| !x.is_finite()) {
            return Err(InputError::new(
                path,
                format!("{prefix}q[{i}][{j}]: must be a finite number"),
            ));
        }
    }
    let i = ((t_p / spec.dt).round() as usize).min(spec.q.len() - 1);
    Ok(spec.q[i].clone())
}

pub fn run(
    scene_path: &Path,
    state_path: &Path,
    reference: Option<&Path>,
    goal: Option<&Path>,
    cfg: ArmPlannerConfig,
) -> Result<String, InputError> {
    let scene = load_scene(scene_path)?;
    let n = scene.robot.n_joints;
    let (states, batch) = one_or_many::<StateSpec>(state_path)?;
    let mut planner = ArmPlanner::new(scene, cfg).map_err(|e| {
        let opt = format!("--{}", e.field.replace('_', "-"));
        InputError::new(Path::new(&opt), e.msg.clone())
    })?;
    let t_p = planner.family().t_p();
    let refs: Option<Vec<Vec<f64>>> = match reference {
        None => None,
        Some(p) => {
            let (specs, rb) = one_or_many::<PlanSpec>(p)?;
            if rb && specs.len() != states.len() {
                return Err(InputError::new(
                    p,
                    format!(
                        "{} reference plans for {} states: give one, or one per state",
                        specs.len(),
                        states.len()
                    ),
                ));
            }
            let mut out = Vec::with_capacity(specs.len());
            for (i, s) in specs.iter().enumerate() {
                let prefix = if rb { format!("[{i}].") } else { String::new() };
                out.push(reference_at(s, n, t_p, p, &prefix)?);
            }
            Some(out)
        }
    };
    let goal_q = match goal {
        None => None,
        Some(p) => {
            let g: GoalSpec = read_json(p)?;
            if g.q.len() != n {
                return Err(InputError::new(
                    p,
                    format!("q: expected {n} joint values, got {}", g.q.len()),
                ));
            }
            if let Some(j) = g.q.iter().position(|x| !x.is_finite()) {
                return Err(InputError::new(p, format!("q[{j}]: must be a finite number")));
            }
            Some(g.q)
        }
    };
    let mut results = Vec::with_capacity(states.len());
    for (i, s) in states.iter().enumerate() {
        let target = match (&refs, &goal_q) {
            (Some(r), _) => ArmTarget::Reference(r[if r.len() == 1 { 0 } else { i }].clone()),
            (None, Some(g)) => ArmTarget::Goal(g.clone()),
            (None, None) => ArmTarget::Stop,
        };
        let prefix = if batch { format!("[{i}].") } else { String::new() };
        let out = planner
            .plan(&s.q, &s.qd, &target)
            .map_err(|e| InputError::new(state_path, format!("{prefix}{e}")))?;
        let (found, braking) = (out.backup.is_some(), out.backup.as_ref().is_some_and(|b| b.braking));
        let (plan, k) = match out.backup {
            Some(b) => {
                let (dt, q, qd, accel_bound) = b.plan.into_parts();
                (
                    Some(PlanSpec {
                        dt,
                        q,
                        qd,
                        accel_bound: Some(accel_bound),
                    }),
                    Some(b.k),
                )
            }
            None => (None, None),
        };
        results.push(PlanOut {
            found,
            plan,
            k,
            braking,
            solve_us: out.solve_us,
            elapsed_us: out.elapsed_us,
        });
    }
    let s = if batch {
        serde_json::to_string_pretty(&results)
    } else {
        serde_json::to_string_pretty(&results[0])
    };
    Ok(s.expect("serialising a plan cannot fail"))
}
