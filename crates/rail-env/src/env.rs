//! The goal-conditioned PointMaze environment.

use crate::{dynamics, MazeLayout, PointMassParams, Walls};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// What one [`PointMaze::step`] returns.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepOutcome {
    /// Goal-conditioned observation `[x, y, vx, vy, gx, gy]` after the step.
    pub obs: [f64; 6],
    /// The ball is within the success radius of the goal.
    pub success: bool,
    /// The episode is over: success, or the step limit is reached.
    pub done: bool,
}

/// D4RL maze2d: the ball moves by [`dynamics::step`]; walls stop it with
/// [`Walls::Stop`], the default ([`crate::walls`], D4RL's frictionless contact made hard), and
/// only count as contact with [`Walls::Pass`] (see the crate docs).
#[derive(Clone, Debug)]
pub struct PointMaze {
    layout: MazeLayout,
    free: Vec<(usize, usize)>,
    params: PointMassParams,
    goal: [f64; 2],
    state: [f64; 4],
    steps: usize,
    max_steps: usize,
    success_radius: f64,
    walls: Walls,
}

impl PointMaze {
    /// A maze whose goal is the centre of the `G` cell (the first free cell if there is
    /// none; see [`set_goal`](Self::set_goal)). `max_steps` defaults to
    /// [`MazeLayout::default_max_steps`]; D4RL's success radius is 0.2 m. The ball starts at
    /// rest at the goal until [`reset`](Self::reset).
    pub fn new(layout: MazeLayout, max_steps: Option<usize>, success_radius: f64) -> Self {
        let free = layout.free_cells();
        let (gi, gj) = layout.goal_cell().unwrap_or(free[0]);
        let goal = MazeLayout::cell_center(gi, gj);
        let max_steps = max_steps.unwrap_or_else(|| layout.default_max_steps());
        Self {
            layout,
            free,
            params: PointMassParams::default(),
            goal,
            state: [goal[0], goal[1], 0.0, 0.0],
            steps: 0,
            max_steps,
            success_radius,
            walls: Walls::Stop,
        }
    }

    /// The same maze with `walls` ([`Walls::Pass`]: the ball goes through them).
    pub fn with_walls(mut self, walls: Walls) -> Self {
        self.walls = walls;
        self
    }

    /// How the walls act on the ball.
    pub fn walls(&self) -> Walls {
        self.walls
    }

    /// Starts an episode from a random free cell (see [`random_start`]) and returns the
    /// goal-conditioned observation.
    pub fn reset<R: Rng + ?Sized>(&mut self, rng: &mut R) -> [f64; 6] {
        self.state = start_in(&self.free, rng);
        self.steps = 0;
        self.obs()
    }

    /// Applies `u` for one time step.
    pub fn step(&mut self, u: [f64; 2]) -> StepOutcome {
        self.state = dynamics::step(&self.params, self.state, u);
        if self.walls == Walls::Stop {
            self.state = crate::walls::stop_at_walls(&self.layout, self.params.radius, self.state);
        }
        self.steps += 1;
        let success = self.is_success();
        StepOutcome {
            obs: self.obs(),
            success,
            done: success || self.steps >= self.max_steps,
        }
    }

    /// Whether the ball is within the success radius of the goal.
    pub fn is_success(&self) -> bool {
        (self.state[0] - self.goal[0]).hypot(self.state[1] - self.goal[1]) <= self.success_radius
    }

    /// `[x, y, vx, vy, gx, gy]`.
    pub fn obs(&self) -> [f64; 6] {
        let [x, y, vx, vy] = self.state;
        [x, y, vx, vy, self.goal[0], self.goal[1]]
    }

    /// `[x, y, vx, vy]`.
    pub fn state(&self) -> [f64; 4] {
        self.state
    }

    /// Overwrites the ball state; the step counter is left alone.
    pub fn set_state(&mut self, state: [f64; 4]) {
        self.state = state;
    }

    /// The goal position.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }

    /// Moves the goal (any world position, usually a cell centre).
    pub fn set_goal(&mut self, goal: [f64; 2]) {
        self.goal = goal;
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The episode step limit.
    pub fn max_steps(&self) -> usize {
        self.max_steps
    }

    /// The success radius (m).
    pub fn success_radius(&self) -> f64 {
        self.success_radius
    }

    /// The maze.
    pub fn layout(&self) -> &MazeLayout {
        &self.layout
    }

    /// The ball's physical constants.
    pub fn params(&self) -> &PointMassParams {
        &self.params
    }
}

/// maze2d's reset distribution: a uniformly drawn free cell (`O` or `G`), position noise
/// `U(-0.1, 0.1)` and velocity `N(0, 0.1^2)` per axis.
pub fn random_start<R: Rng + ?Sized>(layout: &MazeLayout, rng: &mut R) -> [f64; 4] {
    start_in(&layout.free_cells(), rng)
}

fn start_in<R: Rng + ?Sized>(free: &[(usize, usize)], rng: &mut R) -> [f64; 4] {
    let (i, j) = free[rng.gen_range(0..free.len())];
    let [x, y] = MazeLayout::cell_center(i, j);
    let x = x + rng.gen_range(-0.1..0.1);
    let y = y + rng.gen_range(-0.1..0.1);
    let vx = 0.1 * standard_normal(rng);
    let vy = 0.1 * standard_normal(rng);
    [x, y, vx, vy]
}

/// A standard normal draw by Box-Muller (keeps the dependency list to `rand` alone).
pub(crate) fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.gen::<f64>(); // in (0, 1], so ln is finite
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
