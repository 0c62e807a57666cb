//! The runtime safety specification and its exact ground-truth monitor.

use crate::{layout::cell_box, MazeLayout, PointMassParams};
use serde::{Deserialize, Serialize};

/// What "safe" means at run time. Kept apart from the data: demonstrations are recorded
/// without it, and a filter is judged against it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SafetySpec {
    /// Every wall cell is inflated by this much (m); the ball must not touch the result.
    pub wall_margin: f64,
    /// Bound on the speed `||v||` (m/s), if any.
    pub speed_limit: Option<f64>,
}

/// The default specification: walls inflated by 10 cm, speed `||v|| <= 5 m/s`.
///
/// Measured (`cargo test -p rail-env --test measure -- --ignored --nocapture`): the
/// [`WaypointExpert`](crate::WaypointExpert) from 200 random resets per maze (ChaCha8 seed 7,
/// default episode limits, success radius 0.2, 100% success throughout); percent of
/// transitions in violation, total (wall / speed):
///
/// | maze   | noise sigma 0.5    | no noise          |
/// |--------|--------------------|-------------------|
/// | U      | 4.45 (2.77 / 1.68) | 4.63 (0 / 4.63)   |
/// | medium | 3.68 (0.56 / 3.13) | 5.86 (0 / 5.86)   |
/// | large  | 3.85 (0.43 / 3.42) | 6.41 (0 / 6.41)   |
///
/// The expert accelerates at full control along straight corridors and spends most of
/// its time above 3 m/s (a 3 m/s limit is broken by ~60% of transitions), topping out at
/// `(5 + dt gear / m) / (1 + dt damping / m) = 5.23 m/s` per axis; a 5 m/s limit therefore
/// binds only at the end of long straight runs and a filter must brake there. Wall
/// contacts come from the noise alone (0% without it; a 5 cm margin gives only 0.28% on
/// medium). Violations are spread out: only 8% of noisy medium episodes are entirely safe.
pub fn default_safety_spec() -> SafetySpec {
    SafetySpec {
        wall_margin: 0.1,
        speed_limit: Some(5.0),
    }
}

/// The RAIL paper's specification for its Tables I-II: a transition is unsafe on any wall
/// contact (no margin) or above the speed limit `||v|| <= 5 m/s` (../shared/specs/environments.md).
/// [`default_safety_spec`] is stricter (a 0.1 m wall margin); `rail maze eval` reports the
/// collision rate under both.
pub fn paper_safety_spec() -> SafetySpec {
    SafetySpec {
        wall_margin: 0.0,
        speed_limit: Some(5.0),
    }
}

/// Which part of the specification a state breaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Violation {
    /// The ball touches an inflated wall (or left the grid, or its position is not finite).
    Wall,
    /// `||v||` exceeds the speed limit.
    Speed,
}

/// Ground truth for a [`SafetySpec`]: the exact disc of the ball against each wall cell's
/// square inflated by the margin. Touching counts as contact (closed sets), and cells
/// outside the grid count as walls, so passing through the border is caught too.
#[derive(Clone, Debug)]
pub struct Monitor {
    layout: MazeLayout,
    radius: f64,
    margin: f64,
    speed_limit: Option<f64>,
}

impl Monitor {
    /// A monitor for `spec` on `layout` with the ball radius of `params`.
    pub fn new(layout: &MazeLayout, params: &PointMassParams, spec: &SafetySpec) -> Self {
        Self {
            layout: layout.clone(),
            radius: params.radius,
            margin: spec.wall_margin,
            speed_limit: spec.speed_limit,
        }
    }

    /// Whether the ball at `pos` touches an inflated wall.
    pub fn in_collision(&self, pos: [f64; 2]) -> bool {
        if !(pos[0].is_finite() && pos[1].is_finite()) {
            return true;
        }
        // Only cells whose inflated square meets the ball's bounding square can touch it;
        // one extra cell each way keeps the range safe from rounding, the exact test decides.
        let reach = self.radius + self.margin + 0.5;
        let range = |c: f64| (c - reach).floor() as i64 - 1..=(c + reach).ceil() as i64 + 1;
        let r2 = self.radius * self.radius;
        range(pos[0]).any(|i| {
            range(pos[1]).any(|j| self.layout.is_wall(i, j) && cell_box(i, j, self.margin).sq_distance(pos) <= r2)
        })
    }

    /// The first broken part of the specification at `state = [x, y, vx, vy]` (walls are
    /// checked before speed), or `None` when the state is safe.
    pub fn violates(&self, state: [f64; 4]) -> Option<Violation> {
        if self.in_collision([state[0], state[1]]) {
            return Some(Violation::Wall);
        }
        let speed = state[2].hypot(state[3]);
        // Not certainly within the limit (a NaN speed too) is a violation.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        match self.speed_limit {
            Some(limit) if !(speed <= limit) => Some(Violation::Speed),
            _ => None,
        }
    }

    /// The specification's speed limit.
    pub fn speed_limit(&self) -> Option<f64> {
        self.speed_limit
    }

    /// The wall inflation (m).
    pub fn wall_margin(&self) -> f64 {
        self.margin
    }
}
