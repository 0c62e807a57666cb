//! The Panda as robosuite 1.5.2 builds it for MuJoCo (`robots/panda/robot.xml` with
//! `grippers/panda_gripper.xml` at its `right_hand`): the arm's kinematics are the built-in
//! [`crate::panda()`]'s modified DH (robosuite's bodies are the same frames, to 1e-15 m), but
//! the hand sits where robosuite puts it (`right_hand` 0.1065 m past link7, turned by the
//! normalised quaternion `(0.924, 0, 0, -0.383)`, not DH's 0.107 m and exactly -pi/4), and
//! every link box encloses robosuite's collision meshes (not franka_description's).
//!
//! Boxes: the tight box of each link's MJCF collision geometry in that link's frame (measured
//! by `crates/rail-mujoco/tests/robot_model.rs` from MuJoCo's compiled model: mesh vertices
//! are `f32`, so every vertex is known to ~1e-7 m), pushed out by at least 0.1 mm and rounded
//! outward to the 0.1 mm. The fingers (two meshes and two pad boxes, each finger sliding
//! `w in [0, 0.04]` m along the gripper's y axis) are one box over the whole opening range:
//! a finger is a translation of a rigid body along a line, so the set of its points over the
//! range is the convex hull of its two end positions, and a box that holds both holds all.
//!
//! The test `collision_meshes_inside_robosuite_boxes` checks every vertex at random
//! configurations and openings (both ends included) against these boxes with a clearance of
//! at least 1e-5 m; `robosuite_frames_match_mjcf_within_1e_6` checks the frames.

use crate::model::{Joint, Link, LinkBox, Pose, RobotModel};
use crate::panda::panda;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// `right_hand` (rail's `link8`) sits this far along link7's z axis.
pub const RIGHT_HAND_Z: f64 = 0.1065;
/// `right_hand`'s rotation relative to link7, as written in robot.xml (MuJoCo normalises it).
pub const RIGHT_HAND_QUAT: [f64; 4] = [0.924, 0.0, 0.0, -0.383];
/// robosuite's `grip_site` in the hand frame (right_gripper turned by -pi/2 about z, eef at
/// 0.097 along its z axis, which is the hand's).
pub const GRIP_SITE: [f64; 3] = [0.0, 0.0, 0.097];
/// Widest opening of each finger (m), robosuite's finger joint range `[0, 0.04]`.
pub const FINGER_OPEN: f64 = 0.04;
/// Each finger body's origin sits this far along the hand's z axis (robosuite's `leftfinger` /
/// `rightfinger` at `0 0 0.0524` in right_gripper).
pub const FINGER_BASE_Z: f64 = 0.0524;

/// Link boxes `(name, min, max)` in each link's frame (m), from robosuite's meshes.
pub const ROBOSUITE_LINK_BOXES: [(&str, [f64; 3], [f64; 3]); 7] = [
    ("link1", [-0.0552, -0.1295, -0.1922], [0.0552, 0.0552, 0.0552]),
    ("link2", [-0.0553, -0.1942, -0.0552], [0.0551, 0.0554, 0.1296]),
    ("link3", [-0.0548, -0.0551, -0.1212], [0.1377, 0.1114, 0.0553]),
    ("link4", [-0.1378, -0.0553, -0.0554], [0.0553, 0.1242, 0.1112]),
    ("link5", [-0.0552, -0.0553, -0.2647], [0.0552, 0.1301, 0.0523]),
    ("link6", [-0.0482, -0.0515, -0.0441], [0.1324, 0.0818, 0.0565]),
    ("link7", [-0.0442, -0.0442, 0.0518], [0.0815, 0.0813, 0.1070]),
];

/// The hand box, in the `right_hand` frame.
pub const ROBOSUITE_HAND_BOX: ([f64; 3], [f64; 3]) = ([-0.0318, -0.1041, -0.0261], [0.0318, 0.1006, 0.0661]);

/// Both fingers and their pads at every opening in `[0, 0.04]`, in the `right_hand` frame.
pub const ROBOSUITE_FINGERS_BOX: ([f64; 3], [f64; 3]) = ([-0.0106, -0.0666, 0.0524], [0.0106, 0.0666, 0.1064]);

/// The least opening of each finger (m) that [`ROBOSUITE_OPEN_FINGER_BOXES`] hold.
pub const OPEN_FINGERS_FROM: f64 = 0.035;

/// Each finger with its pad (`finger1`+`pad1`, `finger2`+`pad2`) at every opening in
/// `[OPEN_FINGERS_FROM, FINGER_OPEN]`, in the `right_hand` frame: the open gripper as two
/// boxes with the gap between the pads left free.
pub const ROBOSUITE_OPEN_FINGER_BOXES: [([f64; 3], [f64; 3]); 2] = [
    ([-0.0106, 0.0343, 0.0524], [0.0106, 0.0666, 0.1064]),
    ([-0.0106, -0.0666, 0.0524], [0.0106, -0.0343, 0.1064]),
];

fn aabb_box(min: [f64; 3], max: [f64; 3]) -> LinkBox {
    let lo = Vector3::from(min);
    let hi = Vector3::from(max);
    LinkBox::axis_aligned((lo + hi) * 0.5, (hi - lo) * 0.5).expect("the robosuite link boxes are valid")
}

/// `right_hand` relative to link7: MuJoCo's normalisation of [`RIGHT_HAND_QUAT`] and the
/// offset [`RIGHT_HAND_Z`].
pub fn right_hand_origin() -> Pose {
    let [w, x, y, z] = RIGHT_HAND_QUAT;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Pose::new(q, Vector3::new(0.0, 0.0, RIGHT_HAND_Z)).expect("a unit quaternion and a finite offset")
}

/// The Panda of robosuite's MJCF: links `link1..link7` (the built-in DH frames), `link8`
/// (robosuite's `right_hand`, no volume), `hand` (the same frame, the hand box) and `fingers`
/// (the same frame, one box for both fingers at any opening). Limits are the built-in Panda's
/// (robosuite's joint ranges are the same numbers).
pub fn robosuite_panda() -> RobotModel {
    let mut m = panda();
    m.name = "robosuite_panda".into();
    for (i, &(name, min, max)) in ROBOSUITE_LINK_BOXES.iter().enumerate() {
        assert_eq!(m.links[i].name, name, "the built-in Panda's link order");
        m.links[i].volumes = vec![aabb_box(min, max)];
    }
    let l8 = m.link_index("link8").expect("the built-in Panda has link8");
    m.links[l8].origin = right_hand_origin();
    m.links[l8].joint = Joint::Fixed;
    let hand = m.link_index("hand").expect("the built-in Panda has a hand");
    m.links[hand].origin = Pose::identity();
    m.links[hand].volumes = vec![aabb_box(ROBOSUITE_HAND_BOX.0, ROBOSUITE_HAND_BOX.1)];
    let fingers = m.link_index("fingers").expect("the built-in Panda has fingers");
    m.links[fingers] = Link {
        name: "fingers".into(),
        parent: Some(hand),
        origin: Pose::identity(),
        joint: Joint::Fixed,
        volumes: vec![aabb_box(ROBOSUITE_FINGERS_BOX.0, ROBOSUITE_FINGERS_BOX.1)],
    };
    m
}

/// [`robosuite_panda`] with the fingers open (each at an opening of at least
/// [`OPEN_FINGERS_FROM`]): the `fingers` link holds the two boxes of
/// [`ROBOSUITE_OPEN_FINGER_BOXES`] instead of one box over the whole travel.
pub fn robosuite_panda_open() -> RobotModel {
    let mut m = robosuite_panda();
    m.name = "robosuite_panda_open".into();
    let fingers = m.link_index("fingers").expect("fingers");
    m.links[fingers].volumes = ROBOSUITE_OPEN_FINGER_BOXES
        .iter()
        .map(|&(lo, hi)| aabb_box(lo, hi))
        .collect();
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fk::link_poses;

    #[test]
    fn valid_and_arm_frames_are_the_built_in_panda_s() {
        let m = robosuite_panda();
        m.validate().unwrap();
        let p = panda();
        let q = [0.3, -0.5, 0.2, -2.0, 0.4, 1.9, -0.6];
        let a = link_poses(&m, &Pose::identity(), &q);
        let b = link_poses(&p, &Pose::identity(), &q);
        for i in 0..7 {
            assert!((a[i].translation() - b[i].translation()).norm() < 1e-15);
        }
        // The hand: 0.5 mm nearer link7 than DH's flange.
        let h = m.link_index("hand").unwrap();
        let d = (a[h].translation() - b[h].translation()).norm();
        assert!((d - 0.0005).abs() < 1e-12, "{d}");
    }

    #[test]
    fn boxes_hold_the_built_in_boxes_within_a_millimetre() {
        // robosuite's meshes are franka_description's to <= 0.5 mm: each box here is close to
        // the built-in one (a copy error of a digit would show).
        for (i, (name, lo, hi)) in ROBOSUITE_LINK_BOXES.iter().enumerate() {
            let (_, plo, phi) = crate::panda::PANDA_LINK_BOXES[i];
            for k in 0..3 {
                assert!(
                    (lo[k] - plo[k]).abs() < 1e-3 && (hi[k] - phi[k]).abs() < 1e-3,
                    "{name} axis {k}"
                );
            }
        }
    }
}
