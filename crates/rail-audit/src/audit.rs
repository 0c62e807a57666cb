//! Random obstacles and the dense-sampling audit of a trajectory.

use crate::geom::{add, norm, obb_from_quaternion, obb_overlap, scale, sub, Obb};
use crate::panda::{panda_link_obbs, Limits};
use crate::trajectory::{advance, SegStart, Trajectory, Q};
use rand::Rng;
use std::f64::consts::TAU;

/// Draws `n` random boxes close to the arm as it moves along `traj`.
///
/// Each box is anchored at the centre of a random link at a random time and
/// pushed away by a random direction of length 0.12..0.45 m, with half
/// extents 0.02..0.10 m and a uniformly random rotation. Link boxes are about
/// 0.1 m across, so the offsets straddle contact: a good fraction of the
/// boxes collide and a good fraction narrowly miss, which is where verifier
/// bugs show.
pub fn random_obstacles_near(
    rng: &mut impl Rng,
    traj: &Trajectory,
    n: usize,
    base_pos: [f64; 3],
    base_wxyz: [f64; 4],
) -> Vec<Obb> {
    let starts = traj.seg_starts();
    (0..n)
        .map(|_| {
            let (q, _) = traj.state_with(&starts, rng.gen::<f64>() * traj.duration());
            let anchor = panda_link_obbs(&q, base_pos, base_wxyz)[rng.gen_range(0..9)].center;
            let offset = scale(random_unit_vector(rng), rng.gen_range(0.12..=0.45));
            let half = std::array::from_fn(|_| rng.gen_range(0.02..=0.10));
            obb_from_quaternion(add(anchor, offset), half, random_quaternion(rng))
        })
        .collect()
}

/// Uniform direction on the unit sphere (Archimedes: z is uniform).
fn random_unit_vector(rng: &mut impl Rng) -> [f64; 3] {
    let z: f64 = rng.gen_range(-1.0..=1.0);
    let (s, c) = (TAU * rng.gen::<f64>()).sin_cos();
    let r = (1.0 - z * z).max(0.0).sqrt();
    [r * c, r * s, z]
}

/// Uniform random rotation as a unit quaternion `[w, x, y, z]` (Shoemake).
fn random_quaternion(rng: &mut impl Rng) -> [f64; 4] {
    let (u1, u2, u3): (f64, f64, f64) = rng.gen();
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let (s2, c2) = (TAU * u2).sin_cos();
    let (s3, c3) = (TAU * u3).sin_cos();
    [b * c3, a * s2, a * c2, b * s3]
}

/// Outcome of [`audit`]: the earliest collision and the earliest limit violation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AuditVerdict {
    /// `(time, link index into LINK_NAMES, obstacle index)` of the first contact found.
    pub collision: Option<(f64, usize, usize)>,
    /// `(time, joint index, "position" | "velocity")` of the first limit violation found.
    pub limit_violation: Option<(f64, usize, &'static str)>,
}

impl AuditVerdict {
    /// No collision and no limit violation was found.
    pub fn safe(&self) -> bool {
        self.collision.is_none() && self.limit_violation.is_none()
    }
}

/// Slack for the limit checks, so that a trajectory riding exactly on a limit
/// (bang-bang up to it) is not flagged for rounding noise in the audit itself.
const LIMIT_EPS: f64 = 1e-12;

/// Audits `traj` against `obstacles` and `limits` by exact checks at dense times.
///
/// Samples are the uniform grid `i / samples_per_second` over
/// `[0, duration]` plus both ends, every segment boundary and every interior
/// turning point (`qd_j = 0`). At each sample the 9 link boxes are tested
/// against every obstacle with the exact [`obb_overlap`], and positions and
/// velocities are checked against the limits. With constant acceleration
/// inside a segment, velocity is linear (extremes at the boundaries) and
/// position is quadratic (extremes at the boundaries or at the turning
/// point), so the limit check is exact, not just sampled. Collision checking
/// between samples is not exact; raise `samples_per_second` for thin misses.
///
/// Reports the earliest event of each kind; ties at one time go to the lowest
/// link then obstacle index, and to the lowest joint, position before velocity.
///
/// # Panics
/// If `samples_per_second` is not positive and finite, or `base_wxyz` is zero.
pub fn audit(
    traj: &Trajectory,
    obstacles: &[Obb],
    base_pos: [f64; 3],
    base_wxyz: [f64; 4],
    limits: &Limits,
    samples_per_second: f64,
) -> AuditVerdict {
    assert!(
        samples_per_second > 0.0 && samples_per_second.is_finite(),
        "samples_per_second must be positive"
    );
    // A trajectory without segments is the single state (q0, qd0) at t = 0.
    let still = [([0.0; 7], 0.0)];
    let segments = if traj.segments.is_empty() {
        &still[..]
    } else {
        &traj.segments[..]
    };
    let starts: Vec<SegStart> = if traj.segments.is_empty() {
        vec![SegStart {
            t: 0.0,
            q: traj.q0,
            qd: traj.qd0,
        }]
    } else {
        traj.seg_starts()
    };

    let mut verdict = AuditVerdict::default();
    let mut grid = 0_u64;
    let mut taus = Vec::new();
    for (k, ((acc, dur), s)) in segments.iter().zip(&starts).enumerate() {
        let last = k + 1 == segments.len();
        let end = s.t + dur;
        taus.clear();
        taus.push(0.0);
        if last {
            taus.push(*dur);
        }
        loop {
            let t = grid as f64 / samples_per_second;
            if t > end || (t == end && !last) {
                break;
            }
            taus.push((t - s.t).clamp(0.0, *dur));
            grid += 1;
        }
        taus.extend(
            (0..7)
                .filter(|&j| acc[j] != 0.0)
                .map(|j| -s.qd[j] / acc[j])
                .filter(|&tau| tau > 0.0 && tau < *dur),
        );
        taus.sort_by(f64::total_cmp);
        taus.dedup();

        for &tau in &taus {
            let t = s.t + tau;
            let (q, qd) = advance(&s.q, &s.qd, acc, tau);
            if verdict.limit_violation.is_none() {
                verdict.limit_violation = limit_violation(&q, &qd, limits).map(|(j, kind)| (t, j, kind));
            }
            if verdict.collision.is_none() {
                verdict.collision = first_contact(&q, obstacles, base_pos, base_wxyz).map(|(l, o)| (t, l, o));
            }
            if verdict.collision.is_some() && verdict.limit_violation.is_some() {
                return verdict;
            }
        }
    }
    verdict
}

/// First joint outside its position or velocity limit, position checked first.
fn limit_violation(q: &Q, qd: &Q, limits: &Limits) -> Option<(usize, &'static str)> {
    (0..7).find_map(|j| {
        if q[j] < limits.q_min[j] - LIMIT_EPS || q[j] > limits.q_max[j] + LIMIT_EPS {
            Some((j, "position"))
        } else if qd[j].abs() > limits.qd_max[j] + LIMIT_EPS {
            Some((j, "velocity"))
        } else {
            None
        }
    })
}

/// First `(link, obstacle)` pair in contact at configuration `q`.
///
/// A bounding-sphere rejection (with a little slack so rounding never rejects
/// a touching pair) skips most exact tests; it cannot hide a contact because
/// each box lies inside its circumscribed sphere.
fn first_contact(q: &Q, obstacles: &[Obb], base_pos: [f64; 3], base_wxyz: [f64; 4]) -> Option<(usize, usize)> {
    if obstacles.is_empty() {
        return None;
    }
    let links = panda_link_obbs(q, base_pos, base_wxyz);
    links.iter().enumerate().find_map(|(l, link)| {
        obstacles
            .iter()
            .position(|obs| {
                let reach = norm(link.half) + norm(obs.half);
                norm(sub(link.center, obs.center)) <= reach * (1.0 + 1e-9) + 1e-12 && obb_overlap(link, obs)
            })
            .map(|o| (l, o))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::panda::panda_limits;
    use crate::trajectory::{random_trajectory, TrajectoryConfig};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const BASE: ([f64; 3], [f64; 4]) = ([0.0; 3], [1.0, 0.0, 0.0, 0.0]);
    /// A comfortable configuration inside every limit.
    const HOME: [f64; 7] = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];

    fn still(q: [f64; 7], dur: f64) -> Trajectory {
        Trajectory {
            q0: q,
            qd0: [0.0; 7],
            segments: vec![([0.0; 7], dur)],
        }
    }

    fn cube(center: [f64; 3], half: f64) -> Obb {
        obb_from_quaternion(center, [half; 3], [1.0, 0.0, 0.0, 0.0])
    }

    #[test]
    fn still_arm_far_from_box_is_safe() {
        let v = audit(
            &still(HOME, 2.0),
            &[cube([2.0, 2.0, 0.5], 0.3)],
            BASE.0,
            BASE.1,
            &panda_limits(),
            100.0,
        );
        assert!(v.safe(), "{v:?}");
        assert!(audit(&still(HOME, 1.0), &[], BASE.0, BASE.1, &panda_limits(), 10.0).safe());
    }

    #[test]
    fn box_at_link_centre_collides_with_that_link() {
        let (pos, wxyz) = ([0.2, -0.1, 0.3], [0.8, 0.0, 0.0, 0.6]);
        let links = panda_link_obbs(&HOME, pos, wxyz);
        for (l, link) in links.iter().enumerate() {
            let obstacles = [cube([5.0, 5.0, 5.0], 0.1), cube(link.center, 0.005)];
            let v = audit(&still(HOME, 1.0), &obstacles, pos, wxyz, &panda_limits(), 50.0);
            let (t, hit, o) = v.collision.expect("collision expected");
            assert_eq!((t, o), (0.0, 1));
            // Neighbouring boxes overlap at the joints; the first overlapping link is reported.
            let first = links.iter().position(|b| obb_overlap(b, &obstacles[1])).unwrap();
            assert!(hit == first && hit <= l, "link {l}: reported {hit}, first {first}");
            assert!(v.limit_violation.is_none());
        }
    }

    #[test]
    fn moving_arm_hits_box_placed_on_its_path() {
        let tr = Trajectory {
            q0: HOME,
            qd0: [0.0; 7],
            segments: vec![([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1.0)],
        };
        let (q, _) = tr.state_at(0.8);
        let target = panda_link_obbs(&q, BASE.0, BASE.1)[6].center;
        let v = audit(&tr, &[cube(target, 0.01)], BASE.0, BASE.1, &panda_limits(), 200.0);
        // Another link may sweep through the box first; the report must be a real contact.
        let (t, link, _) = v.collision.expect("collision expected");
        assert!(t > 0.0 && t <= 0.8, "t = {t}");
        assert!(obb_overlap(
            &panda_link_obbs(&tr.state_at(t).0, BASE.0, BASE.1)[link],
            &cube(target, 0.01)
        ));
    }

    #[test]
    fn velocity_over_limit_is_flagged() {
        let mut acc = [0.0; 7];
        acc[0] = 15.0;
        let tr = Trajectory {
            q0: HOME,
            qd0: [0.0; 7],
            segments: vec![(acc, 0.5)],
        };
        let v = audit(&tr, &[], BASE.0, BASE.1, &panda_limits(), 100.0);
        let (t, j, kind) = v.limit_violation.expect("violation expected");
        assert_eq!((j, kind), (0, "velocity"));
        let t_exceed = 2.175 / 15.0;
        assert!(t > t_exceed && t <= t_exceed + 0.01, "t = {t}");
        assert!(!v.safe());
    }

    #[test]
    fn position_peak_between_samples_is_flagged() {
        // Joint 1 rises to 0.05 rad beyond q_max at t = 0.5 and comes back; one
        // sample per second only sees t = 0 and 1, but the turning point is checked.
        let l = panda_limits();
        let mut q0 = HOME;
        q0[1] = l.q_max[1] + 0.05 - 0.5 * 2.0 * 0.25;
        let (mut qd0, mut acc) = ([0.0; 7], [0.0; 7]);
        (qd0[1], acc[1]) = (1.0, -2.0);
        let tr = Trajectory {
            q0,
            qd0,
            segments: vec![(acc, 1.0)],
        };
        let v = audit(&tr, &[], BASE.0, BASE.1, &l, 1.0);
        assert_eq!(v.limit_violation, Some((0.5, 1, "position")));
    }

    #[test]
    fn riding_a_limit_exactly_is_not_flagged() {
        let l = panda_limits();
        let mut acc = [0.0; 7];
        acc[4] = l.qd_max[4];
        let tr = Trajectory {
            q0: HOME,
            qd0: [0.0; 7],
            segments: vec![(acc, 1.0), ([0.0; 7], 0.2)],
        };
        assert!(audit(&tr, &[], BASE.0, BASE.1, &l, 1000.0).limit_violation.is_none());
    }

    #[test]
    fn random_obstacles_mix_hits_and_misses() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let limits = panda_limits();
        let cfg = TrajectoryConfig {
            n_steps: 20,
            dt: 0.05,
            accel_bound: limits.qdd_max,
            switches_per_step: 2,
            bang_bang_prob: 0.2,
            speed_scale: 0.3,
        };
        let (pos, wxyz) = ([0.1, 0.2, 0.0], [0.9, 0.0, 0.0, 0.4]);
        let (mut hits, n) = (0, 200);
        for _ in 0..n {
            let tr = random_trajectory(&mut rng, &cfg, &limits);
            let obs = random_obstacles_near(&mut rng, &tr, 1, pos, wxyz);
            hits += audit(&tr, &obs, pos, wxyz, &limits, 200.0).collision.is_some() as usize;
        }
        assert!(hits > n / 5 && n - hits > n / 10, "{hits}/{n} collide");
        // Determinism: the same seed gives the same boxes.
        let tr = still(HOME, 1.0);
        let draw = |seed| random_obstacles_near(&mut ChaCha8Rng::seed_from_u64(seed), &tr, 5, pos, wxyz);
        assert_eq!(draw(9), draw(9));
    }
}
