//! The ground truth: rail-audit's Panda kinematics and exact box test, dense in time,
//! applied to the motion actually executed. Shares no code with the verifier or the sets.

use rail_audit::{audit, panda_limits, Limits, Obb, Trajectory};

/// Judges executed steps of the Panda against boxes and joint limits.
pub struct Monitor {
    pub obstacles: Vec<Obb>,
    pub base_pos: [f64; 3],
    pub base_wxyz: [f64; 4],
    pub limits: Limits,
    /// Dense time samples per second (plus segment ends and turning points, rail-audit).
    pub samples_per_second: f64,
}

impl Monitor {
    pub fn panda(obstacles: Vec<Obb>, samples_per_second: f64) -> Self {
        Monitor {
            obstacles,
            base_pos: [0.0; 3],
            base_wxyz: [1.0, 0.0, 0.0, 0.0],
            limits: panda_limits(),
            samples_per_second,
        }
    }

    /// Is the step from `(q0, qd0)` with constant acceleration `acc` for `dt` in violation
    /// (contact with a box, or a joint outside its position or velocity limits)?
    pub fn step_violates(&self, q0: &[f64], qd0: &[f64], acc: &[f64], dt: f64) -> bool {
        let traj = Trajectory {
            q0: std::array::from_fn(|j| q0[j]),
            qd0: std::array::from_fn(|j| qd0[j]),
            segments: vec![(std::array::from_fn(|j| acc[j]), dt)],
        };
        !audit(
            &traj,
            &self.obstacles,
            self.base_pos,
            self.base_wxyz,
            &self.limits,
            self.samples_per_second,
        )
        .safe()
    }

    /// Is the configuration `q` itself in contact with a box, with `clearance` added to
    /// every box (used to draw scenes whose start and goal are clear)?
    pub fn config_touches(&self, q: &[f64], clearance: f64) -> bool {
        let links = rail_audit::panda_link_obbs(&std::array::from_fn(|j| q[j]), self.base_pos, self.base_wxyz);
        self.obstacles.iter().any(|o| {
            let grown = Obb {
                half: o.half.map(|h| h + clearance),
                ..*o
            };
            links.iter().any(|l| rail_audit::obb_overlap(l, &grown))
        })
    }
}
