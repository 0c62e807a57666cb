//! rail's built-in Panda (rail-robot, modified DH + link boxes) against the robosuite MJCF that
//! MuJoCo simulates: frame positions and orientations at random configurations, and every
//! collision-mesh vertex inside its rail link box.
#![cfg(feature = "mujoco")]

use mujoco_rs::mujoco_c::{_mjtGeomBase as GeomType, _mjtObjBase as ObjType};
use nalgebra::{Matrix3, Vector3};
use rail_mujoco::layout::ROBOT_BASE;
use rail_mujoco::sim::World;
use rail_robot::fk::link_poses;
use rail_robot::panda::{FINGERS_BOX, HAND_BOX, PANDA_LINK_BOXES, Q_MAX, Q_MIN};
use rail_robot::{panda, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn base() -> Pose {
    Pose::from_matrix(Matrix3::identity(), Vector3::from(ROBOT_BASE)).unwrap()
}

fn mat(m: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::new(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8])
}

/// Puts the arm at `q`, each finger at `finger` (m), and runs MuJoCo's kinematics.
fn set_q(w: &mut World, q: &[f64; 7], finger: f64) {
    w.set_configuration(q, finger);
}

fn random_q(rng: &mut ChaCha8Rng) -> [f64; 7] {
    std::array::from_fn(|j| rng.gen_range(Q_MIN[j]..=Q_MAX[j]))
}

struct FrameErr {
    pos: f64,
    rot: f64,
}

/// Largest position (m) and rotation (Frobenius norm of R_mj - R_rail) difference of one frame
/// over many random configurations.
fn frame_errors(w: &mut World, mj_body: &str, rail_link: &str, n: usize) -> FrameErr {
    let m = panda();
    let li = m.link_index(rail_link).unwrap();
    let bi = w.model().name_to_id(ObjType::mjOBJ_BODY, mj_body).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut e = FrameErr { pos: 0.0, rot: 0.0 };
    for _ in 0..n {
        let q = random_q(&mut rng);
        set_q(w, &q, 0.02);
        let p = link_poses(&m, &base(), &q)[li];
        let xp = Vector3::from(w.data().xpos()[bi]);
        let xr = mat(&w.data().xmat()[bi]);
        e.pos = e.pos.max((xp - *p.translation()).norm());
        e.rot = e.rot.max((xr - *p.rotation()).norm());
    }
    e
}

#[test]
fn arm_link_frames_match_rail_dh_within_1e_6() {
    let mut w = World::new(0).unwrap();
    for i in 1..=7 {
        let name = format!("link{i}");
        let e = frame_errors(&mut w, &name, &name, 200);
        println!(
            "{name}: max position error {:.3e} m, rotation error {:.3e}",
            e.pos, e.rot
        );
        assert!(e.pos < 1e-6, "{name}: frame position differs by {:.3e} m", e.pos);
        assert!(e.rot < 1e-5, "{name}: frame rotation differs by {:.3e}", e.rot);
    }
}

/// robosuite puts its `right_hand` (where the gripper sits) 0.1065 m beyond link7 turned by the
/// rounded quaternion (0.924, 0, 0, -0.383); rail's DH has the flange at 0.107 m and the hand
/// turned by exactly -pi/4. This test pins that difference (0.5 mm along the flange axis, 0.028
/// degrees about it) so it is visible and fails the day either model changes.
#[test]
fn hand_frame_differs_from_rail_by_half_a_millimetre() {
    let mut w = World::new(0).unwrap();
    let e = frame_errors(&mut w, "right_hand", "hand", 200);
    println!(
        "right_hand vs rail hand: max position error {:.6e} m, rotation error {:.6e}",
        e.pos, e.rot
    );
    // Offset along z: 0.107 - 0.1065.
    assert!((e.pos - 0.0005).abs() < 1e-9, "position difference {:.9e}", e.pos);
    // Rotation about z by 2 atan2(0.383, 0.924) - pi/4: ||R1 - R2||_F = 2 sqrt(2) sin(d/2) = sqrt(2)|d|.
    let d = 2.0 * 0.383f64.atan2(0.924) - std::f64::consts::FRAC_PI_4;
    assert!(
        (e.rot - 2.0 * std::f64::consts::SQRT_2 * (0.5 * d).abs().sin()).abs() < 1e-9,
        "rotation difference {:.9e}, expected angle {d:.3e} rad",
        e.rot
    );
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

/// For each rail link: the largest distance by which a vertex of its MJCF collision geoms lies
/// outside rail's box (<= 0: all inside, the value is minus the smallest clearance).
fn box_margins(w: &mut World, n: usize) -> Vec<(String, f64, [f64; 3], [f64; 3], [f64; 3], [f64; 3])> {
    let m = panda();
    let mut boxes: Vec<(&str, [f64; 3], [f64; 3])> = PANDA_LINK_BOXES.to_vec();
    boxes.push(("hand", HAND_BOX.0, HAND_BOX.1));
    boxes.push(("fingers", FINGERS_BOX.0, FINGERS_BOX.1));
    let geoms_of = |link: &str| -> Vec<String> {
        match link {
            "hand" => vec!["grip:hand".into()],
            "fingers" => vec![
                "grip:finger1".into(),
                "grip:finger2".into(),
                "grip:pad1".into(),
                "grip:pad2".into(),
            ],
            l => vec![format!("arm:{l}")],
        }
    };
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut out = Vec::new();
    // Worst excess per axis (below lo, above hi) for the report.
    for &(link, lo, hi) in &boxes {
        let li = m.link_index(link).unwrap();
        let gids: Vec<usize> = geoms_of(link)
            .iter()
            .map(|g| {
                w.model()
                    .name_to_id(ObjType::mjOBJ_GEOM, g)
                    .unwrap_or_else(|| panic!("no geom {g}"))
            })
            .collect();
        let mut worst: f64 = f64::NEG_INFINITY;
        let mut below = [f64::NEG_INFINITY; 3];
        let mut above = [f64::NEG_INFINITY; 3];
        let mut tight_lo = [f64::INFINITY; 3];
        let mut tight_hi = [f64::NEG_INFINITY; 3];
        for k in 0..n {
            let q = random_q(&mut rng);
            // Fingers at both ends of their travel and in between.
            let finger = [0.0, 0.04, rng.gen_range(0.0..0.04)][k % 3];
            set_q(w, &q, finger);
            let pose = link_poses(&m, &base(), &q)[li];
            let inv_r = pose.rotation().transpose();
            for &g in &gids {
                for v in geom_vertices(w, g) {
                    let l = inv_r * (v - *pose.translation());
                    for a in 0..3 {
                        tight_lo[a] = tight_lo[a].min(l[a]);
                        tight_hi[a] = tight_hi[a].max(l[a]);
                        below[a] = below[a].max(lo[a] - l[a]);
                        above[a] = above[a].max(l[a] - hi[a]);
                        worst = worst.max(lo[a] - l[a]).max(l[a] - hi[a]);
                    }
                }
            }
        }
        out.push((link.to_string(), worst, below, above, tight_lo, tight_hi));
    }
    out
}

/// Links whose MJCF collision geometry pokes out of rail-robot's box, with the measured worst
/// excess (m) as a ceiling. rail-robot's boxes are rounded to the millimetre from
/// franka_description's meshes; robosuite's meshes reach up to 0.4 mm beyond them, and
/// robosuite's fingers sit 6.5 mm nearer the hand (right_hand at 0.1065 m, fingers 0.0524 m
/// beyond it, against 0.107 + 0.0584 in rail). Reported to the lead; rail-robot is not this
/// crate's to change. When a box is fixed, its entry here must go (the test says so).
const KNOWN_OUTSIDE: [(&str, f64); 9] = [
    ("link1", 0.00045),
    ("link2", 0.00025),
    ("link3", 0.00025),
    ("link4", 0.00025),
    ("link5", 0.00025),
    ("link6", 0.00045),
    ("link7", 0.00035),
    ("hand", 0.00045),
    ("fingers", 0.0065),
];

#[test]
fn collision_meshes_inside_rail_link_boxes() {
    let mut w = World::new(0).unwrap();
    let margins = box_margins(&mut w, 60);
    let mut failures = Vec::new();
    for (name, worst, below, above, tlo, thi) in &margins {
        println!(
            "{name}: worst excess {:+.5} m; beyond min (x y z) {:+.5} {:+.5} {:+.5}, beyond max {:+.5} {:+.5} {:+.5}; \
             tight box of the MJCF geometry in rail's frame [{:.5}, {:.5}, {:.5}] .. [{:.5}, {:.5}, {:.5}]",
            worst,
            below[0],
            below[1],
            below[2],
            above[0],
            above[1],
            above[2],
            tlo[0],
            tlo[1],
            tlo[2],
            thi[0],
            thi[1],
            thi[2]
        );
        match KNOWN_OUTSIDE.iter().find(|(n, _)| n == name) {
            None if *worst > 0.0 => failures.push(format!("{name} pokes out by {worst:.5} m")),
            Some((_, ceiling)) if *worst > *ceiling => failures.push(format!(
                "{name} pokes out by {worst:.5} m, more than the known {ceiling}"
            )),
            Some(_) if *worst <= 0.0 => {
                failures.push(format!("{name} is now inside rail's box: remove it from KNOWN_OUTSIDE"))
            }
            _ => {}
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}
