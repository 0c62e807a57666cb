//! Franka Panda kinematics (modified DH, Craig convention), link boxes and limits.

use crate::geom::{add, col, mat_mul, quat_to_mat, rot_x, rot_z, scale, Obb, Pose, V3};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

/// Names of the boxes returned by [`panda_link_obbs`], in index order.
pub const LINK_NAMES: [&str; 9] = [
    "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand", "fingers",
];

/// `(a, d, alpha)` for joints 1..7 and the fixed flange (frame 8).
const DH: [(f64, f64, f64); 8] = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -FRAC_PI_2),
    (0.0, 0.316, FRAC_PI_2),
    (0.0825, 0.0, FRAC_PI_2),
    (-0.0825, 0.384, -FRAC_PI_2),
    (0.0, 0.0, FRAC_PI_2),
    (0.088, 0.0, FRAC_PI_2),
    (0.0, 0.107, 0.0),
];

/// Link boxes `(min, max)`: links 1..7 in DH frames 1..7, hand and fingers in the hand frame.
const LINK_BOXES: [(V3, V3); 9] = [
    ([-0.055, -0.129, -0.192], [0.055, 0.055, 0.055]),
    ([-0.055, -0.194, -0.055], [0.055, 0.055, 0.130]),
    ([-0.055, -0.055, -0.121], [0.138, 0.111, 0.055]),
    ([-0.138, -0.055, -0.055], [0.055, 0.124, 0.111]),
    ([-0.055, -0.055, -0.265], [0.055, 0.130, 0.052]),
    ([-0.048, -0.051, -0.044], [0.132, 0.082, 0.056]),
    ([-0.044, -0.044, 0.052], [0.081, 0.081, 0.107]),
    ([-0.032, -0.104, -0.026], [0.032, 0.100, 0.066]),
    ([-0.011, -0.066, 0.0584], [0.011, 0.066, 0.1124]),
];

/// One modified-DH step, `RotX(alpha) * TransX(a) * RotZ(q) * TransZ(d)`.
///
/// Multiplied out: the rotation is `RotX(alpha) RotZ(q)` and the translation
/// is `(a, 0, 0)` (RotX leaves the x axis fixed) plus `d` along the new z axis.
fn dh_step(a: f64, d: f64, alpha: f64, q: f64) -> Pose {
    let rot = mat_mul(&rot_x(alpha), &rot_z(q));
    Pose {
        pos: add([a, 0.0, 0.0], scale(col(&rot, 2), d)),
        rot,
    }
}

/// Poses of DH frames 1..8 (index 7 is the flange) relative to the robot base.
pub(crate) fn dh_frames(q: &[f64; 7]) -> [Pose; 8] {
    let mut pose = Pose {
        rot: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        pos: [0.0; 3],
    };
    std::array::from_fn(|i| {
        let (a, d, alpha) = DH[i];
        // The flange (i = 7) is a fixed frame: its "joint angle" is 0.
        pose = pose.compose(&dh_step(a, d, alpha, q.get(i).copied().unwrap_or(0.0)));
        pose
    })
}

/// The hand frame: the flange turned by -pi/4 about its own z axis.
pub(crate) fn hand_frame(flange: &Pose) -> Pose {
    flange.compose(&Pose {
        rot: rot_z(-FRAC_PI_4),
        pos: [0.0; 3],
    })
}

/// World-frame boxes of the 9 bodies named in [`LINK_NAMES`] at configuration
/// `q`, with the robot base at `base_pos` rotated by the quaternion
/// `base_wxyz` (`[w, x, y, z]`, normalised here).
///
/// # Panics
/// If `base_wxyz` is zero or not finite.
pub fn panda_link_obbs(q: &[f64; 7], base_pos: [f64; 3], base_wxyz: [f64; 4]) -> [Obb; 9] {
    let base = Pose {
        rot: quat_to_mat(base_wxyz),
        pos: base_pos,
    };
    let frames = dh_frames(q);
    let hand = hand_frame(&frames[7]);
    std::array::from_fn(|i| {
        let local = if i < 7 { frames[i] } else { hand };
        let (min, max) = LINK_BOXES[i];
        Obb::from_local(&base.compose(&local), min, max)
    })
}

/// Flange (frame 8) origin with the base at the world origin, unrotated.
pub fn panda_flange_position(q: &[f64; 7]) -> [f64; 3] {
    dh_frames(q)[7].pos
}

/// Per-joint limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Lower position limits (rad).
    pub q_min: [f64; 7],
    /// Upper position limits (rad).
    pub q_max: [f64; 7],
    /// Symmetric velocity limits (rad/s).
    pub qd_max: [f64; 7],
    /// Symmetric acceleration limits (rad/s^2).
    pub qdd_max: [f64; 7],
}

/// The Franka Panda's joint limits.
pub fn panda_limits() -> Limits {
    Limits {
        q_min: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973],
        q_max: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
        qd_max: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61],
        qdd_max: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{cross, dot, mat_vec, norm, sub};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn close(a: V3, b: V3, tol: f64) -> bool {
        norm(sub(a, b)) <= tol
    }

    fn random_q(rng: &mut impl Rng) -> [f64; 7] {
        let l = panda_limits();
        std::array::from_fn(|j| rng.gen_range(l.q_min[j]..l.q_max[j]))
    }

    #[test]
    fn golden_flange_at_zero() {
        assert!(close(panda_flange_position(&[0.0; 7]), [0.088, 0.0, 0.926], 1e-12));
    }

    #[test]
    fn first_joint_spins_about_base_z() {
        let p = panda_flange_position(&[FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(close(p, [0.0, 0.088, 0.926], 1e-12), "{p:?}");
    }

    #[test]
    fn rotations_are_orthonormal_at_random_q() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            for obb in panda_link_obbs(&random_q(&mut rng), [0.3, -0.2, 0.1], [0.9, 0.1, -0.3, 0.2]) {
                let ax = obb.axes;
                for i in 0..3 {
                    for j in 0..3 {
                        let expect = if i == j { 1.0 } else { 0.0 };
                        assert!((dot(ax[i], ax[j]) - expect).abs() < 1e-12);
                    }
                }
                assert!(close(cross(ax[0], ax[1]), ax[2], 1e-12), "right-handed");
            }
        }
    }

    #[test]
    fn hand_is_flange_turned_minus_quarter_pi() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let flange = dh_frames(&random_q(&mut rng))[7];
        let hand = hand_frame(&flange);
        let (fx, fy) = (col(&flange.rot, 0), col(&flange.rot, 1));
        let (c, s) = (FRAC_PI_4.cos(), FRAC_PI_4.sin());
        assert!(close(col(&hand.rot, 0), sub(scale(fx, c), scale(fy, s)), 1e-12));
        assert!(close(col(&hand.rot, 1), add(scale(fx, s), scale(fy, c)), 1e-12));
        assert!(close(col(&hand.rot, 2), col(&flange.rot, 2), 1e-12));
        assert_eq!(hand.pos, flange.pos);
    }

    #[test]
    fn boxes_follow_the_base_placement() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let q = random_q(&mut rng);
        let local = panda_link_obbs(&q, [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
        let (pos, wxyz) = ([1.0, 2.0, -0.5], [0.5, 0.5, -0.5, 0.5]);
        let rot = quat_to_mat(wxyz);
        for (l, w) in local.iter().zip(panda_link_obbs(&q, pos, wxyz)) {
            assert!(close(w.center, add(mat_vec(&rot, l.center), pos), 1e-12));
            for k in 0..3 {
                assert!(close(w.axes[k], mat_vec(&rot, l.axes[k]), 1e-12));
            }
            assert_eq!(w.half, l.half);
        }
    }

    #[test]
    fn fingers_sit_beyond_the_flange() {
        // At q = 0 the flange z axis points down, so the fingers hang below it.
        let obbs = panda_link_obbs(&[0.0; 7], [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
        let f = obbs[8].center;
        assert!(close(f, [0.088, 0.0, 0.926 - 0.0854], 1e-12), "{f:?}");
    }
}
