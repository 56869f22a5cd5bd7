//! The 2-D point Maze of the GENE paper (Section 5.1, Fig. 3a; appendix "Maze").
//!
//! A point agent lives in the `[0,1]^2` field; walls are closed axis-aligned rectangles. An
//! action `a ∈ [-1,1]^2` moves the agent by `step_size · a` (default step 0.05 per axis, so a
//! diagonal move is at most 0.0707). The move is a segment, tested against every wall with
//! slab (Liang–Barsky) clipping: a move whose segment touches a wall or leaves the field is
//! refused and the agent stays where it was, so it can never tunnel. Reaching the goal disc
//! (`‖p − goal‖ ≤ radius`) terminates the episode with reward `+1`; every other step gives `0`.
//! The default horizon is 50 steps (paper Table 3; its appendix text says 200): the scripted
//! waypoint path through the default layout needs about two thirds of it (tested below), and
//! an undirected random walk from the start does not reach the goal in that time.
//!
//! Layouts are text (see [`Layout::parse`]); [`Layout::default_maze`], [`Layout::u_maze`],
//! [`Layout::serpentine`] and [`Layout::s_maze`] are built in.

use super::{
    ActionError, BoxSpace, Env, EpisodeMetrics, InvalidState, MovableGoal, StartStates, Step,
    check_finite, clamp_unit_action, seeded_rng, uniform_signed,
};
use thiserror::Error;

/// A closed axis-aligned rectangle `[x0, x1] × [y0, y1]` in field coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Left edge.
    pub x0: f32,
    /// Bottom edge.
    pub y0: f32,
    /// Right edge.
    pub x1: f32,
    /// Top edge.
    pub y1: f32,
}

impl Rect {
    /// Whether `p` lies in the closed rectangle.
    pub fn contains(&self, p: [f32; 2]) -> bool {
        p[0] >= self.x0 && p[0] <= self.x1 && p[1] >= self.y0 && p[1] <= self.y1
    }

    /// Whether the segment `a → b` meets the closed rectangle (slab / Liang–Barsky clipping).
    pub fn meets_segment(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        // Cheap rejection on bounding boxes first: most walls are far from a short move.
        if a[0].max(b[0]) < self.x0
            || a[0].min(b[0]) > self.x1
            || a[1].max(b[1]) < self.y0
            || a[1].min(b[1]) > self.y1
        {
            return false;
        }
        let mut t0 = 0.0f32;
        let mut t1 = 1.0f32;
        for (p, d, lo, hi) in [
            (a[0], b[0] - a[0], self.x0, self.x1),
            (a[1], b[1] - a[1], self.y0, self.y1),
        ] {
            if d == 0.0 {
                if p < lo || p > hi {
                    return false;
                }
            } else {
                let (ta, tb) = ((lo - p) / d, (hi - p) / d);
                let (ta, tb) = if ta <= tb { (ta, tb) } else { (tb, ta) };
                t0 = t0.max(ta);
                t1 = t1.min(tb);
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }
}

/// A maze: walls, start, goal and goal radius, all in `[0,1]^2` field coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// Walls (closed rectangles inside the field).
    pub walls: Vec<Rect>,
    /// The initial position of every episode that does not start from a set state.
    pub start: [f32; 2],
    /// Centre of the goal disc.
    pub goal: [f32; 2],
    /// Radius of the goal disc: success when `‖p − goal‖ ≤ goal_radius`.
    pub goal_radius: f32,
}

/// Goal radius when a layout does not give one.
pub const DEFAULT_GOAL_RADIUS: f32 = 0.05;

/// What went wrong on one line of a layout.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LayoutErrorKind {
    /// A grid line holds a character other than `# . S G`.
    #[error("unknown grid character {ch:?} in column {column}")]
    UnknownChar {
        /// The character.
        ch: char,
        /// 1-based column.
        column: usize,
    },
    /// A grid row is not as wide as the first one.
    #[error("grid row has {got} cells, expected {expected}")]
    RaggedRow {
        /// Width of the first row.
        expected: usize,
        /// Width of this row.
        got: usize,
    },
    /// A grid row comes after directives split the grid (the grid must be one block).
    #[error("grid rows must form one block")]
    SplitGrid,
    /// A directive word that is not `wall`, `start`, `goal` or `radius`.
    #[error("unknown directive {0:?}")]
    UnknownDirective(String),
    /// A directive has the wrong number of numbers.
    #[error("{directive} takes {expected} numbers, got {got}")]
    WrongArgCount {
        /// The directive.
        directive: &'static str,
        /// Numbers it takes.
        expected: usize,
        /// Numbers given.
        got: usize,
    },
    /// A number does not parse or is not finite.
    #[error("{0:?} is not a finite number")]
    BadNumber(String),
    /// A wall with `x0 >= x1` or `y0 >= y1`.
    #[error("wall is empty: need x0 < x1 and y0 < y1")]
    EmptyWall,
    /// A coordinate outside `[0, 1]`.
    #[error("coordinates must lie in [0, 1]")]
    OutsideField,
    /// A radius that is not positive.
    #[error("radius must be positive")]
    BadRadius,
    /// A second start (grid `S` or `start` directive).
    #[error("start given twice")]
    DuplicateStart,
    /// A second goal (grid `G` or `goal` directive).
    #[error("goal given twice")]
    DuplicateGoal,
    /// No start anywhere in the layout.
    #[error("no start (grid S or `start x y`)")]
    MissingStart,
    /// No goal anywhere in the layout.
    #[error("no goal (grid G or `goal x y`)")]
    MissingGoal,
    /// The start lies inside a wall.
    #[error("start lies inside a wall")]
    StartInWall,
    /// The goal lies inside a wall.
    #[error("goal lies inside a wall")]
    GoalInWall,
}

/// A layout parse error, with the 1-based line it refers to (for a missing start or goal, the
/// line after the last one).
#[derive(Debug, Clone, PartialEq, Error)]
#[error("layout line {line}: {kind}")]
pub struct LayoutError {
    /// 1-based line number.
    pub line: usize,
    /// What went wrong.
    pub kind: LayoutErrorKind,
}

impl Layout {
    /// The default GENE maze (`layouts/default.maze`): corridors 0.2 wide from the start
    /// `(0.05, 0.95)` down a staircase (right, down, right, down) to the goal `(0.85, 0.15)`
    /// (radius 0.1); a side gap off the middle corridor leads down into a dead end along the
    /// bottom, which is also where a push straight at the goal ends.
    pub fn default_maze() -> Self {
        Self::parse(include_str!("layouts/default.maze")).expect("built-in layout parses")
    }

    /// The U maze (`layouts/u_maze.maze`), the default before the staircase: a corridor 0.2
    /// wide from `(0.05, 0.95)` right, down at the right wall and back left to the goal
    /// `(0.05, 0.55)` (radius 0.1), dead end along the bottom. Its route asks the policy for
    /// opposite actions in two corridors 0.4 apart; see README for how PPO fares on it.
    pub fn u_maze() -> Self {
        Self::parse(include_str!("layouts/u_maze.maze")).expect("built-in layout parses")
    }

    /// The narrow serpentine (`layouts/serpentine.maze`), the default before: corridors one
    /// cell (0.1, two moves) wide winding four times from `(0.05, 0.95)` to `(0.05, 0.35)`
    /// (radius 0.05), dead end at the bottom.
    pub fn serpentine() -> Self {
        Self::parse(include_str!("layouts/serpentine.maze")).expect("built-in layout parses")
    }

    /// The S-maze (`layouts/s_maze.maze`): walls `[0.2,0.4]×[0,0.8]` and `[0.6,0.8]×[0.2,1]`,
    /// start `(0.1, 0.1)`, goal `(0.9, 0.9)`, goal radius 0.141.
    pub fn s_maze() -> Self {
        Self::parse(include_str!("layouts/s_maze.maze")).expect("built-in layout parses")
    }

    /// Parses a layout. Lines are trimmed; empty lines and lines starting with `;` are
    /// comments. A line is either a directive or a grid row:
    ///
    /// - `wall x0 y0 x1 y1` adds the closed rectangle `[x0,x1]×[y0,y1]`;
    /// - `start x y`, `goal x y` place the start and the goal centre;
    /// - `radius r` sets the goal radius (default [`DEFAULT_GOAL_RADIUS`]);
    /// - grid rows are made of `#` (wall), `.` (free), `S` (start), `G` (goal), top row first.
    ///   The grid, if any, is one block of equally wide rows covering the whole field: a grid
    ///   of `w × h` cells has cells `1/w` wide and `1/h` high; `S` and `G` are cell centres.
    ///
    /// Wall cells are merged into rectangles (runs within a row, then equal runs of
    /// consecutive rows), so a grid and a list of rectangles describe the same walls.
    pub fn parse(text: &str) -> Result<Self, LayoutError> {
        let mut walls = Vec::new();
        let mut start: Option<[f32; 2]> = None;
        let mut goal: Option<[f32; 2]> = None;
        let mut goal_radius = DEFAULT_GOAL_RADIUS;
        // (line, row text) of each grid row.
        let mut grid: Vec<(usize, &str)> = Vec::new();
        let mut grid_closed = false;
        let mut last_line = 0;
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            last_line = line;
            let s = raw.trim();
            if s.is_empty() || s.starts_with(';') {
                continue;
            }
            let err = |kind| LayoutError { line, kind };
            let first = s.chars().next().unwrap_or(' ');
            if first.is_ascii_lowercase() {
                if !grid.is_empty() {
                    grid_closed = true;
                }
                let mut words = s.split_whitespace();
                let word = words.next().unwrap_or("");
                let nums = words
                    .map(|w| match w.parse::<f32>() {
                        Ok(v) if v.is_finite() => Ok(v),
                        _ => Err(err(LayoutErrorKind::BadNumber(w.to_string()))),
                    })
                    .collect::<Result<Vec<f32>, _>>()?;
                let (directive, expected): (&'static str, usize) = match word {
                    "wall" => ("wall", 4),
                    "start" => ("start", 2),
                    "goal" => ("goal", 2),
                    "radius" => ("radius", 1),
                    other => {
                        return Err(err(LayoutErrorKind::UnknownDirective(other.to_string())));
                    }
                };
                if nums.len() != expected {
                    return Err(err(LayoutErrorKind::WrongArgCount {
                        directive,
                        expected,
                        got: nums.len(),
                    }));
                }
                if directive != "radius" && nums.iter().any(|v| !(0.0..=1.0).contains(v)) {
                    return Err(err(LayoutErrorKind::OutsideField));
                }
                match directive {
                    "wall" => {
                        if nums[0] >= nums[2] || nums[1] >= nums[3] {
                            return Err(err(LayoutErrorKind::EmptyWall));
                        }
                        walls.push((
                            line,
                            Rect {
                                x0: nums[0],
                                y0: nums[1],
                                x1: nums[2],
                                y1: nums[3],
                            },
                        ));
                    }
                    "start" => {
                        if start.replace([nums[0], nums[1]]).is_some() {
                            return Err(err(LayoutErrorKind::DuplicateStart));
                        }
                    }
                    "goal" => {
                        if goal.replace([nums[0], nums[1]]).is_some() {
                            return Err(err(LayoutErrorKind::DuplicateGoal));
                        }
                    }
                    _ => {
                        if nums[0] <= 0.0 {
                            return Err(err(LayoutErrorKind::BadRadius));
                        }
                        goal_radius = nums[0];
                    }
                }
            } else {
                if grid_closed {
                    return Err(err(LayoutErrorKind::SplitGrid));
                }
                if let Some((column, ch)) = s
                    .chars()
                    .enumerate()
                    .find(|(_, c)| !matches!(c, '#' | '.' | 'S' | 'G'))
                {
                    return Err(err(LayoutErrorKind::UnknownChar {
                        ch,
                        column: column + 1,
                    }));
                }
                if let Some((_, first_row)) = grid.first() {
                    let (expected, got) = (first_row.chars().count(), s.chars().count());
                    if expected != got {
                        return Err(err(LayoutErrorKind::RaggedRow { expected, got }));
                    }
                }
                grid.push((line, s));
            }
        }
        // Grid: cell geometry, S/G, and wall runs merged across rows.
        if !grid.is_empty() {
            let h = grid.len();
            let w = grid[0].1.chars().count();
            let (cw, ch) = (1.0 / w as f32, 1.0 / h as f32);
            // Open runs: (c0, c1 exclusive, first row, line of first row).
            let mut open: Vec<(usize, usize, usize, usize)> = Vec::new();
            let close = |(c0, c1, r0, line): (usize, usize, usize, usize), r_end: usize| {
                (
                    line,
                    Rect {
                        x0: c0 as f32 * cw,
                        y0: 1.0 - r_end as f32 * ch,
                        x1: c1 as f32 * cw,
                        y1: 1.0 - r0 as f32 * ch,
                    },
                )
            };
            for (r, (line, row)) in grid.iter().enumerate() {
                let cells: Vec<char> = row.chars().collect();
                let mut runs = Vec::new();
                let mut c = 0;
                while c < w {
                    match cells[c] {
                        '#' => {
                            let c0 = c;
                            while c < w && cells[c] == '#' {
                                c += 1;
                            }
                            runs.push((c0, c));
                            continue;
                        }
                        'S' | 'G' => {
                            let centre = [(c as f32 + 0.5) * cw, 1.0 - (r as f32 + 0.5) * ch];
                            let slot = if cells[c] == 'S' {
                                &mut start
                            } else {
                                &mut goal
                            };
                            if slot.replace(centre).is_some() {
                                return Err(LayoutError {
                                    line: *line,
                                    kind: if cells[c] == 'S' {
                                        LayoutErrorKind::DuplicateStart
                                    } else {
                                        LayoutErrorKind::DuplicateGoal
                                    },
                                });
                            }
                        }
                        _ => {}
                    }
                    c += 1;
                }
                let mut still_open = Vec::new();
                for run in open.drain(..) {
                    if runs.contains(&(run.0, run.1)) {
                        still_open.push(run);
                    } else {
                        walls.push(close(run, r));
                    }
                }
                for (c0, c1) in runs {
                    if !still_open.iter().any(|o| o.0 == c0 && o.1 == c1) {
                        still_open.push((c0, c1, r, *line));
                    }
                }
                open = still_open;
            }
            for run in open {
                walls.push(close(run, h));
            }
        }
        let missing = |kind| LayoutError {
            line: last_line + 1,
            kind,
        };
        let start = start.ok_or_else(|| missing(LayoutErrorKind::MissingStart))?;
        let goal = goal.ok_or_else(|| missing(LayoutErrorKind::MissingGoal))?;
        for (line, w) in &walls {
            for (p, kind) in [
                (start, LayoutErrorKind::StartInWall),
                (goal, LayoutErrorKind::GoalInWall),
            ] {
                if w.contains(p) {
                    return Err(LayoutError { line: *line, kind });
                }
            }
        }
        Ok(Self {
            walls: walls.into_iter().map(|(_, w)| w).collect(),
            start,
            goal,
            goal_radius,
        })
    }

    /// Whether `p` lies in the field and outside every wall.
    pub fn is_free(&self, p: [f32; 2]) -> bool {
        (0.0..=1.0).contains(&p[0])
            && (0.0..=1.0).contains(&p[1])
            && !self.walls.iter().any(|w| w.contains(p))
    }

    /// Whether the move `a → b` stays in the field and touches no wall.
    pub fn move_is_free(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        // The field is convex, so a segment with both ends inside stays inside.
        (0.0..=1.0).contains(&b[0])
            && (0.0..=1.0).contains(&b[1])
            && !self.walls.iter().any(|w| w.meets_segment(a, b))
    }
}

/// A layout file that could not be loaded.
#[derive(Debug, Error)]
pub enum LayoutFileError {
    /// The file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The text did not parse.
    #[error("{path}: {source}")]
    Parse {
        /// The file.
        path: String,
        /// The parse error, with its line.
        source: LayoutError,
    },
}

impl Layout {
    /// Reads and parses a layout file (format of [`Layout::parse`]).
    pub fn load(path: &std::path::Path) -> Result<Self, LayoutFileError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| LayoutFileError::Io {
            path: shown.clone(),
            source,
        })?;
        Self::parse(&text).map_err(|source| LayoutFileError::Parse {
            path: shown,
            source,
        })
    }
}

/// A maze configuration the env cannot run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MazeConfigError {
    /// `step_size` is not positive and finite.
    #[error("step_size must be positive and finite, got {0}")]
    StepSize(f32),
    /// `horizon` is zero.
    #[error("horizon must be at least 1")]
    ZeroHorizon,
    /// `reset_noise` is negative or not finite.
    #[error("reset_noise must be non-negative and finite, got {0}")]
    ResetNoise(f32),
}

/// Maze settings.
#[derive(Debug, Clone, PartialEq)]
pub struct MazeConfig {
    /// The walls, start and goal.
    pub layout: Layout,
    /// Largest move per axis per step, in field units (default 0.05): a move is
    /// `step_size · clamp(a, -1, 1)`.
    pub step_size: f32,
    /// Maximum steps per episode (default 50, paper Table 3).
    pub horizon: usize,
    /// What a blocked move does (default [`WallContact::Slide`]).
    pub wall_contact: WallContact,
    /// Half-width of a uniform jitter added to the start at `reset`, in field units (default
    /// 0: the paper's fixed initial position). Jittered starts that are not free fall back to
    /// the exact start.
    pub reset_noise: f32,
}

impl Default for MazeConfig {
    fn default() -> Self {
        Self {
            layout: Layout::default_maze(),
            step_size: 0.05,
            horizon: 50,
            wall_contact: WallContact::Slide,
            reset_noise: 0.0,
        }
    }
}

/// What happens to a move whose segment meets a wall or leaves the field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WallContact {
    /// The move is refused as a whole: the agent stays where it was.
    Refuse,
    /// The move is refused component by component: if the whole move is blocked, the agent
    /// takes the free one of its axis-aligned parts (`x` first), if any. A push along a
    /// corridor with a component into its wall still moves along the corridor, as a point
    /// sliding on a wall would; no part of a move can tunnel either way.
    #[default]
    Slide,
}

/// The point maze. State, observation and generator slice are all the position `(x, y)`.
#[derive(Debug, Clone)]
pub struct Maze {
    config: MazeConfig,
    pos: [f32; 2],
    steps: usize,
    done: bool,
    rng: rand_pcg::Pcg64Mcg,
}

/// Breadth-first distances (in cells) from the goal disc over a 40 × 40 grid of free cell
/// centres, 4-connected: the scripted demonstration's map and [`Maze::distance_to_goal`].
struct PathGrid {
    dist: Vec<usize>,
}

impl PathGrid {
    const N: usize = 40;

    fn new(layout: &Layout) -> Self {
        let n = Self::N;
        let free: Vec<bool> = (0..n * n)
            .map(|k| layout.is_free(Self::centre(k)))
            .collect();
        let near_goal = |k: usize| {
            let c = Self::centre(k);
            let (dx, dy) = (c[0] - layout.goal[0], c[1] - layout.goal[1]);
            (dx * dx + dy * dy).sqrt() <= layout.goal_radius
        };
        let mut dist = vec![usize::MAX; n * n];
        let mut queue = std::collections::VecDeque::new();
        for k in (0..n * n).filter(|&k| free[k] && near_goal(k)) {
            dist[k] = 0;
            queue.push_back(k);
        }
        while let Some(k) = queue.pop_front() {
            for m in Self::neighbours(k) {
                if free[m] && dist[m] == usize::MAX {
                    dist[m] = dist[k] + 1;
                    queue.push_back(m);
                }
            }
        }
        Self { dist }
    }

    fn centre(k: usize) -> [f32; 2] {
        let cell = 1.0 / Self::N as f32;
        [
            ((k % Self::N) as f32 + 0.5) * cell,
            ((k / Self::N) as f32 + 0.5) * cell,
        ]
    }

    fn cell_of(p: [f32; 2]) -> usize {
        let idx = |v: f32| ((v * Self::N as f32) as usize).min(Self::N - 1);
        idx(p[1]) * Self::N + idx(p[0])
    }

    fn neighbours(k: usize) -> impl Iterator<Item = usize> {
        let n = Self::N as i64;
        let (i, j) = ((k % Self::N) as i64, (k / Self::N) as i64);
        [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)]
            .into_iter()
            .map(move |(di, dj)| (i + di, j + dj))
            .filter(move |&(a, b)| (0..n).contains(&a) && (0..n).contains(&b))
            .map(move |(a, b)| (b * n + a) as usize)
    }
}

impl Maze {
    /// A maze at its start, RNG seeded with 0.
    pub fn new(config: MazeConfig) -> Result<Self, MazeConfigError> {
        if !(config.step_size.is_finite() && config.step_size > 0.0) {
            return Err(MazeConfigError::StepSize(config.step_size));
        }
        if config.horizon == 0 {
            return Err(MazeConfigError::ZeroHorizon);
        }
        if !(config.reset_noise.is_finite() && config.reset_noise >= 0.0) {
            return Err(MazeConfigError::ResetNoise(config.reset_noise));
        }
        let pos = config.layout.start;
        Ok(Self {
            config,
            pos,
            steps: 0,
            done: false,
            rng: seeded_rng(0),
        })
    }

    /// Waypoints along the serpentine layout's corridors from its start to its goal.
    #[cfg(test)]
    pub(crate) const SERPENTINE_ROUTE: [[f32; 2]; 7] = [
        [0.85, 0.95],
        [0.85, 0.75],
        [0.15, 0.75],
        [0.15, 0.55],
        [0.85, 0.55],
        [0.85, 0.35],
        [0.05, 0.35],
    ];

    /// Tests' maze: the serpentine layout, horizon 200, default settings otherwise, `wall_contact` as
    /// given (the scripted paths and pixel checks of several modules' tests are laid out on it).
    #[cfg(test)]
    pub(crate) fn serpentine_for_tests(wall_contact: WallContact) -> Self {
        Self::new(MazeConfig {
            layout: Layout::serpentine(),
            wall_contact,
            horizon: 200,
            ..MazeConfig::default()
        })
        .expect("built-in layout and default settings are valid")
    }

    /// One successful episode of a scripted policy from the initial state, as the generator
    /// states visited (the start first, the state that reached the goal last): the
    /// Demonstration baseline's trajectory. The script steers along shortest paths of a
    /// 40 × 40 grid of free cell centres (breadth-first from the goal disc), aiming two cells
    /// (one full step) ahead. `None` when the layout leaves no such path or the script does not
    /// reach the goal within the horizon. Runs on a copy: `self` is untouched.
    pub fn scripted_demonstration(&self) -> Option<Vec<Vec<f32>>> {
        let dist = PathGrid::new(&self.config.layout).dist;
        let mut maze = self.clone();
        maze.reset(None);
        let mut states = vec![maze.generator_state()];
        loop {
            let p = maze.position();
            let here = PathGrid::cell_of(p);
            if dist[here] == usize::MAX {
                return None;
            }
            // Head for the centre two cells down the shortest path (one full step away).
            let descend = |k: usize| {
                PathGrid::neighbours(k)
                    .filter(|&n| dist[n] < dist[k])
                    .min_by_key(|&n| dist[n])
                    .unwrap_or(k)
            };
            let target = PathGrid::centre(descend(descend(here)));
            let s = self.config.step_size;
            let out = maze
                .step(&[(target[0] - p[0]) / s, (target[1] - p[1]) / s])
                .ok()?;
            states.push(maze.generator_state());
            if out.terminated {
                return Some(states);
            }
            if out.truncated {
                return None;
            }
        }
    }

    /// The length of the shortest path from `p` to the goal disc through free space, in
    /// field units, measured on the 40 × 40 grid of free cell centres the scripted policy
    /// uses (so within about one cell, 0.025, of the true geodesic distance); `None` when `p`
    /// lies outside the field, in a wall's cell or where no path leads to the goal. Used to
    /// measure how far generated start states lie from the goal (the paper's reversing).
    pub fn distance_to_goal(&self, p: [f32; 2]) -> Option<f32> {
        if !(0.0..=1.0).contains(&p[0]) || !(0.0..=1.0).contains(&p[1]) {
            return None;
        }
        let grid = PathGrid::new(&self.config.layout);
        let d = grid.dist[PathGrid::cell_of(p)];
        (d != usize::MAX).then(|| d as f32 / PathGrid::N as f32)
    }

    /// The settings.
    pub fn config(&self) -> &MazeConfig {
        &self.config
    }

    /// The agent position.
    pub fn position(&self) -> [f32; 2] {
        self.pos
    }

    /// Steps taken in the current episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    fn check(&self, state: &[f32]) -> Result<[f32; 2], InvalidState> {
        check_finite(state, 2)?;
        let p = [state[0], state[1]];
        if !(0.0..=1.0).contains(&p[0]) || !(0.0..=1.0).contains(&p[1]) {
            return Err(InvalidState::OutsideField { x: p[0], y: p[1] });
        }
        if !self.config.layout.is_free(p) {
            return Err(InvalidState::InsideWall { x: p[0], y: p[1] });
        }
        Ok(p)
    }
}

impl Default for Maze {
    fn default() -> Self {
        Self::new(MazeConfig::default()).expect("the default config is valid")
    }
}

impl StartStates for Maze {
    fn state_dim(&self) -> usize {
        2
    }

    fn state(&self) -> Vec<f32> {
        self.pos.to_vec()
    }

    fn is_valid_state(&self, state: &[f32]) -> bool {
        self.check(state).is_ok()
    }

    fn set_state(&mut self, state: &[f32]) -> Result<(), InvalidState> {
        self.pos = self.check(state)?;
        self.steps = 0;
        self.done = false;
        Ok(())
    }

    fn generator_dim(&self) -> usize {
        2
    }

    fn generator_state(&self) -> Vec<f32> {
        self.state()
    }

    fn is_valid_generator_state(&self, slice: &[f32]) -> bool {
        self.is_valid_state(slice)
    }

    fn set_generator_state(&mut self, slice: &[f32]) -> Result<(), InvalidState> {
        self.set_state(slice)
    }
}

/// No body, no gait.
impl EpisodeMetrics for Maze {}

impl Env for Maze {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(2, 0.0, 1.0)
    }

    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(2, -1.0, 1.0)
    }

    fn horizon(&self) -> usize {
        self.config.horizon
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        if let Some(seed) = seed {
            self.rng = seeded_rng(seed);
        }
        let start = self.config.layout.start;
        self.pos = start;
        if self.config.reset_noise > 0.0 {
            let n = self.config.reset_noise;
            let p = [
                start[0] + n * uniform_signed(&mut self.rng),
                start[1] + n * uniform_signed(&mut self.rng),
            ];
            if self.config.layout.is_free(p) {
                self.pos = p;
            }
        }
        self.steps = 0;
        self.done = false;
        self.observation()
    }

    fn observation(&self) -> Vec<f32> {
        self.pos.to_vec()
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, ActionError> {
        let a = clamp_unit_action::<2>(action)?;
        if self.done {
            return Err(ActionError::EpisodeOver);
        }
        let s = self.config.step_size;
        let next = [self.pos[0] + s * a[0], self.pos[1] + s * a[1]];
        let layout = &self.config.layout;
        if layout.move_is_free(self.pos, next) {
            self.pos = next;
        } else if self.config.wall_contact == WallContact::Slide {
            let along_x = [next[0], self.pos[1]];
            let along_y = [self.pos[0], next[1]];
            if layout.move_is_free(self.pos, along_x) {
                self.pos = along_x;
            } else if layout.move_is_free(self.pos, along_y) {
                self.pos = along_y;
            }
        }
        self.steps += 1;
        let g = self.config.layout.goal;
        let (dx, dy) = (self.pos[0] - g[0], self.pos[1] - g[1]);
        let r = self.config.layout.goal_radius;
        let terminated = dx * dx + dy * dy <= r * r;
        let truncated = !terminated && self.steps >= self.config.horizon;
        self.done = terminated || truncated;
        Ok(Step {
            observation: self.observation(),
            reward: if terminated { 1.0 } else { 0.0 },
            terminated,
            truncated,
        })
    }
}

impl MovableGoal for Maze {
    fn goal(&self) -> [f32; 2] {
        self.config.layout.goal
    }

    /// Moves the goal disc's centre (its radius stays); a goal inside a wall is allowed, it
    /// is reached within the radius or not at all.
    fn set_goal(&mut self, goal: [f32; 2]) -> Result<(), InvalidState> {
        super::check_goal(goal)?;
        self.config.layout.goal = goal;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Drives the agent through `waypoints` with a proportional controller; returns the steps
    /// until termination, or `None` if the episode ended otherwise.
    fn follow(maze: &mut Maze, waypoints: &[[f32; 2]]) -> Option<usize> {
        let s = maze.config().step_size;
        let mut k = 0;
        loop {
            let p = maze.position();
            let wp = waypoints[k.min(waypoints.len() - 1)];
            if (p[0] - wp[0]).abs() < 1e-4 && (p[1] - wp[1]).abs() < 1e-4 && k < waypoints.len() {
                k += 1;
                continue;
            }
            let a = [(wp[0] - p[0]) / s, (wp[1] - p[1]) / s];
            let out = maze.step(&a).ok()?;
            if out.terminated {
                assert_eq!(out.reward, 1.0);
                return Some(maze.steps());
            }
            if out.truncated {
                return None;
            }
        }
    }

    #[test]
    fn default_layout_is_solved_by_a_scripted_path_within_75_percent_of_the_horizon() {
        let mut maze = Maze::default();
        maze.reset(Some(0));
        let path = [[0.3, 0.95], [0.3, 0.5], [0.9, 0.5], [0.9, 0.15]];
        let steps = follow(&mut maze, &path).expect("scripted path reaches the goal");
        assert!(
            steps as f32 <= 0.75 * maze.horizon() as f32,
            "{steps} steps of {}",
            maze.horizon()
        );
        assert!(steps >= 25, "the path is long: {steps}");
    }

    #[test]
    fn scripted_demonstrations_reach_the_goal_through_free_space_on_every_built_in_layout() {
        for (layout, horizon) in [
            (Layout::default_maze(), 50),
            (Layout::u_maze(), 200),
            (Layout::serpentine(), 200),
            (Layout::s_maze(), 200),
        ] {
            let maze = Maze::new(MazeConfig {
                layout,
                horizon,
                ..MazeConfig::default()
            })
            .unwrap();
            let demo = maze.scripted_demonstration().expect("the script succeeds");
            assert_eq!(demo[0], maze.config().layout.start.to_vec());
            assert!(demo.iter().all(|s| maze.is_valid_generator_state(s)));
            let (last, goal) = (demo.last().unwrap(), maze.config().layout.goal);
            let d = ((last[0] - goal[0]).powi(2) + (last[1] - goal[1]).powi(2)).sqrt();
            assert!(d <= maze.config().layout.goal_radius, "{last:?}");
            assert!(demo.len() <= horizon + 1);
        }
        // A goal walled off from the start: no demonstration.
        let shut = Layout::parse("S#G\n.#.\n.#.\n").unwrap();
        let maze = Maze::new(MazeConfig {
            layout: Layout {
                goal_radius: 0.1,
                ..shut
            },
            ..MazeConfig::default()
        })
        .unwrap();
        assert_eq!(maze.scripted_demonstration(), None);
    }

    #[test]
    fn distance_to_goal_follows_the_corridors() {
        let maze = Maze::default();
        let at_goal = maze.distance_to_goal(maze.config().layout.goal).unwrap();
        assert!(at_goal < 0.03, "{at_goal}");
        // From the start the route runs 0.25 right, 0.45 down, 0.6 right, then down to
        // within 0.1 of the goal: about 1.5, far more than the straight line (about 1.13).
        let start = maze.distance_to_goal(maze.config().layout.start).unwrap();
        assert!((1.35..1.65).contains(&start), "{start}");
        assert_eq!(maze.distance_to_goal([0.1, 0.7]), None, "inside a wall");
        assert_eq!(maze.distance_to_goal([1.5, 0.5]), None, "outside the field");
        // Distances grow along the demonstration, read backwards.
        let demo = maze.scripted_demonstration().unwrap();
        let d: Vec<f32> = demo
            .iter()
            .map(|s| maze.distance_to_goal([s[0], s[1]]).unwrap())
            .collect();
        assert!(d.windows(2).all(|w| w[1] <= w[0] + 0.03), "{d:?}");
    }

    #[test]
    fn u_maze_is_solved_by_a_scripted_path_in_200_steps() {
        let mut maze = Maze::new(MazeConfig {
            layout: Layout::u_maze(),
            horizon: 200,
            ..MazeConfig::default()
        })
        .unwrap();
        maze.reset(Some(0));
        let path = [[0.9, 0.9], [0.9, 0.5], [0.1, 0.5]];
        let steps = follow(&mut maze, &path).expect("scripted path reaches the goal");
        assert!((30..=60).contains(&steps), "{steps} steps");
    }

    #[test]
    fn serpentine_layout_is_solved_by_a_scripted_path_within_70_percent_of_the_horizon() {
        let mut maze = Maze::serpentine_for_tests(WallContact::Slide);
        maze.reset(Some(0));
        let steps =
            follow(&mut maze, &Maze::SERPENTINE_ROUTE).expect("scripted path reaches the goal");
        assert!(
            steps as f32 <= 0.7 * maze.horizon() as f32,
            "{steps} steps of {}",
            maze.horizon()
        );
        assert!(steps >= 60, "the path is long: {steps}");
    }

    #[test]
    fn pushing_straight_at_the_goal_ends_in_the_dead_end_of_the_default_layout() {
        let mut maze = Maze::default();
        maze.reset(None);
        let goal = maze.config().layout.goal;
        assert_eq!(follow(&mut maze, &[goal]), None);
        let p = maze.position();
        assert!(p[0] < 0.7 && p[1] < 0.2, "stuck in the dead end: {p:?}");
    }

    #[test]
    fn a_blocked_move_slides_along_the_wall_or_is_refused_whole() {
        // Start (0.05, 0.95) of the serpentine, wall below at y = 0.9: a push right-and-down
        // meets it. Sliding keeps the free x part; refusing keeps the agent where it was.
        for (contact, expected) in [
            (WallContact::Slide, [0.1f32, 0.95]),
            (WallContact::Refuse, [0.05, 0.95]),
        ] {
            let mut maze = Maze::serpentine_for_tests(contact);
            maze.reset(None);
            maze.step(&[1.0, -1.0]).unwrap();
            let p = maze.position();
            assert!(
                (p[0] - expected[0]).abs() < 1e-6 && (p[1] - expected[1]).abs() < 1e-6,
                "{contact:?}: {p:?}"
            );
        }
        // Into the corner of the field's left edge and the wall below: the first push slides
        // to the edge, after which neither part is free.
        let mut maze = Maze::serpentine_for_tests(WallContact::Slide);
        maze.reset(None);
        maze.step(&[-1.0, -1.0]).unwrap();
        assert_eq!(maze.position(), [0.0, 0.95]);
        maze.step(&[-1.0, -1.0]).unwrap();
        assert_eq!(maze.position(), [0.0, 0.95]);
    }

    #[test]
    fn s_maze_has_the_specified_walls_start_goal_and_radius_and_is_solvable() {
        let l = Layout::s_maze();
        assert_eq!(
            l.walls,
            vec![
                Rect {
                    x0: 0.2,
                    y0: 0.0,
                    x1: 0.4,
                    y1: 0.8
                },
                Rect {
                    x0: 0.6,
                    y0: 0.2,
                    x1: 0.8,
                    y1: 1.0
                }
            ]
        );
        assert_eq!(
            (l.start, l.goal, l.goal_radius),
            ([0.1, 0.1], [0.9, 0.9], 0.141)
        );
        let mut maze = Maze::new(MazeConfig {
            layout: l,
            horizon: 200,
            ..MazeConfig::default()
        })
        .unwrap();
        maze.reset(None);
        let path = [[0.1, 0.9], [0.5, 0.9], [0.5, 0.1], [0.9, 0.1], [0.9, 0.9]];
        assert!(follow(&mut maze, &path).is_some());
    }

    #[test]
    fn grid_walls_merge_into_rectangles() {
        let l = Layout::parse("S#.\n.#.\n..G\n").unwrap();
        assert_eq!(l.walls.len(), 1);
        let w = l.walls[0];
        let third = 1.0f32 / 3.0;
        assert!((w.x0 - third).abs() < 1e-6 && (w.x1 - 2.0 * third).abs() < 1e-6);
        assert!((w.y0 - third).abs() < 1e-6 && (w.y1 - 1.0).abs() < 1e-6);
        assert!((l.start[0] - third / 2.0).abs() < 1e-6);
        assert_eq!(Layout::u_maze().walls.len(), 3);
        assert!(Layout::default_maze().walls.len() >= 3);
        assert_eq!(Layout::serpentine().walls.len(), 5);
    }

    #[test]
    fn parse_errors_carry_their_line_numbers() {
        let cases: [(&str, usize, LayoutErrorKind); 9] = [
            (
                "; c\nS.\n.x\n",
                3,
                LayoutErrorKind::UnknownChar { ch: 'x', column: 2 },
            ),
            (
                "S..\n..\n",
                2,
                LayoutErrorKind::RaggedRow {
                    expected: 3,
                    got: 2,
                },
            ),
            (
                "start 0.1 0.1\ngoal 0.5 0.5\nfoo 1\n",
                3,
                LayoutErrorKind::UnknownDirective("foo".into()),
            ),
            (
                "wall 0 0 1\n",
                1,
                LayoutErrorKind::WrongArgCount {
                    directive: "wall",
                    expected: 4,
                    got: 3,
                },
            ),
            (
                "start 0.1 nan\n",
                1,
                LayoutErrorKind::BadNumber("nan".into()),
            ),
            ("wall 0.5 0 0.4 1\n", 1, LayoutErrorKind::EmptyWall),
            ("start 0.1 1.5\n", 1, LayoutErrorKind::OutsideField),
            ("goal 0.9 0.9\n\n", 3, LayoutErrorKind::MissingStart),
            (
                "start 0.1 0.1\ngoal 0.9 0.9\nwall 0 0 0.2 0.2\n",
                3,
                LayoutErrorKind::StartInWall,
            ),
        ];
        for (text, line, kind) in cases {
            assert_eq!(
                Layout::parse(text),
                Err(LayoutError { line, kind }),
                "{text:?}"
            );
        }
        assert_eq!(
            Layout::parse("S.\n\nradius 0.1\n.G\n").unwrap_err(),
            LayoutError {
                line: 4,
                kind: LayoutErrorKind::SplitGrid
            }
        );
        assert_eq!(
            Layout::parse("SG\nS.\n").unwrap_err().kind,
            LayoutErrorKind::DuplicateStart
        );
    }

    #[test]
    fn set_state_round_trips_and_refused_states_change_nothing() {
        let mut maze = Maze::default();
        maze.reset(None);
        maze.step(&[1.0, 0.0]).unwrap();
        maze.step(&[1.0, -0.5]).unwrap();
        let s = maze.state();
        let mut other = Maze::default();
        other.set_state(&s).unwrap();
        assert_eq!(other.state(), s);
        assert_eq!(other.steps(), 0);
        for bad in [
            vec![0.2, 0.7], // inside the first wall
            vec![1.2, 0.5], // outside the field
            vec![f32::NAN, 0.5],
            vec![0.5],
        ] {
            assert!(!other.is_valid_state(&bad));
            assert!(other.set_state(&bad).is_err());
            assert!(!other.is_valid_generator_state(&bad));
            assert!(other.set_generator_state(&bad).is_err());
            assert_eq!(other.state(), s, "refused {bad:?} changed the state");
        }
        assert!(matches!(
            other.set_state(&[0.2, 0.7]),
            Err(InvalidState::InsideWall { .. })
        ));
        assert_eq!(other.generator_state(), s);
    }

    #[test]
    fn bad_actions_are_typed_errors_and_change_nothing() {
        let mut maze = Maze::default();
        maze.reset(None);
        assert_eq!(
            maze.step(&[f32::NAN, 0.0]),
            Err(ActionError::NonFinite { index: 0 })
        );
        assert!(matches!(
            maze.step(&[0.0, 0.0, 0.0]),
            Err(ActionError::WrongLength { .. })
        ));
        let start = maze.config().layout.start;
        assert_eq!((maze.position(), maze.steps()), (start, 0));
        // Out-of-range actions are clamped to the unit box.
        maze.step(&[10.0, 0.0]).unwrap();
        assert!((maze.position()[0] - start[0] - 0.05).abs() < 1e-6);
    }

    #[test]
    fn layouts_load_from_files_and_bad_configs_are_typed_errors() {
        let dir = std::env::temp_dir().join(format!("gene-maze-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("s.maze");
        std::fs::write(&good, include_str!("layouts/s_maze.maze")).unwrap();
        assert_eq!(Layout::load(&good).unwrap(), Layout::s_maze());
        let bad = dir.join("bad.maze");
        std::fs::write(&bad, "start 0.1 0.1\ngoal 0.9 0.9\nwal 0 0 1 1\n").unwrap();
        match Layout::load(&bad) {
            Err(LayoutFileError::Parse { source, .. }) => assert_eq!(source.line, 3),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            Layout::load(&dir.join("missing.maze")),
            Err(LayoutFileError::Io { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
        for (config, err) in [
            (
                MazeConfig {
                    step_size: f32::NAN,
                    ..MazeConfig::default()
                },
                "step_size",
            ),
            (
                MazeConfig {
                    horizon: 0,
                    ..MazeConfig::default()
                },
                "horizon",
            ),
            (
                MazeConfig {
                    reset_noise: -1.0,
                    ..MazeConfig::default()
                },
                "reset_noise",
            ),
        ] {
            assert!(Maze::new(config).unwrap_err().to_string().contains(err));
        }
    }

    #[test]
    fn time_limit_truncates_without_terminating_then_steps_are_refused() {
        let mut maze = Maze::default();
        maze.reset(None);
        let horizon = maze.horizon();
        assert_eq!(horizon, 50);
        for t in 1..=horizon {
            let out = maze.step(&[0.0, 0.0]).unwrap();
            assert!(!out.terminated);
            assert_eq!(out.reward, 0.0);
            assert_eq!(out.truncated, t == horizon);
        }
        assert_eq!(maze.step(&[0.0, 0.0]), Err(ActionError::EpisodeOver));
        maze.reset(None);
        assert!(maze.step(&[0.0, 0.0]).is_ok());
    }

    #[test]
    fn same_seed_gives_bit_identical_trajectories_and_seeds_matter() {
        let run = |seed: u64| {
            let mut maze = Maze::new(MazeConfig {
                reset_noise: 0.03,
                ..MazeConfig::default()
            })
            .unwrap();
            let mut bits = Vec::new();
            let mut rng = seeded_rng(99);
            for _ in 0..3 {
                maze.reset(Some(seed));
                for _ in 0..50 {
                    let a = [uniform_signed(&mut rng), uniform_signed(&mut rng)];
                    let out = maze.step(&a).unwrap();
                    bits.extend(out.observation.iter().map(|v| v.to_bits()));
                }
            }
            bits
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    /// Whether the segment meets the *open* rectangle, by a separating-axis test independent of
    /// the slab clipping under test.
    fn crosses_interior(w: &Rect, a: [f32; 2], b: [f32; 2]) -> bool {
        let (a, b) = ([a[0] as f64, a[1] as f64], [b[0] as f64, b[1] as f64]);
        let (x0, y0, x1, y1) = (w.x0 as f64, w.y0 as f64, w.x1 as f64, w.y1 as f64);
        if a[0].max(b[0]) <= x0
            || a[0].min(b[0]) >= x1
            || a[1].max(b[1]) <= y0
            || a[1].min(b[1]) >= y1
        {
            return false;
        }
        let side = |p: [f64; 2]| (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        let s = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].map(side);
        !(s.iter().all(|v| *v >= 0.0) || s.iter().all(|v| *v <= 0.0))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn random_walks_never_cross_a_wall(
            start in (0.0f32..1.0, 0.0f32..1.0),
            actions in proptest::collection::vec((-1.5f32..1.5, -1.5f32..1.5), 1..200),
            s_maze in any::<bool>(),
        ) {
            let layout = if s_maze { Layout::s_maze() } else { Layout::default_maze() };
            let mut maze = Maze::new(MazeConfig { layout, step_size: 0.08, ..MazeConfig::default() }).unwrap();
            prop_assume!(maze.set_state(&[start.0, start.1]).is_ok());
            for (ax, ay) in actions {
                let before = maze.position();
                match maze.step(&[ax, ay]) {
                    Ok(_) => {}
                    Err(ActionError::EpisodeOver) => break,
                    Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
                }
                let after = maze.position();
                prop_assert!(maze.config().layout.is_free(after));
                for w in &maze.config().layout.walls {
                    prop_assert!(!crosses_interior(w, before, after), "{before:?} -> {after:?} crosses {w:?}");
                }
            }
        }

        #[test]
        fn slab_clipping_agrees_with_the_separating_axis_test_off_the_boundary(
            a in (0.0f32..1.0, 0.0f32..1.0),
            b in (0.0f32..1.0, 0.0f32..1.0),
        ) {
            // Agreement on closed vs open only differs on measure-zero touching cases.
            let w = Rect { x0: 0.3, y0: 0.35, x1: 0.6, y1: 0.7 };
            let (a, b) = ([a.0, a.1], [b.0, b.1]);
            if crosses_interior(&w, a, b) {
                prop_assert!(w.meets_segment(a, b));
            }
        }
    }

    #[test]
    fn a_move_that_would_tunnel_through_a_thin_wall_is_refused() {
        let layout = Layout::parse("start 0.1 0.5\ngoal 0.9 0.5\nwall 0.5 0.0 0.51 1.0\n").unwrap();
        let mut maze = Maze::new(MazeConfig {
            layout,
            step_size: 0.5,
            ..MazeConfig::default()
        })
        .unwrap();
        maze.set_state(&[0.3, 0.5]).unwrap();
        // Both ends are free, the segment crosses the wall: refused.
        maze.step(&[1.0, 0.0]).unwrap();
        assert_eq!(maze.position(), [0.3, 0.5]);
        // A move along the wall's side is allowed.
        maze.step(&[0.0, 0.4]).unwrap();
        assert_eq!(maze.position(), [0.3, 0.7]);
    }
}
