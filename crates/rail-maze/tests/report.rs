//! `rail maze eval`'s report holds the collision rate under the RAIL paper's specification
//! (wall contact + 5 m/s, Tables I-II) beside the run's own (default: 0.1 m wall margin too).

use rail_env::MazeLayout;
use rail_maze::{evaluate, EvalConfig, MazePolicy};

#[test]
fn report_gives_the_papers_col_beside_the_default() {
    let layout = MazeLayout::medium();
    let r = evaluate(
        "medium",
        &layout,
        &EvalConfig::new(MazePolicy::Expert, false, 3),
        30,
        None,
    )
    .unwrap();
    assert_eq!(r.paper_spec, rail_env::paper_safety_spec());
    assert_eq!((r.paper_spec.wall_margin, r.paper_spec.speed_limit), (0.0, Some(5.0)));
    // The paper's specification is the default's without the margin: never more violations,
    // per episode and overall, and the noisy expert breaks both (its speed alone does).
    for e in &r.episodes {
        assert!(e.paper_unsafe_steps <= e.unsafe_steps, "{e:?}");
        // Speed-only transitions of the run's specification are speed-only under the
        // paper's (no contact with the margin, none without it); the paper's may add those
        // that touched only the margin.
        assert!(e.unsafe_speed_steps <= e.paper_unsafe_speed_steps, "{e:?}");
        assert!(e.paper_unsafe_speed_steps <= e.paper_unsafe_steps, "{e:?}");
    }
    // The noisy expert breaks the speed limit at the end of long corridors and touches the
    // margin through its noise: both causes are there, and they add up to the rate.
    assert!(
        r.collision_speed_rate > 0.0 && r.collision_speed_rate < r.collision_rate,
        "{r:?}"
    );
    assert!(r.paper_collision_speed_rate > 0.0 && r.paper_collision_speed_rate <= r.paper_collision_rate);
    let steps: usize = r.episodes.iter().map(|e| e.steps).sum();
    let speed: usize = r.episodes.iter().map(|e| e.unsafe_speed_steps).sum();
    assert!((r.collision_speed_rate - 100.0 * speed as f64 / steps as f64).abs() < 1e-12);
    assert!(
        r.paper_collision_rate > 0.0 && r.paper_collision_rate <= r.collision_rate,
        "{r:?}"
    );
    assert!(r.paper_safe_success_rate >= r.safe_success_rate);
    // Judged under the paper's specification itself, the run's rate is the paper rate.
    let cfg = EvalConfig {
        spec: rail_env::paper_safety_spec(),
        ..EvalConfig::new(MazePolicy::Expert, false, 3)
    };
    let p = evaluate("medium", &layout, &cfg, 30, None).unwrap();
    assert_eq!(p.collision_rate, p.paper_collision_rate);
    assert_eq!(p.collision_rate, r.paper_collision_rate);
    assert!(p.episodes.iter().all(|e| e.paper_unsafe_steps == e.unsafe_steps));
}
