//! Training loss curves.

use super::*;

/// The training loss curve: the raw per-step loss (faint) and its running mean over
/// `window` steps, on a log scale, the loss axis labelled `y_desc` (what the policy minimises).
pub fn plot_loss_curve(losses: &[f32], window: usize, title: &str, y_desc: &str, path: &Path) -> Result<(), PlotError> {
    let mut svg = String::new();
    render_loss_curve(losses, window, title, y_desc, &mut svg)?;
    write_svg(path, &svg)
}

/// [`plot_loss_curve`]'s figure as SVG text.
fn render_loss_curve(
    losses: &[f32],
    window: usize,
    title: &str,
    y_desc: &str,
    svg: &mut String,
) -> Result<(), PlotError> {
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
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(0f64..losses.len().max(2) as f64, (lo * 0.9..hi * 1.1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("training step")
        .y_desc(y_desc)
        .x_label_formatter(&|x| format!("{}", x.round() as i64))
        .y_label_formatter(&|y| tick(*y))
        .label_style(("sans-serif", 14))
        .draw()?;
    chart
        .draw_series(LineSeries::new(
            losses.iter().enumerate().map(|(i, &l)| (i as f64, l as f64)),
            RGBColor(170, 190, 230),
        ))?
        .label("loss of each step")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(170, 190, 230)));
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

/// A loss-axis tick with three significant digits and no float noise (`0.0123`, `1.5e-5`).
fn tick(y: f64) -> String {
    if y == 0.0 || !y.is_finite() {
        return format!("{y}");
    }
    let e = y.abs().log10().floor();
    if (-3.0..4.0).contains(&e) {
        let decimals = (2.0 - e).max(0.0) as usize;
        let s = format!("{y:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        format!("{y:.2e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_short_and_exact() {
        assert_eq!(tick(0.1), "0.1");
        assert_eq!(tick(0.0123456), "0.0123");
        assert_eq!(tick(1.5), "1.5");
        assert_eq!(tick(250.0), "250");
        assert_eq!(tick(1.5e-5), "1.50e-5");
        assert_eq!(tick(0.30000000000000004), "0.3");
    }

    #[test]
    fn the_curve_names_its_loss_and_both_lines() {
        let losses: Vec<f32> = (1..200).map(|i| 1.0 / i as f32).collect();
        let mut svg = String::new();
        render_loss_curve(&losses, 50, "ACT on data", "loss (L1 + KL weight x KL)", &mut svg).unwrap();
        for text in [
            "ACT on data",
            "loss (L1 + KL weight x KL)",
            "loss of each step",
            "running mean (50 steps)",
        ] {
            assert!(svg.contains(text), "{text} missing");
        }
        assert!(render_loss_curve(&[0.5, f32::NAN], 50, "t", "y", &mut String::new()).is_err());
    }
}
