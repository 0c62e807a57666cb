//! Forward occupancy of every link over a box of joint angles (paper Thm. 3), as polynomial
//! zonotopes: `FO_j = {p_j(Q)} + R_j(Q) L_j` with `R_j` the chained product of Rodrigues
//! rotation sets (Lemma 2) of the arc enclosures (Lemma 1 or the Taylor one) and `p_j` the
//! sum of rotated link offsets. Joint `i` owns dependent factors `2i` and `2i+1`, so every
//! link set shares them and the dependency survives the chain until the final zonotope.

use crate::model::{Joint, Pose, RobotModel};
use nalgebra::Vector3;
use rail_sets::arc::cos_sin_enclosure;
use rail_sets::rodrigues::rotation_set;
use rail_sets::rounding::{up, EPS};
use rail_sets::{ArcEnclosure, Interval, MatPolyZonotope, PolyZonotope3, Zonotope};

/// Accuracy/speed knobs of the enclosure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OccupancyConfig {
    pub arc: ArcEnclosure,
    /// Dependent terms kept in each rotation set and position after every joint.
    pub max_dep_terms: usize,
    /// Independent generators kept in a position set.
    pub max_indep: usize,
    /// Generators kept in each final link zonotope (Girard reduction).
    pub max_generators: usize,
}

impl Default for OccupancyConfig {
    fn default() -> Self {
        OccupancyConfig {
            arc: ArcEnclosure::Taylor,
            max_dep_terms: 8,
            max_indep: 4,
            max_generators: 12,
        }
    }
}

/// The occupancy of one link volume: the link index and an enclosing zonotope.
#[derive(Clone, Debug)]
pub struct VolumeOccupancy {
    pub link: usize,
    pub zonotope: Zonotope<3>,
    /// Interval hull of `zonotope`, for fast rejection.
    pub hull: [Interval; 3],
}

/// Enclosures of every link volume for all configurations with `q_i in joints[i]`.
pub fn forward_occupancy(
    model: &RobotModel,
    base: &Pose,
    joints: &[Interval],
    cfg: &OccupancyConfig,
) -> Vec<VolumeOccupancy> {
    forward_occupancy_of(model, base, joints, cfg, |_| true)
}

/// As [`forward_occupancy`], with volume sets only for the links `wanted` says (the chain
/// is still followed up to the last of them: links are in topological order).
pub fn forward_occupancy_of(
    model: &RobotModel,
    base: &Pose,
    joints: &[Interval],
    cfg: &OccupancyConfig,
    wanted: impl Fn(usize) -> bool,
) -> Vec<VolumeOccupancy> {
    let end = (0..model.links.len()).rev().find(|&l| wanted(l)).map_or(0, |l| l + 1);
    assert_eq!(joints.len(), model.n_joints);
    let mut frames: Vec<(MatPolyZonotope, PolyZonotope3)> = Vec::with_capacity(model.links.len());
    let mut out = Vec::new();
    let base_frame = (
        MatPolyZonotope::constant(*base.rotation()),
        PolyZonotope3::point(*base.translation()),
    );
    for (li, link) in model.links.iter().enumerate().take(end) {
        let (r_parent, p_parent) = match link.parent {
            Some(p) => &frames[p],
            None => &base_frame,
        };
        let mut p = p_parent.add(&r_parent.mul_const_vec(&link.origin.translation));
        p.reduce(cfg.max_dep_terms, cfg.max_indep);
        // Identity origins (flange, hand, fingers) need no product.
        let mut r = if link.origin.rotation == nalgebra::Matrix3::identity() {
            r_parent.clone()
        } else {
            r_parent.right_mul_const(&link.origin.rotation)
        };
        if let Joint::Revolute { axis, index } = link.joint {
            let cs = cos_sin_enclosure(joints[index], cfg.arc, 2 * index as u32);
            r = r.mul_mat(&rotation_set(&axis, &cs));
            r.reduce(cfg.max_dep_terms);
        }
        for vol in link.volumes.iter().filter(|_| wanted(li)) {
            let center = r.mul_const_vec(vol.center());
            let gens = PolyZonotope3::from_zonotope(
                &Zonotope::new(
                    Vector3::zeros(),
                    (0..3)
                        .map(|k| vol.rotation().column(k) * vol.half_extents()[k])
                        .collect(),
                )
                // Each generator entry is one rounded product (rule 3).
                .enlarged(&(vol.rotation().abs() * vol.half_extents()).map(|x| up(2.0 * EPS * x))),
            );
            let set = p.add(&center).add(&r.mul_pz(&gens));
            let mut z = set.to_zonotope();
            z.reduce_girard(cfg.max_generators);
            let hull = z.interval_hull();
            out.push(VolumeOccupancy {
                link: li,
                zonotope: z,
                hull,
            });
        }
        frames.push((r, p));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fk::link_poses;
    use crate::panda::panda;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Soundness of Thm. 3: random configurations in the joint box and random points of
        /// each link box land in that link's occupancy.
        #[test]
        fn occupancy_contains_sampled_link_points(center in proptest::array::uniform7(-2.5f64..2.5), width in proptest::array::uniform7(0.0f64..0.4),
                                                  t in proptest::collection::vec(0.0f64..=1.0, 7), u in proptest::collection::vec(-1.0f64..=1.0, 30),
                                                  rect in proptest::bool::ANY) {
            let m = panda();
            let joints: Vec<Interval> = (0..7).map(|i| Interval::new(center[i] - width[i], center[i] + width[i])).collect();
            let q: Vec<f64> = (0..7).map(|i| joints[i].lo() + t[i] * joints[i].width()).collect();
            let cfg = OccupancyConfig { arc: if rect { ArcEnclosure::Rectangle } else { ArcEnclosure::Taylor }, ..Default::default() };
            let occ = forward_occupancy(&m, &Pose::identity(), &joints, &cfg);
            let poses = link_poses(&m, &Pose::identity(), &q);
            let mut k = 0;
            for vo in &occ {
                let link = &m.links[vo.link];
                for vol in &link.volumes {
                    let (vc, vr, vh) = (vol.center(), vol.rotation(), vol.half_extents());
                    let local = vc + vr * Vector3::new(u[k % 30] * vh.x, u[(k + 1) % 30] * vh.y, u[(k + 2) % 30] * vh.z);
                    k += 3;
                    let world = poses[vo.link].apply(&local);
                    prop_assert!(vo.zonotope.may_contain_point(&world), "link {} point {world}", link.name);
                }
            }
        }
    }

    #[test]
    fn point_interval_is_tight() {
        // A degenerate joint box: the occupancy is (almost) the link box itself.
        let m = panda();
        let q = [0.1, -0.5, 0.2, -2.0, 0.3, 1.5, 0.4];
        let joints: Vec<Interval> = q.iter().map(|&x| Interval::point(x)).collect();
        let occ = forward_occupancy(&m, &Pose::identity(), &joints, &OccupancyConfig::default());
        let poses = link_poses(&m, &Pose::identity(), &q);
        for vo in &occ {
            let vol = &m.links[vo.link].volumes[0];
            let c = poses[vo.link].apply(vol.center());
            assert!((vo.zonotope.center() - c).norm() < 1e-9);
            let r = vo.zonotope.radius();
            let true_r = (poses[vo.link].rotation * vol.rotation()).abs() * vol.half_extents();
            assert!(
                (r - true_r).abs().max() < 1e-9,
                "{} {r} vs {true_r}",
                m.links[vo.link].name
            );
        }
    }
}
