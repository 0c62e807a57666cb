//! # rail-filter
//!
//! The RAIL loop of the paper (Alg. 1 and 2), generic over a [`SafetyModel`]: a policy
//! proposes a plan; the filter executes its head only if the head is certified in continuous
//! time *and* a backup plan ending at rest exists from the head's end state; otherwise it
//! executes the next part of the last certified backup plan. By induction the system always
//! holds a certified way to stop; the induction needs a base case, so a filter cannot be built
//! without a certified backup plan at its initial state ([`FilterError::NoInitialBackup`]).
//! Knows no maze and no arm: each task supplies its model.
//!
//! ```
//! use rail_filter::{RailFilter, Refusal, SafetyModel};
//! /// A cart on a line, a wall at x = 10; state (x, v), action = the speed for one unit of time.
//! struct Cart;
//! impl SafetyModel for Cart {
//!     type State = (f64, f64);
//!     type Action = f64;
//!     fn predict(&self, s: &(f64, f64), a: &[f64]) -> Vec<(f64, f64)> {
//!         let mut x = s.0;
//!         a.iter().map(|&v| { x += v; (x, v) }).collect()
//!     }
//!     fn verify_head(&self, s: &(f64, f64), head: &[f64]) -> Result<(), Refusal> {
//!         match self.predict(s, head).iter().position(|p| p.0 > 10.0) {
//!             Some(k) => Err(Refusal::collision(k, "the cart may pass the wall")),
//!             None => Ok(()),
//!         }
//!     }
//!     fn backup(&mut self, s: &(f64, f64), _reference: &[f64]) -> Option<Vec<f64>> {
//!         let brake = vec![s.1 * 0.5, 0.0];
//!         self.verify_head(s, &brake).is_ok().then_some(brake)
//!     }
//!     fn rest_action(&self, _s: &(f64, f64)) -> f64 { 0.0 }
//!     fn is_stopped(&self, s: &(f64, f64)) -> bool { s.1 == 0.0 }
//! }
//! let mut s = (0.0, 0.0);
//! let mut filter = RailFilter::new(Cart, 2, &s).expect("at rest, braking is certified");
//! for _ in 0..10 {
//!     // A policy that always wants speed 2 runs into the wall; the filter holds it back.
//!     let actions = filter.filter(&s, &[2.0; 4]);
//!     s = *Cart.predict(&s, &actions).last().unwrap();
//!     assert!(s.0 <= 10.0);
//! }
//! assert!(filter.telemetry().interventions() > 0);
//! ```

pub mod episode;
pub mod realtime;
#[cfg(test)]
mod test_cart;

pub use episode::{run_episode, run_episode_resampling, EpisodeEnd, Plant, Replan};
pub use realtime::{run_episode_realtime, Chunk, RealtimeStats};
use serde::Serialize;
use std::collections::VecDeque;
use std::fmt;

/// What kind of rule a refused head plan may break.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RefusalKind {
    /// The plan is malformed (wrong length or dimension, non-finite values, knots the
    /// tracking assumption cannot connect): nothing about it can be certified.
    InvalidPlan,
    /// The swept volume may touch an obstacle ("may": a verifier that is unsure refuses).
    Collision,
    /// A joint position, velocity or speed limit may be exceeded.
    Limit,
}

impl RefusalKind {
    pub fn as_str(&self) -> &'static str {
        match self {
            RefusalKind::InvalidPlan => "invalid_plan",
            RefusalKind::Collision => "collision",
            RefusalKind::Limit => "limit",
        }
    }
}

/// Why a head plan was refused: the first reason the verifier found.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Refusal {
    pub kind: RefusalKind,
    /// The plan step (0 = from the state to the first action) where it was found, if any.
    pub step: Option<usize>,
    /// What, in words (which link and obstacle, which joint).
    pub detail: String,
}

impl Refusal {
    pub fn invalid(detail: impl Into<String>) -> Self {
        Refusal {
            kind: RefusalKind::InvalidPlan,
            step: None,
            detail: detail.into(),
        }
    }
    pub fn collision(step: usize, detail: impl Into<String>) -> Self {
        Refusal {
            kind: RefusalKind::Collision,
            step: Some(step),
            detail: detail.into(),
        }
    }
    pub fn limit(step: usize, detail: impl Into<String>) -> Self {
        Refusal {
            kind: RefusalKind::Limit,
            step: Some(step),
            detail: detail.into(),
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.kind.as_str())?;
        if let Some(k) = self.step {
            write!(f, " at step {k}")?;
        }
        if !self.detail.is_empty() {
            write!(f, ": {}", self.detail)?;
        }
        Ok(())
    }
}

/// What a task must provide for the filter (paper Sec. IV-B).
pub trait SafetyModel {
    type State: Clone;
    type Action: Clone;

    /// `predictState`: the states after each action of `actions`, from `s`.
    fn predict(&self, s: &Self::State, actions: &[Self::Action]) -> Vec<Self::State>;

    /// Head-plan verification: `Ok` only if executing `head` from `s` is safe for all time
    /// in between (continuous time); otherwise why not. An empty head is refused.
    fn verify_head(&self, s: &Self::State, head: &[Self::Action]) -> Result<(), Refusal>;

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
    /// `n` more plans from the same `state`, drawn independently from the distribution
    /// [`Policy::propose`] samples (certified resampling: when the first plan's head is
    /// refused, the filter tries these before it falls back on the backup plan). A
    /// deterministic policy has no other plan to give: empty, the default.
    fn propose_more(&mut self, _state: &S, _n: usize) -> Vec<Vec<Self::Action>> {
        Vec::new()
    }
}

/// A boxed policy is a policy (the real-time loop moves its policy to the filter's thread).
impl<S, P: Policy<S> + ?Sized> Policy<S> for Box<P> {
    type Action = P::Action;
    fn propose(&mut self, state: &S) -> Vec<Self::Action> {
        (**self).propose(state)
    }
    fn observe(&mut self, state: &S) {
        (**self).observe(state)
    }
    fn propose_more(&mut self, state: &S, n: usize) -> Vec<Vec<Self::Action>> {
        (**self).propose_more(state, n)
    }
}

/// Why a filter could not be built.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FilterError {
    /// The action horizon T_a must be at least 1.
    ZeroHorizon,
    /// No certified backup plan exists at the initial state, so nothing guarantees that the
    /// robot can stop (the base case of the filter's induction is missing).
    NoInitialBackup,
}

impl fmt::Display for FilterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FilterError::ZeroHorizon => write!(f, "action_horizon: must be at least 1"),
            FilterError::NoInitialBackup => write!(
                f,
                "initial state: no certified backup plan exists from it (already in collision, \
                 outside the limits, or too fast to stop safely), so the filter cannot start"
            ),
        }
    }
}

impl std::error::Error for FilterError {}

/// Why the filter did not pass the policy's head plan through.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Intervention {
    /// The head plan may be unsafe.
    HeadUnsafe,
    /// The head plan is safe but no backup plan exists from its end.
    NoBackupAfterHead,
    /// The filter's answer came after its deadline (the real-time loop, paper Sec. VII): the
    /// stored backup plan ran, whatever the answer would have been.
    Late,
}

impl Intervention {
    pub fn as_str(&self) -> &'static str {
        match self {
            Intervention::HeadUnsafe => "head_unsafe",
            Intervention::NoBackupAfterHead => "no_backup_after_head",
            Intervention::Late => "late",
        }
    }
}

/// One re-plan, as recorded by the filter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplanRecord {
    /// Index of the re-plan within the filter's life.
    pub replan: usize,
    pub intervened: Option<Intervention>,
    /// Why the (first) proposed head was refused.
    pub refusal: Option<Refusal>,
    /// More plans drawn from the policy after the first was refused (certified resampling).
    pub resampled: usize,
    /// Which plan ran: 0 the first, i the i-th resample; `None` when the backup ran.
    pub accepted: Option<usize>,
    /// Actions of certified backup plan left after this re-plan.
    pub backup_left: usize,
}

/// The filter's record of its re-plans: exact counts over its whole life and the last
/// `capacity` records (a filter beside a robot runs for days; its memory must not grow).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Telemetry {
    pub replans: usize,
    pub head_unsafe: usize,
    pub no_backup_after_head: usize,
    /// Re-plans whose answer missed its deadline (the real-time loop).
    pub late: usize,
    /// Refusals by kind: invalid plan, collision, limit.
    pub refusals_invalid_plan: usize,
    pub refusals_collision: usize,
    pub refusals_limit: usize,
    /// Plans drawn by certified resampling, and re-plans in which one of them ran.
    pub resampled_plans: usize,
    pub resamples_accepted: usize,
    capacity: usize,
    records: VecDeque<ReplanRecord>,
}

impl Telemetry {
    /// Records kept by default (about 1 MB at most).
    pub const DEFAULT_CAPACITY: usize = 10_000;

    fn new(capacity: usize) -> Self {
        Telemetry {
            replans: 0,
            head_unsafe: 0,
            no_backup_after_head: 0,
            late: 0,
            refusals_invalid_plan: 0,
            refusals_collision: 0,
            refusals_limit: 0,
            resampled_plans: 0,
            resamples_accepted: 0,
            capacity,
            records: VecDeque::new(),
        }
    }

    fn push(&mut self, r: ReplanRecord) {
        self.replans += 1;
        match r.intervened {
            Some(Intervention::HeadUnsafe) => self.head_unsafe += 1,
            Some(Intervention::NoBackupAfterHead) => self.no_backup_after_head += 1,
            Some(Intervention::Late) => self.late += 1,
            None => {}
        }
        match r.refusal.as_ref().map(|x| x.kind) {
            Some(RefusalKind::InvalidPlan) => self.refusals_invalid_plan += 1,
            Some(RefusalKind::Collision) => self.refusals_collision += 1,
            Some(RefusalKind::Limit) => self.refusals_limit += 1,
            None => {}
        }
        self.resampled_plans += r.resampled;
        self.resamples_accepted += usize::from(r.accepted.is_some_and(|k| k > 0));
        if self.capacity == 0 {
            return;
        }
        if self.records.len() == self.capacity {
            self.records.pop_front();
        }
        self.records.push_back(r);
    }

    /// Re-plans in which the filter intervened (a late answer included).
    pub fn interventions(&self) -> usize {
        self.head_unsafe + self.no_backup_after_head + self.late
    }

    /// The last records kept, oldest first.
    pub fn records(&self) -> impl ExactSizeIterator<Item = &ReplanRecord> + DoubleEndedIterator {
        self.records.iter()
    }

    /// The latest re-plan's record.
    pub fn last(&self) -> Option<&ReplanRecord> {
        self.records.back()
    }

    /// Records that no longer fit and were dropped (counted above all the same).
    pub fn dropped(&self) -> usize {
        self.replans - self.records.len()
    }
}

/// The RAIL filter (Alg. 2) with its stored backup plan.
#[derive(Clone)]
pub struct RailFilter<M: SafetyModel> {
    pub model: M,
    action_horizon: usize,
    backup: Vec<M::Action>,
    telemetry: Telemetry,
    /// The last record, kept even when the telemetry keeps none.
    last: Option<ReplanRecord>,
}

impl<M: SafetyModel> RailFilter<M> {
    /// Alg. 1 lines 2-4: a filter whose first backup plan is planned from `initial` (the
    /// robot's state when the filter takes over). Errors when none exists.
    pub fn new(model: M, action_horizon: usize, initial: &M::State) -> Result<Self, FilterError> {
        Self::with_capacity(model, action_horizon, initial, Telemetry::DEFAULT_CAPACITY)
    }

    /// As [`RailFilter::new`], keeping the last `records` re-plan records (0: counts only).
    pub fn with_capacity(
        mut model: M,
        action_horizon: usize,
        initial: &M::State,
        records: usize,
    ) -> Result<Self, FilterError> {
        if action_horizon == 0 {
            return Err(FilterError::ZeroHorizon);
        }
        let backup = model.backup(initial, &[]).ok_or(FilterError::NoInitialBackup)?;
        Ok(RailFilter {
            model,
            action_horizon,
            backup,
            telemetry: Telemetry::new(records),
            last: None,
        })
    }

    pub fn action_horizon(&self) -> usize {
        self.action_horizon
    }

    /// Actions of the stored backup plan not yet executed.
    pub fn backup_left(&self) -> &[M::Action] {
        &self.backup
    }

    /// Counts over the filter's life and its last records.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// The latest re-plan's record (`None` before the first [`RailFilter::filter`]).
    pub fn last_record(&self) -> Option<&ReplanRecord> {
        self.last.as_ref()
    }

    /// Alg. 2: filter the policy's `plan` at state `s`; returns the actions to execute next
    /// (`action_horizon` of them).
    pub fn filter(&mut self, s: &M::State, plan: &[M::Action]) -> Vec<M::Action> {
        self.filter_resampling(s, plan, Vec::new)
    }

    /// Alg. 2 with certified resampling: when the head of `plan` is refused (or no backup
    /// exists after it), the plans `more()` gives (drawn from the same policy) are tried in
    /// order and the first whose head certifies, with a backup after it, runs; only when
    /// none does, the stored backup plan runs. Every executed head is certified exactly as
    /// in [`RailFilter::filter`]; `more` is called only after a refusal.
    pub fn filter_resampling(
        &mut self,
        s: &M::State,
        plan: &[M::Action],
        more: impl FnOnce() -> Vec<Vec<M::Action>>,
    ) -> Vec<M::Action> {
        self.filter_if(s, plan, more, || true)
            .expect("always allowed to commit")
    }

    /// [`RailFilter::filter_resampling`] that commits its answer only if `may_commit()` says
    /// so when the answer is ready (the real-time loop asks whether the deadline has passed).
    /// Otherwise nothing is changed (the stored backup plan is as before, for the caller to
    /// continue with [`RailFilter::continue_backup`]) and `None` is returned.
    pub fn filter_if(
        &mut self,
        s: &M::State,
        plan: &[M::Action],
        more: impl FnOnce() -> Vec<Vec<M::Action>>,
        may_commit: impl FnOnce() -> bool,
    ) -> Option<Vec<M::Action>> {
        let (mut passed, mut accepted, mut resampled) = (None, None, 0);
        let (mut intervened, mut refusal) = (None, None);
        match self.certify(s, plan) {
            Ok(hb) => (passed, accepted) = (Some(hb), Some(0)),
            Err((i, r)) => {
                (intervened, refusal) = (Some(i), r);
                let candidates = more();
                resampled = candidates.len();
                for (k, c) in candidates.iter().enumerate() {
                    if let Ok(hb) = self.certify(s, c) {
                        (passed, accepted, intervened) = (Some(hb), Some(k + 1), None);
                        break;
                    }
                }
            }
        }
        if !may_commit() {
            return None;
        }
        let out = match passed {
            Some((head, backup)) => {
                self.backup = backup;
                head
            }
            None => self.take_backup(s),
        };
        self.record(intervened, refusal, resampled, accepted);
        Some(out)
    }

    /// The next `action_horizon` actions of the stored backup plan from `s` (past its end:
    /// holding at rest, with no new backup plan set up, so that a caller that mirrors the
    /// stored plan runs exactly these), recorded as a late answer: what runs when the filter's
    /// answer misses its deadline.
    pub fn continue_backup(&mut self, s: &M::State) -> Vec<M::Action> {
        let out = self.drain_backup(s);
        self.record(Some(Intervention::Late), None, 0, None);
        out
    }

    /// Takes `model` as the filter's model from now on (the task changed while the robot
    /// moves: an object was grasped or pushed) if it certifies the stored backup plan's
    /// remaining actions from `s` (the state they start from): the way to stop stays the
    /// same, now certified in the new model. Gives back the old model, or, when the new one
    /// does not certify the backup (or none is left), the new one unused.
    pub fn replace_model(&mut self, model: M, s: &M::State) -> Result<M, M> {
        if self.backup.is_empty() || model.verify_head(s, &self.backup).is_err() {
            return Err(model);
        }
        Ok(std::mem::replace(&mut self.model, model))
    }

    /// The stored backup plan's next `action_horizon` actions from `s`, padded with the
    /// action that holds at rest at its end.
    fn drain_backup(&mut self, s: &M::State) -> Vec<M::Action> {
        let n = self.action_horizon.min(self.backup.len());
        let mut out: Vec<M::Action> = self.backup.drain(..n).collect();
        if out.len() < self.action_horizon {
            let last = self.model.predict(s, &out).pop().unwrap_or_else(|| s.clone());
            let rest = self.model.rest_action(&last);
            out.resize(self.action_horizon, rest);
        }
        out
    }

    fn record(
        &mut self,
        intervened: Option<Intervention>,
        refusal: Option<Refusal>,
        resampled: usize,
        accepted: Option<usize>,
    ) {
        let record = ReplanRecord {
            replan: self.telemetry.replans,
            intervened,
            refusal,
            resampled,
            accepted,
            backup_left: self.backup.len(),
        };
        self.last = Some(record.clone());
        self.telemetry.push(record);
    }

    /// The head of `plan` and the backup plan after it, if the head is certified and such a
    /// backup exists (nothing stored yet); otherwise why not.
    #[allow(clippy::type_complexity)]
    fn certify(
        &mut self,
        s: &M::State,
        plan: &[M::Action],
    ) -> Result<(Vec<M::Action>, Vec<M::Action>), (Intervention, Option<Refusal>)> {
        let ta = self.action_horizon;
        if plan.len() < ta {
            let r = Refusal::invalid(format!(
                "the plan has {} actions, fewer than the action horizon {ta}",
                plan.len()
            ));
            return Err((Intervention::HeadUnsafe, Some(r)));
        }
        self.model
            .verify_head(s, &plan[..ta])
            .map_err(|r| (Intervention::HeadUnsafe, Some(r)))?;
        let end = self.model.predict(s, &plan[..ta]).pop().unwrap_or_else(|| s.clone());
        let b = self
            .model
            .backup(&end, &plan[ta..])
            .ok_or((Intervention::NoBackupAfterHead, None))?;
        Ok((plan[..ta].to_vec(), b))
    }

    /// The next `action_horizon` actions of the stored backup plan; past its end the robot
    /// is at rest and holds (Alg. 1 line 11: once stopped, a new backup is set up; if none is
    /// found the robot keeps holding at rest, which the last backup certified as safe).
    fn take_backup(&mut self, s: &M::State) -> Vec<M::Action> {
        let n = self.action_horizon.min(self.backup.len());
        let mut out: Vec<M::Action> = self.backup.drain(..n).collect();
        if out.len() < self.action_horizon {
            let states = self.model.predict(s, &out);
            let last = states.last().cloned().unwrap_or_else(|| s.clone());
            let rest = self.model.rest_action(&last);
            out.resize(self.action_horizon, rest);
            if self.model.is_stopped(&last) {
                if let Some(b) = self.model.backup(&last, &[]) {
                    self.backup = b;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_cart::{Cart, CartWall as WallAt};

    #[test]
    fn passes_safe_heads_and_falls_back_on_the_backup() {
        let mut s = (0.0, 0.0);
        let mut f = RailFilter::new(Cart, 2, &s).unwrap();
        // A policy that always wants to go at speed 2.
        for _ in 0..10 {
            let plan = vec![2.0; 4];
            let a = f.filter(&s, &plan);
            s = *Cart.predict(&s, &a).last().unwrap();
            assert!(s.0 <= 10.0, "crossed the wall: {s:?}");
        }
        // It got close to the wall and then was held back.
        assert!(s.0 >= 7.0, "{s:?}");
        let t = f.telemetry();
        assert!(t.interventions() > 0);
        assert_eq!(t.replans, 10);
        assert_eq!(t.records().next().unwrap().intervened, None);
        let refused: Vec<_> = t.records().filter_map(|r| r.refusal.clone()).collect();
        assert_eq!(refused.len(), t.head_unsafe);
        assert!(refused
            .iter()
            .all(|r| r.kind == RefusalKind::Collision && r.step.is_some()));
        assert_eq!(t.refusals_collision, t.head_unsafe);
    }

    #[test]
    fn no_filter_without_a_backup_at_the_start() {
        // Past the wall already: braking is not certified, so there is no base case.
        assert_eq!(
            RailFilter::new(Cart, 2, &(11.0, 0.0)).err(),
            Some(FilterError::NoInitialBackup)
        );
        assert_eq!(
            RailFilter::new(Cart, 0, &(0.0, 0.0)).err(),
            Some(FilterError::ZeroHorizon)
        );
        assert!(FilterError::NoInitialBackup.to_string().starts_with("initial state"));
    }

    #[test]
    fn a_short_plan_is_refused_with_its_reason() {
        let s = (0.0, 0.0);
        let mut f = RailFilter::new(Cart, 3, &s).unwrap();
        let a = f.filter(&s, &[1.0]);
        assert_eq!(a.len(), 3);
        let r = f.last_record().unwrap();
        assert_eq!(r.intervened, Some(Intervention::HeadUnsafe));
        assert_eq!(r.refusal.as_ref().unwrap().kind, RefusalKind::InvalidPlan);
        assert!(r
            .refusal
            .as_ref()
            .unwrap()
            .to_string()
            .contains("fewer than the action horizon 3"));
    }

    #[test]
    fn a_new_model_is_taken_only_if_it_certifies_the_stored_backup() {
        let s = (0.0, 0.0);
        let mut f = RailFilter::new(WallAt(10.0), 2, &s).unwrap();
        let a = f.filter(&s, &[2.0; 4]);
        let s = *f.model.predict(&s, &a).last().unwrap();
        // The stored backup from (4, 2): 1 then 0, ending at 5.
        assert_eq!(f.backup_left(), &[1.0, 0.0]);
        // A wall at 4.5 would not let it stop: refused, the old model stays.
        let back = f.replace_model(WallAt(4.5), &s).unwrap_err();
        assert_eq!(back.0, 4.5);
        assert_eq!(f.model.0, 10.0);
        // A wall at 6 certifies it: taken, the old model given back.
        let old = f.replace_model(WallAt(6.0), &s).ok().unwrap();
        assert_eq!((old.0, f.model.0), (10.0, 6.0));
        // The backup drained: nothing left to certify, refused.
        let a = f.continue_backup(&s);
        let s = *f.model.predict(&s, &a).last().unwrap();
        assert_eq!(s, (5.0, 0.0));
        assert!(f.replace_model(WallAt(7.0), &s).is_err());
    }

    #[test]
    fn telemetry_is_bounded_but_counts_everything() {
        let mut s = (0.0, 0.0);
        let mut f = RailFilter::with_capacity(Cart, 1, &s, 4).unwrap();
        for _ in 0..50 {
            let a = f.filter(&s, &[0.5, 0.5]);
            s = *Cart.predict(&s, &a).last().unwrap();
        }
        let t = f.telemetry();
        assert_eq!(t.replans, 50);
        assert_eq!(t.records().len(), 4);
        assert_eq!(t.dropped(), 46);
        assert_eq!(t.records().last().unwrap().replan, 49);
        assert_eq!(t.last(), f.last_record());
        // Counts only: still the latest record.
        let mut g = RailFilter::with_capacity(Cart, 1, &(0.0, 0.0), 0).unwrap();
        g.filter(&(0.0, 0.0), &[0.5, 0.5]);
        assert_eq!(g.telemetry().records().len(), 0);
        assert_eq!(g.last_record().unwrap().replan, 0);
    }
}
