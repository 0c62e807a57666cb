//! Where the filter intervened over many episodes (paper Fig. 4 right).

use super::*;

/// The sequential colour map (white, then yellow through orange to dark red) at `t` in
/// `[0, 1]`; `t = 0` is pale yellow, so the smallest non-zero count stays visible against the
/// white of an empty bin.
pub(super) fn heat(t: f64) -> RGBColor {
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
pub(super) fn heat_of(count: usize, max: usize) -> RGBColor {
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
