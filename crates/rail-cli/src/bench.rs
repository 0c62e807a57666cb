//! `rail bench verify`: time of one head-plan verification (Panda, 16 steps at dt = 0.05 s,
//! 10 box obstacles that come close but do not collide, one thread).

use crate::audit_run::case_to_problem;
use rail_audit::{make_case, CampaignConfig};
use rail_robot::{HeadPlan, HeadPlanVerifier, OccupancyConfig, Scene, VerifierConfig};
use rail_sets::ArcEnclosure;
use serde::Serialize;
use std::time::Instant;

/// The paper's filter time per plan (s), for the ratio.
pub const PAPER_SECONDS_PER_PLAN: f64 = 0.42;

/// A safe 16-step plan among 10 near-miss boxes, drawn from the audit campaign with `seed`:
/// the worst case for the verifier (no early exit; every box passes the coarse test often).
pub fn bench_problem(seed: u64) -> (Scene, HeadPlan) {
    let cfg = CampaignConfig {
        n_obstacles: 1,
        ..CampaignConfig::default()
    };
    let mut boxes = Vec::new();
    let mut chosen = None;
    for i in 0.. {
        let c = make_case(seed, i, &cfg);
        if c.truth.limit_violation.is_some() {
            continue;
        }
        if chosen.is_none() {
            chosen = Some(c.clone());
        }
        // Boxes drawn around other trajectories, kept when the audit finds them clear of
        // the chosen one.
        let base = chosen.as_ref().unwrap();
        for o in &c.obstacles {
            let v = rail_audit::audit(
                &base.trajectory,
                std::slice::from_ref(o),
                cfg.base_pos,
                cfg.base_wxyz,
                &rail_audit::panda_limits(),
                cfg.samples_per_second,
            );
            if v.safe() && boxes.len() < 10 {
                boxes.push(*o);
            }
        }
        if boxes.len() == 10 {
            break;
        }
    }
    let mut case = chosen.unwrap();
    case.obstacles = boxes;
    case_to_problem(&case, &cfg)
}

#[derive(Serialize)]
pub struct BenchRow {
    pub partitions: usize,
    pub refine: usize,
    pub arc: &'static str,
    pub median_us: f64,
    pub p10_us: f64,
    pub p90_us: f64,
    pub certified: bool,
    pub speedup_vs_paper: f64,
}

pub fn bench_verify(seed: u64, iters: usize, configs: &[(usize, usize)], arcs: &[ArcEnclosure]) -> Vec<BenchRow> {
    let (scene, plan) = bench_problem(seed);
    let scene = std::sync::Arc::new(scene);
    let mut rows = Vec::new();
    for &arc in arcs {
        for &(p, refine) in configs {
            let cfg = VerifierConfig {
                partitions: p,
                refine,
                occupancy: OccupancyConfig {
                    arc,
                    ..Default::default()
                },
                stop_at_first: false,
            };
            let v =
                HeadPlanVerifier::new(scene.clone(), cfg).expect("partitions and refine are range-checked by the CLI");
            let certified = v.verify(&plan).safe;
            let mut t: Vec<f64> = (0..iters)
                .map(|_| {
                    let t0 = Instant::now();
                    std::hint::black_box(v.verify(std::hint::black_box(&plan)));
                    t0.elapsed().as_secs_f64() * 1e6
                })
                .collect();
            t.sort_by(f64::total_cmp);
            let q = |f: f64| t[((t.len() - 1) as f64 * f).round() as usize];
            rows.push(BenchRow {
                partitions: p,
                refine,
                arc: if arc == ArcEnclosure::Taylor {
                    "taylor"
                } else {
                    "rectangle"
                },
                median_us: q(0.5),
                p10_us: q(0.1),
                p90_us: q(0.9),
                certified,
                speedup_vs_paper: PAPER_SECONDS_PER_PLAN * 1e6 / q(0.5),
            });
        }
    }
    rows
}
