//! Training loss curves.

use super::*;

/// The training loss curve: the raw per-step loss (faint) and its running mean over
/// `window` steps, on a log scale.
pub fn plot_loss_curve(losses: &[f32], window: usize, title: &str, path: &Path) -> Result<(), PlotError> {
    let mut svg = String::new();
    render_loss_curve(losses, window, title, &mut svg)?;
    write_svg(path, &svg)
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
