use proptest::prelude::*;
use rail_env::*;

#[test]
fn step_matches_hand_computation() {
    // x: u = 2 clips to 1, v = 0.5:  v' = (0.5 + 0.01*100/4.18879) / (1 + 0.01/4.18879)
    // y: v = -6 clips to -5, u = -0.5: v' = (-5 - 0.5/4.18879) / (1 + 0.01/4.18879)
    let next = step(&PointMassParams::default(), [1.0, 2.0, 0.5, -6.0], [2.0, -0.5]);
    let expected = [
        1.0073697303270703,
        1.948928262666149,
        0.7369730327070417,
        -5.1071737333850935,
    ];
    for (a, b) in next.iter().zip(expected) {
        assert!((a - b).abs() < 1e-14, "{next:?}");
    }
}

#[test]
fn controls_and_velocities_are_clipped() {
    let p = PointMassParams::default();
    let s = [0.0, 0.0, 9.0, -9.0];
    assert_eq!(step(&p, s, [7.0, -7.0]), step(&p, [0.0, 0.0, 5.0, -5.0], [1.0, -1.0]));
    // Without control the (clipped) velocity only decays.
    let coast = step(&p, s, [0.0, 0.0]);
    assert_eq!(coast[2], 5.0 / (1.0 + 0.01 / 4.18879));
    assert_eq!(coast[0], 0.01 * coast[2]);
}

proptest! {
    #[test]
    fn step_is_bounded(x in -5.0..5.0f64, y in -5.0..5.0f64, vx in -20.0..20.0f64, vy in -20.0..20.0f64,
                       ux in -3.0..3.0f64, uy in -3.0..3.0f64) {
        let p = PointMassParams::default();
        let n = step(&p, [x, y, vx, vy], [ux, uy]);
        let vmax = (p.v_clip + p.dt * p.gear / p.mass) / (1.0 + p.dt * p.damping / p.mass);
        prop_assert!(n[2].abs() <= vmax && n[3].abs() <= vmax);
        prop_assert_eq!(n[0], x + p.dt * n[2]);
        prop_assert_eq!(n[1], y + p.dt * n[3]);
    }
}
