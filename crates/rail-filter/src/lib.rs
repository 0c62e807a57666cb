//! # rail-filter
//!
//! The RAIL loop of the paper (Alg. 1 and 2), generic over a [`SafetyModel`]: a policy
//! proposes a plan; the filter executes its head only if the head is certified in continuous
//! time *and* a backup plan ending at rest exists from the head's end state; otherwise it
//! executes the next part of the last certified backup plan. By induction the system always
//! holds a certified way to stop. Knows no maze and no arm: each task supplies its model.
//!
//! ```
//! use rail_filter::{RailFilter, SafetyModel};
//! /// A cart on a line, a wall at x = 10; state (x, v), action = the speed for one unit of time.
//! struct Cart;
//! impl SafetyModel for Cart {
//!     type State = (f64, f64);
//!     type Action = f64;
//!     fn predict(&self, s: &(f64, f64), a: &[f64]) -> Vec<(f64, f64)> {
//!         let mut x = s.0;
//!         a.iter().map(|&v| { x += v; (x, v) }).collect()
//!     }
//!     fn verify_head(&self, s: &(f64, f64), head: &[f64]) -> bool {
//!         self.predict(s, head).iter().all(|p| p.0 <= 10.0)
//!     }
//!     fn backup(&mut self, s: &(f64, f64), _reference: &[f64]) -> Option<Vec<f64>> {
//!         let brake = vec![s.1 * 0.5, 0.0];
//!         self.verify_head(s, &brake).then_some(brake)
//!     }
//!     fn rest_action(&self, _s: &(f64, f64)) -> f64 { 0.0 }
//!     fn is_stopped(&self, s: &(f64, f64)) -> bool { s.1 == 0.0 }
//! }
//! let mut filter = RailFilter::new(Cart, 2);
//! let mut s = (0.0, 0.0);
//! assert!(filter.init(&s));
//! for _ in 0..10 {
//!     // A policy that always wants speed 2 runs into the wall; the filter holds it back.
//!     let actions = filter.filter(&s, &[2.0; 4]);
//!     s = *Cart.predict(&s, &actions).last().unwrap();
//!     assert!(s.0 <= 10.0);
//! }
//! assert!(filter.interventions() > 0);
//! ```

use serde::Serialize;

/// What a task must provide for the filter (paper Sec. IV-B).
pub trait SafetyModel {
    type State: Clone;
    type Action: Clone;

    /// `predictState`: the states after each action of `actions`, from `s`.
    fn predict(&self, s: &Self::State, actions: &[Self::Action]) -> Vec<Self::State>;

    /// Head-plan verification: `true` only if executing `head` from `s` is safe for all
    /// time in between (continuous time).
    fn verify_head(&self, s: &Self::State, head: &[Self::Action]) -> bool;

    /// A certified backup plan from `s` that ends at rest and stays safe, as close as the
    /// planner can make it to `reference` (the policy's plan after the head; empty when the
    /// planner drives alone). `None` when none is found.
    fn backup(&mut self, s: &Self::State, reference: &[Self::Action]) -> Option<Vec<Self::Action>>;

    /// The action that keeps a robot at rest at rest.
    fn rest_action(&self, s: &Self::State) -> Self::Action;

    /// Has the robot stopped (so that a new backup plan may be set up, Alg. 1 line 12)?
    fn is_stopped(&self, s: &Self::State) -> bool;
}

/// What proposes plans (an imitation-learning policy, a demonstrator, a planner): a chunk
/// of future actions from the current state (full observability, paper Sec. III).
pub trait Policy<S> {
    type Action;
    /// The proposed plan from `state` (at least the filter's action horizon long).
    fn propose(&mut self, state: &S) -> Vec<Self::Action>;
    /// Called with the state each executed action is applied from, just before it is
    /// applied (observation queues, waypoint progress).
    fn observe(&mut self, _state: &S) {}
}

/// Why the filter did not pass the policy's head plan through.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Intervention {
    /// The head plan may be unsafe.
    HeadUnsafe,
    /// The head plan is safe but no backup plan exists from its end.
    NoBackupAfterHead,
}

/// One re-plan, as recorded by the filter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplanRecord {
    /// Index of the re-plan within the episode.
    pub replan: usize,
    pub intervened: Option<Intervention>,
    /// Actions of certified backup plan left after this re-plan.
    pub backup_left: usize,
}

/// The RAIL filter (Alg. 2) with its stored backup plan.
pub struct RailFilter<M: SafetyModel> {
    pub model: M,
    action_horizon: usize,
    backup: Vec<M::Action>,
    pub telemetry: Vec<ReplanRecord>,
}

impl<M: SafetyModel> RailFilter<M> {
    pub fn new(model: M, action_horizon: usize) -> Self {
        assert!(action_horizon >= 1);
        RailFilter {
            model,
            action_horizon,
            backup: Vec::new(),
            telemetry: Vec::new(),
        }
    }

    pub fn action_horizon(&self) -> usize {
        self.action_horizon
    }

    /// Actions of the stored backup plan not yet executed.
    pub fn backup_left(&self) -> &[M::Action] {
        &self.backup
    }

    /// Alg. 1 lines 2-4: set up a backup plan from `s`. Returns whether one was found.
    pub fn init(&mut self, s: &M::State) -> bool {
        match self.model.backup(s, &[]) {
            Some(b) => {
                self.backup = b;
                true
            }
            None => false,
        }
    }

    /// Alg. 2: filter the policy's `plan` at state `s`; returns the actions to execute next
    /// (`action_horizon` of them).
    pub fn filter(&mut self, s: &M::State, plan: &[M::Action]) -> Vec<M::Action> {
        let ta = self.action_horizon.min(plan.len());
        let mut intervened = None;
        let mut out = None;
        if ta == self.action_horizon && self.model.verify_head(s, &plan[..ta]) {
            let end = self.model.predict(s, &plan[..ta]).pop().unwrap_or_else(|| s.clone());
            match self.model.backup(&end, &plan[ta..]) {
                Some(b) => {
                    self.backup = b;
                    out = Some(plan[..ta].to_vec());
                }
                None => intervened = Some(Intervention::NoBackupAfterHead),
            }
        } else {
            intervened = Some(Intervention::HeadUnsafe);
        }
        let out = out.unwrap_or_else(|| self.take_backup(s));
        self.telemetry.push(ReplanRecord {
            replan: self.telemetry.len(),
            intervened,
            backup_left: self.backup.len(),
        });
        out
    }

    /// The next `action_horizon` actions of the stored backup plan; past its end the robot
    /// is at rest and holds (Alg. 1 line 11: once stopped, a new backup is set up).
    fn take_backup(&mut self, s: &M::State) -> Vec<M::Action> {
        let n = self.action_horizon.min(self.backup.len());
        let mut out: Vec<M::Action> = self.backup.drain(..n).collect();
        if out.len() < self.action_horizon {
            let states = self.model.predict(s, &out);
            let last = states.last().cloned().unwrap_or_else(|| s.clone());
            let rest = self.model.rest_action(&last);
            out.resize(self.action_horizon, rest);
            if self.model.is_stopped(&last) {
                self.init(&last);
            }
        }
        out
    }

    /// Number of re-plans in which the filter intervened.
    pub fn interventions(&self) -> usize {
        self.telemetry.iter().filter(|r| r.intervened.is_some()).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 1-D cart on a line with a wall at x = 10; state (x, v), action = velocity for one
    /// unit of time. Safe means x <= 10 at every integer time and in between (monotone).
    struct Cart;

    impl SafetyModel for Cart {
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
        fn verify_head(&self, s: &(f64, f64), head: &[f64]) -> bool {
            self.predict(s, head).iter().all(|p| p.0 <= 10.0)
        }
        fn backup(&mut self, s: &(f64, f64), _r: &[f64]) -> Option<Vec<f64>> {
            // Brake: velocity halves then stops; safe if it stays left of the wall.
            let plan = vec![s.1 * 0.5, 0.0];
            self.verify_head(s, &plan).then_some(plan)
        }
        fn rest_action(&self, _s: &(f64, f64)) -> f64 {
            0.0
        }
        fn is_stopped(&self, s: &(f64, f64)) -> bool {
            s.1 == 0.0
        }
    }

    #[test]
    fn passes_safe_heads_and_falls_back_on_the_backup() {
        let mut f = RailFilter::new(Cart, 2);
        let mut s = (0.0, 0.0);
        assert!(f.init(&s));
        // A policy that always wants to go at speed 2.
        for _ in 0..10 {
            let plan = vec![2.0; 4];
            let a = f.filter(&s, &plan);
            s = *Cart.predict(&s, &a).last().unwrap();
            assert!(s.0 <= 10.0, "crossed the wall: {s:?}");
        }
        // It got close to the wall and then was held back.
        assert!(s.0 >= 7.0, "{s:?}");
        assert!(f.interventions() > 0);
        assert_eq!(f.telemetry[0].intervened, None);
        assert!(f
            .telemetry
            .iter()
            .any(|r| r.intervened == Some(Intervention::NoBackupAfterHead)
                || r.intervened == Some(Intervention::HeadUnsafe)));
    }
}
