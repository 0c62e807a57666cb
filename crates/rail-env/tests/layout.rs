use rail_env::*;

#[test]
fn builtin_layouts_and_goals() {
    // Step limits: the RAIL paper's evaluation (default) and D4RL's.
    let cases = [
        (MazeLayout::u_maze(), (5, 5), (1, 1), 300, 300),
        (MazeLayout::medium(), (8, 8), (6, 6), 1000, 600),
        (MazeLayout::large(), (9, 12), (7, 9), 2000, 800),
    ];
    for (layout, (rows, cols), goal, max_steps, d4rl_steps) in cases {
        assert_eq!((layout.rows(), layout.cols()), (rows, cols));
        assert_eq!(layout.goal_cell(), Some(goal));
        assert_eq!(layout.default_max_steps(), max_steps);
        assert_eq!(layout.d4rl_max_steps(), d4rl_steps);
        assert_eq!(MazeLayout::parse(&layout.to_string()).unwrap(), layout);
        assert!(layout.free_cells().contains(&goal));
        assert_eq!(layout.wall_boxes(0.0).len(), rows * cols - layout.free_cells().len());
    }
    assert_eq!(MazeLayout::u_maze().free_cells().len(), 7);
    assert_eq!(MazeLayout::by_name("umaze"), Some(MazeLayout::u_maze()));
    assert_eq!(MazeLayout::by_name("U"), Some(MazeLayout::u_maze()));
    assert_eq!(MazeLayout::by_name("Medium"), Some(MazeLayout::medium()));
    assert_eq!(MazeLayout::by_name("large"), Some(MazeLayout::large()));
    assert_eq!(MazeLayout::by_name("huge"), None);
}

#[test]
fn geometry_convention() {
    let u = MazeLayout::u_maze();
    assert!(u.is_wall(0, 0) && u.is_wall(2, 2) && !u.is_wall(1, 1) && !u.is_wall(3, 1));
    assert!(
        u.is_wall(-1, 2) && u.is_wall(2, 5) && u.is_wall(100, 0),
        "outside is wall"
    );
    assert_eq!(MazeLayout::cell_center(3, 1), [3.0, 1.0]);
    assert_eq!(MazeLayout::cell_of([2.6, 0.6]), (3, 1));
    let boxes = u.wall_boxes(0.05);
    let close = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12;
    assert!(
        close(boxes[0].min, [-0.55, -0.55]) && close(boxes[0].max, [0.55, 0.55]),
        "cell (0, 0)"
    );
    assert!(
        boxes
            .iter()
            .any(|b| close(b.min, [1.45, 1.45]) && close(b.max, [2.55, 2.55])),
        "cell (2, 2)"
    );
    assert_eq!(boxes[0].sq_distance([0.0, 0.0]), 0.0);
    assert!((boxes[0].sq_distance([0.0, 1.55]) - 1.0).abs() < 1e-12);
    assert!((boxes[0].sq_distance([3.55, 4.55]) - 25.0).abs() < 1e-12);
}

#[test]
fn parse_tolerates_blank_lines_and_indentation() {
    let layout = MazeLayout::parse("\n   ###\n   #O#\n\n   ###\n").unwrap();
    assert_eq!((layout.rows(), layout.cols()), (3, 3));
    assert_eq!(layout.goal_cell(), None);
    assert_eq!(layout.free_cells(), vec![(1, 1)]);
}

#[test]
fn bad_layouts_name_line_and_column() {
    let err = |t: &str| MazeLayout::parse(t).unwrap_err();
    assert_eq!(
        err("###\n#x#\n###"),
        EnvError::BadChar {
            line: 2,
            column: 2,
            found: 'x'
        }
    );
    assert_eq!(
        err("  ###\n  #O.\n  ###"),
        EnvError::BadChar {
            line: 2,
            column: 5,
            found: '.'
        }
    );
    assert_eq!(
        err("###\n#O##\n###"),
        EnvError::Ragged {
            line: 2,
            expected: 3,
            found: 4
        }
    );
    assert_eq!(err("###\n#OO\n###"), EnvError::OpenBorder { line: 2, column: 3 });
    assert_eq!(err("#O#\n#O#\n###"), EnvError::OpenBorder { line: 1, column: 2 });
    assert_eq!(err("####\n#GG#\n####"), EnvError::MultipleGoals { line: 2, column: 3 });
    assert_eq!(err("###\n###"), EnvError::NoFreeCell);
    assert_eq!(err(" \n"), EnvError::Empty);
    let msg = err("###\n#x#\n###").to_string();
    assert!(msg.contains("line 2") && msg.contains("column 2"), "{msg}");
    assert!(err("###\n#OO\n###").to_string().contains("must be a wall"));
}

#[test]
fn shortest_paths_are_shortest_and_connected() {
    let m = MazeLayout::medium();
    let goal = m.goal_cell().unwrap();
    for &c in &m.free_cells() {
        let p = m.shortest_path(c, goal).expect("medium is connected");
        assert_eq!((p[0], *p.last().unwrap()), (c, goal));
        for w in p.windows(2) {
            let d = (w[0].0 as i64 - w[1].0 as i64).abs() + (w[0].1 as i64 - w[1].1 as i64).abs();
            assert_eq!(d, 1, "{:?}", w);
            assert!(!m.is_wall(w[1].0 as i64, w[1].1 as i64));
        }
    }
    // Known lengths: the start cell (1, 1) is 10 moves from the goal (6, 6).
    assert_eq!(m.shortest_path((1, 1), goal).unwrap().len(), 11);
    assert_eq!(m.shortest_path(goal, goal).unwrap(), vec![goal]);
    assert_eq!(m.shortest_path((0, 0), goal), None, "a wall");
    let split = MazeLayout::parse("#####\n#O#G#\n#####").unwrap();
    assert_eq!(split.shortest_path((1, 1), (1, 3)), None, "out of reach");
    assert_eq!(m.nearest_free_cell([0.3, 1.2]), (1, 1));
    assert_eq!(m.nearest_free_cell([2.4, 2.0]), (2, 2));
}
