//! The independent audit of the verifier (`rail audit`, and the test suite): random
//! acceleration-bounded trajectories and boxes near the arm from `rail-audit`, judged by
//! its dense-time exact geometry, against the verifier's certificates.

use crate::progress::Progress;
use nalgebra::{Matrix3, Vector3};
use rail_audit::{make_case, CampaignConfig, Case};
use rail_robot::{panda, HeadPlan, HeadPlanVerifier, OccupancyConfig, Pose, Scene, VerifierConfig};
use rail_sets::{ArcEnclosure, OrientedBox};
use rayon::prelude::*;
use serde::Serialize;

/// The verifier's view of an audit case: the scene and the knots.
pub fn case_to_problem(case: &Case, cfg: &CampaignConfig) -> (Scene, HeadPlan) {
    let obstacles = case
        .obstacles
        .iter()
        .map(|o| {
            let axes = Matrix3::from_columns(&[
                Vector3::from(o.axes[0]),
                Vector3::from(o.axes[1]),
                Vector3::from(o.axes[2]),
            ]);
            OrientedBox::from_rotation_matrix(Vector3::from(o.center), Vector3::from(o.half), axes)
                .expect("the audit draws proper rotations and finite boxes")
        })
        .collect();
    let base = Pose::from_wxyz(cfg.base_wxyz, cfg.base_pos).expect("the campaign's base pose is a rotation");
    let scene = Scene {
        robot: panda(),
        base,
        obstacles,
    };
    let plan = HeadPlan::new(
        cfg.dt,
        case.q.iter().map(|r| r.to_vec()).collect(),
        case.qd.iter().map(|r| r.to_vec()).collect(),
        case.accel_bound.to_vec(),
    )
    .expect("the audit draws finite plans with positive bounds");
    (scene, plan)
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PartitionStats {
    pub partitions: usize,
    /// Adaptive bisections of windows in possible conflict.
    pub refine: usize,
    /// Plans the verifier certified safe.
    pub certified: usize,
    /// Certified plans that the audit finds colliding or out of limits: must be 0.
    pub unsound: usize,
    /// Certified among the audit-safe plans, percent.
    pub tightness_percent: f64,
    /// Case indices of unsound certificates (for reproduction).
    pub unsound_cases: Vec<u64>,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct AuditReport {
    pub seed: u64,
    pub cases: usize,
    pub audit_safe: usize,
    pub audit_collisions: usize,
    pub audit_limit_violations: usize,
    pub arc: &'static str,
    pub per_partition: Vec<PartitionStats>,
}

/// Run cases `0..n_cases` of the campaign with `seed`, verifying each with every
/// `(partitions, refine)` configuration. Parallel over cases; the report does not depend on the thread count.
pub fn run_campaign(
    seed: u64,
    n_cases: usize,
    cfg: &CampaignConfig,
    configs: &[(usize, usize)],
    arc: ArcEnclosure,
    progress: Option<&Progress>,
) -> AuditReport {
    let rows: Vec<(bool, bool, bool, Vec<bool>)> = (0..n_cases as u64)
        .into_par_iter()
        .map(|i| {
            let case = make_case(seed, i, cfg);
            let (scene, plan) = case_to_problem(&case, cfg);
            let scene = std::sync::Arc::new(scene);
            let certs = configs
                .iter()
                .map(|&(p, refine)| {
                    let vc = VerifierConfig {
                        partitions: p,
                        refine,
                        occupancy: OccupancyConfig {
                            arc,
                            ..Default::default()
                        },
                        stop_at_first: true,
                    };
                    HeadPlanVerifier::new(scene.clone(), vc)
                        .expect("partitions and refine are range-checked by the CLI")
                        .verify(&plan)
                        .safe
                })
                .collect();
            if let Some(pb) = progress {
                pb.inc(1);
            }
            (
                case.truth.safe(),
                case.truth.collision.is_some(),
                case.truth.limit_violation.is_some(),
                certs,
            )
        })
        .collect();
    let audit_safe = rows.iter().filter(|r| r.0).count();
    let per_partition = configs
        .iter()
        .enumerate()
        .map(|(k, &(p, refine))| {
            let certified = rows.iter().filter(|r| r.3[k]).count();
            let unsound_cases: Vec<u64> = rows
                .iter()
                .enumerate()
                .filter(|(_, r)| r.3[k] && !r.0)
                .map(|(i, _)| i as u64)
                .collect();
            let certified_safe = rows.iter().filter(|r| r.3[k] && r.0).count();
            PartitionStats {
                partitions: p,
                refine,
                certified,
                unsound: unsound_cases.len(),
                tightness_percent: if audit_safe == 0 {
                    0.0
                } else {
                    100.0 * certified_safe as f64 / audit_safe as f64
                },
                unsound_cases,
            }
        })
        .collect();
    AuditReport {
        seed,
        cases: n_cases,
        audit_safe,
        audit_collisions: rows.iter().filter(|r| r.1).count(),
        audit_limit_violations: rows.iter().filter(|r| r.2).count(),
        arc: match arc {
            ArcEnclosure::Taylor => "taylor",
            ArcEnclosure::Rectangle => "rectangle",
        },
        per_partition,
    }
}
