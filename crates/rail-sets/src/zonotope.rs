//! Zonotopes `Z = {c + sum_i g_i beta_i + diag(r) gamma : beta, gamma in [-1,1]}`.
//!
//! Besides its generators a zonotope carries an axis-aligned remainder radius `rem`, the
//! place where rounding errors (rule 3 of [`crate::rounding`]) and boxed-away generators
//! accumulate.

use crate::interval::{Interval, SetError};
use crate::rounding::{decision_slack, dot_error, up, EPS};
use nalgebra::{SMatrix, SVector, Vector3};

/// Fields are private: a zonotope built outside this crate comes from a constructor, so its
/// remainder is never negative (a negative radius would shrink the set below the points it
/// claims to contain). [`Zonotope::new`], [`Zonotope::point`] and [`Zonotope::from_box`]
/// take any values: a non-finite one gives a set that may be anywhere (rounding rule 5;
/// every decision treats it so); [`Zonotope::try_new`] and [`Zonotope::try_from_parts`]
/// refuse non-finite values.
///
/// ```
/// use nalgebra::Vector3;
/// use rail_sets::Zonotope;
/// let z = Zonotope::try_new(Vector3::zeros(), vec![Vector3::x(), Vector3::y()]).unwrap();
/// assert!(z.may_contain_point(&Vector3::new(0.5, -0.5, 0.0)));
/// assert!(Zonotope::try_new(Vector3::new(f64::NAN, 0.0, 0.0), vec![]).is_err());
/// assert!(Zonotope::try_from_parts(Vector3::zeros(), vec![], Vector3::new(-1.0, 0.0, 0.0)).is_err());
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Zonotope<const D: usize> {
    pub(crate) center: SVector<f64, D>,
    pub(crate) generators: Vec<SVector<f64, D>>,
    /// Axis-aligned remainder radius (entry-wise >= 0).
    pub(crate) rem: SVector<f64, D>,
}

/// Sound bound of `|m| * v` entry-wise plus its rounding error, for non-negative `v`.
#[inline]
pub(crate) fn abs_mat_vec<const D: usize>(m: &SMatrix<f64, D, D>, v: &SVector<f64, D>) -> SVector<f64, D> {
    let r = m.abs() * v;
    r.map(|x| up(x * (1.0 + 4.0 * (D as f64 + 2.0) * EPS)))
}

/// Every entry finite, or the name of the first that is not.
pub(crate) fn check_finite<'a>(what: &str, vs: impl IntoIterator<Item = &'a f64>) -> Result<(), SetError> {
    match vs.into_iter().position(|x| !x.is_finite()) {
        Some(i) => Err(SetError::new(format!("{what}[{i}] is not a finite number"))),
        None => Ok(()),
    }
}

/// Every entry finite and `>= 0`.
pub(crate) fn check_radius<'a>(what: &str, vs: impl IntoIterator<Item = &'a f64>) -> Result<(), SetError> {
    match vs.into_iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
        Some(i) => Err(SetError::new(format!("{what}[{i}] must be a finite number >= 0"))),
        None => Ok(()),
    }
}

impl<const D: usize> Zonotope<D> {
    /// `{c + sum_i g_i beta_i}`, refusing non-finite values.
    pub fn try_new(center: SVector<f64, D>, generators: Vec<SVector<f64, D>>) -> Result<Self, SetError> {
        Self::try_from_parts(center, generators, SVector::zeros())
    }

    /// `{c + sum_i g_i beta_i + diag(rem) gamma}`, refusing non-finite values and a negative
    /// remainder.
    pub fn try_from_parts(
        center: SVector<f64, D>,
        generators: Vec<SVector<f64, D>>,
        rem: SVector<f64, D>,
    ) -> Result<Self, SetError> {
        check_finite("center", center.iter())?;
        for (i, g) in generators.iter().enumerate() {
            check_finite(&format!("generators[{i}]"), g.iter())?;
        }
        check_radius("rem", rem.iter())?;
        Ok(Zonotope {
            center,
            generators,
            rem,
        })
    }

    #[inline]
    pub fn center(&self) -> &SVector<f64, D> {
        &self.center
    }

    /// The generators, without the remainder's axis generators (see [`Self::all_generators`]).
    #[inline]
    pub fn generators(&self) -> &[SVector<f64, D>] {
        &self.generators
    }

    /// The axis-aligned remainder radius (entry-wise >= 0).
    #[inline]
    pub fn rem(&self) -> &SVector<f64, D> {
        &self.rem
    }

    /// The set grown by the box `diag(|r|)`: the remainder becomes `rem + |r|`, rounded up
    /// (rule 1), so it stays a radius whatever `r` is.
    pub fn enlarged(mut self, r: &SVector<f64, D>) -> Self {
        self.rem = (self.rem + r.abs()).map(up);
        self
    }

    /// Any values (a non-finite one: the set may be anywhere, rule 5).
    pub fn new(center: SVector<f64, D>, generators: Vec<SVector<f64, D>>) -> Self {
        Zonotope {
            center,
            generators,
            rem: SVector::zeros(),
        }
    }

    /// Every coordinate finite (rule 5: a set that is not may be anywhere).
    pub fn is_finite(&self) -> bool {
        self.center.iter().all(|x| x.is_finite())
            && self.rem.iter().all(|x| x.is_finite())
            && self.generators.iter().all(|g| g.iter().all(|x| x.is_finite()))
    }

    /// The point `{c}`.
    pub fn point(center: SVector<f64, D>) -> Self {
        Self::new(center, Vec::new())
    }

    /// The axis-aligned box `c +- half`.
    pub fn from_box(center: SVector<f64, D>, half: SVector<f64, D>) -> Self {
        Zonotope {
            center,
            generators: Vec::new(),
            rem: half.abs(),
        }
    }

    /// Generators including the remainder's axis generators (zero ones skipped).
    pub fn all_generators(&self) -> impl Iterator<Item = SVector<f64, D>> + '_ {
        self.generators
            .iter()
            .copied()
            .chain((0..D).filter(|&k| self.rem[k] > 0.0).map(|k| {
                let mut e = SVector::<f64, D>::zeros();
                e[k] = self.rem[k];
                e
            }))
    }

    /// Sum of absolute generators (a bound of the radius per axis).
    pub fn radius(&self) -> SVector<f64, D> {
        self.generators.iter().fold(self.rem, |acc, g| acc + g.abs())
    }

    /// `{x + t}`; rounding of the centre goes to the remainder.
    pub fn translate(&self, t: &SVector<f64, D>) -> Self {
        let mut z = self.clone();
        z.center += t;
        z.rem += (self.center.abs() + t.abs()) * EPS;
        z
    }

    /// Exact linear image `M Z`, plus its rounding error in the remainder.
    pub fn linear_map(&self, m: &SMatrix<f64, D, D>) -> Self {
        let center = m * self.center;
        let generators: Vec<_> = self.generators.iter().map(|g| m * g).collect();
        let mag = self.generators.iter().fold(self.center.abs(), |a, g| a + g.abs());
        let err = abs_mat_vec(m, &mag).map(|x| dot_error(D, x));
        let rem = abs_mat_vec(m, &self.rem) + err;
        Zonotope {
            center,
            generators,
            rem,
        }
    }

    /// Minkowski sum `Z1 + Z2`.
    pub fn minkowski_sum(&self, o: &Self) -> Self {
        let mut generators = self.generators.clone();
        generators.extend_from_slice(&o.generators);
        let err = (self.center.abs() + o.center.abs()) * EPS;
        Zonotope {
            center: self.center + o.center,
            generators,
            rem: self.rem + o.rem + err,
        }
    }

    /// Interval hull, rounded outward.
    pub fn interval_hull(&self) -> [Interval; D] {
        let r = self.radius();
        let n = self.generators.len() + 1;
        std::array::from_fn(|k| {
            Interval::centered(self.center[k], up(r[k] + dot_error(n, r[k] + self.center[k].abs())))
        })
    }

    /// Upper bound of `max_{x in Z} d . x`.
    pub fn support(&self, d: &SVector<f64, D>) -> f64 {
        let mut s = d.dot(&self.center);
        let mut mag = (d.abs()).dot(&self.center.abs());
        for g in &self.generators {
            let p = d.dot(g).abs();
            s += p;
            mag += p;
        }
        let r = d.abs().dot(&self.rem);
        s += r;
        mag += r;
        up(s + decision_slack(self.generators.len() + 2 * D, mag))
    }

    /// Girard's order reduction: keep the `keep` generators with the largest
    /// `||g||_1 - ||g||_inf` and enclose the rest by an axis-aligned box.
    pub fn reduce_girard(&mut self, keep: usize) {
        if self.generators.len() <= keep {
            return;
        }
        let score = |g: &SVector<f64, D>| g.abs().sum() - g.abs().max();
        self.generators
            .select_nth_unstable_by(keep, |a, b| score(b).total_cmp(&score(a)));
        let removed = self.generators.split_off(keep);
        let boxed = removed.iter().fold(SVector::<f64, D>::zeros(), |a, g| a + g.abs());
        let n = removed.len();
        self.rem += boxed.map(|x| up(x + dot_error(n, x)));
    }
}

/// A normal direction and the zonotope's support in it, used by the half-space tests.
fn separated_along<const D: usize>(n: &SVector<f64, D>, d: &SVector<f64, D>, gens: &[SVector<f64, D>]) -> bool {
    let lhs = n.dot(d).abs();
    let mut rhs = 0.0;
    for g in gens {
        rhs += n.dot(g).abs();
    }
    let mag = n.abs().dot(&d.abs()) + rhs;
    lhs > rhs + decision_slack(gens.len() + D, mag + n.abs().sum() * 1e-300)
}

impl Zonotope<3> {
    /// Exact (up to rounding slack) point containment in half-space form: the point is
    /// outside iff some facet normal separates it. Facet normals of a full-rank 3-D
    /// zonotope are cross products of generator pairs; for degenerate (planar, linear or
    /// point) zonotopes the plane normal, in-plane edge normals or the perpendiculars of
    /// the line are added. Returns `true` when the point may be inside (the conservative
    /// answer when unsure).
    pub fn may_contain_point(&self, p: &Vector3<f64>) -> bool {
        if !self.is_finite() || !p.iter().all(|x| x.is_finite()) {
            return true;
        }
        let gens: Vec<Vector3<f64>> = self.all_generators().filter(|g| g.abs().max() > 0.0).collect();
        let d = p - self.center;
        for n in facet_normal_candidates(&gens) {
            if separated_along(&n, &d, &gens) {
                return false;
            }
        }
        true
    }
}

/// Candidate facet normals of the zonotope with generators `gens` (see
/// [`Zonotope::<3>::may_contain_point`]). Extra directions never harm soundness: each
/// half-space test is a necessary condition for containment.
pub fn facet_normal_candidates(gens: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(gens.len() * gens.len() / 2 + 6);
    let mut plane: Option<Vector3<f64>> = None;
    for i in 0..gens.len() {
        for j in (i + 1)..gens.len() {
            let n = gens[i].cross(&gens[j]);
            let scale = gens[i].norm() * gens[j].norm();
            if n.norm() > 1e-12 * scale {
                if plane.is_none() {
                    plane = Some(n);
                }
                out.push(n);
            }
        }
    }
    match plane {
        Some(n0) => {
            let planar = gens.iter().all(|g| n0.dot(g).abs() <= 1e-12 * n0.norm() * g.norm());
            if planar {
                out.push(n0);
                for g in gens {
                    out.push(n0.cross(g));
                }
            }
        }
        None => {
            // Rank <= 1: a segment (or a point): the axis itself and two perpendiculars.
            out.extend([Vector3::x(), Vector3::y(), Vector3::z()]);
            if let Some(g) = gens.first() {
                let a = if g.x.abs() <= g.y.abs() && g.x.abs() <= g.z.abs() {
                    Vector3::x()
                } else if g.y.abs() <= g.z.abs() {
                    Vector3::y()
                } else {
                    Vector3::z()
                };
                let p1 = g.cross(&a);
                let p2 = g.cross(&p1);
                out.extend([*g, p1, p2]);
            }
        }
    }
    out
}

impl Zonotope<2> {
    /// Exact (up to rounding slack) point containment for a zonogon; see the 3-D version.
    pub fn may_contain_point(&self, p: &nalgebra::Vector2<f64>) -> bool {
        if !self.is_finite() || !p.iter().all(|x| x.is_finite()) {
            return true;
        }
        let gens: Vec<_> = self.all_generators().filter(|g| g.abs().max() > 0.0).collect();
        let d = p - self.center;
        let mut cands: Vec<nalgebra::Vector2<f64>> = gens.iter().map(|g| nalgebra::Vector2::new(-g.y, g.x)).collect();
        cands.extend([nalgebra::Vector2::x(), nalgebra::Vector2::y()]);
        cands.extend(gens.iter().copied());
        !cands.iter().any(|n| separated_along(n, &d, &gens))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v3() -> impl Strategy<Value = Vector3<f64>> {
        (-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }

    fn zono() -> impl Strategy<Value = Zonotope<3>> {
        (v3(), proptest::collection::vec(v3(), 0..7), v3()).prop_map(|(c, g, r)| Zonotope {
            center: c,
            generators: g,
            rem: r.abs() * 0.1,
        })
    }

    fn sample(z: &Zonotope<3>, beta: &[f64]) -> Vector3<f64> {
        let mut p = z.center;
        for (i, g) in z.all_generators().enumerate() {
            p += g * beta[i % beta.len()];
        }
        p
    }

    proptest! {
        #[test]
        fn linear_map_and_sum_contain_images(z in zono(), w in zono(), m in proptest::array::uniform9(-2.0f64..2.0),
                                             beta in proptest::collection::vec(-1.0f64..=1.0, 12)) {
            let m = nalgebra::Matrix3::from_row_slice(&m);
            let x = sample(&z, &beta);
            prop_assert!(z.linear_map(&m).may_contain_point(&(m * x)));
            let y = sample(&w, &beta[3..]);
            prop_assert!(z.minkowski_sum(&w).may_contain_point(&(x + y)));
            let hull = z.interval_hull();
            for k in 0..3 { prop_assert!(hull[k].contains(x[k])); }
            // Enlarging by any box (either sign) keeps the points and a valid remainder.
            let e = z.clone().enlarged(&(y - z.center));
            prop_assert!(e.rem.iter().all(|r| *r >= 0.0) && e.may_contain_point(&x));
            prop_assert!(Zonotope::try_from_parts(e.center, e.generators.clone(), e.rem).is_ok());
            let mut r = z.clone();
            r.reduce_girard(2);
            prop_assert!(r.generators.len() <= 2);
            prop_assert!(r.may_contain_point(&x));
        }

        #[test]
        fn support_bounds_samples(z in zono(), d in v3(), beta in proptest::collection::vec(-1.0f64..=1.0, 12)) {
            let x = sample(&z, &beta);
            prop_assert!(d.dot(&x) <= z.support(&d));
        }

        #[test]
        fn points_outside_are_rejected(z in zono(), d in v3()) {
            // A point beyond the support in direction d is not contained.
            let dn = if d.norm() < 1e-3 { Vector3::x() } else { d.normalize() };
            let far = z.center + dn * (z.support(&dn) - dn.dot(&z.center) + 1e-3 + z.radius().norm() * 1e-9);
            prop_assert!(!z.may_contain_point(&far));
        }
    }

    #[test]
    fn degenerate_zonotopes() {
        // A planar square: a point off the plane is outside, a point in it inside.
        let z = Zonotope::new(Vector3::zeros(), vec![Vector3::x(), Vector3::y()]);
        assert!(z.may_contain_point(&Vector3::new(0.5, -0.5, 0.0)));
        assert!(!z.may_contain_point(&Vector3::new(0.5, -0.5, 0.01)));
        assert!(!z.may_contain_point(&Vector3::new(1.1, 0.0, 0.0)));
        // A segment.
        let s = Zonotope::new(Vector3::zeros(), vec![Vector3::new(1.0, 1.0, 1.0)]);
        assert!(s.may_contain_point(&Vector3::new(0.3, 0.3, 0.3)));
        assert!(!s.may_contain_point(&Vector3::new(0.3, 0.3, 0.31)));
        // A point.
        let p = Zonotope::point(Vector3::new(1.0, 2.0, 3.0));
        assert!(p.may_contain_point(&Vector3::new(1.0, 2.0, 3.0)));
        assert!(!p.may_contain_point(&Vector3::new(1.0, 2.0, 3.001)));
    }

    #[test]
    fn zonogon_containment() {
        let z = Zonotope::<2>::new(
            nalgebra::Vector2::zeros(),
            vec![nalgebra::Vector2::new(1.0, 1.0), nalgebra::Vector2::new(1.0, -1.0)],
        );
        assert!(z.may_contain_point(&nalgebra::Vector2::new(1.9, 0.0)));
        assert!(!z.may_contain_point(&nalgebra::Vector2::new(1.0, 1.1)));
    }
}
