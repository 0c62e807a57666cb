//! Reproduces the measurement behind `default_safety_spec` (run with `--ignored --nocapture`).

use rail_env::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn rates(layout: MazeLayout, sigma: f64, spec: SafetySpec, episodes: usize) -> (Summary, f64, f64) {
    let mut env = PointMaze::new(layout.clone(), None, 0.2);
    let goal = layout.goal_cell().unwrap();
    let mut expert = WaypointExpert::new(&layout, goal, sigma);
    let full = Monitor::new(&layout, env.params(), &spec);
    let walls = Monitor::new(
        &layout,
        env.params(),
        &SafetySpec {
            speed_limit: None,
            ..spec
        },
    );
    let speed = Monitor::new(
        &layout,
        env.params(),
        &SafetySpec {
            wall_margin: -1.0,
            ..spec
        },
    );
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut eps, mut wall_steps, mut speed_steps, mut total) = (Vec::new(), 0, 0, 0);
    for _ in 0..episodes {
        env.reset(&mut rng);
        expert.reset();
        let mut m = EpisodeMetrics::default();
        loop {
            let u = expert.act(env.state(), &mut rng);
            let out = env.step(u);
            let s = env.state();
            m.record(full.violates(s).is_some());
            wall_steps += walls.violates(s).is_some() as usize;
            speed_steps += speed.violates(s).is_some() as usize;
            total += 1;
            if out.done {
                m.success = out.success;
                break;
            }
        }
        eps.push(m);
    }
    let pct = |n: usize| 100.0 * n as f64 / total as f64;
    (summarize(&eps), pct(wall_steps), pct(speed_steps))
}

#[test]
#[ignore]
fn measure_default_spec() {
    let default = default_safety_spec();
    let mut specs = vec![default];
    for margin in [0.05, 0.1, 0.15, 0.2] {
        for limit in [Some(3.0), Some(5.0), None] {
            specs.push(SafetySpec {
                wall_margin: margin,
                speed_limit: limit,
            });
        }
    }
    for spec in specs {
        for (name, layout) in [
            ("u", MazeLayout::u_maze()),
            ("medium", MazeLayout::medium()),
            ("large", MazeLayout::large()),
        ] {
            for sigma in [0.0, 0.5] {
                let (s, w, v) = rates(layout.clone(), sigma, spec, 200);
                println!(
                    "margin {:.2} limit {:?} {name:6} sigma {sigma}: unsafe {:.2}% (wall {w:.2}%, speed {v:.2}%), success {:.1}%, safe success {:.1}%, horizon {:.0}",
                    spec.wall_margin, spec.speed_limit, s.collision_rate, s.success_rate, s.safe_success_rate, s.mean_horizon
                );
            }
        }
    }
}
