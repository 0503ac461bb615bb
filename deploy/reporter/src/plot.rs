//! Line charts written as PNG and SVG with plotters.
//!
//! One chart description ([`Figure`]) is drawn on both backends, so the two files always show
//! the same thing. The legend lives in its own column on the right so it never hides a curve.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

/// The font plotters' ab_glyph backend uses for PNG text (no system font library is linked).
const FONT: &[u8] = include_bytes!("../../../common/tools/assets/DejaVuSans.ttf");
const FONT_NAME: &str = "sans-serif";

/// PNG size in pixels (the SVG uses the same size in user units).
pub const SIZE: (u32, u32) = (800, 500);
/// Width of the legend column.
const LEGEND_W: u32 = 200;

/// A categorical palette with enough contrast on white.
const PALETTE: [RGBColor; 10] = [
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

/// Colour number `i` of the palette (wrapping).
pub fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// One curve, with an optional band (x, low, high) drawn shaded behind it.
#[derive(Debug, Clone)]
pub struct Line {
    /// Legend text.
    pub label: String,
    /// (x, y) points in x order; missing values are simply absent.
    pub points: Vec<(f64, f64)>,
    /// Shaded band, e.g. mean ± sem.
    pub band: Vec<(f64, f64, f64)>,
    /// Palette colour.
    pub color: RGBColor,
    /// Dashed instead of solid.
    pub dashed: bool,
    /// Draw a dot on each point (for sparse measurements).
    pub markers: bool,
}

impl Line {
    /// A solid line without band or markers.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Line {
        Line {
            label: label.into(),
            points,
            band: Vec::new(),
            color,
            dashed: false,
            markers: false,
        }
    }
}

/// A vertical marker line (the imagination onset).
#[derive(Debug, Clone)]
pub struct VLine {
    /// Where, in x units.
    pub x: f64,
    /// Legend text.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
}

/// A chart: what to draw and how to label it.
#[derive(Debug, Clone)]
pub struct Figure {
    /// File stem: `<name>.png` and `<name>.svg`.
    pub name: String,
    /// Title above the chart.
    pub title: String,
    /// x-axis label, with unit.
    pub x_label: String,
    /// y-axis label, with unit.
    pub y_label: String,
    /// The curves.
    pub lines: Vec<Line>,
    /// Vertical markers.
    pub vlines: Vec<VLine>,
    /// Fixed y range (e.g. [0, 1] for rates); otherwise from 0 to the data's maximum.
    pub y_range: Option<(f64, f64)>,
}

impl Figure {
    /// Whether any curve has a point to draw.
    pub fn has_data(&self) -> bool {
        self.lines.iter().any(|l| !l.points.is_empty())
    }
}

fn ensure_font() {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        // The bundled font is valid; were registration to fail, only PNG text would be lost.
        let _ = register_font(FONT_NAME, FontStyle::Normal, FONT);
    });
}

/// Write `<dir>/<name>.png` and `<dir>/<name>.svg`; returns the two paths.
pub fn write(fig: &Figure, dir: &Path) -> Result<Vec<PathBuf>, String> {
    ensure_font();
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: cannot create: {e}", dir.display()))?;
    let png = dir.join(format!("{}.png", fig.name));
    let svg = dir.join(format!("{}.svg", fig.name));
    {
        let root = BitMapBackend::new(&png, SIZE).into_drawing_area();
        draw(&root, fig).map_err(|e| format!("{}: {e}", png.display()))?;
        root.present()
            .map_err(|e| format!("{}: cannot write: {e}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, SIZE).into_drawing_area();
        draw(&root, fig).map_err(|e| format!("{}: {e}", svg.display()))?;
        root.present()
            .map_err(|e| format!("{}: cannot write: {e}", svg.display()))?;
    }
    Ok(vec![png, svg])
}

fn x_extent(fig: &Figure) -> (f64, f64) {
    let xs = fig
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.0))
        .chain(fig.vlines.iter().map(|v| v.x));
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in xs {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    let lo = lo.min(0.0);
    // No finite extent (no data, or a single x): fall back to a unit range.
    if hi.partial_cmp(&lo) == Some(std::cmp::Ordering::Greater) {
        (lo, hi)
    } else {
        (lo, lo + 1.0)
    }
}

fn y_extent(fig: &Figure) -> (f64, f64) {
    if let Some((lo, hi)) = fig.y_range {
        // A little headroom so that a curve at the maximum is not drawn on the frame.
        return (lo, hi + 0.02 * (hi - lo));
    }
    let mut lo: f64 = 0.0;
    let mut hi = f64::NEG_INFINITY;
    for l in &fig.lines {
        for p in &l.points {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
        for b in &l.band {
            lo = lo.min(b.1);
            hi = hi.max(b.2);
        }
    }
    if !hi.is_finite() || hi <= lo {
        (lo, lo + 1.0)
    } else {
        (lo, hi + 0.05 * (hi - lo))
    }
}

/// Tick text: thousands as "12k" so that episode axes stay legible.
fn tick(v: f64) -> String {
    let a = v.abs();
    if a >= 1000.0 {
        let k = v / 1000.0;
        if (k - k.round()).abs() < 1e-9 {
            format!("{}k", k.round() as i64)
        } else {
            format!("{k:.1}k")
        }
    } else if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else if a >= 10.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

type DrawResult<E> = Result<(), DrawingAreaErrorKind<E>>;

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure,
) -> DrawResult<DB::ErrorType> {
    root.fill(&WHITE)?;
    let (plot_area, legend_area) = root.split_horizontally(SIZE.0 - LEGEND_W);
    let (x0, x1) = x_extent(fig);
    let (y0, y1) = y_extent(fig);
    // Fixed ranges are fractions; one decimal reads better than mixed "0.80" and "1".
    let rate_axis = fig.y_range.is_some();
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(&fig.title, (FONT_NAME, 19))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&fig.x_label)
        .y_desc(&fig.y_label)
        .axis_desc_style((FONT_NAME, 15))
        .label_style((FONT_NAME, 13))
        .x_labels(7)
        .y_labels(8)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| {
            if rate_axis {
                format!("{v:.1}")
            } else {
                tick(*v)
            }
        })
        .max_light_lines(1)
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()?;
    for l in &fig.lines {
        if l.band.len() >= 2 {
            let mut poly: Vec<(f64, f64)> = l.band.iter().map(|b| (b.0, b.2)).collect();
            poly.extend(l.band.iter().rev().map(|b| (b.0, b.1)));
            chart.draw_series(std::iter::once(Polygon::new(
                poly,
                l.color.mix(0.18).filled(),
            )))?;
        }
    }
    for v in &fig.vlines {
        let style = v.color.stroke_width(2);
        chart.draw_series(DashedLineSeries::new(
            vec![(v.x, y0), (v.x, y1)],
            8,
            5,
            style,
        ))?;
    }
    for l in &fig.lines {
        let style = l.color.stroke_width(2);
        if l.dashed {
            chart.draw_series(DashedLineSeries::new(l.points.clone(), 7, 4, style))?;
        } else {
            chart.draw_series(LineSeries::new(l.points.clone(), style))?;
        }
        if l.markers || l.points.len() == 1 {
            chart.draw_series(
                l.points
                    .iter()
                    .map(|&p| Circle::new(p, 3, l.color.filled())),
            )?;
        }
    }
    draw_legend(&legend_area, fig)?;
    Ok(())
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    fig: &Figure,
) -> DrawResult<DB::ErrorType> {
    let text = (FONT_NAME, 13).into_font().color(&BLACK);
    let mut y = 52;
    let row = 22;
    for l in fig.lines.iter().filter(|l| !l.points.is_empty()) {
        if !l.band.is_empty() {
            area.draw(&Rectangle::new(
                [(6, y - 6), (40, y + 6)],
                l.color.mix(0.18).filled(),
            ))?;
        }
        let style = l.color.stroke_width(2);
        if l.dashed {
            area.draw(&DashedPathElement::new(vec![(6, y), (40, y)], 7, 4, style))?;
        } else {
            area.draw(&PathElement::new(vec![(6, y), (40, y)], style))?;
        }
        if l.markers {
            area.draw(&Circle::new((23, y), 3, l.color.filled()))?;
        }
        area.draw(&Text::new(l.label.clone(), (46, y - 7), text.clone()))?;
        y += row;
    }
    for v in &fig.vlines {
        area.draw(&DashedPathElement::new(
            vec![(6, y), (40, y)],
            8,
            5,
            v.color.stroke_width(2),
        ))?;
        area.draw(&Text::new(v.label.clone(), (46, y - 7), text.clone()))?;
        y += row;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks() {
        assert_eq!(tick(0.0), "0");
        assert_eq!(tick(12000.0), "12k");
        assert_eq!(tick(1500.0), "1.5k");
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(42.0), "42");
    }
}
