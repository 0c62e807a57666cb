//! Closed intervals `[lo, hi]` with outward rounding (rounding rule 1).

use crate::rounding::{down, up};
use std::ops::{Add, Mul, Neg, Sub};

/// Why a set or a piece of geometry could not be built: the value named is invalid.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SetError {
    /// What was wrong, in words (`"lower bound 2 > upper bound 1"`).
    pub reason: String,
}

impl SetError {
    pub(crate) fn new(reason: impl Into<String>) -> Self {
        SetError { reason: reason.into() }
    }
}

impl std::fmt::Display for SetError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.reason)
    }
}

impl std::error::Error for SetError {}

/// A closed interval of reals.
///
/// Invariant (enforced by every constructor): `lo <= hi`, neither is NaN, `lo < +inf` and
/// `hi > -inf`. Unbounded intervals are allowed: they are the sound answer "anywhere" when
/// an intermediate overflows. Operations whose exact result is undefined in floating point
/// (`0 * inf`, `inf - inf`, a NaN argument) return [`Interval::ENTIRE`] (rounding rule 5).
///
/// ```
/// use rail_sets::Interval;
/// let a = Interval::try_new(0.0, 1.0).unwrap();
/// assert!((a + a).contains(2.0));
/// assert!(Interval::try_new(2.0, 1.0).is_err());
/// assert_eq!(Interval::hull_of(f64::NAN, 1.0), Interval::ENTIRE);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    // Crate-visible so the set kernel can read them directly; built only through the
    // constructors below.
    pub(crate) lo: f64,
    pub(crate) hi: f64,
}

impl Interval {
    /// The whole real line: what is known of a quantity whose computation overflowed.
    pub const ENTIRE: Interval = Interval {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };

    /// `[lo, hi]`, or an error when `lo > hi`, either is NaN, `lo = +inf` or `hi = -inf`.
    pub fn try_new(lo: f64, hi: f64) -> Result<Self, SetError> {
        if lo <= hi && lo < f64::INFINITY && hi > f64::NEG_INFINITY {
            Ok(Interval { lo, hi })
        } else {
            Err(SetError::new(format!(
                "invalid interval [{lo}, {hi}]: need lo <= hi, no NaN"
            )))
        }
    }

    /// `[lo, hi]`.
    ///
    /// # Panics
    /// When `[lo, hi]` is not a valid interval (see [`Interval::try_new`]); use `try_new` for
    /// values that come from outside.
    #[inline]
    pub fn new(lo: f64, hi: f64) -> Self {
        match Self::try_new(lo, hi) {
            Ok(i) => i,
            Err(e) => panic!("{e}"),
        }
    }

    /// Bounds computed by arithmetic: NaN (an undefined result) widens to the whole line.
    #[inline]
    fn computed(lo: f64, hi: f64) -> Self {
        if lo <= hi && lo < f64::INFINITY && hi > f64::NEG_INFINITY {
            Interval { lo, hi }
        } else if lo.is_nan() || hi.is_nan() || lo > hi {
            Interval::ENTIRE
        } else if lo == f64::INFINITY {
            Interval { lo: f64::MAX, hi }
        } else {
            Interval { lo, hi: f64::MIN }
        }
    }

    /// The degenerate interval `[x, x]`; a non-finite `x` gives the whole line.
    #[inline]
    pub fn point(x: f64) -> Self {
        if x.is_finite() {
            Interval { lo: x, hi: x }
        } else {
            Interval::ENTIRE
        }
    }

    /// The smallest interval containing both `a` and `b`, in any order; a NaN argument gives
    /// the whole line.
    #[inline]
    pub fn hull_of(a: f64, b: f64) -> Self {
        if a.is_nan() || b.is_nan() {
            return Interval::ENTIRE;
        }
        Self::computed(a.min(b), a.max(b))
    }

    /// `[c - r, c + r]` rounded outward.
    #[inline]
    pub fn centered(c: f64, r: f64) -> Self {
        Self::computed(down(c - r), up(c + r))
    }

    #[inline]
    pub fn lo(&self) -> f64 {
        self.lo
    }

    #[inline]
    pub fn hi(&self) -> f64 {
        self.hi
    }

    /// Both bounds finite.
    #[inline]
    pub fn is_bounded(&self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }

    #[inline]
    pub fn mid(&self) -> f64 {
        0.5 * (self.lo + self.hi)
    }

    /// An upper bound of the half width (rounded up).
    #[inline]
    pub fn rad(&self) -> f64 {
        up(0.5 * (self.hi - self.lo))
    }

    #[inline]
    pub fn width(&self) -> f64 {
        self.hi - self.lo
    }

    #[inline]
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    #[inline]
    pub fn contains_interval(&self, o: &Interval) -> bool {
        self.lo <= o.lo && o.hi <= self.hi
    }

    #[inline]
    pub fn intersects(&self, o: &Interval) -> bool {
        self.lo <= o.hi && o.lo <= self.hi
    }

    /// Intersection, or `None` when disjoint.
    #[inline]
    pub fn intersection(&self, o: &Interval) -> Option<Interval> {
        let lo = self.lo.max(o.lo);
        let hi = self.hi.min(o.hi);
        (lo <= hi).then(|| Self::computed(lo, hi))
    }

    #[inline]
    pub fn hull(&self, o: &Interval) -> Interval {
        Interval {
            lo: self.lo.min(o.lo),
            hi: self.hi.max(o.hi),
        }
    }

    /// Largest absolute value in the interval.
    #[inline]
    pub fn mag(&self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }

    /// Widen both sides by `r >= 0`, rounded outward.
    #[inline]
    pub fn inflate(&self, r: f64) -> Interval {
        Interval::computed(down(self.lo - r), up(self.hi + r))
    }

    /// Multiply by a scalar, rounded outward.
    #[inline]
    pub fn scale(&self, s: f64) -> Interval {
        let a = self.lo * s;
        let b = self.hi * s;
        Interval::computed(down(a.min(b)), up(a.max(b)))
    }

    /// The square `{x^2 : x in self}` (tighter than `self * self`).
    pub fn sqr(&self) -> Interval {
        if self.lo >= 0.0 {
            Interval::computed(down(self.lo * self.lo), up(self.hi * self.hi))
        } else if self.hi <= 0.0 {
            Interval::computed(down(self.hi * self.hi), up(self.lo * self.lo))
        } else {
            Interval::computed(0.0, up(self.mag() * self.mag()))
        }
    }
}

impl Add for Interval {
    type Output = Interval;
    #[inline]
    fn add(self, o: Interval) -> Interval {
        Interval::computed(down(self.lo + o.lo), up(self.hi + o.hi))
    }
}

impl Sub for Interval {
    type Output = Interval;
    #[inline]
    fn sub(self, o: Interval) -> Interval {
        Interval::computed(down(self.lo - o.hi), up(self.hi - o.lo))
    }
}

impl Neg for Interval {
    type Output = Interval;
    #[inline]
    fn neg(self) -> Interval {
        Interval {
            lo: -self.hi,
            hi: -self.lo,
        }
    }
}

impl Mul for Interval {
    type Output = Interval;
    #[inline]
    fn mul(self, o: Interval) -> Interval {
        let p = [self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi];
        // 0 * inf is NaN, which f64::min would skip: the product is then unknown.
        if p.iter().any(|x| x.is_nan()) {
            return Interval::ENTIRE;
        }
        let lo = p.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Interval::computed(down(lo), up(hi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn iv() -> impl Strategy<Value = (Interval, f64)> {
        (-1e3f64..1e3, 0.0f64..1e2, 0.0f64..=1.0).prop_map(|(c, r, t)| {
            let i = Interval::new(c - r, c + r);
            (i, i.lo + t * (i.hi - i.lo))
        })
    }

    proptest! {
        #[test]
        fn arithmetic_contains_samples((a, x) in iv(), (b, y) in iv()) {
            prop_assert!((a + b).contains(x + y));
            prop_assert!((a - b).contains(x - y));
            prop_assert!((a * b).contains(x * y));
            prop_assert!((-a).contains(-x));
            prop_assert!(a.sqr().contains(x * x));
            prop_assert!(a.scale(-3.7).contains(x * -3.7));
        }
    }

    /// Rule 5: extreme operands (overflowing, infinite, subnormal, zero) never give NaN bounds
    /// or an interval that misses a representable result.
    #[test]
    fn extreme_operands_stay_sound() {
        let vals = [
            0.0,
            -0.0,
            5e-324,
            -5e-324,
            1e-300,
            1.0,
            -1.0,
            1e154,
            -1e154,
            1e308,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut ivs = Vec::new();
        for &a in &vals {
            for &b in &vals {
                if let Ok(i) = Interval::try_new(a, b) {
                    ivs.push(i);
                }
            }
        }
        for a in &ivs {
            for b in &ivs {
                for r in [
                    *a + *b,
                    *a - *b,
                    *a * *b,
                    a.sqr(),
                    a.scale(1e300),
                    a.inflate(f64::MAX),
                    -*a,
                ] {
                    assert!(!r.lo.is_nan() && !r.hi.is_nan() && r.lo <= r.hi, "{a:?} {b:?} -> {r:?}");
                }
                for (x, y) in [(a.lo, b.lo), (a.lo, b.hi), (a.hi, b.lo), (a.hi, b.hi)] {
                    for (exact, r) in [(x + y, *a + *b), (x - y, *a - *b), (x * y, *a * *b)] {
                        if !exact.is_nan() {
                            assert!(
                                r.contains(exact) || r == Interval::ENTIRE,
                                "{x} {y}: {exact} not in {r:?}"
                            );
                        }
                    }
                }
            }
        }
        assert!(Interval::try_new(f64::NAN, 1.0).is_err());
        assert!(Interval::try_new(f64::INFINITY, f64::INFINITY).is_err());
        assert_eq!(Interval::point(f64::NAN), Interval::ENTIRE);
        assert_eq!(Interval::centered(1.0, f64::NAN), Interval::ENTIRE);
        assert_eq!(Interval::new(0.0, 0.0) * Interval::ENTIRE, Interval::ENTIRE);
    }

    #[test]
    #[should_panic(expected = "invalid interval")]
    fn new_refuses_an_empty_interval() {
        let _ = Interval::new(2.0, 1.0);
    }

    #[test]
    fn sqr_is_tighter_than_product() {
        let a = Interval::new(-1.0, 2.0);
        assert!(a.sqr().lo() >= 0.0 - 1e-300);
        assert!((a * a).lo() < 0.0);
    }
}
