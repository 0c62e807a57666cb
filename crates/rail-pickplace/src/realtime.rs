//! The RAIL filter beside the policy in real time (paper Sec. VII; feature `mujoco`): control
//! steps are paced at the policy's 20 Hz (or faster, for tighter deadlines), and while the
//! current head runs, the next one is decided on its own thread: the policy proposes and
//! the filter certifies from the reference state predicted at the running head's end (exact:
//! the reference is the controller's cubic through the targets). When that head ends, the
//! answer is used if it is there; otherwise the stored backup plan continues, so a late answer
//! costs progress, never safety.
//!
//! - The policy proposes from the observation predicted at the running head's end: the joints
//!   there are the reference's (position and velocity, as the filter predicts them), the rest
//!   (the grip site, the fingers, the can, the clutter) as observed when the head started,
//!   since those cannot be predicted without the simulator. The first head is decided before
//!   the clock starts, the arm at rest.
//! - The filter's model depends on the world (the can grasped, released or pushed, the fingers
//!   open), so an answer comes with the executor it was decided on and is checked against the
//!   world when its head is due ([`RailExecutor::stale`]). If the world changed meanwhile, the
//!   answer was certified in a model the world no longer has: the head is decided again there
//!   from the same proposal, as the step-by-step runner decides it, while the simulated world
//!   waits (counted as `resynced`, its time in `resync_us`). Every head that runs is certified
//!   in the model of the world at its start.

use crate::eval::{
    blend_onto, draw_more, phase_of, Action, EpisodeConfig, EpisodeLog, EpisodeRecord, EvalError, Executor, HeldTarget,
    Policy, RealtimeEpisode, StepContext, WorldFacts,
};
use crate::filtered::RailExecutor;
use rail_mujoco::monitor::Phase;
use rail_mujoco::sim::{Frame, World};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

/// The policy's control period in real time (20 Hz).
pub const REAL_PERIOD: Duration = Duration::from_millis(50);

const OPEN: u8 = 0;
const COMMITTED: u8 = 1;
const LATE: u8 = 2;

/// What the robot's loop asks of the filter's thread at the start of a head.
struct Request {
    id: u64,
    /// The control step at which the running head ends (the next head starts there).
    next_step: usize,
    /// The observations so far and, when a head is running, the one predicted at its end.
    history: Vec<Frame>,
    facts: WorldFacts,
    phase: Phase,
    /// The executor as it stands after the running head was decided (its reference is at the
    /// running head's end).
    exec: RailExecutor,
    /// OPEN until the filter's thread commits (COMMITTED) or the loop declares the answer late
    /// (LATE): whoever swaps first decides.
    decided: Arc<AtomicU8>,
}

struct Answer {
    id: u64,
    /// The executor after deciding, the actions it chose and the proposal it filtered.
    result: Result<(RailExecutor, Vec<Action>, Vec<Action>), EvalError>,
    latency: Duration,
}

/// One episode of `policy` in `world` (at its initial state) filtered by `exec`, in real time
/// with control period `period` ([`REAL_PERIOD`] for real time).
pub fn run_episode_realtime(
    world: &mut World,
    policy: &dyn Policy,
    mut exec: RailExecutor,
    cfg: &EpisodeConfig,
    index: usize,
    period: Duration,
) -> Result<EpisodeRecord, EvalError> {
    let mut log = EpisodeLog::new(cfg, world)?;
    let ta = cfg.action_steps;
    let seed = world.layout().seed;
    let mut ep = policy.begin(world, seed)?;
    let mut stats = RealtimeEpisode {
        period_ms: period.as_secs_f64() * 1e3,
        ..RealtimeEpisode::default()
    };
    let (req_tx, req_rx) = mpsc::channel::<Request>();
    let (ans_tx, ans_rx) = mpsc::channel::<Answer>();
    std::thread::scope(|scope| {
        let worker = scope.spawn(move || {
            let mut proposals = 0usize;
            for req in req_rx {
                let t0 = Instant::now();
                let result = (|| {
                    let mut plan = ep.propose(req.next_step, &req.history)?;
                    // The target the controller holds when this head starts: the reference's
                    // at the running head's end.
                    let r = req.exec.reference();
                    let held = HeldTarget {
                        q: r.q,
                        motion: std::array::from_fn(|j| r.qd[j] * crate::safety::DT),
                    };
                    blend_onto(&mut plan, &held, cfg.blend_steps);
                    proposals += 1;
                    if plan.is_empty() {
                        return Err(EvalError::Policy(format!(
                            "an empty proposal at step {}",
                            req.next_step
                        )));
                    }
                    let ctx = StepContext {
                        facts: req.facts,
                        step: req.next_step,
                        phase: req.phase,
                        history: &req.history,
                    };
                    let mut ex = req.exec;
                    let actions = if cfg.resample > 0 {
                        let (step, history) = (req.next_step, &req.history);
                        let mut more = || draw_more(ep.as_mut(), step, history, &held, cfg);
                        ex.select_resampling(&ctx, plan.clone(), ta, &mut more)?
                    } else {
                        ex.select(&ctx, plan.clone(), ta)?
                    };
                    Ok((ex, actions, plan))
                })();
                let _ = req
                    .decided
                    .compare_exchange(OPEN, COMMITTED, Ordering::AcqRel, Ordering::Acquire);
                let answer = Answer {
                    id: req.id,
                    result,
                    latency: t0.elapsed(),
                };
                if ans_tx.send(answer).is_err() {
                    break;
                }
            }
            proposals
        });
        let mut next_id = 0u64;
        let mut request = |log: &EpisodeLog, world: &World, exec: &RailExecutor, next_step: usize| {
            let decided = Arc::new(AtomicU8::new(OPEN));
            let id = next_id;
            next_id += 1;
            let mut history = log.history.clone();
            if next_step > log.step {
                // The observation at the running head's end, its joints the reference's there.
                let mut f = world.frame();
                let s = exec.reference();
                f.joints = s.q.iter().chain(&s.qd).copied().collect();
                history.push(f);
            }
            let req = Request {
                id,
                next_step,
                history,
                facts: WorldFacts::of(world),
                phase: phase_of(world),
                exec: exec.clone(),
                decided: decided.clone(),
            };
            req_tx
                .send(req)
                .expect("the filter's thread runs until the episode ends");
            (id, decided)
        };
        let wait_for = |id: u64, stats: &mut RealtimeEpisode| loop {
            let a = ans_rx.recv().expect("the filter's thread answers every request");
            stats.answer_us.push(a.latency.as_micros() as u64);
            if a.id == id {
                break a;
            }
        };
        let outcome = (|| -> Result<(), EvalError> {
            // The first head, decided at rest before the clock starts.
            log.observe(world);
            let (id, _) = request(&log, world, &exec, 0);
            let (ex, mut current, _) = wait_for(id, &mut stats).result?;
            exec = ex;
            stats.on_time += 1;
            let mut tick = Instant::now();
            while log.step < cfg.max_steps {
                if current.is_empty() {
                    return Err(EvalError::Policy(format!(
                        "the executor chose no action at step {}",
                        log.step
                    )));
                }
                let (id, decided) = request(&log, world, &exec, log.step + current.len());
                for (k, a) in current.iter().enumerate() {
                    if k > 0 {
                        log.observe(world);
                    }
                    if log.apply(world, a) {
                        return Ok(());
                    }
                    tick += period;
                    if let Some(wait) = tick.checked_duration_since(Instant::now()) {
                        std::thread::sleep(wait);
                    }
                    if log.step >= cfg.max_steps {
                        return Ok(());
                    }
                }
                // The head has run: the next one is due.
                log.observe(world);
                let ctx = StepContext {
                    facts: WorldFacts::of(world),
                    step: log.step,
                    phase: phase_of(world),
                    history: &log.history,
                };
                let in_time = decided
                    .compare_exchange(OPEN, LATE, Ordering::AcqRel, Ordering::Acquire)
                    .is_err();
                if in_time {
                    let (ex, actions, plan) = wait_for(id, &mut stats).result?;
                    if ex.stale(&ctx.facts, ctx.phase) {
                        let t0 = Instant::now();
                        current = exec.select(&ctx, plan, ta)?;
                        stats.resync_us.push(t0.elapsed().as_micros() as u64);
                        stats.resynced += 1;
                    } else {
                        (exec, current) = (ex, actions);
                        stats.on_time += 1;
                    }
                } else {
                    stats.late += 1;
                    while let Ok(a) = ans_rx.try_recv() {
                        stats.answer_us.push(a.latency.as_micros() as u64);
                    }
                    current = exec.late(&ctx, ta)?;
                }
            }
            Ok(())
        })();
        drop(req_tx);
        // Answers still on their way are dropped with the channel.
        drop(ans_rx);
        let proposals = worker.join().expect("the filter's thread does not panic");
        outcome.map(|()| log.finish(index, seed, proposals, exec.report(), Some(stats)))
    })
}

/// Episodes `0..episodes` of a run with seed `seed`, each filtered in real time by a
/// [`RailExecutor`] with push rule `push`, in parallel on rayon's current pool (each episode
/// also runs its filter's thread): the same worlds and figures as [`crate::eval::evaluate`].
pub fn evaluate_realtime(
    policy: &dyn Policy,
    push: crate::push::PushRule,
    episodes: usize,
    seed: u64,
    cfg: &EpisodeConfig,
    period: Duration,
    progress: Option<&(dyn Fn() + Sync)>,
) -> Result<crate::eval::EvalReport, EvalError> {
    use rayon::prelude::*;
    let t0 = Instant::now();
    let records: Vec<EpisodeRecord> = (0..episodes)
        .into_par_iter()
        .map(|k| {
            let mut world = World::new(crate::data::episode_seed(seed, k as u64))?;
            let exec = RailExecutor::with_push_rule(&world, push);
            let r = run_episode_realtime(&mut world, policy, exec, cfg, k, period);
            if let Some(done) = progress {
                done();
            }
            r
        })
        .collect::<Result<_, _>>()?;
    Ok(crate::eval::EvalReport {
        policy: policy.name(),
        seed,
        chunk_len: policy.chunk_len(),
        config: cfg.clone(),
        summary: crate::eval::Summary::of(&records),
        wall_seconds: t0.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
        episodes: records,
    })
}

/// Answer times over the episodes of a real-time run, ms: median, p99, max, count; and the
/// heads on time, late and decided again. `None` for a run that was not in real time.
pub fn realtime_summary(report: &crate::eval::EvalReport) -> Option<RealtimeSummary> {
    let rts: Vec<&RealtimeEpisode> = report.episodes.iter().filter_map(|e| e.realtime.as_ref()).collect();
    if rts.is_empty() {
        return None;
    }
    let mut us: Vec<u64> = rts.iter().flat_map(|r| r.answer_us.iter().copied()).collect();
    us.sort_unstable();
    let q = |f: f64| {
        us.get(((us.len().max(1) - 1) as f64 * f).round() as usize)
            .map_or(0.0, |&v| v as f64 / 1e3)
    };
    Some(RealtimeSummary {
        period_ms: rts[0].period_ms,
        answers: us.len(),
        answer_median_ms: q(0.5),
        answer_p99_ms: q(0.99),
        answer_max_ms: q(1.0),
        on_time: rts.iter().map(|r| r.on_time).sum(),
        late: rts.iter().map(|r| r.late).sum(),
        resynced: rts.iter().map(|r| r.resynced).sum(),
    })
}

/// [`realtime_summary`]'s figures.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RealtimeSummary {
    pub period_ms: f64,
    pub answers: usize,
    pub answer_median_ms: f64,
    pub answer_p99_ms: f64,
    pub answer_max_ms: f64,
    pub on_time: usize,
    pub late: usize,
    pub resynced: usize,
}
