//! Tests of the arm planner. The ground truth is rail-audit: its own Panda kinematics and
//! exact box test, dense in time, over random acceleration-bounded trajectories through the
//! knots of every plan returned (bang-bang included). The URDF arm is judged by a
//! closed-form kinematics written here and rail-audit's box test.

use super::constraints::{collision_constraints, constraints_from};
use super::family::ArmFamily;
use super::planner::{ArmPlanner, ArmPlannerConfig, ArmTarget};
use super::reach::{inflated_obstacles, joint_window, reachable_sets, reachable_sets_near, KBox, ReachConfig};
use super::solve::{Evaluator, Nlp};
use nalgebra::{Matrix3, Vector3};
use rail_audit::{audit, make_case, obb_overlap, panda_limits, panda_link_obbs, CampaignConfig, Obb, Trajectory};
use rail_robot::cull::Cull;
use rail_robot::fk::link_poses;
use rail_robot::{panda, HeadPlan, Pose, RobotModel, Scene};
use rail_sets::{OrientedBox, Zonotope};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn to_box(o: &Obb) -> OrientedBox {
    let r = Matrix3::from_columns(&o.axes.map(Vector3::from));
    OrientedBox::from_rotation_matrix(Vector3::from(o.center), Vector3::from(o.half), r).unwrap()
}

/// Accelerations on one knot interval `[0, dt]`: the constant `k` plus a perturbation on
/// three pieces (split at `alpha < beta`) with zero mean and zero first moment, so the
/// trajectory still meets both knots; scaled so that `|acc| <= a`, and at `bang` the
/// largest piece sits exactly on the bound.
fn perturbed_pieces(rng: &mut impl Rng, k: f64, a: f64, alpha: f64, beta: f64, bang: bool) -> [f64; 3] {
    // u1 alpha + u2 (beta - alpha) + u3 (1 - beta) = 0 and
    // u1 alpha^2 + u2 (beta^2 - alpha^2) + u3 (1 - beta^2) = 0, with u1 = 1.
    let (w1, w2, w3) = (alpha, beta - alpha, 1.0 - beta);
    let (m1, m2, m3) = (alpha * alpha, beta * beta - alpha * alpha, 1.0 - beta * beta);
    let det = w2 * m3 - w3 * m2;
    let u2 = (-w1 * m3 + w3 * m1) / det;
    let u3 = (-w2 * m1 + w1 * m2) / det;
    let u = [1.0, u2, u3];
    // Largest s with |k + s u_i| <= a for all i (s may have either sign).
    let sign = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
    let s_max = u
        .iter()
        .map(|&ui| {
            let d = sign * ui;
            if d > 0.0 {
                (a - k) / d
            } else if d < 0.0 {
                (-a - k) / d
            } else {
                f64::INFINITY
            }
        })
        .fold(f64::INFINITY, f64::min)
        .max(0.0);
    let s = sign * if bang { s_max } else { rng.gen::<f64>() * s_max };
    u.map(|ui| (k + s * ui).clamp(-a, a))
}

/// A random trajectory through the plan's knots with `|qdd_j| <= accel_bound_j`.
fn random_through_knots(rng: &mut impl Rng, plan: &HeadPlan, bang_prob: f64) -> Vec<(Vec<f64>, f64)> {
    let n = plan.accel_bound().len();
    let dt = plan.dt();
    let mut segs = Vec::new();
    for i in 0..plan.n_steps() {
        let alpha = rng.gen_range(0.05..0.6);
        let beta = rng.gen_range(alpha + 0.05..0.95);
        let bang = rng.gen_bool(bang_prob);
        let mut pieces = vec![[0.0; 3]; n];
        for (j, pc) in pieces.iter_mut().enumerate() {
            let k = (plan.qd()[i + 1][j] - plan.qd()[i][j]) / dt;
            *pc = perturbed_pieces(rng, k, plan.accel_bound()[j], alpha, beta, bang);
        }
        for (p, dur) in [(0, alpha), (1, beta - alpha), (2, 1.0 - beta)] {
            segs.push(((0..n).map(|j| pieces[j][p]).collect(), dur * dt));
        }
    }
    segs
}

fn audit_traj(plan: &HeadPlan, segs: &[(Vec<f64>, f64)]) -> Trajectory {
    Trajectory {
        q0: std::array::from_fn(|j| plan.q()[0][j]),
        qd0: std::array::from_fn(|j| plan.qd()[0][j]),
        segments: segs.iter().map(|(a, d)| (std::array::from_fn(|j| a[j]), *d)).collect(),
    }
}

fn panda_scene(obstacles: &[Obb]) -> Scene {
    Scene {
        robot: panda(),
        base: Pose::identity(),
        obstacles: obstacles.iter().map(to_box).collect(),
    }
}

#[test]
fn family_members_meet_their_knots_and_end_at_rest() {
    let fam = ArmFamily::new(0.05, 16, 6, vec![10.0; 3]).unwrap();
    let q0 = [0.1, -0.4, 1.0];
    let qd0 = [0.8, -1.2, 0.0];
    let k = [-3.0, 2.5, 1.0];
    let plan = fam.plan(&q0, &qd0, &k).unwrap();
    assert_eq!(plan.q().len(), 23);
    assert_eq!(plan.q()[0], q0.to_vec());
    assert_eq!(plan.qd()[22], vec![0.0; 3]);
    for j in 0..3 {
        // Constant acceleration per knot interval: each step's end is the closed form.
        for i in 0..22 {
            let acc = (plan.qd()[i + 1][j] - plan.qd()[i][j]) / 0.05;
            let q1 = plan.q()[i][j] + plan.qd()[i][j] * 0.05 + 0.5 * acc * 0.05 * 0.05;
            assert!((q1 - plan.q()[i + 1][j]).abs() < 1e-12, "joint {j} step {i}");
            assert!(acc.abs() <= 10.0 + 1e-9, "joint {j} step {i}: {acc}");
        }
    }
    // Braking-only stops at t_p.
    let kb = fam.braking_k(&qd0);
    let p = fam.plan(&q0, &qd0, &kb).unwrap();
    assert!(p.qd()[16].iter().all(|v| v.abs() < 1e-12), "{:?}", p.qd()[16]);
    // The fastest stop: 1.2 rad/s at 10 rad/s^2 takes 0.12 s, so 3 steps; knots consistent.
    let (stop, acc) = fam.fastest_stop(&q0, &qd0).unwrap();
    assert_eq!(stop.q().len(), 4);
    assert_eq!(stop.qd()[3], vec![0.0; 3]);
    assert!(acc.iter().all(|a| a.abs() <= 10.0));
    for j in 0..3 {
        assert!((stop.q()[3][j] - (q0[j] + 0.5 * qd0[j] * 0.15)).abs() < 1e-12);
    }
    // Speeds far past any limit: the stop is refused, not allocated (1e300 rad/s would need
    // about 1e300 knots), and members whose knots overflow are errors, not plans.
    let e = fam.fastest_stop(&q0, &[1e300, 0.0, 0.0]).unwrap_err();
    assert!(e.to_string().starts_with("qd:"), "{e}");
    assert!(fam.plan(&[f64::MAX, 0.0, 0.0], &[1e300, 0.0, 0.0], &[0.0; 3]).is_err());
}

#[test]
fn limit_box_keeps_dense_samples_within_limits() {
    let m = panda();
    let fam = ArmFamily::for_robot(&m, 0.05, 16, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut checked = 0;
    for _ in 0..300 {
        let q0: Vec<f64> = (0..7)
            .map(|j| rng.gen_range(m.limits.q_min[j] + 0.1..m.limits.q_max[j] - 0.1))
            .collect();
        let qd0: Vec<f64> = (0..7)
            .map(|j| rng.gen_range(-1.5..1.5) * m.limits.qd_max[j] / 2.175)
            .collect();
        let Some(b) = fam.limit_box(&q0, &qd0, &m.limits) else {
            continue;
        };
        checked += 1;
        for j in 0..7 {
            assert!(b[j].0 <= b[j].1);
            for k in [b[j].0, b[j].1, 0.5 * (b[j].0 + b[j].1)] {
                for s in 0..=400 {
                    let t = fam.t_f() * s as f64 / 400.0;
                    let q = fam.position(q0[j], qd0[j], k, t);
                    let v = fam.velocity(qd0[j], k, t);
                    assert!(
                        q >= m.limits.q_min[j] && q <= m.limits.q_max[j],
                        "joint {j} k {k} t {t}: {q}"
                    );
                    assert!(v.abs() <= m.limits.qd_max[j].max(qd0[j].abs()) + 1e-12);
                }
            }
        }
    }
    assert!(checked > 150, "{checked}");
}

/// The sliceable sets contain the link boxes of sampled members at sampled times.
#[test]
fn sliced_reachable_sets_contain_the_links() {
    let m = panda();
    let fam = ArmFamily::for_robot(&m, 0.05, 16, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..12 {
        let q0: Vec<f64> = (0..7)
            .map(|j| rng.gen_range(m.limits.q_min[j] + 0.3..m.limits.q_max[j] - 0.3))
            .collect();
        let qd0: Vec<f64> = (0..7).map(|_| rng.gen_range(-0.8..0.8)).collect();
        let kbox = KBox {
            center: (0..7).map(|_| rng.gen_range(-2.0..2.0)).collect(),
            radius: (0..7).map(|_| rng.gen_range(0.0..0.8)).collect(),
        };
        let reach = reachable_sets(&m, &Pose::identity(), &fam, &q0, &qd0, &kbox, &ReachConfig::default());
        for _ in 0..20 {
            let kappa: Vec<f64> = (0..7).map(|_| rng.gen_range(-1.0f64..=1.0).clamp(-1.0, 1.0)).collect();
            let k = kbox.k_of(&kappa);
            let w = rng.gen_range(0..fam.n_knots() - 1);
            let t = (w as f64 + rng.gen::<f64>()) * fam.dt;
            let q: Vec<f64> = (0..7).map(|j| fam.position(q0[j], qd0[j], k[j], t)).collect();
            let poses = link_poses(&m, &Pose::identity(), &q);
            // Sets come per volume, a link's volumes in order.
            let (mut last, mut vk) = (usize::MAX, 0);
            for lr in reach.iter().filter(|r| r.window == w) {
                vk = if lr.link == last { vk + 1 } else { 0 };
                last = lr.link;
                let vol = &m.links[lr.link].volumes[vk];
                let z = Zonotope::new(lr.slice_center(&kappa), lr.nonslice.clone());
                for _ in 0..4 {
                    let u = Vector3::from_fn(|i, _| rng.gen_range(-1.0..=1.0) * vol.half_extents()[i]);
                    let p = poses[lr.link].apply(&(vol.center() + vol.rotation() * u));
                    assert!(z.may_contain_point(&p), "link {} window {w}", m.links[lr.link].name);
                }
            }
        }
    }
}

/// The jacobian of the slice centre matches finite differences.
#[test]
fn slice_center_jacobian_matches_finite_differences() {
    let m = panda();
    let fam = ArmFamily::for_robot(&m, 0.05, 16, None).unwrap();
    let q0 = [0.2, -0.3, 0.1, -2.0, 0.3, 1.8, 0.5];
    let qd0 = [0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.0];
    let kbox = KBox {
        center: vec![0.5; 7],
        radius: vec![0.6; 7],
    };
    let reach = reachable_sets(&m, &Pose::identity(), &fam, &q0, &qd0, &kbox, &ReachConfig::default());
    let kappa = [0.3, -0.5, 0.2, 0.7, -0.1, 0.4, -0.6];
    let lr = reach.iter().rev().find(|r| !r.sliceable.is_empty()).unwrap();
    let mut jac = vec![Vector3::zeros(); 7];
    let x = lr.slice_center_jacobian(&kappa, &mut jac);
    assert!((x - lr.slice_center(&kappa)).norm() < 1e-12);
    for j in 0..7 {
        let mut kp = kappa;
        kp[j] += 1e-6;
        let fd = (lr.slice_center(&kp) - x) / 1e-6;
        assert!((fd - jac[j]).norm() < 1e-4, "joint {j}: {fd} vs {}", jac[j]);
    }
}

/// A random Panda state, K box and boxes near the arm's links (some overlapping them).
fn random_near_problem(rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>, KBox, Vec<OrientedBox>) {
    let m = panda();
    let q0: Vec<f64> = (0..7)
        .map(|j| rng.gen_range(m.limits.q_min[j] + 0.3..m.limits.q_max[j] - 0.3))
        .collect();
    let qd0: Vec<f64> = (0..7).map(|_| rng.gen_range(-0.8..0.8)).collect();
    let kbox = KBox {
        center: (0..7).map(|_| rng.gen_range(-2.0..2.0)).collect(),
        radius: (0..7).map(|_| rng.gen_range(0.0..0.5)).collect(),
    };
    let poses = link_poses(&m, &Pose::identity(), &q0);
    let obstacles = (0..6)
        .map(|_| {
            let li = rng.gen_range(1..m.links.len());
            let c = poses[li].apply(&Vector3::from_fn(|_, _| rng.gen_range(-0.3..0.3)));
            let h = Vector3::from_fn(|_, _| rng.gen_range(0.02..0.12));
            OrientedBox::from_quaternion(c, h, [1.0, rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), 0.3]).unwrap()
        })
        .collect();
    (q0, qd0, kbox, obstacles)
}

fn point_in(p: &Vector3<f64>, b: &OrientedBox) -> bool {
    let l = b.rotation().transpose() * (p - b.center());
    (0..3).all(|k| l[k].abs() <= b.half_extents()[k])
}

/// The joint intervals the planner's cull takes, `theta +- (g + e)`, hold every angle of every
/// member of `K` over the window; and a (window, link, obstacle) left out by
/// `reachable_sets_near` is one no sampled member's link reaches (the grown obstacle), while
/// the sets it keeps are those of `reachable_sets`.
#[test]
fn near_sets_drop_only_pairs_no_member_reaches() {
    let m = panda();
    let fam = ArmFamily::for_robot(&m, 0.05, 16, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let cull = Cull::new(&m, &Pose::identity());
    let margin = 0.005;
    let (mut dropped_checked, mut kept) = (0, 0);
    for _ in 0..10 {
        let (q0, qd0, kbox, obstacles) = random_near_problem(&mut rng);
        let inflated = inflated_obstacles(&obstacles, margin);
        let cfg = ReachConfig::default();
        let all = reachable_sets(&m, &Pose::identity(), &fam, &q0, &qd0, &kbox, &cfg);
        let near = reachable_sets_near(&m, &Pose::identity(), &fam, &q0, &qd0, &kbox, &cfg, &cull, &inflated);
        for lr in &near {
            let same = all.iter().find(|a| (a.window, a.link) == (lr.window, lr.link)).unwrap();
            assert_eq!(
                (same.center, &same.sliceable, &same.nonslice),
                (lr.center, &lr.sliceable, &lr.nonslice)
            );
            kept += 1;
        }
        for _ in 0..200 {
            let kappa: Vec<f64> = (0..7).map(|_| rng.gen_range(-1.0f64..=1.0)).collect();
            let k = kbox.k_of(&kappa);
            let w = rng.gen_range(0..fam.n_knots() - 1);
            let (t0, t1) = (w as f64 * fam.dt, (w + 1) as f64 * fam.dt);
            let t = rng.gen_range(t0..=t1);
            let q: Vec<f64> = (0..7).map(|j| fam.position(q0[j], qd0[j], k[j], t)).collect();
            for j in 0..7 {
                let jw = joint_window(&fam, q0[j], qd0[j], kbox.center[j], kbox.radius[j], t0, t1);
                assert!((q[j] - jw.theta).abs() <= jw.g + jw.e, "joint {j} window {w}");
            }
            let poses = link_poses(&m, &Pose::identity(), &q);
            for (li, link) in m.links.iter().enumerate() {
                for vol in &link.volumes {
                    let u = Vector3::from_fn(|i, _| rng.gen_range(-1.0..=1.0) * vol.half_extents()[i]);
                    let p = poses[li].apply(&(vol.center() + vol.rotation() * u));
                    for (oi, o) in inflated.iter().enumerate() {
                        let listed = near
                            .iter()
                            .any(|r| r.window == w && r.link == li && r.near.as_ref().unwrap().contains(&oi));
                        if !listed {
                            dropped_checked += 1;
                            assert!(
                                !point_in(&p, o),
                                "window {w} link {li} obstacle {oi} dropped but reached"
                            );
                        }
                    }
                }
            }
        }
    }
    assert!(
        kept > 0 && dropped_checked > 0,
        "{kept} kept, {dropped_checked} dropped checks"
    );
}

/// A constraint said to be violated for every kappa is violated at every sampled kappa, and
/// the solver's cached evaluator gives the values and `J^T d` of the plain dense ones.
#[test]
fn infeasibility_test_and_cached_evaluator_agree_with_samples() {
    let m = panda();
    let fam = ArmFamily::for_robot(&m, 0.05, 16, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let margin = 0.005;
    let (mut everywhere, mut total) = (0, 0);
    for _ in 0..10 {
        let (q0, qd0, kbox, obstacles) = random_near_problem(&mut rng);
        let reach = reachable_sets(&m, &Pose::identity(), &fam, &q0, &qd0, &kbox, &ReachConfig::default());
        let cons = collision_constraints(&reach, &obstacles, margin);
        let inflated = inflated_obstacles(&obstacles, margin);
        let mut incremental = Vec::new();
        assert!(constraints_from(
            &reach,
            0,
            &obstacles,
            &inflated,
            margin,
            false,
            &mut incremental
        ));
        assert_eq!(incremental.len(), cons.len());
        for c in &cons {
            total += 1;
            if !c.violated_everywhere(&reach[c.reach]) {
                continue;
            }
            everywhere += 1;
            for _ in 0..50 {
                let kappa: Vec<f64> = (0..7).map(|_| rng.gen_range(-1.0f64..=1.0)).collect();
                let x = reach[c.reach].slice_center(&kappa);
                assert!(c.value(&x) > 0.0);
            }
        }
        if cons.is_empty() {
            continue;
        }
        let n = 7;
        let nlp = Nlp {
            obj_a: vec![0.0; n],
            obj_b: vec![1.0; n],
            target: vec![0.0; n],
            weights: vec![1.0; n],
            lo: vec![-1.0; n],
            hi: vec![1.0; n],
            reach: &reach,
            cons: &cons,
        };
        let ev = Evaluator::new(&nlp);
        for _ in 0..5 {
            let u: Vec<f64> = (0..n).map(|_| rng.gen_range(-1.0f64..=1.0)).collect();
            let d: Vec<f64> = (0..cons.len())
                .map(|_| {
                    if rng.gen_bool(0.5) {
                        0.0
                    } else {
                        rng.gen_range(-2.0..2.0)
                    }
                })
                .collect();
            let (mut v1, mut v2) = (vec![0.0; cons.len()], vec![0.0; cons.len()]);
            let mut jac = vec![0.0; cons.len() * n];
            nlp.constraints(&u, &mut v1, Some(&mut jac));
            ev.values(&u, &mut v2);
            for i in 0..cons.len() {
                assert!(
                    (v1[i] - v2[i]).abs() <= 1e-12 * (1.0 + v1[i].abs()),
                    "{} vs {}",
                    v1[i],
                    v2[i]
                );
            }
            let mut res = vec![0.0; n];
            ev.jac_tr(&u, &d, &mut res);
            for k in 0..n {
                let dense: f64 = (0..cons.len()).map(|i| jac[i * n + k] * d[i]).sum();
                assert!(
                    (dense - res[k]).abs() <= 1e-9 * (1.0 + dense.abs()),
                    "{dense} vs {}",
                    res[k]
                );
            }
        }
    }
    assert!(
        everywhere > 0 && everywhere < total,
        "{everywhere} of {total} violated everywhere"
    );
}

struct PandaStats {
    plans: usize,
    nlp: usize,
    unsafe_found: usize,
    audited: usize,
    braking_certified_but_none: usize,
}

/// Every returned plan, Panda: random states moving among random boxes near the arm
/// (rail-audit's campaign), reference = where the campaign's trajectory goes.
#[test]
fn every_panda_plan_passes_the_audit() {
    let mut cfg = CampaignConfig {
        n_obstacles: 6,
        speed_scale: 0.5,
        accel_fraction: 0.5,
        ..Default::default()
    };
    cfg.n_steps = 16;
    let limits = panda_limits();
    let mut stats = PandaStats {
        plans: 0,
        nlp: 0,
        unsafe_found: 0,
        audited: 0,
        braking_certified_but_none: 0,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    for case in 0..150u64 {
        let mut c = make_case(91, case, &cfg);
        let i = (case % 4) as usize;
        // Keep the boxes clear of the start configuration (by 2 cm): a state already in
        // contact has no plan, and says nothing about the planner.
        let start_links = panda_link_obbs(&c.q[i], [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
        c.obstacles.retain(|o| {
            let grown = Obb {
                half: o.half.map(|h| h + 0.02),
                ..*o
            };
            start_links.iter().all(|l| !obb_overlap(l, &grown))
        });
        let scene = panda_scene(&c.obstacles);
        let mut planner = ArmPlanner::new(scene, ArmPlannerConfig::default()).unwrap();
        let (q0, qd0) = (c.q[i].to_vec(), c.qd[i].to_vec());
        // Reference: the campaign's own motion continued, or a far configuration.
        let target = if case % 3 == 0 {
            ArmTarget::Goal(c.q[16].iter().map(|x| x + 0.6).collect())
        } else if case % 3 == 1 {
            ArmTarget::Reference(c.q[16].to_vec())
        } else {
            ArmTarget::Stop
        };
        let out = planner.plan(&q0, &qd0, &target).unwrap();
        if out.braking_certified && out.backup.is_none() {
            stats.braking_certified_but_none += 1;
        }
        let Some(b) = out.backup else { continue };
        stats.plans += 1;
        stats.nlp += usize::from(!b.braking);
        assert_eq!(b.plan.q()[0], q0);
        assert!(b.plan.qd().last().unwrap().iter().all(|v| *v == 0.0));
        for r in 0..4 {
            let segs = random_through_knots(&mut rng, &b.plan, if r == 0 { 1.0 } else { 0.3 });
            let traj = audit_traj(&b.plan, &segs);
            let v = audit(&traj, &c.obstacles, [0.0; 3], [1.0, 0.0, 0.0, 0.0], &limits, 3000.0);
            stats.audited += 1;
            if !v.safe() {
                stats.unsafe_found += 1;
                eprintln!("case {case}: certified plan unsafe under the audit: {v:?}");
            }
        }
    }
    eprintln!(
        "panda: {} plans ({} from the NLP), {} audited trajectories, {} unsafe",
        stats.plans, stats.nlp, stats.audited, stats.unsafe_found
    );
    assert_eq!(stats.unsafe_found, 0);
    assert_eq!(stats.braking_certified_but_none, 0);
    assert!(stats.plans >= 50, "{} plans", stats.plans);
    assert!(stats.nlp >= 8, "only {} NLP plans certified", stats.nlp);
}

const THREE_LINK: &str = r#"<robot name="three">
  <link name="base"/>
  <link name="turret"><collision><origin xyz="0 0 0.1"/><geometry><box size="0.12 0.12 0.2"/></geometry></collision></link>
  <link name="upper"><collision><origin xyz="0 0 0.2"/><geometry><box size="0.08 0.08 0.4"/></geometry></collision></link>
  <link name="fore"><collision><origin xyz="0 0 0.15"/><geometry><box size="0.06 0.06 0.3"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="turret"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="2"/></joint>
  <joint name="j2" type="revolute"><parent link="turret"/><child link="upper"/><origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="2"/></joint>
  <joint name="j3" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0 0 0.4"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" velocity="2.5"/></joint>
</robot>"#;

fn rz(a: f64) -> [[f64; 3]; 3] {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}
fn ry(a: f64) -> [[f64; 3]; 3] {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}
fn mm(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}
fn mv(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| (0..3).map(|k| a[i][k] * v[k]).sum())
}
fn plus(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| a[i] + b[i])
}

/// The three-link arm's boxes by hand (independent of rail-robot's URDF reader and FK).
fn three_link_boxes(q: &[f64]) -> [Obb; 3] {
    let r1 = rz(q[0]);
    let r2 = mm(&r1, &ry(q[1]));
    let r3 = mm(&r2, &ry(q[2]));
    let p2 = [0.0, 0.0, 0.2];
    let p3 = plus(p2, mv(&r2, [0.0, 0.0, 0.4]));
    let axes = |r: &[[f64; 3]; 3]| std::array::from_fn(|k| [r[0][k], r[1][k], r[2][k]]);
    [
        Obb {
            center: mv(&r1, [0.0, 0.0, 0.1]),
            axes: axes(&r1),
            half: [0.06, 0.06, 0.1],
        },
        Obb {
            center: plus(p2, mv(&r2, [0.0, 0.0, 0.2])),
            axes: axes(&r2),
            half: [0.04, 0.04, 0.2],
        },
        Obb {
            center: plus(p3, mv(&r3, [0.0, 0.0, 0.15])),
            axes: axes(&r3),
            half: [0.03, 0.03, 0.15],
        },
    ]
}

fn three_link() -> RobotModel {
    rail_robot::urdf::parse_urdf(THREE_LINK, std::path::Path::new("three.urdf")).unwrap()
}

/// Every returned plan, URDF arm: the same dense check with a hand-written kinematics.
#[test]
fn every_urdf_arm_plan_passes_the_dense_check() {
    let m = three_link();
    // The hand-written kinematics agrees with rail-robot's (checked once, so the dense check
    // below is about the same arm).
    let qt = [0.4, -0.7, 1.1];
    let poses = link_poses(&m, &Pose::identity(), &qt);
    let hand = three_link_boxes(&qt);
    for (li, hb) in (1..4).zip(&hand) {
        let c = poses[li].apply(m.links[li].volumes[0].center());
        assert!((c - Vector3::from(hb.center)).norm() < 1e-12, "link {li}");
    }
    let accel = vec![6.0, 6.0, 8.0];
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let (mut plans, mut nlp, mut audited) = (0, 0, 0);
    for case in 0..150 {
        let q0: Vec<f64> = vec![
            rng.gen_range(-2.5..2.5),
            rng.gen_range(-1.5..1.5),
            rng.gen_range(-2.0..2.0),
        ];
        let qd0: Vec<f64> = (0..3).map(|_| rng.gen_range(-1.2..1.2)).collect();
        // Boxes around the arm's reach, some close to its current links.
        let near = three_link_boxes(&q0);
        let obstacles: Vec<Obb> = (0..4)
            .map(|i| {
                let anchor = near[rng.gen_range(0..3)].center;
                let off: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-0.3..0.3));
                let a = rng.gen_range(-1.0..1.0);
                let r = rz(a);
                Obb {
                    center: plus(anchor, off),
                    axes: std::array::from_fn(|k| [r[0][k], r[1][k], r[2][k]]),
                    half: std::array::from_fn(|_| rng.gen_range(0.02..0.08) + 0.0 * i as f64),
                }
            })
            .collect();
        let scene = Scene {
            robot: m.clone(),
            base: Pose::identity(),
            obstacles: obstacles.iter().map(to_box).collect(),
        };
        let cfg = ArmPlannerConfig {
            accel_bound: Some(accel.clone()),
            ..Default::default()
        };
        let mut planner = ArmPlanner::new(scene, cfg).unwrap();
        let goal: Vec<f64> = q0.iter().map(|x| x + rng.gen_range(-1.0..1.0)).collect();
        let target = if case % 2 == 0 {
            ArmTarget::Goal(goal)
        } else {
            ArmTarget::Stop
        };
        let out = planner.plan(&q0, &qd0, &target).unwrap();
        let Some(b) = out.backup else { continue };
        plans += 1;
        nlp += usize::from(!b.braking);
        for r in 0..4 {
            let segs = random_through_knots(&mut rng, &b.plan, if r == 0 { 1.0 } else { 0.3 });
            // Dense samples (3000 per second) of the exact piecewise-quadratic motion.
            let (mut q, mut v) = (b.plan.q()[0].clone(), b.plan.qd()[0].clone());
            for (acc, dur) in &segs {
                let n_s = ((dur * 3000.0).ceil() as usize).max(1);
                for s in 0..=n_s {
                    let tau = dur * s as f64 / n_s as f64;
                    let qs: Vec<f64> = (0..3).map(|j| q[j] + v[j] * tau + 0.5 * acc[j] * tau * tau).collect();
                    let vs: Vec<f64> = (0..3).map(|j| v[j] + acc[j] * tau).collect();
                    for j in 0..3 {
                        assert!(
                            qs[j] >= m.limits.q_min[j] && qs[j] <= m.limits.q_max[j],
                            "case {case} joint {j} position"
                        );
                        assert!(vs[j].abs() <= m.limits.qd_max[j], "case {case} joint {j} velocity");
                    }
                    for lb in three_link_boxes(&qs) {
                        for ob in &obstacles {
                            assert!(!obb_overlap(&lb, ob), "case {case}: certified plan collides");
                        }
                    }
                }
                for j in 0..3 {
                    q[j] += v[j] * dur + 0.5 * acc[j] * dur * dur;
                    v[j] += acc[j] * dur;
                }
            }
            audited += 1;
        }
    }
    eprintln!("three-link URDF arm: {plans} plans ({nlp} from the NLP), {audited} trajectories, 0 unsafe");
    assert!(plans >= 60, "{plans}");
    assert!(nlp >= 10, "{nlp}");
}

#[test]
fn same_input_same_plan_and_collision_states_are_refused() {
    let c = make_case(
        3,
        1,
        &CampaignConfig {
            n_obstacles: 8,
            ..Default::default()
        },
    );
    let cfg = ArmPlannerConfig {
        warm_start: false,
        ..Default::default()
    };
    let scene = panda_scene(&c.obstacles);
    let target = ArmTarget::Reference(c.q[16].to_vec());
    let mut a = ArmPlanner::new(scene.clone(), cfg.clone()).unwrap();
    let mut b = ArmPlanner::new(scene, cfg.clone()).unwrap();
    let pa = a.plan(&c.q[0], &c.qd[0], &target).unwrap();
    let pb = b.plan(&c.q[0], &c.qd[0], &target).unwrap();
    assert_eq!(pa.backup, pb.backup);
    // A box around the hand at the start: nothing can be certified.
    let m = panda();
    let poses = link_poses(&m, &Pose::identity(), &c.q[0]);
    let hand = m.link_index("hand").unwrap();
    let blocked = Scene {
        robot: m,
        base: Pose::identity(),
        obstacles: vec![OrientedBox::axis_aligned(*poses[hand].translation(), Vector3::repeat(0.05)).unwrap()],
    };
    let mut p = ArmPlanner::new(blocked, cfg).unwrap();
    let out = p.plan(&c.q[0], &c.qd[0], &target).unwrap();
    assert!(out.backup.is_none() && !out.braking_certified);
    // Bad input names the field.
    let e = p.plan(&c.q[0][..3], &c.qd[0], &target).unwrap_err();
    assert_eq!(e.field, "q");
    let mut bad = c.qd[0].to_vec();
    bad[2] = f64::NAN;
    let e = p.plan(&c.q[0], &bad, &target).unwrap_err();
    assert_eq!(e.field, "qd[2]");
}
