//! Continuous-time head-plan verification (paper Cor. 4).
//!
//! The claim: [`Verdict::safe`] means every joint trajectory through the plan's knots whose
//! accelerations stay within `accel_bound` between them keeps every link volume clear of
//! every obstacle and every joint within its position and velocity limits, for all
//! `t in [0, (N-1) dt]` (N knots, N-1 steps). Each knot interval is split into `partitions`
//! equal sub-intervals; on each, sound joint bounds ([`crate::bounds`]) feed the forward
//! occupancy enclosure ([`crate::occupancy`]), which is tested exactly against every box.

use crate::bounds::{KnotInterval, PreparedKnot};
use crate::cull::{Cull, CullScratch, KnotFrames};
use crate::error::RobotError;
use crate::model::{Pose, RobotModel};
use crate::occupancy::{forward_occupancy_of, OccupancyConfig};
use rail_sets::{zonotope_box_may_intersect, Interval, OrientedBox};
use std::sync::Arc;

/// A robot in a world of box obstacles.
#[derive(Clone, Debug)]
pub struct Scene {
    pub robot: RobotModel,
    pub base: Pose,
    pub obstacles: Vec<OrientedBox>,
}

/// `(dt, q, qd, accel_bound)` of a [`HeadPlan`].
pub type PlanParts = (f64, Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<f64>);

/// Knots `(i dt, q_i, qd_i)` and the acceleration bound of the tracking assumption.
///
/// Valid by construction ([`HeadPlan::new`], [`HeadPlan::for_robot`]): `dt` finite and > 0, at
/// least 2 knots, every row as long as `accel_bound`, every value finite, every bound > 0.
/// The verifier still checks the joint count against its robot.
///
/// ```
/// use rail_robot::HeadPlan;
/// let q = vec![vec![0.0; 7]; 3];
/// let plan = HeadPlan::new(0.05, q.clone(), q.clone(), vec![10.0; 7]).unwrap();
/// assert_eq!((plan.n_steps(), plan.n_joints()), (2, 7));
/// let err = HeadPlan::new(f64::NAN, q.clone(), q, vec![10.0; 7]).unwrap_err();
/// assert!(err.to_string().starts_with("dt:"));
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct HeadPlan {
    dt: f64,
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    accel_bound: Vec<f64>,
}

impl HeadPlan {
    /// A plan whose joint count is `accel_bound.len()`.
    pub fn new(dt: f64, q: Vec<Vec<f64>>, qd: Vec<Vec<f64>>, accel_bound: Vec<f64>) -> Result<Self, RobotError> {
        let n = accel_bound.len();
        Self::for_robot(dt, q, qd, accel_bound, n)
    }

    /// A plan for a robot with `n` joints (the errors say "expected n" for every field).
    pub fn for_robot(
        dt: f64,
        q: Vec<Vec<f64>>,
        qd: Vec<Vec<f64>>,
        accel_bound: Vec<f64>,
        n: usize,
    ) -> Result<Self, RobotError> {
        let plan = HeadPlan { dt, q, qd, accel_bound };
        plan.check(n)?;
        Ok(plan)
    }

    /// Knot spacing (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Joint positions at the knots, one row per knot.
    pub fn q(&self) -> &[Vec<f64>] {
        &self.q
    }

    /// Joint velocities at the knots.
    pub fn qd(&self) -> &[Vec<f64>] {
        &self.qd
    }

    /// Per-joint acceleration bound between knots.
    pub fn accel_bound(&self) -> &[f64] {
        &self.accel_bound
    }

    /// The parts, in [`HeadPlan::new`]'s order.
    pub fn into_parts(self) -> PlanParts {
        (self.dt, self.q, self.qd, self.accel_bound)
    }

    pub fn n_steps(&self) -> usize {
        self.q.len().saturating_sub(1)
    }

    pub fn n_joints(&self) -> usize {
        self.accel_bound.len()
    }

    /// Shapes and values against `n` joints; errors name the field.
    fn check(&self, n: usize) -> Result<(), RobotError> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(RobotError::invalid(
                "dt",
                format!("must be a finite number > 0, got {}", self.dt),
            ));
        }
        if self.q.len() < 2 {
            return Err(RobotError::invalid(
                "q",
                format!("a plan needs at least 2 knots, got {}", self.q.len()),
            ));
        }
        if self.qd.len() != self.q.len() {
            return Err(RobotError::invalid(
                "qd",
                format!("{} knots, but q has {}", self.qd.len(), self.q.len()),
            ));
        }
        for (name, rows) in [("q", &self.q), ("qd", &self.qd)] {
            for (i, row) in rows.iter().enumerate() {
                if row.len() != n {
                    return Err(RobotError::invalid(
                        format!("{name}[{i}]"),
                        format!("expected {n} joint values, got {}", row.len()),
                    ));
                }
                if let Some(j) = row.iter().position(|x| !x.is_finite()) {
                    return Err(RobotError::invalid(
                        format!("{name}[{i}][{j}]"),
                        "must be a finite number",
                    ));
                }
            }
        }
        if self.accel_bound.len() != n {
            return Err(RobotError::invalid(
                "accel_bound",
                format!("expected {n} values, got {}", self.accel_bound.len()),
            ));
        }
        if let Some(j) = self.accel_bound.iter().position(|a| !(a.is_finite() && *a > 0.0)) {
            return Err(RobotError::invalid(
                format!("accel_bound[{j}]"),
                "must be a finite number > 0",
            ));
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerifierConfig {
    /// Equal time partitions per knot interval (Cor. 4's `m` per step).
    pub partitions: usize,
    /// Bisections allowed for a partition in possible conflict: adaptive refinement up to
    /// `partitions * 2^refine` windows per step where needed, `partitions` elsewhere.
    pub refine: usize,
    pub occupancy: OccupancyConfig,
    /// Stop at the first conflict or violation (the filter only needs the verdict).
    pub stop_at_first: bool,
}

impl VerifierConfig {
    /// Most equal partitions per knot interval: with [`Self::MAX_REFINE`] this bounds the
    /// work per step at `32 * 2^6` windows.
    pub const MAX_PARTITIONS: usize = 32;
    /// Most adaptive bisections of a window.
    pub const MAX_REFINE: usize = 6;

    /// Check the ranges above (`partitions` in `1..=32`, `refine` in `0..=6`).
    pub fn validate(&self) -> Result<(), RobotError> {
        if !(1..=Self::MAX_PARTITIONS).contains(&self.partitions) {
            return Err(RobotError::invalid(
                "partitions",
                format!("must be in 1..={}, got {}", Self::MAX_PARTITIONS, self.partitions),
            ));
        }
        if self.refine > Self::MAX_REFINE {
            return Err(RobotError::invalid(
                "refine",
                format!("must be in 0..={}, got {}", Self::MAX_REFINE, self.refine),
            ));
        }
        Ok(())
    }
}

impl Default for VerifierConfig {
    fn default() -> Self {
        VerifierConfig {
            partitions: 1,
            refine: 3,
            occupancy: OccupancyConfig::default(),
            stop_at_first: false,
        }
    }
}

/// A link volume that may touch an obstacle during a step.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Conflict {
    pub step: usize,
    pub link: String,
    pub obstacle: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViolationKind {
    /// The joint may leave `[q_min, q_max]`.
    Position,
    /// The joint speed may exceed `qd_max`.
    Velocity,
    /// No trajectory with `|qdd| <= accel_bound` connects the two knots: the tracking
    /// assumption cannot hold, so nothing can be certified.
    InfeasibleKnots,
    /// The plan is for another number of joints than the scene's robot: nothing is certified.
    InvalidPlan,
}

impl ViolationKind {
    pub fn as_str(&self) -> &'static str {
        match self {
            ViolationKind::Position => "position",
            ViolationKind::Velocity => "velocity",
            ViolationKind::InfeasibleKnots => "infeasible_knots",
            ViolationKind::InvalidPlan => "invalid_plan",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LimitViolation {
    pub step: usize,
    pub joint: usize,
    pub kind: ViolationKind,
}

#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Verdict {
    pub safe: bool,
    pub collision_free: bool,
    pub limits_ok: bool,
    pub conflicts: Vec<Conflict>,
    pub violations: Vec<LimitViolation>,
}

/// A verifier bound to one scene (obstacle hulls and the cull's robot bounds computed once).
/// Cloning shares the scene.
#[derive(Clone)]
pub struct HeadPlanVerifier {
    scene: Arc<Scene>,
    cfg: VerifierConfig,
    obstacle_hulls: Vec<[Interval; 3]>,
    cull: Cull,
}

/// Buffers reused by every window of one verification.
#[derive(Default)]
struct Scratch {
    joints: Vec<Interval>,
    cull: CullScratch,
    pairs: Vec<(usize, usize, bool)>,
    sub_joints: Vec<Interval>,
    sub_pairs: Vec<(usize, usize, bool)>,
    flagged: Vec<bool>,
    /// Frames at the two knots of `knots_of` (computed when a step first needs them).
    knots_of: Option<usize>,
    knot_frames: [KnotFrames; 2],
    /// The pairs each depth's cull flagged: a window's halves are culled among them only.
    flagged_at: Vec<Vec<(usize, usize, bool)>>,
    /// Each joint's knot interval of the step being checked, prepared once for its windows.
    prepared: Vec<PreparedKnot>,
}

/// Sub-windows the cull alone re-examines in a leaf before a zonotope is built: a cull costs a
/// few microseconds, a link chain's polynomial zonotopes about a hundred.
const SUB_CULLS: usize = 4;

impl HeadPlanVerifier {
    /// A verifier for `scene` (a `Scene` or a shared `Arc<Scene>`); the configuration must be
    /// in range ([`VerifierConfig::validate`]) and the robot well formed
    /// ([`RobotModel::validate`]).
    pub fn new(scene: impl Into<Arc<Scene>>, cfg: VerifierConfig) -> Result<Self, RobotError> {
        let scene = scene.into();
        cfg.validate()?;
        scene.robot.validate()?;
        let obstacle_hulls = scene.obstacles.iter().map(|o| o.aabb()).collect();
        Ok(HeadPlanVerifier {
            cfg,
            obstacle_hulls,
            cull: Cull::new(&scene.robot, &scene.base),
            scene,
        })
    }

    /// The scene this verifier checks against.
    pub fn scene(&self) -> &Arc<Scene> {
        &self.scene
    }

    pub fn config(&self) -> &VerifierConfig {
        &self.cfg
    }

    /// Joint bounds on the window `[ta, tb]` of `step` (times from the step's start) into
    /// `out`; returns whether some joint may leave its position or velocity limits there,
    /// recording which in `viol`.
    fn joint_bounds(
        &self,
        prepared: &[PreparedKnot],
        (ta, tb): (f64, f64),
        out: &mut Vec<Interval>,
        viol: &mut Vec<(usize, ViolationKind)>,
    ) {
        let lim = &self.scene.robot.limits;
        out.clear();
        for (j, k) in prepared.iter().enumerate() {
            let qb = k.position_bounds(ta, tb);
            let vb = k.velocity_bounds(ta, tb);
            // Written as "certainly within", so a bound that overflowed cannot pass (rule 5);
            // findings already known for the step are not new ones (no bisection).
            let may_leave = !(qb.lo() >= lim.q_min[j] && qb.hi() <= lim.q_max[j]);
            if may_leave && !viol.contains(&(j, ViolationKind::Position)) {
                viol.push((j, ViolationKind::Position));
            }
            let may_exceed = !(vb.mag() <= lim.qd_max[j]);
            if may_exceed && !viol.contains(&(j, ViolationKind::Velocity)) {
                viol.push((j, ViolationKind::Velocity));
            }
            out.push(qb);
        }
    }

    /// Joint bounds on the window `[ta, tb]` of the step of `prepared`, without the limit checks.
    fn joint_intervals(prepared: &[PreparedKnot], (ta, tb): (f64, f64), out: &mut Vec<Interval>) {
        out.clear();
        out.extend(prepared.iter().map(|k| k.position_bounds(ta, tb)));
    }

    /// Check the window `[ta, tb]` of `step`: limits, then every link volume against every
    /// obstacle (`among`: only those pairs, the ones the parent window's cull flagged; a pair
    /// it cleared is clear on every part of it). A window with a possible conflict is
    /// bisected while `depth < refine` (each half is checked soundly and the halves cover the
    /// window, so the leaves' verdict stands for it). Findings go to `conf` (link, obstacle)
    /// and `viol` (joint, kind).
    ///
    /// Above the leaves only the cull runs: a pair it cannot clear is bisected, not given
    /// polynomial zonotopes, since the leaves build them anyway wherever the pair is still
    /// flagged and a cull costs a few microseconds against about a hundred for a link chain's
    /// zonotopes (issue 10: on the README's random batch, per conflicting plan 0.63 as many
    /// chain links and a third of the sub-window culls, with the same findings).
    ///
    /// Above the leaves, a finding that is certain at one of the step's knots ([`Self::certain_violation`], [`Self::certain_conflict`]) is
    /// kept as a known finding of the step instead of triggering a bisection: every leaf
    /// window holding that knot's time would report it, so the step's findings are the same;
    /// known findings are not looked for again in the step.
    #[allow(clippy::too_many_arguments)]
    fn check_window(
        &self,
        plan: &HeadPlan,
        step: usize,
        window: (f64, f64),
        depth: usize,
        among: Option<&[(usize, usize, bool)]>,
        scratch: &mut Scratch,
        conf: &mut Vec<(usize, usize)>,
        viol: &mut Vec<(usize, ViolationKind)>,
    ) {
        let leaf = depth >= self.cfg.refine;
        let (mut n_conf, mut n_viol) = (conf.len(), viol.len());
        let entry = (n_conf, n_viol);
        let (mut bisect_pairs, mut culled) = (false, false);
        self.joint_bounds(&scratch.prepared, window, &mut scratch.joints, viol);
        let mut certain_found = false;
        if !leaf {
            let k = partition_front(viol, n_viol, |v| self.certain_violation(plan, step, v));
            n_viol += k;
            certain_found = k > 0;
        }
        // Above the leaves any (uncertain) finding triggers a bisection, so the first one is
        // enough; with `stop_at_first` any finding ends the verification.
        let stop_now = !leaf || self.cfg.stop_at_first;
        let done = self.cfg.stop_at_first && certain_found;
        if (!stop_now || viol.len() <= n_viol) && !done && !self.scene.obstacles.is_empty() {
            let (robot, base, obstacles) = (&self.scene.robot, &self.scene.base, &self.scene.obstacles);
            // Only the pairs the cull cannot clear get polynomial zonotopes (issue 10).
            self.cull.flagged_pairs(
                robot,
                base,
                obstacles,
                &self.obstacle_hulls,
                &scratch.joints,
                among,
                &mut scratch.cull,
                &mut scratch.pairs,
            );
            // Pairs already confirmed at this step (by an earlier window) are reported once.
            scratch.pairs.retain(|p| !conf.contains(&(p.0, p.1)));
            culled = true;
            if !leaf {
                if scratch.flagged_at.len() <= depth {
                    scratch.flagged_at.resize_with(depth + 1, Vec::new);
                }
                scratch.flagged_at[depth].clone_from(&scratch.pairs);
            }
            // Pairs overlapping at the mid configuration are conflicts without more work.
            let mut decided = false;
            let mut pairs = std::mem::take(&mut scratch.pairs);
            let at = MidFindings { leaf, stop_now };
            at.record(self, plan, step, &pairs, scratch, conf, &mut n_conf, &mut decided);
            pairs.retain(|p| !p.2 && !decided);
            // Above the leaves: a pair certainly overlapping at a knot is a finding of the step;
            // any other is bisected (the window's halves re-cull it).
            if !leaf && !pairs.is_empty() {
                for &(link, oi, _) in &pairs {
                    if self.certain_conflict(plan, step, (link, oi), scratch) {
                        conf.insert(n_conf, (link, oi));
                        n_conf += 1;
                        if self.cfg.stop_at_first {
                            break;
                        }
                    } else {
                        bisect_pairs = true;
                    }
                }
                pairs.clear();
            }
            // In a leaf, the sub-windows cover the window and their joint boxes lie inside its
            // box: a pair the cull clears on every one is clear, one that overlaps at a
            // sub-window's mid configuration is a conflict.
            if !pairs.is_empty() {
                scratch.flagged.clear();
                scratch.flagged.resize(pairs.len(), false);
                for sub in 0..SUB_CULLS {
                    let w = window.1 - window.0;
                    let a = window.0 + w * sub as f64 / SUB_CULLS as f64;
                    let b = if sub + 1 == SUB_CULLS {
                        window.1
                    } else {
                        window.0 + w * (sub + 1) as f64 / SUB_CULLS as f64
                    };
                    Self::joint_intervals(&scratch.prepared, (a, b), &mut scratch.sub_joints);
                    self.cull.flagged_pairs(
                        robot,
                        base,
                        obstacles,
                        &self.obstacle_hulls,
                        &scratch.sub_joints,
                        Some(&pairs),
                        &mut scratch.cull,
                        &mut scratch.sub_pairs,
                    );
                    for (p, flagged) in pairs.iter_mut().zip(scratch.flagged.iter_mut()) {
                        if let Some(f) = scratch.sub_pairs.iter().find(|f| (f.0, f.1) == (p.0, p.1)) {
                            *flagged = true;
                            p.2 |= f.2;
                        }
                    }
                }
                let mut flags = scratch.flagged.iter();
                pairs.retain(|_| *flags.next().unwrap());
                at.record(self, plan, step, &pairs, scratch, conf, &mut n_conf, &mut decided);
                pairs.retain(|p| !p.2 && !decided);
            }
            if !pairs.is_empty() {
                let wanted = |l: usize| pairs.iter().any(|p| p.0 == l);
                'links: for vo in forward_occupancy_of(robot, base, &scratch.joints, &self.cfg.occupancy, wanted) {
                    for &(link, oi, _) in pairs.iter().filter(|p| p.0 == vo.link) {
                        let (obs, oh) = (&obstacles[oi], &self.obstacle_hulls[oi]);
                        // Skip only pairs certainly apart (NaN-safe comparisons, rule 5).
                        let apart = (0..3).any(|k| vo.hull[k].lo() > oh[k].hi() || vo.hull[k].hi() < oh[k].lo());
                        if apart {
                            continue;
                        }
                        if zonotope_box_may_intersect(&vo.zonotope, obs) {
                            conf.push((link, oi));
                            if stop_now {
                                break 'links;
                            }
                        }
                    }
                }
            }
            scratch.pairs = pairs;
        }
        // Above the leaves, a window with an uncertain finding is replaced by its two halves.
        // With `stop_at_first`, a certain finding here (kept in the known prefix) decides.
        let certain_here = self.cfg.stop_at_first && (n_conf > entry.0 || n_viol > entry.1);
        if !leaf && !certain_here && (conf.len() > n_conf || viol.len() > n_viol || bisect_pairs) {
            conf.truncate(n_conf);
            viol.truncate(n_viol);
            // The halves are culled among this window's flagged pairs only, when its cull ran.
            let flagged = culled.then(|| std::mem::take(&mut scratch.flagged_at[depth]));
            // Overflow-free midpoint (a window can end at f64::MAX).
            let mid = window.0 + 0.5 * (window.1 - window.0);
            let among = flagged.as_deref();
            self.check_window(plan, step, (window.0, mid), depth + 1, among, scratch, conf, viol);
            if !(self.cfg.stop_at_first && (conf.len() > n_conf || viol.len() > n_viol)) {
                self.check_window(plan, step, (mid, window.1), depth + 1, among, scratch, conf, viol);
            }
            if let Some(f) = flagged {
                scratch.flagged_at[depth] = f;
            }
        }
    }

    /// Is the limit finding `(j, kind)` certain at knot `step` or `step + 1`: the joint value
    /// or speed there beyond its limit? (A knot lies on every admissible trajectory.)
    fn certain_violation(&self, plan: &HeadPlan, step: usize, &(j, kind): &(usize, ViolationKind)) -> bool {
        let lim = &self.scene.robot.limits;
        let knots = [step, step + 1];
        match kind {
            ViolationKind::Position => knots
                .iter()
                .any(|&k| plan.q[k][j] < lim.q_min[j] || plan.q[k][j] > lim.q_max[j]),
            ViolationKind::Velocity => knots.iter().any(|&k| plan.qd[k][j].abs() > lim.qd_max[j]),
            ViolationKind::InfeasibleKnots | ViolationKind::InvalidPlan => false,
        }
    }

    /// Is the pair `(link, obstacle)` certainly overlapping at knot `step` or `step + 1`
    /// ([`Cull::certainly_overlaps`])? The knots' frames are computed once per step.
    fn certain_conflict(
        &self,
        plan: &HeadPlan,
        step: usize,
        (link, oi): (usize, usize),
        scratch: &mut Scratch,
    ) -> bool {
        let (robot, base) = (&self.scene.robot, &self.scene.base);
        if scratch.knots_of != Some(step) {
            for (f, k) in scratch.knot_frames.iter_mut().zip([step, step + 1]) {
                self.cull.knot_frames(robot, base, &plan.q[k], f);
            }
            scratch.knots_of = Some(step);
        }
        let certain = scratch
            .knot_frames
            .iter()
            .any(|f| self.cull.certainly_overlaps(robot, f, link, &self.scene.obstacles[oi]));
        certain
    }

    /// Verify a plan. One for another joint count is not safe (violation `InvalidPlan`).
    pub fn verify(&self, plan: &HeadPlan) -> Verdict {
        let robot = &self.scene.robot;
        let mut v = Verdict::default();
        if plan.n_joints() != robot.n_joints {
            v.violations.push(LimitViolation {
                step: 0,
                joint: 0,
                kind: ViolationKind::InvalidPlan,
            });
            v.collision_free = false;
            return v;
        }
        let mut scratch = Scratch::default();
        let (mut conf, mut viol) = (Vec::new(), Vec::new());
        let m = self.cfg.partitions as f64;
        for step in 0..plan.n_steps() {
            conf.clear();
            viol.clear();
            scratch.prepared.clear();
            for j in 0..robot.n_joints {
                let k = knot_interval(plan, step, j);
                if !k.feasible() {
                    viol.push((j, ViolationKind::InfeasibleKnots));
                }
                scratch.prepared.push(k.prepare());
            }
            for part in 0..self.cfg.partitions {
                if self.cfg.stop_at_first && !(conf.is_empty() && viol.is_empty()) {
                    break;
                }
                let window = (plan.dt * part as f64 / m, plan.dt * (part + 1) as f64 / m);
                self.check_window(plan, step, window, 0, None, &mut scratch, &mut conf, &mut viol);
            }
            // Findings of one step are distinct from every other step's, so de-duplicating
            // within the step keeps the cost linear in the plan length.
            dedup_keep_order(&mut conf);
            dedup_keep_order(&mut viol);
            v.conflicts.extend(conf.iter().map(|&(link, obstacle)| Conflict {
                step,
                link: robot.links[link].name.clone(),
                obstacle,
            }));
            v.violations
                .extend(viol.iter().map(|&(joint, kind)| LimitViolation { step, joint, kind }));
            if self.cfg.stop_at_first && !(conf.is_empty() && viol.is_empty()) {
                break;
            }
        }
        v.collision_free = v.conflicts.is_empty();
        v.limits_ok = v.violations.is_empty();
        v.safe = v.collision_free && v.limits_ok;
        if self.cfg.stop_at_first && !v.safe {
            // After an early stop only the verdict is complete: a part not checked to the end
            // is not claimed.
            v.collision_free &= v.violations.is_empty();
            v.limits_ok &= v.conflicts.is_empty();
        }
        v
    }
}

/// How a window records the pairs that overlap at a mid configuration.
struct MidFindings {
    leaf: bool,
    stop_now: bool,
}

impl MidFindings {
    /// Pairs of `pairs` overlapping at the mid configuration are conflicts: certain ones
    /// (above the leaves) go to the step's known findings `conf[..n_conf]`, the others after
    /// them; with `stop_now` the first uncertain one (or with `stop_at_first` any) decides.
    #[allow(clippy::too_many_arguments)]
    fn record(
        &self,
        v: &HeadPlanVerifier,
        plan: &HeadPlan,
        step: usize,
        pairs: &[(usize, usize, bool)],
        scratch: &mut Scratch,
        conf: &mut Vec<(usize, usize)>,
        n_conf: &mut usize,
        decided: &mut bool,
    ) {
        for &(link, oi, at_mid) in pairs {
            if at_mid && !*decided {
                if !self.leaf && v.certain_conflict(plan, step, (link, oi), scratch) {
                    conf.insert(*n_conf, (link, oi));
                    *n_conf += 1;
                    *decided = v.cfg.stop_at_first;
                } else {
                    conf.push((link, oi));
                    *decided = self.stop_now;
                }
            }
        }
    }
}

/// Reorders `v[from..]` so that the entries satisfying `keep` come first, in their order;
/// returns how many.
fn partition_front<T: Copy>(v: &mut [T], from: usize, keep: impl Fn(&T) -> bool) -> usize {
    let mut kept = from;
    for i in from..v.len() {
        if keep(&v[i]) {
            // Stable: the entry moves to `kept`, the ones not kept shift right in order.
            v[kept..=i].rotate_right(1);
            kept += 1;
        }
    }
    kept - from
}

/// Remove repeated entries, keeping the first of each (a few dozen entries at most per step).
fn dedup_keep_order<T: PartialEq + Copy>(v: &mut Vec<T>) {
    let mut kept = 0;
    for i in 0..v.len() {
        if !v[..kept].contains(&v[i]) {
            v[kept] = v[i];
            kept += 1;
        }
    }
    v.truncate(kept);
}

fn knot_interval(plan: &HeadPlan, step: usize, j: usize) -> KnotInterval {
    KnotInterval {
        q0: plan.q[step][j],
        v0: plan.qd[step][j],
        q1: plan.q[step + 1][j],
        v1: plan.qd[step + 1][j],
        duration: plan.dt,
        accel: plan.accel_bound[j],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fk::link_poses;
    use crate::panda::{panda, QDD_MAX};
    use nalgebra::Vector3;

    const Q0: [f64; 7] = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
    const Q_MAX3: f64 = crate::panda::Q_MAX[3];

    fn still_knots(q: [f64; 7], steps: usize) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        (vec![q.to_vec(); steps + 1], vec![vec![0.0; 7]; steps + 1])
    }

    fn still_plan(q: [f64; 7], steps: usize) -> HeadPlan {
        let (q, qd) = still_knots(q, steps);
        HeadPlan::new(0.05, q, qd, QDD_MAX.to_vec()).unwrap()
    }

    fn scene_with(obstacles: Vec<OrientedBox>) -> Scene {
        Scene {
            robot: panda(),
            base: Pose::identity(),
            obstacles,
        }
    }

    #[test]
    fn names_the_link_step_and_obstacle_in_conflict() {
        // Joint 1 turns at constant speed 2 rad/s for 0.4 s; a small box sits where the hand
        // is at t = 0.225 s (inside step 4), clear of the arm at the start.
        let steps = 8;
        let (mut q, mut qd) = still_knots(Q0, steps);
        for i in 0..=steps {
            q[i][0] = Q0[0] + 0.1 * i as f64;
            qd[i][0] = 2.0;
        }
        let plan = HeadPlan::new(0.05, q, qd, vec![1.0; 7]).unwrap();
        let mut q_mid = Q0;
        q_mid[0] += 0.45;
        let m = panda();
        let hand = m.link_index("hand").unwrap();
        let poses = link_poses(&m, &Pose::identity(), &q_mid);
        let at = poses[hand].apply(m.links[hand].volumes[0].center());
        let far = OrientedBox::axis_aligned(Vector3::new(-0.6, 0.0, 0.3), Vector3::repeat(0.05)).unwrap();
        let scene = scene_with(vec![far, OrientedBox::axis_aligned(at, Vector3::repeat(0.01)).unwrap()]);
        let v = HeadPlanVerifier::new(scene.clone(), VerifierConfig::default())
            .unwrap()
            .verify(&plan);
        assert!(!v.safe && !v.collision_free && v.limits_ok, "{v:?}");
        assert!(v.conflicts.iter().all(|c| c.obstacle == 1), "{v:?}");
        assert!(v.conflicts.iter().any(|c| c.step == 4 && c.link == "hand"), "{v:?}");
        assert!(!v.conflicts.iter().any(|c| c.step == 0), "{v:?}");
        // The same plan without the box is certified.
        let v = HeadPlanVerifier::new(scene_with(vec![far]), VerifierConfig::default())
            .unwrap()
            .verify(&plan);
        assert!(v.safe, "{v:?}");
    }

    #[test]
    fn flags_speed_position_and_infeasible_knots() {
        let scene = scene_with(vec![]);
        let verifier = HeadPlanVerifier::new(scene.clone(), VerifierConfig::default()).unwrap();
        // Speed over qd_max (2.175 rad/s on joint 0), consistent knots.
        let (mut q, mut qd) = still_knots(Q0, 2);
        for i in 0..=2 {
            q[i][0] = 2.3 * 0.05 * i as f64;
            qd[i][0] = 2.3;
        }
        let fast = HeadPlan::new(0.05, q, qd, QDD_MAX.to_vec()).unwrap();
        let v = verifier.verify(&fast);
        assert!(!v.safe && v.collision_free);
        assert!(v
            .violations
            .iter()
            .any(|x| x.joint == 0 && x.kind == ViolationKind::Velocity));
        // Joint 3 at its upper limit moving up.
        let (mut q, mut qd) = still_knots(Q0, 1);
        q[0][3] = -0.08;
        q[1][3] = -0.08 + 0.05 * 0.5;
        qd[0][3] = 0.5;
        qd[1][3] = 0.5;
        let out = HeadPlan::new(0.05, q, qd, QDD_MAX.to_vec()).unwrap();
        let v = verifier.verify(&out);
        assert!(
            v.violations
                .iter()
                .any(|x| x.joint == 3 && x.kind == ViolationKind::Position),
            "{v:?}"
        );
        // Knots 0.5 rad apart at rest, 0.05 s apart: unreachable with |qdd| <= 15.
        let (mut q, qd) = still_knots(Q0, 1);
        q[1][0] += 0.5;
        let jump = HeadPlan::new(0.05, q, qd, QDD_MAX.to_vec()).unwrap();
        let v = verifier.verify(&jump);
        assert!(
            v.violations
                .iter()
                .any(|x| x.joint == 0 && x.kind == ViolationKind::InfeasibleKnots),
            "{v:?}"
        );
        assert!(!v.safe);
        // A still arm within limits and no obstacles is safe.
        assert!(verifier.verify(&still_plan(Q0, 3)).safe);
    }

    /// Random constant-acceleration plans among boxes at the arm's reach (the README's batch,
    /// smaller): the filter's early stop gives the full verification's verdict, and a plan it
    /// certifies never overlaps a box at 20 times per step under rail-audit's independent
    /// geometry.
    #[test]
    fn random_plans_early_stop_agrees_and_certified_plans_clear_the_audit() {
        use crate::panda::{Q_MAX, Q_MIN};
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
        // (centre, half extents, quaternion w x y z) of each box, for both geometries.
        let boxes: Vec<([f64; 3], [f64; 3], [f64; 4])> = (0..10)
            .map(|_| {
                let (r, th, z) = (
                    rng.gen_range(0.6..0.9),
                    rng.gen_range(-3.1..3.1),
                    rng.gen_range(0.1..0.9),
                );
                let yaw: f64 = rng.gen_range(-3.1..3.1);
                let h = [0; 3].map(|_| rng.gen_range(0.05..0.15));
                let quat = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
                ([r * f64::cos(th), r * f64::sin(th), z], h, quat)
            })
            .collect();
        let obstacles = boxes
            .iter()
            .map(|(c, h, quat)| OrientedBox::from_quaternion(Vector3::from(*c), Vector3::from(*h), *quat).unwrap())
            .collect();
        let scene = scene_with(obstacles);
        let audit_boxes: Vec<_> = boxes
            .iter()
            .map(|(c, h, quat)| rail_audit::obb_from_quaternion(*c, *h, *quat))
            .collect();
        let collides = |q: &[f64]| {
            let q: [f64; 7] = q.try_into().unwrap();
            let links = rail_audit::panda_link_obbs(&q, [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
            links
                .iter()
                .any(|l| audit_boxes.iter().any(|o| rail_audit::obb_overlap(l, o)))
        };
        let full = HeadPlanVerifier::new(scene.clone(), VerifierConfig::default()).unwrap();
        let early_cfg = VerifierConfig {
            stop_at_first: true,
            ..Default::default()
        };
        let early = HeadPlanVerifier::new(scene.clone(), early_cfg).unwrap();
        let (dt, steps) = (0.05, 16);
        let (mut safe, mut unsafe_) = (0, 0);
        for _ in 0..150 {
            let q0: Vec<f64> = (0..7).map(|j| rng.gen_range(Q_MIN[j] + 0.1..Q_MAX[j] - 0.1)).collect();
            let v0: Vec<f64> = (0..7).map(|_| rng.gen_range(-0.5..0.5)).collect();
            let acc: Vec<f64> = (0..7).map(|_| rng.gen_range(-2.0..2.0)).collect();
            let at = |t: f64| -> Vec<f64> { (0..7).map(|j| q0[j] + v0[j] * t + 0.5 * acc[j] * t * t).collect() };
            let q: Vec<Vec<f64>> = (0..=steps).map(|i| at(i as f64 * dt)).collect();
            let qd: Vec<Vec<f64>> = (0..=steps)
                .map(|i| (0..7).map(|j| v0[j] + acc[j] * i as f64 * dt).collect())
                .collect();
            let plan = HeadPlan::new(dt, q, qd, QDD_MAX.to_vec()).unwrap();
            let (v, e) = (full.verify(&plan), early.verify(&plan));
            assert_eq!(v.safe, e.safe, "{v:?} vs {e:?}");
            if v.safe {
                safe += 1;
                for k in 0..=(steps * 20) {
                    let t = k as f64 * dt / 20.0;
                    assert!(!collides(&at(t)), "certified plan collides at t = {t}");
                }
            } else {
                unsafe_ += 1;
            }
        }
        // Both kinds occur, so the agreement is not vacuous.
        assert!(safe >= 20 && unsafe_ >= 20, "{safe} safe, {unsafe_} unsafe");
    }

    /// Joint 3 rising and falling back 6.5 mrad below its upper limit (0.1 rad/s up at the
    /// first knot, down at the second): the whole step's bound crosses the limit (by 0.9
    /// mrad), the bisected windows' bounds stay 0.9 mrad below it. The filter's early stop
    /// must bisect an uncertain finding too, not take it as the verdict.
    #[test]
    fn uncertain_limit_findings_are_bisected_with_early_stop() {
        let (t, v) = (0.05, 0.1);
        let (mut q, mut qd) = still_knots(Q0, 1);
        q[0][3] = Q_MAX3 - 0.0065;
        q[1][3] = Q_MAX3 - 0.0065;
        qd[0][3] = v;
        qd[1][3] = -v;
        let plan = HeadPlan::new(t, q, qd, QDD_MAX.to_vec()).unwrap();
        let verdict = |refine: usize, stop_at_first: bool| {
            let cfg = VerifierConfig {
                refine,
                stop_at_first,
                ..Default::default()
            };
            HeadPlanVerifier::new(scene_with(vec![]), cfg).unwrap().verify(&plan)
        };
        assert!(
            !verdict(0, false).limits_ok,
            "the unbisected bound should cross the limit"
        );
        assert!(verdict(3, false).safe, "{:?}", verdict(3, false));
        assert!(verdict(3, true).safe, "{:?}", verdict(3, true));
    }

    #[test]
    fn early_stop_gives_the_same_verdict() {
        let m = panda();
        let poses = link_poses(&m, &Pose::identity(), &Q0);
        let hand = m.link_index("hand").unwrap();
        let scene = scene_with(vec![OrientedBox::axis_aligned(
            poses[hand].translation,
            Vector3::repeat(0.02),
        )
        .unwrap()]);
        let plan = still_plan(Q0, 4);
        let full = HeadPlanVerifier::new(scene.clone(), VerifierConfig::default())
            .unwrap()
            .verify(&plan);
        let cfg = VerifierConfig {
            stop_at_first: true,
            ..Default::default()
        };
        let early = HeadPlanVerifier::new(scene.clone(), cfg).unwrap().verify(&plan);
        assert_eq!(full.safe, early.safe);
        assert!(!early.safe && early.conflicts.len() == 1 && full.conflicts.len() >= 4);
    }
}
