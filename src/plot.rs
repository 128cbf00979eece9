//! Line charts with optional shaded bands, as PNG or SVG (chosen by the file extension).
//! Every figure of the crate goes through [`line_chart`], so they share one look.
//!
//! Text is drawn with DejaVu Sans, embedded in the binary, so plots need no system fonts.

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::path::Path;
use std::sync::Once;

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // Only fails on a malformed font, which the embedded one is not.
        for style in [FontStyle::Normal, FontStyle::Bold, FontStyle::Italic] {
            let _ = register_font(FAMILY, style, FONT);
        }
    });
}

/// One curve: points, and optionally a band `(lower, upper)` shaded around it.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// The legend label.
    pub name: String,
    /// The abscissae.
    pub x: Vec<f64>,
    /// The ordinates, one per `x`.
    pub y: Vec<f64>,
    /// The band's lower and upper edges, one per `x` (e.g. one standard deviation).
    pub band: Option<(Vec<f64>, Vec<f64>)>,
    /// Draw markers at the points as well as the line.
    pub markers: bool,
    /// Draw a dashed line (for reference curves such as a true value).
    pub dashed: bool,
    /// Draw the markers only, no line (for estimates beside a closed-form curve).
    pub points_only: bool,
}

impl Series {
    /// A plain line through `(x, y)`, with no band or markers.
    pub fn new(name: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Series {
            name: name.into(),
            x,
            y,
            ..Default::default()
        }
    }

    /// Adds a shaded band between `lower` and `upper`.
    pub fn with_band(mut self, lower: Vec<f64>, upper: Vec<f64>) -> Self {
        self.band = Some((lower, upper));
        self
    }

    /// Draws markers at the points as well as the line.
    pub fn with_markers(mut self) -> Self {
        self.markers = true;
        self
    }

    /// Draws markers only, no line.
    pub fn points_only(mut self) -> Self {
        self.markers = true;
        self.points_only = true;
        self
    }

    /// Draws the line dashed.
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
}

/// A chart's title and axis labels (with units where they have them).
#[derive(Debug, Clone)]
pub struct Chart<'a> {
    /// The caption above the plot.
    pub title: &'a str,
    /// The x axis label.
    pub x_label: &'a str,
    /// The y axis label.
    pub y_label: &'a str,
    /// Logarithmic y axis (values must be positive).
    pub log_y: bool,
}

/// Why a figure was not drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// No series has a finite point to draw (on a log axis: a positive one).
    #[error("nothing to plot: every series is empty")]
    Empty,
    /// A series, named here, whose `x`, `y` and band lengths differ.
    #[error("series '{0}' has x and y (or band) of different lengths")]
    Ragged(String),
    /// A path that ends in neither `.png` nor `.svg`.
    #[error("unsupported figure extension for {0} (use .png or .svg)")]
    Extension(String),
    /// The plotting backend failed.
    #[error("drawing {path} failed: {message}")]
    Draw {
        /// The figure's path.
        path: String,
        /// The backend's error.
        message: String,
    },
}

/// Colours that stay apart for up to ten series.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Draws `series` into `path` (`.png` at 1000 x 650 or `.svg`).
pub fn line_chart(path: &Path, chart: &Chart, series: &[Series]) -> Result<(), PlotError> {
    register_fonts();
    for s in series {
        let ragged = s.x.len() != s.y.len()
            || s.band
                .as_ref()
                .is_some_and(|(lo, hi)| lo.len() != s.x.len() || hi.len() != s.x.len());
        if ragged {
            return Err(PlotError::Ragged(s.name.clone()));
        }
    }
    if bounds(series, chart.log_y).is_none() {
        return Err(PlotError::Empty);
    }
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let size = (1000, 650);
    let draw_err = |e: String| PlotError::Draw {
        path: path.display().to_string(),
        message: e,
    };
    match ext {
        "png" => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            draw(&root, chart, series).map_err(draw_err)?;
            root.present().map_err(|e| draw_err(e.to_string()))
        }
        "svg" => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            draw(&root, chart, series).map_err(draw_err)?;
            root.present().map_err(|e| draw_err(e.to_string()))
        }
        _ => Err(PlotError::Extension(path.display().to_string())),
    }
}

/// A short axis label: `0` for (near-)zero, four significant digits with trailing
/// zeros dropped, scientific notation outside [1e-3, 1e6).
pub fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        return "0".to_string();
    }
    if !(1e-3..1e6).contains(&a) {
        let s = format!("{v:.2e}");
        return s.replace(".00e", "e");
    }
    let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn bounds(series: &[Series], log_y: bool) -> Option<((f64, f64), (f64, f64))> {
    let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
    let mut ys = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        let band = s.band.iter().flat_map(|(lo, hi)| lo.iter().chain(hi));
        for &x in s.x.iter().filter(|v| v.is_finite()) {
            xs = (xs.0.min(x), xs.1.max(x));
        }
        for &y in
            s.y.iter()
                .chain(band)
                .filter(|v| v.is_finite() && (!log_y || **v > 0.0))
        {
            ys = (ys.0.min(y), ys.1.max(y));
        }
    }
    if !xs.0.is_finite() || !ys.0.is_finite() {
        return None;
    }
    if xs.0 == xs.1 {
        xs = (xs.0 - 0.5, xs.1 + 0.5);
    }
    if log_y {
        ys = (ys.0 / 1.5, ys.1 * 1.5);
    } else {
        let pad = ((ys.1 - ys.0) * 0.05).max(1e-9);
        ys = (ys.0 - pad, ys.1 + pad);
    }
    Some((xs, ys))
}

/// Points sampled along each line segment when judging where the legend goes.
const SAMPLES_PER_SEGMENT: usize = 16;

/// The legend's corners in order of preference, as (on the right, at the top).
const CORNERS: [(bool, bool); 4] = [(true, true), (false, true), (true, false), (false, false)];

/// The corner for the legend that covers the fewest drawn points (lines, band edges):
/// each corner is judged by the points in the box of 40% of the width and 35% of the
/// height there; ties go to the earlier of upper right, upper left, lower right, lower left.
fn legend_corner(
    series: &[Series],
    bounds: ((f64, f64), (f64, f64)),
    log_y: bool,
) -> SeriesLabelPosition {
    let ((x0, x1), (y0, y1)) = bounds;
    let scale = |y: f64| {
        if log_y {
            y.max(f64::MIN_POSITIVE).ln()
        } else {
            y
        }
    };
    let (ly0, ly1) = (scale(y0), scale(y1));
    let mut counts = [0usize; 4];
    for s in series {
        let bands = s.band.iter().flat_map(|(lo, hi)| [lo, hi]);
        for ys in std::iter::once(&s.y).chain(bands) {
            // Points along each segment, so a line crossing a corner counts there too.
            let pts: Vec<(f64, f64)> = s.x.iter().copied().zip(ys.iter().copied()).collect();
            let along = pts.windows(2).flat_map(|w| {
                (0..SAMPLES_PER_SEGMENT).map(move |k| {
                    let t = k as f64 / SAMPLES_PER_SEGMENT as f64;
                    (
                        w[0].0 + t * (w[1].0 - w[0].0),
                        w[0].1 + t * (w[1].1 - w[0].1),
                    )
                })
            });
            for (x, y) in along.chain(pts.last().copied()) {
                if !y.is_finite() {
                    continue;
                }
                let fx = (x - x0) / (x1 - x0);
                let fy = (scale(y) - ly0) / (ly1 - ly0);
                for (count, (right, top)) in counts.iter_mut().zip(CORNERS) {
                    let in_x = if right { fx >= 0.6 } else { fx <= 0.4 };
                    let in_y = if top { fy >= 0.65 } else { fy <= 0.35 };
                    *count += (in_x && in_y) as usize;
                }
            }
        }
    }
    let best = (0..4)
        .min_by_key(|&i| (counts[i], i))
        .expect("four corners");
    match CORNERS[best] {
        (true, true) => SeriesLabelPosition::UpperRight,
        (false, true) => SeriesLabelPosition::UpperLeft,
        (true, false) => SeriesLabelPosition::LowerRight,
        (false, false) => SeriesLabelPosition::LowerLeft,
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    chart: &Chart,
    series: &[Series],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let ((x0, x1), (y0, y1)) = bounds(series, chart.log_y).ok_or("nothing to plot")?;
    let corner = legend_corner(series, ((x0, x1), (y0, y1)), chart.log_y);
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut builder = ChartBuilder::on(root);
    builder
        .caption(chart.title, (FAMILY, 26))
        .margin(18)
        // Room for the last x tick label, which is centred on the right edge.
        .margin_right(40)
        .x_label_area_size(50)
        .y_label_area_size(80);
    macro_rules! body {
        ($ctx:expr) => {{
            let mut ctx = $ctx;
            ctx.configure_mesh()
                .x_label_formatter(&|v| tick_label(*v))
                .y_label_formatter(&|v| tick_label(*v))
                .x_desc(chart.x_label)
                .y_desc(chart.y_label)
                .label_style((FAMILY, 16))
                .axis_desc_style((FAMILY, 18))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(|e| e.to_string())?;
            for (i, s) in series.iter().enumerate() {
                let color = PALETTE[i % PALETTE.len()];
                if let Some((lo, hi)) = &s.band {
                    let upper = s.x.iter().copied().zip(hi.iter().copied());
                    let lower = s.x.iter().copied().zip(lo.iter().copied()).rev();
                    let poly: Vec<(f64, f64)> = upper
                        .chain(lower)
                        .filter(|(_, y)| y.is_finite() && (!chart.log_y || *y > 0.0))
                        .collect();
                    ctx.draw_series(std::iter::once(Polygon::new(poly, color.mix(0.18))))
                        .map_err(|e| e.to_string())?;
                }
                let points: Vec<(f64, f64)> =
                    s.x.iter()
                        .copied()
                        .zip(s.y.iter().copied())
                        .filter(|(_, y)| y.is_finite() && (!chart.log_y || *y > 0.0))
                        .collect();
                let style = color.stroke_width(2);
                let anno = if s.points_only {
                    ctx.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                        .map_err(|e| e.to_string())?
                } else if s.dashed {
                    ctx.draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))
                        .map_err(|e| e.to_string())?
                } else {
                    ctx.draw_series(LineSeries::new(points.clone(), style))
                        .map_err(|e| e.to_string())?
                };
                if s.points_only {
                    anno.label(s.name.as_str())
                        .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
                } else {
                    anno.label(s.name.as_str()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                    });
                }
                if s.markers {
                    ctx.draw_series(points.iter().map(|&p| Circle::new(p, 4, color.filled())))
                        .map_err(|e| e.to_string())?;
                }
            }
            ctx.configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FAMILY, 16))
                .position(corner)
                .draw()
                .map_err(|e| e.to_string())?;
        }};
    }
    if chart.log_y {
        body!(builder
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|e| e.to_string())?);
    } else {
        body!(builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legend_goes_to_the_emptiest_corner() {
        let bounds = ((0.0, 10.0), (0.0, 10.0));
        // A rising line fills the lower left and upper right: the upper left is free.
        let rising = Series::new("r", vec![0.0, 10.0], vec![0.0, 10.0]);
        assert_eq!(
            legend_corner(std::slice::from_ref(&rising), bounds, false),
            SeriesLabelPosition::UpperLeft
        );
        // A falling line leaves the upper right free, the first choice on a tie.
        let falling = Series::new("f", vec![0.0, 10.0], vec![10.0, 0.0]);
        assert_eq!(
            legend_corner(std::slice::from_ref(&falling), bounds, false),
            SeriesLabelPosition::UpperRight
        );
        // A line along the top, with a band down to the bottom on the left half.
        let mut top = Series::new("t", vec![0.0, 5.0, 10.0], vec![10.0, 10.0, 10.0]);
        top.band = Some((vec![0.0, 0.0, 10.0], vec![10.0, 10.0, 10.0]));
        assert_eq!(
            legend_corner(std::slice::from_ref(&top), bounds, false),
            SeriesLabelPosition::LowerRight
        );
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(-1e-17), "0");
        assert_eq!(tick_label(9.999999999e-5), "1e-4");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(-0.125), "-0.125");
        assert_eq!(tick_label(1000.0), "1000");
        assert_eq!(tick_label(250000.0), "250000");
        assert_eq!(tick_label(3.0e6), "3e6");
        assert_eq!(tick_label(2.5), "2.5");
    }

    #[test]
    fn writes_png_and_svg_and_refuses_bad_input() {
        let dir = std::env::temp_dir().join(format!("opac-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let chart = Chart {
            title: "t",
            x_label: "x",
            y_label: "y",
            log_y: false,
        };
        let s = Series::new("a", vec![0.0, 1.0, 2.0], vec![1.0, 0.5, 0.25])
            .with_band(vec![0.5, 0.25, 0.0], vec![1.5, 0.75, 0.5]);
        for name in ["c.png", "c.svg"] {
            let p = dir.join(name);
            line_chart(&p, &chart, std::slice::from_ref(&s)).unwrap();
            assert!(std::fs::metadata(&p).unwrap().len() > 1000);
        }
        let bad = Series::new("b", vec![0.0], vec![1.0, 2.0]);
        assert!(matches!(
            line_chart(&dir.join("x.png"), &chart, &[bad]),
            Err(PlotError::Ragged(_))
        ));
        assert!(matches!(
            line_chart(&dir.join("x.jpg"), &chart, std::slice::from_ref(&s)),
            Err(PlotError::Extension(_))
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
