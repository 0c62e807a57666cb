//! The D4RL maze2d demonstrator (`waypoint_controller.py`).

use crate::{env::standard_normal, MazeLayout, CTRL_LIMIT};
use rand::Rng;

/// Proportional gain on the waypoint error.
pub const P_GAIN: f64 = 10.0;
/// Derivative gain on the velocity.
pub const D_GAIN: f64 = 1.0;
/// The expert moves on to the next waypoint within this distance (m) of the current one.
/// (D4RL also asks the per-step displacement to be under 0.1 m, which the velocity clip
/// always guarantees, so the test is left out.)
pub const SWITCH_RADIUS: f64 = 0.1;
/// Sweeps of value iteration, as in D4RL.
pub const Q_ITERATIONS: usize = 50;
/// Discount of the value iteration.
pub const GAMMA: f64 = 0.99;
/// Greedy rollout length cap, as in D4RL.
const MAX_PATH: usize = 100;
/// Waypoints are pulled back by up to this much per axis (D4RL's corner-cutting jitter).
const WAYPOINT_JITTER: f64 = 0.2;

/// The four deterministic grid moves: +x, -x, +y, -y (ties go to the earlier one).
const MOVES: [(i64, i64); 4] = [(1, 0), (-1, 0), (0, 1), (0, -1)];

/// The D4RL waypoint controller: plans a cell path to the goal by Q-value iteration,
/// jitters each waypoint, tracks it with a PD law and optionally adds Gaussian action
/// noise. It cuts corners and grazes walls now and then, as the original does.
#[derive(Clone, Debug)]
pub struct WaypointExpert {
    layout: MazeLayout,
    goal_cell: (usize, usize),
    noise_sigma: f64,
    values: Vec<f64>,
    plan: Option<Plan>,
}

#[derive(Clone, Debug)]
struct Plan {
    waypoints: Vec<[f64; 2]>,
    next: usize,
}

impl WaypointExpert {
    /// An expert heading for the centre of `goal_cell`, with per-axis action noise
    /// `N(0, noise_sigma^2)` (0 for the clean controller; D4RL datasets use 0.5).
    pub fn new(layout: &MazeLayout, goal_cell: (usize, usize), noise_sigma: f64) -> Self {
        let values = q_iteration(layout, goal_cell);
        Self {
            layout: layout.clone(),
            goal_cell,
            noise_sigma,
            values,
            plan: None,
        }
    }

    /// Retargets to `goal_cell`; the next [`act`](Self::act) plans from wherever the ball is.
    pub fn set_goal(&mut self, goal_cell: (usize, usize)) {
        if goal_cell != self.goal_cell {
            self.values = q_iteration(&self.layout, goal_cell);
            self.goal_cell = goal_cell;
        }
        self.plan = None;
    }

    /// Forgets the current path (call after resetting the environment).
    pub fn reset(&mut self) {
        self.plan = None;
    }

    /// The goal cell.
    pub fn goal_cell(&self) -> (usize, usize) {
        self.goal_cell
    }

    /// The goal position (centre of the goal cell).
    pub fn goal(&self) -> [f64; 2] {
        MazeLayout::cell_center(self.goal_cell.0, self.goal_cell.1)
    }

    /// The action for `state = [x, y, vx, vy]`:
    /// `clip(P_GAIN (wp - pos) - D_GAIN vel, -1, 1)`, plus noise and clipped again.
    /// Plans (drawing the waypoint jitter from `rng`) when there is no current path.
    pub fn act<R: Rng + ?Sized>(&mut self, state: [f64; 4], rng: &mut R) -> [f64; 2] {
        self.act_with_intent(state, rng).0
    }

    /// [`act`](Self::act) and the action the controller meant before its noise:
    /// `(executed, intended)`, from the same draws as `act`. A dataset labelled with the
    /// intended actions (DART-style noise injection: the noise widens the states seen, the
    /// labels stay the controller's) teaches a policy the controller, not its noise.
    pub fn act_with_intent<R: Rng + ?Sized>(&mut self, state: [f64; 4], rng: &mut R) -> ([f64; 2], [f64; 2]) {
        let pos = [state[0], state[1]];
        if self.plan.is_none() {
            self.plan = Some(self.make_plan(pos, rng));
        }
        let plan = self.plan.as_mut().expect("planned above");
        let wp = plan.waypoints[plan.next];
        let mut u = [0.0; 2];
        for k in 0..2 {
            u[k] = (P_GAIN * (wp[k] - pos[k]) - D_GAIN * state[2 + k]).clamp(-CTRL_LIMIT, CTRL_LIMIT);
        }
        // As in D4RL, the switch takes effect from the next action on.
        if plan.next + 1 < plan.waypoints.len() && (wp[0] - pos[0]).hypot(wp[1] - pos[1]) < SWITCH_RADIUS {
            plan.next += 1;
        }
        let intended = u;
        if self.noise_sigma > 0.0 {
            for u in &mut u {
                *u = (*u + self.noise_sigma * standard_normal(rng)).clamp(-CTRL_LIMIT, CTRL_LIMIT);
            }
        }
        (u, intended)
    }

    /// Greedy rollout of the Q-values from the free cell nearest to `pos`. Every waypoint
    /// but the last is its cell centre minus `0.2 * U(0,1)` per axis; the last is the goal
    /// itself. If the goal is out of the value iteration's reach, the plan is the goal alone.
    fn make_plan<R: Rng + ?Sized>(&self, pos: [f64; 2], rng: &mut R) -> Plan {
        let goal = self.goal();
        let mut cells = Vec::new();
        let mut s = self.layout.nearest_free_cell(pos);
        while s != self.goal_cell && cells.len() < MAX_PATH {
            let next = MOVES.iter().map(|&m| successor(&self.layout, s, m)).fold(s, |best, c| {
                if self.value(c) > self.value(best) {
                    c
                } else {
                    best
                }
            });
            if next == s {
                cells.clear(); // no move improves the value: the goal is unreachable from here
                break;
            }
            cells.push(next);
            s = next;
        }
        let mut waypoints: Vec<[f64; 2]> = cells
            .iter()
            .filter(|&&c| c != self.goal_cell)
            .map(|&(i, j)| {
                let [x, y] = MazeLayout::cell_center(i, j);
                [
                    x - WAYPOINT_JITTER * rng.gen::<f64>(),
                    y - WAYPOINT_JITTER * rng.gen::<f64>(),
                ]
            })
            .collect();
        waypoints.push(goal);
        Plan { waypoints, next: 0 }
    }

    fn value(&self, (i, j): (usize, usize)) -> f64 {
        self.values[i * self.layout.cols() + j]
    }
}

/// The cell reached from `s` by move `m`; bumping into a wall leaves it in place.
fn successor(layout: &MazeLayout, s: (usize, usize), m: (i64, i64)) -> (usize, usize) {
    let (i, j) = (s.0 as i64 + m.0, s.1 as i64 + m.1);
    if layout.is_wall(i, j) {
        s
    } else {
        (i as usize, j as usize)
    }
}

/// Value iteration on the cell grid: the goal is absorbing with `V = 1`, every other free
/// cell gets `V(s) = max_a Q(s, a) = max_a gamma V(s'(s, a))` (reward 0 off the goal), so
/// after the sweeps `V(s) = gamma^d(s)` for cells within `Q_ITERATIONS` moves and 0 beyond.
/// Walls stay 0. Returned row-major.
fn q_iteration(layout: &MazeLayout, goal: (usize, usize)) -> Vec<f64> {
    let cols = layout.cols();
    let free = layout.free_cells();
    let mut v = vec![0.0; layout.rows() * cols];
    v[goal.0 * cols + goal.1] = 1.0;
    for _ in 0..Q_ITERATIONS {
        let prev = v.clone();
        for &s in free.iter().filter(|&&s| s != goal) {
            let q = MOVES.iter().map(|&m| {
                let (i, j) = successor(layout, s, m);
                GAMMA * prev[i * cols + j]
            });
            v[s.0 * cols + s.1] = q.fold(0.0, f64::max);
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn values_are_discounted_distances() {
        let layout = MazeLayout::u_maze();
        let v = q_iteration(&layout, (1, 1));
        let at = |i: usize, j: usize| v[i * layout.cols() + j];
        assert_eq!(at(1, 1), 1.0);
        assert_eq!(at(1, 2), GAMMA);
        assert!((at(3, 1) - GAMMA.powi(6)).abs() < 1e-15);
        assert_eq!(at(2, 2), 0.0, "walls stay 0");
    }

    #[test]
    fn plan_follows_the_corridor_with_jitter_and_ends_at_the_goal() {
        let layout = MazeLayout::u_maze();
        let expert = WaypointExpert::new(&layout, (1, 1), 0.0);
        let plan = expert.make_plan([3.0, 1.0], &mut ChaCha8Rng::seed_from_u64(1));
        let cells = [(3, 2), (3, 3), (2, 3), (1, 3), (1, 2)];
        assert_eq!(plan.waypoints.len(), cells.len() + 1);
        for (wp, (i, j)) in plan.waypoints.iter().zip(cells) {
            for (w, c) in wp.iter().zip([i as f64, j as f64]) {
                assert!(w <= &c && *w >= c - WAYPOINT_JITTER, "{wp:?} vs {:?}", (i, j));
            }
        }
        assert_eq!(*plan.waypoints.last().unwrap(), [1.0, 1.0]);
        // Starting on the goal (or in a wall next to it) plans straight to the goal.
        assert_eq!(
            expert
                .make_plan([1.0, 1.0], &mut ChaCha8Rng::seed_from_u64(1))
                .waypoints,
            vec![[1.0, 1.0]]
        );
        assert_eq!(layout.nearest_free_cell([0.2, 1.1]), (1, 1));
    }

    #[test]
    fn unreachable_goal_is_targeted_directly() {
        let layout = MazeLayout::parse("#####\n#O#G#\n#####").unwrap();
        let expert = WaypointExpert::new(&layout, (1, 3), 0.0);
        let plan = expert.make_plan([1.0, 1.0], &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(plan.waypoints, vec![[1.0, 3.0]]);
    }
}
