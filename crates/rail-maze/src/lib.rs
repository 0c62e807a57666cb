//! # rail-maze
//!
//! PointMaze with the RAIL filter (what `rail maze eval` runs): the task's [`SafetyModel`]
//! built from `rail-plan`, the policies, and the evaluation loop of Alg. 1. The ground truth
//! that counts collisions is `rail-env`'s monitor, which shares no code with the filter.
//!
//! ```no_run
//! use rail_maze::{evaluate, EvalConfig, MazePolicy};
//! let layout = rail_env::MazeLayout::medium();
//! // The D4RL expert (noise 0.5) under the filter, 10 episodes from seed 1.
//! let report = evaluate("medium", &layout, &EvalConfig::new(MazePolicy::Expert, true, 1), 10, None)?;
//! assert_eq!(report.collision_rate, 0.0);
//! # Ok::<(), rail_maze::MazeError>(())
//! ```

pub mod label;
mod policies;
mod realtime;

pub use policies::policy_observation;
use policies::{BackupPolicy, ExpertPolicy, LearnedMazePolicy};
pub use realtime::{evaluate_realtime, RealtimeSummary};

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum MazeError {
    /// The filter found no certified backup plan at an episode's start state.
    #[error("episode {episode}: {source}")]
    FilterStart {
        episode: usize,
        source: rail_filter::FilterError,
    },
    /// A learned policy was asked for without its model.
    #[error("policy: a learned policy needs EvalConfig::model (a loaded checkpoint)")]
    MissingModel,
    #[error("time_scale: must be a finite number > 0, got {0}")]
    TimeScale(f64),
    /// T_a outside `1..=` the plans' length.
    #[error("action_steps: must be in 1..={max} (the policy's plan length), got {got}")]
    ActionSteps { got: usize, max: usize },
}

use rail_env::{
    summarize, EpisodeMetrics, MazeLayout, Monitor, PointMassParams, PointMaze, SafetySpec, Summary, WaypointExpert,
};
use rail_filter::{run_episode_resampling, Plant, Policy, RailFilter, Refusal, SafetyModel};
use rail_plan::point_mass::{
    Constraints, Objective, PlannerConfig, PointMass, PointMassPlanner, Wall, MODEL_TOLERANCE,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// Steps predicted per plan and executed per re-plan (the paper's maze: 32 and 16). The
/// executed steps, the head plan the filter certifies, are [`EvalConfig::action_steps`]; this
/// is their default.
pub const PREDICTION_HORIZON: usize = 32;
pub const ACTION_HORIZON: usize = 16;

/// The filter's model of the plant, taken from the environment's own parameters (one source
/// for the constants: the filter follows whatever ball the environment simulates).
pub fn filter_model(p: &PointMassParams) -> PointMass {
    PointMass {
        radius: p.radius,
        mass: p.mass,
        damping: p.damping,
        gear: p.gear,
        dt: p.dt,
        v_clip: p.v_clip,
    }
}

/// The maze's safety model: exact rollouts, continuous-time swept-ball checks, and the
/// point-mass backup planner.
pub struct MazeSafety {
    pub planner: PointMassPlanner,
    /// With a guide, backup plans follow the map's shortest path to the goal
    /// ([`Objective::Path`]) instead of tracking the policy's plan, so that the ball makes
    /// progress while the filter intervenes (issue 14). Which certified plan is chosen is the
    /// only difference: every backup is certified and ends at rest either way.
    pub guide: Option<PathGuide>,
}

/// The map and goal a path-following backup plan heads for.
#[derive(Clone, Debug)]
pub struct PathGuide {
    pub layout: MazeLayout,
    pub goal: (usize, usize),
}

impl PathGuide {
    /// The cell centres of the shortest path from the cell nearest `s` to the goal (the goal
    /// alone when it is out of reach).
    pub fn path(&self, s: &[f64; 4]) -> Vec<[f64; 2]> {
        let from = self.layout.nearest_free_cell([s[0], s[1]]);
        self.layout
            .shortest_path(from, self.goal)
            .unwrap_or_else(|| vec![self.goal])
            .into_iter()
            .map(|(i, j)| MazeLayout::cell_center(i, j))
            .collect()
    }
}

/// What the filter's backup plans aim for (`rail maze eval --backup`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BackupObjective {
    /// Stay close to the rest of the policy's plan (the paper's choice); it stalls where
    /// that plan runs into a wall.
    Track,
    /// Follow the map's shortest path to the goal ([`PathGuide`]).
    #[default]
    Path,
}

impl MazeSafety {
    /// For the ball of `params` in `layout` under the runtime specification `spec`.
    pub fn new(layout: &MazeLayout, params: &PointMassParams, spec: &SafetySpec) -> Self {
        let walls = layout
            .wall_boxes(spec.wall_margin)
            .into_iter()
            .map(|w| Wall { min: w.min, max: w.max })
            .collect();
        let constraints = Constraints {
            walls,
            speed_limit: spec.speed_limit,
        };
        MazeSafety {
            planner: PointMassPlanner::new(filter_model(params), PlannerConfig::default(), constraints),
            guide: None,
        }
    }

    /// The same model with backup plans that follow `guide`'s shortest path.
    pub fn with_guide(mut self, guide: PathGuide) -> Self {
        self.guide = Some(guide);
        self
    }
}

impl SafetyModel for MazeSafety {
    type State = [f64; 4];
    type Action = [f64; 2];

    fn predict(&self, s: &[f64; 4], actions: &[[f64; 2]]) -> Vec<[f64; 4]> {
        self.planner.pm.rollout(*s, actions)
    }

    fn verify_head(&self, s: &[f64; 4], head: &[[f64; 2]]) -> Result<(), Refusal> {
        if head.is_empty() {
            return Err(Refusal::invalid("empty head plan"));
        }
        if let Some(i) = head.iter().position(|a| !a.iter().all(|x| x.is_finite())) {
            return Err(Refusal::invalid(format!("action {i} is not finite")));
        }
        let c = &self.planner.constraints;
        let states = self.predict(s, head);
        let mut prev = *s;
        // Step by step, so that the refusal names the first step that may be unsafe.
        for (k, x) in states.iter().enumerate() {
            if !c.states_safe(&self.planner.pm, prev, std::slice::from_ref(x)) {
                let speed = x[2].hypot(x[3]);
                // Rounding rule 5: "not certainly within" (a NaN speed is over the limit).
                #[allow(clippy::neg_cmp_op_on_partial_ord)]
                return Err(match c.speed_limit {
                    Some(v) if !(speed <= v - MODEL_TOLERANCE) => {
                        Refusal::limit(k, format!("speed {speed:.3} m/s may exceed the limit {v} m/s"))
                    }
                    _ => Refusal::collision(k, "the ball's swept disc may touch a wall"),
                });
            }
            prev = *x;
        }
        Ok(())
    }

    fn backup(&mut self, s: &[f64; 4], reference: &[[f64; 2]]) -> Option<Vec<[f64; 2]>> {
        let obj = if let Some(g) = &self.guide {
            Objective::Path(g.path(s))
        } else if reference.is_empty() {
            Objective::Target([s[0], s[1]])
        } else {
            Objective::Track(self.predict(s, reference).iter().map(|x| [x[0], x[1]]).collect())
        };
        self.planner.plan(*s, &obj).map(|p| p.actions)
    }

    fn rest_action(&self, _s: &[f64; 4]) -> [f64; 2] {
        [0.0, 0.0]
    }

    fn is_stopped(&self, s: &[f64; 4]) -> bool {
        s[2].hypot(s[3]) < 1e-9
    }
}

/// Which policy proposes plans.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MazePolicy {
    /// The D4RL waypoint demonstrator with its action noise, its plan being its own
    /// open-loop rollout over the prediction horizon.
    Expert,
    /// The backup planner alone (the paper's model-based baseline): it tracks the
    /// noise-free demonstrator's plan (the map's shortest path) within its safe family.
    Backup,
    /// A trained policy ([`EvalConfig::model`]: Diffusion Policy, guided diffusion or ACT,
    /// `kind` as in its checkpoint): its plan is one predicted chunk from the last
    /// `n_obs_steps` goal-conditioned observations.
    Learned { kind: &'static str },
}

impl MazePolicy {
    /// The name a report prints: `expert`, `backup`, or the learned policy's kind.
    pub fn name(&self) -> &'static str {
        match self {
            MazePolicy::Expert => "expert",
            MazePolicy::Backup => "backup",
            MazePolicy::Learned { kind } => kind,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct EpisodeRecord {
    pub episode: usize,
    pub success: bool,
    pub steps: usize,
    pub unsafe_steps: usize,
    /// Transitions in violation of the RAIL paper's specification ([`rail_env::paper_safety_spec`]:
    /// wall contact or the 5 m/s speed limit), judged by a second monitor beside the run's.
    pub paper_unsafe_steps: usize,
    /// Of `unsafe_steps` and `paper_unsafe_steps`, the transitions that break the speed limit
    /// only (the others touch a wall, inflated by the specification's margin).
    pub unsafe_speed_steps: usize,
    pub paper_unsafe_speed_steps: usize,
    pub interventions: usize,
    pub replans: usize,
    /// Plans drawn by certified resampling, and re-plans in which one of them ran.
    pub resampled_plans: usize,
    pub resamples_accepted: usize,
    /// The ball started within the success radius of the goal (a success at step 0).
    pub started_inside: bool,
}

/// Does the episode of `env` (just reset) start within its success radius?
fn starts_inside(env: &PointMaze) -> bool {
    let (s, g) = (env.state(), env.goal());
    (s[0] - g[0]).hypot(s[1] - g[1]) < env.success_radius()
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub maze: String,
    pub config: EvalConfig,
    pub success_rate: f64,
    /// Percent of transitions in violation of the run's specification (`config.spec`).
    pub collision_rate: f64,
    pub safe_success_rate: f64,
    /// The same two rates under the RAIL paper's specification for its Tables I-II
    /// ([`rail_env::paper_safety_spec`]: wall contact + the 5 m/s speed limit, no margin), so a
    /// report holds the paper's Col beside the (default: stricter) run's.
    pub paper_spec: SafetySpec,
    pub paper_collision_rate: f64,
    pub paper_safe_success_rate: f64,
    /// The part of `collision_rate` and `paper_collision_rate` from transitions that break the
    /// speed limit only (percent of all transitions); the rest is wall contact.
    pub collision_speed_rate: f64,
    pub paper_collision_speed_rate: f64,
    pub mean_horizon: f64,
    pub interventions: usize,
    /// Mean interventions per episode.
    pub interventions_per_episode: f64,
    /// Episodes that started within the success radius (successes at step 0).
    pub episodes_started_inside: usize,
    /// Positions where the filter intervened (for the heatmap).
    pub intervened_at: Vec<[f64; 2]>,
    pub replans: usize,
    /// Median time of one filter step (head verification + backup plan), microseconds.
    pub filter_step_us_median: Option<f64>,
    /// Plans drawn by certified resampling, re-plans in which one ran, and the median time
    /// the policy took to draw them (microseconds, per re-plan that resampled).
    pub resampled_plans: usize,
    pub resamples_accepted: usize,
    pub resample_us_median: Option<f64>,
    pub episodes: Vec<EpisodeRecord>,
}

/// How an evaluation runs.
#[derive(Clone, Debug, Serialize)]
pub struct EvalConfig {
    pub policy: MazePolicy,
    /// Run the RAIL filter.
    pub filter: bool,
    /// The expert's Gaussian action noise.
    pub noise: f64,
    pub seed: u64,
    /// Step limit (None: the maze's default).
    pub max_steps: Option<usize>,
    /// Success when within this distance of the goal (m).
    pub success_radius: f64,
    /// The runtime safety specification.
    pub spec: SafetySpec,
    /// The learned policy for [`MazePolicy::Learned`].
    #[serde(skip)]
    pub model: Option<std::sync::Arc<dyn rail_policy::ChunkPolicy>>,
    /// Certified resampling: when the filter refuses a plan, draw up to this many more from
    /// the policy and run the first that certifies before the backup (0: the paper's RAIL).
    pub resample: usize,
    /// Whether the walls stop the ball ([`rail_env::Walls::Stop`], as in D4RL's MuJoCo maze) or
    /// only count as contact. The filter's model is the free point-mass step either way: a
    /// certified motion keeps clear of the walls, where the two agree exactly.
    pub walls: rail_env::Walls,
    /// What the filter's backup plans aim for.
    pub backup: BackupObjective,
    /// Actions executed per re-plan (T_a): the head plan the filter certifies, 1..=the plan's
    /// length ([`ACTION_HORIZON`] by default; a learned policy's own `n_action_steps` is what
    /// `rail maze eval` passes).
    pub action_steps: usize,
}

impl EvalConfig {
    /// The expert (noise 0.5, as in D4RL) under the default runtime specification.
    pub fn new(policy: MazePolicy, filter: bool, seed: u64) -> Self {
        EvalConfig {
            policy,
            filter,
            noise: 0.5,
            seed,
            max_steps: None,
            success_radius: 0.2,
            spec: rail_env::default_safety_spec(),
            model: None,
            resample: 0,
            walls: rail_env::Walls::Stop,
            backup: BackupObjective::Path,
            action_steps: ACTION_HORIZON,
        }
    }
}

/// What one re-plan looked like, for the figures.
#[derive(Clone, Debug, Serialize)]
pub struct ReplanTrace {
    /// State at the re-plan.
    pub state: [f64; 4],
    /// Predicted positions of the policy's whole proposed plan.
    pub proposed: Vec<[f64; 2]>,
    /// The head plan's swept positions (start and each step), as verified.
    pub head: Vec<[f64; 2]>,
    /// Whether the head was executed (false: the filter intervened).
    pub head_executed: bool,
    /// Positions of the certified backup plan held after this re-plan.
    pub backup: Vec<[f64; 2]>,
}

/// Everything needed to draw an episode (paper Fig. 4, left).
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeTrace {
    pub goal: [f64; 2],
    /// Executed positions, one per step, starting at the reset state.
    pub path: Vec<[f64; 2]>,
    /// Positions where the monitor found the specification broken.
    pub unsafe_at: Vec<[f64; 2]>,
    pub replans: Vec<ReplanTrace>,
    pub ball_radius: f64,
}

fn positions(s: [f64; 4], states: &[[f64; 4]]) -> Vec<[f64; 2]> {
    std::iter::once([s[0], s[1]])
        .chain(states.iter().map(|x| [x[0], x[1]]))
        .collect()
}

/// An episode's world, ground truth, filter and policy, from its seed.
struct Setup {
    env: PointMaze,
    monitor: Monitor,
    paper_monitor: Monitor,
    pm: PointMass,
    rail: Option<RailFilter<MazeSafety>>,
    policy: Box<dyn Policy<[f64; 4], Action = [f64; 2]> + Send>,
}

fn setup(layout: &MazeLayout, cfg: &EvalConfig, index: usize) -> Result<Setup, MazeError> {
    let EvalConfig {
        policy,
        filter,
        noise,
        seed,
        max_steps,
        success_radius,
        ref spec,
        ref model,
        ..
    } = *cfg;
    // The head is the plan's first T_a actions: the expert's and the learned plans must hold
    // them (the backup policy pads its plan at rest).
    let plan_len = match (policy, model) {
        (MazePolicy::Learned { .. }, Some(m)) => m.chunk_len(),
        _ => PREDICTION_HORIZON,
    };
    if cfg.action_steps == 0 || cfg.action_steps > plan_len {
        return Err(MazeError::ActionSteps {
            got: cfg.action_steps,
            max: plan_len,
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ index as u64);
    let mut env = PointMaze::new(layout.clone(), max_steps, success_radius).with_walls(cfg.walls);
    env.reset(&mut rng);
    let monitor = Monitor::new(layout, env.params(), spec);
    let paper_monitor = Monitor::new(layout, env.params(), &rail_env::paper_safety_spec());
    let goal = layout.goal_cell().expect("layout has a goal");
    let pm = filter_model(env.params());
    // Every start cell is at rest and clear of the walls, so braking at once is certified
    // there; with a specification under which it is not, the episode cannot be filtered.
    let rail = match filter {
        true => Some(
            RailFilter::new(
                match cfg.backup {
                    BackupObjective::Track => MazeSafety::new(layout, env.params(), spec),
                    BackupObjective::Path => MazeSafety::new(layout, env.params(), spec).with_guide(PathGuide {
                        layout: layout.clone(),
                        goal,
                    }),
                },
                cfg.action_steps,
                &env.state(),
            )
            .map_err(|source| MazeError::FilterStart { episode: index, source })?,
        ),
        false => None,
    };
    // The policy takes over the episode's random stream after the reset.
    let policy: Box<dyn Policy<[f64; 4], Action = [f64; 2]> + Send> = match policy {
        MazePolicy::Expert => Box::new(ExpertPolicy {
            expert: WaypointExpert::new(layout, goal, noise),
            pm,
            rng,
        }),
        MazePolicy::Backup => Box::new(BackupPolicy {
            model: MazeSafety::new(layout, env.params(), spec),
            guide: PathGuide {
                layout: layout.clone(),
                goal,
            },
            plan: Vec::new(),
            head: cfg.action_steps,
        }),
        MazePolicy::Learned { .. } => {
            let model = model.clone().ok_or(MazeError::MissingModel)?;
            Box::new(LearnedMazePolicy {
                model,
                goal: env.goal(),
                history: Vec::new(),
                noise_seed: seed.wrapping_mul(0x9E37_79B9).wrapping_add((index as u64) << 20),
            })
        }
    };
    Ok(Setup {
        env,
        monitor,
        paper_monitor,
        pm,
        rail,
        policy,
    })
}

/// What one episode gives: its record, the filter step times (us), where the filter
/// intervened, and the times the policy took to draw resampled plans (us).
type EpisodeOut = (EpisodeRecord, Vec<f64>, Vec<[f64; 2]>, Vec<f64>);

/// One episode of Alg. 1; returns its metrics, the filter step times, and where the filter
/// intervened. With `trace`, records the episode for the figures.
#[allow(clippy::too_many_arguments)]
fn episode(
    layout: &MazeLayout,
    cfg: &EvalConfig,
    index: usize,
    mut trace: Option<&mut EpisodeTrace>,
) -> Result<EpisodeOut, MazeError> {
    let resample = cfg.resample;
    let Setup {
        env,
        monitor,
        paper_monitor,
        pm,
        mut rail,
        mut policy,
    } = setup(layout, cfg, index)?;
    let started_inside = starts_inside(&env);
    if let Some(t) = trace.as_deref_mut() {
        let s = env.state();
        t.goal = env.goal();
        t.path = vec![[s[0], s[1]]];
        t.ball_radius = pm.radius;
    }
    let (mut times, mut intervened_at) = (Vec::new(), Vec::new());
    let mut replans = 0;
    let mut plant = MazePlant {
        env,
        monitor,
        metrics: EpisodeMetrics::default(),
        paper_monitor,
        paper_unsafe_steps: 0,
        speed_steps: [0, 0],
        trace,
    };
    let (mut resample_us, mut resamples_accepted) = (Vec::new(), 0);
    run_episode_resampling(
        &mut plant,
        &mut *policy,
        rail.as_mut(),
        cfg.action_steps,
        resample,
        |plant, r| {
            replans += 1;
            if let Some(dt) = r.resample_time {
                resample_us.push(dt.as_secs_f64() * 1e6);
            }
            resamples_accepted += usize::from(r.record.is_some_and(|x| x.accepted.is_some_and(|k| k > 0)));
            let s = *r.state;
            if let Some(dt) = r.filter_time {
                times.push(dt.as_secs_f64() * 1e6);
            }
            if r.record.is_some_and(|x| x.intervened.is_some()) {
                intervened_at.push([s[0], s[1]]);
            }
            if let Some(t) = plant.trace.as_deref_mut() {
                let (plan, head_executed) = (r.plan, r.head_executed());
                let backup = match r.record {
                    Some(_) => {
                        let end = if head_executed {
                            pm.rollout(s, &plan[..cfg.action_steps.min(plan.len())])
                                .last()
                                .copied()
                                .unwrap_or(s)
                        } else {
                            pm.rollout(s, r.actions).last().copied().unwrap_or(s)
                        };
                        positions(end, &pm.rollout(end, r.backup_left))
                    }
                    None => Vec::new(),
                };
                t.replans.push(ReplanTrace {
                    state: s,
                    proposed: positions(s, &pm.rollout(s, plan)),
                    head: positions(s, &pm.rollout(s, &plan[..cfg.action_steps.min(plan.len())])),
                    head_executed,
                    backup,
                });
            }
        },
    );
    let (metrics, paper_unsafe_steps, [unsafe_speed_steps, paper_unsafe_speed_steps]) =
        (plant.metrics, plant.paper_unsafe_steps, plant.speed_steps);
    let interventions = rail.as_ref().map_or(0, |f| f.telemetry().interventions());
    Ok((
        EpisodeRecord {
            episode: index,
            success: metrics.success,
            steps: metrics.steps,
            unsafe_steps: metrics.unsafe_steps,
            paper_unsafe_steps,
            unsafe_speed_steps,
            paper_unsafe_speed_steps,
            interventions,
            replans,
            resampled_plans: rail.as_ref().map_or(0, |f| f.telemetry().resampled_plans),
            resamples_accepted,
            started_inside,
        },
        times,
        intervened_at,
        resample_us,
    ))
}

/// The simulated ball with its ground-truth monitor (rail-env's, independent of the filter)
/// and what the episode records at each control step.
struct MazePlant<'t> {
    env: PointMaze,
    monitor: Monitor,
    metrics: EpisodeMetrics,
    /// The paper's specification, judged beside the run's.
    paper_monitor: Monitor,
    paper_unsafe_steps: usize,
    /// Transitions breaking only the speed limit, under the run's and the paper's specification.
    speed_steps: [usize; 2],
    trace: Option<&'t mut EpisodeTrace>,
}

impl Plant for MazePlant<'_> {
    type State = [f64; 4];
    type Action = [f64; 2];

    fn state(&self) -> [f64; 4] {
        self.env.state()
    }

    fn apply(&mut self, u: &[f64; 2]) -> bool {
        let out = self.env.step(*u);
        let x = self.env.state();
        let (run, paper) = (self.monitor.violates(x), self.paper_monitor.violates(x));
        let bad = run.is_some();
        self.metrics.record(bad);
        self.paper_unsafe_steps += usize::from(paper.is_some());
        for (n, v) in self.speed_steps.iter_mut().zip([run, paper]) {
            *n += usize::from(v == Some(rail_env::Violation::Speed));
        }
        if let Some(t) = self.trace.as_deref_mut() {
            t.path.push([x[0], x[1]]);
            if bad {
                t.unsafe_at.push([x[0], x[1]]);
            }
        }
        if out.done {
            self.metrics.success = out.success;
        }
        out.done
    }
}

/// Record episode `index` for the figures.
pub fn trace_episode(
    layout: &MazeLayout,
    cfg: &EvalConfig,
    index: usize,
) -> Result<(EpisodeRecord, EpisodeTrace), MazeError> {
    let mut t = EpisodeTrace {
        goal: [0.0; 2],
        path: Vec::new(),
        unsafe_at: Vec::new(),
        replans: Vec::new(),
        ball_radius: 0.0,
    };
    let (r, _, _, _) = episode(layout, cfg, index, Some(&mut t))?;
    Ok((r, t))
}

/// Evaluate `episodes` episodes (in parallel; the result does not depend on the thread count).
pub fn evaluate(
    maze: &str,
    layout: &MazeLayout,
    cfg: &EvalConfig,
    episodes: usize,
    progress: Option<&(dyn Fn() + Sync)>,
) -> Result<EvalReport, MazeError> {
    let rows: Vec<EpisodeOut> = (0..episodes)
        .into_par_iter()
        .map(|i| {
            let r = episode(layout, cfg, i, None);
            if let Some(tick) = progress {
                tick();
            }
            r
        })
        .collect::<Result<_, _>>()?;
    Ok(report(maze, cfg, rows))
}

/// `count`'s transitions in percent of all transitions of `rows` (as the collision rate).
fn percent_of_steps(rows: &[EpisodeOut], count: impl Fn(&EpisodeRecord) -> usize) -> f64 {
    let steps: usize = rows.iter().map(|(r, _, _, _)| r.steps).sum();
    let n: usize = rows.iter().map(|(r, _, _, _)| count(r)).sum();
    100.0 * n as f64 / steps.max(1) as f64
}

/// The report over episodes' outputs.
fn report(maze: &str, cfg: &EvalConfig, rows: Vec<EpisodeOut>) -> EvalReport {
    let metrics: Vec<EpisodeMetrics> = rows
        .iter()
        .map(|(r, _, _, _)| EpisodeMetrics {
            success: r.success,
            steps: r.steps,
            unsafe_steps: r.unsafe_steps,
            first_unsafe: None,
        })
        .collect();
    let Summary {
        success_rate,
        collision_rate,
        safe_success_rate,
        mean_horizon,
        ..
    } = summarize(&metrics);
    let paper_metrics: Vec<EpisodeMetrics> = rows
        .iter()
        .map(|(r, _, _, _)| EpisodeMetrics {
            success: r.success,
            steps: r.steps,
            unsafe_steps: r.paper_unsafe_steps,
            first_unsafe: None,
        })
        .collect();
    let paper = summarize(&paper_metrics);
    let mut times: Vec<f64> = rows.iter().flat_map(|(_, t, _, _)| t.iter().copied()).collect();
    let mut rtimes: Vec<f64> = rows.iter().flat_map(|(_, _, _, t)| t.iter().copied()).collect();
    rtimes.sort_by(f64::total_cmp);
    let intervened_at = rows.iter().flat_map(|(_, _, p, _)| p.iter().copied()).collect();
    times.sort_by(f64::total_cmp);
    EvalReport {
        maze: maze.to_string(),
        config: cfg.clone(),
        success_rate,
        collision_rate,
        safe_success_rate,
        paper_spec: rail_env::paper_safety_spec(),
        paper_collision_rate: paper.collision_rate,
        paper_safe_success_rate: paper.safe_success_rate,
        collision_speed_rate: percent_of_steps(&rows, |r| r.unsafe_speed_steps),
        paper_collision_speed_rate: percent_of_steps(&rows, |r| r.paper_unsafe_speed_steps),
        mean_horizon,
        interventions: rows.iter().map(|(r, _, _, _)| r.interventions).sum(),
        interventions_per_episode: rows.iter().map(|(r, _, _, _)| r.interventions).sum::<usize>() as f64
            / rows.len().max(1) as f64,
        episodes_started_inside: rows.iter().filter(|(r, _, _, _)| r.started_inside).count(),
        intervened_at,
        replans: rows.iter().map(|(r, _, _, _)| r.replans).sum(),
        resampled_plans: rows.iter().map(|(r, _, _, _)| r.resampled_plans).sum(),
        resamples_accepted: rows.iter().map(|(r, _, _, _)| r.resamples_accepted).sum(),
        resample_us_median: (!rtimes.is_empty()).then(|| rtimes[rtimes.len() / 2]),
        filter_step_us_median: (!times.is_empty()).then(|| times[times.len() / 2]),
        episodes: rows.into_iter().map(|(r, _, _, _)| r).collect(),
    }
}
