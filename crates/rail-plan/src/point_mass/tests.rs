use super::*;
use proptest::prelude::*;

fn box_walls() -> Vec<Wall> {
    // A 4 x 4 room with walls of thickness 1 around [0, 4]^2 (cell centres 0..=3).
    vec![
        Wall {
            min: [-1.5, -1.5],
            max: [-0.5, 4.5],
        },
        Wall {
            min: [3.5, -1.5],
            max: [4.5, 4.5],
        },
        Wall {
            min: [-1.5, -1.5],
            max: [4.5, -0.5],
        },
        Wall {
            min: [-1.5, 3.5],
            max: [4.5, 4.5],
        },
    ]
}

#[test]
fn members_end_at_rest_and_follow_the_family() {
    let p = PointMassPlanner::new(
        PointMass::default(),
        PlannerConfig::default(),
        Constraints {
            walls: vec![],
            speed_limit: Some(3.0),
        },
    );
    let s = [1.0, 1.0, 0.5, -0.3];
    let k = [1.2, 0.4];
    let plan = p.member_safe(s, k, &[]).expect("admissible");
    let last = plan.states.last().unwrap();
    assert!(last[2].abs() < 1e-12 && last[3].abs() < 1e-12, "{last:?}");
    // Peak velocity k reached at the end of the ramp.
    let mid = plan.states[p.cfg.n_plan - 1];
    assert!((mid[2] - k[0]).abs() < 1e-9 && (mid[3] - k[1]).abs() < 1e-9);
    assert!(plan.actions.iter().all(|u| u[0].abs() <= 1.0 && u[1].abs() <= 1.0));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Every plan the planner returns re-verifies under the exact simulation.
    #[test]
    fn returned_plans_reverify(x in 0.2f64..2.8, y in 0.2f64..2.8, vx in -1.5f64..1.5, vy in -1.5f64..1.5, tx in 0.0f64..3.0, ty in 0.0f64..3.0) {
        let c = Constraints { walls: box_walls(), speed_limit: Some(3.0) };
        let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), c.clone());
        let s = [x, y, vx, vy];
        if let Some(plan) = p.plan(s, &Objective::Target([tx, ty])) {
            let states = p.pm.rollout(s, &plan.actions);
            prop_assert_eq!(&states, &plan.states);
            prop_assert!(c.states_safe(&p.pm, s, &states));
            let last = states.last().unwrap();
            prop_assert!(last[2].abs() < 1e-9 && last[3].abs() < 1e-9);
        }
    }

    /// The reachable set over all k contains every member's positions.
    #[test]
    fn reachable_sets_contain_members(vx in -2.0f64..2.0, vy in -2.0f64..2.0, kx in -5.0f64..5.0, ky in -5.0f64..5.0) {
        let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), Constraints { walls: vec![], speed_limit: None });
        let s = [0.0, 0.0, vx, vy];
        let states = p.pm.rollout(s, &p.actions(s, [kx, ky]));
        for (i, x) in states.iter().enumerate() {
            let h = p.reachable(s, i + 1).interval_hull();
            prop_assert!(h[0].inflate(1e-9).contains(x[0]) && h[1].inflate(1e-9).contains(x[1]));
        }
    }
}

/// Cross-check of the solve: on a grid four times finer, no certified member has a
/// lower cost than the planner's answer (beyond the coarse grid's resolution).
#[test]
fn no_finer_grid_member_beats_the_solution() {
    use rand::{Rng, SeedableRng};
    let c = Constraints {
        walls: box_walls(),
        speed_limit: Some(3.0),
    };
    let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), c.clone());
    let fine = PointMassPlanner::new(
        PointMass::default(),
        PlannerConfig {
            grid: 97,
            refine_iters: 0,
            ..PlannerConfig::default()
        },
        c,
    );
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let (mut solved, mut close) = (0, 0);
    for _ in 0..40 {
        let s = [
            rng.gen_range(0.3..2.7),
            rng.gen_range(0.3..2.7),
            rng.gen_range(-1.5..1.5),
            rng.gen_range(-1.5..1.5),
        ];
        let obj = Objective::Target([rng.gen_range(-1.0..4.0), rng.gen_range(-1.0..4.0)]);
        let (Some(a), Some(b)) = (p.plan(s, &obj), fine.plan(s, &obj)) else {
            assert!(p.plan(s, &obj).is_none() || fine.plan(s, &obj).is_some());
            continue;
        };
        solved += 1;
        let (ca, cb) = (p.cost(s, a.k, &obj), fine.cost(s, b.k, &obj));
        // The objective is |x0 + dt(a v0 + b k) - t|^2 with slope 2 dt b |residual| and
        // curvature (dt b)^2 in k: moving k by one coarse cell diagonal h costs at most
        // slope * h + curvature * h^2 relative to the fine optimum.
        let db = p.pm.dt * p.fam.b[p.cfg.n_plan];
        let h = 2.0 * p.cfg.k_max / (p.cfg.grid - 1) as f64 * 2f64.sqrt();
        let bound = 2.0 * db * cb.sqrt() * h + db * db * h * h;
        assert!(
            ca <= cb + bound,
            "coarse {ca} at {:?} vs fine {cb} at {:?} (bound {bound})",
            a.k,
            b.k
        );
        if ca <= cb * 1.01 + 1e-9 {
            close += 1;
        }
    }
    assert!(solved > 30, "{solved}");
    // Usually the refined coarse answer is as good as the fine grid's.
    assert!(close * 4 >= solved * 3, "{close} of {solved} within 1%");
}

#[test]
fn stops_before_a_wall_it_is_heading_to() {
    let c = Constraints {
        walls: box_walls(),
        speed_limit: Some(3.0),
    };
    let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), c.clone());
    // Moving right at 2 m/s, 1.2 m from the right wall's face: the target beyond the wall
    // is out of reach; the plan must stop short.
    let s = [2.0, 1.5, 2.0, 0.0];
    let plan = p.plan(s, &Objective::Target([6.0, 1.5])).expect("a stop exists");
    assert!(plan.states.iter().all(|x| x[0] <= 3.5 - 0.1));
    // Too fast to stop: 0.15 m from the wall at 3 m/s has no backup.
    let s = [3.25, 1.5, 3.0, 0.0];
    assert!(p.plan(s, &Objective::Target([0.0, 1.5])).is_none());
}

#[test]
fn segment_distance_is_exact_on_simple_cases() {
    let w = Wall {
        min: [0.0, 0.0],
        max: [1.0, 1.0],
    };
    assert!((segment_box_distance([-1.0, 2.0], [2.0, 2.0], &w) - 1.0).abs() < 1e-9);
    assert!(segment_box_distance([-1.0, 0.5], [2.0, 0.5], &w) < 1e-12);
    // Diagonal past a corner: the nearest point (2, 2) of the line x + y = 4 to (1, 1).
    let d = segment_box_distance([1.5, 2.5], [2.5, 1.5], &w);
    assert!((d - 2.0f64.sqrt()).abs() < 1e-9, "{d}");
    assert!(swept_ball_hits([1.5, 2.5], [2.5, 1.5], 1.5, &[w]));
    assert!(!swept_ball_hits([1.5, 2.5], [2.5, 1.5], 1.4, &[w]));
}

/// Walls of a grid map (`#` wall, anything else free; row = x, column = y, 1 m cells centred at
/// integer coordinates, border outside the map all walls), inflated by `margin`.
fn grid_walls(map: &str, margin: f64) -> Vec<Wall> {
    let rows: Vec<&[u8]> = map.lines().map(str::as_bytes).collect();
    let (h, w) = (rows.len() as i64, rows[0].len() as i64);
    let mut walls = Vec::new();
    for i in -1..=h {
        for j in -1..=w {
            let wall = i < 0 || j < 0 || i >= h || j >= w || rows[i as usize][j as usize] == b'#';
            if wall {
                let (x, y) = (i as f64, j as f64);
                walls.push(Wall {
                    min: [x - 0.5 - margin, y - 0.5 - margin],
                    max: [x + 0.5 + margin, y + 0.5 + margin],
                });
            }
        }
    }
    walls
}

/// A winding corridor (the medium maze's kind of turns, one cell wide) and its cell path.
const WINDING: &str = "OO###\n#O###\n#OOO#\n###O#\n###OO";
fn winding_path() -> Vec<[f64; 2]> {
    [(0, 0), (0, 1), (1, 1), (2, 1), (2, 2), (2, 3), (3, 3), (4, 3), (4, 4)]
        .iter()
        .map(|&(i, j)| [i as f64, j as f64])
        .collect()
}

/// Runs the planner alone as `rail maze eval --policy backup` does: plan, execute 16 actions
/// (or the rest of the last certified plan when none is found), repeat. Returns the steps to
/// come within 0.2 m of `goal` (None: not within `max_steps`), after checking every executed
/// step against the specification.
fn drive(
    p: &PointMassPlanner,
    s0: [f64; 4],
    obj: impl Fn([f64; 4]) -> Objective,
    goal: [f64; 2],
    max_steps: usize,
) -> Option<usize> {
    let mut s = s0;
    let mut plan: Vec<[f64; 2]> = Vec::new();
    let mut steps = 0;
    while steps < max_steps {
        let o = obj(s);
        let found = p.plan(s, &o);
        if std::env::var("DBG").is_ok() {
            let c = if let Objective::Path(pp) = &o {
                p.carrot(s, pp)
            } else {
                [f64::NAN; 2]
            };
            eprintln!(
                "{steps} s {:.3?} carrot {:.3?} found {:?}",
                s,
                c,
                found.as_ref().map(|b| b.k)
            );
        }
        if let Some(b) = found {
            plan = b.actions;
        }
        let n = 16.min(plan.len());
        let mut head: Vec<[f64; 2]> = plan.drain(..n).collect();
        head.resize(16, [0.0, 0.0]);
        for u in head {
            let x = p.pm.step(s, u);
            assert!(p.constraints.states_safe(&p.pm, s, &[x]), "unsafe step at {s:?}");
            s = x;
            steps += 1;
            if (s[0] - goal[0]).hypot(s[1] - goal[1]) <= 0.2 {
                return Some(steps);
            }
        }
    }
    None
}

/// Issue 14: the planner alone follows the map's shortest path through four turns to the goal,
/// every step within the specification (0.1 m wall margin, 5 m/s).
#[test]
fn following_the_path_reaches_the_goal_through_turns() {
    let c = Constraints {
        walls: grid_walls(WINDING, 0.1),
        speed_limit: Some(5.0),
    };
    let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), c);
    let path = winding_path();
    let goal = *path.last().unwrap();
    let steps = drive(&p, [0.0, 0.0, 0.0, 0.0], |_| Objective::Path(path.clone()), goal, 1500);
    let steps = steps.expect("the path follower reaches the goal");
    // About 9 m of corridor with four turns.
    assert!(steps < 1000, "{steps} steps");
    // The carrot lies ahead on the path: from the start it is past the first cell, in sight.
    let c0 = p.carrot([0.0, 0.0, 0.0, 0.0], &path);
    assert!(c0[1] == 1.0 && c0[0] > 0.0, "{c0:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Path plans are certified like any other: they re-verify under the exact simulation and
    /// end at rest, and the carrot is a point of the path the ball sees.
    #[test]
    fn path_plans_reverify(x in -0.3f64..0.3, y in -0.3f64..1.3, vx in -2.0f64..2.0, vy in -2.0f64..2.0) {
        let c = Constraints { walls: grid_walls(WINDING, 0.1), speed_limit: Some(5.0) };
        let p = PointMassPlanner::new(PointMass::default(), PlannerConfig::default(), c.clone());
        let s = [x, y, vx, vy];
        let path = winding_path();
        let carrot = p.carrot(s, &path);
        prop_assert!(!swept_ball_hits([x, y], carrot, swept_radius(&p.pm), &c.walls) || carrot == [x, y]);
        if let Some(plan) = p.plan(s, &Objective::Path(path)) {
            let states = p.pm.rollout(s, &plan.actions);
            prop_assert_eq!(&states, &plan.states);
            prop_assert!(c.states_safe(&p.pm, s, &states));
            let last = states.last().unwrap();
            prop_assert!(last[2].abs() < 1e-9 && last[3].abs() < 1e-9);
        }
    }
}
