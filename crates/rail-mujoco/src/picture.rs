//! A picture of an episode that a person can look at, headless: an SVG with a top view (x, y)
//! and a side view (y, z) of the obstacle boxes, the can's path and the grip site's path
//! (blue while picking, orange while placing, red where the monitor saw a violation). With a
//! filter (the paper's Fig. 5): the steps run from backup plans (purple, a diamond where each
//! run of them starts) and the certified volume (green: boxes the caller passes, e.g. the
//! buffered gripper at every executed knot).

use crate::monitor::Phase;
use crate::obstacles::ObstacleBox;
use std::fmt::Write;

/// One 20 Hz sample of an episode for the picture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathPoint {
    pub grip: [f64; 3],
    pub can: [f64; 3],
    pub phase: Phase,
    pub violation: bool,
    /// This step ran from a backup plan (the filter intervened).
    pub backup: bool,
}

/// A box to shade, as its 8 corners (world frame).
pub type Corners = [[f64; 3]; 8];

const W: f64 = 520.0;
const H: f64 = 420.0;
const PAD: f64 = 30.0;

struct View {
    /// World window: (u_min, u_max), (v_min, v_max) and which world axes u and v are.
    u: (f64, f64),
    v: (f64, f64),
    ax: (usize, usize),
    x0: f64,
}

impl View {
    fn scale(&self) -> f64 {
        ((W - 2.0 * PAD) / (self.u.1 - self.u.0)).min((H - 2.0 * PAD) / (self.v.1 - self.v.0))
    }
    fn map(&self, p: &[f64; 3]) -> (f64, f64) {
        let s = self.scale();
        (
            self.x0 + PAD + (p[self.ax.0] - self.u.0) * s,
            H - PAD - (p[self.ax.1] - self.v.0) * s,
        )
    }
}

/// Corners of a box (world frame).
fn corners(b: &ObstacleBox) -> Vec<[f64; 3]> {
    let r = crate::obstacles::quat_to_mat(b.rotation);
    let mut out = Vec::with_capacity(8);
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                let l = [sx * b.half_extents[0], sy * b.half_extents[1], sz * b.half_extents[2]];
                out.push(std::array::from_fn(|i| {
                    b.center[i] + r[3 * i] * l[0] + r[3 * i + 1] * l[1] + r[3 * i + 2] * l[2]
                }));
            }
        }
    }
    out
}

/// Convex hull (monotone chain) of 2-D points.
fn hull(mut p: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut lower: Vec<(f64, f64)> = Vec::new();
    for &q in &p {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<(f64, f64)> = Vec::new();
    for &q in p.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

fn color(name: &str) -> &'static str {
    if name.starts_with("clutter:") {
        "#c0504d"
    } else if name.starts_with("bin1:") {
        "#b8a07e"
    } else if name.starts_with("bin2:") {
        "#7e8fb8"
    } else {
        "#dddddd"
    }
}

/// The SVG of an episode: `boxes` (the floor is left out), `path` in time order, a title,
/// and `certified` boxes to shade (none: nothing shaded).
pub fn episode_svg(title: &str, boxes: &[ObstacleBox], path: &[PathPoint], certified: &[Corners]) -> String {
    let top = View {
        u: (-0.6, 0.4),
        v: (-0.6, 0.6),
        ax: (0, 1),
        x0: 0.0,
    };
    let side = View {
        u: (-0.6, 0.6),
        v: (0.75, 1.35),
        ax: (1, 2),
        x0: W,
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" viewBox=\"0 0 {} {}\" font-family=\"sans-serif\" font-size=\"12\">",
        2.0 * W,
        H + 20.0,
        2.0 * W,
        H + 20.0
    );
    let _ = writeln!(s, "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>");
    let esc = |t: &str| t.replace('&', "&amp;").replace('<', "&lt;");
    let _ = writeln!(
        s,
        "<text x=\"{PAD}\" y=\"16\">{} (top view x-y | side view y-z)</text>",
        esc(title)
    );
    if !certified.is_empty() || path.iter().any(|p| p.backup) {
        let _ = writeln!(
            s,
            "<text x=\"{PAD}\" y=\"{:.0}\" fill=\"#555\">green: certified boxes ({}); purple: steps run from backup plans, a diamond where each run starts; red: monitor violations</text>",
            H + 14.0,
            certified.len()
        );
    }
    for view in [&top, &side] {
        for c in certified {
            let pts = hull(c.iter().map(|p| view.map(p)).collect());
            let d: Vec<String> = pts.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
            let _ = writeln!(
                s,
                "<polygon class=\"certified\" points=\"{}\" fill=\"#2ca02c\" fill-opacity=\"0.06\" stroke=\"none\"/>",
                d.join(" ")
            );
        }
        for b in boxes.iter().filter(|b| b.name != "floor") {
            let pts = hull(corners(b).iter().map(|c| view.map(c)).collect());
            let d: Vec<String> = pts.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
            let _ = writeln!(
                s,
                "<polygon class=\"obstacle\" points=\"{}\" fill=\"{}\" fill-opacity=\"0.5\" stroke=\"#555\" stroke-width=\"0.5\"><title>{}</title></polygon>",
                d.join(" "),
                color(&b.name),
                esc(&b.name)
            );
        }
        // Paths: the can (grey), the grip site by phase, violations on top.
        let poly = |pts: Vec<(f64, f64)>, stroke: &str, class: &str, width: f64| -> String {
            let d: Vec<String> = pts.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
            format!("<polyline class=\"{class}\" points=\"{}\" fill=\"none\" stroke=\"{stroke}\" stroke-width=\"{width}\"/>\n", d.join(" "))
        };
        s.push_str(&poly(
            path.iter().map(|p| view.map(&p.can)).collect(),
            "#777",
            "can",
            2.0,
        ));
        for (phase, c) in [(Phase::Pick, "#1f77b4"), (Phase::Place, "#ff7f0e")] {
            let pts: Vec<(f64, f64)> = path
                .iter()
                .filter(|p| p.phase == phase)
                .map(|p| view.map(&p.grip))
                .collect();
            if !pts.is_empty() {
                s.push_str(&poly(pts, c, "grip", 1.5));
            }
        }
        // Backup runs: consecutive backup steps as one purple polyline, a diamond at each start.
        let mut k = 0;
        while k < path.len() {
            if !path[k].backup {
                k += 1;
                continue;
            }
            let start = k;
            while k < path.len() && path[k].backup {
                k += 1;
            }
            let from = start.saturating_sub(1);
            s.push_str(&poly(
                path[from..k].iter().map(|p| view.map(&p.grip)).collect(),
                "#9467bd",
                "backup",
                3.0,
            ));
            let (x, y) = view.map(&path[start].grip);
            let _ = writeln!(
                s,
                "<polygon class=\"intervention\" points=\"{:.1},{:.1} {:.1},{:.1} {:.1},{:.1} {:.1},{:.1}\" fill=\"#9467bd\"/>",
                x,
                y - 4.0,
                x + 4.0,
                y,
                x,
                y + 4.0,
                x - 4.0,
                y
            );
        }
        for p in path.iter().filter(|p| p.violation) {
            let (x, y) = view.map(&p.grip);
            let _ = writeln!(
                s,
                "<circle class=\"violation\" cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"3\" fill=\"red\"/>"
            );
        }
        let (bx, by) = view.map(&crate::layout::ROBOT_BASE);
        let _ = writeln!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"10\" height=\"10\" fill=\"black\"/><text x=\"{:.1}\" y=\"{:.1}\">robot base</text>",
            bx - 5.0,
            by - 5.0,
            bx + 8.0,
            by + 4.0
        );
        if let (Some(a), Some(b)) = (path.first(), path.last()) {
            for (p, label) in [(a.can, "can start"), (b.can, "can end")] {
                let (x, y) = view.map(&p);
                let _ = writeln!(s, "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"4\" fill=\"none\" stroke=\"black\"/><text x=\"{:.1}\" y=\"{:.1}\">{label}</text>", x + 5.0, y - 5.0);
            }
        }
    }
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svg_parses_and_holds_every_box_and_path() {
        let boxes = vec![
            ObstacleBox {
                name: "floor".into(),
                center: [0.0, 0.0, -0.05],
                half_extents: [3.0, 3.0, 0.05],
                rotation: [1.0, 0.0, 0.0, 0.0],
            },
            ObstacleBox {
                name: "bin1:floor".into(),
                center: [0.1, -0.25, 0.8],
                half_extents: [0.2, 0.25, 0.02],
                rotation: [1.0, 0.0, 0.0, 0.0],
            },
            ObstacleBox {
                name: "clutter:0".into(),
                center: [0.0, -0.2, 0.85],
                half_extents: [0.02, 0.03, 0.03],
                rotation: [0.92, 0.0, 0.0, 0.39],
            },
        ];
        let path: Vec<PathPoint> = (0..10)
            .map(|k| PathPoint {
                grip: [0.1, -0.2 + 0.05 * k as f64, 1.0],
                can: [0.1, -0.2, 0.86],
                phase: if k < 5 { Phase::Pick } else { Phase::Place },
                violation: k == 7,
                backup: (2..4).contains(&k) || k == 8,
            })
            .collect();
        let cert: Vec<Corners> = (0..3)
            .map(|k| {
                std::array::from_fn(|c| {
                    [
                        0.1 + 0.01 * (c & 1) as f64,
                        -0.2 + 0.05 * k as f64,
                        1.0 + 0.01 * (c >> 1) as f64,
                    ]
                })
            })
            .collect();
        let svg = episode_svg("seed <1>", &boxes, &path, &cert);
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let count = |class: &str| {
            doc.descendants()
                .filter(|n| n.attribute("class") == Some(class))
                .count()
        };
        assert_eq!(count("obstacle"), 4, "two boxes (not the floor) in two views");
        assert_eq!(count("grip"), 4, "pick and place paths in two views");
        assert_eq!(count("violation"), 2);
        assert_eq!(count("backup"), 4, "two backup runs in two views");
        assert_eq!(count("intervention"), 4);
        assert_eq!(count("certified"), 6);
        let plain = episode_svg("x", &boxes, &path[..2], &[]);
        assert!(!plain.contains("class=\"backup\"") && !plain.contains("green:"));
        assert!(svg.contains("seed &lt;1>"));
    }

    #[test]
    fn hull_of_a_square_with_an_inner_point() {
        let h = hull(vec![(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.5, 0.5)]);
        assert_eq!(h.len(), 4);
    }
}
