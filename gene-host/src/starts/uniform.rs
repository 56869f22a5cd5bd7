//! Baseline **Uniform**: every episode (with probability `p`) starts from a state drawn
//! uniformly from the valid part of the generator space — rejection sampling in its bounding
//! box against the environment's validity check.

use rand_core::RngCore;

use super::{Start, StartError, StartStrategy, check_state};

type Validity = Box<dyn FnMut(&[f32]) -> bool + Send>;

/// Uniform valid start states.
pub struct Uniform {
    low: Vec<f32>,
    high: Vec<f32>,
    p: f64,
    valid: Validity,
    max_tries: usize,
    /// Draws the validity check refused, over the run.
    pub refused: u64,
}

impl std::fmt::Debug for Uniform {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Uniform")
            .field("low", &self.low)
            .field("high", &self.high)
            .field("p", &self.p)
            .finish()
    }
}

impl Uniform {
    /// States uniform in the box `[low, high]` that `valid` accepts, used with probability
    /// `p`. At most `max_tries` draws per start (then the initial state is used).
    pub fn new(
        low: Vec<f32>,
        high: Vec<f32>,
        p: f64,
        max_tries: usize,
        valid: impl FnMut(&[f32]) -> bool + Send + 'static,
    ) -> Result<Self, StartError> {
        if low.len() != high.len() || low.is_empty() {
            return Err(StartError::InvalidConfig(
                "low and high must be non-empty and equally long",
            ));
        }
        if low
            .iter()
            .zip(&high)
            .any(|(l, h)| !(l.is_finite() && h.is_finite() && l <= h))
        {
            return Err(StartError::InvalidConfig("low ≤ high, both finite"));
        }
        if !(0.0..=1.0).contains(&p) {
            return Err(StartError::InvalidConfig("p must be in [0, 1]"));
        }
        Ok(Self {
            low,
            high,
            p,
            valid: Box::new(valid),
            max_tries,
            refused: 0,
        })
    }
}

impl StartStrategy for Uniform {
    fn name(&self) -> &'static str {
        "uniform"
    }

    fn observe(&mut self, state: &[f32]) -> Result<(), StartError> {
        check_state(state, self.low.len())
    }

    fn end_episode(&mut self, _success: bool) -> Result<(), StartError> {
        Ok(())
    }

    fn next_start(&mut self, rng: &mut dyn RngCore) -> Start {
        if gene_core::rng::unit_f64(rng) >= self.p {
            return Start::Initial;
        }
        for _ in 0..self.max_tries {
            let s: Vec<f32> = self
                .low
                .iter()
                .zip(&self.high)
                .map(|(&l, &h)| gene_core::rng::uniform_f32(rng, l, h))
                .collect();
            if (self.valid)(&s) {
                return Start::Generated(s);
            }
            self.refused += 1;
        }
        Start::Initial
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[cfg(feature = "lab")]
    use crate::env::StartStates;
    #[cfg(feature = "lab")]
    use crate::env::maze::{Layout, Maze, MazeConfig};
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    #[test]
    #[cfg(feature = "lab")]
    fn uniform_never_yields_an_invalid_state_and_covers_the_free_space() {
        // The U maze: each quadrant of the field holds a good share of its free space.
        let u_maze = || {
            Maze::new(MazeConfig {
                layout: Layout::u_maze(),
                ..MazeConfig::default()
            })
            .unwrap()
        };
        let checker = u_maze();
        let mut u = Uniform::new(vec![0.0; 2], vec![1.0; 2], 1.0, 1000, move |s| {
            checker.is_valid_generator_state(s)
        })
        .unwrap();
        let maze = u_maze();
        let mut rng = Pcg64::seed_from_u64(3);
        let mut quadrants = [0; 4];
        for _ in 0..2000 {
            match u.next_start(&mut rng) {
                Start::Generated(s) => {
                    assert!(maze.is_valid_generator_state(&s), "{s:?} is invalid");
                    quadrants[usize::from(s[0] > 0.5) + 2 * usize::from(s[1] > 0.5)] += 1;
                }
                Start::Initial => panic!("the maze has free space: a valid state is always found"),
            }
        }
        assert!(quadrants.iter().all(|&q| q > 300), "{quadrants:?}");
        assert!(u.refused > 0, "walls refuse some draws");
    }

    #[test]
    fn p_zero_always_starts_from_the_initial_state_and_bad_boxes_are_refused() {
        let mut u = Uniform::new(vec![0.0], vec![1.0], 0.0, 10, |_| true).unwrap();
        let mut rng = Pcg64::seed_from_u64(1);
        assert!((0..100).all(|_| u.next_start(&mut rng) == Start::Initial));
        assert!(Uniform::new(vec![1.0], vec![0.0], 0.5, 10, |_| true).is_err());
        assert!(Uniform::new(vec![0.0], vec![1.0, 2.0], 0.5, 10, |_| true).is_err());
    }
}
