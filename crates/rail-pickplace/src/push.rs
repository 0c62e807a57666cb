//! How far a free can pushed by the gripper may go (see [`crate::safety::ArmSafety::set_free_can`]).
//!
//! The rule assumes quasi-static pushing: while pushed, no point of the can moves farther
//! than the pushing point does, and once free it slides little. It does not cover a can that
//! tips over (its top sweeps up to twice its height) or is thrown by an impact; those are not
//! certified, and the ground-truth monitor still counts them.

use rail_robot::fk::link_poses;
use rail_robot::robosuite_panda::robosuite_panda;
use rail_robot::{HeadPlan, LinkBox, Pose};

/// Times the gripper's path length bound.
pub const MARGIN: f64 = 1.5;
/// Added for the slide after contact and the tracking error of the pushing gripper (m).
pub const SLIDE: f64 = 0.01;

/// What the model does about a free can the gripper may push.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PushRule {
    /// A plan whose gripper may touch the can must leave the pushed can room (this module).
    #[default]
    Certified,
    /// The gripper-can pair is ignored and so is where the can goes (the paper's rule).
    Ignored,
}

/// The 8 corners of `b` (a box in a link's frame) placed by the link's pose `p`.
pub fn box_corners(p: &Pose, b: &LinkBox) -> [nalgebra::Vector3<f64>; 8] {
    std::array::from_fn(|c| {
        let s = nalgebra::Vector3::new(
            if c & 1 == 0 { -1.0 } else { 1.0 },
            if c & 2 == 0 { -1.0 } else { 1.0 },
            if c & 4 == 0 { -1.0 } else { 1.0 },
        );
        p.apply(&(b.center() + b.rotation() * b.half_extents().component_mul(&s)))
    })
}

/// An upper bound on the path length of any point of the hand or finger boxes over `plan`
/// from the start of its step `from` (m): per step and joint, the joint's travel bound `dt (max(|v_{k-1}|, |v_k|) + 4 |v_k -
/// v_{k-1}|)` (the controller's cubic has its speed between the knots within that) times the
/// largest distance from the joint's origin to a corner of those boxes at the step's knots,
/// plus 2 cm for the distal joints' motion within the step.
pub(crate) fn gripper_path_bound(base: &Pose, plan: &HeadPlan, from: usize) -> f64 {
    let m = robosuite_panda();
    let links: Vec<usize> = (1..=7)
        .map(|j| m.link_index(&format!("link{j}")).expect("link"))
        .collect();
    let grip: Vec<usize> = ["hand", "fingers"]
        .iter()
        .map(|n| m.link_index(n).expect("gripper"))
        .collect();
    let reach_at = |q: &[f64]| -> [f64; 7] {
        let poses = link_poses(&m, base, q);
        let corners: Vec<nalgebra::Vector3<f64>> = grip
            .iter()
            .flat_map(|&l| {
                let p = &poses[l];
                m.links[l].volumes.iter().flat_map(move |b| box_corners(p, b))
            })
            .collect();
        std::array::from_fn(|j| {
            let o = poses[links[j]].translation();
            corners.iter().map(|c| (c - o).norm()).fold(0.0, f64::max)
        })
    };
    let mut total = 0.0;
    let from = from.min(plan.q().len() - 1);
    let mut prev = reach_at(&plan.q()[from]);
    for k in from + 1..plan.q().len() {
        let now = reach_at(&plan.q()[k]);
        for j in 0..7 {
            let (v0, v1) = (plan.qd()[k - 1][j], plan.qd()[k][j]);
            let travel = plan.dt() * (v0.abs().max(v1.abs()) + 4.0 * (v1 - v0).abs());
            total += travel * (prev[j].max(now[j]) + 0.02);
        }
        prev = now;
    }
    total
}

/// Are two boxes apart (a separating axis among the 15)? Unsure (touching within the
/// rounding slack, or a non-finite number) counts as not apart.
pub(crate) fn boxes_apart(a: &LinkBox, b: &LinkBox) -> bool {
    let (ra, rb) = (a.rotation(), b.rotation());
    let d = b.center() - a.center();
    let mut axes: Vec<nalgebra::Vector3<f64>> = Vec::with_capacity(15);
    for i in 0..3 {
        axes.push(ra.column(i).into_owned());
        axes.push(rb.column(i).into_owned());
        for j in 0..3 {
            let c = ra.column(i).cross(&rb.column(j));
            if c.norm() > 1e-9 {
                axes.push(c.normalize());
            }
        }
    }
    let scale = a.center().norm() + b.center().norm() + a.half_extents().sum() + b.half_extents().sum() + 1.0;
    axes.iter().any(|n| {
        let r = |rot: &nalgebra::Matrix3<f64>, h: &nalgebra::Vector3<f64>| -> f64 {
            (0..3).map(|i| h[i] * rot.column(i).dot(n).abs()).sum()
        };
        let gap = d.dot(n).abs() - r(ra, a.half_extents()) - r(rb, b.half_extents());
        // Rounding: far more slack than the few products above can err by.
        gap > 1e-9 * scale
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::{ArmSafety, RefState};

    fn random_box(rng: &mut rand_chacha::ChaCha8Rng) -> LinkBox {
        use rand::Rng;
        let q = [
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ];
        let c: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-0.3..0.3));
        let h: [f64; 3] = std::array::from_fn(|_| rng.gen_range(0.01..0.2));
        LinkBox::from_quaternion(c.into(), h.into(), q).unwrap()
    }

    #[test]
    fn boxes_said_apart_share_no_sampled_point() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut apart, mut caught) = (0, 0);
        for _ in 0..3000 {
            let (a, b) = (random_box(&mut rng), random_box(&mut rng));
            let inside = |bx: &LinkBox, p: &nalgebra::Vector3<f64>| {
                let l = bx.rotation().transpose() * (p - bx.center());
                (0..3).all(|i| l[i].abs() <= bx.half_extents()[i])
            };
            // Points of a (its corners, centre and random interior points) inside b.
            let mut meet = inside(&b, a.center());
            for _ in 0..400 {
                let s = nalgebra::Vector3::from_fn(|_, _| rng.gen_range(-1.0..=1.0));
                let p = a.center() + a.rotation() * a.half_extents().component_mul(&s);
                meet |= inside(&b, &p);
            }
            if boxes_apart(&a, &b) {
                apart += 1;
                assert!(!meet, "boxes said apart share a point: {a:?} {b:?}");
            } else if meet {
                caught += 1;
            }
        }
        // Both answers occur (the test can fail either way).
        assert!(apart > 100 && caught > 100, "apart {apart}, meeting {caught}");
        let a = random_box(&mut rng);
        assert!(!boxes_apart(&a, &a));
    }

    #[test]
    fn the_gripper_path_bound_holds_the_sampled_cubic() {
        use rail_mujoco::controller::{hermite, SUBSTEPS};
        use rand::{Rng, SeedableRng};
        let m = robosuite_panda();
        let base = Pose::identity();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let ms = ArmSafety::new([0.0; 3], vec![], 8).unwrap();
        for _ in 0..40 {
            let q0: [f64; 7] =
                std::array::from_fn(|j| [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8][j] + rng.gen_range(-0.3..0.3));
            let mut s = RefState::at_rest(q0);
            let mut targets = Vec::new();
            let mut p = q0;
            let mut v = [0.0; 7];
            for _ in 0..8 {
                for j in 0..7 {
                    v[j] += rng.gen_range(-0.01..0.01);
                    p[j] += v[j] * 0.05 + rng.gen_range(-0.002..0.002);
                }
                targets.push(p);
            }
            let plan = match ms.executed_plan(&s, &targets) {
                Ok(pl) => pl,
                Err(_) => continue,
            };
            let bound = gripper_path_bound(&base, &plan, 0);
            // The true path of every gripper-box corner along the controller's cubics.
            let grip: Vec<usize> = ["hand", "fingers"].iter().map(|n| m.link_index(n).unwrap()).collect();
            let corners = |q: &[f64]| -> Vec<nalgebra::Vector3<f64>> {
                let poses = link_poses(&m, &base, q);
                grip.iter()
                    .flat_map(|&l| box_corners(&poses[l], &m.links[l].volumes[0]))
                    .collect()
            };
            let mut last = corners(&s.q);
            let mut path = vec![0.0; last.len()];
            for t in &targets {
                for k in 1..=SUBSTEPS {
                    let (qk, _) = {
                        let (a, b, _) = hermite(&s.q, &s.qd, t, k);
                        (a, b)
                    };
                    let now = corners(&qk);
                    for (i, c) in now.iter().enumerate() {
                        path[i] += (c - last[i]).norm();
                    }
                    last = now;
                }
                s = s.after(t);
            }
            let longest = path.iter().cloned().fold(0.0, f64::max);
            assert!(longest <= bound, "path {longest} over the bound {bound}");
            assert!(longest > 0.0);
        }
    }
}
