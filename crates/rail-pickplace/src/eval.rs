//! The pick-and-place evaluation (feature `mujoco`): one episode runner in which the policy
//! proposes a chunk (`T_p` actions at 20 Hz) and an [`Executor`] decides what runs before the
//! policy is asked again: [`Unfiltered`] runs the chunk's first `T_a` actions; a safety filter
//! (issue 13) plugs in as another executor, over the same loop.
//!
//! Per episode: the world of [`crate::data::episode_seed`]`(seed, k)`, every control step shown
//! to the ground-truth monitor (`rail-mujoco`) under the phase [`phase_of`] the can's position
//! gives; the episode ends at robosuite's success or after `max_steps` control steps (or when
//! the simulation fails: a non-finite action or a diverged state ends it unsuccessful, with the
//! reason). Figures as in the paper: Succ % (episodes with success), Col % (control steps in
//! violation over all control steps), SSucc % (successful episodes without a violating step),
//! Horizon (mean control steps per episode).
//!
//! Episodes run in parallel (rayon); each depends only on its seed (the world, the policy's
//! sampling seeds), so the result does not depend on the number of threads.

use crate::data::{episode_seed, splitmix64};
use rail_mujoco::monitor::{Event, Monitor, Phase};
pub use rail_mujoco::sim::{Frame, World};
use serde::Serialize;
use std::time::Instant;

/// One 20 Hz action: desired q1..q7 and the opening of each finger (m).
pub type Action = [f64; 8];

pub use crate::blend::{blend_onto, HeldTarget, BLEND_ACCEL_SHARE};

/// The can's centre beyond this y (between bin 1's far wall at y = 0.0 and bin 2's near wall at
/// 0.03) puts the episode in [`Phase::Place`], where the can may rest on bin 2's floor; before,
/// [`Phase::Pick`], on bin 1's. Judged from where the can is, not from what a policy intends,
/// and the same as the demonstrator's phases wherever the can touches a floor.
pub const PLACE_PHASE_Y: f64 = 0.015;

/// The monitor's phase for the world's state now.
pub fn phase_of(world: &World) -> Phase {
    if world.can_pose().0[1] > PLACE_PHASE_Y {
        Phase::Place
    } else {
        Phase::Pick
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{field}: {message}")]
    Input { field: String, message: String },
    #[error("policy: {0}")]
    Policy(String),
    #[error(transparent)]
    Simulator(#[from] rail_mujoco::MujocoError),
}

/// A policy for the task: one [`EpisodePolicy`] per episode.
pub trait Policy: Send + Sync {
    /// A name for reports (e.g. `diffusion`).
    fn name(&self) -> String;
    /// Actions per proposal (`T_p`).
    fn chunk_len(&self) -> usize;
    /// Actions the policy itself would execute per proposal (its `n_action_steps`).
    fn default_action_steps(&self) -> usize;
    /// The policy's state for the episode of `world` (at its initial state), world seed `seed`.
    fn begin(&self, world: &World, seed: u64) -> Result<Box<dyn EpisodePolicy + '_>, EvalError>;
}

/// A policy within one episode (`Send`: the real-time loop asks it on the filter's thread).
pub trait EpisodePolicy: Send {
    /// The proposed chunk at control step `step` (its first action is the one for this step),
    /// from the observations so far (`history`, oldest first, the last one is now).
    fn propose(&mut self, step: usize, history: &[Frame]) -> Result<Vec<Action>, EvalError>;

    /// Certified resampling: `k` more chunks for the same step and observations, drawn with
    /// other seeds than [`propose`](Self::propose)'s (so that resampling leaves the first
    /// plans as they are); none for a policy that is not stochastic.
    fn propose_more(&mut self, _step: usize, _history: &[Frame], _k: usize) -> Result<Vec<Vec<Action>>, EvalError> {
        Ok(Vec::new())
    }
}

/// More plans for a refused proposal, drawn on demand (certified resampling).
pub type DrawMore<'a> = dyn FnMut() -> Result<Vec<Vec<Action>>, EvalError> + 'a;

/// What an executor reads of the world when it decides: the arm, the fingers and the can,
/// taken at one instant (the real-time loop decides the next head from a snapshot while the
/// current head runs, then checks the snapshot still holds when that head starts).
#[derive(Clone, Debug, PartialEq)]
pub struct WorldFacts {
    pub q: [f64; 7],
    pub finger_opening: f64,
    pub can_pose: ([f64; 3], [f64; 4]),
    /// Both finger pads touch the can (MuJoCo's contacts).
    pub pads_on_can: bool,
}

impl WorldFacts {
    pub fn of(world: &World) -> WorldFacts {
        let c = world.contacts();
        let touches = |pad: &str| {
            c.iter()
                .any(|(a, b)| (a == pad && b == "can") || (b == pad && a == "can"))
        };
        WorldFacts {
            q: world.q(),
            finger_opening: world.finger_opening(),
            can_pose: world.can_pose(),
            pads_on_can: touches("grip:pad1") && touches("grip:pad2"),
        }
    }
}

/// What the executor sees when a proposal comes.
pub struct StepContext<'a> {
    pub facts: WorldFacts,
    /// Control steps taken so far.
    pub step: usize,
    /// The monitor's phase now ([`phase_of`]).
    pub phase: Phase,
    /// Observations so far (the last one is now).
    pub history: &'a [Frame],
}

/// Decides what runs of each proposal: the hook of the runner.
pub trait Executor {
    /// The actions to run, from the current step, before the policy proposes again (at least
    /// one). `action_steps` is `T_a`.
    fn select(
        &mut self,
        ctx: &StepContext,
        proposal: Vec<Action>,
        action_steps: usize,
    ) -> Result<Vec<Action>, EvalError>;
    /// [`select`](Self::select) with certified resampling: when the proposal's head is
    /// refused, `more()` draws further plans from the policy to try before the backup. The
    /// default ignores them.
    fn select_resampling(
        &mut self,
        ctx: &StepContext,
        proposal: Vec<Action>,
        action_steps: usize,
        _more: &mut DrawMore<'_>,
    ) -> Result<Vec<Action>, EvalError> {
        self.select(ctx, proposal, action_steps)
    }
    /// What the executor has to say about the episode, for its record (JSON; null for none).
    fn report(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// No filter: the first `T_a` actions of every proposal.
#[derive(Clone, Copy, Debug, Default)]
pub struct Unfiltered;

impl Executor for Unfiltered {
    fn select(
        &mut self,
        _: &StepContext,
        mut proposal: Vec<Action>,
        action_steps: usize,
    ) -> Result<Vec<Action>, EvalError> {
        proposal.truncate(action_steps);
        Ok(proposal)
    }
}

/// How episodes run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeConfig {
    /// `T_a`: actions of each proposal executed before re-planning.
    pub action_steps: usize,
    /// The step limit (robosuite's horizon: 1000).
    pub max_steps: usize,
    /// Keep every frame (observation and executed action) in the record, for pictures.
    pub record_frames: bool,
    /// Certified resampling: plans drawn from the policy when a head is refused, tried before
    /// the backup (0: plain RAIL).
    pub resample: usize,
    /// Bring every proposal onto the controller's target over this many actions before
    /// anything decides on it ([`blend_onto`]; 0: proposals as the policy made them).
    pub blend_steps: usize,
}

/// One episode's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeRecord {
    /// Episode index in the run and its world seed.
    pub index: usize,
    pub seed: u64,
    pub success: bool,
    pub steps: usize,
    pub violating_steps: usize,
    pub safe_success: bool,
    /// Proposals the policy made.
    pub proposals: usize,
    /// Why the episode stopped before success or the step limit, if it did.
    pub error: Option<String>,
    /// The monitor's first events.
    pub events: Vec<Event>,
    /// The executor's report.
    pub executor: serde_json::Value,
    /// Recorded frames (with [`EpisodeConfig::record_frames`]) and per step whether it was in
    /// violation.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub frames: Vec<Frame>,
    #[serde(skip)]
    pub step_violations: Vec<bool>,
    /// With the filter beside the policy in real time ([`crate::realtime`]): what it measured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub realtime: Option<RealtimeEpisode>,
    /// Wall time of the episode (s): not part of the result proper (it varies from run to run).
    pub seconds: f64,
}

impl EpisodeRecord {
    /// The record without its wall time, for comparisons.
    pub fn timeless(&self) -> EpisodeRecord {
        EpisodeRecord {
            seconds: 0.0,
            ..self.clone()
        }
    }
}

/// Observations kept for the policy (more than any policy conditions on).
const HISTORY: usize = 16;

/// What both episode runners (this one and [`crate::realtime`]'s) keep of an episode as it
/// runs: the policy's observations, the monitor, the recorded frames, how it ended.
pub(crate) struct EpisodeLog {
    monitor: Monitor,
    pub(crate) history: Vec<Frame>,
    frames: Vec<Frame>,
    step_violations: Vec<bool>,
    success: bool,
    error: Option<String>,
    pub(crate) step: usize,
    /// The joint target the controller holds (the last executed action's; at the start the
    /// arm's configuration, at rest).
    pub(crate) held: HeldTarget,
    record_frames: bool,
    t0: Instant,
}

impl EpisodeLog {
    pub(crate) fn new(cfg: &EpisodeConfig, world: &World) -> Result<EpisodeLog, EvalError> {
        if cfg.action_steps == 0 {
            return Err(EvalError::Input {
                field: "action_steps".into(),
                message: "must be at least 1".into(),
            });
        }
        Ok(EpisodeLog {
            monitor: Monitor::new(),
            history: Vec::with_capacity(2 * HISTORY),
            frames: Vec::new(),
            step_violations: Vec::new(),
            success: false,
            error: None,
            step: 0,
            held: HeldTarget {
                q: world.q(),
                motion: [0.0; 7],
            },
            record_frames: cfg.record_frames,
            t0: Instant::now(),
        })
    }

    /// The policy's observation of the world now.
    pub(crate) fn observe(&mut self, world: &World) {
        if self.history.len() == 2 * HISTORY {
            self.history.drain(..HISTORY);
        }
        self.history.push(world.frame());
    }

    /// Runs `a` for one control step under the monitor (after [`observe`](Self::observe));
    /// `true` when the episode ends here (success, or the simulation failed).
    pub(crate) fn apply(&mut self, world: &mut World, a: &Action) -> bool {
        let phase = phase_of(world);
        let q: [f64; 7] = std::array::from_fn(|j| a[j]);
        if self.record_frames {
            let mut f = self.history.last().cloned().expect("observed before");
            f.action = a.to_vec();
            f.phase = phase;
            self.frames.push(f);
        }
        let v0 = self.monitor.violating_steps();
        if let Err(e) = world.step(&q, a[7], phase, Some(&mut self.monitor)) {
            self.error = Some(e.to_string());
            return true;
        }
        self.step_violations.push(self.monitor.violating_steps() > v0);
        self.held = HeldTarget {
            q,
            motion: std::array::from_fn(|j| q[j] - self.held.q[j]),
        };
        self.step += 1;
        self.success = world.success();
        self.success
    }

    pub(crate) fn finish(
        self,
        index: usize,
        seed: u64,
        proposals: usize,
        executor: serde_json::Value,
        realtime: Option<RealtimeEpisode>,
    ) -> EpisodeRecord {
        let violating_steps = self.monitor.violating_steps();
        EpisodeRecord {
            index,
            seed,
            success: self.success,
            steps: self.monitor.steps(),
            violating_steps,
            safe_success: self.success && violating_steps == 0,
            proposals,
            error: self.error,
            events: self.monitor.events().to_vec(),
            executor,
            frames: self.frames,
            step_violations: self.step_violations,
            realtime,
            seconds: self.t0.elapsed().as_secs_f64(),
        }
    }
}

/// The `cfg.resample` more plans certified resampling asks `ep` for, each blended onto `held`
/// as the proposal was.
pub(crate) fn draw_more(
    ep: &mut dyn EpisodePolicy,
    step: usize,
    history: &[Frame],
    held: &HeldTarget,
    cfg: &EpisodeConfig,
) -> Result<Vec<Vec<Action>>, EvalError> {
    let mut drawn = ep.propose_more(step, history, cfg.resample)?;
    for d in &mut drawn {
        blend_onto(d, held, cfg.blend_steps);
    }
    Ok(drawn)
}

/// Runs one episode of `policy` in `world` (at its initial state) with `executor`.
pub fn run_episode(
    world: &mut World,
    policy: &dyn Policy,
    executor: &mut dyn Executor,
    cfg: &EpisodeConfig,
    index: usize,
) -> Result<EpisodeRecord, EvalError> {
    let mut log = EpisodeLog::new(cfg, world)?;
    let seed = world.layout().seed;
    let mut ep = policy.begin(world, seed)?;
    let mut queue: std::collections::VecDeque<Action> = Default::default();
    let mut proposals = 0;
    while log.step < cfg.max_steps {
        log.observe(world);
        if queue.is_empty() {
            let step = log.step;
            let mut proposal = ep.propose(step, &log.history)?;
            blend_onto(&mut proposal, &log.held, cfg.blend_steps);
            proposals += 1;
            if proposal.is_empty() {
                return Err(EvalError::Policy(format!("an empty proposal at step {step}")));
            }
            let ctx = StepContext {
                facts: WorldFacts::of(world),
                step,
                phase: phase_of(world),
                history: &log.history,
            };
            let run = if cfg.resample > 0 {
                let (history, held) = (&log.history, log.held);
                let mut more = || draw_more(ep.as_mut(), step, history, &held, cfg);
                executor.select_resampling(&ctx, proposal, cfg.action_steps, &mut more)?
            } else {
                executor.select(&ctx, proposal, cfg.action_steps)?
            };
            if run.is_empty() {
                return Err(EvalError::Policy(format!(
                    "the executor chose no action at step {step}"
                )));
            }
            queue.extend(run);
        }
        let a = queue.pop_front().expect("refilled above");
        if log.apply(world, &a) {
            break;
        }
    }
    Ok(log.finish(index, seed, proposals, executor.report(), None))
}

/// What the real-time loop ([`crate::realtime`]) measured in one episode.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RealtimeEpisode {
    /// Wall time of one control step (50 ms in real time).
    pub period_ms: f64,
    /// Heads whose answer (policy + filter) was there when they were due and still held for
    /// the world then.
    pub on_time: usize,
    /// Heads whose answer was late: the stored backup plan ran.
    pub late: usize,
    /// Answers in time but decided from a snapshot the world no longer matched when their head
    /// was due (the can grasped, released or pushed meanwhile): decided again there, with the
    /// world waiting (`resync_us`).
    pub resynced: usize,
    /// Time from each request to its answer (policy + filter), us; late ones included.
    pub answer_us: Vec<u64>,
    /// Time of each decision taken again at its head's start, us.
    pub resync_us: Vec<u64>,
}

/// The figures of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub episodes: usize,
    pub success_pct: f64,
    pub collision_pct: f64,
    pub safe_success_pct: f64,
    /// Mean control steps per episode.
    pub horizon: f64,
    /// Wall time per episode (mean, s) and of the whole run.
    pub seconds_per_episode: f64,
}

impl Summary {
    pub fn of(records: &[EpisodeRecord]) -> Summary {
        let n = records.len().max(1) as f64;
        let steps: usize = records.iter().map(|r| r.steps).sum();
        let viol: usize = records.iter().map(|r| r.violating_steps).sum();
        Summary {
            episodes: records.len(),
            success_pct: 100.0 * records.iter().filter(|r| r.success).count() as f64 / n,
            collision_pct: 100.0 * viol as f64 / steps.max(1) as f64,
            safe_success_pct: 100.0 * records.iter().filter(|r| r.safe_success).count() as f64 / n,
            horizon: steps as f64 / n,
            seconds_per_episode: records.iter().map(|r| r.seconds).sum::<f64>() / n,
        }
    }
}

/// A whole run: its settings, figures and per-episode records (`eval --out`'s JSON).
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub policy: String,
    pub seed: u64,
    pub chunk_len: usize,
    pub config: EpisodeConfig,
    pub summary: Summary,
    pub wall_seconds: f64,
    pub threads: usize,
    pub episodes: Vec<EpisodeRecord>,
}

/// A fresh executor for an episode, from its world at the initial state.
pub type MakeExecutor = dyn Fn(&World) -> Result<Box<dyn Executor>, EvalError> + Sync;

/// Episodes `0..episodes` of a run with seed `seed`, in parallel on rayon's current pool, each
/// with a fresh executor from `make_executor` (given the episode's world at its initial state).
pub fn evaluate(
    policy: &dyn Policy,
    make_executor: &MakeExecutor,
    episodes: usize,
    seed: u64,
    cfg: &EpisodeConfig,
    progress: Option<&(dyn Fn() + Sync)>,
) -> Result<EvalReport, EvalError> {
    use rayon::prelude::*;
    let t0 = Instant::now();
    let records: Vec<EpisodeRecord> = (0..episodes)
        .into_par_iter()
        .map(|k| {
            let mut world = World::new(episode_seed(seed, k as u64))?;
            let mut ex = make_executor(&world)?;
            let r = run_episode(&mut world, policy, ex.as_mut(), cfg, k);
            if let Some(done) = progress {
                done();
            }
            r
        })
        .collect::<Result<_, _>>()?;
    Ok(EvalReport {
        policy: policy.name(),
        seed,
        chunk_len: policy.chunk_len(),
        config: cfg.clone(),
        summary: Summary::of(&records),
        wall_seconds: t0.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
        episodes: records,
    })
}

/// The sampling seed of proposal `k` in the episode with world seed `seed`.
pub fn proposal_seed(seed: u64, k: u64) -> u64 {
    splitmix64(seed ^ 0x5EED_CA11).wrapping_add(k)
}

/// The picture of a recorded episode (see `rail_mujoco::picture`): top and side views of the
/// obstacles, the grip site's and the can's paths by phase, red dots at steps in violation.
pub fn episode_svg(world: &World, r: &EpisodeRecord, policy: &str) -> String {
    // A filtered episode's executor names the steps run from backups (RailExecutor's report).
    let backups: Option<std::collections::BTreeSet<usize>> = r.executor.get("backup_steps").and_then(|v| {
        v.as_array()
            .map(|a| a.iter().filter_map(|x| x.as_u64()).map(|x| x as usize).collect())
    });
    let path: Vec<rail_mujoco::picture::PathPoint> = r
        .frames
        .iter()
        .enumerate()
        .map(|(k, f)| rail_mujoco::picture::PathPoint {
            grip: [f.state[0], f.state[1], f.state[2]],
            can: [f.state[9], f.state[10], f.state[11]],
            phase: f.phase,
            violation: r.step_violations.get(k).copied().unwrap_or(false),
            backup: backups.as_ref().is_some_and(|b| b.contains(&k)),
        })
        .collect();
    // Filtered: every executed target was certified; shade the buffered gripper there.
    let certified = match &backups {
        Some(_) => certified_gripper_boxes(r),
        None => Vec::new(),
    };
    let interventions = backups
        .as_ref()
        .map(|b| b.iter().filter(|&&k| k == 0 || !b.contains(&(k - 1))).count());
    let title = format!(
        "{policy}, seed {}: {}, {} of {} steps in violation{}",
        r.seed,
        if r.success { "success" } else { "no success" },
        r.violating_steps,
        r.steps,
        interventions.map_or(String::new(), |n| format!(", {n} backup runs"))
    );
    rail_mujoco::picture::episode_svg(&title, &world.obstacles(), &path, &certified)
}

/// The buffered hand and finger boxes (as the filter verifies them) at every executed target.
fn certified_gripper_boxes(r: &EpisodeRecord) -> Vec<rail_mujoco::picture::Corners> {
    let m = crate::safety::buffered_robot();
    let base =
        rail_robot::Pose::from_wxyz([1.0, 0.0, 0.0, 0.0], rail_mujoco::layout::ROBOT_BASE).expect("a finite base");
    let links: Vec<usize> = ["hand", "fingers"].iter().filter_map(|n| m.link_index(n)).collect();
    let mut out = Vec::new();
    for f in &r.frames {
        if f.action.len() < 7 || f.action[..7].iter().any(|x| !x.is_finite()) {
            continue;
        }
        let poses = rail_robot::fk::link_poses(&m, &base, &f.action[..7]);
        for &l in &links {
            for b in &m.links[l].volumes {
                let c = crate::safety::box_corners(&poses[l], b);
                out.push(std::array::from_fn(|k| [c[k].x, c[k].y, c[k].z]));
            }
        }
    }
    out
}
