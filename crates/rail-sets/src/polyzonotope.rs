//! Sparse polynomial zonotopes (Kochdumper & Althoff 2020):
//! `PZ = {c + sum_i g_i prod_k alpha_k^{E_ki} + sum_j h_j beta_j + diag(r) gamma}` with
//! dependent factors `alpha` (global ids, shared between sets that depend on the same
//! quantity), independent factors `beta`, and an axis-aligned remainder `r` (rounding rule 3).

use crate::poly::{Coef, Poly};
use crate::rounding::{dot_error, up, EPS};
use crate::zonotope::{abs_mat_vec, check_finite, check_radius, Zonotope};
use crate::SetError;
use nalgebra::{SMatrix, SVector};

/// Fields are private (the remainder is a radius, never negative; the dependent part is a
/// well-formed [`Poly`]); [`SparsePolyZonotope::try_new`] checks them.
///
/// ```
/// use nalgebra::Vector3;
/// use rail_sets::{Poly, PolyZonotope3};
/// let dep = Poly::single(0, Vector3::new(0.1, 0.0, 0.0));
/// let x = PolyZonotope3::try_new(Vector3::zeros(), dep, vec![Vector3::z()], Vector3::zeros()).unwrap();
/// assert!(x.to_zonotope().may_contain_point(&Vector3::new(0.1, 0.0, -1.0)));
/// assert!(PolyZonotope3::try_new(Vector3::zeros(), Poly::new(), vec![], Vector3::new(0.0, -1e-3, 0.0)).is_err());
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct SparsePolyZonotope<const D: usize> {
    pub(crate) center: SVector<f64, D>,
    pub(crate) dep: Poly<SVector<f64, D>>,
    pub(crate) indep: Vec<SVector<f64, D>>,
    pub(crate) rem: SVector<f64, D>,
}

pub type PolyZonotope3 = SparsePolyZonotope<3>;

impl<const D: usize> SparsePolyZonotope<D> {
    /// `{c + dep(alpha) + sum_j h_j beta_j + diag(rem) gamma}`: refuses non-finite values and
    /// a negative remainder.
    pub fn try_new(
        center: SVector<f64, D>,
        dep: Poly<SVector<f64, D>>,
        indep: Vec<SVector<f64, D>>,
        rem: SVector<f64, D>,
    ) -> Result<Self, SetError> {
        check_finite("center", center.iter())?;
        for (i, h) in indep.iter().enumerate() {
            check_finite(&format!("indep[{i}]"), h.iter())?;
        }
        check_radius("rem", rem.iter())?;
        Ok(SparsePolyZonotope {
            center,
            dep,
            indep,
            rem,
        })
    }

    #[inline]
    pub fn center(&self) -> &SVector<f64, D> {
        &self.center
    }

    /// The dependent terms (constant term in [`Self::center`]).
    #[inline]
    pub fn dep(&self) -> &Poly<SVector<f64, D>> {
        &self.dep
    }

    /// The independent generators.
    #[inline]
    pub fn indep(&self) -> &[SVector<f64, D>] {
        &self.indep
    }

    /// The axis-aligned remainder radius (entry-wise >= 0).
    #[inline]
    pub fn rem(&self) -> &SVector<f64, D> {
        &self.rem
    }

    /// Any value (a non-finite one: the set may be anywhere, rule 5).
    pub fn point(center: SVector<f64, D>) -> Self {
        SparsePolyZonotope {
            center,
            dep: Poly::new(),
            indep: Vec::new(),
            rem: SVector::zeros(),
        }
    }

    /// All generators independent.
    pub fn from_zonotope(z: &Zonotope<D>) -> Self {
        SparsePolyZonotope {
            center: z.center,
            dep: Poly::new(),
            indep: z.generators.clone(),
            rem: z.rem,
        }
    }

    /// Sum of |c|, |g|, |h| and r: the magnitude that rounding errors scale with.
    pub fn magnitude(&self) -> SVector<f64, D> {
        let mut m = self.center.abs() + self.dep.abs_sum() + self.rem;
        for h in &self.indep {
            m += h.abs();
        }
        m
    }

    /// Exact sum of two polynomial maps: a dependent factor id means the same variable in
    /// both; with disjoint ids this is the Minkowski sum.
    pub fn add(&self, o: &Self) -> Self {
        let mut dep = self.dep.clone();
        // Merging equal monomials is for tightness only; with one side free of dependent
        // terms there is nothing to merge.
        let mult = if o.dep.is_empty() || self.dep.is_empty() {
            dep.extend(&o.dep);
            1
        } else {
            dep.extend(&o.dep);
            dep.compact()
        };
        let mut indep = self.indep.clone();
        indep.extend_from_slice(&o.indep);
        let err = (self.magnitude() + o.magnitude()).map(|x| dot_error(mult + 1, x));
        SparsePolyZonotope {
            center: self.center + o.center,
            dep,
            indep,
            rem: self.rem + o.rem + err,
        }
    }

    /// Minkowski sum of sets with independent factors. Panics if the dependent ids overlap
    /// (then [`Self::add`] is the operation meant).
    pub fn minkowski_sum(&self, o: &Self) -> Self {
        assert!(
            self.dep.ids.iter().all(|i| !o.dep.ids.contains(i)),
            "minkowski_sum of polynomial zonotopes sharing dependent factors; use add()"
        );
        self.add(o)
    }

    /// `{x + t}`.
    pub fn translate(&self, t: &SVector<f64, D>) -> Self {
        let mut z = self.clone();
        z.center += t;
        z.rem += (self.center.abs() + t.abs()) * EPS;
        z
    }

    /// Exact linear image `M PZ` plus rounding error.
    pub fn linear_map(&self, m: &SMatrix<f64, D, D>) -> Self {
        let err = abs_mat_vec(m, &self.magnitude()).map(|x| dot_error(D, x));
        SparsePolyZonotope {
            center: m * self.center,
            dep: self.dep.map(|g| m * g),
            indep: self.indep.iter().map(|h| m * h).collect(),
            rem: abs_mat_vec(m, &self.rem) + err,
        }
    }

    /// Zonotope enclosure: a monomial with only even exponents lies in [0, 1] (centre
    /// shift by g/2, generator g/2), every other one in [-1, 1].
    pub fn to_zonotope(&self) -> Zonotope<D> {
        let mut center = self.center;
        let mut gens = Vec::with_capacity(self.dep.len() + self.indep.len());
        let mut halves = 0usize;
        for i in 0..self.dep.len() {
            let g = self.dep.coeffs[i];
            if self.dep.all_even(i) {
                center += g * 0.5;
                gens.push(g * 0.5);
                halves += 1;
            } else {
                gens.push(g);
            }
        }
        gens.extend_from_slice(&self.indep);
        let rem = if halves > 0 {
            self.rem + self.magnitude().map(|x| dot_error(halves + 1, x))
        } else {
            self.rem
        };
        Zonotope {
            center,
            generators: gens,
            rem,
        }
    }

    /// Order reduction: keep the `max_dep` largest dependent terms (the others lose their
    /// dependency and become independent generators), then Girard-reduce the independent
    /// generators to `max_indep` (the rest go to the remainder box).
    pub fn reduce(&mut self, max_dep: usize, max_indep: usize) {
        if self.dep.len() > max_dep {
            let removed = self.dep.split_smallest(max_dep);
            let as_pz = SparsePolyZonotope {
                center: SVector::zeros(),
                dep: removed,
                indep: Vec::new(),
                rem: SVector::zeros(),
            };
            let z = as_pz.to_zonotope();
            self.center += z.center;
            self.indep.extend(z.generators);
            self.rem += z.rem + (self.center.abs() + z.center.abs()) * EPS;
        }
        if self.indep.len() > max_indep {
            let score = |g: &SVector<f64, D>| g.abs().sum() - g.abs().max();
            self.indep
                .select_nth_unstable_by(max_indep, |a, b| score(b).total_cmp(&score(a)));
            let removed = self.indep.split_off(max_indep);
            let n = removed.len();
            let boxed = removed.iter().fold(SVector::<f64, D>::zeros(), |a, g| a + g.abs());
            self.rem += boxed.map(|x| up(x + dot_error(n, x)));
        }
    }

    /// Slice: fix dependent factor `id` to `v in [-1, 1]`. The result contains exactly the
    /// points whose factor `id` equals `v` (plus rounding).
    pub fn slice(&self, id: u32, v: f64) -> Self {
        assert!((-1.0..=1.0).contains(&v), "slice value {v} outside [-1, 1]");
        let mut z = self.clone();
        // Terms whose exponents become all-zero move into the centre.
        let mult = z.dep.substitute(id, v);
        let mut keep = Poly {
            ids: z.dep.ids.clone(),
            exps: Vec::new(),
            coeffs: Vec::new(),
        };
        for t in 0..z.dep.len() {
            let e = z.dep.exps_of(t);
            if e.iter().all(|&x| x == 0) {
                z.center += z.dep.coeffs[t];
            } else {
                keep.exps.extend_from_slice(e);
                keep.coeffs.push(z.dep.coeffs[t]);
            }
        }
        keep.compact();
        z.dep = keep;
        z.rem += self.magnitude().map(|x| dot_error(mult + 4, x));
        z
    }

    /// The point for dependent factor values `alpha(id)` and independent values `beta`
    /// (cycled), remainder at `gamma` (cycled). Used by tests to sample the set.
    pub fn eval(&self, alpha: &dyn Fn(u32) -> f64, beta: &[f64], gamma: &[f64]) -> SVector<f64, D> {
        let mut x = self.center;
        for i in 0..self.dep.len() {
            x += self.dep.coeffs[i] * self.dep.monomial(i, alpha);
        }
        for (j, h) in self.indep.iter().enumerate() {
            x += h * beta[j % beta.len()];
        }
        for k in 0..D {
            x[k] += self.rem[k] * gamma[k % gamma.len()];
        }
        x
    }

    pub fn is_finite(&self) -> bool {
        self.center.is_finite()
            && self.dep.coeffs.iter().all(|c| c.is_finite())
            && self.indep.iter().all(Coef::is_finite)
            && self.rem.is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    fn v3() -> impl Strategy<Value = Vector3<f64>> {
        (-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }

    /// A random PZ over factor ids 0..4 with exponents 0..=2.
    fn pz() -> impl Strategy<Value = PolyZonotope3> {
        (
            v3(),
            proptest::collection::vec((v3(), proptest::array::uniform4(0u8..=2)), 0..8),
            proptest::collection::vec(v3(), 0..3),
        )
            .prop_map(|(c, terms, indep)| {
                let mut dep = Poly {
                    ids: vec![0, 1, 2, 3],
                    exps: Vec::new(),
                    coeffs: Vec::new(),
                };
                for (g, e) in terms {
                    dep.exps.extend_from_slice(&e);
                    dep.coeffs.push(g);
                }
                dep.compact();
                SparsePolyZonotope {
                    center: c,
                    dep,
                    indep,
                    rem: Vector3::new(0.01, 0.0, 0.02),
                }
            })
    }

    fn alpha_of(a: [f64; 4]) -> impl Fn(u32) -> f64 {
        move |id| a[id as usize]
    }

    proptest! {
        #[test]
        fn enclosures_contain_samples(x in pz(), y in pz(), a in proptest::array::uniform4(-1.0f64..=1.0),
                                      b in proptest::collection::vec(-1.0f64..=1.0, 4), m in proptest::array::uniform9(-2.0f64..2.0)) {
            let f = alpha_of(a);
            let p = x.eval(&f, &b, &b);
            let q = y.eval(&f, &b[1..], &b[2..]);
            // Zonotope enclosure.
            prop_assert!(x.to_zonotope().may_contain_point(&p));
            // Exact dependent sum: same alpha in both.
            prop_assert!(x.add(&y).to_zonotope().may_contain_point(&(p + q)));
            // Linear map.
            let m = nalgebra::Matrix3::from_row_slice(&m);
            prop_assert!(x.linear_map(&m).to_zonotope().may_contain_point(&(m * p)));
            // Reduction keeps containment.
            let mut r = x.clone();
            r.reduce(2, 1);
            prop_assert!(r.dep.len() <= 2 && r.indep.len() <= 1);
            prop_assert!(r.to_zonotope().may_contain_point(&p));
        }

        #[test]
        fn slicing_is_exact_for_the_fixed_factor(x in pz(), a in proptest::array::uniform4(-1.0f64..=1.0), b in proptest::collection::vec(-1.0f64..=1.0, 4)) {
            let f = alpha_of(a);
            let p = x.eval(&f, &b, &b);
            let s = x.slice(2, a[2]);
            prop_assert!(!s.dep.ids.contains(&2));
            let q = s.eval(&f, &b, &[0.0]);
            // The sliced set evaluated at the same remaining factors gives the same point
            // up to the remainder (which only carries rounding and the original r).
            let tol = (s.rem - x.rem).abs().max() + 1e-12;
            let pr = x.eval(&f, &b, &[0.0]);
            prop_assert!((q - pr).abs().max() <= tol, "{q} vs {pr}");
            prop_assert!(s.to_zonotope().may_contain_point(&p));
        }
    }

    #[test]
    fn even_monomials_use_half_range() {
        // c + g x^2 over x in [-1,1] is the segment [c, c+g], not [c-g, c+g].
        let mut dep = Poly::single(0, Vector3::new(1.0, 0.0, 0.0));
        dep.exps[0] = 2;
        let x = SparsePolyZonotope {
            center: Vector3::zeros(),
            dep,
            indep: vec![],
            rem: Vector3::zeros(),
        };
        let z = x.to_zonotope();
        assert!(z.may_contain_point(&Vector3::new(0.99, 0.0, 0.0)));
        assert!(!z.may_contain_point(&Vector3::new(-0.01, 0.0, 0.0)));
    }

    #[test]
    #[should_panic(expected = "sharing dependent factors")]
    fn minkowski_sum_refuses_shared_factors() {
        let x = SparsePolyZonotope {
            center: Vector3::zeros(),
            dep: Poly::single(0, Vector3::x()),
            indep: vec![],
            rem: Vector3::zeros(),
        };
        let _ = x.minkowski_sum(&x);
    }
}
