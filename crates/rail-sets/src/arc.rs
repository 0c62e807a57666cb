//! Enclosures of `{(cos q, sin q) : q in [q-, q+]}` (paper Lemma 1) and a tighter
//! second-order polynomial enclosure.
//!
//! **Correction to Lemma 1 as printed.** The paper sets `p5 = (p3 + p4)/2` and encloses the
//! arc by `chord(p1 p2) + segment((p3 - p5), (p4 - p5))`. That segment is centred at the
//! origin, so the set reaches only half way from the chord to the arc's apex `p4` (and as far
//! on the wrong side): `p4` itself is outside. The sound rectangle is
//! `chord(p1 p2) + segment(0, p4 - p3)`, i.e. centre `p5` with generators `(p2 - p1)/2` and
//! `(p4 - p3)/2`; and only for arcs of at most pi (longer arcs bulge past the chord's ends),
//! so longer arcs get the rectangle `{cos h <= x.m <= 1, |x.m_perp| <= 1}` in the frame of the
//! mid-angle direction `m`, and arcs of 2 pi or more the box `[-1, 1]^2`. The test
//! `printed_lemma_misses_the_apex` shows the flaw.
//!
//! **Tighter enclosure** ([`ArcEnclosure::Taylor`]): with `q = q_m + h alpha`, `alpha in
//! [-1, 1]`, `(cos q, sin q) = m cos(h alpha) + m_perp sin(h alpha)`, and Taylor's theorem
//! with Lagrange remainder gives `cos(h alpha) = 1 - h^2 alpha^2 / 2 + r_c`, `|r_c| <= h^4/24`,
//! `sin(h alpha) = h alpha + r_s`, `|r_s| <= h^3/6`. The polynomial zonotope
//! `m + (h m_perp) alpha - (h^2/2 m) alpha^2 + remainder` hugs the arc: its distance to the
//! arc is O(h^3) where the rectangle's is O(h^2), and the factor `alpha` is the joint angle
//! itself, so the dependency survives the kinematic chain.

use crate::interval::Interval;
use crate::poly::Poly;
use crate::polyzonotope::SparsePolyZonotope;
use crate::rounding::{trig_slack, up, EPS};
use nalgebra::Vector2;
use std::f64::consts::{FRAC_PI_2, PI};

/// Which enclosure of the arc to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ArcEnclosure {
    /// Lemma 1 (corrected): a rectangle, two linear dependent factors.
    Rectangle,
    /// Second-order polynomial in one factor (the angle), Taylor remainder; falls back on
    /// the rectangle when the half span exceeds [`TAYLOR_MAX_HALF_SPAN`].
    #[default]
    Taylor,
}

/// Beyond this half span (rad) the Taylor remainder (h^3/6) outgrows the rectangle.
pub const TAYLOR_MAX_HALF_SPAN: f64 = 0.8;

/// The joint angle interval as `q_m + h alpha`, with `[lo, hi]` inside: returns `(q_m, h)`.
pub fn mid_half(q: Interval) -> (f64, f64) {
    let m = q.mid();
    let h = up((q.hi - m).max(m - q.lo));
    (m, h)
}

/// Absolute error bound for `cos`/`sin` evaluated at a rounded angle of magnitude `|q|`.
fn trig_err(q: f64) -> f64 {
    trig_slack() + 2.0 * EPS * (1.0 + q.abs())
}

/// Lemma 1 (corrected, see the module docs) as a polynomial zonotope over factors
/// `id_chord` and `id_sagitta`, both linear.
pub fn arc_rectangle(q: Interval, id_chord: u32, id_sagitta: u32) -> SparsePolyZonotope<2> {
    let (qm, h) = mid_half(q);
    let m = Vector2::new(qm.cos(), qm.sin());
    let m_perp = Vector2::new(-m.y, m.x);
    // A full turn (or an unbounded or undefined span, rule 5): cos and sin lie in [-1, 1]
    // whatever the rounding, so no trigonometry is needed.
    if !(h < PI) {
        let mut z = SparsePolyZonotope::point(Vector2::zeros());
        z.rem = Vector2::new(1.0, 1.0);
        return z;
    }
    let e = trig_err(q.mag());
    let (center, g_chord, g_sag);
    if h <= FRAC_PI_2 - 1e-9 {
        // p1, p2 the arc's ends, p3 the chord midpoint, p4 = m the apex.
        let p1 = Vector2::new(q.lo.cos(), q.lo.sin());
        let p2 = Vector2::new(q.hi.cos(), q.hi.sin());
        let p3 = (p1 + p2) * 0.5;
        center = (p3 + m) * 0.5;
        g_chord = (p2 - p1) * 0.5;
        g_sag = (m - p3) * 0.5;
    } else {
        // Arc longer than pi: along m the arc spans [cos h, 1], across m all of [-1, 1].
        let ch = h.cos();
        center = m * ((1.0 + ch) * 0.5);
        g_chord = m_perp;
        g_sag = m * ((1.0 - ch) * 0.5);
    }
    // Every defining point is within e (+ a few ulps of arithmetic) of its exact value, and
    // the centre and both generators are averages of such points: 3 * 2e covers them.
    let r = up(6.0 * e + 8.0 * EPS);
    let mut dep = Poly::single(id_chord, g_chord);
    dep.extend(&Poly::single(id_sagitta, g_sag));
    dep.compact();
    SparsePolyZonotope {
        center,
        dep,
        indep: Vec::new(),
        rem: Vector2::new(r, r),
    }
}

/// The tighter enclosure: `m + (h m_perp) alpha - (h^2 m / 2) alpha^2` plus the Taylor
/// remainder, over one factor `id` (the angle `q = q_m + h alpha`). Valid for any `h`, but
/// tighter than the rectangle only for small spans.
pub fn arc_taylor(q: Interval, id: u32) -> SparsePolyZonotope<2> {
    let (qm, h) = mid_half(q);
    let m = Vector2::new(qm.cos(), qm.sin());
    let m_perp = Vector2::new(-m.y, m.x);
    let h2 = h * h;
    let g1 = m_perp * h;
    let g2 = m * (-0.5 * h2);
    let r_c = up(h2 * h2 / 24.0 * (1.0 + 8.0 * EPS));
    let r_s = up(h2 * h / 6.0 * (1.0 + 8.0 * EPS));
    // Remainder of the expansion, then the error of m (trig) scaled by the polynomial's
    // coefficients (1 + h + h^2/2), then arithmetic.
    let e = trig_err(qm);
    let scale = 1.0 + h + 0.5 * h2;
    let rem = m.abs() * r_c + m_perp.abs() * r_s + Vector2::repeat(e * scale + 16.0 * EPS * scale);
    let mut dep = Poly::single(id, g1);
    let mut sq = Poly::single(id, g2);
    sq.exps[0] = 2;
    dep.extend(&sq);
    SparsePolyZonotope {
        center: m,
        dep,
        indep: Vec::new(),
        rem: rem.map(up),
    }
}

/// `(cos q, sin q)` over the interval with the chosen enclosure; factor ids `id` and
/// `id + 1` (the latter only for the rectangle).
pub fn cos_sin_enclosure(q: Interval, kind: ArcEnclosure, id: u32) -> SparsePolyZonotope<2> {
    let (_, h) = mid_half(q);
    match kind {
        ArcEnclosure::Taylor if h <= TAYLOR_MAX_HALF_SPAN => arc_taylor(q, id),
        _ => arc_rectangle(q, id, id + 1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::zonotope::Zonotope;
    use proptest::prelude::*;

    fn contains(z: &Zonotope<2>, p: Vector2<f64>) -> bool {
        z.may_contain_point(&p)
    }

    proptest! {
        #[test]
        fn rectangle_contains_arc(lo in -10.0f64..10.0, w in 0.0f64..7.0, t in 0.0f64..=1.0) {
            let q = Interval::new(lo, lo + w);
            let th = lo + t * w;
            let z = arc_rectangle(q, 0, 1).to_zonotope();
            prop_assert!(contains(&z, Vector2::new(th.cos(), th.sin())), "theta {th} in [{lo}, {}]", lo + w);
        }

        #[test]
        fn taylor_contains_arc_at_its_own_factor(lo in -10.0f64..10.0, w in 0.0f64..3.0, t in 0.0f64..=1.0) {
            let q = Interval::new(lo, lo + w);
            let th = lo + t * w;
            let z = arc_taylor(q, 7);
            let (qm, h) = mid_half(q);
            let alpha = if h > 0.0 { ((th - qm) / h).clamp(-1.0, 1.0) } else { 0.0 };
            // The polynomial at the angle's own factor value is within the remainder.
            let p = z.eval(&|_| alpha, &[0.0], &[0.0]);
            let d = (p - Vector2::new(th.cos(), th.sin())).abs();
            prop_assert!(d.x <= z.rem.x && d.y <= z.rem.y, "{d:?} vs {:?}", z.rem);
            prop_assert!(z.to_zonotope().may_contain_point(&Vector2::new(th.cos(), th.sin())));
            let sel = cos_sin_enclosure(q, ArcEnclosure::Taylor, 3).to_zonotope();
            prop_assert!(sel.may_contain_point(&Vector2::new(th.cos(), th.sin())));
        }

        /// The Taylor enclosure is tighter: the farthest point of the set from the arc.
        #[test]
        fn taylor_is_closer_to_the_arc(lo in -4.0f64..4.0, w in 0.02f64..1.2) {
            let q = Interval::new(lo, lo + w);
            let rect = arc_rectangle(q, 0, 1);
            let tay = arc_taylor(q, 0);
            let dist = |p: Vector2<f64>| {
                // Distance to the arc: to the nearest angle clamped into the interval.
                let a = p.y.atan2(p.x);
                let mut best = f64::INFINITY;
                for k in -3..=3 {
                    let th = (a + 2.0 * PI * k as f64).clamp(q.lo, q.hi);
                    best = best.min((p - Vector2::new(th.cos(), th.sin())).norm());
                }
                best
            };
            let mut d_rect: f64 = 0.0;
            let mut d_tay: f64 = 0.0;
            for i in 0..=20 {
                let a = -1.0 + i as f64 / 10.0;
                for j in 0..=4 {
                    let b = -1.0 + j as f64 / 2.0;
                    d_rect = d_rect.max(dist(rect.eval(&|id| if id == 0 { a } else { b }, &[0.0], &[b])));
                }
                d_tay = d_tay.max(dist(tay.eval(&|_| a, &[0.0], &[0.0])) + tay.rem.norm());
            }
            prop_assert!(d_tay < d_rect, "taylor {d_tay} rectangle {d_rect}");
        }
    }

    /// The printed Lemma 1 (`p5 = (p3+p4)/2`, segment from p3-p5 to p4-p5) leaves out the
    /// apex p4 of the arc; the corrected rectangle contains it.
    #[test]
    fn printed_lemma_misses_the_apex() {
        let (t1, t2) = (0.0f64, 1.0f64);
        let p1 = Vector2::new(t1.cos(), t1.sin());
        let p2 = Vector2::new(t2.cos(), t2.sin());
        let p3 = (p1 + p2) * 0.5;
        let p4 = Vector2::new((0.5f64).cos(), (0.5f64).sin());
        let p5 = (p3 + p4) * 0.5;
        let printed = Zonotope::new(p3, vec![(p2 - p1) * 0.5, p4 - p5]);
        assert!(!printed.may_contain_point(&p4));
        let fixed = arc_rectangle(Interval::new(t1, t2), 0, 1).to_zonotope();
        assert!(fixed.may_contain_point(&p4));
    }

    #[test]
    fn full_turn_is_the_unit_box() {
        let z = arc_rectangle(Interval::new(0.0, 7.0), 0, 1).to_zonotope();
        for k in 0..64 {
            let t = k as f64 * 0.1;
            assert!(z.may_contain_point(&Vector2::new(t.cos(), t.sin())));
        }
    }
}
