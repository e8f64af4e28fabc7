//! Line charts (with optional shaded bands, e.g. confidence intervals), scatter / error-bar charts
//! (alone or as panels with one shared legend) and heatmaps, as PNG and SVG, with plotters and an
//! embedded font (DejaVu Sans, `assets/`), so no system font is needed.

use crate::error::{Error, Result};
use plotters::coord::types::RangedCoordf64;
use plotters::element::ComposedElement;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded file is a valid TrueType font; failure would only lose text, not the plot.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One line: `(x, y)` points, and optionally a band `(x, lo, hi)` drawn shaded behind it.
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Legend text (empty: not in the legend).
    pub name: String,
    /// `(x, y)` points, joined in the order given.
    pub points: Vec<(f64, f64)>,
    /// `(x, lo, hi)` band edges, shaded behind the line (empty: no band).
    pub band: Vec<(f64, f64, f64)>,
}

/// A chart: title, axis labels (with units), series.
#[derive(Clone, Debug, Default)]
pub struct Chart {
    /// Title above the chart.
    pub title: String,
    /// x-axis label, with units.
    pub x_label: String,
    /// y-axis label, with units.
    pub y_label: String,
    /// The lines, coloured by their index in the palette.
    pub series: Vec<Series>,
}

/// Writes `chart` to `<stem>.png` and `<stem>.svg`; returns both paths.
pub fn line_chart(chart: &Chart, stem: &Path) -> Result<Vec<PathBuf>> {
    render(
        stem,
        (900, 560),
        |root| draw_on(chart, root, 22).map(|_| ()),
        |root| draw_on(chart, root, 22).map(|_| ()),
    )
}

/// Writes the RGB image `rgb` `[H, W, 3]` of `size` (W, H) pixels to `path` as an indexed PNG
/// (one byte a pixel): the image's own colours where it has at most 256, else a 256-colour
/// NeuQuant palette (Dekker 1994; the anti-aliased edges are what it approximates). A chart's PNG
/// is about a tenth of the RGB one, which keeps committed figures small.
pub fn write_png(path: &Path, rgb: &[u8], size: (u32, u32)) -> Result<()> {
    let pixels = rgb.chunks_exact(3);
    let mut exact: Vec<[u8; 3]> = vec![];
    let mut lookup = std::collections::HashMap::new();
    let mut index = Vec::with_capacity(pixels.len());
    for p in pixels.clone() {
        let c = [p[0], p[1], p[2]];
        let next = exact.len();
        let k = *lookup.entry(c).or_insert(next);
        if k == next {
            exact.push(c);
            if exact.len() > 256 {
                break;
            }
        }
        index.push(k as u8);
    }
    let palette: Vec<u8> = if exact.len() <= 256 {
        exact.concat()
    } else {
        let rgba: Vec<u8> = pixels
            .clone()
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect();
        let nq = color_quant::NeuQuant::new(3, 256, &rgba);
        index = rgba.chunks_exact(4).map(|p| nq.index_of(p) as u8).collect();
        nq.color_map_rgb()
    };
    let mut bytes = vec![];
    {
        let mut enc = png::Encoder::new(&mut bytes, size.0, size.1);
        enc.set_color(png::ColorType::Indexed);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_palette(palette);
        enc.set_compression(png::Compression::Best);
        let mut w = enc.write_header().map_err(|e| plot_error(path, e))?;
        w.write_image_data(&index)
            .map_err(|e| plot_error(path, e))?;
    }
    super::write_atomic(path, &bytes)
}

fn plot_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::io(
        format!("drawing {}", path.display()),
        std::io::Error::other(e.to_string()),
    )
}

fn bounds(chart: &Chart) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in &chart.series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            }
        }
        for &(x, lo, hi) in &s.band {
            if x.is_finite() && lo.is_finite() && hi.is_finite() {
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(lo), y1.max(hi));
            }
        }
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |lo: f64, hi: f64| {
        let d = if hi > lo {
            (hi - lo) * 0.05
        } else {
            lo.abs().max(1.0) * 0.05
        };
        (lo - d, hi + d)
    };
    (pad(x0, x1), pad(y0, y1))
}

/// A polyline `points` as one 2-pixel segment per pair of neighbours, each clipped to the plot's
/// ranges `xr` x `yr` (Liang and Barsky 1984): a thick polyline's mitred joins overshoot by
/// `width / sin(turn / 2)` at a sharp turn (a return that collapses between two episodes a
/// pixel apart), through the title and below the axis; separate segments have no joins, and
/// nothing is drawn outside the plot area. Points that are not finite break the line.
fn segments(
    points: &[(f64, f64)],
    xr: (f64, f64),
    yr: (f64, f64),
    color: RGBAColor,
) -> Vec<PathElement<(f64, f64)>> {
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    points
        .windows(2)
        .filter(|w| finite(&w[0]) && finite(&w[1]))
        .filter_map(|w| clip(w[0], w[1], xr, yr))
        .map(|(a, b)| PathElement::new(vec![a, b], color.stroke_width(2)))
        .collect()
}

/// The part of segment `a`-`b` inside `xr` x `yr` (Liang-Barsky), or `None` if none is.
fn clip(
    a: (f64, f64),
    b: (f64, f64),
    xr: (f64, f64),
    yr: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - xr.0),
        (dx, xr.1 - a.0),
        (-dy, a.1 - yr.0),
        (dy, yr.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    (t0 <= t1).then_some((
        (a.0 + t0 * dx, a.1 + t0 * dy),
        (a.0 + t1 * dx, a.1 + t1 * dy),
    ))
}

/// The plot area of a chart in pixels of its drawing area: (x range, y range), ends exclusive.
type PixelArea = (std::ops::Range<i32>, std::ops::Range<i32>);

/// Draws one line chart (title, axes, bands, lines, legend) into `area`; returns its plot area.
fn draw_on<DB: DrawingBackend>(
    chart: &Chart,
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title_size: u32,
) -> std::result::Result<PixelArea, Box<dyn std::error::Error + 'static>>
where
    DB::ErrorType: 'static,
{
    let ((x0, x1), (y0, y1)) = bounds(chart);
    let mut ctx = ChartBuilder::on(area)
        .caption(&chart.title, ("sans-serif", title_size))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    ctx.configure_mesh()
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(238, 238, 238))
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()?;
    let corner = legend_corner(
        chart.series.iter().flat_map(|s| {
            s.points
                .iter()
                .copied()
                .chain(s.band.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]))
        }),
        (x0, x1),
        (y0, y1),
    );
    for (i, s) in chart.series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        if !s.band.is_empty() {
            let mut poly: Vec<(f64, f64)> = s.band.iter().map(|&(x, _, hi)| (x, hi)).collect();
            poly.extend(s.band.iter().rev().map(|&(x, lo, _)| (x, lo)));
            ctx.draw_series(std::iter::once(Polygon::new(
                poly,
                color.mix(0.18).filled(),
            )))?;
        }
        let line = ctx.draw_series(segments(&s.points, (x0, x1), (y0, y1), color))?;
        if !s.name.is_empty() {
            line.label(&s.name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        }
    }
    if chart.series.iter().any(|s| !s.name.is_empty()) {
        draw_legend(&mut ctx, corner)?;
    }
    Ok(ctx.plotting_area().get_pixel_range())
}

type DrawResult = std::result::Result<(), Box<dyn std::error::Error + 'static>>;

/// Renders `f` into `<stem>.png` and `<stem>.svg` at `size` pixels; returns both paths.
fn render(
    stem: &Path,
    size: (u32, u32),
    f: impl Fn(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> DrawResult,
    g: impl Fn(&DrawingArea<SVGBackend, plotters::coord::Shift>) -> DrawResult,
) -> Result<Vec<PathBuf>> {
    register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let mut rgb = vec![0u8; 3 * (size.0 * size.1) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(&png, e))?;
        f(&root).map_err(|e| plot_error(&png, e))?;
        root.present().map_err(|e| plot_error(&png, e))?;
    }
    write_png(&png, &rgb, size)?;
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(&svg, e))?;
        g(&root).map_err(|e| plot_error(&svg, e))?;
        root.present().map_err(|e| plot_error(&svg, e))?;
    }
    Ok(vec![png, svg])
}

/// Several line charts in a grid of `cols` columns under one title, as `<stem>.png` / `.svg`.
pub fn line_panels(
    title: &str,
    panels: &[Chart],
    cols: usize,
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let cols = cols.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(cols).max(1);
    let size = (560 * cols as u32 + 40, 400 * rows as u32 + 50);
    fn body<DB: DrawingBackend>(
        title: &str,
        panels: &[Chart],
        rows: usize,
        cols: usize,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let inner = root.titled(title, ("sans-serif", 24))?;
        for (chart, area) in panels.iter().zip(inner.split_evenly((rows, cols))) {
            draw_on(chart, &area, 17).map(|_| ())?;
        }
        Ok(())
    }
    render(
        stem,
        size,
        |r| body(title, panels, rows, cols, r),
        |r| body(title, panels, rows, cols, r),
    )
}

/// How a point is drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Marker {
    /// A filled circle.
    #[default]
    Circle,
    /// A cross of two strokes.
    Cross,
    /// A filled triangle.
    Triangle,
    /// A filled square.
    Square,
}

/// A drawn legend marker: one filled outline and two strokes, in pixels around an anchor pixel.
type Glyph<DB> = ComposedElement<
    (i32, i32),
    DB,
    Polygon<(i32, i32)>,
    ComposedElement<(i32, i32), DB, PathElement<(i32, i32)>, PathElement<(i32, i32)>>,
>;

/// A legend marker of radius `d` pixels anchored at the pixel `at`, in `color`: a
/// filled circle (a 16-gon), triangle or square, or a cross of two strokes. One element type for
/// every marker, so that one legend closure can draw any of them (the points of a series are
/// drawn with plotters' own element per marker).
fn glyph<DB: DrawingBackend>(
    marker: Marker,
    d: i32,
    color: RGBAColor,
    at: (i32, i32),
) -> Glyph<DB> {
    let df = d as f64;
    let outline: Vec<(i32, i32)> = match marker {
        Marker::Circle => (0..16)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 16.0;
                ((df * t.cos()).round() as i32, (df * t.sin()).round() as i32)
            })
            .collect(),
        Marker::Triangle => vec![(0, -d - 1), (d + 1, d), (-d - 1, d)],
        Marker::Square => vec![(-d, -d), (d, -d), (d, d), (-d, d)],
        Marker::Cross => vec![(0, 0)],
    };
    let (a, b) = match marker {
        Marker::Cross => (vec![(-d, -d), (d, d)], vec![(-d, d), (d, -d)]),
        _ => (vec![(0, 0)], vec![(0, 0)]),
    };
    EmptyElement::at(at)
        + Polygon::new(outline, color.filled())
        + PathElement::new(a, color.stroke_width(2))
        + PathElement::new(b, color.stroke_width(2))
}

/// Points `(x, y)`, optionally joined by a line, with optional vertical error bars `(x, lo, hi)`.
#[derive(Clone, Debug, Default)]
pub struct PointSeries {
    /// Legend text (empty: not in the legend).
    pub name: String,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
    /// `(x, lo, hi)` vertical error bars (empty: none).
    pub errors: Vec<(f64, f64, f64)>,
    /// Join the points in the order given.
    pub line: bool,
    /// How the points are drawn.
    pub marker: Marker,
    /// Marker radius in pixels.
    pub size: u32,
    /// An explicit colour; `None`: the palette colour of the series index.
    pub color: Option<(u8, u8, u8)>,
    /// Opacity of the markers, in (0, 1].
    pub alpha: f64,
}

/// A scatter / error-bar chart.
#[derive(Clone, Debug, Default)]
pub struct ScatterChart {
    /// Title above the chart.
    pub title: String,
    /// x-axis label, with units.
    pub x_label: String,
    /// y-axis label, with units.
    pub y_label: String,
    /// The point series, coloured by their index in the palette unless they name a colour.
    pub series: Vec<PointSeries>,
    /// Plot x on a log2 axis (x must be positive; ticks are labelled with the values 2^k).
    pub log2_x: bool,
    /// Plot y on a log10 axis (y must be positive; ticks at 1, 2, 5 x 10^k with their values).
    pub log10_y: bool,
}

/// Writes a [`ScatterChart`] to `<stem>.png` and `<stem>.svg`.
pub fn scatter_chart(chart: &ScatterChart, stem: &Path) -> Result<Vec<PathBuf>> {
    render(
        stem,
        (900, 560),
        |r| draw_scatter(chart, r, 22),
        |r| draw_scatter(chart, r, 22),
    )
}

/// One line of a legend drawn beside panels: a marker, its colour and what it means.
#[derive(Clone, Debug, PartialEq)]
pub struct LegendEntry {
    /// What the marker means.
    pub name: String,
    /// The marker drawn.
    pub marker: Marker,
    /// Its colour, RGB.
    pub color: (u8, u8, u8),
}

/// Scatter charts in a grid of `cols` columns under one title, with one legend beside the grid
/// (`legend`, drawn once; give the panels' series no names, so that they draw none of their own).
#[derive(Clone, Debug, Default)]
pub struct ScatterPanels {
    /// Title above the grid.
    pub title: String,
    /// The charts, row by row.
    pub panels: Vec<ScatterChart>,
    /// Grid columns.
    pub cols: usize,
    /// The one legend beside the grid.
    pub legend: Vec<LegendEntry>,
}

/// Pixel width of a side legend: its longest line (about 8 px per character at 14 px) plus the
/// marker, at least 150.
fn side_width(title: &str, entries: &[LegendEntry]) -> u32 {
    let chars = entries
        .iter()
        .map(|e| e.name.chars().count() + 4)
        .chain(std::iter::once(title.chars().count()))
        .max()
        .unwrap_or(0);
    (20 + 8 * chars as u32).clamp(150, 420)
}

/// Draws `title` and below it one line per entry (its marker, then its name) in `area`.
fn draw_side_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    entries: &[LegendEntry],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let style = ("sans-serif", 14).into_font();
    area.draw(&Text::new(title.to_string(), (10, 40), style.clone()))?;
    for (k, e) in entries.iter().enumerate() {
        let y = 70 + 26 * k as i32;
        let (r, g, b) = e.color;
        area.draw(&glyph::<DB>(
            e.marker,
            7,
            RGBColor(r, g, b).to_rgba(),
            (19, y + 9),
        ))?;
        area.draw(&Text::new(e.name.clone(), (34, y + 2), style.clone()))?;
    }
    Ok(())
}

/// Writes a [`ScatterPanels`] to `<stem>.png` and `<stem>.svg`: 560 x 440 pixels per panel.
pub fn scatter_panels(fig: &ScatterPanels, stem: &Path) -> Result<Vec<PathBuf>> {
    let n = fig.panels.len().max(1);
    let cols = fig.cols.clamp(1, n);
    let rows = n.div_ceil(cols);
    let side = side_width("", &fig.legend);
    let size = (560 * cols as u32 + side, 440 * rows as u32 + 50);
    fn body<DB: DrawingBackend>(
        fig: &ScatterPanels,
        (rows, cols, side): (usize, usize, u32),
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let inner = root.titled(&fig.title, ("sans-serif", 22))?;
        let (w, _) = inner.dim_in_pixel();
        let (grid, legend) = inner.split_horizontally(w.saturating_sub(side));
        for (chart, area) in fig.panels.iter().zip(grid.split_evenly((rows, cols))) {
            draw_scatter(chart, &area, 15)?;
        }
        draw_side_legend(&legend, "", &fig.legend)
    }
    render(
        stem,
        size,
        |r| body(fig, (rows, cols, side), r),
        |r| body(fig, (rows, cols, side), r),
    )
}

/// Draws one [`ScatterChart`] (title at `title_size` px, axes, error bars, markers, legend of the
/// named series) into `root`.
fn draw_scatter<DB: DrawingBackend>(
    chart: &ScatterChart,
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title_size: u32,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let tx = |x: f64| if chart.log2_x { x.log2() } else { x };
    let logy = chart.log10_y;
    let ty = move |y: f64| if logy { y.log10() } else { y };
    // Reuse the line-chart bounds on the transformed points.
    let as_lines = Chart {
        series: chart
            .series
            .iter()
            .map(|s| Series {
                name: String::new(),
                points: s.points.iter().map(|&(x, y)| (tx(x), ty(y))).collect(),
                band: s
                    .errors
                    .iter()
                    .map(|&(x, lo, hi)| (tx(x), ty(lo), ty(hi)))
                    .collect(),
            })
            .collect(),
        ..Chart::default()
    };
    let ((mut x0, mut x1), (y0, y1)) = bounds(&as_lines);
    if chart.log2_x {
        // Half an octave of room either side, so the end points are not on the frame.
        let xs = as_lines
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0));
        let (lo, hi) = xs
            .filter(|x| x.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
        if lo.is_finite() {
            (x0, x1) = (lo.floor() - 0.5, hi.ceil() + 0.5);
        }
    }
    let mut ctx = ChartBuilder::on(root)
        .caption(&chart.title, ("sans-serif", title_size))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let log2 = chart.log2_x;
    let fmt = move |v: &f64| {
        if !log2 {
            return tick(v);
        }
        if (v - v.round()).abs() < 1e-6 {
            format!("{}", 2f64.powi(v.round() as i32))
        } else {
            String::new()
        }
    };
    let mut mesh = ctx.configure_mesh();
    mesh.x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(238, 238, 238))
        .x_label_formatter(&tick)
        .y_label_formatter(&tick);
    if log2 {
        mesh.x_labels(((x1 - x0) * 4.0).ceil() as usize + 1)
            .x_label_formatter(&fmt);
    }
    // log10 y: label the ticks that fall on 1, 2 or 5 x 10^k with their value.
    let fmt_y = |v: &f64| {
        let decade = 10f64.powf(v.floor());
        let lead = 10f64.powf(*v) / decade;
        let Some(l) = [1.0, 2.0, 5.0, 10.0]
            .into_iter()
            .find(|l| (lead - l).abs() < 0.03 * l)
        else {
            return String::new();
        };
        // 2k, 5M: short labels for a range of many decades.
        let value = l * decade;
        let (scale, unit) = match value {
            v if v >= 1e9 => (1e9, "G"),
            v if v >= 1e6 => (1e6, "M"),
            v if v >= 1e3 => (1e3, "k"),
            _ => (1.0, ""),
        };
        format!("{}{unit}", tick(&((value / scale * 100.0).round() / 100.0)))
    };
    if logy {
        mesh.y_labels(((y1 - y0) * 20.0).ceil() as usize + 1)
            .y_label_formatter(&fmt_y);
    }
    mesh.draw()?;
    let corner = legend_corner(
        chart.series.iter().flat_map(|s| {
            s.points
                .iter()
                .map(move |&(x, y)| (if log2 { x.log2() } else { x }, ty(y)))
        }),
        (x0, x1),
        (y0, y1),
    );
    for (i, s) in chart.series.iter().enumerate() {
        let base = match s.color {
            Some((r, g, b)) => RGBColor(r, g, b).to_rgba(),
            None => Palette99::pick(i).to_rgba(),
        };
        let alpha = if s.alpha > 0.0 { s.alpha.min(1.0) } else { 1.0 };
        let color = base.mix(alpha);
        let size = if s.size == 0 { 4 } else { s.size } as i32;
        for &(x, lo, hi) in &s.errors {
            let x = tx(x);
            let dx = (x1 - x0) * 0.008;
            let stroke = base.stroke_width(2);
            let (lo, hi) = (ty(lo), ty(hi));
            ctx.draw_series([
                PathElement::new(vec![(x, lo), (x, hi)], stroke),
                PathElement::new(vec![(x - dx, lo), (x + dx, lo)], stroke),
                PathElement::new(vec![(x - dx, hi), (x + dx, hi)], stroke),
            ])?;
        }
        if s.line {
            let pts: Vec<(f64, f64)> = s.points.iter().map(|&(x, y)| (tx(x), ty(y))).collect();
            ctx.draw_series(segments(&pts, (x0, x1), (y0, y1), base))?;
        }
        // One element type per marker (not the legend's composite glyph): small SVGs.
        let pts = s
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|&(x, y)| (tx(x), ty(y)));
        let marker = s.marker;
        let anno = match marker {
            Marker::Circle => ctx.draw_series(pts.map(|p| Circle::new(p, size, color.filled())))?,
            Marker::Cross => {
                ctx.draw_series(pts.map(|p| Cross::new(p, size, color.stroke_width(2))))?
            }
            Marker::Triangle => {
                ctx.draw_series(pts.map(|p| TriangleMarker::new(p, size + 1, color.filled())))?
            }
            Marker::Square => ctx.draw_series(pts.map(|p| {
                EmptyElement::at(p) + Rectangle::new([(-size, -size), (size, size)], color.filled())
            }))?,
        };
        if !s.name.is_empty() {
            anno.label(&s.name)
                .legend(move |(x, y)| glyph(marker, 5, base, (x + 8, y)));
        }
    }
    if chart.series.iter().any(|s| !s.name.is_empty()) {
        draw_legend(&mut ctx, corner)?;
    }
    Ok(())
}

/// One map: `values[iy * nx + ix]` at the cell centres of an `nx` x `ny` grid over
/// `x_range` x `y_range` (NaN: left blank). A panel without values leaves its place in the grid
/// empty (a row with fewer panels than the others).
#[derive(Clone, Debug, Default)]
pub struct Heatmap {
    /// Title above the map.
    pub title: String,
    /// `(min, max)` of x the grid spans.
    pub x_range: (f64, f64),
    /// `(min, max)` of y the grid spans.
    pub y_range: (f64, f64),
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// `[ny, nx]` the cell values (NaN: blank; empty: no map in this place of the grid).
    pub values: Vec<f64>,
}

/// Maps in a grid on one colour scale shared by every panel (continuous: one min and max over all
/// panels, shown once as a colour bar), or, with `categories`, integer values `0..k` drawn in
/// palette colours with one legend of those names.
#[derive(Clone, Debug, Default)]
pub struct HeatmapFigure {
    /// Title above the grid.
    pub title: String,
    /// x-axis label, with units.
    pub x_label: String,
    /// y-axis label, with units.
    pub y_label: String,
    /// What the colour means, with units (the colour bar's label).
    pub value_label: String,
    /// The maps, row by row.
    pub panels: Vec<Heatmap>,
    /// `Some(names)`: the values are category indices `0..k` drawn in palette colours with these
    /// names in one legend; `None`: a continuous colour scale.
    pub categories: Option<Vec<String>>,
    /// Grid columns.
    pub cols: usize,
}

/// A perceptually ordered colour scale (viridis anchors), `t` in [0, 1].
pub fn viridis(t: f64) -> RGBColor {
    const A: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f64;
    let (a, b) = (A[i], A[i + 1]);
    let m = |p: f64, q: f64| (p + (q - p) * f).round() as u8;
    RGBColor(m(a.0, b.0), m(a.1, b.1), m(a.2, b.2))
}

/// The categories of a categorical [`HeatmapFigure`] as legend entries (palette colour `k` for
/// value `k`).
fn category_legend(names: &[String]) -> Vec<LegendEntry> {
    names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let c = Palette99::pick(k).to_rgba();
            LegendEntry {
                name: name.clone(),
                marker: Marker::Square,
                color: (c.0, c.1, c.2),
            }
        })
        .collect()
}

/// Pixel width of a heatmap figure's side column (colour bar or category legend).
fn heatmap_side(fig: &HeatmapFigure) -> u32 {
    match &fig.categories {
        None => 150,
        Some(names) => side_width(&fig.value_label, &category_legend(names)),
    }
}

/// The colour scale of a continuous [`HeatmapFigure`]: the min and max of every finite value of
/// every panel ((0, 1) without any; widened to `lo + 1` when all are equal).
pub fn heatmap_scale(fig: &HeatmapFigure) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &v in fig.panels.iter().flat_map(|p| &p.values) {
        if v.is_finite() {
            (lo, hi) = (lo.min(v), hi.max(v));
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    if hi <= lo {
        hi = lo + 1.0;
    }
    (lo, hi)
}

/// Writes a [`HeatmapFigure`] to `<stem>.png` and `<stem>.svg`: 420 x 400 pixels per panel.
pub fn heatmap_figure(fig: &HeatmapFigure, stem: &Path) -> Result<Vec<PathBuf>> {
    let n = fig.panels.len().max(1);
    let cols = if fig.cols == 0 {
        n.min(4)
    } else {
        fig.cols.min(n)
    };
    let rows = n.div_ceil(cols);
    // Wide enough for a long title even with one panel.
    let size = (
        (420 * cols as u32 + heatmap_side(fig)).max(1100),
        400 * rows as u32 + 50,
    );
    render(
        stem,
        size,
        |r| draw_heatmaps(fig, rows, cols, r),
        |r| draw_heatmaps(fig, rows, cols, r),
    )
}

fn draw_heatmaps<DB: DrawingBackend>(
    fig: &HeatmapFigure,
    rows: usize,
    cols: usize,
    root: &DrawingArea<DB, plotters::coord::Shift>,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let inner = root.titled(&fig.title, ("sans-serif", 22))?;
    let (w, _) = inner.dim_in_pixel();
    let (maps, side) = inner.split_horizontally(w.saturating_sub(heatmap_side(fig)));
    let (lo, hi) = heatmap_scale(fig);
    let color_of = |v: f64| -> RGBAColor {
        match &fig.categories {
            Some(_) => Palette99::pick(v.max(0.0).round() as usize).to_rgba(),
            None => viridis((v - lo) / (hi - lo)).to_rgba(),
        }
    };
    for (p, area) in fig.panels.iter().zip(maps.split_evenly((rows, cols))) {
        if p.values.is_empty() {
            continue;
        }
        let (x0, x1) = p.x_range;
        let (y0, y1) = p.y_range;
        let mut ctx = ChartBuilder::on(&area)
            .caption(&p.title, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        ctx.configure_mesh()
            .disable_mesh()
            .x_desc(&fig.x_label)
            .y_desc(&fig.y_label)
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 14))
            .x_labels(5)
            .y_labels(5)
            .draw()?;
        let (dx, dy) = ((x1 - x0) / p.nx as f64, (y1 - y0) / p.ny as f64);
        ctx.draw_series((0..p.ny).flat_map(|iy| {
            (0..p.nx).filter_map(move |ix| {
                let v = *p.values.get(iy * p.nx + ix)?;
                if !v.is_finite() {
                    return None;
                }
                let (xa, ya) = (x0 + ix as f64 * dx, y0 + iy as f64 * dy);
                Some(Rectangle::new(
                    [(xa, ya), (xa + dx, ya + dy)],
                    color_of(v).filled(),
                ))
            })
        }))?;
    }
    // Colour bar or category legend.
    match &fig.categories {
        None => {
            let mut bar = ChartBuilder::on(&side)
                .margin_top(40)
                .margin_bottom(60)
                .margin_right(10)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..1.0, lo..hi)?;
            bar.configure_mesh()
                .disable_mesh()
                .disable_x_axis()
                .y_desc(&fig.value_label)
                .label_style(("sans-serif", 12))
                .axis_desc_style(("sans-serif", 14))
                .draw()?;
            let steps = 64;
            bar.draw_series((0..steps).map(|k| {
                let a = lo + (hi - lo) * k as f64 / steps as f64;
                let b = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
                Rectangle::new(
                    [(0.0, a), (1.0, b)],
                    viridis((k as f64 + 0.5) / steps as f64).filled(),
                )
            }))?;
        }
        Some(names) => draw_side_legend(&side, &fig.value_label, &category_legend(names))?,
    }
    Ok(())
}

/// A tick label: integers without a decimal point, other values with up to 4 significant digits.
fn tick(v: &f64) -> String {
    let v = *v;
    if v == 0.0 {
        return "0".into();
    }
    if (v - v.round()).abs() < 1e-9 * v.abs().max(1.0) && v.abs() < 1e15 {
        return format!("{}", v.round() as i64);
    }
    let digits = (3 - v.abs().log10().floor() as i32).clamp(0, 8) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The series' legend box, in `corner`.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    ctx: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    corner: SeriesLabelPosition,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    ctx.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(corner)
        .draw()?;
    Ok(())
}

/// The legend corner with the fewest data points under it.
fn legend_corner(
    points: impl Iterator<Item = (f64, f64)>,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> SeriesLabelPosition {
    // Upper right, upper left, lower right, lower left.
    let mut count = [0usize; 4];
    let (w, h) = ((x1 - x0).max(1e-300), (y1 - y0).max(1e-300));
    for (x, y) in points {
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        let (fx, fy) = ((x - x0) / w, (y - y0) / h);
        let (right, left) = (fx > 0.5, fx < 0.5);
        let (top, bottom) = (fy > 0.65, fy < 0.35);
        count[0] += (right && top) as usize;
        count[1] += (left && top) as usize;
        count[2] += (right && bottom) as usize;
        count[3] += (left && bottom) as usize;
    }
    let best = (0..4).min_by_key(|&i| count[i]).unwrap_or(0);
    match best {
        0 => SeriesLabelPosition::UpperRight,
        1 => SeriesLabelPosition::UpperLeft,
        2 => SeriesLabelPosition::LowerRight,
        _ => SeriesLabelPosition::LowerLeft,
    }
}

#[cfg(test)]
mod tests {
    use super::{Chart, Series, draw_on, register_font, write_png};
    use plotters::prelude::*;

    /// A chart's RGB pixels `[H, W, 3]` at `size` and its plot area, as `line_chart` draws it.
    fn chart_pixels(chart: &Chart, size: (u32, u32)) -> (Vec<u8>, super::PixelArea) {
        register_font();
        let mut rgb = vec![0u8; 3 * (size.0 * size.1) as usize];
        let area = {
            let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
            root.fill(&WHITE).unwrap();
            let area = draw_on(chart, &root, 22).unwrap();
            root.present().unwrap();
            area
        };
        (rgb, area)
    }

    /// The returns figure of a run whose return collapses again and again (issue 36): a sawtooth
    /// of sharp drops. No pixel of the series' colour may lie outside the plot area (thick
    /// polyline joins overshot at every drop, through the title and below the x axis).
    #[test]
    fn a_sawtooth_series_stays_inside_its_plot_area() {
        // Episodes a fraction of a pixel apart whose returns alternate between 200 and 9, then
        // a slower sawtooth: turns of nearly 180 degrees.
        let points: Vec<(f64, f64)> = (0..1200)
            .map(|i| {
                let y = if i < 600 {
                    if i % 2 == 0 { 200.0 } else { 9.0 }
                } else if i % 7 == 6 {
                    9.0
                } else {
                    10.0 + 30.0 * (i % 7) as f64
                };
                (i as f64 * 0.1, y)
            })
            .collect();
        let chart = Chart {
            title: "returns".into(),
            x_label: "episode".into(),
            y_label: "return".into(),
            series: vec![Series {
                name: String::new(),
                points,
                band: vec![],
            }],
        };
        let size = (900, 560);
        let (rgb, (xs, ys)) = chart_pixels(&chart, size);
        if let Some(p) = std::env::var_os("GROVE_SAWTOOTH_PNG") {
            write_png(std::path::Path::new(&p), &rgb, size).unwrap();
        }
        let colour = Palette99::pick(0).to_rgba();
        let (r, g, b) = (colour.0, colour.1, colour.2);
        let mut outside = vec![];
        let mut inside = 0;
        for y in 0..size.1 as i32 {
            for x in 0..size.0 as i32 {
                let i = 3 * (y as usize * size.0 as usize + x as usize);
                if rgb[i..i + 3] == [r, g, b] {
                    if xs.contains(&x) && ys.contains(&y) {
                        inside += 1;
                    } else {
                        outside.push((x, y));
                    }
                }
            }
        }
        assert!(inside > 1000, "the series is drawn ({inside} pixels)");
        assert!(
            outside.is_empty(),
            "{} pixels of the series outside the plot area {xs:?} x {ys:?}, e.g. {:?}",
            outside.len(),
            &outside[..outside.len().min(5)]
        );
    }

    /// Decodes a PNG into (width, height, RGB bytes), expanding a palette.
    fn decode(path: &std::path::Path) -> (u32, u32, Vec<u8>) {
        let mut dec = png::Decoder::new(std::fs::File::open(path).unwrap());
        dec.set_transformations(png::Transformations::EXPAND);
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    #[test]
    fn figures_are_indexed_pngs_exact_up_to_256_colours() {
        let dir = std::env::temp_dir().join(format!("grove-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Three colours: kept exactly.
        let (w, h) = (7u32, 5u32);
        let rgb: Vec<u8> = (0..w * h)
            .flat_map(|i| match i % 3 {
                0 => [255, 255, 255],
                1 => [31, 119, 180],
                _ => [0, 0, 0],
            })
            .collect();
        let path = dir.join("three.png");
        write_png(&path, &rgb, (w, h)).unwrap();
        assert_eq!(decode(&path), (w, h, rgb));
        // A gradient of 4096 colours: quantized to 256, close to the original on average.
        let (w, h) = (64u32, 64u32);
        let rgb: Vec<u8> = (0..w * h)
            .flat_map(|i| [(i % 64 * 4) as u8, (i / 64 * 4) as u8, 128])
            .collect();
        let path = dir.join("gradient.png");
        write_png(&path, &rgb, (w, h)).unwrap();
        let (dw, dh, back) = decode(&path);
        assert_eq!((dw, dh), (w, h));
        let err: Vec<i32> = rgb
            .iter()
            .zip(&back)
            .map(|(&a, &b)| (a as i32 - b as i32).abs())
            .collect();
        let mean = err.iter().sum::<i32>() as f64 / err.len() as f64;
        let worst = err.iter().copied().max().unwrap();
        assert!(
            mean <= 6.0 && worst <= 64,
            "channel error: mean {mean}, largest {worst}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
