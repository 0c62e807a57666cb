//! rail's verifier (rail-robot) on the demonstrator's motions, in the scene exported from the
//! simulator: each 16-step window of a demonstration's 20 Hz targets (knot velocities = the
//! controller's cubic's, the line velocity of the step before) is verified like a head plan.
//! Prints how many windows are certified and what the refused ones conflict with. (An
//! experiment for the filtered task, not a test: the grasped can is not part of rail's robot,
//! the hand touching the can is not a violation, so neither is modelled here.)
//! MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo run --release -p rail-mujoco --features mujoco --example verify_demos -- 5
use rail_mujoco::demo::demonstrate;
use rail_mujoco::sim::World;
use rail_robot::{HeadPlan, HeadPlanVerifier, SceneSpec, VerifierConfig};
use std::collections::BTreeMap;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: u64 = std::env::args().nth(1).map(|a| a.parse()).transpose()?.unwrap_or(5);
    let (mut windows, mut certified) = (0, 0);
    let mut why: BTreeMap<String, usize> = BTreeMap::new();
    for seed in 0..n {
        let mut w = World::new(seed)?;
        let names: Vec<String> = w.obstacles().into_iter().map(|o| o.name).collect();
        let spec: SceneSpec = serde_json::from_str(&w.scene_json())?;
        let scene = spec.build(std::path::Path::new("."))?;
        let accel = scene.robot.limits.qdd_max.clone().unwrap_or(vec![20.0; 7]);
        let verifier = HeadPlanVerifier::new(scene, VerifierConfig::default())?;
        let q0 = w.q();
        let d = demonstrate(&mut w)?;
        let mut q: Vec<Vec<f64>> = vec![q0.to_vec()];
        q.extend(d.frames.iter().map(|f| f.action[..7].to_vec()));
        let dt = 0.05;
        let qd: Vec<Vec<f64>> = (0..q.len())
            .map(|i| {
                if i == 0 {
                    vec![0.0; 7]
                } else {
                    (0..7).map(|j| (q[i][j] - q[i - 1][j]) / dt).collect()
                }
            })
            .collect();
        for start in (0..q.len().saturating_sub(16)).step_by(8) {
            let plan = HeadPlan::new(
                dt,
                q[start..=start + 16].to_vec(),
                qd[start..=start + 16].to_vec(),
                accel.clone(),
            )?;
            let v = verifier.verify(&plan);
            windows += 1;
            if v.safe {
                certified += 1;
            } else {
                for c in v.conflicts.iter().take(1) {
                    *why.entry(format!("{} x {}", c.link, names[c.obstacle])).or_default() += 1;
                }
                for l in v.violations.iter().take(1) {
                    *why.entry(format!("joint {} {}", l.joint, l.kind.as_str())).or_default() += 1;
                }
            }
        }
    }
    println!("{certified}/{windows} windows of 16 steps certified over {n} demonstrations");
    for (k, c) in why {
        println!("  refused: {k}: {c}");
    }
    Ok(())
}
