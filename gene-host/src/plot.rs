//! Figures as PNG: line charts with axes, ticks, labels and mean ± std bands (learning curves,
//! episodes to solve against a parameter) and panels that combine an environment's top view
//! with charts (paper Fig. 4: generated start states and `f0`, `f1`, `f` at several refits).
//! Text uses the public-domain 8×8 bitmap font of `font8x8`, so no system font is needed.

use std::path::Path;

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

/// An RGB raster image, `(0, 0)` at the top left.
#[derive(Debug, Clone)]
pub struct Image {
    width: u32,
    height: u32,
    pixels: Vec<Rgb>,
}

impl Image {
    /// A white image.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            pixels: vec![[255, 255, 255]; (width * height) as usize],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The pixel at `(x, y)`, if inside.
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        (x < self.width && y < self.height).then(|| self.pixels[(y * self.width + x) as usize])
    }

    /// Blend colour `c` into pixel `(x, y)` with opacity `alpha`; outside pixels are ignored.
    pub fn blend(&mut self, x: i64, y: i64, c: Rgb, alpha: f32) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let p = &mut self.pixels[(y as u32 * self.width + x as u32) as usize];
        for k in 0..3 {
            p[k] = (p[k] as f32 * (1.0 - alpha) + c[k] as f32 * alpha).round() as u8;
        }
    }

    /// Fill the pixel rectangle `[x0, x1) × [y0, y1)`.
    pub fn fill(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb, alpha: f32) {
        for y in y0..y1 {
            for x in x0..x1 {
                self.blend(x, y, c, alpha);
            }
        }
    }

    /// A line `width` pixels thick from `a` to `b` (pixel coordinates).
    pub fn line(&mut self, a: [f32; 2], b: [f32; 2], width: f32, c: Rgb) {
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (len * 2.0).ceil().max(1.0) as usize;
        let half = (width / 2.0).max(0.5);
        for i in 0..=n {
            let t = i as f32 / n as f32;
            let (x, y) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
            let (x0, x1) = ((x - half).round() as i64, (x + half).round() as i64);
            let (y0, y1) = ((y - half).round() as i64, (y + half).round() as i64);
            self.fill(x0, y0, x1.max(x0 + 1), y1.max(y0 + 1), c, 1.0);
        }
    }

    /// `text` with its top-left corner at `(x, y)`, each glyph 8·`scale` pixels square.
    /// Characters outside ASCII are drawn as `?`.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: u32, c: Rgb) {
        for (i, ch) in text.chars().enumerate() {
            let code = if ch.is_ascii() {
                ch as usize
            } else {
                b'?' as usize
            };
            let glyph = font8x8::legacy::BASIC_LEGACY[code];
            let gx = x + (i as i64) * 8 * scale as i64;
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        let (px, py) = (gx + col * scale as i64, y + row as i64 * scale as i64);
                        self.fill(px, py, px + scale as i64, py + scale as i64, c, 1.0);
                    }
                }
            }
        }
    }

    /// Width in pixels of `text` at `scale`.
    pub fn text_width(text: &str, scale: u32) -> i64 {
        text.chars().count() as i64 * 8 * scale as i64
    }

    /// Copy an environment top view into the image at `(x, y)`.
    pub fn blit(&mut self, canvas: &Canvas, x: i64, y: i64) {
        for cy in 0..canvas.size() {
            for cx in 0..canvas.size() {
                if let Some(c) = canvas.pixel(cx, cy) {
                    self.blend(x + cx as i64, y + cy as i64, c, 1.0);
                }
            }
        }
    }

    /// Encode as an 8-bit RGB PNG.
    pub fn write_png(&self, path: &Path) -> Result<(), RenderError> {
        let file = std::fs::File::create(path)?;
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        let data: Vec<u8> = self.pixels.iter().flatten().copied().collect();
        w.write_image_data(&data)?;
        Ok(())
    }
}

/// One series of a chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// `(x, y)` points, drawn as a polyline in order.
    pub points: Vec<[f64; 2]>,
    /// Optional band half-widths (e.g. std), one per point: drawn as a shaded `y ± band`.
    pub band: Option<Vec<f64>>,
}

/// A line chart in a rectangle of an image.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    /// Title above the plot area.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Fixed y range, or `None` to fit the data.
    pub y_range: Option<[f64; 2]>,
}

/// Up to ~6 "nice" tick values covering `[lo, hi]`.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + step * 1e-9 {
        out.push(if t.abs() < step * 1e-9 { 0.0 } else { t });
        t += step;
    }
    out
}

fn fmt_tick(v: f64) -> String {
    if v.abs() >= 1000.0 || (v.fract() == 0.0 && v.abs() >= 1.0) {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

impl Chart {
    /// Draw into `img` inside the pixel rectangle at `(x, y)` of `w × h`.
    pub fn draw(&self, img: &mut Image, x: i64, y: i64, w: i64, h: i64) {
        let (left, right, top, bottom) = (x + 64, x + w - 12, y + 28, y + h - 40);
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for s in &self.series {
            for (i, p) in s.points.iter().enumerate() {
                let b = s.band.as_ref().map_or(0.0, |b| b[i]);
                x0 = x0.min(p[0]);
                x1 = x1.max(p[0]);
                y0 = y0.min(p[1] - b);
                y1 = y1.max(p[1] + b);
            }
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if let Some([a, b]) = self.y_range {
            (y0, y1) = (a, b);
        }
        if x1 - x0 < 1e-12 {
            x1 = x0 + 1.0;
        }
        if y1 - y0 < 1e-12 {
            y1 = y0 + 1.0;
        }
        let px = |v: f64| left as f32 + ((v - x0) / (x1 - x0)) as f32 * (right - left) as f32;
        let py = |v: f64| bottom as f32 - ((v - y0) / (y1 - y0)) as f32 * (bottom - top) as f32;
        let grey = [200, 200, 200];
        let black = [0, 0, 0];
        for t in ticks(y0, y1) {
            let yy = py(t);
            img.line([left as f32, yy], [right as f32, yy], 1.0, grey);
            let label = fmt_tick(t);
            img.text(
                left - 6 - Image::text_width(&label, 1),
                yy as i64 - 4,
                &label,
                1,
                black,
            );
        }
        for t in ticks(x0, x1) {
            let xx = px(t);
            img.line([xx, top as f32], [xx, bottom as f32], 1.0, grey);
            let label = fmt_tick(t);
            img.text(
                xx as i64 - Image::text_width(&label, 1) / 2,
                bottom + 6,
                &label,
                1,
                black,
            );
        }
        for (k, s) in self.series.iter().enumerate() {
            let c = PALETTE[k % PALETTE.len()];
            if let Some(band) = &s.band {
                for (w2, b2) in s.points.windows(2).zip(band.windows(2)) {
                    let (xa, xb) = (px(w2[0][0]) as i64, px(w2[1][0]) as i64);
                    for xx in xa..=xb.max(xa) {
                        let t = if xb > xa {
                            (xx - xa) as f64 / (xb - xa) as f64
                        } else {
                            0.0
                        };
                        let m = w2[0][1] + t * (w2[1][1] - w2[0][1]);
                        let b = b2[0] + t * (b2[1] - b2[0]);
                        let (ya, yb) = (
                            py(m + b).max(top as f32) as i64,
                            py(m - b).min(bottom as f32) as i64,
                        );
                        img.fill(xx, ya, xx + 1, yb + 1, c, 0.15);
                    }
                }
            }
            for w2 in s.points.windows(2) {
                img.line(
                    [px(w2[0][0]), py(w2[0][1])],
                    [px(w2[1][0]), py(w2[1][1])],
                    2.0,
                    c,
                );
            }
            if s.points.len() == 1 {
                let (cx, cy) = (px(s.points[0][0]) as i64, py(s.points[0][1]) as i64);
                img.fill(cx - 2, cy - 2, cx + 3, cy + 3, c, 1.0);
            }
        }
        // Legend, top right inside the plot area, over every series and band.
        for (k, s) in self.series.iter().enumerate() {
            let c = PALETTE[k % PALETTE.len()];
            let ly = top + 6 + 12 * k as i64;
            let lx = right - 8 - Image::text_width(&s.label, 1) - 18;
            img.fill(lx - 2, ly - 1, right - 6, ly + 10, [255, 255, 255], 0.8);
            img.fill(lx, ly + 3, lx + 12, ly + 5, c, 1.0);
            img.text(lx + 16, ly, &s.label, 1, black);
        }
        for (a, b) in [
            ((left, top), (right, top)),
            ((left, bottom), (right, bottom)),
            ((left, top), (left, bottom)),
            ((right, top), (right, bottom)),
        ] {
            img.line(
                [a.0 as f32, a.1 as f32],
                [b.0 as f32, b.1 as f32],
                1.0,
                black,
            );
        }
        img.text(
            x + (w - Image::text_width(&self.title, 1)) / 2,
            y + 8,
            &self.title,
            1,
            black,
        );
        img.text(
            left + (right - left - Image::text_width(&self.x_label, 1)) / 2,
            bottom + 22,
            &self.x_label,
            1,
            black,
        );
        img.text(x + 4, top - 14, &self.y_label, 1, black);
    }

    /// Draw alone on a `w × h` image and write it as PNG.
    pub fn write_png(&self, path: &Path, w: u32, h: u32) -> Result<(), RenderError> {
        let mut img = Image::new(w, h);
        self.draw(&mut img, 0, 0, w as i64, h as i64);
        img.write_png(path)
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

    #[test]
    fn ticks_are_nice_and_cover_the_range() {
        assert_eq!(
            ticks(0.0, 1.0),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        let t = ticks(3.0, 1234.0);
        assert!(t.len() >= 3 && t.len() <= 7 && t[0] >= 3.0 && *t.last().unwrap() <= 1234.0);
        assert_eq!(fmt_tick(0.25), "0.25");
        assert_eq!(fmt_tick(200.0), "200");
    }

    #[test]
    fn moving_average_matches_hand_values() {
        assert_eq!(
            moving_average(&[1.0, 0.0, 1.0, 1.0], 2),
            vec![1.0, 0.5, 0.5, 1.0]
        );
    }

    #[test]
    fn chart_draws_text_lines_and_bands_into_a_png() {
        let chart = Chart {
            title: "learning curve".into(),
            x_label: "episode".into(),
            y_label: "success".into(),
            series: vec![Series {
                label: "gene".into(),
                points: (0..50)
                    .map(|i| [i as f64, (i as f64 / 50.0).powi(2)])
                    .collect(),
                band: Some(vec![0.1; 50]),
            }],
            y_range: Some([0.0, 1.0]),
        };
        let mut img = Image::new(400, 300);
        chart.draw(&mut img, 0, 0, 400, 300);
        let coloured = (0..300)
            .flat_map(|y| (0..400).map(move |x| (x, y)))
            .filter(|&(x, y)| img.pixel(x, y) == Some(PALETTE[0]))
            .count();
        assert!(coloured > 100, "the series line is drawn ({coloured} px)");
        let dark = (0..300)
            .flat_map(|y| (0..400).map(move |x| (x, y)))
            .filter(|&(x, y)| img.pixel(x, y) == Some([0, 0, 0]))
            .count();
        assert!(dark > 500, "axes and text are drawn ({dark} px)");
        let dir = std::env::temp_dir().join(format!("gene-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("chart.png");
        chart.write_png(&path, 400, 300).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
