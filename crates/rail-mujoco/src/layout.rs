//! The randomised part of an episode, drawn from its seed alone: the can's pose, 3-6 clutter
//! boxes around it on bin 1's floor, the robot's initial joint angles. Pure Rust (no MuJoCo):
//! the MJCF and the obstacle boxes are built from this.
//!
//! Figures from robosuite's PickPlaceCan (../shared/specs/environments.md): bin 1 centre
//! (0.1, -0.25, 0.8) with floor half-size 0.2 x 0.25 x 0.02 and walls 0.01 thick; can radius
//! 0.025, height 0.08, spawn x in [-0.02, 0.22], y in [-0.42, -0.08], yaw U[0, 2 pi); initial
//! q = [0, pi/16, 0, -5 pi/6, 0, pi - 0.2, pi/4] + N(0, 0.02^2).

use crate::MujocoError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::f64::consts::PI;

/// Bin 1 (the can's start): centre of its floor box.
pub const BIN1_CENTER: [f64; 3] = [0.1, -0.25, 0.8];
/// Bin 2 (the target).
pub const BIN2_CENTER: [f64; 3] = [0.1, 0.28, 0.8];
/// Half-size of either bin's floor box.
pub const BIN_FLOOR_HALF: [f64; 3] = [0.2, 0.25, 0.02];
/// Top of the bin floors (the "table" height).
pub const TABLE_TOP_Z: f64 = 0.82;
/// Can cylinder.
pub const CAN_RADIUS: f64 = 0.025;
pub const CAN_HALF_HEIGHT: f64 = 0.04;
/// The can spawns with its centre at this height (resting on bin 1's floor).
pub const CAN_Z: f64 = 0.86;
pub const CAN_X_RANGE: [f64; 2] = [-0.02, 0.22];
pub const CAN_Y_RANGE: [f64; 2] = [-0.42, -0.08];
/// Robot base (link0 origin) in the world.
pub const ROBOT_BASE: [f64; 3] = [-0.5, -0.1, 0.912];
/// Nominal initial configuration, before the N(0, 0.02^2) noise.
pub const Q_INIT: [f64; 7] = [0.0, PI / 16.0, 0.0, -5.0 * PI / 6.0, 0.0, PI - 0.2, PI / 4.0];
pub const Q_INIT_NOISE_STD: f64 = 0.02;

/// Number of clutter boxes: uniform in this inclusive range.
pub const CLUTTER_COUNT: [usize; 2] = [3, 6];
/// Clutter half-extents: x and y uniform in the first range, z in the second. The tallest box
/// (top at 0.82 + 0.08 = 0.90) is no taller than the bin walls, so a hand above the can at
/// grasp height (its bottom at about 0.91) clears every box.
pub const CLUTTER_HALF_XY: [f64; 2] = [0.015, 0.035];
pub const CLUTTER_HALF_Z: [f64; 2] = [0.02, 0.04];
/// Every clutter box keeps at least this distance (in the table plane) from the can's axis, so
/// an open gripper (fingers spread 0.04 each side plus the pads) can come down on the can.
pub const CAN_CLEARANCE: f64 = 0.10;
/// Clutter centres lie at most this far beyond the clearance from the can's axis ("around the
/// can").
pub const CLUTTER_RING: f64 = 0.08;
/// Gap kept between clutter boxes and between a box and bin 1's walls (in the plane).
pub const CLUTTER_GAP: f64 = 0.005;
/// Inner faces of bin 1's walls (walls 0.01 half-thick, centred on the floor's edges).
pub const BIN1_INNER_X: [f64; 2] = [BIN1_CENTER[0] - 0.19, BIN1_CENTER[0] + 0.19];
pub const BIN1_INNER_Y: [f64; 2] = [BIN1_CENTER[1] - 0.24, BIN1_CENTER[1] + 0.24];

const MAX_TRIES_PER_BOX: usize = 200;
const MAX_RESTARTS: usize = 100;

/// One clutter box: resting on bin 1's floor, turned by `yaw` about the world z axis.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClutterBox {
    pub center: [f64; 3],
    pub half_extents: [f64; 3],
    pub yaw: f64,
}

impl ClutterBox {
    /// Distance in the table plane from the point `(x, y)` to this box (0 inside).
    pub fn planar_distance(&self, x: f64, y: f64) -> f64 {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (x - self.center[0], y - self.center[1]);
        // Into the box frame: rotate by -yaw.
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        let ex = (lx.abs() - self.half_extents[0]).max(0.0);
        let ey = (ly.abs() - self.half_extents[1]).max(0.0);
        ex.hypot(ey)
    }

    /// Radius of the circle about the centre that holds the box's footprint.
    pub fn planar_radius(&self) -> f64 {
        self.half_extents[0].hypot(self.half_extents[1])
    }

    /// The box's corners in the table plane.
    pub fn planar_corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let [hx, hy, _] = self.half_extents;
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(sx, sy)| {
            let (lx, ly) = (sx * hx, sy * hy);
            [self.center[0] + c * lx - s * ly, self.center[1] + s * lx + c * ly]
        })
    }

    /// Unit quaternion `[w, x, y, z]` of the yaw.
    pub fn quaternion(&self) -> [f64; 4] {
        let (s, c) = (0.5 * self.yaw).sin_cos();
        [c, 0.0, 0.0, s]
    }
}

/// Everything random about one episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Layout {
    pub seed: u64,
    /// Can centre.
    pub can_pos: [f64; 3],
    pub can_yaw: f64,
    pub clutter: Vec<ClutterBox>,
    /// Initial arm configuration.
    pub q0: [f64; 7],
}

/// A standard normal sample (Box-Muller; one of the pair is dropped so every call uses exactly
/// two uniforms and the stream stays easy to reason about).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.gen::<f64>(); // in (0, 1]
    let u2: f64 = rng.gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

impl Layout {
    /// The episode's layout for `seed` (deterministic: one ChaCha8 stream per seed).
    pub fn sample(seed: u64) -> Result<Layout, MujocoError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let can_x = rng.gen_range(CAN_X_RANGE[0]..=CAN_X_RANGE[1]);
        let can_y = rng.gen_range(CAN_Y_RANGE[0]..=CAN_Y_RANGE[1]);
        let can_yaw = rng.gen_range(0.0..2.0 * PI);
        let mut q0 = Q_INIT;
        for q in q0.iter_mut() {
            *q += Q_INIT_NOISE_STD * normal(&mut rng);
        }
        let n = rng.gen_range(CLUTTER_COUNT[0]..=CLUTTER_COUNT[1]);
        // Boxes are placed one by one; when one finds no place (the can near a corner of the
        // bin), the whole set is drawn again from the same stream, so the result still
        // depends on the seed alone.
        for _restart in 0..MAX_RESTARTS {
            if let Some(clutter) = Self::place_clutter(&mut rng, n, can_x, can_y) {
                return Ok(Layout {
                    seed,
                    can_pos: [can_x, can_y, CAN_Z],
                    can_yaw,
                    clutter,
                    q0,
                });
            }
        }
        Err(MujocoError::Layout(format!(
            "seed {seed}: no free place for {n} clutter boxes around the can at ({can_x:.3}, {can_y:.3}) \
             in {MAX_RESTARTS} draws of {MAX_TRIES_PER_BOX} tries per box"
        )))
    }

    fn place_clutter(rng: &mut ChaCha8Rng, n: usize, can_x: f64, can_y: f64) -> Option<Vec<ClutterBox>> {
        let mut clutter: Vec<ClutterBox> = Vec::with_capacity(n);
        for _ in 0..n {
            let mut placed = false;
            for _ in 0..MAX_TRIES_PER_BOX {
                let hx = rng.gen_range(CLUTTER_HALF_XY[0]..=CLUTTER_HALF_XY[1]);
                let hy = rng.gen_range(CLUTTER_HALF_XY[0]..=CLUTTER_HALF_XY[1]);
                let hz = rng.gen_range(CLUTTER_HALF_Z[0]..=CLUTTER_HALF_Z[1]);
                let yaw = rng.gen_range(0.0..PI);
                let r = hx.hypot(hy);
                let rho = rng.gen_range(CAN_CLEARANCE..=CAN_CLEARANCE + CLUTTER_RING) + r;
                let phi = rng.gen_range(0.0..2.0 * PI);
                let b = ClutterBox {
                    center: [can_x + rho * phi.cos(), can_y + rho * phi.sin(), TABLE_TOP_Z + hz],
                    half_extents: [hx, hy, hz],
                    yaw,
                };
                if b.planar_distance(can_x, can_y) < CAN_CLEARANCE {
                    continue;
                }
                let inside = b.planar_corners().iter().all(|p| {
                    p[0] >= BIN1_INNER_X[0] + CLUTTER_GAP
                        && p[0] <= BIN1_INNER_X[1] - CLUTTER_GAP
                        && p[1] >= BIN1_INNER_Y[0] + CLUTTER_GAP
                        && p[1] <= BIN1_INNER_Y[1] - CLUTTER_GAP
                });
                if !inside {
                    continue;
                }
                let apart = clutter.iter().all(|o| {
                    let d = (o.center[0] - b.center[0]).hypot(o.center[1] - b.center[1]);
                    d >= o.planar_radius() + r + CLUTTER_GAP
                });
                if !apart {
                    continue;
                }
                clutter.push(b);
                placed = true;
                break;
            }
            if !placed {
                return None;
            }
        }
        Some(clutter)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_respect_their_rules_for_many_seeds() {
        for seed in 0..500 {
            let l = Layout::sample(seed).unwrap();
            assert!((CLUTTER_COUNT[0]..=CLUTTER_COUNT[1]).contains(&l.clutter.len()));
            let [x, y, z] = l.can_pos;
            assert!((CAN_X_RANGE[0]..=CAN_X_RANGE[1]).contains(&x) && (CAN_Y_RANGE[0]..=CAN_Y_RANGE[1]).contains(&y));
            assert_eq!(z, CAN_Z);
            for (i, b) in l.clutter.iter().enumerate() {
                assert!(
                    b.planar_distance(x, y) >= CAN_CLEARANCE,
                    "seed {seed} box {i} too close to the can"
                );
                assert!(
                    (b.center[2] - b.half_extents[2] - TABLE_TOP_Z).abs() < 1e-12,
                    "rests on the floor"
                );
                for p in b.planar_corners() {
                    assert!(
                        p[0] > BIN1_INNER_X[0] && p[0] < BIN1_INNER_X[1],
                        "seed {seed} box {i} x"
                    );
                    assert!(
                        p[1] > BIN1_INNER_Y[0] && p[1] < BIN1_INNER_Y[1],
                        "seed {seed} box {i} y"
                    );
                }
                for o in &l.clutter[..i] {
                    // Footprints disjoint: no corner of one inside the other.
                    for p in b.planar_corners() {
                        assert!(o.planar_distance(p[0], p[1]) > 0.0, "seed {seed}: boxes overlap");
                    }
                }
            }
            for (j, q) in l.q0.iter().enumerate() {
                assert!(
                    (q - Q_INIT[j]).abs() < 0.2,
                    "seed {seed}: q0[{j}] noise far beyond 0.02 std"
                );
            }
        }
    }

    #[test]
    fn same_seed_same_layout_other_seed_other_layout() {
        assert_eq!(Layout::sample(7).unwrap(), Layout::sample(7).unwrap());
        assert_ne!(Layout::sample(7).unwrap(), Layout::sample(8).unwrap());
    }

    #[test]
    fn initial_noise_has_the_documented_spread() {
        let mut dev = Vec::new();
        for seed in 0..2000 {
            let l = Layout::sample(seed).unwrap();
            dev.extend(l.q0.iter().zip(Q_INIT).map(|(q, q0)| q - q0));
        }
        let n = dev.len() as f64;
        let mean = dev.iter().sum::<f64>() / n;
        let std = (dev.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(mean.abs() < 0.002, "mean {mean}");
        assert!((std - Q_INIT_NOISE_STD).abs() < 0.001, "std {std}");
    }

    #[test]
    fn planar_distance_of_a_turned_box() {
        let b = ClutterBox {
            center: [0.0, 0.0, 0.9],
            half_extents: [0.02, 0.01, 0.02],
            yaw: PI / 2.0,
        };
        // Turned by 90 degrees: the long side lies along y.
        assert!(b.planar_distance(0.0, 0.019) < 1e-12);
        assert!((b.planar_distance(0.0, 0.03) - 0.01).abs() < 1e-12);
        assert!((b.planar_distance(0.03, 0.0) - 0.02).abs() < 1e-12);
    }
}
