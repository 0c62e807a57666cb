//! How far a free can pushed by the gripper may go (see [`crate::safety::ArmSafety::set_free_can`]).
//!
//! The rules assume quasi-static pushing of a can standing on its support: the can moves only
//! while the gripper touches it, no point of it moves farther than the pushing point does,
//! once free it slides little ([`SLIDE`]), and it stays upright at its height. They do not
//! cover a can that tips over (its top sweeps up to twice its height, and a can on its side
//! rolls) or is thrown by an impact. So the model admits a push only where tipping is least
//! likely: by the closing fingers (the closed gripper's box) or the palm, of a can leaning
//! at most [`TOUCH_MAX_TILT`] (it falls back upright when left alone, a motion of its own
//! that no plan causes or prevents). A plan whose open fingers may touch the can is refused (a
//! finger on the rim tips it: measured in the real-time runs, where a still gripper resting
//! on the rim tipped the can and the can rolled into clutter), and so is any touch of a can
//! leaning more. What remains assumed (a closing pad, or the palm's flat face over the can's
//! top, does not tip a standing can) is not proven; the ground-truth monitor counts
//! whatever the can does.
//!
//! Two bounds, each enough on its own, so an obstacle is cleared if either clears it:
//!
//! - **Travel** ([`gripper_path_bound`]): the can goes no farther than [`MARGIN`] times the
//!   gripper's path length from the first step of contact, plus [`SLIDE`].
//! - **Beside the pusher** ([`beside_prisms`]): wherever it is pushed, the can last touched
//!   the gripper at a point of the gripper's swept volume inside the can's height band, and
//!   every point of the can lies within the can's horizontal diameter of that point and inside
//!   the band. So an obstacle is out of the can's reach if the gripper, over the whole plan,
//!   clears the obstacle's footprint grown by that diameter (plus [`SLIDE`]) over the band:
//!   a prism the arm's verifier tests like any obstacle. This bound does not grow
//!   with the travel, so a grasp that brushes the can among clutter is not refused for the
//!   length of its backup.

use rail_robot::fk::link_poses;
use rail_robot::robosuite_panda::robosuite_panda;
use rail_robot::{HeadPlan, LinkBox, Pose};

/// Times the gripper's path length bound.
pub const MARGIN: f64 = 1.5;
/// Added for the slide after contact and the tracking error of the pushing gripper (m).
pub const SLIDE: f64 = 0.01;

/// What the model does about a free can the gripper may push.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PushRule {
    /// A plan whose gripper may touch the can must leave the pushed can room (this module).
    #[default]
    Certified,
    /// The gripper-can pair is ignored and so is where the can goes (the paper's rule).
    Ignored,
}

/// The 8 corners of `b` (a box in a link's frame) placed by the link's pose `p`.
pub fn box_corners(p: &Pose, b: &LinkBox) -> [nalgebra::Vector3<f64>; 8] {
    std::array::from_fn(|c| {
        let s = nalgebra::Vector3::new(
            if c & 1 == 0 { -1.0 } else { 1.0 },
            if c & 2 == 0 { -1.0 } else { 1.0 },
            if c & 4 == 0 { -1.0 } else { 1.0 },
        );
        p.apply(&(b.center() + b.rotation() * b.half_extents().component_mul(&s)))
    })
}

/// The variation `int |q'(t)| dt` of one joint over one step of the controller's cubic
/// Hermite (rail_mujoco::controller::hermite) from `(p0, v0)` to `(p1, v1)` over `dt`:
/// the sum of the rises and falls between the zeros of its quadratic derivative, pushed up
/// by far more than the rounding of the few products (a value at a computed zero is within
/// the second order of the exact extremum).
pub(crate) fn cubic_variation(p0: f64, v0: f64, p1: f64, v1: f64, dt: f64) -> f64 {
    let (tv0, tv1) = (dt * v0, dt * v1);
    // dq/ds = a s^2 + b s + c on s in [0, 1].
    let a = 6.0 * p0 + 3.0 * tv0 - 6.0 * p1 + 3.0 * tv1;
    let b = -6.0 * p0 - 4.0 * tv0 + 6.0 * p1 - 2.0 * tv1;
    let c = tv0;
    let q = |s: f64| {
        let (s2, s3) = (s * s, s * s * s);
        (2.0 * s3 - 3.0 * s2 + 1.0) * p0 + (s3 - 2.0 * s2 + s) * tv0 + (-2.0 * s3 + 3.0 * s2) * p1 + (s3 - s2) * tv1
    };
    let mut cuts = [0.0, 1.0, 1.0, 1.0];
    let mut n = 1;
    let mut cut = |s: f64| {
        if s > 0.0 && s < 1.0 {
            cuts[n] = s;
            n += 1;
        }
    };
    if a.abs() > 1e-12 * (b.abs() + c.abs()) {
        let disc = b * b - 4.0 * a * c;
        if disc > 0.0 {
            let r = disc.sqrt();
            // The stable pair of roots.
            let q0 = -0.5 * (b + b.signum() * r);
            let (r1, r2) = (q0 / a, if q0 != 0.0 { c / q0 } else { 0.0 });
            cut(r1.min(r2));
            cut(r1.max(r2));
        }
    } else if b != 0.0 {
        cut(-c / b);
    }
    cuts[n] = 1.0;
    let total: f64 = (0..n).map(|i| (q(cuts[i + 1]) - q(cuts[i])).abs()).sum();
    let scale = p0.abs() + p1.abs() + tv0.abs() + tv1.abs();
    total * (1.0 + 1e-9) + 1e-12 * scale + 1e-15
}

/// An upper bound on the path length of any point of the hand or finger boxes over `plan`
/// from the start of its step `from` (m). A point's velocity is `sum_j qd_j z_j x (p - o_j)`,
/// so its path over a step is at most `sum_j V_j R_j`: `V_j` the joint's exact variation on
/// the controller's cubic ([`cubic_variation`]), `R_j` a bound on the distance from joint
/// `j`'s origin to a corner of those boxes during the step. That distance changes only as the
/// joints after `j` turn, at most at `sum_{i > j} |qd_i| R_i`, so from the last joint back `R_j`
/// is its value at the step's start plus `sum_{i > j} V_i R_i`, and never more than `L_j`, the
/// longest the chain from joint `j` to the boxes can reach (its link offsets and the boxes'
/// corners, whatever the joints).
pub(crate) fn gripper_path_bound(base: &Pose, plan: &HeadPlan, from: usize) -> f64 {
    let m = robosuite_panda();
    let links: Vec<usize> = (1..=7)
        .map(|j| m.link_index(&format!("link{j}")).expect("link"))
        .collect();
    let grip: Vec<usize> = ["hand", "fingers"]
        .iter()
        .map(|n| m.link_index(n).expect("gripper"))
        .collect();
    // L_i: from joint i's frame down the chain to the farthest box corner.
    let chain_reach: [f64; 7] = std::array::from_fn(|j| {
        grip.iter()
            .map(|&g| {
                let corner = m.links[g]
                    .volumes
                    .iter()
                    .map(|b| b.center().norm() + b.half_extents().norm())
                    .fold(0.0, f64::max);
                let mut len = corner;
                let mut l = g;
                while l != links[j] {
                    len += m.links[l].origin.translation().norm();
                    l = m.links[l].parent.expect("the gripper hangs below every arm joint");
                }
                len * (1.0 + 1e-9)
            })
            .fold(0.0, f64::max)
    });
    let reach_at = |q: &[f64]| -> [f64; 7] {
        let poses = link_poses(&m, base, q);
        let corners: Vec<nalgebra::Vector3<f64>> = grip
            .iter()
            .flat_map(|&l| {
                let p = &poses[l];
                m.links[l].volumes.iter().flat_map(move |b| box_corners(p, b))
            })
            .collect();
        std::array::from_fn(|j| {
            let o = poses[links[j]].translation();
            corners.iter().map(|c| (c - o).norm()).fold(0.0, f64::max) * (1.0 + 1e-9) + 1e-12
        })
    };
    let mut total = 0.0;
    let from = from.min(plan.q().len() - 1);
    for k in from + 1..plan.q().len() {
        let start = reach_at(&plan.q()[k - 1]);
        let var: [f64; 7] = std::array::from_fn(|j| {
            cubic_variation(
                plan.q()[k - 1][j],
                plan.qd()[k - 1][j],
                plan.q()[k][j],
                plan.qd()[k][j],
                plan.dt(),
            )
        });
        // From the last joint back: joint i's distance stays within reach[i] during the step.
        let mut reach = [0.0f64; 7];
        for j in (0..7).rev() {
            let distal: f64 = (j + 1..7).map(|i| var[i] * reach[i]).sum();
            reach[j] = ((start[j] + distal) * (1.0 + 1e-9)).min(chain_reach[j]);
            total += var[j] * reach[j];
        }
    }
    total * (1.0 + 1e-9)
}

/// Largest tilt of the can's axis from the vertical (rad) at which the gripper may touch
/// it at all. A can on its support leaning less than `atan(r / h)` (0.559 rad for
/// robosuite's can) has its centre of mass over its base and falls back upright when left
/// alone; this is 0.79 of that angle (the centre of mass 6.1 mm inside the rim it stands
/// on). A can leaning more may be tipping over, which no bound here covers. (The expert's
/// cans lean about 0.385 rad when released: they are held tilted.)
pub const TOUCH_MAX_TILT: f64 = 0.44;

/// May the gripper touch a can leaning `tilt` (rad)? False for NaN (rule 5: never a
/// clearance by default).
pub fn touchable(tilt: f64) -> bool {
    tilt <= TOUCH_MAX_TILT
}

/// The tilt of a box's third axis (the can's) from the vertical (rad); NaN for a NaN axis.
pub fn tilt_of(b: &LinkBox) -> f64 {
    let z = b.rotation()[(2, 2)].abs();
    // Rounding may put |z| a little over 1 for an upright can.
    if z >= 1.0 {
        0.0
    } else {
        z.acos()
    }
}

/// The "beside the pusher" prisms of `others` for the free can `can` (its box: the cylinder
/// grown by the pose buffer, axis along its third column). Entry `i` is `None` where obstacle
/// `i` lies wholly above or below the can's height band (the can, on its support, cannot reach
/// it), else the prism the gripper must clear over the plan: over the band,
/// the obstacle's footprint (its extent along a yaw frame, exact for a box turned about the
/// vertical) grown by the can's horizontal diameter `2 r + 2 h sin(tilt)` plus [`SLIDE`].
/// Returns `None` for a can tilted more than [`TOUCH_MAX_TILT`] (no touch of it is certified).
pub(crate) fn beside_prisms(can: &LinkBox, others: &[(String, LinkBox)]) -> Option<Vec<Option<LinkBox>>> {
    use nalgebra::{Matrix3, Vector3};
    let (rc, hc) = (can.rotation(), can.half_extents());
    let axis = rc.column(2);
    let sin_tilt = axis.x.hypot(axis.y);
    // A NaN axis leaves the rule out (rule 5).
    if !touchable(tilt_of(can)) {
        return None;
    }
    // Every real point of the can lies in the cylinder of radius `hc.x` about the box's axis.
    let diameter = 2.0 * hc.x.max(hc.y) + 2.0 * hc.z * sin_tilt;
    let grow = diameter + SLIDE;
    // The band: the can box's vertical extent (it encloses the cylinder).
    let half_z = |r: &Matrix3<f64>, h: &Vector3<f64>| (0..3).map(|k| r[(2, k)].abs() * h[k]).sum::<f64>();
    let (band_c, band_h) = (can.center().z, half_z(rc, hc));
    // Rounding: the few products below err by far less than this (m).
    let slack = 1e-9 * (1.0 + can.center().norm());
    // `Some(None)`: out of reach; a prism that cannot be built (a non-finite number) leaves
    // the rule out altogether (rule 5: never a clearance by default).
    others
        .iter()
        .map(|(_, o)| {
            let (ro, ho, oc) = (o.rotation(), o.half_extents(), o.center());
            if (oc.z - band_c).abs() > half_z(ro, ho) + band_h + slack {
                return Some(None);
            }
            // The yaw of the obstacle's first horizontal-ish axis (any yaw is sound; this
            // one makes the footprint exact for boxes standing upright).
            let c0 = if ro[(2, 2)].abs() >= ro[(2, 0)].abs().max(ro[(2, 1)].abs()) {
                ro.column(0)
            } else {
                ro.column(2)
            };
            let yaw = if c0.x.hypot(c0.y) > 1e-6 { c0.y.atan2(c0.x) } else { 0.0 };
            let (s, c) = yaw.sin_cos();
            let (ex, ey) = (Vector3::new(c, s, 0.0), Vector3::new(-s, c, 0.0));
            let extent = |e: &Vector3<f64>| (0..3).map(|k| ho[k] * ro.column(k).dot(e).abs()).sum::<f64>();
            let rot = Matrix3::from_columns(&[ex, ey, Vector3::z()]);
            LinkBox::from_rotation_matrix(
                Vector3::new(oc.x, oc.y, band_c),
                Vector3::new(extent(&ex) + grow + slack, extent(&ey) + grow + slack, band_h + slack),
                rot,
            )
            .ok()
            .map(Some)
        })
        .collect()
}

/// Are two boxes apart (a separating axis among the 15)? Unsure (touching within the
/// rounding slack, or a non-finite number) counts as not apart.
pub(crate) fn boxes_apart(a: &LinkBox, b: &LinkBox) -> bool {
    let (ra, rb) = (a.rotation(), b.rotation());
    let d = b.center() - a.center();
    let mut axes: Vec<nalgebra::Vector3<f64>> = Vec::with_capacity(15);
    for i in 0..3 {
        axes.push(ra.column(i).into_owned());
        axes.push(rb.column(i).into_owned());
        for j in 0..3 {
            let c = ra.column(i).cross(&rb.column(j));
            if c.norm() > 1e-9 {
                axes.push(c.normalize());
            }
        }
    }
    let scale = a.center().norm() + b.center().norm() + a.half_extents().sum() + b.half_extents().sum() + 1.0;
    axes.iter().any(|n| {
        let r = |rot: &nalgebra::Matrix3<f64>, h: &nalgebra::Vector3<f64>| -> f64 {
            (0..3).map(|i| h[i] * rot.column(i).dot(n).abs()).sum()
        };
        let gap = d.dot(n).abs() - r(ra, a.half_extents()) - r(rb, b.half_extents());
        // Rounding: far more slack than the few products above can err by.
        gap > 1e-9 * scale
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::{ArmSafety, RefState};

    fn random_box(rng: &mut rand_chacha::ChaCha8Rng) -> LinkBox {
        use rand::Rng;
        let q = [
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ];
        let c: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-0.3..0.3));
        let h: [f64; 3] = std::array::from_fn(|_| rng.gen_range(0.01..0.2));
        LinkBox::from_quaternion(c.into(), h.into(), q).unwrap()
    }

    #[test]
    fn boxes_said_apart_share_no_sampled_point() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut apart, mut caught) = (0, 0);
        for _ in 0..3000 {
            let (a, b) = (random_box(&mut rng), random_box(&mut rng));
            let inside = |bx: &LinkBox, p: &nalgebra::Vector3<f64>| {
                let l = bx.rotation().transpose() * (p - bx.center());
                (0..3).all(|i| l[i].abs() <= bx.half_extents()[i])
            };
            // Points of a (its corners, centre and random interior points) inside b.
            let mut meet = inside(&b, a.center());
            for _ in 0..400 {
                let s = nalgebra::Vector3::from_fn(|_, _| rng.gen_range(-1.0..=1.0));
                let p = a.center() + a.rotation() * a.half_extents().component_mul(&s);
                meet |= inside(&b, &p);
            }
            if boxes_apart(&a, &b) {
                apart += 1;
                assert!(!meet, "boxes said apart share a point: {a:?} {b:?}");
            } else if meet {
                caught += 1;
            }
        }
        // Both answers occur (the test can fail either way).
        assert!(apart > 100 && caught > 100, "apart {apart}, meeting {caught}");
        let a = random_box(&mut rng);
        assert!(!boxes_apart(&a, &a));
    }

    #[test]
    fn a_can_pushed_into_an_obstacle_was_touched_inside_its_prism() {
        use nalgebra::{Matrix3, Rotation3, Vector3};
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (r, h) = (0.026, 0.041);
        let inside_box = |b: &LinkBox, p: &Vector3<f64>| {
            let l = b.rotation().transpose() * (p - b.center());
            (0..3).all(|i| l[i].abs() <= b.half_extents()[i])
        };
        // A point of the cylinder (radius r, half-height h) about `axis` through `c`.
        let in_cylinder = |rng: &mut rand_chacha::ChaCha8Rng, c: &Vector3<f64>, rot: &Matrix3<f64>| {
            let (rho, phi, z): (f64, f64, f64) = (
                r * rng.gen::<f64>().sqrt(),
                rng.gen_range(0.0..6.3),
                rng.gen_range(-h..=h),
            );
            c + rot * Vector3::new(rho * phi.cos(), rho * phi.sin(), z)
        };
        let (mut hits, mut out_of_reach) = (0, 0);
        for _ in 0..8000 {
            // The can: upright or leaning up to the bound, about a random yaw.
            let tilt = rng.gen_range(0.0..TOUCH_MAX_TILT);
            let rot = *(Rotation3::from_axis_angle(&Vector3::z_axis(), rng.gen_range(0.0..6.3))
                * Rotation3::from_axis_angle(&Vector3::x_axis(), tilt))
            .matrix();
            let c0 = Vector3::new(rng.gen_range(-0.2..0.2), rng.gen_range(-0.2..0.2), 0.86);
            let can = LinkBox::from_rotation_matrix(c0, Vector3::new(r, r, h), rot).unwrap();
            // Obstacles: upright boxes turned about z, and boxes turned anyhow.
            let q = [rng.gen_range(-1.0..1.0), 0.0, 0.0, rng.gen_range(-1.0..1.0)];
            let q = if rng.gen_bool(0.5) {
                q
            } else {
                std::array::from_fn(|_| rng.gen_range(-1.0..1.0))
            };
            let oc = Vector3::new(
                rng.gen_range(-0.3..0.3),
                rng.gen_range(-0.3..0.3),
                rng.gen_range(0.70..1.02),
            );
            let he = Vector3::from_fn(|_, _| rng.gen_range(0.005..0.06));
            let o = LinkBox::from_quaternion(oc, he, q).unwrap();
            let prisms = beside_prisms(&can, &[("o".into(), o)]).expect("a can within the tilt bound");
            // The can slid horizontally (its height and lean kept) so that it holds a point
            // of the obstacle, and a point where the gripper touched it.
            let p = o.center() + o.rotation() * he.component_mul(&Vector3::from_fn(|_, _| rng.gen_range(-1.0..=1.0)));
            let rel = in_cylinder(&mut rng, &Vector3::zeros(), &rot);
            let shift = p - (c0 + rel);
            let moved = c0 + Vector3::new(shift.x, shift.y, 0.0);
            let p_in_can = moved + rel;
            if !inside_box(&o, &p_in_can) {
                continue;
            }
            let touch = in_cylinder(&mut rng, &moved, &rot);
            // A slide after the last touch of up to SLIDE: the touch point, seen from where
            // the can rests, is that much farther.
            let slide = Vector3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), 0.0);
            let touch = touch + slide.normalize() * rng.gen_range(0.0..SLIDE);
            hits += 1;
            match &prisms[0] {
                None => panic!("an obstacle the can reaches was said out of reach: {o:?} {can:?}"),
                Some(prism) => {
                    assert!(inside_box(prism, &touch), "touch {touch:?} outside the prism {prism:?}");
                }
            }
        }
        // Out of the band: an obstacle wholly above the can is out of reach.
        let can =
            LinkBox::from_rotation_matrix(Vector3::new(0.0, 0.0, 0.86), Vector3::new(r, r, h), Matrix3::identity())
                .unwrap();
        let above = LinkBox::from_quaternion(
            Vector3::new(0.0, 0.0, 0.95),
            Vector3::repeat(0.02),
            [1.0, 0.0, 0.0, 0.0],
        )
        .unwrap();
        if beside_prisms(&can, &[("a".into(), above)]).unwrap()[0].is_none() {
            out_of_reach += 1;
        }
        assert!(hits > 1000, "{hits}");
        assert_eq!(out_of_reach, 1);
        // A can leaning past the touch bound has no prisms (no touch of it is certified).
        let leaning = *Rotation3::from_axis_angle(&Vector3::x_axis(), 1.2 * TOUCH_MAX_TILT).matrix();
        let can = LinkBox::from_rotation_matrix(Vector3::new(0.0, 0.0, 0.86), Vector3::new(r, r, h), leaning).unwrap();
        assert!(beside_prisms(&can, &[("a".into(), above)]).is_none());
        // The lean as measured, and what may be touched: never a NaN lean.
        assert!((tilt_of(&can) - 1.2 * TOUCH_MAX_TILT).abs() < 1e-12);
        let upside_down = *Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI).matrix();
        let flipped = LinkBox::from_rotation_matrix(Vector3::zeros(), Vector3::new(r, r, h), upside_down).unwrap();
        assert!(tilt_of(&flipped) < 1e-12, "a can's box upside down stands as well");
        assert!(touchable(0.0) && touchable(TOUCH_MAX_TILT) && !touchable(f64::NAN) && !touchable(1e308));
    }

    #[test]
    fn the_cubic_variation_is_the_sampled_one() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let dt = rail_mujoco::controller::CONTROL_DT;
        let n = 4000;
        for case in 0..3000 {
            let (p0, v0) = (rng.gen_range(-2.0..2.0), rng.gen_range(-1.5..1.5));
            // Steps that stop, reverse, creep and stand still.
            let p1 = match case % 4 {
                0 => p0,
                1 => p0 - v0 * dt * rng.gen_range(0.0..2.0),
                2 => p0 + rng.gen_range(-1e-7..1e-7),
                _ => p0 + rng.gen_range(-0.1..0.1),
            };
            let v1 = (p1 - p0) / dt;
            // The controller's own cubic, sampled finely (a lower bound on the variation).
            let at = |s: f64| {
                let (q, _, _) = hermite_at(p0, v0, p1, s);
                q
            };
            let sampled: f64 = (0..n)
                .map(|i| (at((i + 1) as f64 / n as f64) - at(i as f64 / n as f64)).abs())
                .sum();
            let v = cubic_variation(p0, v0, p1, v1, dt);
            assert!(sampled <= v, "case {case}: sampled {sampled} over {v}");
            assert!(
                v <= sampled * (1.0 + 1e-6) + 1e-9,
                "case {case}: {v} far over {sampled}"
            );
        }
        assert!(cubic_variation(1.0, 0.0, 1.0, 0.0, dt) < 1e-11);
    }

    /// rail_mujoco's cubic at a fractional sub-step, for one joint.
    fn hermite_at(p0: f64, v0: f64, p1: f64, s: f64) -> (f64, f64, f64) {
        use rail_mujoco::controller::{hermite, SUBSTEPS};
        // hermite() takes whole sub-steps; scale s onto them exactly where it can, else
        // evaluate the same basis directly.
        let k = s * SUBSTEPS as f64;
        if k.fract() == 0.0 && k >= 1.0 {
            let (q, qd, v) = hermite(&[p0; 7], &[v0; 7], &[p1; 7], k as usize);
            return (q[0], qd[0], v[0]);
        }
        let t = rail_mujoco::controller::CONTROL_DT;
        let v1 = (p1 - p0) / t;
        let (s2, s3) = (s * s, s * s * s);
        let q = (2.0 * s3 - 3.0 * s2 + 1.0) * p0
            + (s3 - 2.0 * s2 + s) * t * v0
            + (-2.0 * s3 + 3.0 * s2) * p1
            + (s3 - s2) * t * v1;
        (q, 0.0, v1)
    }

    #[test]
    fn the_gripper_path_bound_holds_the_sampled_cubic() {
        use rail_mujoco::controller::{hermite, SUBSTEPS};
        use rand::{Rng, SeedableRng};
        let m = robosuite_panda();
        let base = Pose::identity();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let ms = ArmSafety::new([0.0; 3], vec![], 8).unwrap();
        let mut checked = 0;
        for _ in 0..400 {
            let q0: [f64; 7] =
                std::array::from_fn(|j| [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8][j] + rng.gen_range(-0.3..0.3));
            let mut s = RefState::at_rest(q0);
            let mut targets = Vec::new();
            let mut p = q0;
            let mut v = [0.0; 7];
            for _ in 0..8 {
                for j in 0..7 {
                    v[j] += rng.gen_range(-0.01..0.01);
                    p[j] += v[j] * 0.05 + rng.gen_range(-0.002..0.002);
                }
                targets.push(p);
            }
            let plan = match ms.executed_plan(&s, &targets) {
                Ok(pl) => pl,
                Err(_) => continue,
            };
            checked += 1;
            let bound = gripper_path_bound(&base, &plan, 0);
            // The true path of every gripper-box corner along the controller's cubics.
            let grip: Vec<usize> = ["hand", "fingers"].iter().map(|n| m.link_index(n).unwrap()).collect();
            let corners = |q: &[f64]| -> Vec<nalgebra::Vector3<f64>> {
                let poses = link_poses(&m, &base, q);
                grip.iter()
                    .flat_map(|&l| box_corners(&poses[l], &m.links[l].volumes[0]))
                    .collect()
            };
            let mut last = corners(&s.q);
            let mut path = vec![0.0; last.len()];
            for t in &targets {
                for k in 1..=SUBSTEPS {
                    let (qk, _) = {
                        let (a, b, _) = hermite(&s.q, &s.qd, t, k);
                        (a, b)
                    };
                    let now = corners(&qk);
                    for (i, c) in now.iter().enumerate() {
                        path[i] += (c - last[i]).norm();
                    }
                    last = now;
                }
                s = s.after(t);
            }
            let longest = path.iter().cloned().fold(0.0, f64::max);
            assert!(longest <= bound, "path {longest} over the bound {bound}");
            assert!(longest > 0.0);
        }
        assert!(checked >= 50, "only {checked} plans admitted");
    }
}
