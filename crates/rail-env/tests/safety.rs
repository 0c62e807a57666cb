use proptest::prelude::*;
use rail_env::*;

/// The next float above `x` (for "just outside" contacts).
fn up(x: f64) -> f64 {
    f64::from_bits(x.to_bits() + 1)
}

#[test]
fn touching_a_wall_face_is_contact() {
    // Exactly representable numbers: radius 1/8, margin 1/4, so wall cell (0, 1) spans
    // x <= 0.75 and a ball centred at x = 0.875 touches it exactly.
    let params = PointMassParams {
        radius: 0.125,
        ..PointMassParams::default()
    };
    let spec = SafetySpec {
        wall_margin: 0.25,
        speed_limit: None,
    };
    let m = Monitor::new(&MazeLayout::u_maze(), &params, &spec);
    assert!(m.in_collision([0.875, 1.0]));
    assert!(!m.in_collision([up(0.875), 1.0]));
    assert!(!m.in_collision([1.0, 1.0]), "the cell centre is clear");
}

#[test]
fn corner_contact_is_judged_by_the_exact_circle() {
    // Wall cell (2, 2) of the U maze inflated by 5 cm has its corner at (1.45, 2.55); the
    // free cells (1, 2), (1, 3), (2, 3) lie around it. Approach along the diagonal.
    let spec = default_safety_spec();
    let m = Monitor::new(&MazeLayout::u_maze(), &PointMassParams::default(), &spec);
    let corner = [2.0 - 0.5 - spec.wall_margin, 2.0 + 0.5 + spec.wall_margin];
    let at = |d: f64| [corner[0] - d / 2f64.sqrt(), corner[1] + d / 2f64.sqrt()];
    assert!(!m.in_collision(at(0.1 * (1.0 + 1e-9))));
    assert!(m.in_collision(at(0.1 * (1.0 - 1e-9))));
    // Along the diagonal the box faces are farther than the corner: a square test would
    // report contact here, the circle does not.
    assert!(!m.in_collision(at(0.12)));
}

#[test]
fn inside_walls_and_outside_the_grid_are_contact() {
    let m = Monitor::new(
        &MazeLayout::u_maze(),
        &PointMassParams::default(),
        &default_safety_spec(),
    );
    assert!(m.in_collision([2.0, 1.0]), "centre of wall cell (2, 1)");
    assert!(
        m.in_collision([-3.0, -3.0]) && m.in_collision([10.0, 2.0]),
        "outside the grid"
    );
    assert!(m.in_collision([f64::NAN, 1.0]));
    assert!(!m.in_collision([1.0, 1.0]) && !m.in_collision([3.0, 2.0]));
    assert_eq!(m.violates([2.0, 1.0, 0.0, 0.0]), Some(Violation::Wall));
}

#[test]
fn speed_limit() {
    let spec = SafetySpec {
        wall_margin: 0.0,
        speed_limit: Some(5.0),
    };
    let m = Monitor::new(&MazeLayout::u_maze(), &PointMassParams::default(), &spec);
    assert_eq!(
        m.violates([1.0, 1.0, 3.0, 4.0]),
        None,
        "exactly at the limit is allowed"
    );
    assert_eq!(m.violates([1.0, 1.0, 3.0, up(4.0)]), Some(Violation::Speed));
    assert_eq!(m.violates([1.0, 1.0, f64::NAN, 0.0]), Some(Violation::Speed));
    assert_eq!(
        m.violates([2.0, 2.0, 9.0, 9.0]),
        Some(Violation::Wall),
        "walls are reported first"
    );
    let free = Monitor::new(
        &MazeLayout::u_maze(),
        &PointMassParams::default(),
        &SafetySpec {
            speed_limit: None,
            ..spec
        },
    );
    assert_eq!(free.violates([1.0, 1.0, 30.0, 40.0]), None);
}

proptest! {
    /// Inside the grid the monitor agrees with a brute-force test against `wall_boxes`.
    #[test]
    fn monitor_matches_wall_boxes(x in -0.5..7.5f64, y in -0.5..7.5f64, margin in 0.0..0.3f64) {
        let layout = MazeLayout::medium();
        let params = PointMassParams::default();
        let m = Monitor::new(&layout, &params, &SafetySpec { wall_margin: margin, speed_limit: None });
        let brute = layout.wall_boxes(margin).iter().any(|b| b.sq_distance([x, y]) <= params.radius * params.radius);
        prop_assert_eq!(m.in_collision([x, y]), brute);
    }
}
