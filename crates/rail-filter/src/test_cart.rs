//! The crate's test task: a cart on a line with a wall at x = 10; state (x, v), action = the
//! velocity for one unit of time. Safe means x <= 10 at every integer time and in between
//! (the motion is monotone within a step).

use crate::{Plant, Refusal, SafetyModel};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// The cart with its wall at `.0`.
#[derive(Debug)]
pub(crate) struct CartWall(pub f64);

/// The cart with the wall at 10.
#[allow(non_upper_case_globals)]
pub(crate) const Cart: CartWall = CartWall(10.0);

impl SafetyModel for CartWall {
    type State = (f64, f64);
    type Action = f64;
    fn predict(&self, s: &(f64, f64), a: &[f64]) -> Vec<(f64, f64)> {
        let mut x = s.0;
        a.iter()
            .map(|&v| {
                x += v;
                (x, v)
            })
            .collect()
    }
    fn verify_head(&self, s: &(f64, f64), head: &[f64]) -> Result<(), Refusal> {
        if head.is_empty() {
            return Err(Refusal::invalid("empty head"));
        }
        match self.predict(s, head).iter().position(|p| p.0 > self.0) {
            Some(k) => Err(Refusal::collision(k, "past the wall")),
            None => Ok(()),
        }
    }
    fn backup(&mut self, s: &(f64, f64), _r: &[f64]) -> Option<Vec<f64>> {
        // Brake: velocity halves then stops; safe if it stays left of the wall.
        let plan = vec![s.1 * 0.5, 0.0];
        self.verify_head(s, &plan).is_ok().then_some(plan)
    }
    fn rest_action(&self, _s: &(f64, f64)) -> f64 {
        0.0
    }
    fn is_stopped(&self, s: &(f64, f64)) -> bool {
        s.1 == 0.0
    }
}

/// The cart's world: counts steps past the wall (its ground truth) and ends the episode
/// after `limit` steps; `applied` (shared) counts the actions applied.
pub(crate) struct Track {
    pub s: (f64, f64),
    pub limit: usize,
    pub past_wall: usize,
    pub applied: Arc<AtomicUsize>,
}

impl Track {
    pub fn new(limit: usize) -> Self {
        Track {
            s: (0.0, 0.0),
            limit,
            past_wall: 0,
            applied: Arc::new(AtomicUsize::new(0)),
        }
    }
    pub fn steps(&self) -> usize {
        self.applied.load(Ordering::SeqCst)
    }
}

impl Plant for Track {
    type State = (f64, f64);
    type Action = f64;
    fn state(&self) -> (f64, f64) {
        self.s
    }
    fn apply(&mut self, v: &f64) -> bool {
        self.s = (self.s.0 + v, *v);
        self.past_wall += usize::from(self.s.0 > 10.0);
        self.applied.fetch_add(1, Ordering::SeqCst) + 1 >= self.limit
    }
}
