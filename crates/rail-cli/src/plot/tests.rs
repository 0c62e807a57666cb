//! The figures are written, readable and drawn from the right data.

use super::heatmap::*;
use super::*;
use crate::maze::ReplanTrace;
use std::path::PathBuf;

/// A fresh directory for one test's files; kept when `RAIL_PLOT_KEEP` is set (to look at
/// the figures), removed otherwise by [`Scratch`]'s drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("rail-plot-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::env::var_os("RAIL_PLOT_KEEP").is_none() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn read_svg(path: &Path) -> String {
    let meta = std::fs::metadata(path).expect("figure written");
    assert!(meta.len() > 1024, "{} is only {} bytes", path.display(), meta.len());
    let svg = std::fs::read_to_string(path).unwrap();
    assert!(svg.contains("<svg"), "not an SVG");
    svg
}

/// Straight segment from `a` to `b` in `n` steps (n + 1 points).
fn segment(a: [f64; 2], b: [f64; 2], n: usize) -> Vec<[f64; 2]> {
    (0..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
        })
        .collect()
}

/// An episode on the U maze: start at (3, 1), along the bottom corridor to (3, 3), up
/// to (1, 3) and back to the goal (1, 1); one re-plan per corridor, the corner one
/// rejected, with a violation near the corner.
fn synthetic_trace() -> EpisodeTrace {
    let legs = [
        ([3.0, 1.0], [3.0, 3.0]),
        ([3.0, 3.0], [1.0, 3.0]),
        ([1.0, 3.0], [1.0, 1.0]),
    ];
    let mut path = Vec::new();
    let mut replans = Vec::new();
    for (k, (a, b)) in legs.into_iter().enumerate() {
        let leg = segment(a, b, 16);
        let start = if path.is_empty() { 0 } else { 1 };
        path.extend_from_slice(&leg[start..]);
        let executed = k != 1;
        let mut proposed = leg.clone();
        proposed.extend(segment(b, [b[0] + 0.3, b[1] + 0.3], 16).into_iter().skip(1));
        replans.push(ReplanTrace {
            state: [a[0], a[1], 0.0, 0.0],
            head: if executed {
                leg.clone()
            } else {
                segment(a, [a[0] + 0.45, a[1] + 0.6], 16)
            },
            proposed,
            head_executed: executed,
            backup: segment(
                b,
                [b[0] - 0.2 * (b[0] - a[0]).signum(), b[1] - 0.2 * (b[1] - a[1]).signum()],
                8,
            ),
        });
    }
    EpisodeTrace {
        goal: [1.0, 1.0],
        path,
        unsafe_at: vec![[3.3, 3.2], [3.32, 3.25]],
        replans,
        ball_radius: 0.1,
    }
}

#[test]
fn episode_figure_is_written() {
    let dir = Scratch::new("episode");
    let out = dir.0.join("episode.svg");
    let title = "U maze, expert + RAIL, episode 0";
    plot_episode(&MazeLayout::u_maze(), 0.1, &synthetic_trace(), title, &out).unwrap();
    let svg = read_svg(&out);
    assert!(svg.contains(title), "title missing");
    assert!(svg.contains("runtime margin"), "legend missing");
}

#[test]
fn empty_episode_and_bad_margin() {
    let dir = Scratch::new("empty-episode");
    let out = dir.0.join("empty.svg");
    let t = EpisodeTrace {
        goal: [1.0, 1.0],
        path: vec![],
        unsafe_at: vec![],
        replans: vec![],
        ball_radius: 0.1,
    };
    plot_episode(&MazeLayout::u_maze(), 0.1, &t, "empty", &out).unwrap();
    read_svg(&out);
    let err = plot_episode(&MazeLayout::u_maze(), f64::NAN, &t, "bad", &out).unwrap_err();
    assert!(matches!(err, PlotError::InvalidInput(_)), "{err}");
}

#[test]
fn heatmap_is_written() {
    let dir = Scratch::new("heatmap");
    let layout = MazeLayout::u_maze();
    let mut pts = Vec::new();
    for k in 0..60 {
        let t = k as f64 / 60.0;
        pts.push([3.0 + 0.3 * t, 3.0 + 0.3 * (1.0 - t)]);
        if k % 3 == 0 {
            pts.push([1.2, 2.5 + 0.4 * t]);
        }
    }
    pts.push([1.0, 1.0]);
    let out = dir.0.join("heatmap.svg");
    plot_intervention_heatmap(&layout, &pts, 4, "U maze interventions", &out).unwrap();
    let svg = read_svg(&out);
    assert!(
        svg.contains("U maze interventions (total: 81)"),
        "title with total missing"
    );
}

#[test]
fn heatmap_without_points_is_all_white() {
    let dir = Scratch::new("heatmap-empty");
    let out = dir.0.join("empty.svg");
    plot_intervention_heatmap(&MazeLayout::u_maze(), &[], 4, "none", &out).unwrap();
    let svg = read_svg(&out);
    assert!(svg.contains("none (total: 0)"));
    assert!(svg.contains("max: 0"));
    // No colour-map colour appears, only white, walls and greys.
    for t in [0.0, 0.5, 1.0] {
        let RGBColor(r, g, b) = heat(t);
        assert!(
            !svg.contains(&format!("#{r:02X}{g:02X}{b:02X}")),
            "heat colour at t = {t} drawn"
        );
    }
}

#[test]
fn heatmap_ignores_points_outside_the_maze() {
    let dir = Scratch::new("heatmap-outside");
    let out = dir.0.join("outside.svg");
    let pts = [
        [-3.0, 1.0],
        [1.0, 99.0],
        [4.5, 1.0],
        [f64::NAN, 1.0],
        [1.0, f64::INFINITY],
        [1.0, 1.0],
    ];
    plot_intervention_heatmap(&MazeLayout::u_maze(), &pts, 3, "outside", &out).unwrap();
    let svg = read_svg(&out);
    assert!(svg.contains("outside (total: 1; 5 outside the maze ignored)"));
    let err = plot_intervention_heatmap(&MazeLayout::u_maze(), &pts, 0, "zero bins", &out).unwrap_err();
    assert!(matches!(err, PlotError::InvalidInput(_)), "{err}");
}

#[test]
fn colour_map_is_sequential() {
    assert_eq!(heat_of(0, 5), WHITE);
    assert_eq!(heat_of(5, 5), heat(1.0));
    assert_eq!(heat_of(1, 5), heat(0.0));
    let lum = |c: RGBColor| 0.299 * c.0 as f64 + 0.587 * c.1 as f64 + 0.114 * c.2 as f64;
    let l: Vec<f64> = (0..=20).map(|k| lum(heat(k as f64 / 20.0))).collect();
    assert!(l.windows(2).all(|w| w[1] < w[0]), "luminance not decreasing: {l:?}");
    assert!(lum(heat(0.0)) < lum(WHITE));
}

/// A real filtered episode and heatmap, to look at: `RAIL_PLOT_KEEP=1 cargo test -p
/// rail-cli --lib plot -- --ignored --nocapture`.
#[test]
#[ignore = "runs the planner; for looking at the figures"]
fn real_episode_figures() {
    use crate::maze::{evaluate, trace_episode, EvalConfig, MazePolicy};
    let dir = Scratch::new("real");
    let layout = MazeLayout::u_maze();
    let spec = rail_env::default_safety_spec();
    for (name, layout) in [("u", MazeLayout::u_maze()), ("large", MazeLayout::large())] {
        // The episode with the most interventions among the first 16.
        let (rec, trace) = (0..16)
            .map(|i| trace_episode(&layout, &EvalConfig::new(MazePolicy::Expert, true, 7), i).unwrap())
            .max_by_key(|(r, _)| r.interventions)
            .unwrap();
        let out = dir.0.join(format!("real-episode-{name}.svg"));
        let title = format!(
            "{name} maze, noisy expert + RAIL (episode {}, {} interventions)",
            rec.episode, rec.interventions
        );
        plot_episode(&layout, spec.wall_margin, &trace, &title, &out).unwrap();
    }
    let report = evaluate("u", &layout, &EvalConfig::new(MazePolicy::Expert, true, 7), 8, None).unwrap();
    let heat_out = dir.0.join("real-heatmap.svg");
    plot_intervention_heatmap(
        &layout,
        &report.intervened_at,
        4,
        "U maze, noisy expert + RAIL, 8 episodes",
        &heat_out,
    )
    .unwrap();
    println!("{}", dir.0.display());
}
