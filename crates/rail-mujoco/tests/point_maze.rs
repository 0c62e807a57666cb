//! rail-env's walls against MuJoCo's (D4RL's point maze, `rail_mujoco::point_maze`): in free
//! space the exact step is MuJoCo's; with walls, the same controls give the same paths to
//! within the give of MuJoCo's soft contact.
#![cfg(feature = "mujoco")]

use rail_env::{dynamics, stop_at_walls, MazeLayout, PointMassParams};
use rail_mujoco::point_maze::PointMazeSim;
use rand::SeedableRng;

fn walls(layout: &MazeLayout) -> Vec<(i64, i64)> {
    (0..layout.rows() as i64)
        .flat_map(|i| (0..layout.cols() as i64).map(move |j| (i, j)))
        .filter(|&(i, j)| layout.is_wall(i, j))
        .collect()
}

#[test]
fn free_space_steps_are_mujoco_s() {
    let layout = MazeLayout::medium();
    let mut sim = PointMazeSim::new(&walls(&layout)).unwrap();
    let p = PointMassParams::default();
    // Cell (4, 5) is free with free neighbours; small pushes stay clear of every wall.
    let mut s = [4.0, 5.0, 0.05, -0.02];
    sim.set_state(s);
    let mut worst = 0.0f64;
    for k in 0..60 {
        let u = [0.05 * ((k as f64) * 0.3).sin(), -0.04 * ((k as f64) * 0.2).cos()];
        s = dynamics::step(&p, s, u);
        let m = sim.step(u);
        for i in 0..4 {
            worst = worst.max((s[i] - m[i]).abs());
        }
    }
    eprintln!("free space: worst |rail - MuJoCo| = {worst:e}");
    // rail's mass is 4.18879 kg, MuJoCo's the sphere's at density 1000 (4.18879020...).
    assert!(worst < 1e-7, "{worst}");
}

/// Pushed into a wall and along it: MuJoCo's ball comes to rest a few millimetres off the wall
/// (its contact margin and soft give), rail's on it; both slide along it the same way
/// (frictionless contact).
#[test]
fn resting_contact_slides_as_in_mujoco() {
    let layout = MazeLayout::medium();
    let mut sim = PointMazeSim::new(&walls(&layout)).unwrap();
    let p = PointMassParams::default();
    // From the free cell (1, 1) (walls at x = 0.5 and y = 0.5) and (2, 2) (wall (1, 3) at y = 2.5
    // is too far): push into each wall with a tangential part.
    for (start, u, normal_axis, surface) in [
        ([1.0, 1.0], [-1.0, 0.3], 0, 0.6),
        ([1.0, 1.2], [0.3, -1.0], 1, 0.6),
        ([6.0, 6.0], [1.0, -0.2], 0, 6.4),
        ([6.0, 6.0], [-0.1, 1.0], 1, 6.4),
    ] {
        let mut s = [start[0], start[1], 0.0, 0.0];
        sim.set_state(s);
        let (mut m, mut worst_tangential) = (s, 0.0f64);
        for _ in 0..30 {
            s = stop_at_walls(&layout, p.radius, dynamics::step(&p, s, u));
            m = sim.step(u);
            worst_tangential = worst_tangential.max((s[1 - normal_axis] - m[1 - normal_axis]).abs());
        }
        let off = (m[normal_axis] - surface).abs();
        eprintln!("push {u:?} from {start:?}: rail on the wall ({:.4}), MuJoCo {off:.4} m off it; tangential gap {worst_tangential:.1e}", s[normal_axis]);
        assert!((s[normal_axis] - surface).abs() < 1e-9);
        assert!(off < 0.005, "{off}");
        assert!(worst_tangential < 1e-6, "{worst_tangential}");
    }
}

/// Random pushes held for a quarter second, often into walls and corners: both models start
/// every half second from rail's state, and the paths are compared at the end of each.
#[test]
fn walls_stop_the_ball_as_mujoco_s_do() {
    use rand::Rng;
    let p = PointMassParams::default();
    let (mut gaps, mut contact_windows) = (Vec::new(), 0usize);
    for layout in [MazeLayout::u_maze(), MazeLayout::medium(), MazeLayout::large()] {
        let mut sim = PointMazeSim::new(&walls(&layout)).unwrap();
        let boxes = layout.wall_boxes(0.0);
        let touching = |s: [f64; 4]| {
            boxes
                .iter()
                .any(|b| b.sq_distance([s[0], s[1]]).sqrt() <= p.radius + 1e-9)
        };
        for seed in 0..4u64 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut s = rail_env::random_start(&layout, &mut rng);
            let mut u = [0.0, 0.0];
            for window in 0..40 {
                sim.set_state(s);
                let mut touched = false;
                for k in 0..50 {
                    if (window * 50 + k) % 25 == 0 {
                        u = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
                    }
                    s = stop_at_walls(&layout, p.radius, dynamics::step(&p, s, u));
                    sim.step(u);
                    touched |= touching(s);
                }
                let m = sim.state();
                if touched {
                    contact_windows += 1;
                    gaps.push((s[0] - m[0]).hypot(s[1] - m[1]));
                }
            }
        }
    }
    gaps.sort_by(f64::total_cmp);
    let q = |f: f64| gaps[((gaps.len() - 1) as f64 * f).round() as usize];
    eprintln!(
        "{contact_windows} half-second windows with wall contact: gap at the window's end median {:.4} m, p90 {:.4} m, p95 {:.4} m, max {:.4} m",
        q(0.5),
        q(0.9),
        q(0.95),
        q(1.0)
    );
    // Measured: 441 windows, median 6.6 mm, p90 0.10 m (a rebound or a corner caught on one
    // side and not on the other sends the paths apart).
    assert!(contact_windows > 200, "{contact_windows}");
    assert!(q(0.5) < 0.01, "median {}", q(0.5));
}

/// Where the two differ: at an impact MuJoCo's ball sinks in for one step (its contact is found
/// at the start of a step) and rebounds; rail's stops on the wall.
#[test]
fn impacts_rebound_in_mujoco_and_stop_in_rail() {
    let layout = MazeLayout::medium();
    let mut sim = PointMazeSim::new(&walls(&layout)).unwrap();
    let p = PointMassParams::default();
    for (v0, lo, hi) in [(3.0, 0.05, 0.3), (5.0, 0.1, 0.4)] {
        let mut s = [1.0, 1.0, -v0, 0.0];
        sim.set_state(s);
        let (mut deepest, mut rebound) = (0.0f64, 0.0f64);
        for _ in 0..30 {
            s = stop_at_walls(&layout, p.radius, dynamics::step(&p, s, [0.0, 0.0]));
            let m = sim.step([0.0, 0.0]);
            deepest = deepest.max(0.6 - m[0]);
            rebound = rebound.max(m[2]);
        }
        eprintln!(
            "impact at {v0} m/s: MuJoCo sinks in {deepest:.4} m and rebounds at {rebound:.3} m/s; rail stops at {:.4}",
            s[0]
        );
        assert_eq!((s[0], s[2]), (0.6, 0.0));
        assert!(deepest <= v0 * 0.01 + 1e-3, "{deepest}");
        assert!(rebound > lo * v0 && rebound < hi * v0, "{rebound}");
    }
}
