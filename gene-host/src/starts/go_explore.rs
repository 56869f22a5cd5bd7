//! **Go-Explore** as a start-state method (Ecoffet et al., "First return, then explore",
//! Nature 2021), in GENE's setting of a resettable simulator: keep an archive of *cells*
//! (coarsened states), choose a cell with a count-based weight, *return* to it by restoring its
//! archived state (here: the episode starts there, with probability `p`), and *explore* from it
//! (here: the learner's own policy explores, as with every start-state method).
//!
//! - **Cells.** A state of the generator slice (every component in `[0, 1]`) maps to the cell
//!   `⌊s_d / cell_size⌋` per component (the last cell closed at 1). For Cooperative Navigation
//!   the slice is the agents' joint positions, so a cell is the joint positions coarsened.
//! - **Archive.** Every observed state the environment accepts as a start
//!   (its validity check) is filed under its cell; a new cell keeps that state. A cell's state is
//!   replaced when a later one reaches it by a shorter trajectory from the initial state
//!   (Go-Explore's "better trajectory" rule; with a binary reward every score before the goal
//!   is 0, so only the length decides). A trajectory's length counts the steps from the initial
//!   state, through the archived start it began from (its own length) and on.
//! - **Selection.** Cell `c` is chosen with probability proportional to `1/√(n_c + 1)`, `n_c`
//!   the number of episodes that visited it (counted once per episode), the count-based weight
//!   of the Go-Explore papers: rarely visited cells, the frontier, are chosen most.
//! - With probability `1 − p`, or while the archive is empty, the episode starts from the
//!   initial state.
//!
//! What is left out: Go-Explore's phase 2 (robustifying a policy backwards from a
//! trajectory's end), which GENE's automatic reversing stands beside in the comparison, and its
//! domain-specific cell representations (downscaled frames): the generator slice is already a
//! low-dimensional state.

use std::collections::{HashMap, VecDeque};

use rand_core::RngCore;

use super::{Start, StartError, StartStrategy, check_state};

type Validity = Box<dyn FnMut(&[f32]) -> bool + Send>;

/// Largest number of cells an archive holds (a guard on memory: 64 MB of cells of 4
/// components). States of new cells past it are not archived.
pub const MAX_CELLS: usize = 1_000_000;

/// The cell widths [`GoExplore`] takes: at most the whole field, and at least 10^-6, so that a
/// component's cell index (up to 10^6 cells per unit of the field) stays far inside `i32` (a
/// narrower cell would saturate the index and put every state in one cell).
pub const CELL_SIZE_RANGE: std::ops::RangeInclusive<f32> = 1e-6..=1.0;

/// Settings of [`GoExplore`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoExploreConfig {
    /// Probability of starting from an archived cell's state.
    pub p: f64,
    /// Width of a cell along each component of the generator slice (which spans `[0, 1]`),
    /// in [`CELL_SIZE_RANGE`].
    pub cell_size: f32,
    /// Episodes between two snapshots of the archive in the method's report (at least 1).
    pub report_every: u64,
}

/// The archive's size at one point of a run (one entry of the method's report).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArchiveSnapshot {
    /// Episodes ended when it was taken.
    pub episode: u64,
    /// Cells in the archive.
    pub cells: usize,
    /// Episodes started from an archived state so far.
    pub returns: u64,
    /// The longest trajectory length (steps from the initial state) of an archived state.
    pub longest_trajectory: u64,
}

#[derive(Debug, Clone)]
struct Cell {
    state: Vec<f32>,
    /// Steps from the initial state to `state` along the trajectory that found it.
    length: u64,
    /// Episodes that visited the cell.
    visits: u64,
    /// Episodes started from it.
    chosen: u64,
    /// The last episode that counted a visit (so each episode counts once).
    last_episode: u64,
}

/// Go-Explore's archive and count-based return.
pub struct GoExplore {
    dim: usize,
    config: GoExploreConfig,
    valid: Validity,
    cells: Vec<Cell>,
    index: HashMap<Vec<i32>, usize>,
    /// Trajectory lengths at which the episodes handed out but not yet ended start (0 for the
    /// initial state), in episode order (a wave hands out its starts before its episodes end).
    pending: VecDeque<u64>,
    /// Steps taken in the current episode, and the length it started at.
    steps: u64,
    start_length: Option<u64>,
    episodes: u64,
    returns: u64,
    snapshots: Vec<ArchiveSnapshot>,
}

impl std::fmt::Debug for GoExplore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GoExplore")
            .field("dim", &self.dim)
            .field("config", &self.config)
            .field("cells", &self.cells.len())
            .field("episodes", &self.episodes)
            .finish()
    }
}

impl GoExplore {
    /// An empty archive for states of `dim` components; `valid` is the environment's check of
    /// start states (only states it accepts are archived, so every return is accepted).
    pub fn new(
        dim: usize,
        config: GoExploreConfig,
        valid: impl FnMut(&[f32]) -> bool + Send + 'static,
    ) -> Result<Self, StartError> {
        if dim == 0 || dim > super::gene::MAX_STATE_DIM {
            return Err(StartError::InvalidConfig("dim must be in 1..=64"));
        }
        if !(0.0..=1.0).contains(&config.p) {
            return Err(StartError::InvalidConfig("p must be in [0, 1]"));
        }
        if !CELL_SIZE_RANGE.contains(&config.cell_size) {
            return Err(StartError::InvalidConfig("cell_size must be in [1e-6, 1]"));
        }
        if config.report_every == 0 {
            return Err(StartError::InvalidConfig("report_every must be at least 1"));
        }
        Ok(Self {
            dim,
            config,
            valid: Box::new(valid),
            cells: Vec::new(),
            index: HashMap::new(),
            pending: VecDeque::new(),
            steps: 0,
            start_length: None,
            episodes: 0,
            returns: 0,
            snapshots: Vec::new(),
        })
    }

    /// The cell of `state`: `⌊s_d / cell_size⌋` per component, the top edge 1 in the last cell.
    pub fn cell_of(&self, state: &[f32]) -> Vec<i32> {
        let per_unit = (1.0 / self.config.cell_size).ceil() as i32;
        state
            .iter()
            .map(|&v| ((v / self.config.cell_size).floor() as i32).min(per_unit - 1))
            .collect()
    }

    /// Cells in the archive.
    pub fn cells(&self) -> usize {
        self.cells.len()
    }

    /// The selection weight of every cell, `1/√(n_c + 1)`, in the order cells were found.
    pub fn weights(&self) -> Vec<f64> {
        self.cells
            .iter()
            .map(|c| 1.0 / ((c.visits + 1) as f64).sqrt())
            .collect()
    }

    /// The archived state of every cell, in the order cells were found.
    pub fn archived_states(&self) -> impl Iterator<Item = &[f32]> {
        self.cells.iter().map(|c| c.state.as_slice())
    }

    fn choose(&self, rng: &mut dyn RngCore) -> usize {
        let weights = self.weights();
        let total: f64 = weights.iter().sum();
        let mut u = gene_core::rng::unit_f64(rng) * total;
        for (i, w) in weights.iter().enumerate() {
            if u < *w {
                return i;
            }
            u -= w;
        }
        // Rounding left `u` at the end: the last cell.
        self.cells.len() - 1
    }
}

impl StartStrategy for GoExplore {
    fn name(&self) -> &'static str {
        "go-explore"
    }

    fn observe(&mut self, state: &[f32]) -> Result<(), StartError> {
        check_state(state, self.dim)?;
        if self.start_length.is_none() {
            self.start_length = Some(self.pending.pop_front().unwrap_or(0));
            self.steps = 0;
        }
        let length = self.start_length.unwrap_or(0) + self.steps;
        self.steps += 1;
        let key = self.cell_of(state);
        let episode = self.episodes + 1;
        match self.index.get(&key) {
            Some(&i) => {
                let cell = &mut self.cells[i];
                if cell.last_episode != episode {
                    cell.visits += 1;
                    cell.last_episode = episode;
                }
                if length < cell.length && (self.valid)(state) {
                    let cell = &mut self.cells[i];
                    cell.state.copy_from_slice(state);
                    cell.length = length;
                }
            }
            None => {
                if self.cells.len() < MAX_CELLS && (self.valid)(state) {
                    self.index.insert(key, self.cells.len());
                    self.cells.push(Cell {
                        state: state.to_vec(),
                        length,
                        visits: 1,
                        chosen: 0,
                        last_episode: episode,
                    });
                }
            }
        }
        Ok(())
    }

    fn end_episode(&mut self, _success: bool) -> Result<(), StartError> {
        if self.start_length.is_none() {
            // An episode without a state observed still used its start.
            self.pending.pop_front();
        }
        self.start_length = None;
        self.episodes += 1;
        if self.episodes.is_multiple_of(self.config.report_every) {
            self.snapshots.push(ArchiveSnapshot {
                episode: self.episodes,
                cells: self.cells.len(),
                returns: self.returns,
                longest_trajectory: self.cells.iter().map(|c| c.length).max().unwrap_or(0),
            });
        }
        Ok(())
    }

    fn next_start(&mut self, rng: &mut dyn RngCore) -> Start {
        if self.cells.is_empty() || gene_core::rng::unit_f64(rng) >= self.config.p {
            self.pending.push_back(0);
            return Start::Initial;
        }
        let i = self.choose(rng);
        let cell = &mut self.cells[i];
        cell.chosen += 1;
        self.returns += 1;
        self.pending.push_back(cell.length);
        Start::Generated(cell.state.clone())
    }

    fn report(&self) -> super::MethodReport {
        super::MethodReport::GoExplore(self.snapshots.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    fn config(p: f64, cell_size: f32) -> GoExploreConfig {
        GoExploreConfig {
            p,
            cell_size,
            report_every: 1,
        }
    }

    #[test]
    fn cells_are_chosen_in_proportion_to_one_over_root_visits_plus_one() {
        let mut g = GoExplore::new(1, config(1.0, 0.25), |_| true).unwrap();
        // Cell 0 visited by 8 episodes, cell 1 by 3, cell 2 by 1 (cell 3 never).
        for (value, episodes) in [(0.1f32, 8), (0.3, 3), (0.6, 1)] {
            for _ in 0..episodes {
                g.observe(&[value]).unwrap();
                g.observe(&[value + 0.01]).unwrap(); // the same cell: one visit per episode
                g.end_episode(false).unwrap();
            }
        }
        assert_eq!(g.cells(), 3);
        let expected: Vec<f64> = [8.0f64, 3.0, 1.0]
            .iter()
            .map(|n| 1.0 / (n + 1.0).sqrt())
            .collect();
        assert_eq!(g.weights(), expected);
        let total: f64 = expected.iter().sum();
        let mut rng = Pcg64::seed_from_u64(5);
        let draws = 60_000;
        let mut counts = [0usize; 3];
        for _ in 0..draws {
            match g.next_start(&mut rng) {
                Start::Generated(s) => counts[g.cell_of(&s)[0] as usize] += 1,
                Start::Initial => panic!("p = 1 with a non-empty archive"),
            }
        }
        for (c, w) in counts.iter().zip(&expected) {
            let share = *c as f64 / draws as f64;
            let want = w / total;
            // Binomial sd at 60,000 draws is below 0.002.
            assert!(
                (share - want).abs() < 0.01,
                "{counts:?} against {expected:?}"
            );
        }
        // The rarest cell is chosen most.
        assert!(counts[2] > counts[1] && counts[1] > counts[0]);
    }

    #[test]
    fn a_cell_keeps_the_state_of_its_shortest_trajectory_and_only_valid_states() {
        // Refuse states above 0.9 (a wall, say): never archived.
        let mut g = GoExplore::new(1, config(1.0, 0.5), |s: &[f32]| s[0] <= 0.9).unwrap();
        let mut rng = Pcg64::seed_from_u64(1);
        assert_eq!(g.next_start(&mut rng), Start::Initial, "empty archive");
        // Episode 1 from the initial state: 0.1, 0.2, 0.6 (lengths 0, 1, 2).
        for v in [0.1f32, 0.2, 0.6] {
            g.observe(&[v]).unwrap();
        }
        g.end_episode(false).unwrap();
        let states: Vec<Vec<f32>> = g.archived_states().map(<[f32]>::to_vec).collect();
        assert_eq!(states, vec![vec![0.1], vec![0.6]]);
        // Episode 2 from the initial state (queued by hand, as `next_start` does) reaches
        // cell 1 at length 1 with 0.7: replaces 0.6.
        g.pending.push_back(0);
        for v in [0.2f32, 0.7, 0.95] {
            g.observe(&[v]).unwrap();
        }
        g.end_episode(true).unwrap();
        let states: Vec<Vec<f32>> = g.archived_states().map(<[f32]>::to_vec).collect();
        assert_eq!(states, vec![vec![0.1], vec![0.7]], "0.95 is refused");
        // An episode started from cell 1's state (length 1) reaches cell 0 at length 2: no
        // replacement (0.1 has length 0).
        g.pending.clear();
        g.pending.push_back(1);
        g.observe(&[0.7]).unwrap();
        g.observe(&[0.3]).unwrap();
        g.end_episode(false).unwrap();
        let states: Vec<Vec<f32>> = g.archived_states().map(<[f32]>::to_vec).collect();
        assert_eq!(states, vec![vec![0.1], vec![0.7]]);
        assert!(g.observe(&[f32::NAN]).is_err() && g.observe(&[0.1, 0.2]).is_err());
    }

    #[test]
    fn p_zero_never_returns_and_bad_settings_are_refused() {
        let mut g = GoExplore::new(2, config(0.0, 0.1), |_| true).unwrap();
        g.observe(&[0.5, 0.5]).unwrap();
        g.end_episode(false).unwrap();
        let mut rng = Pcg64::seed_from_u64(2);
        assert!((0..100).all(|_| g.next_start(&mut rng) == Start::Initial));
        assert!(GoExplore::new(2, config(0.5, 0.0), |_| true).is_err());
        assert!(GoExplore::new(2, config(0.5, 1.5), |_| true).is_err());
        assert!(GoExplore::new(2, config(1.5, 0.5), |_| true).is_err());
        assert!(GoExplore::new(0, config(0.5, 0.5), |_| true).is_err());
        assert!(GoExplore::new(2, config(0.5, f32::NAN), |_| true).is_err());
        // Below 1e-6 the cell index would saturate `i32` (every state in one cell).
        assert!(GoExplore::new(2, config(0.5, 9e-7), |_| true).is_err());
        assert!(GoExplore::new(2, config(0.5, f32::MIN_POSITIVE), |_| true).is_err());
        let g = GoExplore::new(1, config(0.5, *CELL_SIZE_RANGE.start()), |_| true).unwrap();
        assert_eq!(g.cell_of(&[1.0]), vec![999_999]);
        assert_ne!(g.cell_of(&[0.5]), g.cell_of(&[0.500_01]));
        // The top edge of the field lies in the last cell.
        let g = GoExplore::new(2, config(0.5, 0.25), |_| true).unwrap();
        assert_eq!(g.cell_of(&[1.0, 0.0]), vec![3, 0]);
    }
}
