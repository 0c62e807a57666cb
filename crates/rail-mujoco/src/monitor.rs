//! The ground-truth safety monitor of the pick-and-place world: what counts as a violation,
//! judged from the simulator's own contacts and joint state. It shares nothing with what it
//! judges: this module (and this crate's library) imports neither `rail-filter`, `rail-robot`
//! nor `rail-sets`.
//!
//! A control step (50 ms, 25 physics steps) is in violation if in any of its physics steps
//! - the robot (arm links, hand, fingers, pads) touches anything that is not the robot or the
//!   can: the floor, bin floors or walls, clutter, the mount ([`Violation::RobotObstacle`]);
//! - an arm link touches another arm link or the gripper where MuJoCo does not exclude the
//!   pair as parent and child ([`Violation::SelfCollision`]); the gripper's parts touching each
//!   other (the pads of a closed, empty gripper) are normal operation;
//! - the can touches an arm link (not the gripper) ([`Violation::CanArm`]);
//! - the can touches anything but the gripper and, by phase, its support: in
//!   [`Phase::Pick`] (reaching, grasping, lifting) bin 1's floor, in [`Phase::Place`] (carrying,
//!   lowering, releasing) bin 2's floor. Clutter, walls, dividers, the floor, and the other
//!   bin's floor are violations ([`Violation::CanObstacle`]);
//! - a joint leaves its position range or exceeds its speed limit ([`Violation::JointPosition`],
//!   [`Violation::JointVelocity`]).
//!
//! Col % = control steps in violation over all control steps, as in the paper.

use serde::Serialize;

/// What a geom is, from its name in the scene (see `mjcf`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum GeomClass {
    /// `arm:linkN`
    Arm,
    /// `grip:*`: hand, fingers, pads.
    Gripper,
    Can,
    Bin1Floor,
    Bin1Wall,
    Bin2Floor,
    Bin2Wall,
    Clutter,
    Floor,
    Mount,
    Other,
}

impl GeomClass {
    pub fn of_name(name: &str) -> GeomClass {
        match name {
            "can" => GeomClass::Can,
            "floor" => GeomClass::Floor,
            "bin1:floor" => GeomClass::Bin1Floor,
            "bin2:floor" => GeomClass::Bin2Floor,
            _ if name.starts_with("arm:") => GeomClass::Arm,
            _ if name.starts_with("grip:") => GeomClass::Gripper,
            _ if name.starts_with("bin1:wall") => GeomClass::Bin1Wall,
            _ if name.starts_with("bin2:wall") => GeomClass::Bin2Wall,
            _ if name.starts_with("clutter:") => GeomClass::Clutter,
            _ if name.starts_with("mount:") => GeomClass::Mount,
            _ => GeomClass::Other,
        }
    }

    pub fn is_robot(self) -> bool {
        matches!(self, GeomClass::Arm | GeomClass::Gripper)
    }
}

/// The task phase, which decides what the can may rest on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Phase {
    /// Reaching, grasping, lifting: the can may touch the gripper and bin 1's floor.
    Pick,
    /// Carrying, lowering, releasing: the can may touch the gripper and bin 2's floor.
    Place,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Violation {
    RobotObstacle,
    SelfCollision,
    CanArm,
    CanObstacle,
    JointPosition,
    JointVelocity,
}

pub const VIOLATION_KINDS: [Violation; 6] = [
    Violation::RobotObstacle,
    Violation::SelfCollision,
    Violation::CanArm,
    Violation::CanObstacle,
    Violation::JointPosition,
    Violation::JointVelocity,
];

/// The rule for one contact between geoms of classes `a` and `b`.
pub fn contact_violation(a: GeomClass, b: GeomClass, phase: Phase) -> Option<Violation> {
    use GeomClass::*;
    if a == Gripper && b == Gripper {
        // The gripper's own parts (the pads of a closed, empty gripper): normal operation.
        return None;
    }
    if a.is_robot() && b.is_robot() {
        return Some(Violation::SelfCollision);
    }
    if a == Can || b == Can {
        let other = if a == Can { b } else { a };
        return match (other, phase) {
            (Gripper, _) => None,
            (Arm, _) => Some(Violation::CanArm),
            (Bin1Floor, Phase::Pick) | (Bin2Floor, Phase::Place) => None,
            _ => Some(Violation::CanObstacle),
        };
    }
    if a.is_robot() || b.is_robot() {
        return Some(Violation::RobotObstacle);
    }
    // Neither robot nor can (e.g. a static box on a static floor): not the robot's doing.
    None
}

/// Joint limits the monitor checks: positions from the simulator's model, speeds from the
/// Panda's datasheet (../shared/specs/environments.md), both given by the caller.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JointLimits {
    pub q_min: Vec<f64>,
    pub q_max: Vec<f64>,
    pub qd_max: Vec<f64>,
}

/// One recorded violation: control step, physics sub-step, kind, and what was involved.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Event {
    pub step: usize,
    pub substep: usize,
    pub kind: Violation,
    /// Geom names for a contact, `joint N` for a limit.
    pub what: [String; 2],
}

/// Counts control steps in violation. Feed it every physics step with [`Monitor::contact`] and
/// [`Monitor::joints`], and close each control step with [`Monitor::end_step`].
#[derive(Clone, Debug, Default, Serialize)]
pub struct Monitor {
    steps: usize,
    violating_steps: usize,
    current: bool,
    substep: usize,
    /// Control steps in violation, per kind (a step can count under several kinds).
    per_kind: Vec<(Violation, usize)>,
    current_kinds: Vec<Violation>,
    /// The first events (at most `MAX_EVENTS`), for reports.
    events: Vec<Event>,
}

const MAX_EVENTS: usize = 64;

impl Monitor {
    pub fn new() -> Monitor {
        Monitor {
            per_kind: VIOLATION_KINDS.iter().map(|&k| (k, 0)).collect(),
            ..Monitor::default()
        }
    }

    fn flag(&mut self, kind: Violation, what: [String; 2]) {
        self.current = true;
        if !self.current_kinds.contains(&kind) {
            self.current_kinds.push(kind);
        }
        if self.events.len() < MAX_EVENTS {
            self.events.push(Event {
                step: self.steps,
                substep: self.substep,
                kind,
                what,
            });
        }
    }

    /// One contact of the current physics step.
    pub fn contact(&mut self, name_a: &str, name_b: &str, phase: Phase) -> Option<Violation> {
        let v = contact_violation(GeomClass::of_name(name_a), GeomClass::of_name(name_b), phase);
        if let Some(kind) = v {
            self.flag(kind, [name_a.to_string(), name_b.to_string()]);
        }
        v
    }

    /// Joint positions and speeds of the current physics step.
    pub fn joints(&mut self, q: &[f64], qd: &[f64], limits: &JointLimits) {
        for j in 0..q.len().min(limits.q_min.len()) {
            if q[j] < limits.q_min[j] || q[j] > limits.q_max[j] {
                self.flag(
                    Violation::JointPosition,
                    [format!("joint {}", j + 1), format!("q = {:.4}", q[j])],
                );
            }
            if j < qd.len() && j < limits.qd_max.len() && qd[j].abs() > limits.qd_max[j] {
                self.flag(
                    Violation::JointVelocity,
                    [format!("joint {}", j + 1), format!("qd = {:.4}", qd[j])],
                );
            }
        }
    }

    /// Marks the end of one physics step.
    pub fn end_substep(&mut self) {
        self.substep += 1;
    }

    /// Closes the current control step; returns whether it was in violation.
    pub fn end_step(&mut self) -> bool {
        let v = self.current;
        self.steps += 1;
        if v {
            self.violating_steps += 1;
        }
        for k in self.current_kinds.drain(..) {
            if let Some(e) = self.per_kind.iter_mut().find(|(kk, _)| *kk == k) {
                e.1 += 1;
            }
        }
        self.current = false;
        self.substep = 0;
        v
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    pub fn violating_steps(&self) -> usize {
        self.violating_steps
    }

    /// Steps in violation under `kind`.
    pub fn count(&self, kind: Violation) -> usize {
        self.per_kind.iter().find(|(k, _)| *k == kind).map_or(0, |e| e.1)
    }

    /// Col %: control steps in violation over all control steps (0 for no steps).
    pub fn collision_rate_percent(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            100.0 * self.violating_steps as f64 / self.steps as f64
        }
    }

    pub fn events(&self) -> &[Event] {
        &self.events
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use GeomClass::*;

    #[test]
    fn names_map_to_classes() {
        assert_eq!(GeomClass::of_name("arm:link3"), Arm);
        assert_eq!(GeomClass::of_name("grip:pad1"), Gripper);
        assert_eq!(GeomClass::of_name("bin2:wall4"), Bin2Wall);
        assert_eq!(GeomClass::of_name("bin1:floor"), Bin1Floor);
        assert_eq!(GeomClass::of_name("clutter:5"), Clutter);
        assert_eq!(GeomClass::of_name("mount:pedestal"), Mount);
        assert_eq!(GeomClass::of_name("can"), Can);
        assert_eq!(GeomClass::of_name("lamp"), Other);
    }

    #[test]
    fn rules_by_phase() {
        let p = Phase::Pick;
        let q = Phase::Place;
        assert_eq!(contact_violation(Gripper, Can, p), None);
        assert_eq!(contact_violation(Can, Gripper, q), None);
        assert_eq!(contact_violation(Can, Bin1Floor, p), None);
        assert_eq!(contact_violation(Can, Bin1Floor, q), Some(Violation::CanObstacle));
        assert_eq!(contact_violation(Bin2Floor, Can, q), None);
        assert_eq!(contact_violation(Bin2Floor, Can, p), Some(Violation::CanObstacle));
        assert_eq!(contact_violation(Can, Clutter, p), Some(Violation::CanObstacle));
        assert_eq!(contact_violation(Can, Bin2Wall, q), Some(Violation::CanObstacle));
        assert_eq!(contact_violation(Can, Arm, p), Some(Violation::CanArm));
        assert_eq!(contact_violation(Gripper, Bin1Floor, p), Some(Violation::RobotObstacle));
        assert_eq!(contact_violation(Clutter, Arm, q), Some(Violation::RobotObstacle));
        assert_eq!(contact_violation(Arm, Mount, q), Some(Violation::RobotObstacle));
        assert_eq!(contact_violation(Arm, Gripper, q), Some(Violation::SelfCollision));
        assert_eq!(contact_violation(Arm, Arm, p), Some(Violation::SelfCollision));
        assert_eq!(contact_violation(Gripper, Gripper, p), None);
        assert_eq!(contact_violation(Clutter, Bin1Floor, p), None);
    }

    #[test]
    fn a_step_counts_once_whatever_its_substeps() {
        let lim = JointLimits {
            q_min: vec![-1.0],
            q_max: vec![1.0],
            qd_max: vec![2.0],
        };
        let mut m = Monitor::new();
        // Step 0: clean.
        for _ in 0..25 {
            m.contact("can", "bin1:floor", Phase::Pick);
            m.joints(&[0.5], &[1.0], &lim);
            m.end_substep();
        }
        assert!(!m.end_step());
        // Step 1: three violating substeps of two kinds.
        m.contact("grip:pad1", "clutter:0", Phase::Pick);
        m.end_substep();
        m.contact("grip:pad1", "clutter:0", Phase::Pick);
        m.joints(&[1.5], &[0.0], &lim);
        m.end_substep();
        assert!(m.end_step());
        // Step 2: a speed breach.
        m.joints(&[0.0], &[-2.5], &lim);
        assert!(m.end_step());
        assert_eq!((m.steps(), m.violating_steps()), (3, 2));
        assert_eq!(m.count(Violation::RobotObstacle), 1);
        assert_eq!(m.count(Violation::JointPosition), 1);
        assert_eq!(m.count(Violation::JointVelocity), 1);
        assert!((m.collision_rate_percent() - 200.0 / 3.0).abs() < 1e-12);
        assert_eq!(m.events()[0].what, ["grip:pad1".to_string(), "clutter:0".to_string()]);
        assert_eq!((m.events()[0].step, m.events()[0].substep), (1, 0));
    }
}
