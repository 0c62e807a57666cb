//! The Rodrigues rotation set (paper Lemma 2): `R(p, u) = I + p_2 [u]x + (1 - p_1) [u]x^2`
//! applied to an enclosure of `p = (cos q, sin q)`. `R` is affine in `p`, so a polynomial
//! zonotope of `p` maps exactly to a matrix polynomial zonotope over the same factors.

use crate::matpz::MatPolyZonotope;
use crate::polyzonotope::SparsePolyZonotope;
use crate::rounding::{dot_error, up, EPS};
use nalgebra::{Matrix3, Vector3};

/// The cross-product matrix `[u]x`.
#[inline]
pub fn skew(u: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -u.z, u.y, u.z, 0.0, -u.x, -u.y, u.x, 0.0)
}

/// The rotation about unit `axis` by the angle whose `(cos, sin)` is `cs` (Rodrigues).
pub fn rotation_set(axis: &Vector3<f64>, cs: &SparsePolyZonotope<2>) -> MatPolyZonotope {
    let k = skew(axis);
    let k2 = k * k;
    let (c0, s0) = (cs.center.x, cs.center.y);
    let center = Matrix3::identity() + k * s0 + k2 * (1.0 - c0);
    let dep = cs.dep.map(|g| k * g.y - k2 * g.x);
    let ka = k.abs();
    let k2a = k2.abs();
    // Independent generators of the (cos, sin) set are boxed into the remainder.
    let mut ind = nalgebra::Vector2::zeros();
    for h in &cs.indep {
        ind += h.abs();
    }
    let r = cs.rem + ind;
    let mag = cs.magnitude();
    // The axis is unit only up to rounding (|u| = 1 +- a few ulps), and K^2 is rounded.
    let axis_err = 32.0 * EPS * (1.0 + mag.x + mag.y);
    let rem =
        ka * r.y + k2a * r.x + (ka * mag.y + k2a * (1.0 + mag.x)).map(|v| dot_error(6, v)) + Matrix3::repeat(axis_err);
    MatPolyZonotope {
        center,
        dep,
        rem: rem.map(up),
    }
}

/// The exact rotation matrix about unit `axis` by `q`.
pub fn rotation(axis: &Vector3<f64>, q: f64) -> Matrix3<f64> {
    let k = skew(axis);
    Matrix3::identity() + k * q.sin() + k * k * (1.0 - q.cos())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arc::{cos_sin_enclosure, mid_half, ArcEnclosure};
    use crate::interval::Interval;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn rotation_set_contains_rotations(ax in proptest::array::uniform3(-1.0f64..1.0), lo in -4.0f64..4.0, w in 0.0f64..2.5,
                                           t in 0.0f64..=1.0, taylor in proptest::bool::ANY) {
            let axis = Vector3::from(ax);
            prop_assume!(axis.norm() > 1e-3);
            let axis = axis.normalize();
            let q = Interval::new(lo, lo + w);
            let th = lo + t * w;
            let kind = if taylor { ArcEnclosure::Taylor } else { ArcEnclosure::Rectangle };
            let cs = cos_sin_enclosure(q, kind, 0);
            let set = rotation_set(&axis, &cs);
            let truth = rotation(&axis, th);
            // Check through the zonotope enclosure of R applied to the basis vectors.
            for e in [Vector3::x(), Vector3::y(), Vector3::z()] {
                let z = set.mul_const_vec(&e).to_zonotope();
                prop_assert!(z.may_contain_point(&(truth * e)));
            }
            // With the Taylor enclosure, the factor is the angle: exact at that factor value.
            if cs.dep.ids.len() == 1 {
                let (qm, h) = mid_half(q);
                let a = if h > 0.0 { ((th - qm) / h).clamp(-1.0, 1.0) } else { 0.0 };
                prop_assert!(set.contains_at(&|_| a, &truth));
            }
        }
    }

    #[test]
    fn z_axis_rotation_matches_rotz() {
        let r = rotation(&Vector3::z(), 0.3);
        let expect = Matrix3::new(
            0.3f64.cos(),
            -0.3f64.sin(),
            0.0,
            0.3f64.sin(),
            0.3f64.cos(),
            0.0,
            0.0,
            0.0,
            1.0,
        );
        assert!((r - expect).abs().max() < 1e-15);
    }
}
