//! Hand-written 3-D vector/matrix math, rigid poses and oriented boxes.
//!
//! Everything is plain `[f64; 3]` arrays so that the audit shares no linear
//! algebra code (and hence no bugs) with the verifier it checks.

/// A 3-vector.
pub(crate) type V3 = [f64; 3];
/// A 3x3 matrix, row-major: `m[row][col]`.
pub(crate) type M3 = [[f64; 3]; 3];

pub(crate) fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(crate) fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// Column `k` of `m`.
pub(crate) fn col(m: &M3, k: usize) -> V3 {
    [m[0][k], m[1][k], m[2][k]]
}

pub(crate) fn mat_vec(m: &M3, v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

pub(crate) fn mat_mul(a: &M3, b: &M3) -> M3 {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..3).map(|k| a[r][k] * b[k][c]).sum()))
}

/// Rotation by `angle` about the x axis.
pub(crate) fn rot_x(angle: f64) -> M3 {
    let (s, c) = angle.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// Rotation by `angle` about the z axis.
pub(crate) fn rot_z(angle: f64) -> M3 {
    let (s, c) = angle.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// Rotation matrix of the quaternion `[w, x, y, z]`, normalised first.
///
/// # Panics
/// If the quaternion is zero or not finite, since no rotation is meant then.
pub(crate) fn quat_to_mat(wxyz: [f64; 4]) -> M3 {
    let n = wxyz.iter().map(|c| c * c).sum::<f64>().sqrt();
    assert!(n > 0.0 && n.is_finite(), "quaternion {wxyz:?} cannot be normalised");
    let [w, x, y, z] = wxyz.map(|c| c / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// A rigid transform: `p_parent = rot * p_child + pos`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Pose {
    pub rot: M3,
    pub pos: V3,
}

impl Pose {
    /// `self * child`: the pose of `child`'s frame expressed in `self`'s parent.
    pub fn compose(&self, child: &Pose) -> Pose {
        Pose {
            rot: mat_mul(&self.rot, &child.rot),
            pos: self.apply(child.pos),
        }
    }

    /// Maps a point from this pose's frame to its parent frame.
    pub fn apply(&self, p: V3) -> V3 {
        add(mat_vec(&self.rot, p), self.pos)
    }
}

/// An oriented bounding box in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obb {
    /// Centre of the box.
    pub center: [f64; 3],
    /// `axes[k]` is the box's k-th unit axis in world coordinates (orthonormal, right-handed).
    pub axes: [[f64; 3]; 3],
    /// Half extents along each of `axes` (non-negative).
    pub half: [f64; 3],
}

impl Obb {
    /// Box with local corners `min`, `max` in the frame of `pose`.
    pub(crate) fn from_local(pose: &Pose, min: V3, max: V3) -> Obb {
        let mid = scale(add(min, max), 0.5);
        Obb {
            center: pose.apply(mid),
            axes: std::array::from_fn(|k| col(&pose.rot, k)),
            half: std::array::from_fn(|k| 0.5 * (max[k] - min[k])),
        }
    }

    /// Whether the world point `p` lies in the closed box.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        let d = sub(p, self.center);
        (0..3).all(|k| dot(d, self.axes[k]).abs() <= self.half[k])
    }

    /// The 8 corners in world coordinates.
    pub fn corners(&self) -> [[f64; 3]; 8] {
        std::array::from_fn(|i| {
            (0..3).fold(self.center, |p, k| {
                let sign = if i >> k & 1 == 1 { 1.0 } else { -1.0 };
                add(p, scale(self.axes[k], sign * self.half[k]))
            })
        })
    }
}

/// Builds an [`Obb`] whose axes are the columns of the rotation of `wxyz`
/// (`[w, x, y, z]`, normalised here so callers may pass unnormalised input).
///
/// # Panics
/// If the quaternion is zero or not finite.
pub fn obb_from_quaternion(center: [f64; 3], half: [f64; 3], wxyz: [f64; 4]) -> Obb {
    let rot = quat_to_mat(wxyz);
    Obb {
        center,
        axes: std::array::from_fn(|k| col(&rot, k)),
        half,
    }
}

/// Squared length below which an edge-cross axis is treated as degenerate
/// (the edges are parallel and the face axes already decide the test).
const PARALLEL_EPS: f64 = 1e-12;

/// Exact separating-axis test between two oriented boxes (closed sets).
///
/// Tests the 6 face normals and the 9 edge-edge cross products. Touching
/// boxes count as overlapping because separation requires a strict gap.
/// Cross products of (nearly) parallel edges are skipped: they carry no
/// information beyond the face axes, and skipping an axis can only make the
/// answer more conservative (report overlap), never miss a collision.
/// Cross axes are not normalised since the test is scale invariant.
pub fn obb_overlap(a: &Obb, b: &Obb) -> bool {
    let t = sub(b.center, a.center);
    let radius = |o: &Obb, l: V3| (0..3).map(|k| o.half[k] * dot(o.axes[k], l).abs()).sum::<f64>();
    let separates = |l: V3| dot(t, l).abs() > radius(a, l) + radius(b, l);
    if a.axes.iter().chain(&b.axes).any(|&l| separates(l)) {
        return false;
    }
    !a.axes.iter().any(|&ea| {
        b.axes.iter().any(|&eb| {
            let l = cross(ea, eb);
            dot(l, l) > PARALLEL_EPS && separates(l)
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_4, SQRT_2};

    fn axis_aligned(center: V3, half: V3) -> Obb {
        obb_from_quaternion(center, half, [1.0, 0.0, 0.0, 0.0])
    }

    /// Quaternion of a rotation by `angle` about unit `axis`.
    fn axis_angle(axis: V3, angle: f64) -> [f64; 4] {
        let (s, c) = (0.5 * angle).sin_cos();
        [c, axis[0] * s, axis[1] * s, axis[2] * s]
    }

    #[test]
    fn quaternion_rotation_is_orthonormal_and_normalised() {
        let o = obb_from_quaternion([0.0; 3], [1.0; 3], [2.0, -1.0, 0.5, 3.0]);
        for i in 0..3 {
            for j in 0..3 {
                let expect = if i == j { 1.0 } else { 0.0 };
                assert!((dot(o.axes[i], o.axes[j]) - expect).abs() < 1e-14);
            }
        }
        assert!((dot(cross(o.axes[0], o.axes[1]), o.axes[2]) - 1.0).abs() < 1e-14);
        let r = obb_from_quaternion([0.0; 3], [1.0; 3], axis_angle([0.0, 0.0, 1.0], FRAC_PI_4 * 2.0));
        assert!(norm(sub(r.axes[0], [0.0, 1.0, 0.0])) < 1e-15);
    }

    #[test]
    fn touching_counts_and_gaps_separate() {
        let a = axis_aligned([0.0; 3], [1.0, 1.0, 1.0]);
        assert!(obb_overlap(&a, &axis_aligned([2.0, 0.0, 0.0], [1.0, 1.0, 1.0])));
        assert!(
            obb_overlap(&a, &axis_aligned([2.0, 2.0, 2.0], [1.0, 1.0, 1.0])),
            "corner contact"
        );
        assert!(!obb_overlap(&a, &axis_aligned([2.0 + 1e-9, 0.0, 0.0], [1.0, 1.0, 1.0])));
        assert!(!obb_overlap(&a, &axis_aligned([0.0, -2.5, 0.0], [1.0, 1.0, 1.0])));
        // Containment, and parallel edges (all cross axes degenerate).
        assert!(obb_overlap(&a, &axis_aligned([0.2, 0.1, 0.0], [0.1, 0.1, 0.1])));
        let spun = obb_from_quaternion([0.0, 0.0, 2.0], [1.0; 3], axis_angle([0.0, 0.0, 1.0], 0.3));
        assert!(obb_overlap(&a, &spun));
        let lifted = Obb {
            center: [0.0, 0.0, 2.0 + 1e-9],
            ..spun
        };
        assert!(!obb_overlap(&a, &lifted));
    }

    /// Only the face axes of the SAT, to show a case needs the edge axes.
    fn face_axes_overlap(a: &Obb, b: &Obb) -> bool {
        let t = sub(b.center, a.center);
        let radius = |o: &Obb, l: V3| (0..3).map(|k| o.half[k] * dot(o.axes[k], l).abs()).sum::<f64>();
        a.axes
            .iter()
            .chain(&b.axes)
            .all(|&l| dot(t, l).abs() <= radius(a, l) + radius(b, l))
    }

    #[test]
    fn edge_edge_separation() {
        // Unit cubes turned 45 degrees about z and about y present a vertical
        // and a horizontal edge to each other; they meet at x = 2*sqrt(2).
        let a = obb_from_quaternion([0.0; 3], [1.0; 3], axis_angle([0.0, 0.0, 1.0], FRAC_PI_4));
        let b_at = |x: f64| obb_from_quaternion([x, 0.0, 0.0], [1.0; 3], axis_angle([0.0, 1.0, 0.0], FRAC_PI_4));
        let contact = 2.0 * SQRT_2;
        let apart = b_at(contact + 0.01);
        assert!(
            face_axes_overlap(&a, &apart),
            "face axes alone must not separate this case"
        );
        assert!(!obb_overlap(&a, &apart));
        assert!(!obb_overlap(&apart, &a));
        assert!(obb_overlap(&a, &b_at(contact - 0.01)));
    }

    fn random_obb(rng: &mut impl Rng, spread: f64) -> Obb {
        let center = std::array::from_fn(|_| rng.gen_range(-spread..spread));
        let half = std::array::from_fn(|_| rng.gen_range(0.05..1.0));
        let q = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
        obb_from_quaternion(center, half, q)
    }

    /// Exact reference: two convex polytopes meet iff an edge of one meets
    /// the other (every vertex of their intersection lies on an edge of one
    /// of them). Segment-vs-box is exact slab clipping.
    fn edges_meet(a: &Obb, b: &Obb) -> bool {
        let c = a.corners();
        (0..8).any(|i| {
            (0..3).any(|k| {
                let j = i | 1 << k;
                j != i && segment_hits(b, c[i], c[j])
            })
        })
    }

    fn segment_hits(o: &Obb, p0: V3, p1: V3) -> bool {
        let (d0, d) = (sub(p0, o.center), sub(p1, p0));
        let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
        for k in 0..3 {
            let (s, v) = (dot(d0, o.axes[k]), dot(d, o.axes[k]));
            if v.abs() < 1e-300 {
                if s.abs() > o.half[k] {
                    return false;
                }
            } else {
                let (t0, t1) = ((-o.half[k] - s) / v, (o.half[k] - s) / v);
                lo = lo.max(t0.min(t1));
                hi = hi.min(t0.max(t1));
            }
        }
        lo <= hi
    }

    #[test]
    fn randomized_against_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut hits, n) = (0, 3000);
        for _ in 0..n {
            let (a, b) = (random_obb(&mut rng, 1.5), random_obb(&mut rng, 1.5));
            let sat = obb_overlap(&a, &b);
            assert_eq!(sat, obb_overlap(&b, &a), "symmetry");
            assert_eq!(sat, edges_meet(&a, &b) || edges_meet(&b, &a), "{a:?} {b:?}");
            // Sampled points of a (corners, face and interior grid) inside b force overlap.
            let grid = [-1.0, -0.5, 0.0, 0.5, 1.0];
            let sampled = grid.iter().any(|&u| {
                grid.iter().any(|&v| {
                    grid.iter().any(|&w| {
                        let p = [u, v, w]
                            .iter()
                            .enumerate()
                            .fold(a.center, |p, (k, s)| add(p, scale(a.axes[k], s * a.half[k])));
                        b.contains(p)
                    })
                })
            });
            assert!(
                !sampled || sat,
                "sampled point of a inside b but SAT separated: {a:?} {b:?}"
            );
            hits += sat as usize;
        }
        assert!(hits > n / 10 && hits < n * 9 / 10, "poorly balanced sample: {hits}/{n}");
    }
}
