//! Audit campaigns: numbered, reproducible cases (a random trajectory, its knots, random
//! boxes near the arm, and the ground truth), for any verifier to be judged on.

use crate::audit::{audit, random_obstacles_near, AuditVerdict};
use crate::geom::Obb;
use crate::panda::{panda_limits, Limits};
use crate::trajectory::{random_trajectory, Trajectory, TrajectoryConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// How cases are drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct CampaignConfig {
    /// Knot intervals per plan.
    pub n_steps: usize,
    /// Knot spacing (s).
    pub dt: f64,
    /// The acceleration bound as a fraction of the Panda's `qdd_max` (full bounds break the
    /// joint limits in almost every random trajectory).
    pub accel_fraction: f64,
    /// Boxes per case.
    pub n_obstacles: usize,
    /// Acceleration switches inside each knot interval.
    pub switches_per_step: usize,
    /// Probability that a segment is bang-bang (every joint at +-bound).
    pub bang_bang_prob: f64,
    /// Initial speed up to this fraction of `qd_max`.
    pub speed_scale: f64,
    /// Dense-time sampling rate of the audit.
    pub samples_per_second: f64,
    /// Robot base position.
    pub base_pos: [f64; 3],
    /// Robot base orientation `[w, x, y, z]`.
    pub base_wxyz: [f64; 4],
}

impl Default for CampaignConfig {
    fn default() -> Self {
        CampaignConfig {
            n_steps: 16,
            dt: 0.05,
            accel_fraction: 0.15,
            n_obstacles: 2,
            switches_per_step: 2,
            bang_bang_prob: 0.3,
            speed_scale: 0.3,
            samples_per_second: 4000.0,
            base_pos: [0.0; 3],
            base_wxyz: [1.0, 0.0, 0.0, 0.0],
        }
    }
}

/// One audit case.
#[derive(Clone, Debug)]
pub struct Case {
    /// The executed trajectory (one of those the knots admit).
    pub trajectory: Trajectory,
    /// Knots `q(i dt)`, `qd(i dt)` for `i = 0..=n_steps`: what the verifier sees.
    pub q: Vec<[f64; 7]>,
    /// Knot velocities.
    pub qd: Vec<[f64; 7]>,
    /// The tracking assumption's bound.
    pub accel_bound: [f64; 7],
    /// Boxes near the arm.
    pub obstacles: Vec<Obb>,
    /// Dense-time exact verdict on the trajectory itself.
    pub truth: AuditVerdict,
}

/// Case `index` of the campaign with `seed`; independent of the order cases are drawn in.
pub fn make_case(seed: u64, index: u64, cfg: &CampaignConfig) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index);
    let limits: Limits = panda_limits();
    let accel_bound = limits.qdd_max.map(|a| a * cfg.accel_fraction);
    let tcfg = TrajectoryConfig {
        n_steps: cfg.n_steps,
        dt: cfg.dt,
        accel_bound,
        switches_per_step: cfg.switches_per_step,
        bang_bang_prob: cfg.bang_bang_prob,
        speed_scale: cfg.speed_scale,
    };
    let trajectory = random_trajectory(&mut rng, &tcfg, &limits);
    let (q, qd) = trajectory.knots(cfg.dt, cfg.n_steps);
    let obstacles = random_obstacles_near(&mut rng, &trajectory, cfg.n_obstacles, cfg.base_pos, cfg.base_wxyz);
    let truth = audit(
        &trajectory,
        &obstacles,
        cfg.base_pos,
        cfg.base_wxyz,
        &limits,
        cfg.samples_per_second,
    );
    Case {
        trajectory,
        q,
        qd,
        accel_bound,
        obstacles,
        truth,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cases_are_reproducible_and_varied() {
        let cfg = CampaignConfig::default();
        let a = make_case(7, 3, &cfg);
        let b = make_case(7, 3, &cfg);
        assert_eq!(a.q, b.q);
        assert_eq!(a.obstacles, b.obstacles);
        let safe = (0..40).filter(|&i| make_case(7, i, &cfg).truth.safe()).count();
        assert!(safe > 2 && safe < 38, "{safe} of 40 safe");
    }
}
