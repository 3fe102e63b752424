//! decswarm's figures: line charts with one-standard-deviation error bars, time series and
//! x–y paths (trajectories), each written as PNG and SVG from one description.
//!
//! Text in the PNGs is drawn with DejaVu Sans, bundled (`assets/`, its licence beside it),
//! so no system font library is needed.

pub mod output;

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{anyhow, Result};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// Lines between the points, a marker on each, and error bars where a point has one.
    LineMarkers,
    /// Lines only (time series, trajectories).
    Line,
    /// Markers only (goals, scatter).
    Markers,
    /// A dashed line (fits, reference curves).
    Dashed,
}

/// One point: x, y and the ends of its error bar (an interval the caller computed, such
/// as a 95 % CI), drawn as given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub err: Option<(f64, f64)>,
}

#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub points: Vec<Point>,
    pub style: Style,
    /// The palette entry to draw in; by default the series' own index.
    pub color: Option<usize>,
}

impl Series {
    pub fn new(label: impl Into<String>, style: Style, points: Vec<Point>) -> Self {
        Series { label: label.into(), points, style, color: None }
    }
    /// A series from (x, y) pairs without error bars.
    pub fn xy(label: impl Into<String>, style: Style, xy: impl IntoIterator<Item = (f64, f64)>) -> Self {
        Series::new(label, style, xy.into_iter().map(|(x, y)| Point { x, y, err: None }).collect())
    }
}

/// A chart. With `x_labels`, the x axis is categorical: x = i sits under `x_labels[i]`.
#[derive(Clone, Debug, Default)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub log_y: bool,
    /// Horizontal reference lines: (y, label).
    pub hlines: Vec<(f64, String)>,
    pub x_labels: Option<Vec<String>>,
    /// Same scale on both axes (trajectories).
    pub equal_aspect: bool,
    /// Draw the legend (off for charts with many unlabelled series).
    pub legend: bool,
}

const W: u32 = 900;
const H: u32 = 600;

fn palette(i: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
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
    if i == INK {
        return RGBColor(40, 40, 40);
    }
    C[i % C.len()]
}

/// The palette entry of reference drawings (a formation's outline): near-black, never a
/// series' own colour.
pub const INK: usize = usize::MAX;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

/// Writes `<stem>.png` and `<stem>.svg`; returns both paths.
pub fn draw(chart: &Chart, stem: &Path) -> Result<(PathBuf, PathBuf)> {
    register_font();
    if let Some(d) = stem.parent() {
        output::dir(d)?;
    }
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    // plotters opens its own files: the paths are made free of links first.
    output::fresh(&png)?;
    output::fresh(&svg)?;
    {
        let root = BitMapBackend::new(&png, (W, H)).into_drawing_area();
        render(chart, &root)?;
        root.present().map_err(|e| anyhow!("{}: {e:?}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, (W, H)).into_drawing_area();
        render(chart, &root)?;
        root.present().map_err(|e| anyhow!("{}: {e:?}", svg.display()))?;
    }
    Ok((png, svg))
}

/// The value drawn for y (log10 on a log axis), and the (low, high) of its error bar: the
/// point itself without one. On a log axis an end at or below 0 cannot be drawn, so the
/// bar is left out rather than given an invented end.
fn ty(log: bool, y: f64, err: Option<(f64, f64)>) -> Option<(f64, f64, f64)> {
    if !y.is_finite() {
        return None;
    }
    let (lo, hi) = err.filter(|(lo, hi)| lo.is_finite() && hi.is_finite()).unwrap_or((y, y));
    if log {
        if y <= 0.0 {
            return None;
        }
        let (lo, hi) = if lo > 0.0 { (lo, hi) } else { (y, y) };
        Some((y.log10(), lo.log10(), hi.log10()))
    } else {
        Some((y, lo, hi))
    }
}

/// The share of the data's x span left free on the right for the legend.
const LEGEND_ROOM: f64 = 0.38;

/// The plotted range: every point with its error bar and every reference line, the
/// categorical labels' span, room for the legend, an equal aspect when asked, and a 6 %
/// margin.
fn bounds(c: &Chart) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for s in &c.series {
        for p in &s.points {
            if let Some((_, lo, hi)) = ty(c.log_y, p.y, p.err) {
                if p.x.is_finite() {
                    x0 = x0.min(p.x);
                    x1 = x1.max(p.x);
                    y0 = y0.min(lo);
                    y1 = y1.max(hi);
                }
            }
        }
    }
    for (y, _) in &c.hlines {
        if let Some((v, _, _)) = ty(c.log_y, *y, None) {
            y0 = y0.min(v);
            y1 = y1.max(v);
        }
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if let Some(l) = &c.x_labels {
        x0 = x0.min(0.0);
        x1 = x1.max(l.len().saturating_sub(1) as f64);
    }
    // The legend goes in the upper right: room for it beyond the data, so it covers none.
    if c.legend && (c.series.iter().any(|s| !s.label.is_empty()) || !c.hlines.is_empty()) {
        x1 += (x1 - x0).max(1e-9) * LEGEND_ROOM;
    }
    if c.equal_aspect {
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let half = ((x1 - x0) / 2.0).max((y1 - y0) / 2.0 * W as f64 / H as f64).max(1e-9);
        (x0, x1) = (cx - half, cx + half);
        let hy = half * H as f64 / W as f64;
        (y0, y1) = (cy - hy, cy + hy);
    }
    let pad = |a: f64, b: f64| {
        let d = if b > a { (b - a) * 0.06 } else { a.abs().max(1.0) * 0.1 };
        (a - d, b + d)
    };
    let (x0, x1) = pad(x0, x1);
    let (y0, y1) = pad(y0, y1);
    (x0, x1, y0, y1)
}

type Plane<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The reference lines and the series, each with its legend entry.
fn draw_data<DB: DrawingBackend>(chart: &mut Plane<'_, DB>, c: &Chart, x0: f64, x1: f64) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing {}: {e:?}", c.title);
    for (y, label) in &c.hlines {
        let Some((v, _, _)) = ty(c.log_y, *y, None) else { continue };
        let style = ShapeStyle { color: BLACK.mix(0.7), filled: false, stroke_width: 1 };
        chart
            .draw_series(DashedLineSeries::new([(x0, v), (x1, v)], 6, 4, style))
            .map_err(err)?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], BLACK.mix(0.7)));
    }
    for (i, s) in c.series.iter().enumerate() {
        let color = palette(s.color.unwrap_or(i));
        let pts: Vec<(f64, f64, f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.x.is_finite())
            .filter_map(|p| ty(c.log_y, p.y, p.err).map(|(y, lo, hi)| (p.x, y, lo, hi)))
            .collect();
        let line: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1)).collect();
        let anno = match s.style {
            Style::Line | Style::LineMarkers => {
                chart.draw_series(LineSeries::new(line.clone(), color.stroke_width(2))).map_err(err)?
            }
            Style::Dashed => {
                chart.draw_series(DashedLineSeries::new(line.clone(), 8, 5, color.stroke_width(2))).map_err(err)?
            }
            Style::Markers => chart
                .draw_series(line.iter().map(|&(x, y)| Cross::new((x, y), 5, color.stroke_width(2))))
                .map_err(err)?,
        };
        if !s.label.is_empty() {
            anno.label(s.label.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(3)));
        }
        if s.style == Style::LineMarkers {
            chart.draw_series(line.iter().map(|&(x, y)| Circle::new((x, y), 3, color.filled()))).map_err(err)?;
            chart
                .draw_series(
                    pts.iter()
                        .filter(|p| p.3 > p.2)
                        .map(|&(x, y, lo, hi)| ErrorBar::new_vertical(x, lo, y, hi, color.stroke_width(1), 8)),
                )
                .map_err(err)?;
        }
    }
    Ok(())
}

fn render<DB: DrawingBackend>(c: &Chart, root: &DrawingArea<DB, Shift>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing {}: {e:?}", c.title);
    root.fill(&WHITE).map_err(err)?;
    let (x0, x1, y0, y1) = bounds(c);
    let mut chart = ChartBuilder::on(root)
        .caption(&c.title, ("sans-serif", 22))
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    let labels = c.x_labels.clone();
    let x_fmt = move |v: &f64| match &labels {
        Some(l) => {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < l.len() {
                l[i as usize].clone()
            } else {
                String::new()
            }
        }
        None => short(*v),
    };
    let log = c.log_y;
    let y_fmt = move |v: &f64| if log { short(10f64.powf(*v)) } else { short(*v) };
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(&c.x_label)
        .y_desc(&c.y_label)
        .axis_desc_style(("sans-serif", 16))
        .label_style(("sans-serif", 13))
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .light_line_style(RGBColor(235, 235, 235));
    if let Some(l) = &c.x_labels {
        mesh.x_labels(l.len().max(2));
    }
    mesh.draw().map_err(err)?;

    draw_data(&mut chart, c, x0, x1)?;
    if c.legend {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// A compact tick label: 3 significant digits, no trailing zeros.
fn short(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let digits = (2 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Mean and (sample) standard deviation; sd is 0 for fewer than two values.
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, 0.0);
    }
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, 0.0);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

/// Least-squares polynomial of `degree` through (x, y); coefficients from x⁰ up. The
/// normal equations are solved on x scaled to [-1, 1], so a 5th-degree fit stays stable.
pub fn polyfit(xy: &[(f64, f64)], degree: usize) -> Option<impl Fn(f64) -> f64> {
    let n = degree + 1;
    if xy.len() < n {
        return None;
    }
    let (lo, hi) = xy.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (c, h) = ((lo + hi) / 2.0, ((hi - lo) / 2.0).max(1e-12));
    let mut a = vec![vec![0.0; n + 1]; n];
    for &(x, y) in xy {
        let u = (x - c) / h;
        let pw: Vec<f64> = (0..2 * n).map(|k| u.powi(k as i32)).collect();
        for r in 0..n {
            for k in 0..n {
                a[r][k] += pw[r + k];
            }
            a[r][n] += pw[r] * y;
        }
    }
    // Gaussian elimination with partial pivoting.
    for col in 0..n {
        let piv = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, piv);
        for r in 0..n {
            if r != col {
                let f = a[r][col] / a[col][col];
                for k in col..=n {
                    a[r][k] -= f * a[col][k];
                }
            }
        }
    }
    let coef: Vec<f64> = (0..n).map(|i| a[i][n] / a[i][i]).collect();
    Some(move |x: f64| {
        let u = (x - c) / h;
        coef.iter().rev().fold(0.0, |acc, k| acc * u + k)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bar is drawn as given; on a log axis one that reaches 0 is left out, not cut.
    #[test]
    fn error_bars_are_the_given_interval_and_never_invented() {
        assert_eq!(ty(false, 2.0, Some((1.5, 3.0))), Some((2.0, 1.5, 3.0)));
        let (y, lo, hi) = ty(true, 10.0, Some((1.0, 100.0))).unwrap();
        assert!((y - 1.0).abs() < 1e-12 && lo.abs() < 1e-12 && (hi - 2.0).abs() < 1e-12);
        assert_eq!(ty(true, 10.0, Some((-5.0, 30.0))), Some((1.0, 1.0, 1.0)), "no invented lower end");
        assert_eq!(ty(true, -1.0, None), None);
    }

    #[test]
    fn draws_a_png_and_an_svg() {
        let dir = std::env::temp_dir().join(format!("decswarm-plot-{}", std::process::id()));
        let c = Chart {
            title: "test".into(),
            x_label: "x (m)".into(),
            y_label: "y (s)".into(),
            series: vec![Series::new(
                "a",
                Style::LineMarkers,
                vec![Point { x: 1.0, y: 2.0, err: Some((1.5, 2.5)) }, Point { x: 2.0, y: 3.0, err: Some((2.9, 3.1)) }],
            )],
            log_y: true,
            hlines: vec![(2.5, "ref".into())],
            legend: true,
            ..Chart::default()
        };
        let (png, svg) = draw(&c, &dir.join("t")).unwrap();
        let b = std::fs::read(png).unwrap();
        assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
        assert!(std::fs::read_to_string(svg).unwrap().contains("<svg"));
    }

    #[test]
    fn polyfit_recovers_a_quintic() {
        let xy: Vec<(f64, f64)> = (0..30)
            .map(|i| {
                let x = 9.0 + i as f64;
                (x, 1.0 + 0.5 * x - 0.01 * x.powi(3) + 1e-5 * x.powi(5))
            })
            .collect();
        let f = polyfit(&xy, 5).unwrap();
        for &(x, y) in &xy {
            assert!((f(x) - y).abs() < 1e-6 * y.abs().max(1.0), "{x}: {} vs {y}", f(x));
        }
        assert_eq!(mean_sd(&[1.0, 3.0]), (2.0, 2f64.sqrt()));
    }
}
