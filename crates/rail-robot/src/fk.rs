//! Point forward kinematics (exact up to floating point): the frame of every link.

use crate::model::{Joint, Pose, RobotModel};
use rail_sets::rodrigues::rotation;

/// World pose of every link for configuration `q`, the robot base at `base`.
pub fn link_poses(model: &RobotModel, base: &Pose, q: &[f64]) -> Vec<Pose> {
    assert_eq!(q.len(), model.n_joints, "configuration length");
    let mut out: Vec<Pose> = Vec::with_capacity(model.links.len());
    for l in &model.links {
        let parent = l.parent.map_or(*base, |p| out[p]);
        let mut pose = parent.compose(&l.origin);
        if let Joint::Revolute { axis, index } = l.joint {
            pose.rotation *= rotation(&axis, q[index]);
        }
        out.push(pose);
    }
    out
}
