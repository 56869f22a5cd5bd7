//! Top views of the `[0,1]^2` field shared by the three envs: walls, start, goal, agents and
//! landmarks ([`Scene`]), trajectories as polylines, and a heatmap of a set of 2-D states
//! (binned counts, viridis-like colour map) under the walls. A [`Canvas`] records these as
//! shapes in field coordinates and draws them with `plotters` on any backend, alone
//! ([`write_top_view`]: PNG and SVG) or as a panel of a larger figure ([`crate::plot::Panels`],
//! paper Fig. 3b/4/5 style pictures).

use super::coop_nav::{AGENT_RADIUS, CoopNav, OCCUPY_RADIUS};
use super::maze::{Maze, Rect};
use super::maze_ant::{LIMB_RADIUS, MazeAnt};
use crate::plot::{Figure, Layout};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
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

/// A failure to draw or write a figure (top view or chart).
#[derive(Debug, Error)]
pub enum RenderError {
    /// The canvas or figure size is zero or larger than 8192 pixels.
    #[error("canvas size must be 1..=8192 pixels, got {0}")]
    BadSize(u32),
    /// The heatmap bin count is zero or larger than the canvas.
    #[error("heatmap bins must be 1..=canvas size, got {0}")]
    BadBins(usize),
    /// The embedded font did not load.
    #[error("the embedded font did not load")]
    Font,
    /// plotters failed to draw.
    #[error("drawing: {0}")]
    Draw(String),
    /// PNG encoding failed.
    #[error("PNG encoding: {0}")]
    Encode(#[from] png::EncodingError),
    /// Writing the file failed.
    #[error("writing a figure: {0}")]
    Io(#[from] std::io::Error),
    /// Writing the figure file `path` failed.
    #[error("writing the figure {}: {source}", path.display())]
    Write {
        /// The figure's file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for RenderError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Self::Draw(e.to_string())
    }
}

/// One shape of a top view, in field coordinates (`y` up).
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A filled rectangle.
    Rect {
        /// Where.
        rect: Rect,
        /// Fill colour.
        colour: Rgb,
    },
    /// A filled disc of field radius `radius`, at least one pixel.
    Disc {
        /// Centre.
        centre: [f32; 2],
        /// Field radius.
        radius: f32,
        /// Fill colour.
        colour: Rgb,
    },
    /// A circle outline of field radius `radius`, `width` canvas pixels thick.
    Ring {
        /// Centre.
        centre: [f32; 2],
        /// Field radius.
        radius: f32,
        /// Thickness in canvas pixels.
        width: f32,
        /// Stroke colour.
        colour: Rgb,
    },
    /// A polyline through field points, `width` canvas pixels thick.
    Polyline {
        /// The points, in order.
        points: Vec<[f32; 2]>,
        /// Thickness in canvas pixels.
        width: f32,
        /// Stroke colour.
        colour: Rgb,
    },
}

/// A top view of the `[0,1]^2` field as `size × size` pixels: the shapes drawn on it, in order.
/// Pixel measures (line widths) are in canvas pixels and scale with the area it is drawn on.
#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    size: u32,
    shapes: Vec<Shape>,
}

impl Canvas {
    /// An empty (white) canvas of `size × size` pixels (1..=8192).
    pub fn new(size: u32) -> Result<Self, RenderError> {
        if size == 0 || size > 8192 {
            return Err(RenderError::BadSize(size));
        }
        Ok(Self {
            size,
            shapes: Vec::new(),
        })
    }

    /// Side length in pixels.
    pub fn size(&self) -> u32 {
        self.size
    }

    /// The shapes drawn so far, in order.
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    /// Fills a field rectangle.
    pub fn fill_rect(&mut self, rect: Rect, colour: Rgb) {
        self.shapes.push(Shape::Rect { rect, colour });
    }

    /// Fills a disc of field radius `r` (at least one pixel).
    pub fn disc(&mut self, centre: [f32; 2], r: f32, colour: Rgb) {
        self.shapes.push(Shape::Disc {
            centre,
            radius: r,
            colour,
        });
    }

    /// Draws a circle outline of field radius `r`, `width` pixels thick.
    pub fn ring(&mut self, centre: [f32; 2], r: f32, width: f32, colour: Rgb) {
        self.shapes.push(Shape::Ring {
            centre,
            radius: r,
            width,
            colour,
        });
    }

    /// Draws a polyline through field points, `width` pixels thick.
    pub fn polyline(&mut self, points: &[[f32; 2]], width: f32, colour: Rgb) {
        self.shapes.push(Shape::Polyline {
            points: points.to_vec(),
            width,
            colour,
        });
    }

    /// Overlays binned counts of `states` (points in `[0,1]^2`; others are skipped) on a
    /// `bins × bins` grid, coloured by [`colour_map`] of count / max count at opacity `alpha`
    /// over white (so draw it first); empty bins are left out. Returns the largest bin count.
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
        let side = 1.0 / bins as f32;
        for (i, &n) in counts.iter().enumerate().filter(|(_, n)| **n > 0) {
            let (bx, by) = ((i % bins) as f32, (i / bins) as f32);
            let c = colour_map(n as f32 / max as f32);
            let colour = c.map(|v| (255.0 + alpha * (f32::from(v) - 255.0)).round() as u8);
            self.fill_rect(
                Rect {
                    x0: bx * side,
                    y0: by * side,
                    x1: (bx + 1.0) * side,
                    y1: (by + 1.0) * side,
                },
                colour,
            );
        }
        Ok(max)
    }

    /// Draws the shapes onto `area` (the field fills it; background not filled), pixel
    /// measures scaled by the area's width over [`Canvas::size`].
    pub fn draw_on<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), RenderError> {
        let (w, h) = area.dim_in_pixel();
        let (w, h) = (w as f32, h as f32);
        let k = w / self.size as f32;
        let at = |p: [f32; 2]| ((p[0] * w).round() as i32, ((1.0 - p[1]) * h).round() as i32);
        let rgb = |c: Rgb| RGBColor(c[0], c[1], c[2]);
        let stroke = |width: f32| (width * k).round().max(1.0) as u32;
        for shape in &self.shapes {
            match shape {
                Shape::Rect { rect, colour } => {
                    let corners = [at([rect.x0, rect.y1]), at([rect.x1, rect.y0])];
                    area.draw(&Rectangle::new(corners, rgb(*colour).filled()))?
                }
                Shape::Disc {
                    centre,
                    radius,
                    colour,
                } => {
                    // Clipped to the field: corners' discs must not spill into a neighbour.
                    let r = (radius * w).max(1.0);
                    let inside = |(x, y): (i32, i32)| (x.clamp(0, w as i32), y.clamp(0, h as i32));
                    let outline: Vec<(i32, i32)> = circle_points(at(*centre), r)
                        .into_iter()
                        .map(inside)
                        .collect();
                    area.draw(&Polygon::new(outline, rgb(*colour).filled()))?
                }
                Shape::Ring {
                    centre,
                    radius,
                    width,
                    colour,
                } => {
                    // The outline inside the radius, as a disc's edge, clipped to the field:
                    // drawn as the runs of its points that lie inside.
                    let r = ((radius * w) - (width * k) / 2.0).max(1.0);
                    let style = rgb(*colour).stroke_width(stroke(*width));
                    let inside = |&(x, y): &(i32, i32)| {
                        (0..=w as i32).contains(&x) && (0..=h as i32).contains(&y)
                    };
                    let points = circle_points(at(*centre), r);
                    let mut run = Vec::new();
                    for p in points.iter().chain(points.first()) {
                        if inside(p) {
                            run.push(*p);
                        } else if !run.is_empty() {
                            area.draw(&PathElement::new(std::mem::take(&mut run), style))?;
                        }
                    }
                    if !run.is_empty() {
                        area.draw(&PathElement::new(run, style))?;
                    }
                }
                Shape::Polyline {
                    points,
                    width,
                    colour,
                } => area.draw(&PathElement::new(
                    points.iter().map(|&p| at(p)).collect::<Vec<_>>(),
                    rgb(*colour).stroke_width(stroke(*width)),
                ))?,
            }
        }
        Ok(())
    }
}

/// Points around a circle of `r` pixels about `centre`, close enough that the polygon looks
/// round (one per 2 pixels of arc, at least 24).
fn circle_points(centre: (i32, i32), r: f32) -> Vec<(i32, i32)> {
    let n = ((std::f32::consts::TAU * r / 2.0).ceil() as usize).clamp(24, 720);
    (0..n)
        .map(|i| {
            let a = std::f32::consts::TAU * i as f32 / n as f32;
            (
                centre.0 + (r * a.cos()).round() as i32,
                centre.1 + (r * a.sin()).round() as i32,
            )
        })
        .collect()
}

impl Figure for Canvas {
    fn size(&self) -> (u32, u32) {
        (self.size, self.size)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        _scale: u32,
    ) -> Result<Layout, RenderError> {
        self.draw_on(area)?;
        Ok(Layout::default())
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

/// [`render`]s and writes `{stem}.png` and `{stem}.svg`; returns both paths.
pub fn write_top_view(
    scene: &dyn Scene,
    overlay: &Overlay<'_>,
    stem: &Path,
) -> Result<Vec<PathBuf>, RenderError> {
    crate::plot::write_figure(&render(scene, overlay)?, stem)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::coop_nav::CoopNavConfig;
    use crate::env::{Env, ParallelEnv};

    use crate::plot::Raster;

    #[test]
    fn maze_top_view_is_written_as_png_and_svg_with_walls_heat_and_free_space() {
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
        let overlay = Overlay {
            trajectories: &[traj],
            heat: &heat,
            bins: 20,
            size: 200,
        };
        let written = write_top_view(&maze, &overlay, &dir.join("maze")).unwrap();
        assert_eq!(written, [dir.join("maze.png"), dir.join("maze.svg")]);
        let bytes = std::fs::read(&written[0]).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR: width and height, big-endian, at bytes 16..24.
        assert_eq!(&bytes[16..24], &[0, 0, 0, 200, 0, 0, 0, 200]);
        let svg = std::fs::read_to_string(&written[1]).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..40]);
        assert!(svg.contains("fill=\"#3C3C3C\""), "a wall-coloured shape");
        std::fs::remove_dir_all(&dir).unwrap();

        let c = Raster::draw(&render(&maze, &overlay).unwrap()).unwrap();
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
        let c = Raster::draw(&render(&e, &Overlay::default()).unwrap()).unwrap();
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
        let c = Raster::draw(&render(&ant, &Overlay::default()).unwrap()).unwrap();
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
