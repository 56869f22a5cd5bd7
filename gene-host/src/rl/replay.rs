//! A multi-agent replay buffer (MADDPG's, Lowe et al. 2017; MPE `maddpg/trainer/replay_buffer.py`)
//! as a ring: fixed capacity, the oldest transition overwritten once full, uniform sampling with
//! replacement from the RNG passed in.
//!
//! Layout. One transition per slot, in flat row vectors that grow with pushes up to the
//! capacity (so a 10⁶-slot buffer costs memory only as it fills), slot `s` at `s·width`:
//!
//! | array        | width per slot      | contents                                               |
//! |--------------|---------------------|--------------------------------------------------------|
//! | `obs`        | `Σ obs_dim`         | every agent's observation, agent 0 first (the joint obs) |
//! | `actions`    | `N · action_dim`    | every agent's executed (noisy, clipped) action           |
//! | `rewards`    | `N`                 | every agent's reward                                    |
//! | `next_obs`   | `Σ obs_dim`         | every agent's next observation, as `obs`                |
//! | `terminated` | 1                   | the episode ended in the task (not bootstrapped)        |
//! | `truncated`  | 1                   | the episode was cut by the time limit (bootstrapped)    |
//!
//! A slot's joint observation is contiguous, so a gathered batch is directly a column-major
//! matrix with one sample per column ([`crate::nn`]'s layout). HER ([`super::her`]) pushes
//! relabelled copies next to the real transitions; [`ReplayBuffer::transition_mut`] edits a
//! stored transition in place.

use nalgebra::DMatrix;
use rand_core::RngCore;

use super::RlError;
use super::common::check_vector;
use crate::nn::uniform_index;

/// One transition of all agents, borrowed (see the module docs for the layout).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<'a> {
    /// Joint observation (`Σ obs_dim`).
    pub obs: &'a [f32],
    /// Joint action (`N · action_dim`).
    pub actions: &'a [f32],
    /// Per-agent rewards (`N`).
    pub rewards: &'a [f32],
    /// Joint next observation (`Σ obs_dim`).
    pub next_obs: &'a [f32],
    /// The episode ended in the task: the target is not bootstrapped.
    pub terminated: bool,
    /// The episode was cut by the time limit: the target is bootstrapped.
    pub truncated: bool,
}

/// One stored transition, mutable in place (for HER relabelling).
#[derive(Debug, PartialEq)]
pub struct TransitionMut<'a> {
    /// Joint observation.
    pub obs: &'a mut [f32],
    /// Joint action.
    pub actions: &'a mut [f32],
    /// Per-agent rewards.
    pub rewards: &'a mut [f32],
    /// Joint next observation.
    pub next_obs: &'a mut [f32],
    /// Terminated flag.
    pub terminated: &'a mut bool,
    /// Truncated flag.
    pub truncated: &'a mut bool,
}

/// A sampled batch, one sample per column: `obs` and `next_obs` are `Σ obs_dim × B`,
/// `actions` is `N·action_dim × B`, `rewards` is `N × B`; `not_terminated[j]` is `0.0` when
/// sample `j` terminated, else `1.0` (truncation is bootstrapped, so it does not appear).
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Joint observations.
    pub obs: DMatrix<f32>,
    /// Joint actions.
    pub actions: DMatrix<f32>,
    /// Per-agent rewards.
    pub rewards: DMatrix<f32>,
    /// Joint next observations.
    pub next_obs: DMatrix<f32>,
    /// `1 − terminated` per sample, the bootstrap mask.
    pub not_terminated: Vec<f32>,
}

impl Batch {
    /// An empty batch (it is resized by [`ReplayBuffer::gather`]).
    pub fn new() -> Self {
        Self {
            obs: DMatrix::zeros(0, 0),
            actions: DMatrix::zeros(0, 0),
            rewards: DMatrix::zeros(0, 0),
            next_obs: DMatrix::zeros(0, 0),
            not_terminated: Vec::new(),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.not_terminated.len()
    }

    /// Whether the batch holds no samples.
    pub fn is_empty(&self) -> bool {
        self.not_terminated.is_empty()
    }
}

impl Default for Batch {
    fn default() -> Self {
        Self::new()
    }
}

/// A ring buffer of multi-agent transitions (layout in the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_width: usize,
    action_width: usize,
    num_agents: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    /// Slot the next push writes (the oldest transition once full).
    next: usize,
    /// Transitions pushed so far, including overwritten ones.
    pushed: u64,
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` slots for `num_agents` agents with `obs_width` joint
    /// observation values and `action_width` joint action values per transition.
    /// Errors: [`RlError::InvalidConfig`] for a zero capacity, agent count or width.
    pub fn new(
        capacity: usize,
        num_agents: usize,
        obs_width: usize,
        action_width: usize,
    ) -> Result<Self, RlError> {
        if capacity == 0 {
            return Err(RlError::InvalidConfig("replay capacity must be at least 1"));
        }
        if num_agents == 0 || obs_width == 0 || action_width == 0 {
            return Err(RlError::InvalidConfig(
                "replay needs at least one agent, observation value and action value",
            ));
        }
        Ok(Self {
            capacity,
            obs_width,
            action_width,
            num_agents,
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            next: 0,
            pushed: 0,
        })
    }

    /// Maximum number of transitions held.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Transitions held now (at most the capacity).
    pub fn len(&self) -> usize {
        self.terminated.len()
    }

    /// Whether nothing has been pushed.
    pub fn is_empty(&self) -> bool {
        self.terminated.is_empty()
    }

    /// Transitions pushed since creation, overwritten ones included.
    pub fn total_pushed(&self) -> u64 {
        self.pushed
    }

    /// Joint observation width (`Σ obs_dim`).
    pub fn obs_width(&self) -> usize {
        self.obs_width
    }

    /// Joint action width (`N · action_dim`).
    pub fn action_width(&self) -> usize {
        self.action_width
    }

    /// Number of agents (reward width).
    pub fn num_agents(&self) -> usize {
        self.num_agents
    }

    /// The slot the next push will write: the oldest transition's slot once full.
    pub fn next_slot(&self) -> usize {
        self.next
    }

    /// Stores a transition, overwriting the oldest one when full; returns its slot.
    /// Errors: [`RlError::WrongLength`] or [`RlError::NonFinite`] (nothing is stored then).
    pub fn push(&mut self, t: Transition<'_>) -> Result<usize, RlError> {
        check_vector("replay observation", t.obs, self.obs_width)?;
        check_vector("replay next observation", t.next_obs, self.obs_width)?;
        check_vector("replay action", t.actions, self.action_width)?;
        check_vector("replay rewards", t.rewards, self.num_agents)?;
        let slot = self.next;
        if self.len() < self.capacity {
            self.obs.extend_from_slice(t.obs);
            self.actions.extend_from_slice(t.actions);
            self.rewards.extend_from_slice(t.rewards);
            self.next_obs.extend_from_slice(t.next_obs);
            self.terminated.push(t.terminated);
            self.truncated.push(t.truncated);
        } else {
            let (o, a, r) = (self.obs_width, self.action_width, self.num_agents);
            self.obs[slot * o..(slot + 1) * o].copy_from_slice(t.obs);
            self.actions[slot * a..(slot + 1) * a].copy_from_slice(t.actions);
            self.rewards[slot * r..(slot + 1) * r].copy_from_slice(t.rewards);
            self.next_obs[slot * o..(slot + 1) * o].copy_from_slice(t.next_obs);
            self.terminated[slot] = t.terminated;
            self.truncated[slot] = t.truncated;
        }
        self.next = (slot + 1) % self.capacity;
        self.pushed += 1;
        Ok(slot)
    }

    /// The transition in `slot`, if that slot is filled.
    pub fn transition(&self, slot: usize) -> Option<Transition<'_>> {
        if slot >= self.len() {
            return None;
        }
        let (o, a, r) = (self.obs_width, self.action_width, self.num_agents);
        Some(Transition {
            obs: &self.obs[slot * o..(slot + 1) * o],
            actions: &self.actions[slot * a..(slot + 1) * a],
            rewards: &self.rewards[slot * r..(slot + 1) * r],
            next_obs: &self.next_obs[slot * o..(slot + 1) * o],
            terminated: self.terminated[slot],
            truncated: self.truncated[slot],
        })
    }

    /// The transition in `slot`, mutable in place (HER relabelling), if that slot is filled.
    /// Writing non-finite values here is the caller's business.
    pub fn transition_mut(&mut self, slot: usize) -> Option<TransitionMut<'_>> {
        if slot >= self.len() {
            return None;
        }
        let (o, a, r) = (self.obs_width, self.action_width, self.num_agents);
        Some(TransitionMut {
            obs: &mut self.obs[slot * o..(slot + 1) * o],
            actions: &mut self.actions[slot * a..(slot + 1) * a],
            rewards: &mut self.rewards[slot * r..(slot + 1) * r],
            next_obs: &mut self.next_obs[slot * o..(slot + 1) * o],
            terminated: &mut self.terminated[slot],
            truncated: &mut self.truncated[slot],
        })
    }

    /// Fills `slots` with `batch_size` slots drawn uniformly with replacement (as MPE's
    /// `make_index`), each by one [`uniform_index`] draw from `rng`.
    /// Errors: [`RlError::BadInput`] when the buffer is empty or `batch_size` is zero.
    pub fn sample_slots(
        &self,
        batch_size: usize,
        rng: &mut dyn RngCore,
        slots: &mut Vec<usize>,
    ) -> Result<(), RlError> {
        if self.is_empty() || batch_size == 0 {
            return Err(RlError::BadInput(format!(
                "cannot sample {batch_size} transitions from a buffer of {}",
                self.len()
            )));
        }
        let n = self.len();
        let mut rng = rng;
        slots.clear();
        slots.extend((0..batch_size).map(|_| uniform_index(&mut rng, n)));
        Ok(())
    }

    /// Copies the transitions in `slots` into `batch`, column `j` from `slots[j]`, resizing it.
    /// Errors: [`RlError::BadInput`] for an empty slot list or an unfilled slot.
    pub fn gather(&self, slots: &[usize], batch: &mut Batch) -> Result<(), RlError> {
        if slots.is_empty() {
            return Err(RlError::BadInput("empty slot list".into()));
        }
        if let Some(&bad) = slots.iter().find(|&&s| s >= self.len()) {
            return Err(RlError::BadInput(format!(
                "slot {bad} is not filled (buffer holds {})",
                self.len()
            )));
        }
        let b = slots.len();
        let (o, a, r) = (self.obs_width, self.action_width, self.num_agents);
        let resize = |m: &mut DMatrix<f32>, rows: usize| {
            if m.shape() != (rows, b) {
                *m = DMatrix::zeros(rows, b);
            }
        };
        resize(&mut batch.obs, o);
        resize(&mut batch.actions, a);
        resize(&mut batch.rewards, r);
        resize(&mut batch.next_obs, o);
        batch.not_terminated.clear();
        // One pass over the slots, each sample's four rows copied together while the rows of
        // the sample `PREFETCH_AHEAD` places on are fetched: the slots are random, so every
        // row is a cache miss in a buffer larger than the cache (a 150,000-transition
        // Cooperative Navigation buffer holds 56 MB of observations).
        let fields: [(&[f32], usize); 4] = [
            (&self.obs, o),
            (&self.actions, a),
            (&self.rewards, r),
            (&self.next_obs, o),
        ];
        let (bo, ba, br, bn) = (
            batch.obs.as_mut_slice(),
            batch.actions.as_mut_slice(),
            batch.rewards.as_mut_slice(),
            batch.next_obs.as_mut_slice(),
        );
        for (j, &s) in slots.iter().enumerate() {
            if let Some(&ahead) = slots.get(j + PREFETCH_AHEAD) {
                for (src, w) in fields {
                    prefetch(&src[ahead * w..(ahead + 1) * w]);
                }
            }
            for (dst, (src, w)) in [&mut *bo, &mut *ba, &mut *br, &mut *bn]
                .into_iter()
                .zip(fields)
            {
                dst[j * w..(j + 1) * w].copy_from_slice(&src[s * w..(s + 1) * w]);
            }
        }
        batch.not_terminated.extend(
            slots
                .iter()
                .map(|&s| if self.terminated[s] { 0.0 } else { 1.0 }),
        );
        Ok(())
    }
}

/// How many samples ahead [`ReplayBuffer::gather`] fetches rows: enough to cover a memory
/// latency (about 100 ns) with the copies of the samples between.
const PREFETCH_AHEAD: usize = 8;

/// Asks the CPU to bring `row`'s cache lines into the cache (a hint: no effect on any value).
#[inline]
fn prefetch(row: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    for line in row.chunks(16) {
        // SAFETY: a prefetch reads nothing the program sees and cannot fault; the address is
        // inside `row`. SSE is part of x86_64's baseline.
        unsafe {
            std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                line.as_ptr().cast(),
            );
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = row;
}

#[cfg(test)]
mod tests {
    use rand_pcg::Pcg64Mcg;

    use super::*;

    /// A transition whose every value is `k` (rewards `k`, `−k`), terminated when `k` is odd.
    fn push_k(buf: &mut ReplayBuffer, k: f32) -> usize {
        let obs = [k; 3];
        let next = [k + 0.5; 3];
        buf.push(Transition {
            obs: &obs,
            actions: &[k, k],
            rewards: &[k, -k],
            next_obs: &next,
            terminated: k as u32 % 2 == 1,
            truncated: (k as u32).is_multiple_of(3),
        })
        .unwrap()
    }

    #[test]
    fn ring_keeps_capacity_and_overwrites_the_oldest() {
        let mut buf = ReplayBuffer::new(4, 2, 3, 2).unwrap();
        assert!(buf.is_empty());
        let slots: Vec<usize> = (0..6).map(|k| push_k(&mut buf, k as f32)).collect();
        // Slots 0..4, then the ring wraps: pushes 4 and 5 overwrite slots 0 and 1.
        assert_eq!(slots, [0, 1, 2, 3, 0, 1]);
        assert_eq!((buf.len(), buf.capacity(), buf.total_pushed()), (4, 4, 6));
        assert_eq!(buf.next_slot(), 2);
        let held: Vec<f32> = (0..4).map(|s| buf.transition(s).unwrap().obs[0]).collect();
        assert_eq!(held, [4.0, 5.0, 2.0, 3.0]);
        let t = buf.transition(1).unwrap();
        assert_eq!(t.actions, [5.0, 5.0]);
        assert_eq!(t.rewards, [5.0, -5.0]);
        assert_eq!(t.next_obs, [5.5; 3]);
        assert!(t.terminated && !t.truncated);
        assert!(buf.transition(4).is_none());
        // In-place relabelling (HER) changes exactly that slot.
        *buf.transition_mut(2).unwrap().rewards.first_mut().unwrap() = 9.0;
        *buf.transition_mut(2).unwrap().terminated = true;
        assert_eq!(buf.transition(2).unwrap().rewards, [9.0, -2.0]);
        assert!(buf.transition(2).unwrap().terminated);
        assert_eq!(buf.transition(3).unwrap().rewards, [3.0, -3.0]);
    }

    #[test]
    fn sampling_is_uniform_seeded_and_gathers_columns() {
        let mut buf = ReplayBuffer::new(8, 2, 3, 2).unwrap();
        for k in 0..8 {
            push_k(&mut buf, k as f32);
        }
        let mut slots = Vec::new();
        let mut counts = [0usize; 8];
        let mut rng = Pcg64Mcg::new(5);
        let draws = 80_000;
        buf.sample_slots(draws, &mut rng, &mut slots).unwrap();
        slots.iter().for_each(|&s| counts[s] += 1);
        // Chi-square with 7 degrees of freedom: 24.3 is its 0.999 quantile.
        let expected = draws as f64 / 8.0;
        let chi2: f64 = counts
            .iter()
            .map(|&c| (c as f64 - expected).powi(2) / expected)
            .sum();
        assert!(chi2 < 24.3, "counts {counts:?}, chi2 {chi2}");
        // Same seed, same slots; another seed, other slots.
        let mut again = Vec::new();
        buf.sample_slots(draws, &mut Pcg64Mcg::new(5), &mut again)
            .unwrap();
        assert_eq!(again, slots);
        buf.sample_slots(draws, &mut Pcg64Mcg::new(6), &mut again)
            .unwrap();
        assert_ne!(again, slots);

        let mut batch = Batch::new();
        buf.gather(&[3, 0, 3], &mut batch).unwrap();
        assert_eq!(batch.len(), 3);
        assert_eq!(batch.obs.shape(), (3, 3));
        assert_eq!(batch.obs.column(0).as_slice(), [3.0; 3]);
        assert_eq!(batch.obs.column(1).as_slice(), [0.0; 3]);
        assert_eq!(batch.next_obs.column(2).as_slice(), [3.5; 3]);
        assert_eq!(batch.actions.column(0).as_slice(), [3.0, 3.0]);
        assert_eq!(batch.rewards.column(0).as_slice(), [3.0, -3.0]);
        // Slot 3 terminated (odd), slot 0 did not (and truncation is bootstrapped).
        assert_eq!(batch.not_terminated, [0.0, 1.0, 0.0]);
    }

    #[test]
    fn bad_inputs_are_typed_errors_and_store_nothing() {
        assert!(matches!(
            ReplayBuffer::new(0, 2, 3, 2),
            Err(RlError::InvalidConfig(_))
        ));
        assert!(matches!(
            ReplayBuffer::new(4, 0, 3, 2),
            Err(RlError::InvalidConfig(_))
        ));
        let mut buf = ReplayBuffer::new(4, 2, 3, 2).unwrap();
        let mut rng = Pcg64Mcg::new(1);
        let mut slots = Vec::new();
        assert!(matches!(
            buf.sample_slots(4, &mut rng, &mut slots),
            Err(RlError::BadInput(_))
        ));
        let ok = Transition {
            obs: &[0.0; 3],
            actions: &[0.0; 2],
            rewards: &[0.0; 2],
            next_obs: &[0.0; 3],
            terminated: false,
            truncated: false,
        };
        let short = Transition {
            obs: &[0.0; 2],
            ..ok
        };
        let nan = Transition {
            rewards: &[0.0, f32::NAN],
            ..ok
        };
        let inf = Transition {
            next_obs: &[0.0, f32::INFINITY, 0.0],
            ..ok
        };
        assert!(matches!(
            buf.push(short),
            Err(RlError::WrongLength {
                what: "replay observation",
                expected: 3,
                got: 2,
                ..
            })
        ));
        assert!(matches!(
            buf.push(nan),
            Err(RlError::NonFinite {
                what: "replay rewards",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            buf.push(inf),
            Err(RlError::NonFinite {
                what: "replay next observation",
                index: 1,
                ..
            })
        ));
        assert!(buf.is_empty());
        buf.push(ok).unwrap();
        assert!(matches!(
            buf.sample_slots(0, &mut rng, &mut slots),
            Err(RlError::BadInput(_))
        ));
        let mut batch = Batch::new();
        assert!(matches!(
            buf.gather(&[0, 1], &mut batch),
            Err(RlError::BadInput(_))
        ));
        assert!(matches!(
            buf.gather(&[], &mut batch),
            Err(RlError::BadInput(_))
        ));
    }
}
