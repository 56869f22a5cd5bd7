//! Baseline **History**: start (with probability `p`) from a state drawn uniformly from every
//! state the agent has visited so far (a uniform reservoir of bounded size).

use rand_core::RngCore;
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

use super::{Reservoir, Start, StartError, StartStrategy, check_state};

/// Uniform starts from the agent's past states.
#[derive(Debug, Clone)]
pub struct History {
    dim: usize,
    p: f64,
    visited: Reservoir,
    rng: Pcg64,
}

impl History {
    /// Keeps a uniform sample of up to `capacity` visited states of `dim` components (its own
    /// RNG, seeded with `seed`, does the reservoir draws).
    pub fn new(dim: usize, p: f64, capacity: usize, seed: u64) -> Result<Self, StartError> {
        if dim == 0 || capacity == 0 {
            return Err(StartError::InvalidConfig("dim and capacity must be > 0"));
        }
        if !(0.0..=1.0).contains(&p) {
            return Err(StartError::InvalidConfig("p must be in [0, 1]"));
        }
        Ok(Self {
            dim,
            p,
            visited: Reservoir::new(dim, capacity),
            rng: Pcg64::seed_from_u64(seed),
        })
    }

    /// States held now.
    pub fn len(&self) -> usize {
        self.visited.len()
    }

    /// Whether no state has been visited.
    pub fn is_empty(&self) -> bool {
        self.visited.len() == 0
    }
}

impl StartStrategy for History {
    fn name(&self) -> &'static str {
        "history"
    }

    fn observe(&mut self, state: &[f32]) -> Result<(), StartError> {
        check_state(state, self.dim)?;
        self.visited.push(state, &mut self.rng);
        Ok(())
    }

    fn end_episode(&mut self, _success: bool) -> Result<(), StartError> {
        Ok(())
    }

    fn next_start(&mut self, rng: &mut dyn RngCore) -> Start {
        if gene_core::rng::unit_f64(rng) >= self.p || self.is_empty() {
            return Start::Initial;
        }
        let i = gene_core::rng::index(rng, self.len());
        Start::Generated(self.visited.get(i).to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_come_from_visited_states_uniformly() {
        let mut h = History::new(1, 1.0, 1000, 0).unwrap();
        let mut rng = Pcg64::seed_from_u64(1);
        assert_eq!(
            h.next_start(&mut rng),
            Start::Initial,
            "nothing visited yet"
        );
        for i in 0..10 {
            h.observe(&[i as f32]).unwrap();
        }
        let mut counts = [0; 10];
        for _ in 0..10_000 {
            match h.next_start(&mut rng) {
                Start::Generated(s) => counts[s[0] as usize] += 1,
                Start::Initial => panic!("p = 1"),
            }
        }
        assert!(
            counts.iter().all(|&c| (850..1150).contains(&c)),
            "{counts:?}"
        );
        assert!(h.observe(&[f32::NAN]).is_err() && h.observe(&[1.0, 2.0]).is_err());
        assert_eq!(h.len(), 10);
    }
}
