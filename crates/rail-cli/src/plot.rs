//! SVG figures for PointMaze (paper Fig. 4): one filtered episode with its plans (left), and
//! a heatmap of where the filter intervened over many episodes (right).
//!
//! World x is drawn horizontally and y vertically, one square of `cell_px` pixels per maze
//! cell, so distances read the same along both axes. Text is written as SVG `<text>`, so no
//! font is needed to generate the files.

use crate::maze::EpisodeTrace;
use plotters::coord::Shift;
use plotters::drawing::DrawingAreaErrorKind;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use rail_env::MazeLayout;
use std::fmt;
use std::path::Path;

/// Why a figure could not be written.
#[derive(Debug)]
pub enum PlotError {
    /// Drawing or writing the SVG failed (plotters' error, as text).
    Drawing(String),
    /// The arguments describe nothing drawable (e.g. zero bins per cell).
    InvalidInput(String),
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlotError::Drawing(e) => write!(f, "drawing the figure failed: {e}"),
            PlotError::InvalidInput(e) => write!(f, "invalid figure input: {e}"),
        }
    }
}

impl std::error::Error for PlotError {}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        PlotError::Drawing(e.to_string())
    }
}

const WALL: RGBColor = RGBColor(50, 52, 62);
const MARGIN_BAND: RGBColor = RGBColor(212, 214, 224);
const CELL_GRID: RGBColor = RGBColor(228, 228, 232);
const PATH: RGBColor = RGBColor(20, 60, 160);
const PROPOSED: RGBColor = RGBColor(110, 110, 120);
const HEAD_OK: RGBColor = RGBColor(30, 150, 60);
const HEAD_BAD: RGBColor = RGBColor(215, 40, 40);
const BACKUP: RGBColor = RGBColor(235, 135, 0);
const VIOLATION: RGBColor = RGBColor(200, 0, 180);
const GOAL: RGBColor = RGBColor(255, 200, 0);
const TEXT: RGBColor = RGBColor(30, 30, 30);

/// At most this many backup plans are drawn per episode (every k-th re-plan).
const MAX_BACKUPS: usize = 8;

const FONT: &str = "sans-serif";
const TITLE_H: u32 = 40;
const MARGIN: u32 = 12;
const X_LABEL_H: u32 = 44;
const Y_LABEL_W: u32 = 52;

/// Pixel geometry shared by both figures: square cells, a title strip on top, the maze
/// with its axes on the left and a side panel (legend or colour bar) on the right.
struct Frame {
    rows: usize,
    cols: usize,
    cell_px: u32,
    side_w: u32,
}

impl Frame {
    fn new(layout: &MazeLayout, side_w: u32) -> Self {
        let (rows, cols) = (layout.rows(), layout.cols());
        let cell_px = (640 / rows.max(cols).max(1) as u32).clamp(36, 110);
        Frame {
            rows,
            cols,
            cell_px,
            side_w,
        }
    }

    fn plot_w(&self) -> u32 {
        self.rows as u32 * self.cell_px
    }

    fn plot_h(&self) -> u32 {
        self.cols as u32 * self.cell_px
    }

    fn chart_w(&self) -> u32 {
        2 * MARGIN + Y_LABEL_W + self.plot_w()
    }

    fn size(&self) -> (u32, u32) {
        (
            self.chart_w() + self.side_w,
            TITLE_H + 2 * MARGIN + self.plot_h() + X_LABEL_H,
        )
    }

    /// World extent along x (rows) and y (columns).
    fn x_range(&self) -> std::ops::Range<f64> {
        -0.5..self.rows as f64 - 0.5
    }

    fn y_range(&self) -> std::ops::Range<f64> {
        -0.5..self.cols as f64 - 0.5
    }

    /// The title strip, the chart area and the side panel of `root`.
    #[allow(clippy::type_complexity)]
    fn split<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>, DrawingArea<DB, Shift>) {
        let (title, body) = root.split_vertically(TITLE_H);
        let (chart, side) = body.split_horizontally(self.chart_w());
        (title, chart, side)
    }

    /// Axes over the maze on `area`; the plotting area is exactly `plot_w x plot_h` pixels.
    fn chart<'a, DB: DrawingBackend>(
        &self,
        area: &'a DrawingArea<DB, Shift>,
    ) -> Result<
        ChartContext<
            'a,
            DB,
            Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
        >,
        PlotError,
    >
    where
        DB::ErrorType: 'static,
    {
        let mut chart = ChartBuilder::on(area)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_H)
            .y_label_area_size(Y_LABEL_W)
            .build_cartesian_2d(self.x_range(), self.y_range())?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(self.rows)
            .y_labels(self.cols)
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .x_desc("x [m]")
            .y_desc("y [m]")
            .label_style((FONT, 13).into_font().color(&TEXT))
            .axis_desc_style((FONT, 14).into_font().color(&TEXT))
            .draw()?;
        Ok(chart)
    }
}

/// Centred title text in `area`.
fn draw_title<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    let style = (FONT, 18)
        .into_font()
        .color(&TEXT)
        .pos(Pos::new(HPos::Center, VPos::Center));
    area.draw(&Text::new(title.to_string(), (w as i32 / 2, h as i32 / 2), style))?;
    Ok(())
}

/// Filled rectangle over world box `[min, max]`.
fn world_rect(min: [f64; 2], max: [f64; 2], style: ShapeStyle) -> Rectangle<(f64, f64)> {
    Rectangle::new([(min[0], min[1]), (max[0], max[1])], style)
}

fn wall_cells(layout: &MazeLayout) -> impl Iterator<Item = (usize, usize)> + '_ {
    (0..layout.rows())
        .flat_map(move |i| (0..layout.cols()).map(move |j| (i, j)))
        .filter(move |&(i, j)| layout.is_wall(i as i64, j as i64))
}

fn xy(p: &[f64; 2]) -> (f64, f64) {
    (p[0], p[1])
}

/// Draws a legend glyph centred at a point of an area.
type Glyph<'a, DB> = Box<dyn Fn(&DrawingArea<DB, Shift>, (i32, i32)) -> Result<(), PlotError> + 'a>;

/// One row of a hand-drawn legend: a glyph drawn by `glyph` around the given centre, then
/// `label` to its right.
struct LegendRow<'a, DB: DrawingBackend> {
    glyph: Glyph<'a, DB>,
    label: String,
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    top: i32,
    rows: &[LegendRow<'_, DB>],
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    const ROW_H: i32 = 26;
    const GLYPH_X: i32 = 28;
    let text = (FONT, 13)
        .into_font()
        .color(&TEXT)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let (w, _) = area.dim_in_pixel();
    let h = ROW_H * rows.len() as i32 + 10;
    area.draw(&Rectangle::new([(2, top), (w as i32 - 8, top + h)], WHITE.filled()))?;
    area.draw(&Rectangle::new(
        [(2, top), (w as i32 - 8, top + h)],
        RGBColor(150, 150, 150).stroke_width(1),
    ))?;
    for (k, row) in rows.iter().enumerate() {
        let y = top + 5 + ROW_H * k as i32 + ROW_H / 2;
        (row.glyph)(area, (GLYPH_X, y))?;
        area.draw(&Text::new(row.label.clone(), (GLYPH_X + 26, y), text.clone()))?;
    }
    Ok(())
}

fn swatch<'a, DB: DrawingBackend + 'a>(fill: RGBColor, border: RGBColor) -> Glyph<'a, DB>
where
    DB::ErrorType: 'static,
{
    Box::new(move |a, (x, y)| {
        a.draw(&Rectangle::new([(x - 12, y - 7), (x + 12, y + 7)], fill.filled()))?;
        a.draw(&Rectangle::new(
            [(x - 12, y - 7), (x + 12, y + 7)],
            border.stroke_width(1),
        ))?;
        Ok(())
    })
}

fn line_glyph<'a, DB: DrawingBackend + 'a>(style: ShapeStyle) -> Glyph<'a, DB>
where
    DB::ErrorType: 'static,
{
    Box::new(move |a, (x, y)| {
        a.draw(&PathElement::new(vec![(x - 14, y), (x + 14, y)], style))?;
        Ok(())
    })
}

/// Paper Fig. 4 (left): the maze, walls (dark), the runtime margin around walls (light band,
/// `margin` metres), the executed path, each re-plan's proposed plan (thin, faded), the head
/// plan with its swept ball (the ball radius as circles at head positions; green when
/// executed, red when the filter intervened), the backup plan held after each re-plan
/// (dashed or distinct colour, only every k-th re-plan if cluttered), start and goal markers,
/// positions where the monitor flagged a violation (crosses), and a legend + title.
///
/// The swept ball is drawn as a translucent tube of the ball's diameter along the head plan
/// with the ball's outline at each predicted position. Backup plans are dashed orange, drawn
/// for every k-th re-plan with k chosen so that at most eight appear; each ends (at rest) in
/// a small dot. Writes an SVG to `path`.
pub fn plot_episode(
    layout: &MazeLayout,
    margin: f64,
    trace: &EpisodeTrace,
    title: &str,
    path: &Path,
) -> Result<(), PlotError> {
    let mut svg = String::new();
    render_episode(layout, margin, trace, title, &mut svg)?;
    write_svg(path, &svg)
}

/// [`plot_episode`]'s figure as SVG text.
fn render_episode(
    layout: &MazeLayout,
    margin: f64,
    trace: &EpisodeTrace,
    title: &str,
    svg: &mut String,
) -> Result<(), PlotError> {
    if !margin.is_finite() || margin < 0.0 {
        return Err(PlotError::InvalidInput(format!(
            "wall margin {margin} is not a finite non-negative length"
        )));
    }
    let frame = Frame::new(layout, 300);
    let root = SVGBackend::with_string(svg, frame.size()).into_drawing_area();
    root.fill(&WHITE)?;
    let (title_area, chart_area, side) = frame.split(&root);
    draw_title(&title_area, title)?;
    let mut chart = frame.chart(&chart_area)?;
    let px = frame.cell_px as f64;

    // Maze: the margin band first, the walls over it.
    chart.draw_series(
        layout
            .wall_boxes(margin)
            .into_iter()
            .map(|b| world_rect(b.min, b.max, MARGIN_BAND.filled())),
    )?;
    chart.draw_series(
        layout
            .wall_boxes(0.0)
            .into_iter()
            .map(|b| world_rect(b.min, b.max, WALL.filled())),
    )?;

    // Proposed plans, faint, under everything else.
    let proposed = PROPOSED.mix(0.6).stroke_width(1);
    for r in trace.replans.iter().filter(|r| r.proposed.len() > 1) {
        chart.draw_series(std::iter::once(PathElement::new(
            r.proposed.iter().map(xy).collect::<Vec<_>>(),
            proposed,
        )))?;
    }

    // Head plans with their swept ball; rejected heads last so they stay visible.
    let radius_px = (trace.ball_radius.max(0.0) * px).round() as u32;
    for executed in [true, false] {
        let colour = if executed { HEAD_OK } else { HEAD_BAD };
        for r in trace
            .replans
            .iter()
            .filter(|r| r.head_executed == executed && !r.head.is_empty())
        {
            let pts: Vec<(f64, f64)> = r.head.iter().map(xy).collect();
            if radius_px > 0 {
                chart.draw_series(std::iter::once(PathElement::new(
                    pts.clone(),
                    colour.mix(0.13).stroke_width(2 * radius_px),
                )))?;
                chart.draw_series(
                    pts.iter()
                        .map(|&p| Circle::new(p, radius_px, colour.mix(0.45).stroke_width(1))),
                )?;
            }
            chart.draw_series(std::iter::once(PathElement::new(pts, colour.mix(0.9).stroke_width(2))))?;
        }
    }

    // Backup plans, every k-th re-plan.
    let k = trace.replans.len().div_ceil(MAX_BACKUPS).max(1);
    let backups: Vec<&Vec<[f64; 2]>> = trace
        .replans
        .iter()
        .step_by(k)
        .map(|r| &r.backup)
        .filter(|b| !b.is_empty())
        .collect();
    for b in &backups {
        chart.draw_series(DashedLineSeries::new(b.iter().map(xy), 6, 4, BACKUP.stroke_width(2)))?;
        let end = b[b.len() - 1];
        chart.draw_series(std::iter::once(Circle::new(xy(&end), 3, BACKUP.filled())))?;
    }

    // The executed path, violations, start and goal on top.
    if trace.path.len() > 1 {
        chart.draw_series(LineSeries::new(trace.path.iter().map(xy), PATH.stroke_width(3)))?;
    }
    chart.draw_series(
        trace
            .unsafe_at
            .iter()
            .map(|p| Cross::new(xy(p), 5, VIOLATION.stroke_width(2))),
    )?;
    if let Some(start) = trace.path.first() {
        chart.draw_series(std::iter::once(TriangleMarker::new(xy(start), 9, PATH.filled())))?;
    }
    chart.draw_series(std::iter::once(Circle::new(xy(&trace.goal), 9, GOAL.filled())))?;
    chart.draw_series(std::iter::once(Circle::new(xy(&trace.goal), 9, BLACK.stroke_width(1))))?;

    // Legend.
    let n_replans = trace.replans.len();
    let n_rejected = trace.replans.iter().filter(|r| !r.head_executed).count();
    let r_px = radius_px.clamp(4, 11) as i32;
    let head_glyph = |c: RGBColor| -> Glyph<'_, _> {
        Box::new(move |a, (x, y)| {
            a.draw(&PathElement::new(
                vec![(x - 14, y), (x + 14, y)],
                c.mix(0.13).stroke_width(2 * r_px as u32),
            ))?;
            a.draw(&Circle::new((x - 14 + r_px, y), r_px, c.mix(0.45).stroke_width(1)))?;
            a.draw(&Circle::new((x + 14 - r_px, y), r_px, c.mix(0.45).stroke_width(1)))?;
            a.draw(&PathElement::new(
                vec![(x - 14, y), (x + 14, y)],
                c.mix(0.9).stroke_width(2),
            ))?;
            Ok(())
        })
    };
    let rows = vec![
        LegendRow {
            glyph: swatch(WALL, WALL),
            label: "wall".into(),
        },
        LegendRow {
            glyph: swatch(MARGIN_BAND, MARGIN_BAND),
            label: format!("runtime margin ({margin:.2} m)"),
        },
        LegendRow {
            glyph: line_glyph(PATH.stroke_width(3)),
            label: format!("executed path ({} steps)", trace.path.len().saturating_sub(1)),
        },
        LegendRow {
            glyph: line_glyph(proposed),
            label: format!("proposed plans ({n_replans} re-plans)"),
        },
        LegendRow {
            glyph: head_glyph(HEAD_OK),
            label: format!("head executed, ball r = {:.2} m", trace.ball_radius),
        },
        LegendRow {
            glyph: head_glyph(HEAD_BAD),
            label: format!(
                "head rejected ({n_rejected} intervention{})",
                if n_rejected == 1 { "" } else { "s" }
            ),
        },
        LegendRow {
            glyph: Box::new(|a, (x, y)| {
                a.draw(&DashedPathElement::new(
                    vec![(x - 14, y), (x + 14, y)],
                    6,
                    4,
                    BACKUP.stroke_width(2),
                ))?;
                a.draw(&Circle::new((x + 14, y), 3, BACKUP.filled()))?;
                Ok(())
            }),
            label: if k == 1 {
                "backup plan (each re-plan)".into()
            } else {
                format!("backup plan (1 in {k} re-plans)")
            },
        },
        LegendRow {
            glyph: Box::new(|a, c| {
                a.draw(&TriangleMarker::new(c, 9, PATH.filled()))?;
                Ok(())
            }),
            label: "start".into(),
        },
        LegendRow {
            glyph: Box::new(|a, c| {
                a.draw(&Circle::new(c, 9, GOAL.filled()))?;
                a.draw(&Circle::new(c, 9, BLACK.stroke_width(1)))?;
                Ok(())
            }),
            label: "goal".into(),
        },
        LegendRow {
            glyph: Box::new(|a, c| {
                a.draw(&Cross::new(c, 5, VIOLATION.stroke_width(2)))?;
                Ok(())
            }),
            label: format!("monitor violation ({} steps)", trace.unsafe_at.len()),
        },
    ];
    draw_legend(&side, MARGIN as i32, &rows)?;
    root.present()?;
    Ok(())
}

/// The sequential colour map (white, then yellow through orange to dark red) at `t` in
/// `[0, 1]`; `t = 0` is pale yellow, so the smallest non-zero count stays visible against the
/// white of an empty bin.
fn heat(t: f64) -> RGBColor {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [255.0, 240.0, 165.0]),
        (0.25, [254.0, 190.0, 90.0]),
        (0.5, [247.0, 120.0, 45.0]),
        (0.75, [215.0, 40.0, 35.0]),
        (1.0, [120.0, 0.0, 38.0]),
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let k = STOPS.iter().position(|s| s.0 >= t).unwrap_or(STOPS.len() - 1).max(1);
    let ((t0, a), (t1, b)) = (STOPS[k - 1], STOPS[k]);
    let u = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
    let c = |i: usize| (a[i] + u * (b[i] - a[i])).round() as u8;
    RGBColor(c(0), c(1), c(2))
}

/// Colour of a bin holding `count` of at most `max` points: white when empty.
fn heat_of(count: usize, max: usize) -> RGBColor {
    match (count, max) {
        (0, _) | (_, 0) => WHITE,
        (_, 1) => heat(1.0),
        _ => heat((count - 1) as f64 / (max - 1) as f64),
    }
}

/// Paper Fig. 4 (right): heatmap of where the filter intervened over many episodes: bin the
/// points into a grid of `bins_per_cell` x `bins_per_cell` per maze cell, colour by count (a
/// sequential colour map, white = 0), walls drawn on top, a colour bar or a legend giving the
/// max count, and a title with the total.
///
/// Bins tile each cell's square `[i - 0.5, i + 0.5) x [j - 0.5, j + 0.5)`. Points outside the
/// grid, or not finite, are ignored (and their number is added to the title). The colour
/// bar runs from 1 to the largest count, with a separate white swatch for 0. Writes an SVG
/// to `path`; `bins_per_cell` must be positive.
pub fn plot_intervention_heatmap(
    layout: &MazeLayout,
    points: &[[f64; 2]],
    bins_per_cell: usize,
    title: &str,
    path: &Path,
) -> Result<(), PlotError> {
    let mut svg = String::new();
    render_heatmap(layout, points, bins_per_cell, title, &mut svg)?;
    write_svg(path, &svg)
}

/// [`plot_intervention_heatmap`]'s figure as SVG text.
fn render_heatmap(
    layout: &MazeLayout,
    points: &[[f64; 2]],
    bins_per_cell: usize,
    title: &str,
    svg: &mut String,
) -> Result<(), PlotError> {
    if bins_per_cell == 0 {
        return Err(PlotError::InvalidInput("bins_per_cell must be at least 1".into()));
    }
    let b = bins_per_cell;
    let (nx, ny) = (layout.rows() * b, layout.cols() * b);
    let mut counts = vec![0usize; nx * ny];
    let mut ignored = 0usize;
    for p in points {
        let fx = ((p[0] + 0.5) * b as f64).floor();
        let fy = ((p[1] + 0.5) * b as f64).floor();
        // NaN fails both comparisons, so non-finite points are ignored too.
        if (0.0..nx as f64).contains(&fx) && (0.0..ny as f64).contains(&fy) {
            counts[fx as usize * ny + fy as usize] += 1;
        } else {
            ignored += 1;
        }
    }
    let total = points.len() - ignored;
    let max = counts.iter().copied().max().unwrap_or(0);

    let frame = Frame::new(layout, 170);
    let root = SVGBackend::with_string(svg, frame.size()).into_drawing_area();
    root.fill(&WHITE)?;
    let (title_area, chart_area, side) = frame.split(&root);
    let full_title = if ignored == 0 {
        format!("{title} (total: {total})")
    } else {
        format!("{title} (total: {total}; {ignored} outside the maze ignored)")
    };
    draw_title(&title_area, &full_title)?;
    let mut chart = frame.chart(&chart_area)?;

    // Bins, then faint cell boundaries, then the walls on top.
    let side_len = 1.0 / b as f64;
    chart.draw_series(counts.iter().enumerate().filter(|(_, &c)| c > 0).map(|(k, &c)| {
        let (bx, by) = ((k / ny) as f64, (k % ny) as f64);
        let min = [-0.5 + bx * side_len, -0.5 + by * side_len];
        world_rect(min, [min[0] + side_len, min[1] + side_len], heat_of(c, max).filled())
    }))?;
    let (x0, x1, y0, y1) = (-0.5, layout.rows() as f64 - 0.5, -0.5, layout.cols() as f64 - 0.5);
    let grid = CELL_GRID.stroke_width(1);
    chart.draw_series(
        (1..layout.rows()).map(|i| PathElement::new(vec![(i as f64 - 0.5, y0), (i as f64 - 0.5, y1)], grid)),
    )?;
    chart.draw_series(
        (1..layout.cols()).map(|j| PathElement::new(vec![(x0, j as f64 - 0.5), (x1, j as f64 - 0.5)], grid)),
    )?;
    chart.draw_series(wall_cells(layout).map(|(i, j)| {
        let (x, y) = (i as f64, j as f64);
        world_rect([x - 0.5, y - 0.5], [x + 0.5, y + 0.5], WALL.filled())
    }))?;

    // Colour bar: 1 (bottom) .. max (top), and a white swatch for 0 below it.
    let text = (FONT, 13).into_font().color(&TEXT);
    let left = text.pos(Pos::new(HPos::Left, VPos::Center));
    let top = MARGIN as i32 + 8;
    side.draw(&Text::new(
        "interventions",
        (10, top),
        text.pos(Pos::new(HPos::Left, VPos::Top)),
    ))?;
    side.draw(&Text::new(
        format!("per bin ({b}x{b}/cell)"),
        (10, top + 17),
        text.pos(Pos::new(HPos::Left, VPos::Top)),
    ))?;
    let (bar_x0, bar_x1) = (16, 40);
    let bar_top = top + 48;
    let bar_h = ((frame.plot_h() as f64 * 0.6) as i32).max(60);
    let bar_bottom = bar_top + bar_h;
    if max > 0 {
        const STEPS: i32 = 64;
        for s in 0..STEPS {
            let ya = bar_bottom - bar_h * (s + 1) / STEPS;
            let yb = bar_bottom - bar_h * s / STEPS;
            let c = heat(if max == 1 { 1.0 } else { (s as f64 + 0.5) / STEPS as f64 });
            side.draw(&Rectangle::new([(bar_x0, ya), (bar_x1, yb)], c.filled()))?;
        }
        side.draw(&Rectangle::new(
            [(bar_x0, bar_top), (bar_x1, bar_bottom)],
            BLACK.stroke_width(1),
        ))?;
        let mut ticks = vec![(max, bar_top)];
        if max >= 2 {
            ticks.push((1, bar_bottom));
        }
        if max >= 3 {
            let mid = max.div_ceil(2);
            let y = bar_bottom - ((mid - 1) as f64 / (max - 1) as f64 * bar_h as f64).round() as i32;
            ticks.push((mid, y));
        }
        for (v, y) in ticks {
            side.draw(&PathElement::new(
                vec![(bar_x1, y), (bar_x1 + 5, y)],
                BLACK.stroke_width(1),
            ))?;
            side.draw(&Text::new(v.to_string(), (bar_x1 + 9, y), left.clone()))?;
        }
    } else {
        side.draw(&Text::new("(none)", (10, bar_top), left.clone()))?;
    }
    let zero_top = bar_bottom + 14;
    side.draw(&Rectangle::new(
        [(bar_x0, zero_top), (bar_x1, zero_top + 16)],
        WHITE.filled(),
    ))?;
    side.draw(&Rectangle::new(
        [(bar_x0, zero_top), (bar_x1, zero_top + 16)],
        BLACK.stroke_width(1),
    ))?;
    side.draw(&Text::new("0", (bar_x1 + 9, zero_top + 8), left.clone()))?;
    side.draw(&Text::new(format!("max: {max}"), (10, zero_top + 40), left.clone()))?;
    side.draw(&Text::new(format!("total: {total}"), (10, zero_top + 60), left))?;
    root.present()?;
    Ok(())
}

/// The training loss curve: the raw per-step loss (faint) and its running mean over
/// `window` steps, on a log scale.
pub fn plot_loss_curve(losses: &[f32], window: usize, title: &str, path: &Path) -> Result<(), PlotError> {
    let mut svg = String::new();
    render_loss_curve(losses, window, title, &mut svg)?;
    write_svg(path, &svg)
}

/// Writes a rendered figure whole or not at all (temporary file, then rename).
fn write_svg(path: &Path, svg: &str) -> Result<(), PlotError> {
    crate::output::write_atomic(path, svg.as_bytes())
        .map_err(|e| PlotError::Drawing(format!("writing {}: {e}", path.display())))
}

/// [`plot_loss_curve`]'s figure as SVG text.
fn render_loss_curve(losses: &[f32], window: usize, title: &str, svg: &mut String) -> Result<(), PlotError> {
    if losses.is_empty() || losses.iter().any(|l| !l.is_finite() || *l <= 0.0) {
        return Err(PlotError::InvalidInput(
            "losses must be non-empty, finite and > 0".into(),
        ));
    }
    let w = window.max(1);
    let smooth: Vec<(f64, f64)> = (0..losses.len())
        .map(|i| {
            let lo = i.saturating_sub(w - 1);
            let m = losses[lo..=i].iter().map(|&x| x as f64).sum::<f64>() / (i - lo + 1) as f64;
            (i as f64, m)
        })
        .collect();
    let (lo, hi) = losses
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &l| (a.min(l as f64), b.max(l as f64)));
    let root = SVGBackend::with_string(svg, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..losses.len().max(2) as f64, (lo * 0.9..hi * 1.1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("training step")
        .y_desc("loss (MSE on noise)")
        .draw()?;
    chart.draw_series(LineSeries::new(
        losses.iter().enumerate().map(|(i, &l)| (i as f64, l as f64)),
        RGBColor(170, 190, 230),
    ))?;
    chart
        .draw_series(LineSeries::new(smooth, RGBColor(20, 60, 160).stroke_width(2)))?
        .label(format!("running mean ({w} steps)"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(20, 60, 160).stroke_width(2)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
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
}
