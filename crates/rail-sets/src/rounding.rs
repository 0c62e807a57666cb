//! The floating-point rounding rule that keeps every enclosure sound.
//!
//! All set arithmetic runs in IEEE-754 binary64 with round-to-nearest, unit roundoff
//! `u = 2^-53`. The rule, applied everywhere in this crate:
//!
//! 1. **Intervals** round outward: every computed lower bound is moved one ulp down
//!    (`f64::next_down`) and every upper bound one ulp up. A correctly rounded `+ - * /`
//!    is within half an ulp of the exact result, so the exact result stays inside.
//! 2. **Elementary functions** (`sin`, `cos`, `sqrt` of the platform libm) are not
//!    guaranteed correctly rounded; we assume an error of at most [`LIBM_ULPS`] ulps
//!    (glibc documents < 1 ulp for sin/cos on x86-64) and widen by an absolute
//!    `LIBM_ULPS * EPSILON` for values of magnitude <= 1, see [`trig_slack`].
//! 3. **Linear maps of set representations** (centres, generators, matrix products): a
//!    coordinate computed as a dot product of `k` terms has error at most
//!    `gamma_k * sum |a_i x_i|` (Higham, *Accuracy and Stability*, Thm. 3.1/Eq. 3.5) with
//!    `gamma_k = k u / (1 - k u)`. We add [`dot_error`] `= (k + 2) * EPSILON * sum|a_i||x_i|`
//!    (`EPSILON = 2u`, so more than `2 gamma_{k+1}`; the slack also covers rounding in
//!    computing the bound itself and in the later accumulation into the remainder) to an
//!    axis-aligned remainder radius carried by every zonotope-like set.
//! 4. **Decisions** (is a point outside a half-space?) are only taken when the margin
//!    exceeds [`decision_slack`] of the magnitudes involved; otherwise the answer is the
//!    conservative one ("may intersect").
//!
//! 5. **Non-finite values.** A computation that overflows or is undefined (`inf - inf`,
//!    `0 * inf`) says nothing about where the set is. Intervals turn NaN into the whole line
//!    ([`crate::Interval::ENTIRE`]); a set with a non-finite coordinate may intersect
//!    anything ([`crate::Zonotope::is_finite`]); every decision is written as "certainly
//!    apart" / "certainly within" (`a > b`, never `!(a <= b)` the other way), so a NaN
//!    comparison, which is false, lands on the conservative side. An arc of unbounded or
//!    undefined span is the whole circle `[-1, 1]^2`, which needs no trigonometry.
//!
//! Rule 3 makes the remainder radii a few ulps of the set's magnitude (metres), i.e.
//! around 1e-15 m: negligible for tightness, but it makes the containment claim exact.

/// Assumed maximum error of libm's `sin`/`cos`, in ulps of 1.0.
pub const LIBM_ULPS: f64 = 4.0;

/// Machine epsilon (2u).
pub const EPS: f64 = f64::EPSILON;

/// Round a lower bound down by one ulp (rule 1). Below the normal range the bound drops to
/// `-f64::MIN_POSITIVE` instead: as sound, and it keeps subnormal numbers (which slow the
/// arithmetic severalfold) out of every set.
#[inline]
pub fn down(x: f64) -> f64 {
    if x.abs() < f64::MIN_POSITIVE {
        -f64::MIN_POSITIVE
    } else {
        x.next_down()
    }
}

/// Round an upper bound up by one ulp (rule 1); below the normal range, `f64::MIN_POSITIVE`
/// (see [`down`]).
#[inline]
pub fn up(x: f64) -> f64 {
    if x.abs() < f64::MIN_POSITIVE {
        f64::MIN_POSITIVE
    } else {
        x.next_up()
    }
}

/// Absolute slack for a libm trigonometric result (rule 2), values of magnitude <= 1.
#[inline]
pub fn trig_slack() -> f64 {
    LIBM_ULPS * EPS
}

/// Error bound of a `k`-term dot product whose absolute terms sum to `abs_sum` (rule 3).
#[inline]
pub fn dot_error(k: usize, abs_sum: f64) -> f64 {
    ((k as f64) + 2.0) * EPS * abs_sum
}

/// Slack for a sign decision on a quantity built from `k` terms of total magnitude
/// `magnitude` (rule 4).
#[inline]
pub fn decision_slack(k: usize, magnitude: f64) -> f64 {
    ((k as f64) + 4.0) * 2.0 * EPS * magnitude + f64::MIN_POSITIVE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outward_rounding_moves_bounds() {
        assert!(down(1.0) < 1.0);
        assert!(up(1.0) > 1.0);
        assert!(down(0.0) < 0.0 && up(0.0) > 0.0);
        // No subnormal results; still outward.
        for x in [0.0, -0.0, 5e-324, -5e-324, 1e-310, -1e-310] {
            assert!(up(x) > x && up(x).is_normal(), "{x}");
            assert!(down(x) < x && down(x).is_normal(), "{x}");
        }
    }

    #[test]
    fn dot_error_dominates_gamma() {
        // gamma_k = k u / (1 - k u), u = EPS / 2.
        for k in 1..100 {
            let u = EPS / 2.0;
            let gamma = (k as f64) * u / (1.0 - (k as f64) * u);
            assert!(dot_error(k, 1.0) > 2.0 * gamma);
        }
    }
}
