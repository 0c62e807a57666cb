//! rail-robot's Panda models against the robosuite MJCF that MuJoCo simulates.
//!
//! - The robosuite model (`rail_robot::robosuite_panda`): every frame (link1..link7, the hand
//!   at `right_hand`, both finger bodies at their opening, the grip site) at random
//!   configurations within 1e-6 m, and every collision-mesh vertex (and pad-box corner) inside
//!   its link box with a clearance of at least [`CLEARANCE`], the fingers at both ends of their
//!   travel and in between.
//! - The built-in DH Panda (`rail_robot::panda`): its arm frames are robosuite's; its hand is
//!   pinned 0.5 mm / 0.028 degrees away from robosuite's (why the robosuite model exists).
#![cfg(feature = "mujoco")]
// Rounding rule 5: "not certainly inside" is written as a negated comparison on purpose, so
// that a NaN fails the test.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use mujoco_rs::mujoco_c::{_mjtGeomBase as GeomType, _mjtObjBase as ObjType};
use nalgebra::{Matrix3, Vector3};
use rail_mujoco::layout::ROBOT_BASE;
use rail_mujoco::sim::World;
use rail_robot::fk::link_poses;
use rail_robot::panda::{Q_MAX, Q_MIN};
use rail_robot::robosuite_panda::{
    robosuite_panda, FINGER_BASE_Z, FINGER_OPEN, GRIP_SITE, ROBOSUITE_FINGERS_BOX, ROBOSUITE_HAND_BOX,
    ROBOSUITE_LINK_BOXES,
};
use rail_robot::{panda, Pose, RobotModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Least distance (m) every MJCF vertex keeps from the faces of its box: MuJoCo stores mesh
/// vertices as f32 (relative error 6e-8, ~1e-8 m on these meshes) and composes frames in f64;
/// 1e-5 m is far above both, so a vertex that passes is inside the box in exact arithmetic.
const CLEARANCE: f64 = 1e-5;

fn base() -> Pose {
    Pose::from_matrix(Matrix3::identity(), Vector3::from(ROBOT_BASE)).unwrap()
}

fn mat(m: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::new(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8])
}

fn random_q(rng: &mut ChaCha8Rng) -> [f64; 7] {
    std::array::from_fn(|j| rng.gen_range(Q_MIN[j]..=Q_MAX[j]))
}

fn body(w: &World, name: &str) -> usize {
    w.model()
        .name_to_id(ObjType::mjOBJ_BODY, name)
        .unwrap_or_else(|| panic!("no body {name}"))
}

#[derive(Default)]
struct FrameErr {
    pos: f64,
    rot: f64,
}

/// Largest position (m) and rotation (Frobenius norm of R_mj - R_rail) difference between the
/// MJCF body `mj_body` and rail's link `rail_link` of `model`, over `n` random configurations.
fn frame_errors(w: &mut World, model: &RobotModel, mj_body: &str, rail_link: &str, n: usize) -> FrameErr {
    let li = model.link_index(rail_link).unwrap();
    let bi = body(w, mj_body);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut e = FrameErr::default();
    for _ in 0..n {
        let q = random_q(&mut rng);
        w.set_configuration(&q, 0.02);
        let p = link_poses(model, &base(), &q)[li];
        let xp = Vector3::from(w.data().xpos()[bi]);
        let xr = mat(&w.data().xmat()[bi]);
        e.pos = e.pos.max((xp - *p.translation()).norm());
        e.rot = e.rot.max((xr - *p.rotation()).norm());
    }
    e
}

#[test]
fn robosuite_frames_match_mjcf_within_1e_6() {
    let mut w = World::new(0).unwrap();
    let m = robosuite_panda();
    let mut pairs: Vec<(String, String)> = (1..=7).map(|i| (format!("link{i}"), format!("link{i}"))).collect();
    pairs.push(("right_hand".into(), "link8".into()));
    pairs.push(("right_hand".into(), "hand".into()));
    pairs.push(("right_hand".into(), "fingers".into()));
    for (mj, rail) in &pairs {
        let e = frame_errors(&mut w, &m, mj, rail, 200);
        println!("{mj} vs {rail}: position {:.3e} m, rotation {:.3e}", e.pos, e.rot);
        assert!(e.pos < 1e-6, "{mj} vs {rail}: position differs by {:.3e} m", e.pos);
        assert!(e.rot < 1e-6, "{mj} vs {rail}: rotation differs by {:.3e}", e.rot);
    }
    // The finger bodies and the grip site, from rail's hand frame and the opening.
    let hand = m.link_index("hand").unwrap();
    let (lf, rf) = (body(&w, "leftfinger"), body(&w, "rightfinger"));
    let site = w.model().name_to_id(ObjType::mjOBJ_SITE, "grip_site").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut worst: f64 = 0.0;
    for k in 0..200 {
        let q = random_q(&mut rng);
        let f = [0.0, FINGER_OPEN, rng.gen_range(0.0..FINGER_OPEN)][k % 3];
        w.set_configuration(&q, f);
        let h = link_poses(&m, &base(), &q)[hand];
        let at = |v: [f64; 3]| h.apply(&Vector3::from(v));
        let checks = [
            (at([0.0, f, FINGER_BASE_Z]), Vector3::from(w.data().xpos()[lf])),
            (at([0.0, -f, FINGER_BASE_Z]), Vector3::from(w.data().xpos()[rf])),
            (at(GRIP_SITE), Vector3::from(w.data().site_xpos()[site])),
        ];
        for (rail, mj) in checks {
            worst = worst.max((rail - mj).norm());
        }
    }
    println!("finger bodies and grip site: position {worst:.3e} m");
    assert!(worst < 1e-6, "finger bodies / grip site differ by {worst:.3e} m");
}

/// Vertices (world frame) of one collision geom: mesh vertices, or the 8 corners of a box.
fn geom_vertices(w: &World, g: usize) -> Vec<Vector3<f64>> {
    let m = w.model();
    let d = w.data();
    let xp = Vector3::from(d.geom_xpos()[g]);
    let xr = mat(&d.geom_xmat()[g]);
    let local: Vec<Vector3<f64>> = match m.geom_type()[g] {
        GeomType::mjGEOM_MESH => {
            let mesh = m.geom_dataid()[g] as usize;
            let (a, n) = (m.mesh_vertadr()[mesh] as usize, m.mesh_vertnum()[mesh] as usize);
            m.mesh_vert()[a..a + n]
                .iter()
                .map(|v| Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64))
                .collect()
        }
        GeomType::mjGEOM_BOX => {
            let s = m.geom_size()[g];
            let mut c = Vec::new();
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    for sz in [-1.0, 1.0] {
                        c.push(Vector3::new(sx * s[0], sy * s[1], sz * s[2]));
                    }
                }
            }
            c
        }
        t => panic!("unexpected robot geom type {t:?}"),
    };
    local.iter().map(|v| xp + xr * v).collect()
}

/// The MJCF collision geoms of rail's link `link`.
fn geoms_of(link: &str) -> Vec<String> {
    match link {
        "hand" => vec!["grip:hand".into()],
        "fingers" => ["grip:finger1", "grip:finger2", "grip:pad1", "grip:pad2"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        l => vec![format!("arm:{l}")],
    }
}

/// Per link: the least clearance of any vertex from its box's faces (negative: outside), and
/// the tight box of the vertices in the link's frame.
struct Margin {
    link: String,
    clearance: f64,
    tight_lo: [f64; 3],
    tight_hi: [f64; 3],
}

fn box_margins(w: &mut World, m: &RobotModel, boxes: &[(&str, [f64; 3], [f64; 3])], n: usize) -> Vec<Margin> {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut out = Vec::new();
    for &(link, lo, hi) in boxes {
        let li = m.link_index(link).unwrap();
        let gids: Vec<usize> = geoms_of(link)
            .iter()
            .map(|g| {
                w.model()
                    .name_to_id(ObjType::mjOBJ_GEOM, g)
                    .unwrap_or_else(|| panic!("no geom {g}"))
            })
            .collect();
        let mut mg = Margin {
            link: link.to_string(),
            clearance: f64::INFINITY,
            tight_lo: [f64::INFINITY; 3],
            tight_hi: [f64::NEG_INFINITY; 3],
        };
        for k in 0..n {
            let q = random_q(&mut rng);
            // Fingers at both ends of their travel and in between.
            let finger = [0.0, FINGER_OPEN, rng.gen_range(0.0..FINGER_OPEN)][k % 3];
            w.set_configuration(&q, finger);
            let pose = link_poses(m, &base(), &q)[li];
            let inv_r = pose.rotation().transpose();
            for &g in &gids {
                for v in geom_vertices(w, g) {
                    let l = inv_r * (v - *pose.translation());
                    for a in 0..3 {
                        mg.tight_lo[a] = mg.tight_lo[a].min(l[a]);
                        mg.tight_hi[a] = mg.tight_hi[a].max(l[a]);
                        mg.clearance = mg.clearance.min(l[a] - lo[a]).min(hi[a] - l[a]);
                    }
                }
            }
        }
        out.push(mg);
    }
    out
}

#[test]
fn collision_meshes_inside_robosuite_boxes() {
    let mut w = World::new(0).unwrap();
    let m = robosuite_panda();
    let mut boxes: Vec<(&str, [f64; 3], [f64; 3])> = ROBOSUITE_LINK_BOXES.to_vec();
    boxes.push(("hand", ROBOSUITE_HAND_BOX.0, ROBOSUITE_HAND_BOX.1));
    boxes.push(("fingers", ROBOSUITE_FINGERS_BOX.0, ROBOSUITE_FINGERS_BOX.1));
    // The model's volumes are these boxes (the constants are what the model uses).
    for &(link, lo, hi) in &boxes {
        let v = &m.links[m.link_index(link).unwrap()].volumes;
        assert_eq!(v.len(), 1, "{link}: one box");
        for a in 0..3 {
            assert!((v[0].center()[a] - 0.5 * (lo[a] + hi[a])).abs() < 1e-15, "{link}");
            assert!((v[0].half_extents()[a] - 0.5 * (hi[a] - lo[a])).abs() < 1e-15, "{link}");
        }
    }
    let mut failures = Vec::new();
    for mg in box_margins(&mut w, &m, &boxes, 60) {
        println!(
            "{}: least clearance {:+.6} m; tight box [{:.7}, {:.7}, {:.7}] .. [{:.7}, {:.7}, {:.7}]",
            mg.link,
            mg.clearance,
            mg.tight_lo[0],
            mg.tight_lo[1],
            mg.tight_lo[2],
            mg.tight_hi[0],
            mg.tight_hi[1],
            mg.tight_hi[2]
        );
        if !(mg.clearance >= CLEARANCE) {
            failures.push(format!(
                "{}: a vertex is {:+.6} m from the box's faces",
                mg.link, mg.clearance
            ));
        }
        // Tight as well as sound: no face more than 0.3 mm beyond the geometry.
        if !(mg.clearance <= 3e-4) {
            failures.push(format!(
                "{}: the box is loose ({:.6} m everywhere)",
                mg.link, mg.clearance
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}

#[test]
fn built_in_arm_frames_are_robosuite_s() {
    let mut w = World::new(0).unwrap();
    let m = panda();
    for i in 1..=7 {
        let name = format!("link{i}");
        let e = frame_errors(&mut w, &m, &name, &name, 200);
        assert!(e.pos < 1e-6, "{name}: frame position differs by {:.3e} m", e.pos);
        assert!(e.rot < 1e-5, "{name}: frame rotation differs by {:.3e}", e.rot);
    }
}

/// robosuite puts its `right_hand` (where the gripper sits) 0.1065 m beyond link7 turned by the
/// rounded quaternion (0.924, 0, 0, -0.383); the built-in DH Panda has the flange at 0.107 m and
/// the hand turned by exactly -pi/4. Pinned (0.5 mm along the flange axis, 0.028 degrees about
/// it) so that it is visible and fails the day either model changes.
#[test]
fn built_in_hand_differs_from_robosuite_by_half_a_millimetre() {
    let mut w = World::new(0).unwrap();
    let e = frame_errors(&mut w, &panda(), "right_hand", "hand", 200);
    assert!((e.pos - 0.0005).abs() < 1e-9, "position difference {:.9e}", e.pos);
    // Rotation about z by 2 atan2(0.383, 0.924) - pi/4: ||R1 - R2||_F = 2 sqrt(2) sin(d/2).
    let d = 2.0 * 0.383f64.atan2(0.924) - std::f64::consts::FRAC_PI_4;
    assert!(
        (e.rot - 2.0 * std::f64::consts::SQRT_2 * (0.5 * d).abs().sin()).abs() < 1e-9,
        "rotation difference {:.9e}, expected angle {d:.3e} rad",
        e.rot
    );
}

#[test]
fn open_finger_boxes_hold_each_finger_and_leave_the_gap() {
    use rail_robot::robosuite_panda::{robosuite_panda_open, OPEN_FINGERS_FROM, ROBOSUITE_OPEN_FINGER_BOXES};
    let mut w = World::new(0).unwrap();
    let m = robosuite_panda_open();
    let li = m.link_index("fingers").unwrap();
    let v = &m.links[li].volumes;
    assert_eq!(v.len(), 2);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for (i, pair) in [["grip:finger1", "grip:pad1"], ["grip:finger2", "grip:pad2"]]
        .iter()
        .enumerate()
    {
        let (lo, hi) = ROBOSUITE_OPEN_FINGER_BOXES[i];
        for a in 0..3 {
            assert!((v[i].center()[a] - 0.5 * (lo[a] + hi[a])).abs() < 1e-15);
            assert!((v[i].half_extents()[a] - 0.5 * (hi[a] - lo[a])).abs() < 1e-15);
        }
        let gids: Vec<usize> = pair
            .iter()
            .map(|g| w.model().name_to_id(ObjType::mjOBJ_GEOM, g).unwrap())
            .collect();
        let mut clearance = f64::INFINITY;
        for k in 0..60 {
            let q = random_q(&mut rng);
            let finger = [
                OPEN_FINGERS_FROM,
                FINGER_OPEN,
                rng.gen_range(OPEN_FINGERS_FROM..FINGER_OPEN),
            ][k % 3];
            w.set_configuration(&q, finger);
            let pose = link_poses(&m, &base(), &q)[li];
            let inv_r = pose.rotation().transpose();
            for &g in &gids {
                for p in geom_vertices(&w, g) {
                    let l = inv_r * (p - *pose.translation());
                    for a in 0..3 {
                        clearance = clearance.min(l[a] - lo[a]).min(hi[a] - l[a]);
                    }
                }
            }
        }
        println!("{pair:?}: least clearance {clearance:+.6} m");
        assert!(
            clearance >= CLEARANCE,
            "{pair:?}: a vertex is {clearance:+.6} m from the box's faces"
        );
        assert!(clearance <= 3e-4, "{pair:?}: loose ({clearance:.6} m everywhere)");
    }
    // The gap between the pads: 2 x 34.3 mm, wider than the can (50 mm).
    assert!(ROBOSUITE_OPEN_FINGER_BOXES[0].0[1] - ROBOSUITE_OPEN_FINGER_BOXES[1].1[1] > 0.06);
}
