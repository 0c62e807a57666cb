//! D4RL-style demonstration datasets: one long trajectory through successive goals.

use crate::{dynamics, env::random_start, MazeLayout, PointMassParams, WaypointExpert};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The demonstrator switches to a new goal within this distance (m) of the current goal cell's
/// centre. D4RL switches at 0.5 m, so its data never shows the last approach: no frame lies
/// within the 0.2 m success radius that the RAIL paper's evaluation asks for (issue 14). Here
/// the switch comes at 0.1 m (the expert's waypoint radius, [`crate::expert::SWITCH_RADIUS`]),
/// inside the success radius, so every goal-reaching segment ends with frames within 0.2 m of
/// its goal (test `demonstrations_show_the_approach_inside_the_success_radius`).
pub const GOAL_SWITCH_RADIUS: f64 = 0.1;

/// One goal-reaching segment of a demonstration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// `states[i]` is the state before `actions[i]`; the extra last state is where the
    /// segment ended (and the next one starts), so `states.len() == actions.len() + 1`.
    pub states: Vec<[f64; 4]>,
    /// Actions taken, in `[-1, 1]^2` (the expert's, noise included).
    pub actions: Vec<[f64; 2]>,
    /// `intended[i]`: what the expert meant at `states[i]` before its action noise
    /// ([`WaypointExpert::act_with_intent`]); equal to `actions[i]` without noise.
    pub intended: Vec<[f64; 2]>,
    /// The goal (a cell centre).
    pub goal: [f64; 2],
    /// The segment ended within [`GOAL_SWITCH_RADIUS`] of its goal, rather than at the
    /// episode limit or the end of the step budget.
    pub reached_goal: bool,
}

/// Runs the expert with action noise `noise_sigma` for `steps` actions in one unbroken
/// trajectory, as D4RL's `generate_maze2d_datasets.py` does, and cuts it into segments.
/// The ball starts at [`random_start`]; whenever it comes within [`GOAL_SWITCH_RADIUS`] of
/// the goal centre, or a segment reaches [`MazeLayout::d4rl_max_steps`], a new goal is
/// drawn uniformly from the free cells other than the current goal and the expert replans.
/// The last segment may be cut short by the budget. Every draw comes from `rng`.
pub fn generate_demonstrations<R: Rng + ?Sized>(
    layout: &MazeLayout,
    steps: usize,
    noise_sigma: f64,
    rng: &mut R,
) -> Vec<Episode> {
    let mut episodes = Vec::new();
    for_each_demonstration(layout, steps, noise_sigma, rng, |ep| episodes.push(ep));
    episodes
}

/// [`generate_demonstrations`], handing each segment to `each` as soon as it ends instead of
/// collecting them (the same segments from the same draws), so a run longer than memory can
/// be written as it goes. The walls stop the ball ([`crate::Walls::Stop`], the default).
pub fn for_each_demonstration<R: Rng + ?Sized>(
    layout: &MazeLayout,
    steps: usize,
    noise_sigma: f64,
    rng: &mut R,
    each: impl FnMut(Episode),
) {
    for_each_demonstration_with(layout, crate::Walls::Stop, steps, noise_sigma, rng, each)
}

/// [`for_each_demonstration`] with the given walls ([`crate::Walls::Stop`]: they stop the
/// ball, as in D4RL's MuJoCo maze, where the expert's corner cuts end on the wall;
/// [`crate::Walls::Pass`]: it goes through them).
pub fn for_each_demonstration_with<R: Rng + ?Sized>(
    layout: &MazeLayout,
    walls: crate::Walls,
    steps: usize,
    noise_sigma: f64,
    rng: &mut R,
    mut each: impl FnMut(Episode),
) {
    let params = PointMassParams::default();
    let free = layout.free_cells();
    let limit = layout.d4rl_max_steps();
    let mut state = random_start(layout, rng);
    let start = MazeLayout::cell_of([state[0], state[1]]);
    let mut goal_cell = draw_goal(&free, (start.0 as usize, start.1 as usize), rng);
    let mut expert = WaypointExpert::new(layout, goal_cell, noise_sigma);
    let mut ep = Episode::new(state, expert.goal());
    for _ in 0..steps {
        let (u, intended) = expert.act_with_intent(state, rng);
        state = dynamics::step(&params, state, u);
        if walls == crate::Walls::Stop {
            state = crate::walls::stop_at_walls(layout, params.radius, state);
        }
        ep.actions.push(u);
        ep.intended.push(intended);
        ep.states.push(state);
        let reached = (state[0] - ep.goal[0]).hypot(state[1] - ep.goal[1]) <= GOAL_SWITCH_RADIUS;
        if reached || ep.actions.len() >= limit {
            ep.reached_goal = reached;
            goal_cell = draw_goal(&free, goal_cell, rng);
            expert.set_goal(goal_cell);
            each(std::mem::replace(&mut ep, Episode::new(state, expert.goal())));
        }
    }
    if !ep.actions.is_empty() {
        each(ep);
    }
}

impl Episode {
    fn new(state: [f64; 4], goal: [f64; 2]) -> Self {
        Self {
            states: vec![state],
            actions: Vec::new(),
            intended: Vec::new(),
            goal,
            reached_goal: false,
        }
    }
}

/// A uniform free cell other than `current` (or `current` itself if it is the only one).
fn draw_goal<R: Rng + ?Sized>(free: &[(usize, usize)], current: (usize, usize), rng: &mut R) -> (usize, usize) {
    let others: Vec<_> = free.iter().copied().filter(|&c| c != current).collect();
    if others.is_empty() {
        current
    } else {
        others[rng.gen_range(0..others.len())]
    }
}
