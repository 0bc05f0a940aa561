//! PNG charts of evaluation results (plotters, text in the bundled DejaVu Sans registered by
//! [`crate::plot::register_font`]): grouped bars of success rates with confidence whiskers
//! (`poco ablate`, Table I), success against sampling steps (Fig. 7a), and the linear line and
//! point charts of `poco analyze` (Figs. 7b, 7c, 8).

use std::path::Path;

use plotters::prelude::*;

use crate::error::{EvalError, Result};
use crate::plot::{draw_legend, draw_marked_line, register_font};

/// Colours of successive series (Tableau 10).
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// One bar: a value in [0, 1] and an optional interval drawn as a whisker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bar {
    /// Height.
    pub value: f64,
    /// Whisker `[low, high]`.
    pub interval: Option<[f64; 2]>,
}

/// One series of a grouped bar chart: a label and one bar per group (`None`: missing).
pub struct BarSeries<'a> {
    /// Legend label.
    pub label: &'a str,
    /// One entry per group.
    pub bars: Vec<Option<Bar>>,
}

fn plot_error(path: &Path) -> impl Fn(String) -> EvalError + '_ {
    move |e| EvalError::Input {
        what: "chart",
        message: format!("{}: {e}", path.display()),
    }
}

/// A chart on `root` with `title` and the label areas both charts use.
fn titled<'a, 'b, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, plotters::coord::Shift>,
    title: &'b str,
) -> ChartBuilder<'a, 'b, DB> {
    let mut builder = ChartBuilder::on(root);
    builder
        .caption(title, ("sans-serif", 22))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(56);
    builder
}

/// Draws grouped bars (one group per entry of `groups`, one bar per series in each) of values
/// in [0, 1] into a PNG.
pub fn grouped_bars_png(
    path: &Path,
    title: &str,
    y_label: &str,
    groups: &[String],
    series: &[BarSeries<'_>],
) -> Result<()> {
    register_font()?;
    let fail = plot_error(path);
    let n = groups.len().max(1);
    let width = 240 + 90 * n as u32 * series.len().max(1) as u32 / 2;
    let root = BitMapBackend::new(path, (width.clamp(640, 1600), 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let mut chart = titled(&root, title)
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), 0f64..1.05f64)
        .map_err(|e| fail(e.to_string()))?;
    let names = groups.to_vec();
    let formatter = move |x: &f64| {
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 {
            names.get(i as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n + 2)
        .x_label_formatter(&formatter)
        .y_desc(y_label)
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| fail(e.to_string()))?;
    let k = series.len().max(1) as f64;
    let slot = 0.8 / k;
    for (si, s) in series.iter().enumerate() {
        let color = PALETTE[si % PALETTE.len()];
        let x_of = |g: usize| g as f64 - 0.4 + slot * si as f64;
        let rects = s.bars.iter().enumerate().filter_map(|(g, b)| {
            b.map(|b| {
                let x0 = x_of(g) + 0.1 * slot;
                Rectangle::new(
                    [(x0, 0.0), (x0 + 0.8 * slot, b.value.clamp(0.0, 1.0))],
                    color.filled(),
                )
            })
        });
        chart
            .draw_series(rects)
            .map_err(|e| fail(e.to_string()))?
            .label(s.label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], color.filled()));
        let whiskers = s.bars.iter().enumerate().filter_map(|(g, b)| {
            let b = (*b)?;
            let [lo, hi] = b.interval?;
            let xc = x_of(g) + 0.5 * slot;
            Some(PathElement::new(
                vec![(xc, lo.clamp(0.0, 1.0)), (xc, hi.clamp(0.0, 1.0))],
                BLACK.stroke_width(2),
            ))
        });
        chart
            .draw_series(whiskers)
            .map_err(|e| fail(e.to_string()))?;
    }
    draw_legend(&mut chart, Some(SeriesLabelPosition::UpperRight), 0.85).map_err(&fail)?;
    root.present().map_err(|e| fail(e.to_string()))?;
    Ok(())
}

/// One line of [`steps_chart_png`]: (sampling steps, success rate) points.
pub struct StepSeries<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points (steps ≥ 1, success in [0, 1]).
    pub points: Vec<(f64, f64)>,
}

/// Success rate against sampling steps (logarithmic x axis), one line per series (Fig. 7a).
pub fn steps_chart_png(path: &Path, title: &str, series: &[StepSeries<'_>]) -> Result<()> {
    register_font()?;
    let fail = plot_error(path);
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let x_max = xs.clone().fold(2.0f64, f64::max);
    let x_min = xs.fold(x_max, f64::min).clamp(1.0, x_max);
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let mut chart = titled(&root, title)
        .build_cartesian_2d((x_min * 0.9..x_max * 1.1).log_scale(), 0f64..1.05f64)
        .map_err(|e| fail(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("sampling steps")
        .y_desc("success rate")
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| fail(e.to_string()))?;
    for (si, s) in series.iter().enumerate() {
        let color = PALETTE[si % PALETTE.len()];
        let mut points = s.points.clone();
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        draw_marked_line(&mut chart, &points, s.label, color, 4).map_err(&fail)?;
    }
    draw_legend(&mut chart, Some(SeriesLabelPosition::LowerRight), 0.85).map_err(&fail)?;
    root.present().map_err(|e| fail(e.to_string()))?;
    Ok(())
}

/// One named series of [`lines_png`]: points joined by a line (`joined`) or drawn as dots.
pub struct PointSeries<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points; non-finite ones are left out.
    pub points: Vec<(f64, f64)>,
    /// Join the points with a line (else dots only).
    pub joined: bool,
}

/// The range of `values` with a margin, never empty.
fn padded_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    lo - pad..hi + pad
}

/// Line or point series on linear axes that fit the data, one colour each, into a PNG
/// (`poco analyze`).
pub fn lines_png(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[PointSeries<'_>],
) -> Result<()> {
    register_font()?;
    let fail = plot_error(path);
    let finite = |s: &PointSeries<'_>| -> Vec<(f64, f64)> {
        s.points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect()
    };
    let all: Vec<(f64, f64)> = series.iter().flat_map(finite).collect();
    let xr = padded_range(all.iter().map(|p| p.0));
    let yr = padded_range(all.iter().map(|p| p.1));
    let root = BitMapBackend::new(path, (800, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let mut chart = titled(&root, title)
        .build_cartesian_2d(xr, yr)
        .map_err(|e| fail(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| fail(e.to_string()))?;
    for (si, s) in series.iter().enumerate() {
        let color = PALETTE[si % PALETTE.len()];
        let points = finite(s);
        if s.joined {
            draw_marked_line(&mut chart, &points, s.label, color, 3).map_err(&fail)?;
        } else {
            chart
                .draw_series(
                    points
                        .iter()
                        .map(|&p| Circle::new(p, 3, color.mix(0.6).filled())),
                )
                .map_err(|e| fail(e.to_string()))?
                .label(s.label)
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
        }
    }
    draw_legend(&mut chart, Some(SeriesLabelPosition::UpperRight), 0.85).map_err(&fail)?;
    root.present().map_err(|e| fail(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn is_png(path: &Path) -> bool {
        std::fs::read(path).is_ok_and(|b| b.len() > 2000 && b[..8] == *b"\x89PNG\r\n\x1a\n")
    }

    #[test]
    fn grouped_bar_chart_with_missing_bars_is_a_png() {
        let dir = crate::testing::TempDir::new("bars");
        let path = dir.path().join("bars.png");
        let bar = |v: f64| {
            Some(Bar {
                value: v,
                interval: Some([v - 0.1, v + 0.1]),
            })
        };
        grouped_bars_png(
            &path,
            "success",
            "success rate",
            &["plug-insert".into(), "nut-square".into()],
            &[
                BarSeries {
                    label: "PoCoDP3",
                    bars: vec![bar(0.8), bar(0.7)],
                },
                BarSeries {
                    label: "DP3",
                    bars: vec![bar(0.4), None],
                },
            ],
        )
        .unwrap();
        assert!(is_png(&path));
    }

    #[test]
    fn line_and_point_chart_is_a_png() {
        let dir = crate::testing::TempDir::new("lines");
        let path = dir.path().join("lines.png");
        lines_png(
            &path,
            "paths",
            "x (m)",
            "y (m)",
            &[
                PointSeries {
                    label: "joined",
                    points: vec![(0.0, -0.5), (1.0, 0.25), (2.0, f64::NAN)],
                    joined: true,
                },
                PointSeries {
                    label: "dots",
                    points: vec![(0.5, 0.0), (1.5, 0.1)],
                    joined: false,
                },
            ],
        )
        .unwrap();
        assert!(is_png(&path));
    }

    #[test]
    fn steps_chart_is_a_png() {
        let dir = crate::testing::TempDir::new("steps");
        let path = dir.path().join("steps.png");
        steps_chart_png(
            &path,
            "success vs steps",
            &[StepSeries {
                label: "a",
                points: vec![(1.0, 0.2), (5.0, 0.8), (15.0, 0.9)],
            }],
        )
        .unwrap();
        assert!(is_png(&path));
    }
}
