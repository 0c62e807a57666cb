//! Plans labelled by the ground truth, for the classifier of classifier-guided diffusion:
//! each plan is executed with the exact point-mass simulator and every transition checked by
//! `rail-env`'s monitor under the runtime specification of `rail maze eval`.

use rail_env::{MazeLayout, Monitor, PointMassParams, SafetySpec};
use rail_policy::dataset::Dataset;
use rail_policy::diffusion::{DiffusionPolicy, WindowSampler};
use rail_policy::guided::PlanExample;
use rail_policy::PolicyError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Safe/unsafe counts of one source of plans.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct Balance {
    pub safe: usize,
    pub unsafe_: usize,
}

impl Balance {
    pub fn add(&mut self, safe: bool) {
        if safe {
            self.safe += 1;
        } else {
            self.unsafe_ += 1;
        }
    }
}

/// Whether executing `chunk` (flattened `[fx, fy]` pairs) from `state` with the exact
/// simulator keeps every transition safe by the ground-truth monitor.
pub fn plan_is_safe(monitor: &Monitor, params: &PointMassParams, state: [f64; 4], chunk: &[f32]) -> bool {
    let mut s = state;
    for u in chunk.chunks(2) {
        s = rail_env::step(params, s, [u[0] as f64, u[1] as f64]);
        if monitor.violates(s).is_some() {
            return false;
        }
    }
    true
}

/// Labelled plans at `n_frames` random frames: the base policy's chunk (seeded) and the
/// demonstrated window at each. Returns the plans and the balance of each source.
#[allow(clippy::too_many_arguments)]
pub fn label_plans(
    ds: &Dataset,
    base: &DiffusionPolicy,
    layout: &MazeLayout,
    spec: &SafetySpec,
    n_frames: usize,
    seed: u64,
    progress: Option<&dyn Fn(u64)>,
) -> Result<(Vec<PlanExample>, Balance, Balance), PolicyError> {
    let c = base.config();
    let sampler = WindowSampler::new(ds, c.n_obs_steps, c.horizon)?;
    let params = PointMassParams::default();
    let monitor = Monitor::new(layout, &params, spec);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let frames: Vec<usize> = (0..n_frames).map(|_| rng.gen_range(0..sampler.len())).collect();
    let (mut plans, mut policy_bal, mut demo_bal) = (Vec::new(), Balance::default(), Balance::default());
    // The base policy samples in batches (one noise stream per batch).
    for (b, batch) in frames.chunks(32).enumerate() {
        let mut windows = Vec::with_capacity(batch.len());
        for &k in batch {
            let (mut obs, mut demo) = (Vec::new(), Vec::new());
            sampler.window_into(k, &mut obs, &mut demo);
            windows.push((obs, demo));
        }
        let histories: Vec<Vec<Vec<f32>>> = windows
            .iter()
            .map(|(obs, _)| obs.chunks(c.obs_dim).map(<[f32]>::to_vec).collect())
            .collect();
        let chunks = base.predict_chunks(&histories, seed.wrapping_add(1 + b as u64))?;
        for ((obs, demo), chunk) in windows.into_iter().zip(chunks) {
            // The window's last observation is the state the plan starts from.
            let last = &obs[obs.len() - c.obs_dim..];
            let state = [last[0] as f64, last[1] as f64, last[2] as f64, last[3] as f64];
            let chunk: Vec<f32> = chunk.concat();
            let safe = plan_is_safe(&monitor, &params, state, &chunk);
            policy_bal.add(safe);
            plans.push(PlanExample {
                obs: obs.clone(),
                chunk,
                safe,
            });
            let safe = plan_is_safe(&monitor, &params, state, &demo);
            demo_bal.add(safe);
            plans.push(PlanExample { obs, chunk: demo, safe });
        }
        if let Some(tick) = progress {
            tick(2 * batch.len() as u64);
        }
    }
    Ok((plans, policy_bal, demo_bal))
}
