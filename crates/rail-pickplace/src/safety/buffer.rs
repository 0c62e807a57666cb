//! The measured tracking figures of rail-mujoco's impedance controller and the buffer made of
//! them. Reproduce with
//! `MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo run --release -p rail-mujoco --features mujoco --example tracking -- 40 30`
//! (40 demonstrations, 30 seeded stress walks per level; figures below from that run).
//!
//! Also here: the buffered robot models made of these figures (boxes inflated, limits shrunk,
//! speeds capped) and the can's box in the hand.

use super::DT;
use rail_robot::robosuite_panda::robosuite_panda;
use rail_robot::{Joint, Link, LinkBox, Pose, RobotModel};

/// Admitted plans: each joint's cubic peaks at most this fraction of the Panda's
/// acceleration limit. The stress walk at this level (every joint bang-bang at exactly
/// this peak, switching at random every step, 28 seeds kept of 30, 98000 physics steps)
/// gave the largest errors below; the 40 demonstrations (smooth, up to 0.49 of the limit on
/// joint 4, so they are admitted) stayed below them everywhere (0.66 mm at the can against
/// 3.15 mm). With the controller's acceleration feed-forward (`M(q) qdd_des`) the hand's
/// error at 0.5 is 3.0 mm; without it, it was 47.9 mm at 0.5 and 8.3 mm at 0.1, which is
/// why this fraction was 0.1 before.
pub const ACCEL_FRACTION: f64 = 0.5;
/// Measured max |q - q_des| per joint at that level (rad).
pub const JOINT_ERR: [f64; 7] = [2.575e-3, 1.521e-3, 1.897e-3, 2.271e-3, 2.513e-3, 3.022e-3, 3.080e-3];
/// Measured max |qd - qd_des| per joint at that level (rad/s); the demonstrations stayed
/// below 0.0062.
pub const VEL_ERR: [f64; 7] = [0.01068, 0.00655, 0.01293, 0.01179, 0.01353, 0.01620, 0.01628];
/// Measured max displacement (m) of any corner of each link's box between the simulated
/// and the desired configuration; `can` is a can-sized box held at the grasp.
pub const CART_ERR: [(&str, f64); 10] = [
    ("link1", 0.36e-3),
    ("link2", 0.52e-3),
    ("link3", 1.01e-3),
    ("link4", 1.38e-3),
    ("link5", 2.25e-3),
    ("link6", 2.65e-3),
    ("link7", 2.83e-3),
    ("hand", 2.99e-3),
    ("fingers", 3.00e-3),
    ("can", 3.15e-3),
];
/// The measured figures are the largest over the runs, not a proof: each is multiplied by
/// this margin.
pub const MARGIN: f64 = 1.5;
/// Added to every Cartesian inflation (m), after the margin: the meshes' rounding is in
/// the boxes already; this is slack for what the corners of a box do not see (the
/// figures are sampled at the 500 Hz physics steps, not in between).
pub const EXTRA: f64 = 1.0e-3;
/// Speed cap of admitted plans per joint (rad/s): the desired speeds the stress walks at
/// this level reached (1.250, 0.812, 0.958, 1.198, 1.437, 1.417, 1.417), rounded down, so
/// that admitted plans stay in the range the errors above were measured over (the
/// demonstrations' desired speeds reached 0.997 on joint 4, 0.567 on joint 2).
pub const SPEED_CAP: [f64; 7] = [1.24, 0.81, 0.95, 1.19, 1.43, 1.41, 1.41];

/// The can's slip in the hand while carried: the largest displacement of a corner of the
/// can's box relative to the hand from its pose at the end of the grasp, while lifted, carried
/// (tilted up to 50 degrees) and lowered, over the 40 demonstrations of the `tracking` example
/// (m). Added to the can's Cartesian error before the margin.
pub const CAN_SLIP: f64 = 2.94e-3;

/// Peak |acceleration| of the controller's cubic over one step from `(prev, v_prev)` to `next`
/// (see [`rail_mujoco::controller::hermite`]): the cubic's second derivative is linear in time,
/// `4 (v1 - v0) / dt` at the start and `-2 (v1 - v0) / dt` at the end, `v1 = (next - prev) / dt`.
pub fn cubic_peak_acc(prev: f64, v_prev: f64, next: f64) -> f64 {
    let v1 = (next - prev) / DT;
    4.0 * (v1 - v_prev).abs() / DT
}

/// The admitted cubic peak per joint (rad/s^2).
pub fn admitted_accel() -> [f64; 7] {
    std::array::from_fn(|j| ACCEL_FRACTION * rail_robot::panda::QDD_MAX[j])
}

pub(super) fn inflate(b: &LinkBox, r: f64) -> LinkBox {
    let he = b.half_extents().add_scalar(r);
    LinkBox::from_rotation_matrix(*b.center(), he, *b.rotation()).expect("a valid box grown by a finite amount")
}

/// The robosuite Panda with the tracking buffer: boxes inflated, limits shrunk, speed capped,
/// the admitted cubic peak as its acceleration limit.
pub fn buffered_robot() -> RobotModel {
    buffered(robosuite_panda())
}

/// [`buffered_robot`] with the fingers open (two finger boxes, the gap between the pads free;
/// [`rail_robot::robosuite_panda::robosuite_panda_open`]).
pub fn buffered_open_robot() -> RobotModel {
    buffered(rail_robot::robosuite_panda::robosuite_panda_open())
}

fn buffered(mut m: RobotModel) -> RobotModel {
    m.name = format!("{}_buffered", m.name);
    for l in m.links.iter_mut() {
        if let Some((_, e)) = CART_ERR.iter().find(|(n, _)| *n == l.name) {
            let r = MARGIN * e + EXTRA;
            l.volumes = l.volumes.iter().map(|b| inflate(b, r)).collect();
        } else {
            assert!(
                l.volumes.is_empty(),
                "link {} has volumes but no measured buffer",
                l.name
            );
        }
    }
    let lim = &mut m.limits;
    for j in 0..7 {
        lim.q_min[j] += MARGIN * JOINT_ERR[j];
        lim.q_max[j] -= MARGIN * JOINT_ERR[j];
        lim.qd_max[j] = (lim.qd_max[j] - MARGIN * VEL_ERR[j]).min(SPEED_CAP[j]);
    }
    lim.qdd_max = Some(admitted_accel().to_vec());
    m
}

/// The can's box in the hand frame, inflated by the can's buffer.
pub(super) fn can_box(g: &super::CanGrasp) -> LinkBox {
    let e = CART_ERR.iter().find(|(n, _)| *n == "can").map_or(0.0, |x| x.1);
    let r = MARGIN * (e + CAN_SLIP) + EXTRA;
    LinkBox::from_quaternion(
        g.center.into(),
        [g.radius + r, g.radius + r, g.half_height + r].into(),
        rail_mujoco::obstacles::mat_to_quat(&g.rotation),
    )
    .expect("a can pose from the simulator is a rotation")
}

/// The buffered robot with the can fixed to its hand; with `only_can`, every other link's
/// volumes are dropped (the can's own scene).
pub(super) fn robot_with_can(g: &super::CanGrasp, only_can: bool) -> RobotModel {
    let mut m = buffered_robot();
    if only_can {
        for l in m.links.iter_mut() {
            l.volumes.clear();
        }
    }
    let hand = m.link_index("hand").expect("hand");
    m.links.push(Link {
        name: "can".into(),
        parent: Some(hand),
        origin: Pose::identity(),
        joint: Joint::Fixed,
        volumes: vec![can_box(g)],
    });
    m
}
