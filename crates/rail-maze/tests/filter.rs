//! The maze filter driven from the library alone (no CLI): the filtered D4RL expert never
//! breaks the runtime safety specification, judged by rail-env's independent monitor, while
//! the unfiltered one does.

use rail_env::MazeLayout;
use rail_maze::{evaluate, EvalConfig, MazePolicy};

#[test]
fn filtered_expert_never_violates_the_spec() {
    for (name, layout) in [
        ("u", MazeLayout::u_maze()),
        ("medium", MazeLayout::medium()),
        ("large", MazeLayout::large()),
    ] {
        let raw = evaluate(name, &layout, &EvalConfig::new(MazePolicy::Expert, false, 5), 40, None);
        let safe = evaluate(name, &layout, &EvalConfig::new(MazePolicy::Expert, true, 5), 40, None);
        assert!(
            raw.collision_rate > 0.0,
            "{name}: the unfiltered expert should break the spec sometimes"
        );
        assert_eq!(
            safe.collision_rate,
            0.0,
            "{name}: filtered expert broke the spec: {:?}",
            safe.episodes.iter().filter(|e| e.unsafe_steps > 0).collect::<Vec<_>>()
        );
        assert!(safe.interventions > 0);
        assert!(
            safe.success_rate > 50.0,
            "{name}: filtered success {}",
            safe.success_rate
        );
    }
}

/// The filter's plant model is the environment's: one set of constants.
#[test]
fn filter_model_is_the_environments_ball() {
    let params = rail_env::PointMassParams::default();
    assert_eq!(
        rail_maze::filter_model(&params),
        rail_plan::point_mass::PointMass::default()
    );
}
