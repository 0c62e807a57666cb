//! One episode with its proposed plans, head plans and backup plans (paper Fig. 4 left).

use super::*;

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
