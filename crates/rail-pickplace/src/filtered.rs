//! The RAIL filter as the episode runner's executor (feature `mujoco`): what runs of each
//! proposal is what [`rail_filter::RailFilter`] with the [`ArmSafety`] model returns (the
//! certified head, or the next part of the last certified backup plan).
//!
//! - The model's state is the controller's reference (the last target and the cubic's velocity
//!   there), advanced by every action this executor hands to the runner (the runner executes
//!   all of them before proposing again).
//! - The gripper: the policy's commands pass through with its certified heads (the finger box
//!   holds the fingers at any opening); while a backup runs, the gripper keeps its last
//!   command (a held can is not dropped by the filter).
//! - The can: held from the proposal at which both pads touch it (MuJoCo's contacts), released
//!   when neither does; its support follows the monitor's phase (bin 1's floor while picking,
//!   bin 2's while placing). Each change builds a new model and a new filter from the current
//!   reference, so the stored backup is always certified with the can as it is now. If no
//!   backup is certified there (the filter cannot start) and the arm is at rest, it stays at
//!   rest (the targets repeat, the reference stays at rest) and the filter is tried again at
//!   the next proposal; if it is moving, the new model is taken over if it certifies what is
//!   left of the stored backup from here (`models_carried_over`); only otherwise does the old
//!   filter's backup continue uncovered (`unsafe_fallbacks`: the can is then not covered by a
//!   certificate).
//! - When a head is refused the stored backup runs; once it has brought the arm to rest the
//!   filter sets up a new backup, which ARMTD plans towards the policy's latest plan at t_p
//!   ([`ArmSafety::reference_hint`]): certified plans only, but the arm keeps moving where the
//!   policy asks.

use crate::eval::{Action, EvalError, Executor, StepContext, WorldFacts};
use crate::safety::{ArmSafety, CanGrasp, PushRule, RefState, Support, Target};
use rail_filter::{RailFilter, SafetyModel};
use rail_mujoco::layout::ROBOT_BASE;
use rail_mujoco::monitor::Phase;
use rail_mujoco::sim::World;
use serde::Serialize;

/// ARMTD's planning steps (t_p = 16 x 50 ms).
pub const PLAN_STEPS: usize = 16;

/// What the executor did in one episode.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FilterReport {
    pub proposals: usize,
    /// Proposals whose head was executed.
    pub heads_certified: usize,
    pub interventions: usize,
    pub refusals_collision: usize,
    pub refusals_limit: usize,
    pub refusals_invalid: usize,
    /// Proposals at which no filter could start (held at rest instead).
    pub held_at_rest: usize,
    /// Proposals at which the model changed and no new filter could start while moving, and
    /// the new model did not certify the rest of the stored backup either.
    pub unsafe_fallbacks: usize,
    /// Proposals at which the model changed while moving and the new model certified the
    /// rest of the stored backup (taken over with it).
    pub models_carried_over: usize,
    pub grasps: usize,
    pub releases: usize,
    /// Proposals at which the free can had moved since the model was built.
    pub can_moves: usize,
    /// ARMTD backups found whose NLP plan (not braking) passed, braking ones, none found.
    pub nlp_backups: usize,
    pub braking_backups: usize,
    pub no_backup: usize,
    /// How far (rad, max over joints) the reference got from the start.
    pub max_travel: f64,
    /// The first refusals, for the record.
    pub first_refusals: Vec<String>,
    /// Control steps run from a backup plan (or held at rest) rather than a certified head.
    pub backup_steps: Vec<usize>,
    /// Wall time of each filter call (head check, backup planning and check; us), drawing
    /// resampled plans not included.
    pub filter_us: Vec<u64>,
    /// Heads that ran from a plan drawn by certified resampling after the proposal's was
    /// refused, and the time of each draw (us).
    pub resampled_heads: usize,
    pub draw_us: Vec<u64>,
}

/// The RAIL executor of one episode (a clone is a snapshot: the real-time loop decides the next
/// head on one while the current head runs).
#[derive(Clone)]
pub struct RailExecutor {
    obstacles: Vec<rail_mujoco::ObstacleBox>,
    s: RefState,
    filter: Option<RailFilter<ArmSafety>>,
    /// The can as held now (`None`: not held) and its support.
    held: Option<Support>,
    /// Where the free can stood when the model was built (its obstacle for links 1-7).
    can_at: ([f64; 3], [f64; 4]),
    gripper: f64,
    report: FilterReport,
    /// Telemetry of filters replaced during the episode (their counts are added on).
    done: (usize, usize, usize, usize, usize),
    start: [f64; 7],
    push: PushRule,
}

impl RailExecutor {
    /// For the episode of `world` at its initial state, pushes of the free can certified.
    pub fn new(world: &World) -> RailExecutor {
        Self::with_push_rule(world, PushRule::Certified)
    }

    /// As [`RailExecutor::new`], with the given rule for the free can.
    pub fn with_push_rule(world: &World, push: PushRule) -> RailExecutor {
        RailExecutor {
            obstacles: world.obstacles(),
            s: RefState::at_rest(world.q()),
            filter: None,
            held: None,
            can_at: world.can_pose(),
            gripper: rail_mujoco::sim::FINGER_OPEN,
            report: FilterReport::default(),
            done: (0, 0, 0, 0, 0),
            start: world.q(),
            push,
        }
    }

    /// The model for the can `held` (with its support) or free, resting on `free_support`.
    fn model(&self, facts: &WorldFacts, held: Option<Support>, free_support: Support) -> Result<ArmSafety, EvalError> {
        let mut m = ArmSafety::new(ROBOT_BASE, self.obstacles.clone(), PLAN_STEPS).map_err(|e| EvalError::Input {
            field: e.field,
            message: e.message,
        })?;
        if let Some(support) = held {
            let (p, q) = facts.can_pose;
            let g = CanGrasp::from_world(ROBOT_BASE, &facts.q, p, q);
            m.hold_can(g, support).map_err(|e| EvalError::Input {
                field: e.field,
                message: e.message,
            })?;
        } else {
            let (p, q) = facts.can_pose;
            m.set_free_can(p, q, free_support, self.push, &self.s.q)
                .map_err(|e| EvalError::Input {
                    field: e.field,
                    message: e.message,
                })?;
        }
        Ok(m)
    }

    fn retire(&mut self) {
        if let Some(f) = self.filter.take() {
            let t = f.telemetry();
            self.done.0 += t.replans - t.interventions();
            self.done.1 += t.interventions();
            self.done.2 += t.refusals_collision;
            self.done.3 += t.refusals_limit;
            self.done.4 += t.refusals_invalid_plan;
            self.report.nlp_backups += f.model.telemetry.nlp_backups;
            self.report.braking_backups += f.model.telemetry.braking_backups;
            self.report.no_backup += f.model.telemetry.no_backup;
        }
    }
}

/// The can's state as the model must hold it for these facts: held (with the phase's
/// support) when both pads touch it, free otherwise.
fn wanted_hold(facts: &WorldFacts, phase: Phase) -> Option<Support> {
    facts.pads_on_can.then_some(match phase {
        Phase::Pick => Support::Bin1Floor,
        Phase::Place => Support::Bin2Floor,
    })
}

impl RailExecutor {
    /// The reference (the controller's target and the cubic's velocity there) after every
    /// action handed out so far: where the arm will be when they have run.
    pub fn reference(&self) -> &RefState {
        &self.s
    }

    /// Would the model change for `facts` (the can grasped, released or pushed since the model
    /// was built, or fingers assumed open that are not)? The real-time loop asks this of the
    /// executor that decided the next head from an earlier snapshot, when that head is about
    /// to start: if the answer is no, the head was certified in the model the world has then,
    /// as [`Executor::select`] would have certified it.
    pub fn stale(&self, facts: &WorldFacts, phase: Phase) -> bool {
        let want = wanted_hold(facts, phase);
        let fingers = self
            .filter
            .as_ref()
            .is_some_and(|f| f.model.fingers_open && facts.finger_opening < crate::safety::OPEN_FINGERS);
        want != self.held || (want.is_none() && can_moved(self.can_at, facts.can_pose)) || fingers
    }

    /// What runs when the filter's answer is late (the real-time loop): the stored backup
    /// plan's next `action_steps` actions, after the model has been brought up to date as in
    /// [`Executor::select`]; the gripper keeps its last command.
    pub fn late(&mut self, ctx: &StepContext, action_steps: usize) -> Result<Vec<Action>, EvalError> {
        self.report.proposals += 1;
        if let Some(held) = self.update_model(ctx, action_steps)? {
            return Ok(held);
        }
        let filter = self.filter.as_mut().ok_or_else(no_backup)?;
        let run = filter.continue_backup(&self.s);
        self.report.backup_steps.extend(ctx.step..ctx.step + run.len());
        Ok(self.advance(&run, None))
    }

    /// Brings the model up to date with the can (see the module documentation). `Some`: no
    /// filter could start and the arm is at rest, so it holds still for `action_steps`.
    fn update_model(&mut self, ctx: &StepContext, action_steps: usize) -> Result<Option<Vec<Action>>, EvalError> {
        let facts = &ctx.facts;
        let want = wanted_hold(facts, ctx.phase);
        // The free can moved (pushed by the gripper): the model's obstacle for links 1-7 moves
        // with it, and the stored backup must be certified again against it.
        let can_now = facts.can_pose;
        let moved = want.is_none() && can_moved(self.can_at, can_now);
        let changed = want != self.held || moved;
        if moved {
            self.report.can_moves += 1;
        }
        if want != self.held {
            match (self.held, want) {
                (None, Some(_)) => self.report.grasps += 1,
                (Some(_), None) => self.report.releases += 1,
                _ => {}
            }
        }
        if changed || self.filter.is_none() {
            let phase_support = match ctx.phase {
                Phase::Pick => Support::Bin1Floor,
                Phase::Place => Support::Bin2Floor,
            };
            let model = self.model(facts, want, phase_support)?;
            match RailFilter::new(model, action_steps, &self.s) {
                Ok(f) => {
                    self.retire();
                    self.filter = Some(f);
                    self.held = want;
                    self.can_at = can_now;
                }
                Err(_) => {
                    let at_rest = self.s.qd.iter().all(|v| *v == 0.0);
                    if at_rest || self.filter.is_none() {
                        // Stay at rest on the reference (certified nowhere, but not moving:
                        // the targets repeat and the reference keeps still).
                        self.report.held_at_rest += 1;
                        if at_rest {
                            let a = hold(&self.s, self.gripper);
                            self.report.backup_steps.extend(ctx.step..ctx.step + action_steps);
                            return Ok(Some(vec![a; action_steps]));
                        }
                    } else {
                        // Moving: keep the stored backup if the new model certifies what is
                        // left of it from here (the way to stop is then certified with the
                        // can as it is now); only otherwise is the old backup run uncovered.
                        let model = self.model(facts, want, phase_support)?;
                        let Some(filter) = self.filter.as_mut() else {
                            return Err(no_backup());
                        };
                        match filter.replace_model(model, &self.s) {
                            Ok(old) => {
                                self.report.nlp_backups += old.telemetry.nlp_backups;
                                self.report.braking_backups += old.telemetry.braking_backups;
                                self.report.no_backup += old.telemetry.no_backup;
                                self.report.models_carried_over += 1;
                                self.held = want;
                                self.can_at = can_now;
                            }
                            Err(m) => {
                                self.report.unsafe_fallbacks += 1;
                                if self.report.first_refusals.len() < 8 {
                                    let why = match m.verify_head(&self.s, filter.backup_left()) {
                                        Err(r) => r.to_string(),
                                        Ok(()) => "no backup left".into(),
                                    };
                                    self.report.first_refusals.push(format!(
                                        "step {}: the model changed ({:?} -> {:?}); the stored backup is not certified in the new one: {why}",
                                        ctx.step, self.held, want
                                    ));
                                }
                            }
                        }
                    }
                }
            }
        }
        Ok(None)
    }

    /// Advances the reference by `run` (each action's q) and gives the actions to execute: with
    /// the proposal's gripper commands for a certified head (`proposal`), else the last command.
    fn advance(&mut self, run: &[Target], proposal: Option<&[Action]>) -> Vec<Action> {
        let mut out = Vec::with_capacity(run.len());
        for (k, q) in run.iter().enumerate() {
            if let Some(p) = proposal {
                self.gripper = p[k][7];
            }
            let mut a = [0.0; 8];
            a[..7].copy_from_slice(q);
            a[7] = self.gripper;
            out.push(a);
        }
        if let Some(f) = &self.filter {
            self.s = f.model.predict(&self.s, run).pop().unwrap_or_else(|| self.s.clone());
        }
        for j in 0..7 {
            self.report.max_travel = self.report.max_travel.max((self.s.q[j] - self.start[j]).abs());
        }
        out
    }
}

/// No filter and not at rest: only the initial state can be here (a moving start never
/// happens: episodes start at rest), so this is unreachable in practice; nothing uncertified
/// runs.
fn no_backup() -> EvalError {
    EvalError::Policy("the RAIL filter has no certified backup and the arm is moving".into())
}

/// Does every action of the head (the first `action_steps`) command the fingers open?
fn head_open(plan: &[Action], action_steps: usize) -> bool {
    plan.iter()
        .take(action_steps)
        .all(|a| a[7] >= crate::safety::OPEN_COMMAND)
}

fn targets(plan: &[Action]) -> Vec<Target> {
    plan.iter().map(|a| std::array::from_fn(|j| a[j])).collect()
}

impl Executor for RailExecutor {
    fn select(
        &mut self,
        ctx: &StepContext,
        proposal: Vec<Action>,
        action_steps: usize,
    ) -> Result<Vec<Action>, EvalError> {
        self.select_resampling(ctx, proposal, action_steps, &mut || Ok(Vec::new()))
    }

    /// Certified resampling: the drawn plans are tried in order after a refusal, each
    /// certified as the proposal is. While the model holds the fingers open, only drawn plans
    /// whose head keeps them open are tried (the others are dropped unverified).
    fn select_resampling(
        &mut self,
        ctx: &StepContext,
        proposal: Vec<Action>,
        action_steps: usize,
        more: &mut crate::eval::DrawMore<'_>,
    ) -> Result<Vec<Action>, EvalError> {
        self.report.proposals += 1;
        if let Some(held) = self.update_model(ctx, action_steps)? {
            return Ok(held);
        }
        let world_fingers = ctx.facts.finger_opening;
        let filter = self.filter.as_mut().ok_or_else(no_backup)?;
        let plan = targets(&proposal);
        // A backup set up once the arm has stopped heads for the policy's plan at t_p (ARMTD's
        // projection), so that refused heads still leave the arm moving where it is asked to,
        // through certified plans only.
        filter.model.reference_hint = plan.get(PLAN_STEPS - 1).or(plan.last()).copied();
        // The fingers stay open through the head and any backup (which keeps the last command)
        // when they are open now and every command is: the open gripper's model applies.
        let fingers_open = head_open(&proposal, action_steps)
            && self.gripper >= crate::safety::OPEN_COMMAND
            && world_fingers >= crate::safety::OPEN_FINGERS;
        filter.model.fingers_open = fingers_open;
        let before = filter.telemetry().interventions();
        let (mut drawn, mut draw_error, mut draw_time) = (Vec::new(), None, std::time::Duration::ZERO);
        let t0 = std::time::Instant::now();
        let run = filter.filter_resampling(&self.s, &plan, || {
            let t = std::time::Instant::now();
            match more() {
                Ok(plans) if plans.is_empty() => {}
                Ok(plans) => {
                    draw_time = t.elapsed();
                    drawn = plans
                        .into_iter()
                        .filter(|p| !p.is_empty() && (!fingers_open || head_open(p, action_steps)))
                        .collect()
                }
                Err(e) => draw_error = Some(e),
            }
            drawn.iter().map(|p| targets(p)).collect()
        });
        if let Some(e) = draw_error {
            return Err(e);
        }
        self.report
            .filter_us
            .push((t0.elapsed() - draw_time).as_micros() as u64);
        if !draw_time.is_zero() {
            self.report.draw_us.push(draw_time.as_micros() as u64);
        }
        let intervened = filter.telemetry().interventions() > before;
        // The plan whose head runs: the proposal, or the drawn plan that certified.
        let accepted = match filter.last_record().and_then(|r| r.accepted) {
            Some(0) => Some(&proposal[..]),
            Some(k) => {
                self.report.resampled_heads += 1;
                drawn.get(k - 1).map(|p| &p[..])
            }
            None => None,
        };
        let accepted = accepted.filter(|_| !intervened).map(|p| p.to_vec());
        if intervened && self.report.first_refusals.len() < 8 {
            let why = match filter.last_record().and_then(|r| r.refusal.as_ref()) {
                Some(r) => r.to_string(),
                None => format!(
                    "no certified backup after the head ({})",
                    filter
                        .model
                        .telemetry
                        .last_backup_failure
                        .as_deref()
                        .unwrap_or("no plan")
                ),
            };
            self.report.first_refusals.push(format!("step {}: {why}", ctx.step));
        }
        if intervened {
            self.report.backup_steps.extend(ctx.step..ctx.step + run.len());
        }
        Ok(self.advance(&run, accepted.as_deref()))
    }

    fn report(&self) -> serde_json::Value {
        let mut r = self.report.clone();
        let (mut h, mut i, mut c, mut l, mut v) = self.done;
        if let Some(f) = &self.filter {
            let t = f.telemetry();
            h += t.replans - t.interventions();
            i += t.interventions();
            c += t.refusals_collision;
            l += t.refusals_limit;
            v += t.refusals_invalid_plan;
            r.nlp_backups += f.model.telemetry.nlp_backups;
            r.braking_backups += f.model.telemetry.braking_backups;
            r.no_backup += f.model.telemetry.no_backup;
        }
        r.heads_certified = h;
        r.interventions = i;
        r.refusals_collision = c;
        r.refusals_limit = l;
        r.refusals_invalid = v;
        serde_json::to_value(r).unwrap_or(serde_json::Value::Null)
    }
}

/// Has the can moved (0.1 mm, or about 1 mrad of turn) since `a`?
fn can_moved(a: ([f64; 3], [f64; 4]), b: ([f64; 3], [f64; 4])) -> bool {
    let dp = (0..3).map(|i| (a.0[i] - b.0[i]).abs()).fold(0.0, f64::max);
    let dq = (0..4).map(|i| (a.1[i] - b.1[i]).abs()).fold(0.0, f64::max);
    dp > 1e-4 || dq > 5e-4
}

fn hold(s: &RefState, gripper: f64) -> Action {
    let mut a = [0.0; 8];
    a[..7].copy_from_slice(&s.q);
    a[7] = gripper;
    a
}

/// The values of the executor reports' list `key` (e.g. `filter_us`, `draw_us`) over the
/// episodes of an evaluation, sorted.
pub fn executor_values(report: &crate::eval::EvalReport, key: &str) -> Vec<u64> {
    let mut v: Vec<u64> = report
        .episodes
        .iter()
        .filter_map(|e| e.executor.get(key).and_then(|v| v.as_array()))
        .flatten()
        .filter_map(|v| v.as_u64())
        .collect();
    v.sort_unstable();
    v
}

/// The filter's time per plan over the episodes of a RAIL evaluation (from each episode's
/// `filter_us`), in ms: median, p99, max and the number of plans; `None` without a filter.
pub fn latency_ms(report: &crate::eval::EvalReport) -> Option<(f64, f64, f64, usize)> {
    let us = executor_values(report, "filter_us");
    if us.is_empty() {
        return None;
    }
    let q = |f: f64| us[((us.len() - 1) as f64 * f).round() as usize] as f64 / 1e3;
    Some((q(0.5), q(0.99), q(1.0), us.len()))
}
