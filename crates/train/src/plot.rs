//! PNG plots with plotters: the loss curve of a training run. Text is drawn with the bundled
//! DejaVu Sans (`assets/DejaVuSans.ttf`, Bitstream Vera licence beside it) through ab_glyph, so
//! no system font library is needed.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::error::{EvalError, Result};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the bundled font as `sans-serif` once per process.
pub fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(EvalError::Input {
            what: "plot font",
            message: "the bundled DejaVu Sans could not be loaded".into(),
        })
    }
}

/// One named series of (x, y) points.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points; non-finite or non-positive y values are skipped (log scale).
    pub points: &'a [(f64, f64)],
    /// Line colour.
    pub color: RGBColor,
}

/// Draws `points` as a line of `color` with a dot of `radius` pixels at each point, named
/// `label` in the legend.
pub fn draw_marked_line<DB, X, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    points: &[(f64, f64)],
    label: &str,
    color: RGBColor,
    radius: i32,
) -> std::result::Result<(), String>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    chart
        .draw_series(LineSeries::new(
            points.iter().copied(),
            color.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    chart
        .draw_series(
            points
                .iter()
                .map(|&p| Circle::new(p, radius, color.filled())),
        )
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Draws the legend: at `position` (plotters' default where `None`), on white at `opacity`,
/// with a black border.
pub fn draw_legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: Option<SeriesLabelPosition>,
    opacity: f64,
) -> std::result::Result<(), String>
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate,
{
    let mut legend = chart.configure_series_labels();
    if let Some(position) = position {
        legend.position(position);
    }
    legend
        .background_style(WHITE.mix(opacity))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())
}

/// Draws a training-loss curve per epoch (`validation`, where given, beside it) into the PNG
/// `path`, written under a temporary name beside it and renamed into place.
pub fn loss_curve_png(
    path: &Path,
    title: &str,
    train: &[(f64, f64)],
    validation: Option<&[(f64, f64)]>,
) -> Result<()> {
    let mut series = vec![Series {
        label: "train",
        points: train,
        color: BLUE,
    }];
    if let Some(points) = validation {
        series.push(Series {
            label: "validation",
            points,
            color: RED,
        });
    }
    let tmp = path.with_extension(format!("tmp-{}.png", std::process::id()));
    line_chart_png(&tmp, title, "epoch", "loss", &series)?;
    std::fs::rename(&tmp, path).map_err(|e| EvalError::io(path, "rename into place", e))
}

/// Draws `series` against a shared x axis (`x_label`) and a logarithmic y axis into a PNG.
pub fn line_chart_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<()> {
    register_font()?;
    let fail = |e: String| EvalError::Input {
        what: "plot",
        message: format!("{}: {e}", path.display()),
    };
    let usable = |s: &Series<'_>| -> Vec<(f64, f64)> {
        s.points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite() && *y > 0.0)
            .collect()
    };
    let all: Vec<(f64, f64)> = series.iter().flat_map(usable).collect();
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in &all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if all.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.1, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 * 1.01 {
        y1 = y0 * 2.0;
        y0 /= 2.0;
    }
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, (y0 * 0.9..y1 * 1.1).log_scale())
        .map_err(|e| fail(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| fail(e.to_string()))?;
    for s in series {
        draw_marked_line(&mut chart, &usable(s), s.label, s.color, 3).map_err(&fail)?;
    }
    draw_legend(&mut chart, None, 0.8).map_err(&fail)?;
    root.present().map_err(|e| fail(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_curve_png_is_written_with_the_bundled_font() {
        let dir = crate::testing::TempDir::new("plot");
        let path = dir.path().join("loss.png");
        let train = [(1.0, 1.0), (2.0, 0.5), (3.0, 0.3)];
        let val = [(1.0, 1.2), (3.0, 0.4)];
        loss_curve_png(&path, "loss", &train, Some(&val)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(bytes.len() > 2000, "{} bytes", bytes.len());
    }
}
