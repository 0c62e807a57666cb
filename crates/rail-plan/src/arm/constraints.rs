//! ARMTD's collision constraints (Holmes et al. 2020, Sec. VI): for a link's reachable set
//! over a window, sliced at `kappa` to `{c(kappa)} + Z_ns` (`Z_ns` its non-sliceable
//! generators), the link misses obstacle `O` iff `c(kappa)` lies outside `O + (-Z_ns)`, the
//! obstacle buffered by those generators. In half-space form that zonotope is
//! `{x : |n_i . (x - c_O)| <= r_i}` over its facet normals `n_i` (unit), so the constraint is
//! `margin - max_i (|n_i . (c(kappa) - c_O)| - r_i) <= 0`, with the subgradient of the active
//! facet chained through `dc/dkappa`. Joint limits are a box on `k` in closed form
//! ([`super::family::ArmFamily::limit_box`]).

use super::reach::LinkReach;
use nalgebra::Vector3;
use rail_sets::zonotope::facet_normal_candidates;
use rail_sets::{zonotope_box_may_intersect, OrientedBox};

/// One (window, link volume, obstacle) constraint.
#[derive(Clone, Debug)]
pub struct CollisionConstraint {
    /// Index into the reachable sets the constraint was built from.
    pub reach: usize,
    pub obstacle: usize,
    /// Unit facet normals `n_i` of the buffered obstacle, one of each parallel pair (a facet
    /// pair is `|n . (x - c_O)| <= r`, the same for `n` and `-n`), and `n_i . c_O`, `r_i`.
    normals: Vec<Vector3<f64>>,
    offsets: Vec<f64>,
    radii: Vec<f64>,
    margin: f64,
}

impl CollisionConstraint {
    /// Build for `reach` against `obs`: the buffered obstacle's facets.
    pub fn new(reach_index: usize, reach: &LinkReach, obstacle: usize, obs: &OrientedBox, margin: f64) -> Self {
        let mut gens: Vec<Vector3<f64>> = (0..3)
            .map(|k| obs.rotation().column(k) * obs.half_extents()[k])
            .filter(|g| g.abs().max() > 0.0)
            .collect();
        gens.extend(reach.nonslice.iter().filter(|g| g.abs().max() > 0.0).copied());
        let mut normals: Vec<Vector3<f64>> = Vec::new();
        let mut radii = Vec::new();
        for n in facet_normal_candidates(&gens) {
            let len = n.norm();
            if !(len > 0.0 && len.is_finite()) {
                continue;
            }
            let n = n / len;
            // A normal parallel to one already kept gives the same facet pair (the radius
            // `sum |n . g|` and `|n . d|` do not change with the sign): keep one. Only the
            // exactly parallel ones (up to rounding) are merged, so the polytope is the same.
            if normals.iter().any(|m| m.dot(&n).abs() > 1.0 - 1e-12) {
                continue;
            }
            radii.push(gens.iter().map(|g| n.dot(g).abs()).sum());
            normals.push(n);
        }
        let offsets = normals.iter().map(|n| n.dot(obs.center())).collect();
        CollisionConstraint {
            reach: reach_index,
            obstacle,
            normals,
            offsets,
            radii,
            margin,
        }
    }

    /// Is the constraint violated for every `kappa` in `[-1, 1]^n`? Then the NLP has no
    /// solution in this `K` and need not run. `c(kappa)` lies in `center + sum_t m_t g_t`
    /// with every monomial `m_t` in `[-1, 1]`, so along facet normal `n_i`,
    /// `|n_i . (c(kappa) - c_O)| <= |n_i . (center - c_O)| + sum_t |n_i . g_t|`; when that
    /// bound stays below `r_i - margin` by a relative slack for every facet, the centre is
    /// inside the buffered obstacle for all `kappa` and the value is positive everywhere.
    /// (An aid to search only, like every constraint: the certificate is the verifier's.)
    pub fn violated_everywhere(&self, reach: &LinkReach) -> bool {
        if self.normals.is_empty() {
            return false;
        }
        self.normals
            .iter()
            .zip(&self.offsets)
            .zip(&self.radii)
            .all(|((n, o), r)| {
                let mut reach_n = (n.dot(&reach.center) - o).abs();
                let mut mag = n.abs().dot(&reach.center.abs()) + o.abs();
                for g in reach.sliceable.coeffs() {
                    let s = n.dot(g).abs();
                    reach_n += s;
                    mag += s;
                }
                reach_n + 1e-9 * (mag + r) < r - self.margin
            })
    }

    /// Constraint value at the slice centre `x = c(kappa)`.
    #[inline]
    pub fn value(&self, x: &Vector3<f64>) -> f64 {
        let mut best = f64::NEG_INFINITY;
        for ((n, o), r) in self.normals.iter().zip(&self.offsets).zip(&self.radii) {
            let h = (n.dot(x) - o).abs() - r;
            best = best.max(h);
        }
        self.margin - best
    }

    /// Constraint value at the slice centre `x = c(kappa)` and the gradient of the active
    /// facet with respect to `x` (a subgradient of the max).
    pub fn value_at(&self, x: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let mut best = f64::NEG_INFINITY;
        let mut grad = Vector3::zeros();
        for ((n, o), r) in self.normals.iter().zip(&self.offsets).zip(&self.radii) {
            let s = n.dot(x) - o;
            let h = s.abs() - r;
            if h > best {
                best = h;
                grad = if s >= 0.0 { -n } else { *n };
            }
        }
        (self.margin - best, grad)
    }
}

/// Constraints for every (window, link, obstacle) whose reachable set over all of `K` may
/// touch the obstacle; the others are culled (no member can reach them).
pub fn collision_constraints(reach: &[LinkReach], obstacles: &[OrientedBox], margin: f64) -> Vec<CollisionConstraint> {
    let inflated: Vec<OrientedBox> = obstacles.iter().map(|o| inflated(o, margin)).collect();
    let mut out = Vec::new();
    constraints_from(reach, 0, obstacles, &inflated, margin, false, &mut out);
    out
}

/// [`collision_constraints`] for the sets `reach[from..]`, appended to `out`, with the
/// obstacles already grown by `margin` (`inflated`). With `stop_if_infeasible`, stops and
/// returns `false` at the first constraint violated for every `kappa`
/// ([`CollisionConstraint::violated_everywhere`]); otherwise returns `true`.
pub fn constraints_from(
    reach: &[LinkReach],
    from: usize,
    obstacles: &[OrientedBox],
    inflated: &[OrientedBox],
    margin: f64,
    stop_if_infeasible: bool,
    out: &mut Vec<CollisionConstraint>,
) -> bool {
    for (ri, lr) in reach.iter().enumerate().skip(from) {
        for (oi, (obs, big)) in obstacles.iter().zip(inflated).enumerate() {
            if lr.near.as_ref().is_some_and(|nr| !nr.contains(&oi)) {
                continue;
            }
            let oh = big.aabb();
            let near = (0..3).all(|k| lr.full_hull[k].intersects(&oh[k]));
            if near && zonotope_box_may_intersect(&lr.full, big) {
                let c = CollisionConstraint::new(ri, lr, oi, obs, margin);
                if stop_if_infeasible && c.violated_everywhere(lr) {
                    return false;
                }
                out.push(c);
            }
        }
    }
    true
}

fn inflated(obs: &OrientedBox, margin: f64) -> OrientedBox {
    OrientedBox::from_rotation_matrix(*obs.center(), obs.half_extents().add_scalar(margin), *obs.rotation())
        .unwrap_or(*obs)
}
