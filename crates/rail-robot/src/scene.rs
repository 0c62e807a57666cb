//! The JSON-facing scene and plan schemas (see the README) and their validation into
//! [`Scene`] and [`HeadPlan`]. Every error names the offending field.

use crate::error::RobotError;
use crate::model::{Pose, RobotModel};
use crate::panda::panda;
use crate::urdf::load_urdf;
use crate::verify::{HeadPlan, Scene};
use nalgebra::{UnitQuaternion, Vector3};
use rail_sets::OrientedBox;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(untagged, expecting = "a robot name (\"panda\") or {\"urdf\": PATH}")]
pub enum RobotSpec {
    Builtin(String),
    Urdf { urdf: PathBuf },
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BaseSpec {
    #[serde(default)]
    pub position: [f64; 3],
    #[serde(default)]
    pub rotation: Option<[f64; 4]>,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    pub center: [f64; 3],
    pub half_extents: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<[f64; 4]>,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    pub robot: RobotSpec,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<BaseSpec>,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlanSpec {
    pub dt: f64,
    pub q: Vec<Vec<f64>>,
    pub qd: Vec<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accel_bound: Option<Vec<f64>>,
}

fn finite<const N: usize>(v: &[f64; N], field: &str) -> Result<(), RobotError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(RobotError::invalid(format!("{field}[{i}]"), "must be a finite number")),
        None => Ok(()),
    }
}

/// A unit quaternion from `[w, x, y, z]`, normalised robustly (scaled by its largest
/// component first, so huge or tiny components keep their rotation); zero or non-finite is
/// an error naming `field`.
pub fn quaternion(q: &[f64; 4], field: &str) -> Result<UnitQuaternion<f64>, RobotError> {
    finite(q, field)?;
    rail_sets::unit_quaternion(*q).map_err(|e| RobotError::invalid(field, e.reason))
}

impl SceneSpec {
    /// Validate and build; a relative URDF path is resolved against `dir` (the scene
    /// file's directory).
    pub fn build(&self, dir: &Path) -> Result<Scene, RobotError> {
        let robot: RobotModel = match &self.robot {
            RobotSpec::Builtin(name) if name == "panda" => panda(),
            RobotSpec::Builtin(name) => {
                return Err(RobotError::invalid(
                    "robot",
                    format!("unknown robot \"{name}\" (built in: \"panda\"; or give {{\"urdf\": PATH}})"),
                ))
            }
            RobotSpec::Urdf { urdf } => load_urdf(&if urdf.is_absolute() {
                urdf.clone()
            } else {
                dir.join(urdf)
            })?,
        };
        let base = match &self.base {
            None => Pose::identity(),
            Some(b) => {
                finite(&b.position, "base.position")?;
                let rot = match &b.rotation {
                    Some(q) => quaternion(q, "base.rotation")?,
                    None => UnitQuaternion::identity(),
                };
                Pose::new(rot, Vector3::from(b.position)).map_err(|e| RobotError::invalid("base", e.to_string()))?
            }
        };
        let mut obstacles = Vec::with_capacity(self.obstacles.len());
        for (i, o) in self.obstacles.iter().enumerate() {
            finite(&o.center, &format!("obstacles[{i}].center"))?;
            finite(&o.half_extents, &format!("obstacles[{i}].half_extents"))?;
            if let Some(k) = o.half_extents.iter().position(|h| *h < 0.0) {
                return Err(RobotError::invalid(
                    format!("obstacles[{i}].half_extents[{k}]"),
                    "must be >= 0",
                ));
            }
            let rotation = match &o.rotation {
                Some(q) => *quaternion(q, &format!("obstacles[{i}].rotation"))?
                    .to_rotation_matrix()
                    .matrix(),
                None => nalgebra::Matrix3::identity(),
            };
            let b = OrientedBox::from_rotation_matrix(Vector3::from(o.center), Vector3::from(o.half_extents), rotation)
                .map_err(|e| RobotError::invalid(format!("obstacles[{i}]"), e.reason))?;
            obstacles.push(b);
        }
        Ok(Scene { robot, base, obstacles })
    }
}

impl PlanSpec {
    /// Validate against `robot`; `accel_bound` defaults to the robot's acceleration limits.
    pub fn build(&self, robot: &RobotModel) -> Result<HeadPlan, RobotError> {
        self.clone().into_plan(robot)
    }

    /// As [`PlanSpec::build`], moving the knots instead of copying them (a batch of plans
    /// read from a file is consumed this way).
    pub fn into_plan(self, robot: &RobotModel) -> Result<HeadPlan, RobotError> {
        let accel_bound = match (self.accel_bound, &robot.limits.qdd_max) {
            (Some(a), _) => a,
            (None, Some(a)) => a.clone(),
            (None, None) => {
                return Err(RobotError::invalid(
                    "accel_bound",
                    format!("required: robot \"{}\" has no acceleration limits", robot.name),
                ))
            }
        };
        HeadPlan::for_robot(self.dt, self.q, self.qd, accel_bound, robot.n_joints)
    }
}
