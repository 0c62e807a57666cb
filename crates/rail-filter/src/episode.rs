//! The episode loop of Alg. 1, generic over the task: the policy proposes a plan from the
//! plant's state, the filter (when there is one) decides what runs, and the plant applies
//! the chosen actions one control step at a time until it says the episode is over. Every
//! task (maze, kinematic arm, simulated arm) runs its episodes through this one loop.

use crate::{Policy, RailFilter, ReplanRecord, SafetyModel};
use std::time::{Duration, Instant};

/// The world an episode runs in (a simulator, a kinematic model, a robot). Its ground-truth
/// monitor lives inside it: the loop only applies actions.
pub trait Plant {
    type State: Clone;
    type Action: Clone;
    /// The state the policy and the filter see now.
    fn state(&self) -> Self::State;
    /// Apply one action (one control step); `true` ends the episode (goal reached, step
    /// limit, or whatever the task decides).
    fn apply(&mut self, action: &Self::Action) -> bool;
}

/// What the loop reports after each re-plan, before its actions run.
pub struct Replan<'a, S, A> {
    /// Re-plans before this one in the episode.
    pub index: usize,
    /// The state the plan was proposed from.
    pub state: &'a S,
    /// The policy's whole proposed plan.
    pub plan: &'a [A],
    /// What will run: the head of `plan`, or the stored backup plan's next actions.
    pub actions: &'a [A],
    /// The filter's record of this re-plan (`None` without a filter).
    pub record: Option<&'a ReplanRecord>,
    /// The certified backup plan left after `actions` (empty without a filter).
    pub backup_left: &'a [A],
    /// Time the filter took (head verification + backup plan, and drawing the resampled
    /// plans if any); `None` without a filter.
    pub filter_time: Option<Duration>,
    /// Of `filter_time`, the policy's time drawing more plans (certified resampling).
    pub resample_time: Option<Duration>,
}

impl<S, A> Replan<'_, S, A> {
    /// Did the head of `plan` run as proposed (no filter, or the filter passed it)? False
    /// when the backup plan or a resampled plan ran instead.
    pub fn head_executed(&self) -> bool {
        self.record.is_none_or(|r| r.accepted == Some(0))
    }
}

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpisodeEnd {
    /// The plant ended it.
    Done,
    /// An unfiltered policy proposed an empty plan: nothing to run (a filter never returns
    /// an empty chunk; it holds at rest instead).
    NoActions,
}

/// Run one episode (Alg. 1): re-plan every `action_horizon` control steps from the plant's
/// state, through `filter` when given (else the plan's first `action_horizon` actions run
/// unchecked), calling `on_replan` once per re-plan with the plant and what was decided.
/// [`Policy::observe`] sees the state each action is applied from, just before it is.
pub fn run_episode<P, Pol, M, F>(
    plant: &mut P,
    policy: &mut Pol,
    filter: Option<&mut RailFilter<M>>,
    action_horizon: usize,
    on_replan: F,
) -> EpisodeEnd
where
    P: Plant,
    Pol: Policy<P::State, Action = P::Action> + ?Sized,
    M: SafetyModel<State = P::State, Action = P::Action>,
    F: FnMut(&mut P, &Replan<'_, P::State, P::Action>),
{
    run_episode_resampling(plant, policy, filter, action_horizon, 0, on_replan)
}

/// As [`run_episode`], with certified resampling: when the filter refuses a plan, up to
/// `resample` more plans from the policy ([`Policy::propose_more`]) are tried before the
/// backup plan runs ([`RailFilter::filter_resampling`]). `resample = 0` is [`run_episode`].
pub fn run_episode_resampling<P, Pol, M, F>(
    plant: &mut P,
    policy: &mut Pol,
    mut filter: Option<&mut RailFilter<M>>,
    action_horizon: usize,
    resample: usize,
    mut on_replan: F,
) -> EpisodeEnd
where
    P: Plant,
    Pol: Policy<P::State, Action = P::Action> + ?Sized,
    M: SafetyModel<State = P::State, Action = P::Action>,
    F: FnMut(&mut P, &Replan<'_, P::State, P::Action>),
{
    let mut index = 0;
    loop {
        let s = plant.state();
        let plan = policy.propose(&s);
        let mut resample_time = None;
        let (actions, filter_time) = match filter.as_deref_mut() {
            Some(f) => {
                let t0 = Instant::now();
                let a = f.filter_resampling(&s, &plan, || {
                    if resample == 0 {
                        return Vec::new();
                    }
                    let t = Instant::now();
                    let more = policy.propose_more(&s, resample);
                    resample_time = Some(t.elapsed());
                    more
                });
                (a, Some(t0.elapsed()))
            }
            None => (plan[..action_horizon.min(plan.len())].to_vec(), None),
        };
        if actions.is_empty() {
            return EpisodeEnd::NoActions;
        }
        let replan = Replan {
            index,
            state: &s,
            plan: &plan,
            actions: &actions,
            record: filter.as_deref().and_then(|f| f.last_record()),
            backup_left: filter.as_deref().map_or(&[][..], |f| f.backup_left()),
            filter_time,
            resample_time,
        };
        on_replan(plant, &replan);
        index += 1;
        for u in &actions {
            policy.observe(&plant.state());
            if plant.apply(u) {
                return EpisodeEnd::Done;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_cart::{Cart, CartWall, Track};

    /// Always full speed ahead; counts the states it observes.
    struct Reckless {
        observed: usize,
    }
    impl Policy<(f64, f64)> for Reckless {
        type Action = f64;
        fn propose(&mut self, _s: &(f64, f64)) -> Vec<f64> {
            vec![2.0; 4]
        }
        fn observe(&mut self, _s: &(f64, f64)) {
            self.observed += 1;
        }
    }

    fn track() -> Track {
        Track::new(30)
    }

    #[test]
    fn the_filter_keeps_the_plant_safe_and_the_unfiltered_policy_is_not() {
        let (mut raw, mut pol) = (track(), Reckless { observed: 0 });
        let mut heads = 0;
        let end = run_episode::<_, _, CartWall, _>(&mut raw, &mut pol, None, 2, |_, r| {
            heads += usize::from(r.head_executed());
            assert!(r.record.is_none() && r.filter_time.is_none() && r.backup_left.is_empty());
        });
        assert_eq!(end, EpisodeEnd::Done);
        assert_eq!((raw.steps(), pol.observed, heads), (30, 30, 15));
        assert!(raw.past_wall > 0);

        let mut safe = track();
        let mut f = RailFilter::new(Cart, 2, &safe.s).unwrap();
        let (mut replans, mut refused) = (0, 0);
        run_episode(&mut safe, &mut Reckless { observed: 0 }, Some(&mut f), 2, |p, r| {
            assert_eq!(r.index, replans);
            assert_eq!(*r.state, p.s);
            assert_eq!(r.actions.len(), 2);
            refused += usize::from(!r.head_executed());
            replans += 1;
        });
        assert_eq!(safe.past_wall, 0);
        assert_eq!(replans, 15);
        assert_eq!(refused, f.telemetry().interventions());
        assert!(refused > 0);
    }

    /// Proposes full speed first; its other samples range from reckless to careful.
    struct Sampler {
        drawn: usize,
    }
    impl Policy<(f64, f64)> for Sampler {
        type Action = f64;
        fn propose(&mut self, _s: &(f64, f64)) -> Vec<f64> {
            vec![2.0; 4]
        }
        fn propose_more(&mut self, _s: &(f64, f64), n: usize) -> Vec<Vec<f64>> {
            self.drawn += n;
            (0..n).map(|i| vec![2.0 / (i + 1) as f64; 4]).collect()
        }
    }

    #[test]
    fn certified_resampling_runs_a_safe_sample_before_the_backup() {
        let run = |k: usize| {
            let mut t = track();
            let mut f = RailFilter::new(Cart, 2, &t.s).unwrap();
            let mut p = Sampler { drawn: 0 };
            let mut accepted = Vec::new();
            run_episode_resampling(&mut t, &mut p, Some(&mut f), 2, k, |_, r| {
                let rec = r.record.unwrap();
                assert_eq!(rec.resampled > 0, k > 0 && rec.accepted != Some(0));
                assert!(rec.resampled <= k && r.resample_time.is_some() == (rec.resampled > 0));
                accepted.push(rec.accepted);
            });
            assert_eq!(t.past_wall, 0, "k = {k}");
            (t.s.0, p.drawn, accepted, f.telemetry().clone())
        };
        let (x0, drawn0, _, t0) = run(0);
        let (x4, drawn4, acc4, t4) = run(4);
        assert_eq!(drawn0, 0);
        assert!(drawn4 > 0 && t4.resampled_plans == drawn4);
        // Slower samples get closer to the wall than stopping does.
        assert!(t4.resamples_accepted > 0 && acc4.iter().any(|a| a.is_some_and(|k| k > 0)));
        assert!(t4.interventions() < t0.interventions(), "{t4:?} vs {t0:?}");
        assert!(x4 >= x0, "{x4} < {x0}");
    }

    #[test]
    fn an_empty_unfiltered_plan_ends_the_episode() {
        struct Silent;
        impl Policy<(f64, f64)> for Silent {
            type Action = f64;
            fn propose(&mut self, _s: &(f64, f64)) -> Vec<f64> {
                Vec::new()
            }
        }
        let mut t = track();
        let end = run_episode::<_, _, CartWall, _>(&mut t, &mut Silent, None, 2, |_, _| {});
        assert_eq!((end, t.steps()), (EpisodeEnd::NoActions, 0));
        // Filtered, an empty plan is refused and the robot holds at rest.
        let mut t = track();
        let mut f = RailFilter::new(Cart, 2, &t.s).unwrap();
        assert_eq!(
            run_episode(&mut t, &mut Silent, Some(&mut f), 2, |_, _| {}),
            EpisodeEnd::Done
        );
        assert_eq!((t.steps(), t.s), (30, (0.0, 0.0)));
    }
}
