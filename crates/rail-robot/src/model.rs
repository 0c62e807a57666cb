//! Kinematic trees of revolute and fixed joints with box link volumes.

use crate::error::RobotError;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rail_sets::OrientedBox;

/// A rigid transform `x -> rotation * x + translation`: a proper rotation and a finite
/// translation, checked at construction (a scaled or singular matrix would silently move or
/// collapse the robot). Kept as a matrix, not an `Isometry3`, because every kinematic product
/// and the interval arithmetic of the verifier multiply its entries; it converts to and from
/// nalgebra's (and parry's) `Isometry3` for callers that hold poses that way.
///
/// ```
/// use nalgebra::{Isometry3, UnitQuaternion, Vector3};
/// use rail_robot::Pose;
/// let p = Pose::new(UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 0.0)).unwrap();
/// assert!((p.apply(&Vector3::zeros()) - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-15);
/// assert!(Pose::from_matrix(nalgebra::Matrix3::zeros(), Vector3::zeros()).is_err());
/// let iso: Isometry3<f64> = p.into();
/// let back = Pose::from_isometry(&iso).unwrap();
/// assert!((back.rotation() - p.rotation()).norm() < 1e-15);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub(crate) rotation: Matrix3<f64>,
    pub(crate) translation: Vector3<f64>,
}

impl Pose {
    pub fn identity() -> Self {
        Pose {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// From a unit quaternion and a finite translation.
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>) -> Result<Self, RobotError> {
        Self::from_matrix(*rotation.to_rotation_matrix().matrix(), translation)
    }

    /// From a rotation matrix (proper, orthonormal to 1e-9) and a finite translation.
    pub fn from_matrix(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Result<Self, RobotError> {
        if let Some(k) = translation.iter().position(|x| !x.is_finite()) {
            return Err(RobotError::invalid(
                format!("translation[{k}]"),
                "must be a finite number",
            ));
        }
        // The box check is the rotation check: one definition of "proper rotation".
        rail_sets::OrientedBox::from_rotation_matrix(Vector3::zeros(), Vector3::zeros(), rotation)
            .map_err(|e| RobotError::invalid("rotation", e.reason))?;
        Ok(Pose { rotation, translation })
    }

    /// From `[w, x, y, z]` (normalised robustly, see [`rail_sets::unit_quaternion`]) and a
    /// translation.
    pub fn from_wxyz(wxyz: [f64; 4], translation: [f64; 3]) -> Result<Self, RobotError> {
        let q = rail_sets::unit_quaternion(wxyz).map_err(|e| RobotError::invalid("rotation", e.reason))?;
        Self::new(q, Vector3::from(translation))
    }

    /// From nalgebra's rigid transform (its translation must be finite).
    pub fn from_isometry(iso: &Isometry3<f64>) -> Result<Self, RobotError> {
        Self::new(iso.rotation, iso.translation.vector)
    }

    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }

    pub fn translation(&self) -> &Vector3<f64> {
        &self.translation
    }

    pub fn compose(&self, o: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * o.rotation,
            translation: self.translation + self.rotation * o.translation,
        }
    }
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * x + self.translation
    }
}

impl From<Pose> for Isometry3<f64> {
    fn from(p: Pose) -> Self {
        let r = Rotation3::from_matrix_unchecked(p.rotation);
        Isometry3::from_parts(
            Translation3::from(p.translation),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }
}

/// How a link moves relative to its parent, after the fixed `origin` transform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Joint {
    Fixed,
    /// Rotation about the unit `axis` (in the link frame) by joint variable `index`.
    Revolute {
        axis: Vector3<f64>,
        index: usize,
    },
}

/// A link volume: an oriented box in the link's own frame.
pub type LinkBox = OrientedBox;

#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    pub name: String,
    /// Parent link, `None` for the root (attached to the robot base).
    pub parent: Option<usize>,
    /// Transform from the parent frame to this link's frame at joint value 0.
    pub origin: Pose,
    pub joint: Joint,
    /// Collision volumes; empty links take part in the kinematics only.
    pub volumes: Vec<LinkBox>,
}

/// Position, velocity and acceleration limits per joint variable.
#[derive(Clone, Debug, PartialEq)]
pub struct JointLimits {
    pub q_min: Vec<f64>,
    pub q_max: Vec<f64>,
    pub qd_max: Vec<f64>,
    /// `None` when the model has no acceleration limits (URDF); plans must then give one.
    pub qdd_max: Option<Vec<f64>>,
}

/// A robot: links in topological order (a parent precedes its children).
#[derive(Clone, Debug, PartialEq)]
pub struct RobotModel {
    pub name: String,
    pub links: Vec<Link>,
    pub n_joints: usize,
    pub limits: JointLimits,
}

impl RobotModel {
    /// Check the invariants every algorithm relies on.
    pub fn validate(&self) -> Result<(), RobotError> {
        let mut seen = vec![false; self.n_joints];
        for (i, l) in self.links.iter().enumerate() {
            if let Some(p) = l.parent {
                if p >= i {
                    return Err(RobotError::invalid(
                        format!("link {}", l.name),
                        "its parent must precede it (links in topological order)",
                    ));
                }
            }
            if let Joint::Revolute { axis, index } = l.joint {
                if index >= self.n_joints || seen[index] {
                    return Err(RobotError::invalid(
                        format!("link {}", l.name),
                        format!(
                            "joint variable {index} must be in 0..{} and drive one link only",
                            self.n_joints
                        ),
                    ));
                }
                seen[index] = true;
                if !((axis.norm() - 1.0).abs() <= 1e-12) {
                    return Err(RobotError::invalid(
                        format!("link {} joint axis", l.name),
                        "must be a unit vector",
                    ));
                }
            }
        }
        if seen.iter().any(|s| !s) {
            return Err(RobotError::invalid("joints", "some joint variable drives no link"));
        }
        let l = &self.limits;
        if l.q_min.len() != self.n_joints || l.q_max.len() != self.n_joints || l.qd_max.len() != self.n_joints {
            return Err(RobotError::invalid("limits", "one limit per joint expected"));
        }
        for j in 0..self.n_joints {
            if !(l.q_min[j] <= l.q_max[j]) {
                return Err(RobotError::invalid(
                    format!("limits.q_min[{j}]"),
                    "must be <= q_max, not NaN",
                ));
            }
            if !(l.qd_max[j] > 0.0) {
                return Err(RobotError::invalid(
                    format!("limits.qd_max[{j}]"),
                    "must be > 0, not NaN",
                ));
            }
        }
        if let Some(a) = &l.qdd_max {
            if a.len() != self.n_joints {
                return Err(RobotError::invalid("limits.qdd_max", "one limit per joint expected"));
            }
            if let Some(j) = a.iter().position(|x| !(x.is_finite() && *x > 0.0)) {
                return Err(RobotError::invalid(
                    format!("limits.qdd_max[{j}]"),
                    "must be a finite number > 0",
                ));
            }
        }
        Ok(())
    }

    /// Index of the link called `name`.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }
}
