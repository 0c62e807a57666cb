//! The kinematic arm task: the Panda reaching a random goal configuration among random
//! boxes placed near its straight-line path, executed exactly along the actions (constant
//! acceleration between knots: perfect tracking within the acceleration bound), judged by
//! the [`Monitor`]. Policies: a straight-line joint-space planner that ignores the boxes
//! (the stand-in for an unsafe imitation-learning policy) and the ARMTD backup planner
//! alone. Metrics as in the paper. Deterministic per seed; episodes run in parallel and the
//! result does not depend on the thread count (timings aside).

use crate::model::{ArmAction, ArmModel, ArmState};
use crate::monitor::Monitor;
use nalgebra::{Matrix3, Vector3};
use rail_audit::{random_obstacles_near, Obb, Trajectory};
use rail_filter::{Plant, Policy, RailFilter, RealtimeStats};
use rail_plan::arm::{ArmPlanner, ArmPlannerConfig, ArmTarget};
use rail_robot::{panda, Pose, Scene};
use rail_sets::OrientedBox;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmPolicyKind {
    /// Straight line in joint space to the goal, ignoring the boxes.
    Straight,
    /// The ARMTD backup planner alone, towards the goal.
    Backup,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterKind {
    None,
    Rail,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ArmTaskConfig {
    pub n_boxes: usize,
    /// Knot spacing of every plan (s).
    pub dt: f64,
    /// Executed steps per re-plan (T_a).
    pub action_horizon: usize,
    /// Planned steps of the policy (T_p).
    pub plan_horizon: usize,
    pub max_steps: usize,
    /// Success: every joint within this of the goal (rad).
    pub success_tol: f64,
    /// Straight-line policy: fraction of the velocity and acceleration limits it uses.
    pub speed_fraction: f64,
    pub accel_fraction: f64,
    /// Monitor samples per second.
    pub samples_per_second: f64,
    /// Start and goal are at least this clear of every box (m).
    pub clearance: f64,
    /// Where the backup planner centres K (see `ArmPlannerConfig::k_centres`); empty: the
    /// fastest stop only, no NLP.
    pub k_centres: Vec<f64>,
}

impl Default for ArmTaskConfig {
    fn default() -> Self {
        ArmTaskConfig {
            n_boxes: 10,
            dt: 0.05,
            action_horizon: 16,
            plan_horizon: 32,
            max_steps: 400,
            success_tol: 0.05,
            speed_fraction: 0.6,
            accel_fraction: 0.5,
            samples_per_second: 2000.0,
            clearance: 0.06,
            k_centres: ArmPlannerConfig::default().k_centres,
        }
    }
}

/// One scene: start (at rest), goal, boxes (as the monitor's boxes and as the verifier's).
#[derive(Clone, Debug)]
pub struct TaskScene {
    pub start: Vec<f64>,
    pub goal: Vec<f64>,
    pub boxes: Vec<Obb>,
}

impl TaskScene {
    /// Scene `index` of `seed`, independent of the order scenes are drawn in. Boxes are
    /// drawn near the arm along the straight line from start to goal (rail-audit's
    /// generator); start and goal are kept clear of them.
    pub fn generate(seed: u64, index: u64, cfg: &ArmTaskConfig) -> TaskScene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ index.wrapping_add(1));
        let m = panda();
        let lim = &m.limits;
        let draw = |rng: &mut ChaCha8Rng| -> Vec<f64> {
            (0..7)
                .map(|j| {
                    let w = lim.q_max[j] - lim.q_min[j];
                    lim.q_min[j] + 0.15 * w + rng.gen::<f64>() * 0.7 * w
                })
                .collect()
        };
        loop {
            let start = draw(&mut rng);
            let goal = draw(&mut rng);
            // The straight line, as a rail-audit trajectory lasting 1 s.
            let line = Trajectory {
                q0: std::array::from_fn(|j| start[j]),
                qd0: std::array::from_fn(|j| goal[j] - start[j]),
                segments: vec![([0.0; 7], 1.0)],
            };
            let probe = Monitor::panda(Vec::new(), cfg.samples_per_second);
            let mut boxes = Vec::with_capacity(cfg.n_boxes);
            let mut tries = 0;
            while boxes.len() < cfg.n_boxes && tries < 50 * cfg.n_boxes {
                tries += 1;
                let b = random_obstacles_near(&mut rng, &line, 1, probe.base_pos, probe.base_wxyz)[0];
                let one = Monitor::panda(vec![b], cfg.samples_per_second);
                if !one.config_touches(&start, cfg.clearance) && !one.config_touches(&goal, cfg.clearance) {
                    boxes.push(b);
                }
            }
            if boxes.len() == cfg.n_boxes {
                return TaskScene { start, goal, boxes };
            }
        }
    }

    pub fn verifier_scene(&self) -> Scene {
        Scene {
            robot: panda(),
            base: Pose::identity(),
            obstacles: self.boxes.iter().map(obb_to_box).collect(),
        }
    }
}

/// rail-audit's box as the verifier's (the only place the two meet).
pub fn obb_to_box(o: &Obb) -> OrientedBox {
    let r = Matrix3::from_columns(&o.axes.map(Vector3::from));
    OrientedBox::from_rotation_matrix(Vector3::from(o.center), Vector3::from(o.half), r)
        .expect("rail-audit boxes are orthonormal with half extents >= 0")
}

/// Straight line in joint space to the goal: every joint's velocity is capped in proportion
/// to its remaining distance (so the joints arrive together), accelerations within a
/// fraction of the bound, constant per step (the knots are exactly trackable).
pub struct StraightPolicy {
    pub goal: Vec<f64>,
    pub dt: f64,
    pub horizon: usize,
    pub vmax: Vec<f64>,
    pub amax: Vec<f64>,
}

impl StraightPolicy {
    pub fn rollout(&self, s: &ArmState) -> Vec<ArmAction> {
        let n = s.q.len();
        let (mut q, mut v) = (s.q.clone(), s.qd.clone());
        let mut out = Vec::with_capacity(self.horizon);
        let dt = self.dt;
        for _ in 0..self.horizon {
            let e: Vec<f64> = (0..n).map(|j| self.goal[j] - q[j]).collect();
            let t_go = (0..n).map(|j| e[j].abs() / self.vmax[j]).fold(1e-9, f64::max);
            for j in 0..n {
                let cap = (e[j].abs() / t_go).min(self.vmax[j]);
                // Speed from which the joint can still stop at the goal at half the bound.
                let v_des = e[j].signum() * cap.min((self.amax[j] * e[j].abs()).sqrt());
                let acc = ((v_des - v[j]) / dt).clamp(-self.amax[j], self.amax[j]);
                q[j] += v[j] * dt + 0.5 * acc * dt * dt;
                v[j] += acc * dt;
            }
            out.push(ArmState {
                q: q.clone(),
                qd: v.clone(),
            });
        }
        out
    }
}

impl Policy<ArmState> for StraightPolicy {
    type Action = ArmAction;
    fn propose(&mut self, s: &ArmState) -> Vec<ArmAction> {
        self.rollout(s)
    }
}

/// The backup planner alone: its certified plan towards the goal (rest when it finds none).
pub struct BackupPolicy {
    pub model: ArmModel,
    pub horizon: usize,
}

impl Policy<ArmState> for BackupPolicy {
    type Action = ArmAction;
    fn propose(&mut self, s: &ArmState) -> Vec<ArmAction> {
        let goal = self.model.goal.clone().expect("the backup policy has a goal");
        let mut plan = self.model.plan_towards(s, &ArmTarget::Goal(goal)).unwrap_or_default();
        let last = plan.last().cloned().unwrap_or(ArmState {
            q: s.q.clone(),
            qd: vec![0.0; s.q.len()],
        });
        plan.resize(
            self.horizon,
            ArmState {
                q: last.q,
                qd: vec![0.0; s.q.len()],
            },
        );
        plan
    }
}

/// One episode's record.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeRecord {
    pub scene: u64,
    pub success: bool,
    pub steps: usize,
    /// Control steps in violation (monitor).
    pub violations: usize,
    pub interventions: usize,
    pub replans: usize,
    /// Actions whose knot is not the end of the constant-acceleration step to it (perfect
    /// tracking would leave the certified knots): must be 0 for the task's policies.
    pub untrackable: usize,
    /// Filter step times (us): head verification + backup plan, per re-plan.
    #[serde(skip)]
    pub filter_us: Vec<u64>,
    /// Planner calls and how many returned the NLP's plan (not braking).
    pub planner_calls: usize,
    pub planner_nlp_plans: usize,
    #[serde(skip)]
    pub planner_us: Vec<u64>,
}

fn planner_config(cfg: &ArmTaskConfig) -> ArmPlannerConfig {
    ArmPlannerConfig {
        dt: cfg.dt,
        plan_steps: cfg.action_horizon,
        k_centres: cfg.k_centres.clone(),
        ..ArmPlannerConfig::default()
    }
}

/// The Panda executed exactly along its knots (perfect tracking: constant acceleration to
/// each action's velocity), judged by the task's monitor (rail-audit, dense in time).
struct KinematicArm<'a> {
    s: ArmState,
    goal: &'a [f64],
    monitor: &'a Monitor,
    cfg: &'a ArmTaskConfig,
    rec: &'a mut EpisodeRecord,
}

impl Plant for KinematicArm<'_> {
    type State = ArmState;
    type Action = ArmAction;

    fn state(&self) -> ArmState {
        self.s.clone()
    }

    fn apply(&mut self, act: &ArmAction) -> bool {
        let (s, dt) = (&self.s, self.cfg.dt);
        let acc: Vec<f64> = (0..7).map(|j| (act.qd[j] - s.qd[j]) / dt).collect();
        if self.monitor.step_violates(&s.q, &s.qd, &acc, dt) {
            self.rec.violations += 1;
        }
        let q: Vec<f64> = (0..7).map(|j| s.q[j] + s.qd[j] * dt + 0.5 * acc[j] * dt * dt).collect();
        if !(0..7).all(|j| (q[j] - act.q[j]).abs() <= 1e-9 * (1.0 + q[j].abs())) {
            self.rec.untrackable += 1;
        }
        self.s = ArmState { q, qd: act.qd.clone() };
        self.rec.steps += 1;
        let tol = self.cfg.success_tol;
        if (0..7).all(|j| (self.s.q[j] - self.goal[j]).abs() <= tol) {
            self.rec.success = true;
            return true;
        }
        self.rec.steps >= self.cfg.max_steps
    }
}

/// Run scene `index` of `seed` with `policy` under `filter`.
pub fn run_episode(
    seed: u64,
    index: u64,
    policy: ArmPolicyKind,
    filter: FilterKind,
    cfg: &ArmTaskConfig,
) -> Result<EpisodeRecord, ArmTaskError> {
    episode(seed, index, policy, filter, cfg, None).map(|(r, _)| r)
}

/// Scene `index` of `seed` under the RAIL filter running on its own thread, the arm paced in
/// real time sped up `time_scale` times (one action per `dt / time_scale` seconds; paper Sec.
/// VII): a filter answer that is late lets the backup plan continue. `filter_us` holds the
/// latency of each answer (policy + filter).
pub fn run_episode_realtime(
    seed: u64,
    index: u64,
    policy: ArmPolicyKind,
    cfg: &ArmTaskConfig,
    time_scale: f64,
) -> Result<(EpisodeRecord, RealtimeStats), ArmTaskError> {
    if !(time_scale.is_finite() && time_scale > 0.0) {
        return Err(ArmTaskError::TimeScale(time_scale));
    }
    let (r, st) = episode(seed, index, policy, FilterKind::Rail, cfg, Some(time_scale))?;
    Ok((r, st.unwrap_or_default()))
}

fn episode(
    seed: u64,
    index: u64,
    policy: ArmPolicyKind,
    filter: FilterKind,
    cfg: &ArmTaskConfig,
    realtime: Option<f64>,
) -> Result<(EpisodeRecord, Option<RealtimeStats>), ArmTaskError> {
    let scene = TaskScene::generate(seed, index, cfg);
    let monitor = Monitor::panda(scene.boxes.clone(), cfg.samples_per_second);
    let vscene = scene.verifier_scene();
    let new_model = || {
        let planner = ArmPlanner::new(vscene.clone(), planner_config(cfg)).expect("the task's planner config is valid");
        ArmModel::new(planner, Some(scene.goal.clone()))
    };
    let robot = panda();
    let a = robot.limits.qdd_max.clone().expect("the Panda has acceleration limits");
    let (mut straight, mut alone) = (None, None);
    if realtime.is_some() && filter != FilterKind::Rail {
        return Err(ArmTaskError::RealtimeNeedsFilter);
    }
    match policy {
        ArmPolicyKind::Straight => {
            straight = Some(StraightPolicy {
                goal: scene.goal.clone(),
                dt: cfg.dt,
                horizon: cfg.plan_horizon,
                vmax: robot.limits.qd_max.iter().map(|v| v * cfg.speed_fraction).collect(),
                amax: a.iter().map(|x| x * cfg.accel_fraction).collect(),
            })
        }
        ArmPolicyKind::Backup => {
            alone = Some(BackupPolicy {
                model: new_model(),
                horizon: cfg.plan_horizon,
            })
        }
    }
    let mut pol = match (straight, alone) {
        (Some(p), _) => ArmPolicy::Straight(p),
        (None, Some(p)) => ArmPolicy::Backup(Box::new(p)),
        (None, None) => unreachable!("one policy is set above"),
    };
    let s = ArmState {
        q: scene.start.clone(),
        qd: vec![0.0; 7],
    };
    let mut filt = match filter {
        FilterKind::Rail => Some(
            RailFilter::new(new_model(), cfg.action_horizon, &s)
                .map_err(|source| ArmTaskError::FilterStart { scene: index, source })?,
        ),
        FilterKind::None => None,
    };
    let mut rec = EpisodeRecord {
        scene: index,
        success: false,
        steps: 0,
        violations: 0,
        interventions: 0,
        replans: 0,
        untrackable: 0,
        filter_us: Vec::new(),
        planner_calls: 0,
        planner_nlp_plans: 0,
        planner_us: Vec::new(),
    };
    let mut stats = None;
    if cfg.max_steps > 0 {
        let mut plant = KinematicArm {
            s,
            goal: &scene.goal,
            monitor: &monitor,
            cfg,
            rec: &mut rec,
        };
        match (realtime, filt.take()) {
            (Some(scale), Some(f)) => {
                let period = std::time::Duration::from_secs_f64(cfg.dt / scale);
                let (_, st, p, f) = rail_filter::run_episode_realtime(&mut plant, pol, f, period, |plant, _| {
                    plant.rec.replans += 1;
                });
                plant.rec.filter_us = st.latency.iter().map(|t| t.as_micros() as u64).collect();
                (pol, filt, stats) = (p, Some(f), Some(st));
            }
            (_, mut f) => {
                rail_filter::run_episode(&mut plant, &mut pol, f.as_mut(), cfg.action_horizon, |plant, r| {
                    if let Some(t) = r.filter_time {
                        plant.rec.filter_us.push(t.as_micros() as u64);
                    }
                    plant.rec.replans += 1;
                });
                filt = f;
            }
        }
    }
    let mut telemetry = Vec::new();
    if let Some(f) = &filt {
        rec.interventions = f.telemetry().interventions();
        telemetry.push(&f.model.telemetry);
    }
    if let ArmPolicy::Backup(b) = &pol {
        telemetry.push(&b.model.telemetry);
    }
    for t in telemetry {
        rec.planner_calls += t.calls;
        rec.planner_nlp_plans += t.nlp_plans;
        rec.planner_us.extend(&t.plan_us);
    }
    Ok((rec, stats))
}

/// The task's two policies as one type (the real-time loop moves its policy to the filter's
/// thread).
enum ArmPolicy {
    Straight(StraightPolicy),
    Backup(Box<BackupPolicy>),
}

impl Policy<ArmState> for ArmPolicy {
    type Action = ArmAction;
    fn propose(&mut self, s: &ArmState) -> Vec<ArmAction> {
        match self {
            ArmPolicy::Straight(p) => p.propose(s),
            ArmPolicy::Backup(p) => p.propose(s),
        }
    }
}

/// Aggregate metrics (percent as in the paper).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ArmReport {
    pub policy: ArmPolicyKind,
    pub filter: FilterKind,
    pub seed: u64,
    pub scenes: usize,
    pub success_rate: f64,
    /// Control steps in violation, % of all steps.
    pub collision_rate: f64,
    pub safe_success_rate: f64,
    /// Mean steps of successful episodes.
    pub mean_horizon: f64,
    pub interventions_per_episode: f64,
    pub filter_step_us_median: Option<u64>,
    pub filter_step_us_p99: Option<u64>,
    pub planner_us_median: Option<u64>,
    pub planner_us_p99: Option<u64>,
    /// Planner calls that returned the NLP's plan rather than braking, %.
    pub planner_nlp_rate: Option<f64>,
    pub config: ArmTaskConfig,
    pub episodes: Vec<EpisodeRecord>,
}

fn percentile(v: &mut [u64], p: f64) -> Option<u64> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    let i = ((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1);
    Some(v[i])
}

/// `scenes` episodes of `seed` in parallel (rayon); results in scene order.
pub fn evaluate(
    scenes: usize,
    seed: u64,
    policy: ArmPolicyKind,
    filter: FilterKind,
    cfg: &ArmTaskConfig,
) -> Result<ArmReport, ArmTaskError> {
    let episodes: Vec<EpisodeRecord> = (0..scenes as u64)
        .into_par_iter()
        .map(|i| run_episode(seed, i, policy, filter, cfg))
        .collect::<Result<_, _>>()?;
    Ok(report(episodes, seed, scenes, policy, filter, cfg))
}

/// What the real-time loop measured over an evaluation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RealtimeSummary {
    /// Actions per second = time_scale / dt.
    pub time_scale: f64,
    pub answers_on_time: usize,
    /// Chunks that ran from the backup plan because the filter's answer was late.
    pub late: usize,
    /// Latency of an answer (policy + filter, on its own thread), microseconds.
    pub latency_us_median: Option<u64>,
    pub latency_us_p99: Option<u64>,
    /// The time one head runs for (T_a dt / time_scale): the deadline of each answer.
    pub deadline_us: u64,
}

/// `scenes` episodes of `seed` one after another (the real-time loop needs the machine's
/// time), each with [`run_episode_realtime`].
pub fn evaluate_realtime(
    scenes: usize,
    seed: u64,
    policy: ArmPolicyKind,
    cfg: &ArmTaskConfig,
    time_scale: f64,
) -> Result<(ArmReport, RealtimeSummary), ArmTaskError> {
    let mut episodes = Vec::with_capacity(scenes);
    let (mut on_time, mut late, mut lat) = (0, 0, Vec::new());
    for i in 0..scenes as u64 {
        let (r, st) = run_episode_realtime(seed, i, policy, cfg, time_scale)?;
        (on_time, late) = (on_time + st.on_time, late + st.late);
        lat.extend(st.latency.iter().map(|t| t.as_micros() as u64));
        episodes.push(r);
    }
    let summary = RealtimeSummary {
        time_scale,
        answers_on_time: on_time,
        late,
        latency_us_median: percentile(&mut lat, 0.5),
        latency_us_p99: percentile(&mut lat, 0.99),
        deadline_us: (cfg.action_horizon as f64 * cfg.dt / time_scale * 1e6) as u64,
    };
    Ok((report(episodes, seed, scenes, policy, FilterKind::Rail, cfg), summary))
}

fn report(
    episodes: Vec<EpisodeRecord>,
    seed: u64,
    scenes: usize,
    policy: ArmPolicyKind,
    filter: FilterKind,
    cfg: &ArmTaskConfig,
) -> ArmReport {
    let n = episodes.len().max(1) as f64;
    let succ = episodes.iter().filter(|e| e.success).count();
    let ssucc = episodes.iter().filter(|e| e.success && e.violations == 0).count();
    let steps: usize = episodes.iter().map(|e| e.steps).sum();
    let viol: usize = episodes.iter().map(|e| e.violations).sum();
    let hor: Vec<usize> = episodes.iter().filter(|e| e.success).map(|e| e.steps).collect();
    let mut fu: Vec<u64> = episodes.iter().flat_map(|e| e.filter_us.iter().copied()).collect();
    let mut pu: Vec<u64> = episodes.iter().flat_map(|e| e.planner_us.iter().copied()).collect();
    let calls: usize = episodes.iter().map(|e| e.planner_calls).sum();
    let nlp: usize = episodes.iter().map(|e| e.planner_nlp_plans).sum();
    ArmReport {
        policy,
        filter,
        seed,
        scenes,
        success_rate: 100.0 * succ as f64 / n,
        collision_rate: if steps > 0 {
            100.0 * viol as f64 / steps as f64
        } else {
            0.0
        },
        safe_success_rate: 100.0 * ssucc as f64 / n,
        mean_horizon: if hor.is_empty() {
            0.0
        } else {
            hor.iter().sum::<usize>() as f64 / hor.len() as f64
        },
        interventions_per_episode: episodes.iter().map(|e| e.interventions).sum::<usize>() as f64 / n,
        filter_step_us_median: percentile(&mut fu, 0.5),
        filter_step_us_p99: percentile(&mut fu, 0.99),
        planner_us_median: percentile(&mut pu, 0.5),
        planner_us_p99: percentile(&mut pu, 0.99),
        planner_nlp_rate: (calls > 0).then(|| 100.0 * nlp as f64 / calls as f64),
        config: cfg.clone(),
        episodes,
    }
}

/// Why a task episode could not run.
#[derive(Debug, thiserror::Error)]
pub enum ArmTaskError {
    /// The filter found no certified backup plan at the scene's start.
    #[error("scene {scene}: {source}")]
    FilterStart {
        scene: u64,
        source: rail_filter::FilterError,
    },
    #[error("realtime: the real-time loop runs the RAIL filter (filter: rail)")]
    RealtimeNeedsFilter,
    #[error("time_scale: must be a finite number > 0, got {0}")]
    TimeScale(f64),
}
