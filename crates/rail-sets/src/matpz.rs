//! 3x3 matrix polynomial zonotopes `{C + sum_i G_i prod_k alpha_k^{E_ki} + [-R, R]}`: the
//! dependent part is a matrix polynomial over the same factors as [`SparsePolyZonotope`],
//! the remainder `R >= 0` an entry-wise interval radius. Rotation sets (Lemma 2) and their
//! chained products (Thm. 3) live here.

use crate::poly::Poly;
use crate::polyzonotope::PolyZonotope3;
use crate::rounding::{dot_error, up, EPS};
use nalgebra::{Matrix3, Vector3};

/// Fields are private (the remainder is an entry-wise radius, never negative);
/// [`MatPolyZonotope::try_new`] checks them.
#[derive(Clone, Debug, PartialEq)]
pub struct MatPolyZonotope {
    pub(crate) center: Matrix3<f64>,
    pub(crate) dep: Poly<Matrix3<f64>>,
    pub(crate) rem: Matrix3<f64>,
}

#[inline]
fn round_up_mat(m: Matrix3<f64>) -> Matrix3<f64> {
    m.map(|x| up(x * (1.0 + 16.0 * EPS)))
}

/// Entries in {0, 1, -1}, exactly one non-zero per row and per column (the right angles of
/// DH tables such as the Panda's).
fn is_signed_permutation(m: &Matrix3<f64>) -> bool {
    let unit = |x: f64| x == 0.0 || x.abs() == 1.0;
    m.iter().all(|&x| unit(x))
        && (0..3).all(|i| m.row(i).iter().filter(|x| **x != 0.0).count() == 1)
        && (0..3).all(|j| m.column(j).iter().filter(|x| **x != 0.0).count() == 1)
}

impl MatPolyZonotope {
    /// `{C + dep(alpha) + [-R, R]}`: refuses non-finite values and a negative remainder.
    pub fn try_new(center: Matrix3<f64>, dep: Poly<Matrix3<f64>>, rem: Matrix3<f64>) -> Result<Self, crate::SetError> {
        crate::zonotope::check_finite("center", center.iter())?;
        crate::zonotope::check_radius("rem", rem.iter())?;
        Ok(MatPolyZonotope { center, dep, rem })
    }

    #[inline]
    pub fn center(&self) -> &Matrix3<f64> {
        &self.center
    }

    #[inline]
    pub fn dep(&self) -> &Poly<Matrix3<f64>> {
        &self.dep
    }

    /// The entry-wise remainder radius (>= 0).
    #[inline]
    pub fn rem(&self) -> &Matrix3<f64> {
        &self.rem
    }

    /// Any value (a non-finite one: the set may be anywhere, rule 5).
    pub fn constant(c: Matrix3<f64>) -> Self {
        MatPolyZonotope {
            center: c,
            dep: Poly::new(),
            rem: Matrix3::zeros(),
        }
    }

    pub fn identity() -> Self {
        Self::constant(Matrix3::identity())
    }

    /// Entry-wise bound of `|A|` over the set, excluding the remainder.
    pub fn abs_poly(&self) -> Matrix3<f64> {
        self.center.abs() + self.dep.abs_sum()
    }

    /// `A x` for a constant vector `x`.
    pub fn mul_const_vec(&self, x: &Vector3<f64>) -> PolyZonotope3 {
        let xa = x.abs();
        let err = round_up_mat(self.abs_poly()) * xa;
        let rem = round_up_mat(self.rem) * xa + err.map(|v| dot_error(3, v));
        PolyZonotope3 {
            center: self.center * x,
            dep: self.dep.map(|g| g * x),
            indep: Vec::new(),
            rem: rem.map(up),
        }
    }

    /// The set product `{A x : A in self, x in pz}` over shared dependent factors.
    /// Products of a dependent term with an independent generator become new independent
    /// generators (their factor `alpha^E beta` ranges over [-1, 1]).
    pub fn mul_pz(&self, x: &PolyZonotope3) -> PolyZonotope3 {
        let (dep, mult) = Poly::product(&self.center, &self.dep, &x.center, &x.dep, |a, v| a * v);
        let mut indep = Vec::with_capacity(x.indep.len() * (1 + self.dep.len()));
        for h in &x.indep {
            indep.push(self.center * h);
            for g in &self.dep.coeffs {
                indep.push(g * h);
            }
        }
        let a_abs = round_up_mat(self.abs_poly());
        let x_poly = x.magnitude() - x.rem;
        let x_poly = x_poly.map(|v| up(v.max(0.0) * (1.0 + 8.0 * EPS)));
        // (A + dA)(x + dx) - A x = A dx + dA x + dA dx, plus rounding of A x.
        let rem = a_abs * x.rem
            + round_up_mat(self.rem) * (x_poly + x.rem)
            + (a_abs * x_poly).map(|v| dot_error(3 + mult, v));
        PolyZonotope3 {
            center: self.center * x.center,
            dep,
            indep,
            rem: rem.map(up),
        }
    }

    /// The set product `{A B : A in self, B in o}` over shared dependent factors.
    pub fn mul_mat(&self, o: &MatPolyZonotope) -> MatPolyZonotope {
        let (dep, mult) = Poly::product(&self.center, &self.dep, &o.center, &o.dep, |a, b| a * b);
        let a_abs = round_up_mat(self.abs_poly());
        let b_abs = round_up_mat(o.abs_poly());
        let rem =
            a_abs * o.rem + round_up_mat(self.rem) * (b_abs + o.rem) + (a_abs * b_abs).map(|v| dot_error(3 + mult, v));
        MatPolyZonotope {
            center: self.center * o.center,
            dep,
            rem: round_up_mat(rem),
        }
    }

    /// `M A` for a constant matrix `M`.
    pub fn left_mul_const(&self, m: &Matrix3<f64>) -> MatPolyZonotope {
        let ma = round_up_mat(m.abs());
        let rem = ma * self.rem + (ma * round_up_mat(self.abs_poly())).map(|v| dot_error(3, v));
        MatPolyZonotope {
            center: m * self.center,
            dep: self.dep.map(|g| m * g),
            rem: round_up_mat(rem),
        }
    }

    /// `A M` for a constant matrix `M`.
    pub fn right_mul_const(&self, m: &Matrix3<f64>) -> MatPolyZonotope {
        if is_signed_permutation(m) {
            // Entries of M are 0 or +-1 with one non-zero per column: every product entry is
            // one entry of the factor, possibly negated, so the product is exact (no rule-3
            // error) and the remainder is permuted.
            return MatPolyZonotope {
                center: self.center * m,
                dep: self.dep.map(|g| g * m),
                rem: self.rem * m.abs(),
            };
        }
        let ma = round_up_mat(m.abs());
        let rem = self.rem * ma + (round_up_mat(self.abs_poly()) * ma).map(|v| dot_error(3, v));
        MatPolyZonotope {
            center: self.center * m,
            dep: self.dep.map(|g| g * m),
            rem: round_up_mat(rem),
        }
    }

    /// Keep the `max_dep` largest dependent terms; the others go to the remainder (for a
    /// term with only even exponents its monomial is in [0, 1]: centre shift G/2,
    /// remainder |G|/2).
    pub fn reduce(&mut self, max_dep: usize) {
        if self.dep.len() <= max_dep {
            return;
        }
        let removed = self.dep.split_smallest(max_dep);
        let mut shift = Matrix3::zeros();
        let mut boxed = Matrix3::zeros();
        for i in 0..removed.len() {
            let g = removed.coeffs[i];
            if removed.all_even(i) {
                shift += g * 0.5;
                boxed += g.abs() * 0.5;
            } else {
                boxed += g.abs();
            }
        }
        let n = removed.len() + 1;
        let err = (self.center.abs() + shift.abs() + boxed).map(|v| dot_error(n, v));
        self.center += shift;
        self.rem = round_up_mat(self.rem + boxed + err);
    }

    /// A member of the set: dependent factors at `alpha(id)`, remainder at `delta * R`
    /// (entry-wise, |delta| <= 1). Used by tests.
    pub fn eval(&self, alpha: &dyn Fn(u32) -> f64, delta: &Matrix3<f64>) -> Matrix3<f64> {
        let mut m = self.center;
        for i in 0..self.dep.len() {
            m += self.dep.coeffs[i] * self.dep.monomial(i, alpha);
        }
        m + self.rem.component_mul(delta)
    }

    /// Does the set contain `m` when its dependent factors take the values `alpha`? Exact
    /// for the polynomial part, with the remainder as tolerance. Used by tests.
    pub fn contains_at(&self, alpha: &dyn Fn(u32) -> f64, m: &Matrix3<f64>) -> bool {
        let c = self.eval(alpha, &Matrix3::zeros());
        let scale = self.abs_poly().max() + m.abs().max();
        (c - m)
            .iter()
            .zip(self.rem.iter())
            .all(|(d, r)| d.abs() <= r + 64.0 * EPS * scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn mat() -> impl Strategy<Value = Matrix3<f64>> {
        proptest::array::uniform9(-1.5f64..1.5).prop_map(|a| Matrix3::from_row_slice(&a))
    }

    fn mpz(id0: u32) -> impl Strategy<Value = MatPolyZonotope> {
        (mat(), proptest::collection::vec((mat(), 0u32..3, 1u8..=2), 0..5), mat()).prop_map(move |(c, terms, r)| {
            let mut dep = Poly::new();
            for (g, id, e) in terms {
                let mut t = Poly::single(id0 + id, g);
                t.exps[0] = e;
                dep.extend(&t);
            }
            dep.compact();
            MatPolyZonotope {
                center: c,
                dep,
                rem: r.abs() * 0.05,
            }
        })
    }

    #[test]
    fn checked_constructors_refuse_invalid_parts() {
        let dep = Poly::single(0, Matrix3::identity());
        assert!(MatPolyZonotope::try_new(Matrix3::identity(), dep.clone(), Matrix3::zeros()).is_ok());
        let mut neg = Matrix3::zeros();
        neg[(1, 2)] = -1e-9;
        assert!(MatPolyZonotope::try_new(Matrix3::identity(), dep.clone(), neg).is_err());
        let mut nan = Matrix3::identity();
        nan[(0, 0)] = f64::NAN;
        assert!(MatPolyZonotope::try_new(nan, dep, Matrix3::zeros()).is_err());
        assert!(Poly::try_new(vec![1, 1], vec![1, 1], vec![Matrix3::identity()]).is_err());
        assert!(Poly::try_new(vec![1, 2], vec![1], vec![Matrix3::identity()]).is_err());
        assert!(Poly::try_new(vec![1], vec![1], vec![nan]).is_err());
    }

    proptest! {
        #[test]
        fn products_contain_sampled_products(a in mpz(0), b in mpz(1), a_alpha in proptest::array::uniform4(-1.0f64..=1.0),
                                             da in mat(), db in mat(), v in proptest::array::uniform3(-2.0f64..2.0),
                                             beta in -1.0f64..=1.0, perm in 0usize..48) {
            let f = |id: u32| a_alpha[id as usize];
            let clamp = |m: Matrix3<f64>| m.map(|x| x.clamp(-1.0, 1.0));
            let am = a.eval(&f, &clamp(da));
            let bm = b.eval(&f, &clamp(db));
            // Matrix times matrix, shared factor ids 1, 2.
            let ab = a.mul_mat(&b);
            prop_assert!(ab.contains_at(&f, &(am * bm)));
            // Matrix times a PZ vector with one dependent and one independent generator.
            let v = Vector3::from(v);
            let x = PolyZonotope3 {
                center: v,
                dep: Poly::single(2, Vector3::new(0.3, -0.2, 0.1)),
                indep: vec![Vector3::new(0.0, 0.5, 0.0)],
                rem: Vector3::new(0.01, 0.01, 0.0),
            };
            let xv = x.eval(&f, &[beta], &[beta]);
            prop_assert!(a.mul_pz(&x).to_zonotope().may_contain_point(&(am * xv)));
            prop_assert!(a.mul_const_vec(&v).to_zonotope().may_contain_point(&(am * v)));
            let m = clamp(da) * 2.0;
            prop_assert!(a.left_mul_const(&m).contains_at(&f, &(m * am)));
            prop_assert!(a.right_mul_const(&m).contains_at(&f, &(am * m)));
            // The exact path for signed permutations (DH right angles).
            let cols = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]][perm % 6];
            let p = Matrix3::from_fn(|i, j| if cols[j] == i { if (perm / 6) >> j & 1 == 1 { -1.0 } else { 1.0 } } else { 0.0 });
            prop_assert!(is_signed_permutation(&p));
            prop_assert!(a.right_mul_const(&p).contains_at(&f, &(am * p)));
            let mut r = a.clone();
            r.reduce(1);
            prop_assert!(r.dep.len() <= 1);
            prop_assert!(r.mul_const_vec(&v).to_zonotope().may_contain_point(&(am * v)));
        }
    }
}
