//! A cheap sound cull before any polynomial zonotope (issue 10): which link-obstacle pairs
//! may meet during a window of joint intervals `q_j in [m_j - h_j, m_j + h_j]`?
//!
//! **The bound.** Move the joints from the mid configuration `m` to any `q` of the box one
//! at a time, root first. Turning joint `j` by `|q_j - m_j| <= h_j` moves every point by at
//! most `h_j` times its distance to joint `j`'s axis, and that distance is fixed by the
//! joints after `j`, which are still at `m` (the joints before `j` move axis and point
//! rigidly). So every point of link `L`'s box over the window lies within
//! `G_L = sum_{j ancestor of L} h_j r_{jL}` of the box at `m`, with `r_{jL}` the largest
//! distance from axis `j` to the box at `m` (centre distance plus the box's half diagonal).
//! The swept link is inside `box_L(m) + ball(G_L)`, tested against each obstacle along
//! the 15 separating-axis candidates (support of the ball: `|n| G_L`), after an AABB check.
//! A pair the ball leaves flagged is tried again with the sweep's shape: joint `j`'s share
//! is a disc normal to its axis, not a ball (`SweptBox`).
//!
//! **Rounding** (the crate's rule, applied to the point forward kinematics). With `u` the
//! unit roundoff and `gamma_3 <= 2 EPS`, a rotation product `fl(R~ M~)` is within
//! `delta_p |M~|_2 + rho |M~ - M|_2 + gamma_3 |R~|_F |M~|_F` of `R M` in the 2-norm, and a
//! translation `fl(t~ + fl(R~ s))` within `eps_p + delta_p |s| + gamma_3 |R~|_F |s| +
//! 2u |t|` of `t + R s`. The model's rotations are orthonormal to `1e-9` (checked here, else
//! the cull is off), so every 2-norm above is at most `1 + 1e-8` over a chain of fewer than
//! 100 links, and a libm rotation `rot(axis, q)` is within `3 * 64 EPS` (Frobenius) of the
//! exact one. Per link this gives constant bounds `delta_L` (orientation) and `eps_L`
//! (position), computed once per robot and doubled; the box corners, the axes and the
//! distances carry them, and every final decision keeps the slack of rule 4. A robot the
//! bounds do not cover (rotations off orthonormal, a chain of 100 links or more, a
//! non-finite window) is not culled: everything goes on to the exact test.

use crate::model::{Joint, Pose, RobotModel};
use nalgebra::{Matrix3, Vector3};
use rail_sets::rodrigues::rotation;
use rail_sets::rounding::{decision_slack, EPS};
use rail_sets::{Interval, OrientedBox};

/// Longest chain the constant error bounds are derived for.
const MAX_CHAIN: usize = 100;
/// Most joints moving one link that [`SweptBox`] handles (others keep the ball).
const MAX_SWEEP: usize = 16;
/// Tolerated orthonormality defect of the model's constant rotations.
const ORTHONORMAL_TOL: f64 = 1e-9;
/// Relative growth covering every operator norm `<= (1 + 1e-9)^100`.
const NORM_GROWTH: f64 = 1e-7;

/// Per-link data fixed by the robot.
#[derive(Clone, Debug)]
struct LinkInfo {
    /// Joint variables moving this link (its ancestors' and its own revolute joints).
    joints: Vec<usize>,
    /// Position and orientation error bounds of the point FK at this link's frame.
    eps: f64,
    delta: f64,
}

/// The robot-dependent part of the cull, built once per verifier.
#[derive(Clone, Debug)]
pub struct Cull {
    links: Vec<LinkInfo>,
    enabled: bool,
}

/// Scratch of one window (reused, so the cull allocates nothing per window).
#[derive(Clone, Debug, Default)]
pub struct CullScratch {
    rot: Vec<Matrix3<f64>>,
    pos: Vec<Vector3<f64>>,
    /// World origin and direction of each joint axis at the mid configuration.
    axis_world: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// `(m_j, h_j)` of each joint interval.
    mid_half: Vec<(f64, f64)>,
}

fn orthonormal(m: &Matrix3<f64>) -> bool {
    m.iter().all(|x| x.is_finite()) && (m.transpose() * m - Matrix3::identity()).norm() <= ORTHONORMAL_TOL
}

impl Cull {
    pub fn new(model: &RobotModel, base: &Pose) -> Self {
        let n = model.links.len();
        let mut enabled =
            n < MAX_CHAIN && orthonormal(base.rotation()) && base.translation().iter().all(|x| x.is_finite());
        // Largest norm any computed frame position can have: the base offset plus every
        // link offset (rotations do not lengthen vectors, up to NORM_GROWTH).
        let mut t_max = base.translation().norm();
        for l in &model.links {
            enabled &= orthonormal(&l.origin.rotation) && l.origin.translation.iter().all(|x| x.is_finite());
            t_max += l.origin.translation.norm();
            for v in &l.volumes {
                enabled &= orthonormal(v.rotation());
            }
        }
        let t_max = t_max * (1.0 + NORM_GROWTH);
        let gamma3 = 2.0 * EPS;
        let frob = 3f64.sqrt() * (1.0 + NORM_GROWTH);
        let rot_err = 3.0 * 64.0 * EPS;
        let mut links: Vec<LinkInfo> = Vec::with_capacity(n);
        for l in &model.links {
            let (mut joints, eps_p, delta_p) = match l.parent {
                Some(p) => (links[p].joints.clone(), links[p].eps, links[p].delta),
                None => (Vec::new(), 0.0, 0.0),
            };
            // Compose the origin (exact constants): rotation and translation rounding.
            let s = l.origin.translation.norm();
            let mut delta = delta_p * (1.0 + NORM_GROWTH) + gamma3 * frob * frob;
            let eps = eps_p + delta_p * s + gamma3 * frob * s + EPS * t_max;
            if let Joint::Revolute { index, .. } = l.joint {
                // Then the libm joint rotation.
                delta = delta * (1.0 + NORM_GROWTH) + (1.0 + NORM_GROWTH) * rot_err + gamma3 * frob * frob;
                joints.push(index);
            }
            links.push(LinkInfo {
                joints,
                eps: 2.0 * eps,
                delta: 2.0 * delta,
            });
        }
        Cull { links, enabled }
    }

    /// Link-obstacle pairs `(link, obstacle, overlaps_at_mid)` that may meet over the window
    /// `joints`, into `out` (cleared first). Pairs not listed are certainly apart for every
    /// configuration in the window. `overlaps_at_mid`: the link box at the mid
    /// configuration itself meets the obstacle (no separating axis among the 15), so any
    /// enclosure of the window meets it too and the exact test would only confirm it.
    /// With `among`, only those `(link, obstacle)` pairs are tested (the others are left out
    /// of `out`).
    #[allow(clippy::too_many_arguments)]
    pub fn flagged_pairs(
        &self,
        model: &RobotModel,
        base: &Pose,
        obstacles: &[OrientedBox],
        obstacle_hulls: &[[Interval; 3]],
        joints: &[Interval],
        among: Option<&[(usize, usize, bool)]>,
        scratch: &mut CullScratch,
        out: &mut Vec<(usize, usize, bool)>,
    ) {
        out.clear();
        let wanted = |li: usize, oi: usize| among.is_none_or(|a| a.iter().any(|p| (p.0, p.1) == (li, oi)));
        let wanted_link = |li: usize| among.is_none_or(|a| a.iter().any(|p| p.0 == li));
        let all = |out: &mut Vec<(usize, usize, bool)>| {
            for (li, l) in model.links.iter().enumerate() {
                if !l.volumes.is_empty() {
                    out.extend((0..obstacles.len()).filter(|&o| wanted(li, o)).map(|o| (li, o, false)));
                }
            }
        };
        scratch.mid_half.clear();
        scratch
            .mid_half
            .extend(joints.iter().map(|q| rail_sets::arc::mid_half(*q)));
        let mid_half = &scratch.mid_half;
        if !self.enabled || mid_half.iter().any(|(m, h)| !(m.is_finite() && h.is_finite())) {
            return all(out);
        }
        let hull_mag = Vector3::from_fn(|k, _| obstacle_hulls.iter().fold(0.0f64, |m, h| m.max(h[k].mag())));
        // Point forward kinematics at the mid configuration, with the axes in the world.
        scratch.axis_world.clear();
        scratch
            .axis_world
            .resize(joints.len(), (Vector3::zeros(), Vector3::zeros()));
        // Links are in topological order: the chain is followed up to the last link asked for.
        let end = among.map_or(model.links.len(), |a| a.iter().map(|p| p.0 + 1).max().unwrap_or(0));
        point_fk(
            &model.links[..end],
            base,
            |j| mid_half[j].0,
            &mut scratch.rot,
            &mut scratch.pos,
            Some(&mut scratch.axis_world),
        );
        for (li, l) in model.links[..end].iter().enumerate() {
            if !wanted_link(li) {
                continue;
            }
            let info = &self.links[li];
            for vol in &l.volumes {
                let (c, axes, slack) = placed_box(info, &scratch.rot[li], &scratch.pos[li], vol);
                let h = vol.half_extents();
                let half_diag = h.norm();
                let mut grow = slack;
                for &j in &info.joints {
                    let (o, w) = &scratch.axis_world[j];
                    grow += mid_half[j].1 * (centre_reach(info, &c, o, w, half_diag, slack) + half_diag);
                }
                let grow = grow * (1.0 + NORM_GROWTH) + f64::MIN_POSITIVE;
                // Built when a pair first needs it (most volumes never do).
                let mut swept: Option<Option<SweptBox>> = None;
                if !grow.is_finite() {
                    out.extend((0..obstacles.len()).filter(|&o| wanted(li, o)).map(|o| (li, o, false)));
                    continue;
                }
                let ext = axes.abs() * h + Vector3::repeat(grow);
                // One slack per axis for every obstacle: the rule-4 slack of the largest
                // magnitude among them (the slack grows with the magnitude, so it covers each).
                let ca = c.abs() + ext;
                let s = Vector3::from_fn(|k, _| decision_slack(4, ca[k] + hull_mag[k]));
                let (lo, hi) = (c - ext - s, c + ext + s);
                for (oi, (obs, hull)) in obstacles.iter().zip(obstacle_hulls).enumerate() {
                    // All three axes without branches (`|`, not `||`): most pairs are apart,
                    // and this loop runs for every link volume and obstacle of every window.
                    let mut apart_aabb = false;
                    for k in 0..3 {
                        apart_aabb |= (lo[k] > hull[k].hi()) | (hi[k] < hull[k].lo());
                    }
                    if apart_aabb || !wanted(li, oi) {
                        continue;
                    }
                    match separated(&c, &axes, h, grow, obs) {
                        Separation::Grown => {}
                        // The ball over-covers the sweep: each joint moves the box across
                        // its axis only (a second, costlier test, for the pairs the ball
                        // leaves flagged).
                        Separation::AtMid(candidates) => {
                            let sw = swept.get_or_insert_with(|| {
                                SweptBox::new(info, (&c, &axes, h, slack), &scratch.axis_world, mid_half)
                            });
                            if !sw.as_ref().is_some_and(|sw| sw.apart_from(obs, candidates)) {
                                out.push((li, oi, false))
                            }
                        }
                        Separation::None => out.push((li, oi, true)),
                    }
                }
            }
        }
    }
}

/// Frames of every link at exact joint values, from [`Cull::knot_frames`].
#[derive(Clone, Debug, Default)]
pub struct KnotFrames {
    rot: Vec<Matrix3<f64>>,
    pos: Vec<Vector3<f64>>,
    /// The error bounds hold (the cull is enabled and every joint value is finite).
    valid: bool,
}

impl Cull {
    /// Point forward kinematics at the joint values `q` (a knot of a plan: a configuration
    /// every admissible trajectory passes through), into `out`.
    pub fn knot_frames(&self, model: &RobotModel, base: &Pose, q: &[f64], out: &mut KnotFrames) {
        out.valid = self.enabled && q.len() == model.n_joints && q.iter().all(|x| x.is_finite());
        if out.valid {
            point_fk(&model.links, base, |j| q[j], &mut out.rot, &mut out.pos, None);
        }
    }

    /// Does some volume of link `link`, at the configuration of `frames`, certainly overlap
    /// `obs`? "Certainly": a point is found inside both with margins that cover the rounding of
    /// the frames ([`Cull::new`]'s bounds) and of the test itself. No is not a claim of
    /// separation (the points tried are a heuristic); yes is exact: any sound enclosure of a
    /// window containing that configuration meets `obs`.
    pub fn certainly_overlaps(&self, model: &RobotModel, frames: &KnotFrames, link: usize, obs: &OrientedBox) -> bool {
        if !frames.valid {
            return false;
        }
        let info = &self.links[link];
        model.links[link].volumes.iter().any(|vol| {
            let (c, axes, slack) = placed_box(info, &frames.rot[link], &frames.pos[link], vol);
            let h = vol.half_extents();
            // Inside the link box as computed, by more than twice the frame error and the
            // orthonormality defect of `axes` (so inside the exact box too), and the rounding
            // of the local coordinates.
            let in_link = |p: &Vector3<f64>| {
                let d = p - c;
                let m = 2.0 * slack
                    + (info.delta + NORM_GROWTH) * (d.norm() + h.norm())
                    + decision_slack(8, p.norm() + c.norm());
                let u = axes.transpose() * d;
                (0..3).all(|k| u[k].abs() + m < h[k])
            };
            let (oc, ro, ho) = (obs.center(), obs.rotation(), obs.half_extents());
            let in_obs = |p: &Vector3<f64>| {
                let m = decision_slack(8, p.norm() + oc.norm());
                let u = ro.transpose() * (p - oc);
                (0..3).all(|k| u[k].abs() + m < ho[k])
            };
            // The point of each box nearest the other's centre, kept a little inside it.
            let pull = |u: Vector3<f64>, half: &Vector3<f64>| {
                Vector3::from_fn(|k, _| {
                    let lim = (half[k] * (1.0 - 1e-6) - 1e-9).max(0.0);
                    u[k].clamp(-lim, lim)
                })
            };
            let near_obs = oc + ro * pull(ro.transpose() * (c - oc), ho);
            let near_link = c + axes * pull(axes.transpose() * (oc - c), h);
            [c, *oc, near_obs, near_link].iter().any(|p| in_link(p) && in_obs(p))
        })
    }
}

/// Point forward kinematics with the joint angles `angle(j)`: the frame of each of `links` (a
/// prefix of the model's, in its topological order) into `rot`, `pos` (cleared first) and,
/// with `axis_world`, each joint's axis (origin, direction) in the world. The products are the
/// ones [`Cull::new`]'s error bounds are derived for.
fn point_fk(
    links: &[crate::model::Link],
    base: &Pose,
    angle: impl Fn(usize) -> f64,
    rot: &mut Vec<Matrix3<f64>>,
    pos: &mut Vec<Vector3<f64>>,
    mut axis_world: Option<&mut Vec<(Vector3<f64>, Vector3<f64>)>>,
) {
    rot.clear();
    pos.clear();
    for l in links {
        let (rp, tp) = match l.parent {
            Some(p) => (rot[p], pos[p]),
            None => (*base.rotation(), *base.translation()),
        };
        let mut r = rp * l.origin.rotation;
        let t = tp + rp * l.origin.translation;
        if let Joint::Revolute { axis, index } = l.joint {
            if axis == Vector3::z() {
                // DH joints turn about their frame's z: `r Rz(q)` changes two columns, each
                // entry one rounded sum of two rounded products (within the gamma_3 bound of
                // `Cull::new`), and cos, sin are libm's (within its rotation error bound).
                if let Some(aw) = axis_world.as_deref_mut() {
                    aw[index] = (t, r.column(2).into_owned());
                }
                let (s, c) = angle(index).sin_cos();
                let (c0, c1) = (r.column(0).into_owned(), r.column(1).into_owned());
                r.set_column(0, &(c0 * c + c1 * s));
                r.set_column(1, &(c1 * c - c0 * s));
            } else {
                if let Some(aw) = axis_world.as_deref_mut() {
                    aw[index] = (t, r * axis);
                }
                r *= rotation(&axis, angle(index));
            }
        }
        rot.push(r);
        pos.push(t);
    }
}

/// A link box placed by its link's frame `(r, t)`: centre, axes, and the bound on how far
/// any of its points may be from the exact ones (frame error, plus the products placing
/// the box).
fn placed_box(
    info: &LinkInfo,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    vol: &OrientedBox,
) -> (Vector3<f64>, Matrix3<f64>, f64) {
    let c = t + r * vol.center();
    let axes = r * vol.rotation();
    let lever = vol.center().norm() + vol.half_extents().norm();
    let slack = info.eps + info.delta * lever + 4.0 * EPS * (lever + c.norm());
    (c, axes, slack)
}

/// What the separating-axis test found for a link box and an obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Separation {
    /// `box(c, axes, h) + ball(g)` is certainly apart from the obstacle: the pair is clear.
    Grown,
    /// Only the box itself (`g = 0`, the mid configuration) is certainly apart, along the
    /// axes of this mask ([`Axes::of`]'s order).
    AtMid(u16),
    /// Neither: no axis among the 15 separates even the box at the mid configuration.
    None,
}

/// Is `box(c, axes, h) + ball(g)` certainly apart from `obs` along one of the 15 axes, and if
/// not, is `box(c, axes, h)` itself? One pass: each axis's sums are shared by the two tests
/// (the same operations, in the same order, as two separate passes would do).
fn separated(c: &Vector3<f64>, axes: &Matrix3<f64>, h: &Vector3<f64>, g: f64, obs: &OrientedBox) -> Separation {
    let ro = obs.rotation();
    let ho = obs.half_extents();
    let d = c - obs.center();
    let cm = c.abs() + obs.center().abs();
    // (grown box apart, bare box apart) along `n`.
    let test = |n: Vector3<f64>| -> (bool, bool) {
        let nn = n.norm();
        if !(nn > 1e-9) {
            return (false, false);
        }
        let lhs = n.dot(&d).abs();
        let (mut rhs_g, mut rhs_0) = (nn * g, 0.0);
        for k in 0..3 {
            let s = n.dot(&axes.column(k)).abs() * h[k] + n.dot(&ro.column(k)).abs() * ho[k];
            rhs_g += s;
            rhs_0 += s;
        }
        let na = n.abs().dot(&cm);
        (
            lhs > rhs_g + decision_slack(16, na + rhs_g),
            lhs > rhs_0 + decision_slack(16, na + rhs_0),
        )
    };
    let mut at_mid = 0u16;
    for (i, n) in Axes::of(axes, ro).enumerate() {
        let (grown, bare) = test(n);
        if grown {
            return Separation::Grown;
        }
        at_mid |= u16::from(bare) << i;
    }
    if at_mid != 0 {
        Separation::AtMid(at_mid)
    } else {
        Separation::None
    }
}

/// The 15 candidate separating axes of two boxes, in a fixed order: each obstacle face
/// normal then the link box's, then the 9 edge cross products.
struct Axes<'a> {
    link: &'a Matrix3<f64>,
    obstacle: &'a Matrix3<f64>,
    next: usize,
}

impl<'a> Axes<'a> {
    fn of(link: &'a Matrix3<f64>, obstacle: &'a Matrix3<f64>) -> Self {
        Axes {
            link,
            obstacle,
            next: 0,
        }
    }
}

impl Iterator for Axes<'_> {
    type Item = Vector3<f64>;
    fn next(&mut self) -> Option<Vector3<f64>> {
        let i = self.next;
        self.next += 1;
        match i {
            0..6 if i.is_multiple_of(2) => Some(self.obstacle.column(i / 2).into_owned()),
            0..6 => Some(self.link.column(i / 2).into_owned()),
            6..15 => Some(self.link.column((i - 6) / 3).cross(&self.obstacle.column((i - 6) % 3))),
            _ => None,
        }
    }
}

/// The computed axes' direction error bound (the frame error, `|w| != 1` included).
fn axis_err(info: &LinkInfo) -> f64 {
    info.delta + NORM_GROWTH + 16.0 * EPS
}

/// Distance of a box's centre `c` (placed with error `slack`) to the axis `(o, w)`, plus the
/// error of computing it (`|w| = 1` up to the frame error).
#[inline]
fn centre_reach(
    info: &LinkInfo,
    c: &Vector3<f64>,
    o: &Vector3<f64>,
    w: &Vector3<f64>,
    half_diag: f64,
    slack: f64,
) -> f64 {
    let d = c - o;
    // |d|_1 >= |d|_2: an upper bound without a square root (it only scales the error term).
    let len = d.abs().sum() + half_diag;
    d.cross(w).norm() + 2.0 * (info.eps + slack) + axis_err(info) * len
}

/// A link box at the mid configuration and how the window's joints sweep it.
///
/// The sweep (module bound, joints moved root first): turning joint `j` moves every point of
/// the box by at most `g_j = h_j r_j` *across its axis at that moment*, whose direction is the
/// mid configuration's `w_j` turned by the joints before it, by at most the sum of their
/// half-widths (angles of rotations add along a product), plus the computed axis's error:
/// `t_j` bounds `|w'_j - w_j|`. The moved box is inside `box(c, axes, h) + ball(slack) + sum_j
/// D_j`, `D_j` a disc of radius `g_j` normal to `w'_j`, whose support along `n` is `g_j |n x
/// w'_j| <= g_j min(|n|, |n x w_j| + |n| t_j)`. Here `r_j` is the centre's reach plus the box's
/// exact extent across the axis, the largest `|x x w_j|` over its points `x` (from the centre),
/// at a corner (a convex function); opposite corners give the same value, so four sums. The
/// ball of [`separated`] takes the half diagonal for that extent and `|n|` for `|n x w'_j|`.
struct SweptBox {
    c: Vector3<f64>,
    axes: Matrix3<f64>,
    h: Vector3<f64>,
    slack: f64,
    n: usize,
    g: [f64; MAX_SWEEP],
    axis: [Vector3<f64>; MAX_SWEEP],
    tilt: [f64; MAX_SWEEP],
}

impl SweptBox {
    /// The box `(c, axes, h)` placed with error `slack` on link `info`, over the window
    /// `mid_half` (axes from the point kinematics at its mid configuration); `None` for a link
    /// moved by more than [`MAX_SWEEP`] joints.
    fn new(
        info: &LinkInfo,
        (c, axes, h, slack): (&Vector3<f64>, &Matrix3<f64>, &Vector3<f64>, f64),
        axis_world: &[(Vector3<f64>, Vector3<f64>)],
        mid_half: &[(f64, f64)],
    ) -> Option<Self> {
        if info.joints.len() > MAX_SWEEP {
            return None;
        }
        let mut sw = SweptBox {
            c: *c,
            axes: *axes,
            h: *h,
            slack,
            n: info.joints.len(),
            g: [0.0; MAX_SWEEP],
            axis: [Vector3::zeros(); MAX_SWEEP],
            tilt: [0.0; MAX_SWEEP],
        };
        let half_diag = h.norm();
        // Sum of the half-widths of the joints before `j` on the chain.
        let mut turned = 0.0;
        for (k, &j) in info.joints.iter().enumerate() {
            let (o, w) = &axis_world[j];
            let v: [Vector3<f64>; 3] = std::array::from_fn(|i| axes.column(i).cross(w) * h[i]);
            // The four corner sums, and their rounding.
            let across = [
                v[0] + v[1] + v[2],
                v[0] + v[1] - v[2],
                v[0] - v[1] + v[2],
                v[0] - v[1] - v[2],
            ]
            .iter()
            .fold(0.0f64, |m, x| m.max(x.norm()))
                + 16.0 * EPS * h.sum();
            let hj = mid_half[j].1;
            sw.g[k] = hj * (centre_reach(info, c, o, w, half_diag, slack) + across.min(half_diag));
            sw.axis[k] = *w;
            sw.tilt[k] = turned + axis_err(info);
            turned += hj;
        }
        Some(sw)
    }

    /// Support along `n` (`|n| = nn`) of `ball(slack) + sum_j D_j`, rounded up (the cross
    /// product's rounding, `16 EPS |n|`, joins `t_j`; `1 + NORM_GROWTH` covers the sums').
    fn sweep_support(&self, n: &Vector3<f64>, nn: f64) -> f64 {
        let mut sweep = self.slack * nn;
        for k in 0..self.n {
            let across = n.cross(&self.axis[k]).norm() + nn * (self.tilt[k] + 16.0 * EPS);
            sweep += self.g[k] * across.min(nn);
        }
        (sweep * (1.0 + NORM_GROWTH) + f64::MIN_POSITIVE) * (1.0 + NORM_GROWTH)
    }

    /// Is the swept box certainly apart from `obs` along one of the 15 axes? Only the axes in
    /// `candidates` are tried ([`Axes::of`]'s order): those along which the box at the mid
    /// configuration is apart (no other can separate the swept box, which contains it).
    fn apart_from(&self, obs: &OrientedBox, candidates: u16) -> bool {
        let (ro, ho) = (obs.rotation(), obs.half_extents());
        let d = self.c - obs.center();
        let cm = self.c.abs() + obs.center().abs();
        let apart = |n: Vector3<f64>| -> bool {
            let nn = n.norm();
            if !(nn > 1e-9) {
                return false;
            }
            let mut rhs = self.sweep_support(&n, nn);
            for k in 0..3 {
                rhs += n.dot(&self.axes.column(k)).abs() * self.h[k] + n.dot(&ro.column(k)).abs() * ho[k];
            }
            let na = n.abs().dot(&cm);
            n.dot(&d).abs() > rhs + decision_slack(16, na + rhs)
        };
        Axes::of(&self.axes, ro)
            .enumerate()
            .any(|(i, n)| candidates >> i & 1 == 1 && apart(n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fk::link_poses;
    use crate::panda::panda;
    use proptest::prelude::*;

    fn point_in_obb(p: &Vector3<f64>, b: &OrientedBox) -> bool {
        let l = b.rotation().transpose() * (p - b.center());
        (0..3).all(|k| l[k].abs() <= b.half_extents()[k])
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        /// Soundness: a point of a link box, at a configuration inside the window, that lies in
        /// an obstacle forces that pair to be flagged. Obstacles are small boxes placed at a
        /// sampled link point (so every case has real contacts) plus random ones.
        #[test]
        fn sampled_contacts_are_always_flagged(center in proptest::array::uniform7(-2.5f64..2.5),
                                               width in proptest::array::uniform7(0.0f64..0.5),
                                               t in proptest::collection::vec(0.0f64..=1.0, 7),
                                               u in proptest::array::uniform3(-1.0f64..=1.0),
                                               link in 0usize..10,
                                               jitter in proptest::array::uniform3(-0.05f64..0.05),
                                               size in 0.0f64..0.05) {
            let m = panda();
            let base = Pose::identity();
            let joints: Vec<Interval> = (0..7).map(|i| Interval::new(center[i] - width[i], center[i] + width[i])).collect();
            let q: Vec<f64> = (0..7).map(|i| joints[i].lo() + t[i] * joints[i].width()).collect();
            let poses = link_poses(&m, &base, &q);
            let li = (0..m.links.len()).filter(|&i| !m.links[i].volumes.is_empty()).nth(link % 9).unwrap();
            let vol = &m.links[li].volumes[0];
            let local = vol.center() + vol.rotation() * Vector3::new(u[0] * vol.half_extents().x, u[1] * vol.half_extents().y, u[2] * vol.half_extents().z);
            let p = poses[li].apply(&local);
            let obstacles = vec![
                OrientedBox::axis_aligned(p + Vector3::from(jitter), Vector3::repeat(size)).unwrap(),
                OrientedBox::from_quaternion(p, Vector3::new(size, 0.0, 2.0 * size), [0.3, 0.1, -0.7, 0.2]).unwrap(),
            ];
            let hulls: Vec<_> = obstacles.iter().map(|o| o.aabb()).collect();
            let cull = Cull::new(&m, &base);
            let mut out = Vec::new();
            cull.flagged_pairs(&m, &base, &obstacles, &hulls, &joints, None, &mut CullScratch::default(), &mut out);
            for (oi, o) in obstacles.iter().enumerate() {
                if point_in_obb(&p, o) {
                    prop_assert!(out.iter().any(|f| (f.0, f.1) == (li, oi)), "link {} obstacle {oi} missed", m.links[li].name);
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        /// A certain overlap at a configuration is an overlap for rail-audit's independent
        /// kinematics and exact box test; and the test is not empty: a box around a point deep
        /// in a link is found.
        #[test]
        fn certain_overlaps_are_overlaps(q in proptest::array::uniform7(-2.5f64..2.5),
                                         link in 0usize..9,
                                         u in proptest::array::uniform3(-1.0f64..=1.0),
                                         offset in proptest::array::uniform3(-0.3f64..0.3),
                                         half in proptest::array::uniform3(0.0f64..0.15),
                                         quat in proptest::array::uniform4(-1.0f64..1.0)) {
            let m = panda();
            let base = Pose::identity();
            let cull = Cull::new(&m, &base);
            let mut frames = KnotFrames::default();
            cull.knot_frames(&m, &base, &q, &mut frames);
            let links: Vec<usize> = (0..m.links.len()).filter(|&i| !m.links[i].volumes.is_empty()).collect();
            let li = links[link];
            let poses = link_poses(&m, &base, &q);
            let vol = &m.links[li].volumes[0];
            let local = vol.center() + vol.rotation() * Vector3::new(u[0] * vol.half_extents().x, u[1] * vol.half_extents().y, u[2] * vol.half_extents().z);
            let p = poses[li].apply(&local);
            let wxyz = if quat.iter().map(|x| x * x).sum::<f64>() > 1e-3 { quat } else { [1.0, 0.0, 0.0, 0.0] };
            let centre = p + Vector3::from(offset);
            let obs = OrientedBox::from_quaternion(centre, Vector3::from(half), wxyz).unwrap();
            let audit_links = rail_audit::panda_link_obbs(&q, [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
            let k = rail_audit::LINK_NAMES.iter().position(|n| *n == m.links[li].name).unwrap();
            let audit_obs = rail_audit::obb_from_quaternion(centre.into(), half, wxyz);
            if cull.certainly_overlaps(&m, &frames, li, &obs) {
                prop_assert!(rail_audit::obb_overlap(&audit_links[k], &audit_obs), "link {} obstacle {obs:?}", m.links[li].name);
            }
            // A box of 1 cm around the link's centre overlaps it for sure.
            let at = poses[li].apply(vol.center());
            let inside = OrientedBox::axis_aligned(at, Vector3::repeat(0.01)).unwrap();
            prop_assert!(cull.certainly_overlaps(&m, &frames, li, &inside), "link {}", m.links[li].name);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        /// Soundness of the sweep bound (`SweptBox`): every corner of a link box, at
        /// configurations sampled in the window (most at the window's corners, where the
        /// motion is largest), lies within the sweep's support along `n`: a random direction,
        /// a joint's axis at the mid configuration (where a turned axis matters most), or the
        /// direction a box corner moves in when that joint turns (where the bound is
        /// tightest). One to three joints move (`moving`), so no other joint's share hides
        /// an error. The corners come from `link_poses` (not the cull's point kinematics);
        /// 1e-12 m covers their rounding.
        #[test]
        fn swept_boxes_stay_inside_the_sweep_support(center in proptest::array::uniform7(-2.5f64..2.5),
                                                      width in proptest::array::uniform7(0.0f64..0.6),
                                                      moving in proptest::collection::vec(0usize..7, 1..=3),
                                                      link in 0usize..9,
                                                      pick in 0usize..7,
                                                      how in 0usize..3,
                                                      corner_pick in 0usize..8,
                                                      dir in proptest::array::uniform3(-1.0f64..=1.0),
                                                      ts in proptest::collection::vec(proptest::array::uniform7(0.0f64..=1.0), 8)) {
            let m = panda();
            let base = Pose::identity();
            let cull = Cull::new(&m, &base);
            let joints: Vec<Interval> = (0..7)
                .map(|i| Interval::centered(center[i], if moving.contains(&i) { width[i] } else { 0.0 }))
                .collect();
            let mid_half: Vec<(f64, f64)> = joints.iter().map(|q| rail_sets::arc::mid_half(*q)).collect();
            let (mut rot, mut pos, mut axis_world) = (Vec::new(), Vec::new(), vec![(Vector3::zeros(), Vector3::zeros()); 7]);
            point_fk(&m.links, &base, |j| mid_half[j].0, &mut rot, &mut pos, Some(&mut axis_world));
            let li = (0..m.links.len()).filter(|&i| !m.links[i].volumes.is_empty()).nth(link).unwrap();
            let (info, vol) = (&cull.links[li], &m.links[li].volumes[0]);
            let (c, axes, slack) = placed_box(info, &rot[li], &pos[li], vol);
            let h = vol.half_extents();
            let sw = SweptBox::new(info, (&c, &axes, h, slack), &axis_world, &mid_half).unwrap();
            let corner_of = |pose: &Pose, corner: usize| {
                let sign = |b: usize| if corner >> b & 1 == 1 { 1.0 } else { -1.0 };
                pose.apply(&(vol.center() + vol.rotation() * Vector3::new(sign(0) * h.x, sign(1) * h.y, sign(2) * h.z)))
            };
            let j = moving[pick % moving.len()];
            let (o, w) = axis_world[j];
            let n = match how {
                0 if info.joints.contains(&j) => w,
                1 => w.cross(&(corner_of(&Pose { rotation: rot[li], translation: pos[li] }, corner_pick) - o)),
                _ => Vector3::from(dir),
            };
            prop_assume!(n.norm() > 1e-3);
            let mut bound = n.dot(&c) + sw.sweep_support(&n, n.norm());
            for k in 0..3 {
                bound += n.dot(&axes.column(k)).abs() * h[k];
            }
            for t in &ts {
                let q: Vec<f64> = (0..7).map(|i| {
                    let s = if t[i] < 0.3 { 0.0 } else if t[i] > 0.7 { 1.0 } else { (t[i] - 0.3) / 0.4 };
                    joints[i].lo() + s * joints[i].width()
                }).collect();
                let pose = link_poses(&m, &base, &q)[li];
                for corner in 0..8 {
                    let x = corner_of(&pose, corner);
                    prop_assert!(n.dot(&x) <= bound + 1e-12, "link {} corner {corner}: {} > {bound}", m.links[li].name, n.dot(&x));
                }
            }
        }
    }

    /// The sweep's tilt term is needed: the Panda upright, joints 1 and 2 turning by +-0.4
    /// rad; along joint 2's axis at the mid configuration, joint 2's own disc has no extent
    /// without the tilt (its axis turned by joint 1), and the hand's corners go past that
    /// bound, while the bound with the tilt holds.
    #[test]
    fn the_tilt_of_an_axis_turned_by_earlier_joints_is_needed() {
        let m = panda();
        let base = Pose::identity();
        let cull = Cull::new(&m, &base);
        let mut center = [0.0; 7];
        center[3] = -0.3;
        let joints: Vec<Interval> = (0..7)
            .map(|i| Interval::centered(center[i], if i < 2 { 0.4 } else { 0.0 }))
            .collect();
        let mid_half: Vec<(f64, f64)> = joints.iter().map(|q| rail_sets::arc::mid_half(*q)).collect();
        let (mut rot, mut pos, mut axis_world) =
            (Vec::new(), Vec::new(), vec![(Vector3::zeros(), Vector3::zeros()); 7]);
        point_fk(
            &m.links,
            &base,
            |j| mid_half[j].0,
            &mut rot,
            &mut pos,
            Some(&mut axis_world),
        );
        let li = m.link_index("hand").unwrap();
        let (info, vol) = (&cull.links[li], &m.links[li].volumes[0]);
        let (c, axes, slack) = placed_box(info, &rot[li], &pos[li], vol);
        let h = vol.half_extents();
        let sw = SweptBox::new(info, (&c, &axes, h, slack), &axis_world, &mid_half).unwrap();
        let n = axis_world[1].1;
        let bound = |sw: &SweptBox| {
            let mut b = n.dot(&c) + sw.sweep_support(&n, n.norm());
            for k in 0..3 {
                b += n.dot(&axes.column(k)).abs() * h[k];
            }
            b
        };
        let untilted = SweptBox {
            tilt: [0.0; MAX_SWEEP],
            ..SweptBox::new(info, (&c, &axes, h, slack), &axis_world, &mid_half).unwrap()
        };
        let mut highest = f64::NEG_INFINITY;
        for a in [-0.4, 0.4] {
            for b in [-0.4, 0.4] {
                let mut q = center;
                q[0] += a;
                q[1] += b;
                let pose = link_poses(&m, &base, &q)[li];
                for corner in 0..8 {
                    let sign = |k: usize| if corner >> k & 1 == 1 { 1.0 } else { -1.0 };
                    let local =
                        vol.center() + vol.rotation() * Vector3::new(sign(0) * h.x, sign(1) * h.y, sign(2) * h.z);
                    highest = highest.max(n.dot(&pose.apply(&local)));
                }
            }
        }
        assert!(highest <= bound(&sw), "{highest} > {}", bound(&sw));
        assert!(highest > bound(&untilted), "{highest} <= {}", bound(&untilted));
    }

    #[test]
    fn knot_frames_refuse_non_finite_joints() {
        let m = panda();
        let base = Pose::identity();
        let cull = Cull::new(&m, &base);
        let mut frames = KnotFrames::default();
        let mut q = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
        q[2] = f64::NAN;
        cull.knot_frames(&m, &base, &q, &mut frames);
        let hand = m.link_index("hand").unwrap();
        let everywhere = OrientedBox::axis_aligned(Vector3::zeros(), Vector3::repeat(10.0)).unwrap();
        assert!(!cull.certainly_overlaps(&m, &frames, hand, &everywhere));
    }

    #[test]
    fn far_obstacles_are_culled_and_non_finite_windows_are_not() {
        let m = panda();
        let base = Pose::identity();
        let q = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
        let joints: Vec<Interval> = q.iter().map(|&x| Interval::centered(x, 0.01)).collect();
        let far = vec![OrientedBox::axis_aligned(Vector3::new(3.0, 3.0, 3.0), Vector3::repeat(0.1)).unwrap()];
        let hulls: Vec<_> = far.iter().map(|o| o.aabb()).collect();
        let cull = Cull::new(&m, &base);
        let mut out = Vec::new();
        let mut s = CullScratch::default();
        cull.flagged_pairs(&m, &base, &far, &hulls, &joints, None, &mut s, &mut out);
        assert!(out.is_empty(), "{out:?}");
        let mut wide = joints.clone();
        wide[0] = Interval::ENTIRE;
        cull.flagged_pairs(&m, &base, &far, &hulls, &wide, None, &mut s, &mut out);
        assert_eq!(out.len(), 9, "every link with a volume is flagged: {out:?}");
        // The growth is real: a box 0.3 m beyond the hand is culled at rest, not when joint 1
        // may turn by 0.5 rad.
        let poses = link_poses(&m, &base, &q);
        let hand = m.link_index("hand").unwrap();
        let near = poses[hand].apply(&Vector3::new(0.0, 0.0, 0.0)) + Vector3::new(0.0, 0.3, 0.0);
        let obs = vec![OrientedBox::axis_aligned(near, Vector3::repeat(0.02)).unwrap()];
        let hulls: Vec<_> = obs.iter().map(|o| o.aabb()).collect();
        let still: Vec<Interval> = q.iter().map(|&x| Interval::point(x)).collect();
        cull.flagged_pairs(&m, &base, &obs, &hulls, &still, None, &mut s, &mut out);
        assert!(!out.iter().any(|f| (f.0, f.1) == (hand, 0)), "{out:?}");
        let mut turning = still.clone();
        turning[0] = Interval::centered(q[0], 0.5);
        cull.flagged_pairs(&m, &base, &obs, &hulls, &turning, None, &mut s, &mut out);
        assert!(out.contains(&(hand, 0, false)), "{out:?}");
        // A box on the hand overlaps at mid: confirmed without a zonotope.
        let on = vec![OrientedBox::axis_aligned(poses[hand].apply(&Vector3::zeros()), Vector3::repeat(0.01)).unwrap()];
        let hulls: Vec<_> = on.iter().map(|o| o.aabb()).collect();
        cull.flagged_pairs(&m, &base, &on, &hulls, &turning, None, &mut s, &mut out);
        assert!(out.contains(&(hand, 0, true)), "{out:?}");
    }
}
