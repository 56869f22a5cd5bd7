//! Top-view PNG rendering of the `[0,1]^2` field shared by the three envs: walls, start, goal,
//! agents and landmarks ([`Scene`]), trajectories as polylines, and a heatmap of a set of 2-D
//! states (binned counts, viridis-like colour map) under the walls. The paper's Fig. 3b/4/5
//! style pictures are drawn with [`render_png`].

use super::coop_nav::{AGENT_RADIUS, CoopNav, OCCUPY_RADIUS};
use super::maze::{Maze, Rect};
use super::maze_ant::{LIMB_RADIUS, MazeAnt};
use std::path::Path;
use thiserror::Error;

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Wall colour.
pub const WALL: Rgb = [60, 60, 60];
/// Start marker colour.
pub const START: Rgb = [30, 160, 60];
/// Goal marker colour.
pub const GOAL: Rgb = [210, 40, 40];
/// Agent colours, cycled by agent index (also used for trajectories).
pub const AGENTS: [Rgb; 4] = [
    [30, 90, 220],
    [230, 140, 20],
    [150, 60, 190],
    [20, 170, 170],
];

/// A rendering failure.
#[derive(Debug, Error)]
pub enum RenderError {
    /// The canvas size is zero or larger than 8192 pixels.
    #[error("canvas size must be 1..=8192 pixels, got {0}")]
    BadSize(u32),
    /// The heatmap bin count is zero or larger than the canvas.
    #[error("heatmap bins must be 1..=canvas size, got {0}")]
    BadBins(usize),
    /// PNG encoding failed.
    #[error("PNG encoding: {0}")]
    Encode(#[from] png::EncodingError),
    /// Writing the file failed.
    #[error("writing the PNG: {0}")]
    Io(#[from] std::io::Error),
}

/// A square RGB image of the `[0,1]^2` field, `y` pointing up.
#[derive(Debug, Clone)]
pub struct Canvas {
    size: u32,
    pixels: Vec<Rgb>,
}

impl Canvas {
    /// A white canvas of `size × size` pixels (1..=8192).
    pub fn new(size: u32) -> Result<Self, RenderError> {
        if size == 0 || size > 8192 {
            return Err(RenderError::BadSize(size));
        }
        Ok(Self {
            size,
            pixels: vec![[255; 3]; (size * size) as usize],
        })
    }

    /// Side length in pixels.
    pub fn size(&self) -> u32 {
        self.size
    }

    /// The pixel at column `x`, row `y` (row 0 at the top), if inside.
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        (x < self.size && y < self.size).then(|| self.pixels[(y * self.size + x) as usize])
    }

    /// Field point → pixel coordinates (fractional; row 0 at the top).
    fn to_px(&self, p: [f32; 2]) -> [f32; 2] {
        let s = self.size as f32;
        [p[0] * s, (1.0 - p[1]) * s]
    }

    fn blend(&mut self, x: i64, y: i64, c: Rgb, alpha: f32) {
        if x < 0 || y < 0 || x >= self.size as i64 || y >= self.size as i64 {
            return;
        }
        let px = &mut self.pixels[(y as u64 * self.size as u64 + x as u64) as usize];
        for k in 0..3 {
            px[k] = (px[k] as f32 * (1.0 - alpha) + c[k] as f32 * alpha).round() as u8;
        }
    }

    /// Fills a field rectangle.
    pub fn fill_rect(&mut self, r: Rect, c: Rgb) {
        let a = self.to_px([r.x0, r.y1]);
        let b = self.to_px([r.x1, r.y0]);
        for y in a[1].round() as i64..b[1].round() as i64 {
            for x in a[0].round() as i64..b[0].round() as i64 {
                self.blend(x, y, c, 1.0);
            }
        }
    }

    /// Fills a disc of field radius `r` (at least one pixel).
    pub fn disc(&mut self, centre: [f32; 2], r: f32, c: Rgb) {
        self.annulus(centre, 0.0, r, c);
    }

    /// Draws a circle outline of field radius `r`, `width` pixels thick.
    pub fn ring(&mut self, centre: [f32; 2], r: f32, width: f32, c: Rgb) {
        let rp = r * self.size as f32;
        let inner = ((rp - width).max(0.0)) / self.size as f32;
        self.annulus(centre, inner, r, c);
    }

    fn annulus(&mut self, centre: [f32; 2], r_in: f32, r_out: f32, c: Rgb) {
        let p = self.to_px(centre);
        let s = self.size as f32;
        let (ri, ro) = (r_in * s, (r_out * s).max(1.0));
        let (x0, x1) = ((p[0] - ro).floor() as i64, (p[0] + ro).ceil() as i64);
        let (y0, y1) = ((p[1] - ro).floor() as i64, (p[1] + ro).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 + 0.5 - p[0], y as f32 + 0.5 - p[1]);
                let d = (dx * dx + dy * dy).sqrt();
                if d <= ro && d >= ri {
                    self.blend(x, y, c, 1.0);
                }
            }
        }
    }

    /// Draws a polyline through field points, `width` pixels thick.
    pub fn polyline(&mut self, points: &[[f32; 2]], width: f32, c: Rgb) {
        let half = (width / 2.0).max(0.5);
        for w in points.windows(2) {
            let (a, b) = (self.to_px(w[0]), self.to_px(w[1]));
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            let n = (len * 2.0).ceil().max(1.0) as usize;
            for i in 0..=n {
                let t = i as f32 / n as f32;
                let (x, y) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
                for yy in (y - half).round() as i64..=(y + half).round() as i64 - 1 {
                    for xx in (x - half).round() as i64..=(x + half).round() as i64 - 1 {
                        self.blend(xx, yy, c, 1.0);
                    }
                }
            }
        }
    }

    /// Overlays binned counts of `states` (points in `[0,1]^2`; others are skipped) on a
    /// `bins × bins` grid, coloured by [`colour_map`] of count / max count; empty bins are left
    /// as they are. Returns the largest bin count.
    pub fn heatmap(
        &mut self,
        states: &[[f32; 2]],
        bins: usize,
        alpha: f32,
    ) -> Result<u32, RenderError> {
        if bins == 0 || bins > self.size as usize {
            return Err(RenderError::BadBins(bins));
        }
        let counts = bin_counts(states, bins);
        let max = counts.iter().copied().max().unwrap_or(0);
        if max == 0 {
            return Ok(0);
        }
        let s = self.size as usize;
        for py in 0..s {
            // Row 0 is the top of the field.
            let by = bins - 1 - (py * bins / s);
            for px in 0..s {
                let bx = px * bins / s;
                let n = counts[by * bins + bx];
                if n > 0 {
                    let c = colour_map(n as f32 / max as f32);
                    self.blend(px as i64, py as i64, c, alpha);
                }
            }
        }
        Ok(max)
    }

    /// The image encoded as an 8-bit RGB PNG.
    pub fn encode_png(&self) -> Result<Vec<u8>, RenderError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.size, self.size);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header()?;
            let data: Vec<u8> = self.pixels.iter().flatten().copied().collect();
            w.write_image_data(&data)?;
        }
        Ok(out)
    }

    /// Writes the image as a PNG file.
    pub fn write_png(&self, path: &Path) -> Result<(), RenderError> {
        std::fs::write(path, self.encode_png()?)?;
        Ok(())
    }
}

/// Counts of points per bin of a `bins × bins` grid over `[0,1]^2`, row-major from the bottom
/// row (`y` up); points outside the field or not finite are skipped.
pub fn bin_counts(states: &[[f32; 2]], bins: usize) -> Vec<u32> {
    let mut counts = vec![0u32; bins * bins];
    for p in states {
        if !(0.0..=1.0).contains(&p[0]) || !(0.0..=1.0).contains(&p[1]) {
            continue;
        }
        let bx = ((p[0] * bins as f32) as usize).min(bins - 1);
        let by = ((p[1] * bins as f32) as usize).min(bins - 1);
        counts[by * bins + bx] += 1;
    }
    counts
}

/// A viridis-like colour map of `t ∈ [0,1]` (dark purple → blue → green → yellow).
pub fn colour_map(t: f32) -> Rgb {
    const STOPS: [Rgb; 5] = [
        [68, 1, 84],
        [59, 82, 139],
        [33, 145, 140],
        [94, 201, 98],
        [253, 231, 37],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f32;
    let i = (x as usize).min(STOPS.len() - 2);
    let f = x - i as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [0, 1, 2].map(|k| (a[k] as f32 + f * (b[k] as f32 - a[k] as f32)).round() as u8)
}

/// Something drawn on the top view: static scenery (walls, start, goal, landmarks) and the
/// current agents.
pub trait Scene {
    /// Walls and other obstacles, drawn over the heatmap.
    fn draw_scenery(&self, canvas: &mut Canvas);
    /// The agents at their current positions, drawn last.
    fn draw_agents(&self, canvas: &mut Canvas);
}

impl Scene for Maze {
    fn draw_scenery(&self, canvas: &mut Canvas) {
        let l = &self.config().layout;
        for w in &l.walls {
            canvas.fill_rect(*w, WALL);
        }
        canvas.disc(l.start, 0.015, START);
        canvas.ring(l.goal, l.goal_radius, 2.0, GOAL);
    }

    fn draw_agents(&self, canvas: &mut Canvas) {
        canvas.disc(self.position(), 0.012, AGENTS[0]);
    }
}

impl Scene for CoopNav {
    fn draw_scenery(&self, canvas: &mut Canvas) {
        for l in self.landmarks() {
            canvas.ring(*l, OCCUPY_RADIUS, 2.0, GOAL);
            canvas.disc(*l, 0.015, [0, 0, 0]);
        }
        for p in self.initial_positions() {
            canvas.disc(p, 0.005, START);
        }
    }

    fn draw_agents(&self, canvas: &mut Canvas) {
        for (i, p) in self.positions().iter().enumerate() {
            canvas.disc(*p, AGENT_RADIUS, AGENTS[i % AGENTS.len()]);
        }
    }
}

impl Scene for MazeAnt {
    fn draw_scenery(&self, canvas: &mut Canvas) {
        for w in self.walls() {
            canvas.fill_rect(*w, WALL);
        }
        canvas.disc(self.config().start, 0.015, START);
        canvas.ring(self.config().goal, self.config().goal_radius, 2.0, GOAL);
    }

    fn draw_agents(&self, canvas: &mut Canvas) {
        let limb_px = 2.0 * LIMB_RADIUS / self.config().scale * canvas.size() as f32;
        for leg in self.legs_xy() {
            canvas.polyline(&leg, limb_px.max(1.0), AGENTS[1]);
        }
        canvas.disc(self.torso_xy(), self.torso_radius_normalised(), AGENTS[0]);
    }
}

/// What to draw on top of a scene.
#[derive(Debug, Clone, Copy)]
pub struct Overlay<'a> {
    /// Trajectories (field points), each a polyline in its agent colour (cycled).
    pub trajectories: &'a [Vec<[f32; 2]>],
    /// States to bin into a heatmap (e.g. generated start states); empty for none.
    pub heat: &'a [[f32; 2]],
    /// Heatmap bins per side.
    pub bins: usize,
    /// Canvas side in pixels.
    pub size: u32,
}

impl Default for Overlay<'_> {
    fn default() -> Self {
        Self {
            trajectories: &[],
            heat: &[],
            bins: 50,
            size: 512,
        }
    }
}

/// Draws heatmap, scenery, trajectories and agents, in that order.
pub fn render(scene: &dyn Scene, overlay: &Overlay<'_>) -> Result<Canvas, RenderError> {
    let mut canvas = Canvas::new(overlay.size)?;
    if !overlay.heat.is_empty() {
        canvas.heatmap(overlay.heat, overlay.bins, 0.85)?;
    }
    scene.draw_scenery(&mut canvas);
    for (i, t) in overlay.trajectories.iter().enumerate() {
        canvas.polyline(t, 2.0, AGENTS[i % AGENTS.len()]);
    }
    scene.draw_agents(&mut canvas);
    Ok(canvas)
}

/// [`render`]s and writes the PNG to `path`.
pub fn render_png(
    scene: &dyn Scene,
    overlay: &Overlay<'_>,
    path: &Path,
) -> Result<(), RenderError> {
    render(scene, overlay)?.write_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::coop_nav::CoopNavConfig;
    use crate::env::{Env, ParallelEnv};

    #[test]
    fn maze_png_with_trajectory_and_heatmap_is_written_with_a_valid_header() {
        // The serpentine layout: its row-1 wall is what the pixel checks below look at.
        let mut maze = Maze::serpentine_for_tests(crate::env::maze::WallContact::Slide);
        maze.reset(None);
        let mut traj = vec![maze.position()];
        for _ in 0..15 {
            maze.step(&[1.0, 0.0]).unwrap();
            traj.push(maze.position());
        }
        let heat: Vec<[f32; 2]> = (0..500)
            .map(|i| [0.05 + 0.8 * (i as f32 / 500.0), 0.95])
            .collect();
        let dir = std::env::temp_dir().join(format!("gene-render-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("maze.png");
        let overlay = Overlay {
            trajectories: &[traj],
            heat: &heat,
            bins: 20,
            size: 200,
        };
        render_png(&maze, &overlay, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR: width and height, big-endian, at bytes 16..24.
        assert_eq!(&bytes[16..24], &[0, 0, 0, 200, 0, 0, 0, 200]);
        assert!(bytes.len() > 500, "{} bytes", bytes.len());
        std::fs::remove_dir_all(&dir).unwrap();

        let c = render(&maze, &overlay).unwrap();
        // A wall pixel (row 1 wall spans y ∈ [0.8, 0.9], x ∈ [0, 0.7]) is wall-coloured.
        assert_eq!(c.pixel(60, 30), Some(WALL));
        // An empty free pixel is white; a pixel of the binned corridor is coloured.
        assert_eq!(c.pixel(100, 130), Some([255; 3]));
        assert_ne!(c.pixel(150, 8), Some([255; 3]));
    }

    #[test]
    fn coop_nav_renders_agents_in_their_colours() {
        let mut e = CoopNav::new(CoopNavConfig::default()).unwrap();
        e.reset(None);
        let c = render(&e, &Overlay::default()).unwrap();
        let p = e.positions()[2];
        let px = (p[0] * 512.0) as u32;
        let py = ((1.0 - p[1]) * 512.0) as u32;
        assert_eq!(c.pixel(px, py), Some(AGENTS[2]));
        assert_eq!(c.pixel(3, 508), Some([0, 0, 0]), "landmark at (0,0)");
    }

    #[test]
    fn maze_ant_renders_the_u_maze_and_the_torso() {
        let mut ant = MazeAnt::default();
        ant.reset(None);
        let c = render(&ant, &Overlay::default()).unwrap();
        // The wall hanging from the top edge: x ∈ [0.25, 0.75], y ∈ [0.25, 1].
        assert_eq!(c.pixel(256, 100), Some(WALL));
        assert_eq!(
            c.pixel(256, 450),
            Some([255; 3]),
            "the bottom corridor is free"
        );
        // The torso at the start (0.125, 0.875), a leg towards (+x, +y) beyond it.
        assert_eq!(c.pixel(64, 64), Some(AGENTS[0]));
        assert_eq!(c.pixel(64 + 40, 64 - 40), Some(AGENTS[1]));
        let png = c.encode_png().unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    }

    #[test]
    fn bin_counts_and_colour_map_behave() {
        let c = bin_counts(
            &[
                [0.0, 0.0],
                [1.0, 1.0],
                [0.99, 0.99],
                [1.5, 0.5],
                [f32::NAN, 0.1],
            ],
            2,
        );
        assert_eq!(c, vec![1, 0, 0, 2]);
        assert_eq!(colour_map(0.0), [68, 1, 84]);
        assert_eq!(colour_map(1.0), [253, 231, 37]);
        assert_eq!(colour_map(f32::NAN), [68, 1, 84]);
        assert!(matches!(Canvas::new(0), Err(RenderError::BadSize(0))));
        let mut canvas = Canvas::new(10).unwrap();
        assert!(matches!(
            canvas.heatmap(&[], 11, 1.0),
            Err(RenderError::BadBins(11))
        ));
    }
}
