//! The impedance controller's tracking figures per joint (the arm filter's tracking buffer is
//! derived from these): position and velocity error against the controller's desired cubic,
//! peak simulated acceleration and the desired acceleration they were measured at, in
//! - the demonstrations (seeds 0..N): free space (approach, descend, retreat), touching the
//!   can (grasp, release), carrying the can (lift, carry, lower);
//! - stress motions in free space above bin 1: a random bang-bang walk whose cubic between
//!   targets peaks at exactly `level * QDD_MAX` per joint, then braking to rest at that level,
//!   for each level and seed;
//! - the closed fingers pressed down onto the can's top (3.4 cm past it), a contact the
//!   filter allows while picking.
//!
//! Every process is seeded; nothing is timed.
//!
//! MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo run --release -p rail-mujoco --features mujoco --example tracking -- [N_DEMOS] [N_STRESS]

#[cfg(not(feature = "mujoco"))]
fn main() {
    eprintln!("this example needs the simulator: --features mujoco");
    std::process::exit(2);
}

#[cfg(feature = "mujoco")]
#[allow(clippy::type_complexity)]
fn main() -> Result<(), Box<dyn std::error::Error>> {
    use rail_mujoco::demo::demonstrate_seeds;
    use rail_mujoco::script::{grip_yaw, CARRY_Z, GRASP_Z};
    use rail_mujoco::sim::{World, FINGER_OPEN, QDD_MAX, QD_MAX};
    use rail_mujoco::tracking::{JointTracking, Tracker};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rayon::prelude::*;

    use nalgebra::Vector3;
    use rail_robot::fk::link_poses;
    use rail_robot::robosuite_panda::{robosuite_panda, GRIP_SITE};
    use rail_robot::Pose;

    // Cartesian error per link box: the largest distance between a corner of the link's box
    // placed by the measured joints and the same corner placed by the desired ones. "can" is
    // a box of the can's size held at the grasp (its centre 1.5 cm below the grip site).
    let model = robosuite_panda();
    let mut names: Vec<String> = (1..=7).map(|i| format!("link{i}")).collect();
    names.push("hand".into());
    names.push("fingers".into());
    let mut corners: Vec<(usize, Vec<Vector3<f64>>)> = Vec::new();
    let box_corners = |c: &Vector3<f64>, h: &Vector3<f64>| {
        let mut v = Vec::new();
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    v.push(c + Vector3::new(sx * h[0], sy * h[1], sz * h[2]));
                }
            }
        }
        v
    };
    for n in &names {
        let li = model.link_index(n).unwrap();
        let b = &model.links[li].volumes[0];
        corners.push((li, box_corners(b.center(), b.half_extents())));
    }
    let hand = model.link_index("hand").unwrap();
    corners.push((
        hand,
        box_corners(
            &Vector3::new(GRIP_SITE[0], GRIP_SITE[1], GRIP_SITE[2] + 0.015),
            &Vector3::new(0.025, 0.025, 0.04),
        ),
    ));
    names.push("can".into());
    let n_boxes = corners.len();
    let cart = |q: &[f64; 7], qd: &[f64; 7], out: &mut Vec<f64>| {
        let a = link_poses(&model, &Pose::identity(), q);
        let b = link_poses(&model, &Pose::identity(), qd);
        for (k, (li, cs)) in corners.iter().enumerate() {
            for c in cs {
                out[k] = out[k].max((a[*li].apply(c) - b[*li].apply(c)).norm());
            }
        }
    };
    let show_cart = |name: &str, c: &[f64]| {
        let parts: Vec<String> = names
            .iter()
            .zip(c)
            .map(|(n, e)| format!("{n} {:.2}", e * 1e3))
            .collect();
        println!("  Cartesian error (mm) {name}: {}", parts.join(", "));
    };
    let args: Vec<String> = std::env::args().collect();
    let n_demos: u64 = args.get(1).map_or(Ok(60), |s| s.parse())?;
    let n_stress: u64 = args.get(2).map_or(Ok(30), |s| s.parse())?;

    let robot_contact = |w: &World| {
        w.contacts().iter().any(|(a, b)| {
            let r = |n: &str| n.starts_with("arm:") || n.starts_with("grip:");
            (r(a) && !r(b) && b != "can") || (r(b) && !r(a) && a != "can")
        })
    };
    let show = |name: &str, t: &JointTracking| {
        let f = |v: &[f64; 7], s: f64| v.iter().map(|x| format!("{:8.5}", x * s)).collect::<Vec<_>>().join(" ");
        println!("{name} ({} physics steps)", t.substeps);
        println!("  |q - q_des|   mrad  {}", f(&t.pos_err, 1e3));
        println!("  |qd - qd_des| rad/s {}", f(&t.vel_err, 1.0));
        println!("  |qdd|         rad/s2{}", f(&t.acc, 1.0));
        println!("  |q_des''|     rad/s2{}", f(&t.des_acc, 1.0));
        println!("  |qd_des|      rad/s {}", f(&t.des_vel, 1.0));
    };

    // 1. The demonstrations, replayed through the tracker.
    let seeds: Vec<u64> = (0..n_demos).collect();
    let demos = demonstrate_seeds(&seeds);
    let per: Vec<Result<Option<([JointTracking; 3], Vec<f64>)>, rail_mujoco::MujocoError>> = demos
        .into_par_iter()
        .map(|d| {
            let d = d?;
            if !d.is_safe_success() {
                return Ok(None);
            }
            let mut w = World::new(d.seed)?;
            let mut t = Tracker::new(&mut w)?;
            let mut cats: [JointTracking; 3] = Default::default();
            let mut ce = vec![0.0; n_boxes];
            // The can's box in the hand frame: at the end of the grasp, and its largest corner
            // displacement from there while lifted, carried and lowered (the slip).
            let can_in_hand = |w: &World| {
                let h = link_poses(&model, &Pose::identity(), &w.q())[hand];
                let (p, q) = w.can_pose();
                let rc = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
                let base = Vector3::from(rail_mujoco::layout::ROBOT_BASE);
                let rt = h.rotation().transpose();
                let mut cs = Vec::new();
                for c in box_corners(&Vector3::zeros(), &Vector3::new(0.025, 0.025, 0.04)) {
                    let wc = Vector3::from(p) + rc * c - base;
                    cs.push(rt * (wc - h.translation()));
                }
                cs
            };
            let mut grasp_ref: Option<Vec<Vector3<f64>>> = None;
            let mut slip: f64 = 0.0;
            let mut k = 0;
            for seg in &d.segments {
                let steps = seg.tracking.n / (7 * rail_mujoco::controller::SUBSTEPS);
                let c = match seg.label.as_str() {
                    "grasp" | "release" => 1,
                    "lift" | "carry" | "lower" => 2,
                    _ => 0,
                };
                for f in &d.frames[k..k + steps] {
                    let q: [f64; 7] = std::array::from_fn(|j| f.action[j]);
                    t.step_observed(&mut w, &q, f.action[7], &mut cats[c], |a, b| cart(a, b, &mut ce))?;
                    if c == 2 {
                        if let Some(r) = &grasp_ref {
                            for (a, b) in can_in_hand(&w).iter().zip(r) {
                                slip = slip.max((a - b).norm());
                            }
                        }
                    }
                }
                if seg.label == "grasp" {
                    grasp_ref = Some(can_in_hand(&w));
                }
                k += steps;
            }
            ce.push(slip);
            Ok(Some((cats, ce)))
        })
        .collect();
    let mut cats: [JointTracking; 3] = Default::default();
    let mut demo_cart = vec![0.0f64; n_boxes + 1];
    let mut kept = 0;
    for r in per {
        if let Some((c, ce)) = r? {
            kept += 1;
            for (a, b) in demo_cart.iter_mut().zip(&ce) {
                *a = a.max(*b);
            }
            for i in 0..3 {
                cats[i].merge(&c[i]);
            }
        }
    }
    println!("demonstrations: {kept} safe and successful of seeds 0..{n_demos}");
    {
        // Their targets' mean step acceleration (dv / dt) and its change per step, per joint,
        // as fractions of QDD_MAX: what the smooth walks below must cover.
        let mut acc = [0.0f64; 7];
        let mut jerk = [0.0f64; 7];
        for d in demonstrate_seeds(&seeds).into_iter().flatten() {
            let p: Vec<[f64; 7]> = std::iter::once(World::new(d.seed)?.q())
                .chain(d.frames.iter().map(|f| std::array::from_fn(|j| f.action[j])))
                .collect();
            let dt = rail_mujoco::controller::CONTROL_DT;
            let v: Vec<[f64; 7]> = std::iter::once([0.0; 7])
                .chain(p.windows(2).map(|w| std::array::from_fn(|j| (w[1][j] - w[0][j]) / dt)))
                .collect();
            let a: Vec<[f64; 7]> = v
                .windows(2)
                .map(|w| std::array::from_fn(|j| (w[1][j] - w[0][j]) / dt))
                .collect();
            for k in 0..a.len() {
                for j in 0..7 {
                    acc[j] = acc[j].max(a[k][j].abs() / QDD_MAX[j]);
                    if k > 0 {
                        jerk[j] = jerk[j].max((a[k][j] - a[k - 1][j]).abs() / QDD_MAX[j]);
                    }
                }
            }
        }
        println!("  demonstrations' mean step acceleration / QDD_MAX per joint {acc:.4?}, its change per step / QDD_MAX {jerk:.4?}");
    }
    show("demonstrations, free space (approach, descend, retreat)", &cats[0]);
    show("demonstrations, touching the can (grasp, release)", &cats[1]);
    show("demonstrations, carrying the can (lift, carry, lower)", &cats[2]);
    show_cart("demonstrations", &demo_cart[..n_boxes]);
    println!(
        "  the can's slip in the hand (largest corner displacement from its pose at the end of the grasp, while lifted, carried, lowered): {:.2} mm",
        demo_cart[n_boxes] * 1e3
    );

    // 2. Stress walks in free space at fractions of the acceleration limits.
    let dt = rail_mujoco::controller::CONTROL_DT;
    for level in [0.1, 0.2, 0.3, 0.5] {
        let runs: Vec<Result<(JointTracking, Vec<f64>, bool), rail_mujoco::MujocoError>> = (0..n_stress)
            .into_par_iter()
            .map(|seed| {
                let mut w = World::new(seed)?;
                let (can, _) = w.can_pose();
                let q_pre = w.ik([can[0], can[1], CARRY_Z + 0.12], grip_yaw(&w), &w.q())?;
                w.set_configuration(&q_pre, FINGER_OPEN);
                let mut t = Tracker::new(&mut w)?;
                let mut fig = JointTracking::default();
                let mut ce = vec![0.0; n_boxes];
                let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
                let (mut q, mut v) = (q_pre, [0.0f64; 7]);
                let mut touched = false;
                for step in 0..140 {
                    for j in 0..7 {
                        let dv = level * QDD_MAX[j] * dt / 4.0;
                        let u = if step >= 100 {
                            // Brake to rest at the same level.
                            -v[j].signum() * (v[j].abs() / dv).min(1.0)
                        } else {
                            let off = q[j] - q_pre[j];
                            if off.abs() > 0.15 || v[j].abs() > 0.5 * QD_MAX[j] {
                                -(off + 0.1 * v[j]).signum()
                            } else if rng.gen_bool(0.5) {
                                1.0
                            } else {
                                -1.0
                            }
                        };
                        v[j] += u * dv;
                        q[j] += v[j] * dt;
                    }
                    t.step_observed(&mut w, &q, FINGER_OPEN, &mut fig, |a, b| cart(a, b, &mut ce))?;
                    touched |= robot_contact(&w);
                }
                Ok((fig, ce, touched))
            })
            .collect();
        let mut fig = JointTracking::default();
        let mut sc = vec![0.0f64; n_boxes];
        let (mut n_ok, mut n_touch) = (0, 0);
        for r in runs {
            let (f, ce, touched) = r?;
            if touched {
                n_touch += 1;
            } else {
                n_ok += 1;
                fig.merge(&f);
                for (a, b) in sc.iter_mut().zip(&ce) {
                    *a = a.max(*b);
                }
            }
        }
        show(
            &format!(
                "stress walk at {level} x QDD_MAX, free space ({n_ok} runs; {n_touch} left out: the arm touched something)"
            ),
            &fig,
        );
        show_cart(&format!("stress {level}"), &sc);
    }

    // 3. Closed fingers pressed onto the can's top.
    let runs: Vec<Result<JointTracking, rail_mujoco::MujocoError>> = (0..n_stress.min(20))
        .into_par_iter()
        .map(|seed| {
            let mut w = World::new(seed)?;
            let (can, _) = w.can_pose();
            let yaw = grip_yaw(&w);
            let q_pre = w.ik([can[0], can[1], CARRY_Z], yaw, &w.q())?;
            w.set_configuration(&q_pre, 0.0);
            let mut t = Tracker::new(&mut w)?;
            let mut fig = JointTracking::default();
            let mut seed_q = q_pre;
            let n = 40;
            for k in 1..=n + 10 {
                let s = (k.min(n) as f64) / n as f64;
                let s = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
                let z = CARRY_Z + s * (GRASP_Z - CARRY_Z);
                seed_q = w.ik([can[0], can[1], z], yaw, &seed_q)?;
                t.step(&mut w, &seed_q, 0.0, &mut fig)?;
            }
            Ok(fig)
        })
        .collect();
    let mut fig = JointTracking::default();
    for r in runs {
        fig.merge(&r?);
    }
    show("closed fingers pressed onto the can's top (3.4 cm past it)", &fig);
    Ok(())
}
