//! Oriented boxes and the exact zonotope-versus-box intersection test.

use crate::interval::Interval;
use crate::rounding::{decision_slack, up};
use crate::zonotope::{facet_normal_candidates, Zonotope};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// A box `{c + R diag(h) u : |u|_inf <= 1}`; the columns of `rotation` are its axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedBox {
    pub center: Vector3<f64>,
    pub rotation: Matrix3<f64>,
    pub half_extents: Vector3<f64>,
}

impl OrientedBox {
    pub fn axis_aligned(center: Vector3<f64>, half_extents: Vector3<f64>) -> Self {
        OrientedBox {
            center,
            rotation: Matrix3::identity(),
            half_extents,
        }
    }

    /// From a quaternion `[w, x, y, z]` (normalised here).
    pub fn from_quaternion(center: Vector3<f64>, half_extents: Vector3<f64>, wxyz: [f64; 4]) -> Self {
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]));
        OrientedBox {
            center,
            rotation: *q.to_rotation_matrix().matrix(),
            half_extents,
        }
    }

    /// As a zonotope (three generators).
    pub fn to_zonotope(&self) -> Zonotope<3> {
        let gens = (0..3).map(|k| self.rotation.column(k) * self.half_extents[k]).collect();
        Zonotope::new(self.center, gens)
    }

    /// Axis-aligned bounding box, rounded outward.
    pub fn aabb(&self) -> [Interval; 3] {
        let r = self.rotation.abs() * self.half_extents;
        std::array::from_fn(|k| {
            Interval::centered(self.center[k], up(r[k] * (1.0 + 1e-15) + 1e-15 * self.center[k].abs()))
        })
    }
}

/// Does the zonotope `z` intersect the box `b`? Exact up to the rounding slack of rule 4:
/// `false` is returned only when a separating direction is certain.
///
/// In the box frame, `z` meets `[-h, h]` iff the origin lies in `z' + [-h, h]` (the box is
/// symmetric), a zonotope whose facet normals are the cross products of its generators; each
/// is tested as a half-space (see [`Zonotope::<3>::may_contain_point`]), degenerate
/// generator sets included. Cheap tests come first: the three box axes (an interval test
/// in the box frame), then all other normals.
pub fn zonotope_box_may_intersect(z: &Zonotope<3>, b: &OrientedBox) -> bool {
    let rt = b.rotation.transpose();
    let local = z.translate(&(-b.center)).linear_map(&rt);
    // Box axes: the interval hull of z' against [-h, h].
    let hull = local.interval_hull();
    for k in 0..3 {
        let hk = Interval::new(-b.half_extents[k], b.half_extents[k]);
        if !hull[k].intersects(&hk) {
            return false;
        }
    }
    let mut gens: Vec<Vector3<f64>> = local.all_generators().filter(|g| g.abs().max() > 0.0).collect();
    for k in 0..3 {
        if b.half_extents[k] > 0.0 {
            let mut e = Vector3::zeros();
            e[k] = b.half_extents[k];
            gens.push(e);
        }
    }
    let d = -local.center;
    for n in facet_normal_candidates(&gens) {
        let lhs = n.dot(&d).abs();
        let mut rhs = 0.0;
        for g in &gens {
            rhs += n.dot(g).abs();
        }
        let mag = n.abs().dot(&d.abs()) + rhs;
        if lhs > rhs + decision_slack(gens.len() + 3, mag) {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v3(r: f64) -> impl Strategy<Value = Vector3<f64>> {
        (-r..r, -r..r, -r..r).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }

    fn obb() -> impl Strategy<Value = OrientedBox> {
        (v3(1.0), v3(0.5), proptest::array::uniform4(-1.0f64..1.0)).prop_map(|(c, h, q)| {
            let q = if q.iter().map(|x| x * x).sum::<f64>() < 1e-3 {
                [1.0, 0.0, 0.0, 0.0]
            } else {
                q
            };
            OrientedBox::from_quaternion(c, h.abs(), q)
        })
    }

    fn zono() -> impl Strategy<Value = Zonotope<3>> {
        (v3(1.0), proptest::collection::vec(v3(0.4), 0..5)).prop_map(|(c, g)| Zonotope::new(c, g))
    }

    /// Distance between the two convex sets by projected gradient descent on the
    /// zonotope's factors, with the closed-form point-to-box distance (independent of the
    /// half-space test). `dist(z(beta), B)` is convex in `beta`.
    fn distance(z: &Zonotope<3>, b: &OrientedBox) -> f64 {
        let rt = b.rotation.transpose();
        let gl: Vec<Vector3<f64>> = z.generators.iter().map(|g| rt * g).collect();
        let cl = rt * (z.center - b.center);
        let resid = |beta: &[f64]| {
            let mut p = cl;
            for (g, t) in gl.iter().zip(beta) {
                p += g * *t;
            }
            let q = Vector3::from_fn(|k, _| p[k].clamp(-b.half_extents[k], b.half_extents[k]));
            p - q
        };
        let lip: f64 = gl.iter().map(|g| g.norm_squared()).sum::<f64>().max(1e-12);
        let mut beta = vec![0.0; gl.len()];
        let mut best = resid(&beta).norm();
        for _ in 0..20000 {
            let r = resid(&beta);
            best = best.min(r.norm());
            for (t, g) in beta.iter_mut().zip(&gl) {
                *t = (*t - g.dot(&r) / lip).clamp(-1.0, 1.0);
            }
        }
        best.min(resid(&beta).norm())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        /// Soundness: a point of the zonotope inside the box forces `true`.
        #[test]
        fn sampled_common_points_force_intersection(z in zono(), b in obb(), beta in proptest::collection::vec(-1.0f64..=1.0, 5)) {
            let mut p = z.center;
            for (i, g) in z.generators.iter().enumerate() { p += g * beta[i]; }
            let local = b.rotation.transpose() * (p - b.center);
            let inside = (0..3).all(|k| local[k].abs() <= b.half_extents[k]);
            if inside { prop_assert!(zonotope_box_may_intersect(&z, &b)); }
        }

        /// Exactness: when the test says "intersect" the sets are (numerically) touching, and
        /// when it says "apart" they are apart.
        #[test]
        fn agrees_with_gilbert_distance(z in zono(), b in obb()) {
            let d = distance(&z, &b);
            let hit = zonotope_box_may_intersect(&z, &b);
            if hit { prop_assert!(d < 1e-4, "claimed intersection at distance {d}"); }
            else { prop_assert!(d > 0.0); }
        }
    }

    #[test]
    fn flat_and_degenerate_boxes() {
        let plate = OrientedBox::axis_aligned(Vector3::zeros(), Vector3::new(1.0, 1.0, 0.0));
        let above = Zonotope::new(Vector3::new(0.0, 0.0, 0.2), vec![Vector3::new(0.1, 0.0, 0.0)]);
        assert!(!zonotope_box_may_intersect(&above, &plate));
        let through = Zonotope::new(Vector3::new(0.0, 0.0, 0.2), vec![Vector3::new(0.0, 0.0, 0.3)]);
        assert!(zonotope_box_may_intersect(&through, &plate));
        // A point just off a corner of a rotated cube, diagonal direction.
        let cube =
            OrientedBox::from_quaternion(Vector3::zeros(), Vector3::repeat(0.5), [0.9238795, 0.0, 0.0, 0.3826834]);
        let p = Zonotope::point(Vector3::new(0.7072, 0.0, 0.0));
        assert!(!zonotope_box_may_intersect(&p, &cube));
        let p = Zonotope::point(Vector3::new(0.7070, 0.0, 0.0));
        assert!(zonotope_box_may_intersect(&p, &cube));
    }
}
