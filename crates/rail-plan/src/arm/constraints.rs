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
    obstacle_center: Vector3<f64>,
    normals: Vec<Vector3<f64>>,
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
        let mut normals = Vec::new();
        let mut radii = Vec::new();
        for n in facet_normal_candidates(&gens) {
            let len = n.norm();
            if !(len > 0.0 && len.is_finite()) {
                continue;
            }
            let n = n / len;
            radii.push(gens.iter().map(|g| n.dot(g).abs()).sum());
            normals.push(n);
        }
        CollisionConstraint {
            reach: reach_index,
            obstacle,
            obstacle_center: *obs.center(),
            normals,
            radii,
            margin,
        }
    }

    /// Constraint value at the slice centre `x = c(kappa)` and the gradient of the active
    /// facet with respect to `x` (a subgradient of the max).
    pub fn value_at(&self, x: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let d = x - self.obstacle_center;
        let mut best = f64::NEG_INFINITY;
        let mut grad = Vector3::zeros();
        for (n, r) in self.normals.iter().zip(&self.radii) {
            let s = n.dot(&d);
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
    let hulls: Vec<_> = obstacles.iter().map(|o| o.aabb()).collect();
    let mut out = Vec::new();
    for (ri, lr) in reach.iter().enumerate() {
        for (oi, (obs, oh)) in obstacles.iter().zip(&hulls).enumerate() {
            let near = (0..3).all(|k| lr.full_hull[k].inflate(margin).intersects(&oh[k]));
            if near && zonotope_box_may_intersect(&lr.full, &inflated(obs, margin)) {
                out.push(CollisionConstraint::new(ri, lr, oi, obs, margin));
            }
        }
    }
    out
}

fn inflated(obs: &OrientedBox, margin: f64) -> OrientedBox {
    OrientedBox::from_rotation_matrix(*obs.center(), obs.half_extents().add_scalar(margin), *obs.rotation())
        .unwrap_or(*obs)
}
