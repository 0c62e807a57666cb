//! The built-in Franka Emika Panda (../shared/specs/environments.md): modified DH (Craig),
//! link boxes from the collision meshes, the hand and a box for both fingers.

use crate::model::{Joint, JointLimits, Link, LinkBox, Pose, RobotModel};
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

/// Modified DH rows `(a, d, alpha)` for joints 1..7 and the flange.
pub const PANDA_DH: [(f64, f64, f64); 8] = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -FRAC_PI_2),
    (0.0, 0.316, FRAC_PI_2),
    (0.0825, 0.0, FRAC_PI_2),
    (-0.0825, 0.384, -FRAC_PI_2),
    (0.0, 0.0, FRAC_PI_2),
    (0.088, 0.0, FRAC_PI_2),
    (0.0, 0.107, 0.0),
];

pub const Q_MIN: [f64; 7] = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973];
pub const Q_MAX: [f64; 7] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
pub const QD_MAX: [f64; 7] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
pub const QDD_MAX: [f64; 7] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];

/// Link boxes `(name, min, max)` in each link's frame (metres).
pub const PANDA_LINK_BOXES: [(&str, [f64; 3], [f64; 3]); 7] = [
    ("link1", [-0.055, -0.129, -0.192], [0.055, 0.055, 0.055]),
    ("link2", [-0.055, -0.194, -0.055], [0.055, 0.055, 0.130]),
    ("link3", [-0.055, -0.055, -0.121], [0.138, 0.111, 0.055]),
    ("link4", [-0.138, -0.055, -0.055], [0.055, 0.124, 0.111]),
    ("link5", [-0.055, -0.055, -0.265], [0.055, 0.130, 0.052]),
    ("link6", [-0.048, -0.051, -0.044], [0.132, 0.082, 0.056]),
    ("link7", [-0.044, -0.044, 0.052], [0.081, 0.081, 0.107]),
];

/// The hand box, in the hand frame.
pub const HAND_BOX: ([f64; 3], [f64; 3]) = ([-0.032, -0.104, -0.026], [0.032, 0.100, 0.066]);

/// One box for both fingers at any opening, in the hand frame: each finger box
/// `[-.011, 0, 0]..[.011, .026, .054]` sits at `z = 0.0584`, `y = +-w` (w in [0, 0.04],
/// the right one turned by pi about z), so together they stay in
/// `x in [-.011, .011]`, `|y| <= .066`, `z in [.0584, .1124]`.
pub const FINGERS_BOX: ([f64; 3], [f64; 3]) = ([-0.011, -0.066, 0.0584], [0.011, 0.066, 0.1124]);

/// Rotation about x by a DH twist; cos/sin of +-pi/2 are snapped to exact 0/+-1 (the
/// model means the exact right angle, f64 would leave 6e-17).
fn rot_x(alpha: f64) -> Matrix3<f64> {
    let snap = |x: f64| if x.abs() < 1e-15 { 0.0 } else { x };
    let (s, c) = (snap(alpha.sin()), snap(alpha.cos()));
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

fn aabb_box(min: [f64; 3], max: [f64; 3]) -> LinkBox {
    let lo = Vector3::from(min);
    let hi = Vector3::from(max);
    LinkBox::axis_aligned((lo + hi) * 0.5, (hi - lo) * 0.5).expect("the built-in link boxes are valid")
}

/// `RotX(alpha) TransX(a) RotZ(q) TransZ(d)` written as an origin pose followed by RotZ(q):
/// RotZ leaves the z axis fixed, so TransZ(d) moves before it.
fn dh_origin(a: f64, d: f64, alpha: f64) -> Pose {
    let r = rot_x(alpha);
    Pose {
        rotation: r,
        translation: Vector3::new(a, 0.0, 0.0) + r * Vector3::new(0.0, 0.0, d),
    }
}

/// The Panda with links `link1..link7`, `link8` (flange, no volume), `hand`, `fingers`.
pub fn panda() -> RobotModel {
    let mut links = Vec::with_capacity(10);
    for (i, &(a, d, alpha)) in PANDA_DH.iter().take(7).enumerate() {
        let (name, min, max) = PANDA_LINK_BOXES[i];
        links.push(Link {
            name: name.to_string(),
            parent: if i == 0 { None } else { Some(i - 1) },
            origin: dh_origin(a, d, alpha),
            joint: Joint::Revolute {
                axis: Vector3::z(),
                index: i,
            },
            volumes: vec![aabb_box(min, max)],
        });
    }
    let (a, d, alpha) = PANDA_DH[7];
    links.push(Link {
        name: "link8".into(),
        parent: Some(6),
        origin: dh_origin(a, d, alpha),
        joint: Joint::Fixed,
        volumes: vec![],
    });
    let (c, s) = ((-FRAC_PI_4).cos(), (-FRAC_PI_4).sin());
    let hand_rot = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
    links.push(Link {
        name: "hand".into(),
        parent: Some(7),
        origin: Pose {
            rotation: hand_rot,
            translation: Vector3::zeros(),
        },
        joint: Joint::Fixed,
        volumes: vec![aabb_box(HAND_BOX.0, HAND_BOX.1)],
    });
    links.push(Link {
        name: "fingers".into(),
        parent: Some(8),
        origin: Pose::identity(),
        joint: Joint::Fixed,
        volumes: vec![aabb_box(FINGERS_BOX.0, FINGERS_BOX.1)],
    });
    RobotModel {
        name: "panda".into(),
        links,
        n_joints: 7,
        limits: JointLimits {
            q_min: Q_MIN.to_vec(),
            q_max: Q_MAX.to_vec(),
            qd_max: QD_MAX.to_vec(),
            qdd_max: Some(QDD_MAX.to_vec()),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fk::link_poses;

    #[test]
    fn flange_at_zero_configuration() {
        // Golden number of the Panda's DH table: flange at (0.088, 0, 0.926) for q = 0.
        let m = panda();
        m.validate().unwrap();
        let poses = link_poses(&m, &Pose::identity(), &[0.0; 7]);
        let f = poses[m.link_index("link8").unwrap()].translation;
        assert!((f - Vector3::new(0.088, 0.0, 0.926)).norm() < 1e-12, "{f}");
        // The flange points down at q = 0 (z axis = -world z).
        let r = poses[7].rotation;
        assert!((r.column(2) - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn ready_pose_tcp() {
        // Franka's "ready" pose puts the TCP (0.1034 beyond the flange) at about
        // (0.307, 0, 0.487) with the gripper pointing down.
        let q = [0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4];
        let poses = link_poses(&panda(), &Pose::identity(), &q);
        let tcp = poses[7].apply(&Vector3::new(0.0, 0.0, 0.1034));
        assert!((tcp - Vector3::new(0.3069, 0.0, 0.4869)).norm() < 1e-3, "{tcp}");
    }
}
