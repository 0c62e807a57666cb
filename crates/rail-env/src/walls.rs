//! Walls that stop the ball, as in D4RL's maze2d, where the ball is a MuJoCo body that the wall
//! boxes stop: a frictionless (`condim="1"`), inelastic contact on a ball with two slide joints
//! and no rotation. MuJoCo's contact is soft (a few millimetres of give over two steps);
//! rail's is its hard limit: after the free step ([`crate::dynamics::step`]) a ball that
//! overlaps a wall cell is put back on the wall's surface along the contact normal, and the
//! velocity's component into the wall is removed (the tangential one is kept: no friction).
//! `rail-mujoco`'s point maze (D4RL's model of the same layout, run by MuJoCo) is the peer it is
//! validated against (`tests/point_maze.rs` there).
//!
//! The ball moves at most `dt * v_clip` = 5 cm per step, half its radius, so it cannot pass
//! through a wall between two steps.

use crate::layout::MazeLayout;

/// How the environment treats the walls.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Walls {
    /// Walls do not stop the ball (contact is only counted, by the monitor): the kinematic
    /// maze of earlier versions, kept for comparison.
    Pass,
    /// Walls stop the ball ([`stop_at_walls`]), as D4RL's MuJoCo maze does: the default.
    #[default]
    Stop,
}

/// Penetration of a ball of `radius` at `p` into the wall cell `(i, j)` (the unit square
/// centred at `(i, j)`), and the outward normal along which it leaves; `None` without overlap.
fn penetration(i: i64, j: i64, radius: f64, p: [f64; 2]) -> Option<(f64, [f64; 2])> {
    let (lo, hi) = ([i as f64 - 0.5, j as f64 - 0.5], [i as f64 + 0.5, j as f64 + 0.5]);
    let c = [p[0].clamp(lo[0], hi[0]), p[1].clamp(lo[1], hi[1])];
    let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
    let d = dx.hypot(dy);
    if d > 0.0 {
        return (d < radius).then(|| (radius - d, [dx / d, dy / d]));
    }
    // The centre is inside the square: out through the nearest face.
    let faces = [
        (p[0] - lo[0], [-1.0, 0.0]),
        (hi[0] - p[0], [1.0, 0.0]),
        (p[1] - lo[1], [0.0, -1.0]),
        (hi[1] - p[1], [0.0, 1.0]),
    ];
    let (inside, n) = faces
        .into_iter()
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .expect("four faces");
    Some((radius + inside, n))
}

/// The state after the walls of `layout` have stopped a ball of `radius` in `state`
/// (`[x, y, vx, vy]`, just stepped freely): the deepest overlap is undone first, up to four
/// times (a corner between two wall cells).
pub fn stop_at_walls(layout: &MazeLayout, radius: f64, state: [f64; 4]) -> [f64; 4] {
    let [mut x, mut y, mut vx, mut vy] = state;
    if !(x.is_finite() && y.is_finite()) {
        return state;
    }
    for _ in 0..4 {
        let (ci, cj) = MazeLayout::cell_of([x, y]);
        let deepest = (ci - 1..=ci + 1)
            .flat_map(|i| (cj - 1..=cj + 1).map(move |j| (i, j)))
            .filter(|&(i, j)| layout.is_wall(i, j))
            .filter_map(|(i, j)| penetration(i, j, radius, [x, y]))
            .max_by(|a, b| a.0.total_cmp(&b.0));
        let Some((depth, n)) = deepest else { break };
        x += depth * n[0];
        y += depth * n[1];
        let vn = vx * n[0] + vy * n[1];
        if vn < 0.0 {
            vx -= vn * n[0];
            vy -= vn * n[1];
        }
    }
    [x, y, vx, vy]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{dynamics, PointMassParams};

    #[test]
    fn a_ball_driven_into_a_wall_rests_on_it_and_slides_along() {
        let layout = MazeLayout::medium();
        let p = PointMassParams::default();
        // Cell (1, 1) is free, (0, 1) a wall: push towards -x and along +y at once.
        let mut s = [1.0, 1.0, 0.0, 0.0];
        for _ in 0..200 {
            s = stop_at_walls(&layout, p.radius, dynamics::step(&p, s, [-1.0, 0.3]));
            assert!(s[0] >= 0.5 + p.radius - 1e-12, "{s:?}");
        }
        assert!((s[0] - (0.5 + p.radius)).abs() < 1e-9, "rests on the wall: {s:?}");
        assert!(s[2].abs() < 1e-9, "no velocity into the wall: {s:?}");
        assert!(s[1] > 1.0, "slides along it (no friction): {s:?}");
    }

    #[test]
    fn the_ball_never_overlaps_a_wall_under_random_pushes() {
        use rand::{Rng, SeedableRng};
        for layout in [MazeLayout::u_maze(), MazeLayout::medium(), MazeLayout::large()] {
            let p = PointMassParams::default();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
            let (i, j) = layout.free_cells()[0];
            let mut s = [i as f64, j as f64, 0.0, 0.0];
            for _ in 0..20_000 {
                let u = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
                s = stop_at_walls(&layout, p.radius, dynamics::step(&p, s, u));
                for b in layout.wall_boxes(0.0) {
                    let d2 = b.sq_distance([s[0], s[1]]);
                    assert!(
                        d2.sqrt() >= p.radius - 1e-9,
                        "overlap {} at {s:?}",
                        p.radius - d2.sqrt()
                    );
                }
            }
        }
    }

    #[test]
    fn free_motion_is_untouched() {
        let layout = MazeLayout::medium();
        let s = [1.0, 1.0, 0.3, -0.2];
        assert_eq!(stop_at_walls(&layout, 0.1, s), s);
        let nan = [f64::NAN, 1.0, 0.0, 0.0];
        assert!(stop_at_walls(&layout, 0.1, nan)[0].is_nan());
    }
}
