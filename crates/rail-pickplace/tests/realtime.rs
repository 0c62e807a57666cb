//! The filter beside the policy in real time, in the real simulator (feature `mujoco`): answers
//! in time run, late ones let the backup plan continue, and a head decided from a snapshot the
//! world no longer matches (grasp, release) is decided again; no step in violation either way.
#![cfg(feature = "mujoco")]

use rail_mujoco::sim::{Frame, World};
use rail_pickplace::data::episode_seed;
use rail_pickplace::eval::{Action, EpisodeConfig, EpisodePolicy, EvalError, Policy};
use rail_pickplace::filtered::RailExecutor;
use rail_pickplace::policies::ExpertPolicy;
use rail_pickplace::realtime::{realtime_summary, run_episode_realtime, REAL_PERIOD};
use std::time::Duration;

mod common;
use common::OffsetHold;

fn cfg(max_steps: usize) -> EpisodeConfig {
    EpisodeConfig {
        action_steps: 8,
        max_steps,
        record_frames: false,
        resample: 0,
        blend_steps: 0,
    }
}

#[test]
fn the_expert_in_real_time_succeeds_certified() {
    let mut w = World::new(episode_seed(1, 0)).unwrap();
    let ex = RailExecutor::new(&w);
    // At the policy's own 20 Hz (400 ms per head of 8), as on hardware: the expert is open
    // loop (its plan is the demonstration's, by step), so heads that come late leave the arm
    // behind its schedule and the episode may stall; in real time the answers come in
    // tens of milliseconds, far inside the period.
    let r = run_episode_realtime(&mut w, &ExpertPolicy, ex, &cfg(1000), 0, REAL_PERIOD).unwrap();
    assert_eq!(r.violating_steps, 0, "{:?}", r.events.first());
    assert!(r.success, "steps {}, {:?}", r.steps, r.executor["first_refusals"]);
    let rt = r.realtime.as_ref().unwrap();
    // One decision per head: the first at rest, then one at every head's end.
    let heads = rt.on_time + rt.late + rt.resynced;
    assert!(
        heads * 8 >= r.steps && heads * 8 < r.steps + 16,
        "{heads} heads for {} steps",
        r.steps
    );
    // The grasp and the release changed the model while a head ran: decided again there.
    assert!(rt.resynced >= 2, "{rt:?}");
    assert!(r.executor["grasps"].as_u64().unwrap() >= 1);
    assert_eq!(rt.resync_us.len(), rt.resynced);
    assert!(rt.answer_us.len() + 1 >= heads - rt.resynced);
    assert_eq!(rt.period_ms, 50.0);
}

#[test]
fn answers_late_at_random_never_cause_a_violation() {
    // The layout and the first 320 steps in which, before the fix of the open fingers'
    // contact rule (push.rs), late answers let backups bring the open fingers down on the
    // can's rim: the can tipped and rolled into clutter. Answers late by a seeded pattern
    // (one proposal in three 150 ms late, at 5 ms per control step), the rest as fast as the
    // machine allows: whatever comes late, no step may be in violation.
    for pattern in 0..6u64 {
        let mut w = World::new(episode_seed(1, 0)).unwrap();
        let ex = RailExecutor::new(&w);
        let slow = SlowExpert {
            delay: Duration::from_millis(150),
            pattern: Some(pattern),
        };
        let r = run_episode_realtime(&mut w, &slow, ex, &cfg(320), 0, Duration::from_millis(5)).unwrap();
        assert_eq!(r.violating_steps, 0, "pattern {pattern}: {:?}", r.events.first());
        let rt = r.realtime.as_ref().unwrap();
        assert!(rt.late >= 1, "pattern {pattern}: {rt:?}");
        // The can still stands upright (0.1 rad; a tipped can may roll into clutter long
        // after).
        let (_, q) = w.can_pose();
        let tilt = (1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])).clamp(-1.0, 1.0).acos();
        assert!(tilt < 0.1, "pattern {pattern}: the can leans {tilt} rad");
    }
}

/// The expert, answering `delay` late: after its first proposal every time (`pattern`
/// `None`), or at one proposal in three chosen by the seed `pattern`.
struct SlowExpert {
    delay: Duration,
    pattern: Option<u64>,
}

struct SlowExpertEpisode<'a> {
    expert: Box<dyn EpisodePolicy + 'a>,
    delay: Duration,
    pattern: Option<u64>,
    calls: usize,
}

impl Policy for SlowExpert {
    fn name(&self) -> String {
        "slow-expert".into()
    }
    fn chunk_len(&self) -> usize {
        rail_pickplace::policies::EXPERT_CHUNK
    }
    fn default_action_steps(&self) -> usize {
        8
    }
    fn begin(&self, world: &World, seed: u64) -> Result<Box<dyn EpisodePolicy + '_>, EvalError> {
        Ok(Box::new(SlowExpertEpisode {
            expert: ExpertPolicy.begin(world, seed)?,
            delay: self.delay,
            pattern: self.pattern,
            calls: 0,
        }))
    }
}

impl EpisodePolicy for SlowExpertEpisode<'_> {
    fn propose(&mut self, step: usize, history: &[Frame]) -> Result<Vec<Action>, EvalError> {
        let late = match self.pattern {
            None => self.calls > 0,
            Some(p) => self.calls > 0 && episode_seed(p, self.calls as u64).is_multiple_of(3),
        };
        if late {
            std::thread::sleep(self.delay);
        }
        self.calls += 1;
        self.expert.propose(step, history)
    }
}

#[test]
fn late_answers_run_the_backup_and_stay_safe() {
    let mut w = World::new(episode_seed(1, 0)).unwrap();
    let ex = RailExecutor::new(&w);
    // 1 ms per control step, answers after 150 ms: every head after the first is late.
    let slow = SlowExpert {
        delay: Duration::from_millis(150),
        pattern: None,
    };
    let r = run_episode_realtime(&mut w, &slow, ex, &cfg(96), 0, Duration::from_millis(1)).unwrap();
    assert_eq!(r.violating_steps, 0, "{:?}", r.events.first());
    let rt = r.realtime.as_ref().unwrap();
    assert_eq!(rt.on_time, 1, "{rt:?}");
    assert!(rt.late >= 8, "{rt:?}");
    // Every step after the first head ran from the stored backup plan (or held at rest).
    let backups = r.executor["backup_steps"].as_array().unwrap().len();
    assert!(backups >= 96 - 8, "{backups}");
    let s = realtime_summary(&rail_pickplace::eval::EvalReport {
        policy: slow.name(),
        seed: 1,
        chunk_len: slow.chunk_len(),
        config: cfg(96),
        summary: rail_pickplace::eval::Summary::of(std::slice::from_ref(&r)),
        wall_seconds: 0.0,
        threads: 1,
        episodes: vec![r.clone()],
    })
    .unwrap();
    assert_eq!((s.on_time, s.late), (rt.on_time, rt.late));
    assert!(s.answer_median_ms <= s.answer_max_ms);
}

#[test]
fn blended_chunks_are_certified_in_real_time() {
    for (blend_steps, certified) in [(0, false), (8, true)] {
        let mut w = World::new(episode_seed(4, 0)).unwrap();
        let q0 = w.q();
        let ex = RailExecutor::new(&w);
        let c = EpisodeConfig { blend_steps, ..cfg(64) };
        let r = run_episode_realtime(&mut w, &OffsetHold, ex, &c, 0, Duration::from_millis(2)).unwrap();
        assert_eq!(r.violating_steps, 0);
        let heads = r.executor["heads_certified"].as_u64().unwrap();
        assert_eq!(heads > 0, certified, "blend {blend_steps}: {}", r.executor);
        if certified {
            let there = (0..7).all(|j| (w.q()[j] - (q0[j] + 0.02)).abs() < 2e-3);
            assert!(there, "{:?} vs {q0:?}", w.q());
        }
    }
}
