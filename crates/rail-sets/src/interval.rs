//! Closed intervals `[lo, hi]` with outward rounding (rounding rule 1).

use crate::rounding::{down, up};
use std::ops::{Add, Mul, Neg, Sub};

/// A closed interval of reals. Invariant: `lo <= hi`, both finite.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    /// `[lo, hi]`; panics in debug builds if `lo > hi` or either bound is NaN.
    #[inline]
    pub fn new(lo: f64, hi: f64) -> Self {
        debug_assert!(lo <= hi, "interval [{lo}, {hi}] is empty");
        Interval { lo, hi }
    }

    /// The degenerate interval `[x, x]`.
    #[inline]
    pub fn point(x: f64) -> Self {
        Interval { lo: x, hi: x }
    }

    /// The smallest interval containing both `a` and `b`, in any order.
    #[inline]
    pub fn hull_of(a: f64, b: f64) -> Self {
        Interval {
            lo: a.min(b),
            hi: a.max(b),
        }
    }

    /// `[c - r, c + r]` rounded outward.
    #[inline]
    pub fn centered(c: f64, r: f64) -> Self {
        Interval {
            lo: down(c - r),
            hi: up(c + r),
        }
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
        (lo <= hi).then_some(Interval { lo, hi })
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
        Interval {
            lo: down(self.lo - r),
            hi: up(self.hi + r),
        }
    }

    /// Multiply by a scalar, rounded outward.
    #[inline]
    pub fn scale(&self, s: f64) -> Interval {
        let a = self.lo * s;
        let b = self.hi * s;
        Interval {
            lo: down(a.min(b)),
            hi: up(a.max(b)),
        }
    }

    /// The square `{x^2 : x in self}` (tighter than `self * self`).
    pub fn sqr(&self) -> Interval {
        if self.lo >= 0.0 {
            Interval {
                lo: down(self.lo * self.lo),
                hi: up(self.hi * self.hi),
            }
        } else if self.hi <= 0.0 {
            Interval {
                lo: down(self.hi * self.hi),
                hi: up(self.lo * self.lo),
            }
        } else {
            Interval {
                lo: 0.0,
                hi: up(self.mag() * self.mag()),
            }
        }
    }
}

impl Add for Interval {
    type Output = Interval;
    #[inline]
    fn add(self, o: Interval) -> Interval {
        Interval {
            lo: down(self.lo + o.lo),
            hi: up(self.hi + o.hi),
        }
    }
}

impl Sub for Interval {
    type Output = Interval;
    #[inline]
    fn sub(self, o: Interval) -> Interval {
        Interval {
            lo: down(self.lo - o.hi),
            hi: up(self.hi - o.lo),
        }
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
        let lo = p.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Interval {
            lo: down(lo),
            hi: up(hi),
        }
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

    #[test]
    fn sqr_is_tighter_than_product() {
        let a = Interval::new(-1.0, 2.0);
        assert!(a.sqr().lo >= 0.0 - 1e-300);
        assert!((a * a).lo < 0.0);
    }
}
