//! Baseline **Demonstration**: start (with probability `p`) from a state drawn uniformly from
//! one successful trajectory given up front (by a scripted or trained policy; the run saves it
//! with its results).

use rand_core::RngCore;

use super::{Start, StartError, StartStrategy, check_state};

/// Uniform starts from one demonstration.
#[derive(Debug, Clone)]
pub struct Demonstration {
    dim: usize,
    p: f64,
    trajectory: Vec<Vec<f32>>,
}

impl Demonstration {
    /// Starts drawn from `trajectory` (generator-slice states, all of one length, finite).
    pub fn new(trajectory: Vec<Vec<f32>>, p: f64) -> Result<Self, StartError> {
        let dim = trajectory
            .first()
            .map(Vec::len)
            .ok_or(StartError::InvalidConfig("empty demonstration"))?;
        for s in &trajectory {
            check_state(s, dim)?;
        }
        if !(0.0..=1.0).contains(&p) {
            return Err(StartError::InvalidConfig("p must be in [0, 1]"));
        }
        Ok(Self { dim, p, trajectory })
    }

    /// The demonstration.
    pub fn trajectory(&self) -> &[Vec<f32>] {
        &self.trajectory
    }
}

impl StartStrategy for Demonstration {
    fn name(&self) -> &'static str {
        "demonstration"
    }

    fn observe(&mut self, state: &[f32]) -> Result<(), StartError> {
        check_state(state, self.dim)
    }

    fn end_episode(&mut self, _success: bool) -> Result<(), StartError> {
        Ok(())
    }

    fn next_start(&mut self, rng: &mut dyn RngCore) -> Start {
        if gene_core::rng::unit_f64(rng) >= self.p {
            return Start::Initial;
        }
        Start::Generated(self.trajectory[gene_core::rng::index(rng, self.trajectory.len())].clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    #[test]
    fn samples_only_from_its_trajectory_and_all_of_it() {
        let demo: Vec<Vec<f32>> = (0..20)
            .map(|i| vec![i as f32 * 0.05, 1.0 - i as f32 * 0.05])
            .collect();
        let mut d = Demonstration::new(demo.clone(), 0.5).unwrap();
        let mut rng = Pcg64::seed_from_u64(2);
        let mut hit = vec![0; 20];
        let mut initial = 0;
        for _ in 0..8000 {
            match d.next_start(&mut rng) {
                Start::Generated(s) => {
                    hit[demo
                        .iter()
                        .position(|x| *x == s)
                        .expect("from the trajectory")] += 1
                }
                Start::Initial => initial += 1,
            }
        }
        assert!(hit.iter().all(|&h| h > 120), "{hit:?}");
        assert!((initial as f64 / 8000.0 - 0.5).abs() < 0.03);
        assert!(Demonstration::new(vec![], 0.5).is_err());
        assert!(Demonstration::new(vec![vec![0.0], vec![0.0, 1.0]], 0.5).is_err());
    }
}
