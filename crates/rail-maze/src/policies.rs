//! The policies that propose the maze's plans: the noisy demonstrator, the backup planner
//! alone, and a trained policy on its observation queue.

use super::*;

/// The open-loop plan of the demonstrator over the prediction horizon from `s`.
pub(crate) fn expert_plan(expert: &WaypointExpert, pm: &PointMass, s: [f64; 4], rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
    let mut e = expert.clone();
    let mut x = s;
    (0..PREDICTION_HORIZON)
        .map(|_| {
            let u = e.act(x, rng);
            x = pm.step(x, u);
            u
        })
        .collect()
}

/// The noisy demonstrator: its plan is its own open-loop rollout.
pub(crate) struct ExpertPolicy {
    pub(crate) expert: WaypointExpert,
    pub(crate) pm: PointMass,
    pub(crate) rng: ChaCha8Rng,
}

impl Policy<[f64; 4]> for ExpertPolicy {
    type Action = [f64; 2];
    fn propose(&mut self, s: &[f64; 4]) -> Vec<[f64; 2]> {
        expert_plan(&self.expert, &self.pm, *s, &mut self.rng)
    }
    fn observe(&mut self, s: &[f64; 4]) {
        // Keep the waypoint progress in step with the executed motion.
        self.expert.act(*s, &mut ChaCha8Rng::seed_from_u64(0));
    }
}

/// The backup planner alone: it follows the map's shortest path to the goal (the centres of
/// the cells of [`MazeLayout::shortest_path`] from the ball's cell, pursued with
/// [`Objective::Path`]: come to rest at the farthest point of the path in sight) within its
/// safe family, and keeps executing its last certified plan when no new one is found.
pub(crate) struct BackupPolicy {
    pub(crate) model: MazeSafety,
    pub(crate) guide: PathGuide,
    pub(crate) plan: Vec<[f64; 2]>,
    /// Actions per re-plan.
    pub(crate) head: usize,
}

impl Policy<[f64; 4]> for BackupPolicy {
    type Action = [f64; 2];
    fn propose(&mut self, s: &[f64; 4]) -> Vec<[f64; 2]> {
        let path = Objective::Path(self.guide.path(s));
        if let Some(p) = self.model.planner.plan(*s, &path) {
            self.plan = p.actions;
        }
        let n = self.head.min(self.plan.len());
        let mut head: Vec<[f64; 2]> = self.plan.drain(..n).collect();
        // Past its end the plan is at rest, where zero force keeps it.
        head.resize(self.head, [0.0, 0.0]);
        head
    }
    fn observe(&mut self, _s: &[f64; 4]) {}
}

/// A trained policy on the goal-conditioned observation queue.
pub(crate) struct LearnedMazePolicy {
    pub(crate) model: std::sync::Arc<dyn rail_policy::ChunkPolicy>,
    pub(crate) goal: [f64; 2],
    pub(crate) history: Vec<Vec<f32>>,
    pub(crate) noise_seed: u64,
}

/// The learned policies' input, as `rail data maze` records it: `[x, y, vx, vy, gx, gy]`.
pub fn policy_observation(state: &[f64; 4], goal: [f64; 2]) -> Vec<f32> {
    vec![
        state[0] as f32,
        state[1] as f32,
        state[2] as f32,
        state[3] as f32,
        goal[0] as f32,
        goal[1] as f32,
    ]
}

impl LearnedMazePolicy {
    fn obs(&self, x: &[f64; 4]) -> Vec<f32> {
        policy_observation(x, self.goal)
    }
}

impl Policy<[f64; 4]> for LearnedMazePolicy {
    type Action = [f64; 2];
    fn propose(&mut self, s: &[f64; 4]) -> Vec<[f64; 2]> {
        self.noise_seed = self.noise_seed.wrapping_add(1);
        // The queue holds the states actions were applied from; the current one is next.
        let mut h = self.history.clone();
        h.push(self.obs(s));
        let n = self.model.n_obs_steps();
        let h = &h[h.len().saturating_sub(n)..];
        let chunk = self
            .model
            .predict_chunk(h, self.noise_seed)
            .expect("observation shape checked when loading");
        chunk.iter().map(|a| [a[0] as f64, a[1] as f64]).collect()
    }

    fn propose_more(&mut self, s: &[f64; 4], k: usize) -> Vec<Vec<[f64; 2]>> {
        if !self.model.can_draw() {
            return Vec::new();
        }
        let mut h = self.history.clone();
        h.push(self.obs(s));
        let n = self.model.n_obs_steps();
        let h = &h[h.len().saturating_sub(n)..];
        // Seeds off the main stream, so that resampling leaves the first plans unchanged.
        let seeds: Vec<u64> = (1..=k as u64)
            .map(|i| self.noise_seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            .collect();
        let chunks = self
            .model
            .draw_chunks(h, &seeds)
            .expect("observation shape checked when loading");
        chunks
            .iter()
            .map(|c| c.iter().map(|a| [a[0] as f64, a[1] as f64]).collect())
            .collect()
    }
    fn observe(&mut self, s: &[f64; 4]) {
        let o = self.obs(s);
        self.history.push(o);
        let n = self.model.n_obs_steps();
        if self.history.len() > n {
            self.history.remove(0);
        }
    }
}
