//! Reachable sets of the arm family over time windows, with `k` kept as dependent
//! (sliceable) factors through the forward occupancy (paper Thm. 3; ARMTD Sec. V).
//!
//! On a window `[t0, t1]` inside one phase, joint `j`'s angle is `a_j(t) + b_j(t) k_j` with
//! `k_j = c_j + r_j kappa_j`, `kappa_j in [-1, 1]`. Writing it as
//! `theta_j + g_j kappa_j + e_j eps_j` (`g_j = r_j b_mid`, `eps_j` a time factor collecting the
//! motion inside the window and the spread of `b` over it), the second-order Taylor
//! enclosure of `(cos, sin)` about `theta_j` (the angle-factor enclosure of rail-sets'
//! `arc_taylor`, here in the two factors) is
//! `m + m_perp d - m d^2 / 2 + remainder`, `d = g kappa + e eps`, `|remainder| <= |m| h^4/24 +
//! |m_perp| h^3/6` with `h = |g| + e`. Rodrigues (Lemma 2) and the chain product keep both
//! factors; at the end, terms in `kappa` alone are the sliceable part `c(kappa)` of a link's
//! set and everything else (terms with `eps`, reduced terms, remainders) is bounded by
//! non-sliceable generators, as in ARMTD. Factor ids: `kappa_j = 3j`, `eps_j = 3j + 1`,
//! `3j + 2` for the rectangle of Lemma 1 when a window's arc is too long for Taylor.
//!
//! These sets guide the search only; the verifier certifies the plan.

use super::family::ArmFamily;
use nalgebra::{Matrix3, Vector2, Vector3};
use rail_robot::cull::{Cull, CullScratch};
use rail_robot::{Joint, Pose, RobotModel};
use rail_sets::arc::arc_rectangle;
use rail_sets::rodrigues::rotation_set;
use rail_sets::{Interval, MatPolyZonotope, OrientedBox, Poly, PolyZonotope3, SparsePolyZonotope, Zonotope};

/// Beyond this half span the Taylor remainder outgrows Lemma 1's rectangle.
const TAYLOR_MAX_HALF_SPAN: f64 = 0.8;

/// Sizes kept through the chain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReachConfig {
    /// Dependent terms kept in each rotation set and position after every joint.
    pub max_dep_terms: usize,
    /// Independent generators kept in each position set.
    pub max_indep: usize,
    /// Non-sliceable generators kept per link set (Girard); the rest go to its box.
    pub max_nonslice: usize,
}

impl Default for ReachConfig {
    fn default() -> Self {
        ReachConfig {
            max_dep_terms: 10,
            max_indep: 4,
            max_nonslice: 3,
        }
    }
}

/// The parameter box `k_j = center_j + radius_j kappa_j`.
#[derive(Clone, Debug, PartialEq)]
pub struct KBox {
    pub center: Vec<f64>,
    pub radius: Vec<f64>,
}

impl KBox {
    pub fn k_of(&self, kappa: &[f64]) -> Vec<f64> {
        (0..kappa.len())
            .map(|j| self.center[j] + self.radius[j] * kappa[j])
            .collect()
    }
    /// The kappa of `k`, clamped into `[-1, 1]`.
    pub fn kappa_of(&self, k: &[f64]) -> Vec<f64> {
        (0..k.len())
            .map(|j| {
                if self.radius[j] > 0.0 {
                    ((k[j] - self.center[j]) / self.radius[j]).clamp(-1.0, 1.0)
                } else {
                    0.0
                }
            })
            .collect()
    }
}

/// The reachable set of one link volume over one window, sliceable in `kappa`:
/// `{c(kappa) + sum_i beta_i nonslice_i : beta in [-1, 1]}`.
#[derive(Clone, Debug)]
pub struct LinkReach {
    /// Knot interval (window) index.
    pub window: usize,
    /// Link index in the robot model.
    pub link: usize,
    pub center: Vector3<f64>,
    /// Terms in the `kappa` factors only (ids `3j`).
    pub sliceable: Poly<Vector3<f64>>,
    /// Generators of everything else (the remainder box as three axis generators).
    pub nonslice: Vec<Vector3<f64>>,
    /// The set over all `kappa`, for culling obstacles no member can reach.
    pub full: Zonotope<3>,
    pub full_hull: [Interval; 3],
    /// Largest exponent in `sliceable`.
    max_exp: u8,
    /// The obstacles that may come near (from the cull of [`reachable_sets_near`]); `None`:
    /// not culled, every obstacle.
    pub near: Option<Vec<usize>>,
}

/// Powers `kappa_j^e` for every joint `j` and `e <= max_exp`, computed once per point and
/// shared by every reachable set sliced there.
#[derive(Clone, Debug, Default)]
pub struct KappaPowers {
    stride: usize,
    pw: Vec<f64>,
}

impl KappaPowers {
    /// Recompute for `kappa` (reusing the storage).
    pub fn fill(&mut self, kappa: &[f64], max_exp: u8) {
        self.stride = max_exp as usize + 1;
        self.pw.clear();
        for &v in kappa {
            let mut x = 1.0;
            self.pw.push(x);
            for _ in 0..max_exp {
                x *= v;
                self.pw.push(x);
            }
        }
    }

    pub fn new(kappa: &[f64], max_exp: u8) -> Self {
        let mut k = KappaPowers::default();
        k.fill(kappa, max_exp);
        k
    }

    #[inline]
    fn get(&self, joint: usize, e: u8) -> f64 {
        self.pw[joint * self.stride + e as usize]
    }
}

/// Most factor ids a term of the Jacobian's prefix/suffix products takes; larger
/// polynomials (URDF arms with many joints) use the general loop.
const TABLE_IDS: usize = 32;

impl LinkReach {
    /// Largest exponent of any `kappa` in the sliceable part.
    pub fn max_exp(&self) -> u8 {
        self.max_exp
    }

    /// `c(kappa)`: the centre of the set sliced at `kappa`.
    pub fn slice_center(&self, kappa: &[f64]) -> Vector3<f64> {
        self.slice_center_pw(&KappaPowers::new(kappa, self.max_exp))
    }

    /// [`Self::slice_center`] from precomputed powers (`max_exp` at least [`Self::max_exp`]).
    pub fn slice_center_pw(&self, pw: &KappaPowers) -> Vector3<f64> {
        let mut x = self.center;
        let ids = self.sliceable.ids();
        let p = ids.len();
        for (t, coef) in self.sliceable.coeffs().iter().enumerate() {
            let e = &self.sliceable.exps()[t * p..(t + 1) * p];
            let mut m = 1.0;
            for q in 0..p {
                m *= pw.get((ids[q] / 3) as usize, e[q]);
            }
            x += coef * m;
        }
        x
    }

    /// `c(kappa)` and its Jacobian columns `dc/dkappa_j` (added into `jac[j]`, zeroed first).
    pub fn slice_center_jacobian(&self, kappa: &[f64], jac: &mut [Vector3<f64>]) -> Vector3<f64> {
        self.slice_center_jacobian_pw(kappa, &KappaPowers::new(kappa, self.max_exp), jac)
    }

    /// [`Self::slice_center_jacobian`] from precomputed powers of `kappa`; the centre is
    /// computed exactly as [`Self::slice_center_pw`] computes it.
    pub fn slice_center_jacobian_pw(&self, kappa: &[f64], pw: &KappaPowers, jac: &mut [Vector3<f64>]) -> Vector3<f64> {
        jac.iter_mut().for_each(|g| *g = Vector3::zeros());
        let ids = self.sliceable.ids();
        let p = ids.len();
        if p > TABLE_IDS {
            return self.slice_center_jacobian_general(kappa, jac);
        }
        let mut x = self.center;
        let mut suffix = [1.0f64; TABLE_IDS + 1];
        for (t, coef) in self.sliceable.coeffs().iter().enumerate() {
            let e = &self.sliceable.exps()[t * p..(t + 1) * p];
            let mut m = 1.0;
            for q in 0..p {
                m *= pw.get((ids[q] / 3) as usize, e[q]);
            }
            x += coef * m;
            // d/dkappa of the monomial: e_q kappa_q^(e_q - 1) times the other factors
            // (prefix and suffix products, no division).
            suffix[p] = 1.0;
            for q in (0..p).rev() {
                suffix[q] = suffix[q + 1] * pw.get((ids[q] / 3) as usize, e[q]);
            }
            let mut prefix = 1.0;
            for q in 0..p {
                let j = (ids[q] / 3) as usize;
                let eq = e[q];
                if eq > 0 {
                    let d = eq as f64 * pw.get(j, eq - 1) * prefix * suffix[q + 1];
                    jac[j] += coef * d;
                }
                prefix *= pw.get(j, eq);
            }
        }
        x
    }

    fn slice_center_jacobian_general(&self, kappa: &[f64], jac: &mut [Vector3<f64>]) -> Vector3<f64> {
        let mut x = self.center;
        let ids = self.sliceable.ids();
        for t in 0..self.sliceable.len() {
            let e = self.sliceable.exps_of(t);
            let coef = self.sliceable.coeffs()[t];
            let mut m = 1.0;
            for (p, &id) in ids.iter().enumerate() {
                if e[p] > 0 {
                    m *= kappa[(id / 3) as usize].powi(e[p] as i32);
                }
            }
            x += coef * m;
            for (p, &id) in ids.iter().enumerate() {
                if e[p] == 0 {
                    continue;
                }
                // d/dkappa_j of the monomial: e kappa_j^(e-1) times the other factors.
                let mut d = e[p] as f64;
                for (p2, &id2) in ids.iter().enumerate() {
                    if e[p2] == 0 {
                        continue;
                    }
                    let v = kappa[(id2 / 3) as usize];
                    d *= if p2 == p {
                        v.powi(e[p2] as i32 - 1)
                    } else {
                        v.powi(e[p2] as i32)
                    };
                }
                jac[(id / 3) as usize] += coef * d;
            }
        }
        x
    }
}

/// The joint angle over a window as `theta + g kappa + e eps`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointWindow {
    pub theta: f64,
    pub g: f64,
    pub e: f64,
}

/// Joint `j`'s angle over `[t0, t1]` (inside one phase) for `k_j = c + r kappa`.
pub fn joint_window(fam: &ArmFamily, q0: f64, qd0: f64, c: f64, r: f64, t0: f64, t1: f64) -> JointWindow {
    // Range of the trajectory for k = c: ends and the turning point of the planning phase.
    let mut lo = fam.position(q0, qd0, c, t0).min(fam.position(q0, qd0, c, t1));
    let mut hi = fam.position(q0, qd0, c, t0).max(fam.position(q0, qd0, c, t1));
    if c != 0.0 && t1 <= fam.t_p() {
        let ts = -qd0 / c;
        if ts > t0 && ts < t1 {
            let x = fam.position(q0, qd0, c, ts);
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    // b(t) is nondecreasing on [0, t_f].
    let (b0, b1) = (fam.coeffs(q0, qd0, t0).1, fam.coeffs(q0, qd0, t1).1);
    let theta = 0.5 * (lo + hi);
    let g = r * 0.5 * (b0 + b1);
    let e = 0.5 * (hi - lo) + 0.5 * (b1 - b0) * r.abs();
    // A few ulps of the evaluations above.
    let e = e + 1e-12 * (1.0 + theta.abs() + g.abs());
    JointWindow { theta, g: g.abs(), e }
}

/// `(cos, sin)` of `theta + g kappa + e eps` over factors `kappa = id`, `eps = id + 1`.
pub fn cos_sin_window(w: JointWindow, id: u32) -> SparsePolyZonotope<2> {
    let h = w.g + w.e;
    let m = Vector2::new(w.theta.cos(), w.theta.sin());
    let mp = Vector2::new(-m.y, m.x);
    if h > TAYLOR_MAX_HALF_SPAN {
        // Lemma 1's rectangle (corrected) over the whole angle interval, non-sliceable.
        return arc_rectangle(Interval::new(w.theta - h, w.theta + h), id + 1, id + 2);
    }
    let (g, e) = (w.g, w.e);
    // d = g kappa + e eps; d^2 = g^2 kappa^2 + 2 g e kappa eps + e^2 eps^2.
    let (ka, ep) = (id, id + 1);
    // Terms over the sorted ids [kappa, eps], exponents per term.
    let (mut exps, mut coeffs) = (Vec::with_capacity(10), Vec::with_capacity(5));
    let mut push = |ek: u8, ee: u8, c: Vector2<f64>| {
        exps.extend([ek, ee]);
        coeffs.push(c);
    };
    if g > 0.0 {
        push(1, 0, mp * g);
        push(2, 0, m * (-0.5 * g * g));
    }
    if e > 0.0 {
        push(0, 1, mp * e);
        push(0, 2, m * (-0.5 * e * e));
        if g > 0.0 {
            push(1, 1, m * (-g * e));
        }
    }
    let h2 = h * h;
    let rem = m.abs() * (h2 * h2 / 24.0) + mp.abs() * (h2 * h / 6.0) + Vector2::repeat(1e-14 * (1.0 + h));
    // Non-finite window data (a state of absurd size): the whole circle, as Lemma 1's
    // rectangle of an unbounded arc is.
    let Ok(mut dep) = Poly::try_new(vec![ka, ep], exps, coeffs) else {
        return arc_rectangle(Interval::ENTIRE, id + 1, id + 2);
    };
    dep.compact();
    SparsePolyZonotope::try_new(m, dep, Vec::new(), rem)
        .unwrap_or_else(|_| arc_rectangle(Interval::ENTIRE, id + 1, id + 2))
}

/// Reachable sets of every link volume over every knot interval of the family from
/// `(q0, qd0)` with `k` in `kbox`.
pub fn reachable_sets(
    model: &RobotModel,
    base: &Pose,
    fam: &ArmFamily,
    q0: &[f64],
    qd0: &[f64],
    kbox: &KBox,
    cfg: &ReachConfig,
) -> Vec<LinkReach> {
    let n_win = fam.n_knots() - 1;
    let mut out = Vec::with_capacity(n_win * model.links.len());
    for w in 0..n_win {
        let joints = window_joints(fam, q0, qd0, kbox, w);
        window_sets(model, base, &joints, w, cfg, None, &mut out);
    }
    out
}

/// The obstacles the planner's constraints keep clear of: each box grown by `margin`.
pub fn inflated_obstacles(obstacles: &[OrientedBox], margin: f64) -> Vec<OrientedBox> {
    obstacles
        .iter()
        .map(|o| {
            OrientedBox::from_rotation_matrix(*o.center(), o.half_extents().add_scalar(margin), *o.rotation())
                .unwrap_or(*o)
        })
        .collect()
}

/// [`reachable_sets`] for the links that may come near an obstacle only: per window,
/// rail-robot's cull ([`Cull::flagged_pairs`]) over the joint intervals
/// `theta_j +- (g_j + e_j)` (every angle the window's set covers for `k` in `K`) against the
/// obstacles grown by the planner's margin (`inflated`, from [`inflated_obstacles`]); the
/// chain stops at the deepest flagged link and only flagged links get sets, each with the
/// obstacles flagged for it in [`LinkReach::near`]. A pair left out is one whose true swept
/// link is certainly apart from the grown obstacle for every `k` in `K` (the cull's bound),
/// so the NLP loses no constraint it needs; the certificate is the verifier's in any case.
#[allow(clippy::too_many_arguments)]
pub fn reachable_sets_near(
    model: &RobotModel,
    base: &Pose,
    fam: &ArmFamily,
    q0: &[f64],
    qd0: &[f64],
    kbox: &KBox,
    cfg: &ReachConfig,
    cull: &Cull,
    inflated: &[OrientedBox],
) -> Vec<LinkReach> {
    let mut nr = NearReach::new(model, base, fam, q0, qd0, kbox, cfg, cull, inflated);
    let mut out = Vec::new();
    for w in 0..nr.n_windows() {
        nr.window(w, &mut out);
    }
    out
}

/// [`reachable_sets_near`] one window at a time, so that a caller can stop early (the
/// planner stops at a constraint no `k` in `K` satisfies).
pub struct NearReach<'a> {
    model: &'a RobotModel,
    base: &'a Pose,
    fam: &'a ArmFamily,
    q0: &'a [f64],
    qd0: &'a [f64],
    kbox: &'a KBox,
    cfg: &'a ReachConfig,
    cull: &'a Cull,
    inflated: &'a [OrientedBox],
    hulls: Vec<[Interval; 3]>,
    scratch: CullScratch,
    pairs: Vec<(usize, usize, bool)>,
    near: Vec<Vec<usize>>,
}

impl<'a> NearReach<'a> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        model: &'a RobotModel,
        base: &'a Pose,
        fam: &'a ArmFamily,
        q0: &'a [f64],
        qd0: &'a [f64],
        kbox: &'a KBox,
        cfg: &'a ReachConfig,
        cull: &'a Cull,
        inflated: &'a [OrientedBox],
    ) -> Self {
        NearReach {
            model,
            base,
            fam,
            q0,
            qd0,
            kbox,
            cfg,
            cull,
            inflated,
            hulls: inflated.iter().map(|o| o.aabb()).collect(),
            scratch: CullScratch::default(),
            pairs: Vec::new(),
            near: vec![Vec::new(); model.links.len()],
        }
    }

    pub fn n_windows(&self) -> usize {
        self.fam.n_knots() - 1
    }

    /// Append the sets of window `w` (knot interval `[w dt, (w + 1) dt]`) to `out`.
    pub fn window(&mut self, w: usize, out: &mut Vec<LinkReach>) {
        let joints = window_joints(self.fam, self.q0, self.qd0, self.kbox, w);
        let intervals: Vec<Interval> = joints.iter().map(|j| Interval::centered(j.theta, j.g + j.e)).collect();
        self.cull.flagged_pairs(
            self.model,
            self.base,
            self.inflated,
            &self.hulls,
            &intervals,
            None,
            &mut self.scratch,
            &mut self.pairs,
        );
        if self.pairs.is_empty() {
            return;
        }
        self.near.iter_mut().for_each(Vec::clear);
        for &(li, oi, _) in &self.pairs {
            if !self.near[li].contains(&oi) {
                self.near[li].push(oi);
            }
        }
        window_sets(self.model, self.base, &joints, w, self.cfg, Some(&self.near), out);
    }
}

fn window_joints(fam: &ArmFamily, q0: &[f64], qd0: &[f64], kbox: &KBox, w: usize) -> Vec<JointWindow> {
    let (t0, t1) = (w as f64 * fam.dt, (w + 1) as f64 * fam.dt);
    (0..q0.len())
        .map(|j| joint_window(fam, q0[j], qd0[j], kbox.center[j], kbox.radius[j], t0, t1))
        .collect()
}

fn window_sets(
    model: &RobotModel,
    base: &Pose,
    joints: &[JointWindow],
    window: usize,
    cfg: &ReachConfig,
    near: Option<&[Vec<usize>]>,
    out: &mut Vec<LinkReach>,
) {
    // With `near`, links past the deepest one with an obstacle near need no frame.
    let n_links = match near {
        Some(nr) => nr.iter().rposition(|v| !v.is_empty()).map_or(0, |i| i + 1),
        None => model.links.len(),
    };
    let mut frames: Vec<(MatPolyZonotope, PolyZonotope3)> = Vec::with_capacity(model.links.len());
    let base_frame = (
        MatPolyZonotope::constant(*base.rotation()),
        PolyZonotope3::point(*base.translation()),
    );
    for (li, link) in model.links.iter().enumerate().take(n_links) {
        let (r_parent, p_parent) = match link.parent {
            Some(p) => &frames[p],
            None => &base_frame,
        };
        let mut p = p_parent.add(&r_parent.mul_const_vec(link.origin.translation()));
        p.reduce(cfg.max_dep_terms, cfg.max_indep);
        let mut r = if *link.origin.rotation() == Matrix3::identity() {
            r_parent.clone()
        } else {
            r_parent.right_mul_const(link.origin.rotation())
        };
        if let Joint::Revolute { axis, index } = link.joint {
            let cs = cos_sin_window(joints[index], 3 * index as u32);
            r = r.mul_mat(&rotation_set(&axis, &cs));
            r.reduce(cfg.max_dep_terms);
        }
        let wanted = near.is_none_or(|nr| !nr[li].is_empty());
        for vol in link.volumes.iter().filter(|_| wanted) {
            let center = r.mul_const_vec(vol.center());
            let gens = PolyZonotope3::from_zonotope(&Zonotope::new(
                Vector3::zeros(),
                (0..3)
                    .map(|k| vol.rotation().column(k) * vol.half_extents()[k])
                    .collect(),
            ));
            let set = p.add(&center).add(&r.mul_pz(&gens));
            let mut lr = split_sliceable(&set, window, li, cfg.max_nonslice);
            lr.near = near.map(|nr| nr[li].clone());
            out.push(lr);
        }
        frames.push((r, p));
    }
}

/// Split a link set into `c(kappa)` (terms in `kappa` ids only) and non-sliceable generators.
fn split_sliceable(set: &PolyZonotope3, window: usize, link: usize, max_nonslice: usize) -> LinkReach {
    let dep = set.dep();
    let ids = dep.ids();
    let kappa_cols: Vec<bool> = ids.iter().map(|id| id % 3 == 0).collect();
    let kappa_ids: Vec<u32> = ids.iter().copied().filter(|id| id % 3 == 0).collect();
    let (mut s_exps, mut s_coeffs) = (Vec::new(), Vec::new());
    let mut rest_gens = set.indep().to_vec();
    let mut center = *set.center();
    for t in 0..dep.len() {
        let e = dep.exps_of(t);
        let coef = dep.coeffs()[t];
        let pure = e.iter().zip(&kappa_cols).all(|(&x, &is_k)| is_k || x == 0);
        if pure {
            s_exps.extend(e.iter().zip(&kappa_cols).filter(|(_, &k)| k).map(|(&x, _)| x));
            s_coeffs.push(coef);
        } else if dep.all_even(t) {
            // A monomial with even exponents lies in [0, 1].
            center += coef * 0.5;
            rest_gens.push(coef * 0.5);
        } else {
            rest_gens.push(coef);
        }
    }
    // The ids are a sorted subset of the set's sorted ids and the table has one row per
    // term, so this only fails on a non-finite coefficient (a state of absurd size): then
    // `full` (below) is non-finite too, the planner's constraints mean nothing, and the
    // verifier, which certifies every plan returned, refuses what the NLP proposes.
    let mut sliceable = Poly::try_new(kappa_ids, s_exps, s_coeffs).unwrap_or_default();
    sliceable.compact();
    let sliceable_max_exp = sliceable.exps().iter().copied().max().unwrap_or(0);
    let mut rest = Zonotope::new(Vector3::zeros(), rest_gens).enlarged(set.rem());
    rest.reduce_girard(max_nonslice);
    let mut nonslice = rest.generators().to_vec();
    for k in 0..3 {
        if rest.rem()[k] > 0.0 {
            let mut g = Vector3::zeros();
            g[k] = rest.rem()[k];
            nonslice.push(g);
        }
    }
    // Fewer generators for the cull: Girard's reduction encloses the set.
    let mut full = set.to_zonotope();
    full.reduce_girard(8);
    let full_hull = full.interval_hull();
    LinkReach {
        window,
        link,
        center,
        sliceable,
        nonslice,
        full,
        full_hull,
        max_exp: sliceable_max_exp,
        near: None,
    }
}
