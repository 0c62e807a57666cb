//! Polynomial terms shared by vector and matrix polynomial zonotopes.
//!
//! A [`Poly`] is a sum of terms `coef_i * prod_k alpha_{ids[k]}^{E[i][k]}` over
//! dependent factors `alpha in [-1, 1]`, identified by global `u32` ids (the sparse
//! representation of Kochdumper & Althoff, "Sparse polynomial zonotopes", 2020). The
//! constant term lives outside, in the owning set's centre.

use nalgebra::SMatrix;
use smallvec::SmallVec;

/// Coefficient of a polynomial term: a vector or a matrix of `f64`.
pub trait Coef: Copy + std::fmt::Debug {
    fn zero() -> Self;
    fn add(&self, o: &Self) -> Self;
    fn scale(&self, s: f64) -> Self;
    /// Entry-wise absolute value.
    fn abs(&self) -> Self;
    /// Size used to rank terms for reduction.
    fn norm(&self) -> f64;
    fn is_zero(&self) -> bool;
    fn is_finite(&self) -> bool;
}

impl<const R: usize, const C: usize> Coef for SMatrix<f64, R, C> {
    #[inline]
    fn zero() -> Self {
        SMatrix::zeros()
    }
    #[inline]
    fn add(&self, o: &Self) -> Self {
        self + o
    }
    #[inline]
    fn scale(&self, s: f64) -> Self {
        self * s
    }
    #[inline]
    fn abs(&self) -> Self {
        SMatrix::abs(self)
    }
    #[inline]
    fn norm(&self) -> f64 {
        self.iter().map(|x| x.abs()).sum()
    }
    #[inline]
    fn is_zero(&self) -> bool {
        self.iter().all(|&x| x == 0.0)
    }
    #[inline]
    fn is_finite(&self) -> bool {
        self.iter().all(|x| x.is_finite())
    }
}

/// Dependent polynomial terms. `exps` holds `coeffs.len()` rows of `ids.len()` exponents.
/// Fields are private: the ids are strictly increasing (the products and sums merge id
/// lists and rely on it to keep a factor one variable) and the exponent table has one row
/// per term, which [`Poly::try_new`] checks.
///
/// ```
/// use nalgebra::Vector2;
/// use rail_sets::Poly;
/// // 1.0 * a0 * a3^2 + 0.5 * a3
/// let p = Poly::try_new(vec![0, 3], vec![1, 2, 0, 1], vec![Vector2::new(1.0, 0.0), Vector2::new(0.5, 0.0)]).unwrap();
/// assert_eq!(p.len(), 2);
/// assert!(Poly::try_new(vec![3, 0], vec![1, 2], vec![Vector2::new(1.0, 0.0)]).is_err());
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Poly<T> {
    pub(crate) ids: Vec<u32>,
    pub(crate) exps: Vec<u8>,
    pub(crate) coeffs: Vec<T>,
}

impl<T: Coef> Default for Poly<T> {
    fn default() -> Self {
        Poly {
            ids: Vec::new(),
            exps: Vec::new(),
            coeffs: Vec::new(),
        }
    }
}

/// Positions of one operand's ids in a union (on the stack for the verifier's sizes).
type IdMap = SmallVec<[usize; 32]>;

/// Union of two sorted id lists, with the position of each operand's ids in the union.
fn merge_ids(a: &[u32], b: &[u32]) -> (Vec<u32>, IdMap, IdMap) {
    let mut u = Vec::with_capacity(a.len() + b.len());
    let (mut i, mut j) = (0, 0);
    let (mut ma, mut mb) = (IdMap::with_capacity(a.len()), IdMap::with_capacity(b.len()));
    while i < a.len() || j < b.len() {
        if j == b.len() || (i < a.len() && a[i] < b[j]) {
            ma.push(u.len());
            u.push(a[i]);
            i += 1;
        } else if i == a.len() || b[j] < a[i] {
            mb.push(u.len());
            u.push(b[j]);
            j += 1;
        } else {
            ma.push(u.len());
            mb.push(u.len());
            u.push(a[i]);
            i += 1;
            j += 1;
        }
    }
    (u, ma, mb)
}

/// An exponent row packed into one integer, 4 bits per factor, the first factor highest
/// (so integer order is the rows' lexicographic order); `None` when it does not fit
/// (more than 32 factors or an exponent above 15).
#[inline]
fn packed_key(row: &[u8]) -> Option<u128> {
    if row.len() > 32 {
        return None;
    }
    row.iter()
        .try_fold(0u128, |k, &e| if e < 16 { Some((k << 4) | e as u128) } else { None })
}

impl<T: Coef> Poly<T> {
    pub fn new() -> Self {
        Self::default()
    }

    /// Terms `coeffs[t] * prod_k alpha_{ids[k]}^{exps[t * ids.len() + k]}`: refuses ids not
    /// strictly increasing, an exponent table of the wrong size and non-finite coefficients.
    pub fn try_new(ids: Vec<u32>, exps: Vec<u8>, coeffs: Vec<T>) -> Result<Self, crate::SetError> {
        if let Some(i) = (1..ids.len()).find(|&i| ids[i - 1] >= ids[i]) {
            return Err(crate::SetError::new(format!(
                "ids must be strictly increasing: ids[{}] = {} then ids[{i}] = {}",
                i - 1,
                ids[i - 1],
                ids[i]
            )));
        }
        if exps.len() != coeffs.len() * ids.len() {
            return Err(crate::SetError::new(format!(
                "exps: {} exponents, expected {} terms x {} ids",
                exps.len(),
                coeffs.len(),
                ids.len()
            )));
        }
        if let Some(t) = coeffs.iter().position(|c| !c.is_finite()) {
            return Err(crate::SetError::new(format!("coeffs[{t}] is not finite")));
        }
        Ok(Poly { ids, exps, coeffs })
    }

    /// The factor ids, strictly increasing.
    #[inline]
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// The exponent table, one row of `ids().len()` per term.
    #[inline]
    pub fn exps(&self) -> &[u8] {
        &self.exps
    }

    #[inline]
    pub fn coeffs(&self) -> &[T] {
        &self.coeffs
    }

    /// One term `coef * alpha_id^1`.
    pub fn single(id: u32, coef: T) -> Self {
        Poly {
            ids: vec![id],
            exps: vec![1],
            coeffs: vec![coef],
        }
    }

    #[inline]
    pub fn len(&self) -> usize {
        self.coeffs.len()
    }

    #[inline]
    pub fn is_empty(&self) -> bool {
        self.coeffs.is_empty()
    }

    #[inline]
    pub fn n_ids(&self) -> usize {
        self.ids.len()
    }

    /// Exponents of term `i`, one per entry of `ids`.
    #[inline]
    pub fn exps_of(&self, i: usize) -> &[u8] {
        let p = self.ids.len();
        &self.exps[i * p..(i + 1) * p]
    }

    /// True when every exponent of term `i` is even, so its monomial lies in `[0, 1]`.
    #[inline]
    pub fn all_even(&self, i: usize) -> bool {
        self.exps_of(i).iter().all(|e| e % 2 == 0)
    }

    /// Sum of the entry-wise absolute coefficients.
    pub fn abs_sum(&self) -> T {
        self.coeffs.iter().fold(T::zero(), |acc, c| acc.add(&c.abs()))
    }

    /// Value of the monomial of term `i` at the given factor values (missing ids: 0).
    pub fn monomial(&self, i: usize, value_of: &dyn Fn(u32) -> f64) -> f64 {
        self.exps_of(i)
            .iter()
            .zip(&self.ids)
            .map(|(&e, &id)| value_of(id).powi(e as i32))
            .product()
    }

    /// Append our exponent rows re-expressed in a larger id list of `n_union` ids (a sorted
    /// superset), given where ours go.
    fn remap_exps_into(&self, n_union: usize, map: &[usize], out: &mut Vec<u8>) {
        let p = self.ids.len();
        let start = out.len();
        out.resize(start + self.len() * n_union, 0);
        for t in 0..self.len() {
            for k in 0..p {
                out[start + t * n_union + map[k]] = self.exps[t * p + k];
            }
        }
    }

    /// Append the terms of `o` (same factors mean the same variable: this is the exact sum
    /// of the two polynomials, not a Minkowski sum).
    pub fn extend(&mut self, o: &Poly<T>) {
        if o.is_empty() {
            return;
        }
        if self.ids == o.ids {
            self.exps.extend_from_slice(&o.exps);
            self.coeffs.extend_from_slice(&o.coeffs);
            return;
        }
        let (u, ma, mb) = merge_ids(&self.ids, &o.ids);
        let mut e = Vec::with_capacity((self.len() + o.len()) * u.len());
        self.remap_exps_into(u.len(), &ma, &mut e);
        o.remap_exps_into(u.len(), &mb, &mut e);
        self.ids = u;
        self.exps = e;
        self.coeffs.extend_from_slice(&o.coeffs);
    }

    /// Map every coefficient.
    pub fn map<U: Coef>(&self, f: impl Fn(&T) -> U) -> Poly<U> {
        Poly {
            ids: self.ids.clone(),
            exps: self.exps.clone(),
            coeffs: self.coeffs.iter().map(f).collect(),
        }
    }

    /// Do all terms have distinct monomials? (Pairwise for small polynomials, which is
    /// what the verifier multiplies; larger ones report `false` and get compacted.)
    fn is_compact_hint(&self) -> bool {
        let n = self.len();
        if n > 32 {
            return false;
        }
        let p = self.ids.len();
        // Packed rows compare as integers (no slice comparison per pair).
        let mut keys = [0u128; 32];
        for (t, key) in keys.iter_mut().enumerate().take(n) {
            match packed_key(&self.exps[t * p..(t + 1) * p]) {
                Some(k) => *key = k,
                None => return (0..n).all(|i| ((i + 1)..n).all(|j| self.exps_of(i) != self.exps_of(j))),
            }
        }
        let keys = &keys[..n];
        (0..n).all(|i| keys[i + 1..].iter().all(|&k| k != keys[i]))
    }

    /// Remove terms whose coefficient is exactly zero.
    pub fn drop_zeros(&mut self) {
        let p = self.ids.len();
        let n = self.len();
        let mut w = 0;
        for t in 0..n {
            if !self.coeffs[t].is_zero() {
                if w != t {
                    self.coeffs[w] = self.coeffs[t];
                    self.exps.copy_within(t * p..(t + 1) * p, w * p);
                }
                w += 1;
            }
        }
        self.coeffs.truncate(w);
        self.exps.truncate(w * p);
    }

    /// Merge terms with equal exponents, drop zero coefficients and ids no longer used.
    /// Returns the largest number of terms merged into one (for the rounding bound).
    pub fn compact(&mut self) -> usize {
        let p = self.ids.len();
        let n = self.len();
        let mut max_mult = 1;
        if n > 1 && p > 0 {
            let exps = &self.exps;
            // Hot path of the verifier: up to 32 factors with exponents below 16 pack into a
            // u128 key (lexicographic order preserved), far cheaper to sort than slices.
            let mut order: SmallVec<[(u128, u32); 64]> = SmallVec::with_capacity(n);
            let packed = p <= 32 && exps.iter().all(|&e| e < 16);
            if packed {
                order.extend((0..n).map(|t| {
                    let key = exps[t * p..(t + 1) * p]
                        .iter()
                        .fold(0u128, |k, &e| (k << 4) | e as u128);
                    (key, t as u32)
                }));
                order.sort_unstable();
            } else {
                order.extend((0..n).map(|t| (0, t as u32)));
                order.sort_unstable_by(|&(_, a), &(_, b)| {
                    let (a, b) = (a as usize, b as usize);
                    exps[a * p..(a + 1) * p].cmp(&exps[b * p..(b + 1) * p])
                });
            }
            let mut new_e = Vec::with_capacity(self.exps.len());
            let mut new_c: Vec<T> = Vec::with_capacity(n);
            let mut run = 0;
            for (k, &(key, t)) in order.iter().enumerate() {
                let t = t as usize;
                let row = &exps[t * p..(t + 1) * p];
                let same = k > 0
                    && if packed {
                        key == order[k - 1].0
                    } else {
                        row == &new_e[new_e.len() - p..]
                    };
                if same {
                    let last = new_c.len() - 1;
                    new_c[last] = new_c[last].add(&self.coeffs[t]);
                    run += 1;
                    max_mult = max_mult.max(run);
                } else {
                    new_e.extend_from_slice(row);
                    new_c.push(self.coeffs[t]);
                    run = 1;
                }
            }
            self.exps = new_e;
            self.coeffs = new_c;
        }
        self.drop_zeros();
        let w = self.len();
        // Drop ids with exponent 0 in every term.
        let keep: SmallVec<[usize; 32]> = (0..p).filter(|&k| (0..w).any(|t| self.exps[t * p + k] != 0)).collect();
        if keep.len() < p {
            let mut e = Vec::with_capacity(w * keep.len());
            for t in 0..w {
                for &k in &keep {
                    e.push(self.exps[t * p + k]);
                }
            }
            self.ids = keep.iter().map(|&k| self.ids[k]).collect();
            self.exps = e;
        }
        max_mult
    }

    /// Product of `(ca + a)` and `(cb + b)` with bilinear `f`, without the constant term
    /// `f(ca, cb)` (returned separately by the caller). Terms are merged.
    /// Returns the terms and the largest merge multiplicity.
    pub fn product<U: Coef, V: Coef>(
        ca: &T,
        a: &Poly<T>,
        cb: &U,
        b: &Poly<U>,
        f: impl Fn(&T, &U) -> V,
    ) -> (Poly<V>, usize) {
        let (u, ma, mb) = merge_ids(&a.ids, &b.ids);
        let p = u.len();
        let disjoint = p == a.ids.len() + b.ids.len();
        let n = a.len() + b.len() + a.len() * b.len();
        // Rows: b's terms, a's terms, then every product (exponents add).
        let mut exps = Vec::with_capacity(n * p);
        b.remap_exps_into(p, &mb, &mut exps);
        a.remap_exps_into(p, &ma, &mut exps);
        let mut coeffs = Vec::with_capacity(n);
        coeffs.extend(b.coeffs.iter().map(|c| f(ca, c)));
        coeffs.extend(a.coeffs.iter().map(|c| f(c, cb)));
        let rows = exps.len();
        for i in 0..a.len() {
            for j in 0..b.len() {
                let (ri, rj) = ((b.len() + i) * p, j * p);
                for k in 0..p {
                    let s = exps[ri + k] as u16 + exps[rj + k] as u16;
                    exps.push(u8::try_from(s).expect("exponent overflow (> 255)"));
                }
                coeffs.push(f(&a.coeffs[i], &b.coeffs[j]));
            }
        }
        debug_assert_eq!(exps.len(), rows + a.len() * b.len() * p);
        let mut out = Poly { ids: u, exps, coeffs };
        // With disjoint factor sets (a new joint times the chain so far) and compact
        // operands, all products are distinct monomials: nothing to merge.
        let mult = if disjoint && a.is_compact_hint() && b.is_compact_hint() {
            out.drop_zeros();
            1
        } else {
            out.compact()
        };
        (out, mult)
    }

    /// Keep the `keep` largest terms (by [`Coef::norm`]); return the removed ones.
    pub fn split_smallest(&mut self, keep: usize) -> Poly<T> {
        let n = self.len();
        if n <= keep {
            return Poly {
                ids: self.ids.clone(),
                exps: Vec::new(),
                coeffs: Vec::new(),
            };
        }
        let p = self.ids.len();
        let mut order: SmallVec<[usize; 64]> = (0..n).collect();
        let norms: SmallVec<[f64; 64]> = self.coeffs.iter().map(|c| c.norm()).collect();
        // Only the partition matters: O(n) selection instead of a sort.
        order.select_nth_unstable_by(keep, |&a, &b| norms[b].total_cmp(&norms[a]));
        let mut kept = Poly {
            ids: self.ids.clone(),
            exps: Vec::with_capacity(keep * p),
            coeffs: Vec::with_capacity(keep),
        };
        let mut removed = Poly {
            ids: self.ids.clone(),
            exps: Vec::new(),
            coeffs: Vec::new(),
        };
        for (r, &t) in order.iter().enumerate() {
            let dst = if r < keep { &mut kept } else { &mut removed };
            dst.exps.extend_from_slice(&self.exps[t * p..(t + 1) * p]);
            dst.coeffs.push(self.coeffs[t]);
        }
        *self = kept;
        self.compact();
        removed
    }

    /// Substitute `alpha_id = v` (|v| <= 1) and merge. Returns the merge multiplicity.
    pub fn substitute(&mut self, id: u32, v: f64) -> usize {
        let Some(k) = self.ids.iter().position(|&x| x == id) else {
            return 1;
        };
        let p = self.ids.len();
        for t in 0..self.len() {
            let e = self.exps[t * p + k];
            if e > 0 {
                self.coeffs[t] = self.coeffs[t].scale(v.powi(e as i32));
                self.exps[t * p + k] = 0;
            }
        }
        self.compact()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn merge_ids_union() {
        let (u, a, b) = merge_ids(&[1, 4, 7], &[2, 4, 9]);
        assert_eq!(u, vec![1, 2, 4, 7, 9]);
        assert_eq!(a.as_slice(), &[0, 2, 3]);
        assert_eq!(b.as_slice(), &[1, 2, 4]);
    }

    #[test]
    fn compact_merges_equal_monomials() {
        let mut p = Poly::single(3, Vector2::new(1.0, 0.0));
        p.extend(&Poly::single(3, Vector2::new(0.5, 1.0)));
        p.extend(&Poly::single(5, Vector2::new(0.0, 2.0)));
        let m = p.compact();
        assert_eq!(m, 2);
        assert_eq!(p.len(), 2);
        assert_eq!(p.ids, vec![3, 5]);
    }

    #[test]
    fn packed_and_unpacked_rows_merge_alike() {
        // Exponent 16 does not fit a 4-bit key: the slice-compared path must merge the same
        // monomials, in the same lexicographic order, as the packed one.
        for e in [3u8, 16] {
            let rows = [[e, 1], [0, 2], [e, 1], [0, 2], [1, 0]];
            let coeffs: Vec<Vector2<f64>> = (0..5).map(|i| Vector2::new(i as f64 + 1.0, 0.0)).collect();
            let mut p = Poly::try_new(vec![2, 7], rows.concat(), coeffs).unwrap();
            assert!(!p.is_compact_hint());
            assert_eq!(p.compact(), 2);
            assert_eq!(p.exps, vec![0, 2, 1, 0, e, 1]);
            let x: Vec<f64> = p.coeffs.iter().map(|c| c.x).collect();
            assert_eq!(x, vec![2.0 + 4.0, 5.0, 1.0 + 3.0]);
            assert!(p.is_compact_hint());
        }
        assert_eq!(packed_key(&[1, 15, 0]), Some(0x1f0));
        assert_eq!(packed_key(&[16]), None);
        assert_eq!(packed_key(&[0; 33]), None);
    }

    #[test]
    fn product_multiplies_polynomials() {
        // (1 + x)(2 + 3y) = 2 + 3y + 2x + 3xy
        let a = Poly::single(0, Vector2::new(1.0, 0.0));
        let b = Poly::single(1, Vector2::new(3.0, 0.0));
        let (p, _) = Poly::product(&Vector2::new(1.0, 0.0), &a, &Vector2::new(2.0, 0.0), &b, |u, v| {
            Vector2::new(u.x * v.x, 0.0)
        });
        let x = 0.3;
        let y = -0.7;
        let val: f64 = 2.0
            + (0..p.len())
                .map(|i| p.coeffs[i].x * p.monomial(i, &|id| if id == 0 { x } else { y }))
                .sum::<f64>();
        assert!((val - (1.0 + x) * (2.0 + 3.0 * y)).abs() < 1e-12);
    }
}
