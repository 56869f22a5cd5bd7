//! Figures drawn with `plotters`, each written twice from one drawing: a PNG (bitmap backend,
//! drawn at [`SUPERSAMPLE`]× and box-filtered down, so lines, discs and bands are anti-aliased;
//! encoded with `png`) and an SVG beside it. [`Chart`]: line charts with axes, a grid and
//! mean ± std bands clipped to the values the quantity can take ([`Bounds`]), the legend beside
//! the plot area so it covers no data (learning curves, episodes to solve against a
//! parameter). [`Panels`]: environment top views with a chart under each and one legend below
//! all (paper Fig. 4: generated start states and `f0`, `f1`, `f` at several refits). Text uses
//! DejaVu Sans, embedded from `assets/` (its licence beside it), so no system font is needed.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::env::render::{Canvas, RenderError, Rgb};

/// Series colours (matplotlib's tab10), cycled.
pub const PALETTE: [Rgb; 10] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [23, 190, 207],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
];

/// How many times larger than its nominal size a PNG is drawn before it is box-filtered down:
/// plotters' own rasteriser anti-aliases only one-pixel lines and one edge of a polygon.
pub const SUPERSAMPLE: u32 = 3;

/// Opacity of a mean ± std band over white.
const BAND_ALPHA: f64 = 0.18;

/// The family the embedded font is registered as (SVGs name it, so a viewer without DejaVu
/// Sans falls back to its own sans-serif).
const FONT: &str = "sans-serif";

/// Registers the embedded DejaVu Sans with plotters once per process.
fn register_font() -> Result<(), RenderError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    static DEJAVU_SANS: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, DEJAVU_SANS).is_ok()
    });
    ok.then_some(()).ok_or(RenderError::Font)
}

/// A rectangle of a figure in pixels (`x` right, `y` down, ends exclusive).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PixelRect {
    /// Columns.
    pub x: Range<i32>,
    /// Rows.
    pub y: Range<i32>,
}

impl PixelRect {
    /// Whether the two rectangles share a pixel.
    pub fn intersects(&self, other: &PixelRect) -> bool {
        self.x.start < other.x.end
            && other.x.start < self.x.end
            && self.y.start < other.y.end
            && other.y.start < self.y.end
    }

    /// Whether pixel `(x, y)` lies inside.
    pub fn contains(&self, x: i32, y: i32) -> bool {
        self.x.contains(&x) && self.y.contains(&y)
    }

    fn of<DB: DrawingBackend, CT: plotters::coord::CoordTranslate>(
        area: &DrawingArea<DB, CT>,
        scale: u32,
    ) -> Self {
        let (x, y) = area.get_pixel_range();
        let s = scale as i32;
        Self {
            x: x.start / s..x.end / s,
            y: y.start / s..y.end / s,
        }
    }
}

/// Where a figure put its parts, in pixels of its nominal size.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Layout {
    /// The plot areas (inside the axes) of its charts.
    pub plots: Vec<PixelRect>,
    /// The boxes its legends were drawn in.
    pub legends: Vec<PixelRect>,
}

/// A figure that draws itself on any plotters backend, so one drawing gives the PNG and the SVG.
pub trait Figure {
    /// Nominal width and height in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws the figure onto the white `area` of `scale` × [`Figure::size`] pixels: every
    /// pixel measure (line widths, fonts, margins) is multiplied by `scale`.
    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        scale: u32,
    ) -> Result<Layout, RenderError>;
}

/// An RGB image of a [`Figure`] from plotters' bitmap backend, `(0, 0)` at the top left.
#[derive(Debug, Clone)]
pub struct Raster {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
    layout: Layout,
}

impl Raster {
    /// Draws `figure` at [`SUPERSAMPLE`]× and box-filters it down to its nominal size.
    pub fn draw(figure: &impl Figure) -> Result<Self, RenderError> {
        register_font()?;
        let (width, height) = figure.size();
        if width == 0 || height == 0 || width > 8192 || height > 8192 {
            return Err(RenderError::BadSize(width.max(height)));
        }
        let s = SUPERSAMPLE;
        let (big_w, big_h) = (width * s, height * s);
        let mut big = vec![255u8; (big_w * big_h * 3) as usize];
        let layout = {
            // The buffer starts white.
            let root = BitMapBackend::with_buffer(&mut big, (big_w, big_h)).into_drawing_area();
            let layout = figure.draw(&root, s)?;
            root.present()?;
            layout
        };
        let mut rgb = Vec::with_capacity((width * height * 3) as usize);
        let n = s * s;
        for y in 0..height {
            for x in 0..width {
                let mut sum = [0u32; 3];
                for dy in 0..s {
                    let row = ((y * s + dy) * big_w + x * s) as usize * 3;
                    for px in big[row..row + 3 * s as usize].chunks_exact(3) {
                        for k in 0..3 {
                            sum[k] += u32::from(px[k]);
                        }
                    }
                }
                rgb.extend(sum.map(|v| ((v + n / 2) / n) as u8));
            }
        }
        Ok(Self {
            width,
            height,
            rgb,
            layout,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Where the figure put its parts.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The pixel at `(x, y)`, if inside.
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        (x < self.width && y < self.height).then(|| {
            let i = ((y * self.width + x) * 3) as usize;
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    /// The image encoded as an 8-bit RGB PNG.
    pub fn encode_png(&self) -> Result<Vec<u8>, RenderError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.write_header()?.write_image_data(&self.rgb)?;
        }
        Ok(out)
    }
}

/// `figure` as an SVG document (text as `<text>` in the embedded font's metrics).
pub fn svg(figure: &impl Figure) -> Result<String, RenderError> {
    register_font()?;
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, figure.size()).into_drawing_area();
        root.fill(&WHITE)?;
        figure.draw(&root, 1)?;
        root.present()?;
    }
    Ok(out)
}

/// Writes `contents` to `path` through a temporary file in the same directory (named
/// `{name}.tmp.{pid}.{n}`, so writers in several processes never share one), flushed to disk
/// and renamed into place: a reader never sees a half-written file under the final name, and a
/// killed writer leaves at most a temporary file (which the run records' readers skip).
pub fn write_atomically(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(
        ".tmp.{}.{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = PathBuf::from(tmp);
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(contents)?;
        f.sync_all()
    });
    if let Err(e) = written.and_then(|()| std::fs::rename(&tmp, path)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(())
}

/// Writes `{stem}.png` and `{stem}.svg` (the stem's own dots are kept) and returns both paths.
pub fn write_figure(figure: &impl Figure, stem: &Path) -> Result<Vec<PathBuf>, RenderError> {
    let with = |ext: &str| {
        let mut s = stem.as_os_str().to_owned();
        s.push(ext);
        PathBuf::from(s)
    };
    let (png_path, svg_path) = (with(".png"), with(".svg"));
    let write = |path: &PathBuf, bytes: &[u8]| {
        write_atomically(path, bytes).map_err(|source| RenderError::Write {
            path: path.clone(),
            source,
        })
    };
    write(&png_path, &Raster::draw(figure)?.encode_png()?)?;
    write(&svg_path, svg(figure)?.as_bytes())?;
    Ok(vec![png_path, svg_path])
}

/// Pixel measures of a drawing at `scale`.
#[derive(Debug, Clone, Copy)]
struct Px(u32);

impl Px {
    fn i(self, n: i32) -> i32 {
        n * self.0 as i32
    }

    fn u(self, n: u32) -> u32 {
        n * self.0
    }

    fn font(self, size: u32) -> TextStyle<'static> {
        (FONT, f64::from(size * self.0)).into_font().color(&BLACK)
    }
}

fn colour(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// A tick value as text: whole numbers without a fraction, others with at most three digits.
fn tick_label(v: f64) -> String {
    if v.abs() >= 1000.0 || (v.fract() == 0.0 && v.abs() >= 1.0) {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// The values a charted quantity can take (a rate lies in `[0, 1]`, a count of episodes is
/// never negative): a band is clipped to them and a fitted axis never extends past them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Least value (may be `-inf`).
    pub lo: f64,
    /// Greatest value (may be `inf`).
    pub hi: f64,
}

impl Bounds {
    /// Any real value.
    pub const ANY: Self = Self {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };
    /// A rate or probability, in `[0, 1]`.
    pub const RATE: Self = Self { lo: 0.0, hi: 1.0 };
    /// A count, length or density: never negative.
    pub const NON_NEGATIVE: Self = Self {
        lo: 0.0,
        hi: f64::INFINITY,
    };

    /// `[0, hi]`: e.g. episodes to solve, censored at the budget.
    pub fn up_to(hi: f64) -> Self {
        Self { lo: 0.0, hi }
    }

    /// `v` moved into the bounds (NaN stays NaN).
    pub fn clamp(self, v: f64) -> f64 {
        v.max(self.lo).min(self.hi)
    }
}

/// One series of a chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// `(x, y)` points, drawn as a polyline in order (non-finite points are skipped).
    pub points: Vec<[f64; 2]>,
    /// Optional band half-widths (e.g. std), one per point: drawn as a shaded `y ± band`,
    /// clipped to the chart's [`Chart::y_bounds`].
    pub band: Option<Vec<f64>>,
}

impl Series {
    /// The band as `[lower, upper]` per point, clipped to `bounds`; `None` without a band.
    pub fn clipped_band(&self, bounds: Bounds) -> Option<Vec<[f64; 2]>> {
        let band = self.band.as_ref()?;
        Some(
            self.points
                .iter()
                .zip(band)
                .map(|(p, b)| [bounds.clamp(p[1] - b), bounds.clamp(p[1] + b)])
                .collect(),
        )
    }

    fn finite(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            .map(|p| (p[0], p[1]))
    }
}

/// A line chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    /// Title above the plot area (none when empty).
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Fixed y range, or `None` to fit the data (and bands) within [`Chart::y_bounds`].
    pub y_range: Option<[f64; 2]>,
    /// The values the y quantity can take.
    pub y_bounds: Bounds,
}

/// Series with at most this many points get a marker at each point.
const MARKED_POINTS: usize = 20;

impl Chart {
    /// The x range drawn: the data's, padded for markers.
    pub fn x_extent(&self) -> [f64; 2] {
        let Some([lo, hi]) = self.x_data_range() else {
            return [0.0, 1.0];
        };
        if hi - lo < 1e-12 {
            return [lo - 0.5, hi + 0.5];
        }
        let marked = self.series.iter().any(|s| s.points.len() <= MARKED_POINTS);
        let pad = if marked { 0.03 * (hi - lo) } else { 0.0 };
        [lo - pad, hi + pad]
    }

    /// The least and greatest x of the finite points, if any.
    fn x_data_range(&self) -> Option<[f64; 2]> {
        let xs = self.series.iter().flat_map(Series::finite).map(|(x, _)| x);
        xs.fold(None, |r, x| match r {
            None => Some([x, x]),
            Some([lo, hi]) => Some([lo.min(x), hi.max(x)]),
        })
    }

    /// How many x ticks to ask for: one per value when every x is one of a few whole numbers
    /// (agent counts), else up to eight.
    fn x_ticks(&self) -> usize {
        let whole = |x: f64| x.fract() == 0.0;
        match self.x_data_range() {
            Some([lo, hi])
                if hi - lo <= 10.0
                    && self
                        .series
                        .iter()
                        .flat_map(Series::finite)
                        .all(|(x, _)| whole(x)) =>
            {
                (hi - lo) as usize + 1
            }
            _ => 8,
        }
    }

    /// The y range drawn: [`Chart::y_range`], else the data and the clipped bands, padded by
    /// 5% but never past [`Chart::y_bounds`].
    pub fn y_extent(&self) -> [f64; 2] {
        if let Some(r) = self.y_range {
            return r;
        }
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for s in &self.series {
            for (_, y) in s.finite() {
                (lo, hi) = (lo.min(y), hi.max(y));
            }
            for [a, b] in s.clipped_band(self.y_bounds).into_iter().flatten() {
                if a.is_finite() && b.is_finite() {
                    (lo, hi) = (lo.min(a), hi.max(b));
                }
            }
        }
        if !lo.is_finite() {
            return [0.0, 1.0];
        }
        let pad = if hi - lo < 1e-12 {
            0.5 * lo.abs().max(1.0)
        } else {
            0.05 * (hi - lo)
        };
        [
            self.y_bounds.clamp(lo - pad).min(lo),
            self.y_bounds.clamp(hi + pad).max(hi),
        ]
    }

    /// `(label, colour, banded)` of each labelled series, for a legend.
    fn legend_entries(&self) -> Vec<(String, Rgb, bool)> {
        self.series
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.label.is_empty())
            .map(|(k, s)| {
                (
                    s.label.clone(),
                    PALETTE[k % PALETTE.len()],
                    s.band.is_some(),
                )
            })
            .collect()
    }

    /// Draws the chart in `area` (background not filled): title, then the plot with its
    /// legend in a column to the right of the axes, outside the plot area.
    pub fn draw_on<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        scale: u32,
    ) -> Result<Layout, RenderError> {
        let px = Px(scale);
        let area = if self.title.is_empty() {
            area.clone()
        } else {
            area.titled(&self.title, px.font(16))?
        };
        let entries = self.legend_entries();
        let (w, _) = area.dim_in_pixel();
        let legend_w = legend_size(&area, &entries, LegendFlow::Column, px)?.0;
        let (plot_area, legend_area) = area.split_horizontally(w.saturating_sub(legend_w) as i32);
        let plot = self.draw_plot(&plot_area, px)?;
        let mut layout = Layout {
            plots: vec![plot.clone()],
            legends: Vec::new(),
        };
        if !entries.is_empty() {
            // Level with the top of the plot area.
            let top = px.i(plot.y.start) - legend_area.get_pixel_range().1.start;
            let legend_area = legend_area.margin(top.max(0), 0, 0, 0);
            layout
                .legends
                .push(draw_legend(&legend_area, &entries, LegendFlow::Column, px)?);
        }
        Ok(layout)
    }

    /// Axes, grid, bands, lines and markers in `area`; returns the plot area inside the axes.
    fn draw_plot<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        px: Px,
    ) -> Result<PixelRect, RenderError> {
        let [x0, x1] = self.x_extent();
        let [y0, y1] = self.y_extent();
        let mut chart = ChartBuilder::on(area)
            .margin_top(px.i(10))
            .margin_right(px.i(14))
            .margin_left(px.i(4))
            .x_label_area_size(px.i(46))
            .y_label_area_size(px.i(66))
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(self.x_label.as_str())
            .y_desc(self.y_label.as_str())
            .label_style(px.font(12))
            .axis_desc_style(px.font(14))
            .bold_line_style(RGBColor(225, 225, 225).stroke_width(px.u(1)))
            .light_line_style(TRANSPARENT)
            .axis_style(RGBColor(90, 90, 90).stroke_width(px.u(1)))
            .set_all_tick_mark_size(px.i(4))
            .x_labels(self.x_ticks())
            .y_labels(6)
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .draw()?;
        let visible = Bounds { lo: y0, hi: y1 };
        for (k, s) in self.series.iter().enumerate() {
            let Some(band) = s.clipped_band(self.y_bounds) else {
                continue;
            };
            // Upper edge left to right, lower edge back: a polygon (x-monotone, so any
            // scanline fill is exact).
            let pairs: Vec<(f64, [f64; 2])> = s
                .points
                .iter()
                .zip(band)
                .filter(|(p, [a, b])| p[0].is_finite() && a.is_finite() && b.is_finite())
                .map(|(p, [a, b])| (p[0], [visible.clamp(a), visible.clamp(b)]))
                .collect();
            if pairs.len() < 2 {
                continue;
            }
            let outline: Vec<(f64, f64)> = pairs
                .iter()
                .map(|(x, [_, b])| (*x, *b))
                .chain(pairs.iter().rev().map(|(x, [a, _])| (*x, *a)))
                .collect();
            let c = colour(PALETTE[k % PALETTE.len()]);
            chart.draw_series(std::iter::once(Polygon::new(
                outline,
                c.mix(BAND_ALPHA).filled(),
            )))?;
        }
        for (k, s) in self.series.iter().enumerate() {
            let c = colour(PALETTE[k % PALETTE.len()]);
            chart.draw_series(LineSeries::new(s.finite(), c.stroke_width(px.u(2))))?;
            if s.points.len() <= MARKED_POINTS {
                chart.draw_series(s.finite().map(|p| Circle::new(p, px.i(3), c.filled())))?;
            }
        }
        Ok(PixelRect::of(chart.plotting_area(), px.0))
    }

    /// The chart alone on a `width × height` figure.
    pub fn sized(&self, width: u32, height: u32) -> SizedChart<'_> {
        SizedChart {
            chart: self,
            size: (width, height),
        }
    }

    /// Draws the chart alone on a `width × height` figure and writes `{stem}.png` and
    /// `{stem}.svg`; returns both paths.
    pub fn write(&self, stem: &Path, width: u32, height: u32) -> Result<Vec<PathBuf>, RenderError> {
        write_figure(&self.sized(width, height), stem)
    }
}

/// The chart of GENE's densities over the encoding space at one refit (paper Fig. 4, bottom):
/// `f0` (failed states), `f1` (successful states) and `f = |f0 − f1|` from `profile` rows
/// `[z, f0, f1, f]`; untitled.
pub fn density_chart(profile: &[[f64; 4]]) -> Chart {
    let series = |label: &str, j: usize| Series {
        label: label.into(),
        points: profile.iter().map(|p| [p[0], p[j]]).collect(),
        band: None,
    };
    Chart {
        title: String::new(),
        x_label: "encoding z".into(),
        y_label: "density".into(),
        series: vec![series("f0", 1), series("f1", 2), series("f", 3)],
        y_range: None,
        y_bounds: Bounds::NON_NEGATIVE,
    }
}

/// A [`Chart`] alone on a white figure of a given size.
#[derive(Debug, Clone, Copy)]
pub struct SizedChart<'a> {
    chart: &'a Chart,
    size: (u32, u32),
}

impl Figure for SizedChart<'_> {
    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        scale: u32,
    ) -> Result<Layout, RenderError> {
        let px = Px(scale);
        self.chart
            .draw_on(&area.margin(px.i(6), px.i(4), px.i(4), px.i(8)), scale)
    }
}

/// How legend entries follow each other.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LegendFlow {
    /// One under another.
    Column,
    /// Side by side.
    Row,
}

const SWATCH: i32 = 26;
const ENTRY_GAP: i32 = 18;
const LEGEND_PAD: i32 = 8;

/// Width and height (at the drawing's scale) of the legend of `entries`; `(0, 0)` for none.
fn legend_size<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Rgb, bool)],
    flow: LegendFlow,
    px: Px,
) -> Result<(u32, u32), RenderError> {
    if entries.is_empty() {
        return Ok((0, 0));
    }
    let font = px.font(12);
    let mut widths = Vec::with_capacity(entries.len());
    let mut line_h = 0;
    for (label, _, _) in entries {
        let (w, h) = area.estimate_text_size(label, &font)?;
        widths.push(w as i32 + px.i(SWATCH + 6));
        line_h = line_h.max(h as i32);
    }
    let line_h = line_h.max(px.i(12)) + px.i(6);
    let n = entries.len() as i32;
    let (w, h) = match flow {
        LegendFlow::Column => (widths.iter().copied().max().unwrap_or(0), n * line_h),
        LegendFlow::Row => (
            widths.iter().sum::<i32>() + (n - 1) * px.i(ENTRY_GAP),
            line_h,
        ),
    };
    Ok((
        (w + 2 * px.i(LEGEND_PAD)) as u32,
        (h + 2 * px.i(LEGEND_PAD)) as u32,
    ))
}

/// Draws the legend of `entries` from the top left of `area` (a row is centred) and returns
/// the box it covers.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Rgb, bool)],
    flow: LegendFlow,
    px: Px,
) -> Result<PixelRect, RenderError> {
    let (w, h) = legend_size(area, entries, flow, px)?;
    let (aw, _) = area.dim_in_pixel();
    let x0 = match flow {
        LegendFlow::Column => 0,
        LegendFlow::Row => (aw as i32 - w as i32).max(0) / 2,
    };
    let font = px.font(12).pos(Pos::new(HPos::Left, VPos::Center));
    let line_h = (h as i32 - 2 * px.i(LEGEND_PAD))
        / match flow {
            LegendFlow::Column => entries.len() as i32,
            LegendFlow::Row => 1,
        };
    let (mut x, mut y) = (x0 + px.i(LEGEND_PAD), px.i(LEGEND_PAD));
    for (label, c, banded) in entries {
        let mid = y + line_h / 2;
        let c = colour(*c);
        if *banded {
            area.draw(&Rectangle::new(
                [(x, mid - px.i(6)), (x + px.i(SWATCH), mid + px.i(6))],
                c.mix(BAND_ALPHA).filled(),
            ))?;
        }
        area.draw(&PathElement::new(
            vec![(x, mid), (x + px.i(SWATCH), mid)],
            c.stroke_width(px.u(2)),
        ))?;
        area.draw_text(label, &font, (x + px.i(SWATCH + 6), mid))?;
        match flow {
            LegendFlow::Column => y += line_h,
            LegendFlow::Row => {
                let (tw, _) = area.estimate_text_size(label, &font)?;
                x += px.i(SWATCH + 6 + ENTRY_GAP) + tw as i32;
            }
        }
    }
    let (ox, oy) = area.get_base_pixel();
    let s = px.0 as i32;
    Ok(PixelRect {
        x: (ox + x0) / s..(ox + x0 + w as i32) / s,
        y: oy / s..(oy + h as i32) / s,
    })
}

/// One column of a [`Panels`] figure: a titled top view with an optional chart under it.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Title above the top view.
    pub title: String,
    /// The environment's top view (drawn scaled to the column's width).
    pub top_view: Canvas,
    /// A chart under the top view; its title is ignored and its legend is the figure's.
    pub chart: Option<Chart>,
}

/// Top views side by side, each with a chart under it, and one legend below all (the first
/// chart's series): paper Fig. 4's layout.
#[derive(Debug, Clone)]
pub struct Panels {
    /// The columns, left to right.
    pub panels: Vec<Panel>,
    /// Width of a column (and side of its top view) in pixels.
    pub cell: u32,
    /// Height of the charts in pixels.
    pub chart_height: u32,
}

const PANEL_TITLE: u32 = 26;
const PANEL_LEGEND: u32 = 40;

impl Figure for Panels {
    fn size(&self) -> (u32, u32) {
        let charts = self.panels.iter().any(|p| p.chart.is_some());
        let below = if charts {
            self.chart_height + PANEL_LEGEND
        } else {
            0
        };
        (
            self.cell * self.panels.len().max(1) as u32,
            PANEL_TITLE + self.cell + below,
        )
    }

    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        scale: u32,
    ) -> Result<Layout, RenderError> {
        let px = Px(scale);
        let mut layout = Layout::default();
        let entries = self
            .panels
            .iter()
            .find_map(|p| p.chart.as_ref())
            .map(Chart::legend_entries)
            .unwrap_or_default();
        let (w, h) = area.dim_in_pixel();
        let (columns, legend_area) = if entries.is_empty() {
            (area.clone(), None)
        } else {
            let (c, l) = area.split_vertically((h - px.u(PANEL_LEGEND)) as i32);
            (c, Some(l))
        };
        let n = self.panels.len().max(1) as u32;
        let column_w = w / n;
        for (i, panel) in self.panels.iter().enumerate() {
            let column = columns.clone().shrink(
                (i as u32 * column_w, 0),
                (column_w, columns.dim_in_pixel().1),
            );
            let (title, rest) = column.split_vertically(px.i(PANEL_TITLE as i32));
            title.draw_text(
                &panel.title,
                &px.font(13).pos(Pos::new(HPos::Center, VPos::Center)),
                ((column_w / 2) as i32, px.i(PANEL_TITLE as i32) / 2),
            )?;
            let (view, below) = rest.split_vertically(px.i(self.cell as i32));
            // The field square, inset so its frame is visible between columns.
            let inset = px.i(6);
            let side = (px.i(self.cell as i32) - 2 * inset).max(1) as u32;
            let view = view.shrink((inset, 0), (side, side));
            panel.top_view.draw_on(&view)?;
            view.draw(&Rectangle::new(
                [(0, 0), (side as i32 - 1, side as i32 - 1)],
                RGBColor(150, 150, 150).stroke_width(px.u(1)),
            ))?;
            if let Some(chart) = &panel.chart {
                layout.plots.push(chart.draw_plot(&below, px)?);
            }
        }
        if let Some(legend_area) = legend_area {
            let legend_area = legend_area.margin(px.i(4), 0, 0, 0);
            layout
                .legends
                .push(draw_legend(&legend_area, &entries, LegendFlow::Row, px)?);
        }
        Ok(layout)
    }
}

/// Moving average of `xs` over windows of `w` (shorter at the start).
pub fn moving_average(xs: &[f64], w: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(xs.len());
    let mut sum = 0.0;
    for i in 0..xs.len() {
        sum += xs[i];
        if i >= w {
            sum -= xs[i - w];
        }
        out.push(sum / (i + 1).min(w) as f64);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::render::{Overlay, WALL, colour_map, render};

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("gene-plot-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Episodes to solve against p: two methods, the second with a std far larger than its
    /// mean, so an unclipped band would reach far below 0 and above the budget.
    fn episodes_chart(y_range: Option<[f64; 2]>) -> Chart {
        let xs = [0.2, 0.4, 0.6, 0.8, 1.0];
        Chart {
            title: "episodes to solve".into(),
            x_label: "p".into(),
            y_label: "episodes".into(),
            series: vec![
                Series {
                    label: "gene".into(),
                    points: xs.iter().map(|&x| [x, 1000.0 + 500.0 * x]).collect(),
                    band: Some(vec![300.0; 5]),
                },
                Series {
                    label: "a method with a long name".into(),
                    points: xs.iter().map(|&x| [x, 800.0 + 2000.0 * x]).collect(),
                    band: Some(vec![2500.0; 5]),
                },
            ],
            y_range,
            y_bounds: Bounds::up_to(4000.0),
        }
    }

    /// The size and RGB pixels of an 8-bit RGB PNG file, checking its signature.
    fn decode_png(path: &Path) -> ((u32, u32), Vec<u8>) {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut data = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut data).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        data.truncate(info.buffer_size());
        ((info.width, info.height), data)
    }

    /// The pixel row of value `y` in the plot area `plot` showing `[y0, y1]`.
    fn row_of(plot: &PixelRect, [y0, y1]: [f64; 2], y: f64) -> i32 {
        let h = f64::from(plot.y.end - plot.y.start);
        plot.y.start + ((y1 - y) / (y1 - y0) * h).round() as i32
    }

    /// Whether `c` is tinted towards series colour `k` (a band or line) rather than white,
    /// grey (grid, axes, text) or black.
    fn tinted(c: Rgb, k: usize) -> bool {
        let p = PALETTE[k];
        let grey = c[0] == c[1] && c[1] == c[2];
        !grey
            && (0..3).all(|i| (i32::from(c[i]) - 255).signum() == (i32::from(p[i]) - 255).signum())
            && (i32::from(c[2]) - i32::from(c[0])) * (i32::from(p[2]) - i32::from(p[0])) > 0
    }

    #[test]
    fn bands_are_clipped_to_the_quantity_bounds() {
        let chart = episodes_chart(None);
        let band = chart.series[1].clipped_band(chart.y_bounds).unwrap();
        assert_eq!(
            band[0],
            [0.0, 3700.0],
            "800 + 400 ± 2500, clipped below at 0"
        );
        assert_eq!(
            band[4],
            [300.0, 4000.0],
            "2800 ± 2500, clipped above at the budget"
        );
        // A fitted axis stops at the bounds.
        assert_eq!(chart.y_extent(), [0.0, 4000.0]);
        // Drawn with room beyond the bounds: no band pixel below 0 or above the budget.
        let range = [-1500.0, 5500.0];
        let raster = Raster::draw(&episodes_chart(Some(range)).sized(720, 420)).unwrap();
        let plot = &raster.layout().plots[0];
        let (zero, budget) = (row_of(plot, range, 0.0), row_of(plot, range, 4000.0));
        let mut inside = 0;
        for y in plot.y.clone() {
            for x in plot.x.clone() {
                let c = raster.pixel(x as u32, y as u32).unwrap();
                if tinted(c, 1) {
                    assert!(
                        (budget - 1..=zero + 1).contains(&y),
                        "band pixel {c:?} at ({x}, {y}) beyond [0, 4000] (rows {budget}..={zero})"
                    );
                    inside += 1;
                }
            }
        }
        assert!(inside > 10_000, "the band is drawn ({inside} px)");
    }

    #[test]
    fn png_and_svg_are_both_written_and_parse() {
        let dir = temp_dir("formats");
        let chart = episodes_chart(None);
        let written = chart
            .write(&dir.join("episodes_vs_p_maze"), 720, 420)
            .unwrap();
        assert_eq!(
            written,
            [
                dir.join("episodes_vs_p_maze.png"),
                dir.join("episodes_vs_p_maze.svg")
            ]
        );
        assert_eq!(decode_png(&written[0]).0, (720, 420));
        let svg = std::fs::read_to_string(&written[1]).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..40]);
        assert!(svg.contains(r#"xmlns="http://www.w3.org/2000/svg""#));
        assert!(svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains(r#"width="720" height="420""#));
        for part in [
            "<polygon",
            "<polyline",
            "<text",
            "a method with a long name",
        ] {
            assert!(svg.contains(part), "{part}");
        }
        // Every tag that opens closes: a cheap well-formedness check.
        let opened = svg.matches('<').count();
        assert_eq!(opened, svg.matches('>').count());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_legend_lies_beside_the_plot_area_and_data_only_inside_it() {
        let raster = Raster::draw(&episodes_chart(None).sized(720, 420)).unwrap();
        let layout = raster.layout();
        let (plot, legend) = (&layout.plots[0], &layout.legends[0]);
        assert!(!plot.intersects(legend), "{plot:?} {legend:?}");
        assert!(legend.x.start >= plot.x.end, "to the right");
        assert!(legend.x.end <= 720 && plot.x.start > 0);
        // A series' exact colour (its line, its markers, its legend swatch) is only ever
        // inside the plot area or the legend box, and in both.
        for k in 0..2 {
            let (mut in_plot, mut in_legend) = (0, 0);
            for y in 0..420 {
                for x in 0..720 {
                    if raster.pixel(x, y) == Some(PALETTE[k]) {
                        let (x, y) = (x as i32, y as i32);
                        assert!(
                            plot.contains(x, y) || legend.contains(x, y),
                            "series {k} at ({x}, {y})"
                        );
                        in_plot += i32::from(plot.contains(x, y));
                        in_legend += i32::from(legend.contains(x, y));
                    }
                }
            }
            assert!(
                in_plot > 100 && in_legend > 10,
                "{k}: {in_plot} {in_legend}"
            );
        }
    }

    #[test]
    fn panels_put_top_views_over_charts_and_one_legend_below_all() {
        let maze =
            crate::env::maze::Maze::serpentine_for_tests(crate::env::maze::WallContact::Slide);
        let heat = [[0.5f32, 0.5]; 10];
        let overlay = Overlay {
            heat: &heat,
            bins: 10,
            size: 200,
            ..Default::default()
        };
        let profile: Vec<[f64; 4]> = (0..50)
            .map(|i| {
                let z = f64::from(i) / 49.0;
                [z, z, 2.0 * z, z]
            })
            .collect();
        let panel = |title: &str| Panel {
            title: title.into(),
            top_view: render(&maze, &overlay).unwrap(),
            chart: Some(density_chart(&profile)),
        };
        let figure = Panels {
            panels: vec![panel("refit 1"), panel("refit 2")],
            cell: 200,
            chart_height: 160,
        };
        assert_eq!(figure.size(), (400, 26 + 200 + 160 + 40));
        let raster = Raster::draw(&figure).unwrap();
        let layout = raster.layout();
        assert_eq!(layout.plots.len(), 2);
        let legend = &layout.legends[0];
        for plot in &layout.plots {
            assert!(!plot.intersects(legend) && plot.y.start >= 26 + 200);
            assert!(legend.y.start >= plot.y.end, "below the charts");
        }
        // The top view of column 1 (inset 6 px, under the 26 px title): the serpentine's
        // row-1 wall at (0.3, 0.85) and the heat bin at the centre.
        let side = 200.0 - 12.0;
        let at = |x: f32, y: f32| (200 + 6 + (x * side) as u32, 26 + ((1.0 - y) * side) as u32);
        let (wx, wy) = at(0.3, 0.85);
        assert_eq!(raster.pixel(wx, wy), Some(WALL));
        let (hx, hy) = at(0.55, 0.55);
        assert_ne!(raster.pixel(hx, hy), Some([255; 3]));
        let dir = temp_dir("panels");
        let written = write_figure(&figure, &dir.join("generated_starts")).unwrap();
        assert!(
            std::fs::read_to_string(&written[1])
                .unwrap()
                .starts_with("<svg")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_run_directory_gets_its_learning_curve_and_generated_starts_as_png_and_svg() {
        let dir = temp_dir("run");
        let mut curve =
            String::from("episode,success,generated_start,eval_success,steps,eval_gait_std\n");
        for e in 0..400 {
            let eval = if e % 10 == 0 { "1" } else { "" };
            let (success, generated) = (u8::from(e % 3 == 0), u8::from(e % 5 != 0));
            curve += &format!("{e},{success},{generated},{eval},10,\n");
        }
        std::fs::write(dir.join("curve.csv"), curve).unwrap();
        let profile: Vec<[f64; 4]> = (0..50)
            .map(|i| {
                let z = f64::from(i) / 10.0 - 2.5;
                let f0 = (-z * z).exp();
                [z, f0, 0.0, f0]
            })
            .collect();
        // Every generated start in the corridor at (0.61, 0.51), inside bin (18, 15) of 30.
        let refit = |refit: u32| {
            serde_json::json!({"refit": refit, "episode": 200 * refit,
                               "starts": vec![[0.61, 0.51]; 20], "profile": profile})
        };
        let detail = serde_json::json!({"version": crate::experiment::RECORD_VERSION,
                                        "env": {"name": "maze"}, "refits": [refit(1), refit(2)]});
        std::fs::write(dir.join("refits.json"), detail.to_string()).unwrap();
        let written = crate::experiment::plot_run(&dir).unwrap();
        let names: Vec<_> = written.iter().map(|p| p.file_name().unwrap()).collect();
        assert_eq!(
            names,
            [
                "learning_curve.png",
                "learning_curve.svg",
                "generated_starts.png",
                "generated_starts.svg"
            ]
        );
        for svg in [&written[1], &written[3]] {
            assert!(std::fs::read_to_string(svg).unwrap().starts_with("<svg"));
        }
        let ((w, h), rgb) = decode_png(&written[2]);
        assert_eq!((w, h), (600, 26 + 300 + 240 + 40));
        // Column 2's top view: 6 px in, under the 26 px title, 288 px square.
        let at = |x: f32, y: f32| {
            let (px, py) = (306 + (x * 288.0) as u32, 26 + ((1.0 - y) * 288.0) as u32);
            let i = ((py * w + px) * 3) as usize;
            [rgb[i], rgb[i + 1], rgb[i + 2]]
        };
        use crate::env::StartStates;
        assert!(!crate::env::maze::Maze::default().is_valid_state(&[0.7, 0.8]));
        assert_eq!(at(0.7, 0.8), WALL, "a wall of the default maze");
        let heat = colour_map(1.0).map(|c| (255.0 + 0.85 * (f32::from(c) - 255.0)).round() as u8);
        assert_eq!(at(0.615, 0.52), heat, "the heat bin of every start");
        assert_eq!(at(0.3, 0.5), [255; 3], "free and without starts");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(0.6000000000000001), "0.6");
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(200.0), "200");
        assert_eq!(tick_label(2.5), "2.5");
        assert_eq!(tick_label(4000.0), "4000");
        // Agent counts 2, 3, 4 get a tick each; p values up to eight.
        let mut chart = episodes_chart(None);
        assert_eq!(chart.x_ticks(), 8);
        for s in &mut chart.series {
            s.points = vec![[2.0, 1.0], [3.0, 2.0], [4.0, 3.0]];
        }
        assert_eq!(chart.x_ticks(), 3);
    }

    #[test]
    fn moving_average_matches_hand_values() {
        assert_eq!(
            moving_average(&[1.0, 0.0, 1.0, 1.0], 2),
            vec![1.0, 0.5, 0.5, 1.0]
        );
    }
}
