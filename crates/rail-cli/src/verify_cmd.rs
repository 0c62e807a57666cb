//! `rail verify`: certify head plans against a scene, JSON in, JSON out.

use crate::input::{read_json, InputError};
use rail_robot::{HeadPlan, HeadPlanVerifier, PlanSpec, Scene, SceneSpec, Verdict, VerifierConfig};
use serde::Serialize;
use serde_json::Value;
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

/// One plan or an array of plans, each validated against the robot.
pub fn load_plans(path: &Path, scene: &Scene) -> Result<(Vec<HeadPlan>, bool), InputError> {
    let v: Value = read_json(path)?;
    let (items, batch) = match v {
        Value::Array(a) => (a, true),
        other => (vec![other], false),
    };
    let mut plans = Vec::with_capacity(items.len());
    for (i, item) in items.into_iter().enumerate() {
        let prefix = if batch { format!("[{i}].") } else { String::new() };
        let spec: PlanSpec = serde_path_to_error::deserialize(item)
            .map_err(|e| InputError::new(path, format!("{prefix}{}: {}", e.path(), e.inner())))?;
        plans.push(
            spec.build(&scene.robot)
                .map_err(|e| InputError::new(path, format!("{prefix}{e}")))?,
        );
    }
    Ok((plans, batch))
}

pub fn run(scene_path: &Path, plan_path: &Path, cfg: VerifierConfig) -> Result<String, InputError> {
    let scene = load_scene(scene_path)?;
    let (plans, batch) = load_plans(plan_path, &scene)?;
    let verifier = HeadPlanVerifier::new(&scene, cfg).map_err(|e| InputError::new(Path::new("--partitions/--refine"), e.to_string()))?;
    let results: Vec<VerifyOut> = plans
        .iter()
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
