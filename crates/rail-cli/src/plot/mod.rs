//! SVG figures: a PointMaze episode with its plans (paper Fig. 4 left, [`episode`]), where the
//! filter intervened over many episodes (Fig. 4 right, [`heatmap`]), training loss curves
//! ([`loss`]). This module holds what they share: errors, colours, the frame, the legend.
//!
//! World x is drawn horizontally and y vertically, one square of `cell_px` pixels per maze
//! cell, so distances read the same along both axes. Text is written as SVG `<text>`, so no
//! font is needed to generate the files.

mod episode;
mod heatmap;
mod loss;
#[cfg(test)]
mod tests;

pub use episode::plot_episode;
pub use heatmap::plot_intervention_heatmap;
pub use loss::plot_loss_curve;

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

pub(super) const WALL: RGBColor = RGBColor(50, 52, 62);
pub(super) const MARGIN_BAND: RGBColor = RGBColor(212, 214, 224);
pub(super) const CELL_GRID: RGBColor = RGBColor(228, 228, 232);
pub(super) const PATH: RGBColor = RGBColor(20, 60, 160);
pub(super) const PROPOSED: RGBColor = RGBColor(110, 110, 120);
pub(super) const HEAD_OK: RGBColor = RGBColor(30, 150, 60);
pub(super) const HEAD_BAD: RGBColor = RGBColor(215, 40, 40);
pub(super) const BACKUP: RGBColor = RGBColor(235, 135, 0);
pub(super) const VIOLATION: RGBColor = RGBColor(200, 0, 180);
pub(super) const GOAL: RGBColor = RGBColor(255, 200, 0);
pub(super) const TEXT: RGBColor = RGBColor(30, 30, 30);

/// At most this many backup plans are drawn per episode (every k-th re-plan).
pub(super) const MAX_BACKUPS: usize = 8;

pub(super) const FONT: &str = "sans-serif";
pub(super) const TITLE_H: u32 = 40;
pub(super) const MARGIN: u32 = 12;
pub(super) const X_LABEL_H: u32 = 44;
pub(super) const Y_LABEL_W: u32 = 52;

/// Pixel geometry shared by both figures: square cells, a title strip on top, the maze
/// with its axes on the left and a side panel (legend or colour bar) on the right.
pub(super) struct Frame {
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) cell_px: u32,
    pub(super) side_w: u32,
}

impl Frame {
    pub(super) fn new(layout: &MazeLayout, side_w: u32) -> Self {
        let (rows, cols) = (layout.rows(), layout.cols());
        let cell_px = (640 / rows.max(cols).max(1) as u32).clamp(36, 110);
        Frame {
            rows,
            cols,
            cell_px,
            side_w,
        }
    }

    pub(super) fn plot_w(&self) -> u32 {
        self.rows as u32 * self.cell_px
    }

    pub(super) fn plot_h(&self) -> u32 {
        self.cols as u32 * self.cell_px
    }

    pub(super) fn chart_w(&self) -> u32 {
        2 * MARGIN + Y_LABEL_W + self.plot_w()
    }

    pub(super) fn size(&self) -> (u32, u32) {
        (
            self.chart_w() + self.side_w,
            TITLE_H + 2 * MARGIN + self.plot_h() + X_LABEL_H,
        )
    }

    /// World extent along x (rows) and y (columns).
    pub(super) fn x_range(&self) -> std::ops::Range<f64> {
        -0.5..self.rows as f64 - 0.5
    }

    pub(super) fn y_range(&self) -> std::ops::Range<f64> {
        -0.5..self.cols as f64 - 0.5
    }

    /// The title strip, the chart area and the side panel of `root`.
    #[allow(clippy::type_complexity)]
    pub(super) fn split<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>, DrawingArea<DB, Shift>) {
        let (title, body) = root.split_vertically(TITLE_H);
        let (chart, side) = body.split_horizontally(self.chart_w());
        (title, chart, side)
    }

    /// Axes over the maze on `area`; the plotting area is exactly `plot_w x plot_h` pixels.
    pub(super) fn chart<'a, DB: DrawingBackend>(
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
pub(super) fn draw_title<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str) -> Result<(), PlotError>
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
pub(super) fn world_rect(min: [f64; 2], max: [f64; 2], style: ShapeStyle) -> Rectangle<(f64, f64)> {
    Rectangle::new([(min[0], min[1]), (max[0], max[1])], style)
}

pub(super) fn wall_cells(layout: &MazeLayout) -> impl Iterator<Item = (usize, usize)> + '_ {
    (0..layout.rows())
        .flat_map(move |i| (0..layout.cols()).map(move |j| (i, j)))
        .filter(move |&(i, j)| layout.is_wall(i as i64, j as i64))
}

pub(super) fn xy(p: &[f64; 2]) -> (f64, f64) {
    (p[0], p[1])
}

/// Draws a legend glyph centred at a point of an area.
type Glyph<'a, DB> = Box<dyn Fn(&DrawingArea<DB, Shift>, (i32, i32)) -> Result<(), PlotError> + 'a>;

/// One row of a hand-drawn legend: a glyph drawn by `glyph` around the given centre, then
/// `label` to its right.
pub(super) struct LegendRow<'a, DB: DrawingBackend> {
    pub(super) glyph: Glyph<'a, DB>,
    pub(super) label: String,
}

pub(super) fn draw_legend<DB: DrawingBackend>(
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

pub(super) fn swatch<'a, DB: DrawingBackend + 'a>(fill: RGBColor, border: RGBColor) -> Glyph<'a, DB>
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

pub(super) fn line_glyph<'a, DB: DrawingBackend + 'a>(style: ShapeStyle) -> Glyph<'a, DB>
where
    DB::ErrorType: 'static,
{
    Box::new(move |a, (x, y)| {
        a.draw(&PathElement::new(vec![(x - 14, y), (x + 14, y)], style))?;
        Ok(())
    })
}

/// Writes a rendered figure whole or not at all (temporary file, then rename).
pub(super) fn write_svg(path: &Path, svg: &str) -> Result<(), PlotError> {
    crate::output::write_atomic(path, svg.as_bytes())
        .map_err(|e| PlotError::Drawing(format!("writing {}: {e}", path.display())))
}
