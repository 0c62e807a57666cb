//! `rail verify`: certify head plans against a scene, JSON in, JSON out.

use crate::input::{one_or_many, read_json, InputError};
use rail_robot::{HeadPlan, HeadPlanVerifier, PlanSpec, Scene, SceneSpec, Verdict, VerifierConfig};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

#[derive(Serialize)]
pub struct ConflictOut {
    pub step: usize,
    pub link: String,
    pub obstacle: usize,
}

#[derive(Serialize)]
pub struct ViolationOut {
    pub step: usize,
    pub joint: usize,
    pub kind: &'static str,
}

#[derive(Serialize)]
pub struct VerifyOut {
    pub safe: bool,
    pub collision_free: bool,
    pub limits_ok: bool,
    pub conflicts: Vec<ConflictOut>,
    pub violations: Vec<ViolationOut>,
    pub elapsed_us: u64,
}

impl VerifyOut {
    pub fn new(v: Verdict, elapsed_us: u64) -> Self {
        VerifyOut {
            safe: v.safe,
            collision_free: v.collision_free,
            limits_ok: v.limits_ok,
            conflicts: v
                .conflicts
                .into_iter()
                .map(|c| ConflictOut {
                    step: c.step,
                    link: c.link,
                    obstacle: c.obstacle,
                })
                .collect(),
            violations: v
                .violations
                .into_iter()
                .map(|x| ViolationOut {
                    step: x.step,
                    joint: x.joint,
                    kind: x.kind.as_str(),
                })
                .collect(),
            elapsed_us,
        }
    }
}

pub fn load_scene(path: &Path) -> Result<Scene, InputError> {
    let spec: SceneSpec = read_json(path)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    spec.build(dir).map_err(|e| InputError::new(path, e.to_string()))
}

/// One plan or an array of plans, each validated against the robot. Parsed straight into
/// the typed schema (no intermediate JSON tree): the first non-blank byte says which.
pub fn load_plans(path: &Path, scene: &Scene) -> Result<(Vec<HeadPlan>, bool), InputError> {
    let (specs, batch) = one_or_many::<PlanSpec>(path)?;
    let mut plans = Vec::with_capacity(specs.len());
    for (i, spec) in specs.into_iter().enumerate() {
        plans.push(spec.into_plan(&scene.robot).map_err(|e| {
            let prefix = if batch { format!("[{i}].") } else { String::new() };
            InputError::new(path, format!("{prefix}{e}"))
        })?);
    }
    Ok((plans, batch))
}

pub fn run(scene_path: &Path, plan_path: &Path, cfg: VerifierConfig) -> Result<String, InputError> {
    let scene = load_scene(scene_path)?;
    let (plans, batch) = load_plans(plan_path, &scene)?;
    let verifier = HeadPlanVerifier::new(scene, cfg)
        .map_err(|e| InputError::new(Path::new("--partitions/--refine"), e.to_string()))?;
    // Plans of a batch in parallel; results keep the input order.
    let results: Vec<VerifyOut> = plans
        .par_iter()
        .map(|p| {
            let t0 = Instant::now();
            let v = verifier.verify(p);
            VerifyOut::new(v, t0.elapsed().as_micros() as u64)
        })
        .collect();
    let s = if batch {
        serde_json::to_string_pretty(&results)
    } else {
        serde_json::to_string_pretty(&results[0])
    };
    Ok(s.expect("serialising a verdict cannot fail"))
}
