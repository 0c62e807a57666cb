//! The backup planner alone (`rail maze eval --policy backup`): it follows the map's shortest
//! path to the goal and never breaks the runtime specification (issue 14, point 5: before, it
//! stalled where its guide's waypoint lay within its stopping distance, 17.7 % / 8.0 % success
//! on medium / large).

use rail_env::MazeLayout;
use rail_maze::{evaluate, EvalConfig, MazePolicy};

#[test]
fn backup_alone_reaches_the_goal_without_a_violation() {
    for (name, layout) in [("medium", MazeLayout::medium()), ("large", MazeLayout::large())] {
        for spec in [rail_env::default_safety_spec(), rail_env::paper_safety_spec()] {
            let cfg = EvalConfig {
                spec,
                ..EvalConfig::new(MazePolicy::Backup, false, 9)
            };
            let r = evaluate(name, &layout, &cfg, 30, None).unwrap();
            assert_eq!(r.collision_rate, 0.0, "{name} {spec:?}: {:?}", r.episodes);
            assert!(r.success_rate >= 90.0, "{name} {spec:?}: success {}", r.success_rate);
            // It ends episodes well inside the step limit: it does not stall.
            assert!(
                r.mean_horizon < 0.6 * layout.default_max_steps() as f64,
                "{name}: {}",
                r.mean_horizon
            );
        }
    }
}
