//! Cooperative Navigation (GENE paper Section 5.3; appendix "Cooperative Navigation"): `N`
//! agents must occupy the `N` landmarks at the corners of `[0,1]^2` at the same time.
//!
//! The physics is the core of PettingZoo MPE's `simple_spread` (`mpe/_mpe_utils/core.py`),
//! step for step: per-agent force `u = SENSITIVITY · a`, pairwise soft contact between agents
//! (`penetration = logaddexp(0, −(dist − dist_min)/k)·k`,
//! `force = CONTACT_FORCE · Δpos/dist · penetration`, `+force` on the first agent, `−force`
//! on the second), then `vel ← vel·(1 − DAMPING) + force/MASS·DT`, `pos ← pos + vel·DT`.
//! Landmarks do not collide (as in `simple_spread`).
//!
//! The square. The paper puts agents and landmarks "in a square of `[0,1]^2`"; MPE has no
//! walls. Here the border of the square holds every agent's centre: after integration a
//! coordinate beyond `0` or `1` is set to the border and the velocity component pointing out
//! is zeroed (an inelastic wall; the component along the wall is kept, so an agent slides
//! along it). We chose this over an MPE-style soft wall contact because a soft contact only
//! balances the forces pushing into it (an agent's own 2.5 and other agents' contact forces,
//! up to 100 · 0.15 = 15 each), so it bounds nothing under every action, while the clamp
//! keeps every reachable state in the square by construction, and the square is exactly the
//! set of valid states: a state with a position outside it is refused
//! ([`InvalidState::OutsideField`]), for `set_state` and for the generator alike. The test
//! `no_agent_leaves_the_square_under_any_actions` drives the extremes.
//!
//! Scale: MPE's world is `[-1,1]^2`, ours is `[0,1]^2`, half as wide. Lengths are halved: the
//! agent radius is MPE's 0.15 → [`AGENT_RADIUS`] = 0.075, and the action sensitivity MPE's 5.0
//! → [`SENSITIVITY`] = 2.5, so an agent's free motion is MPE's at half scale (top speed 1.0
//! per second, 0.1 per step). Contact force, margin, damping, dt and mass are MPE's own.
//! Where MPE would divide by a zero distance (coincident agents, which the border makes
//! reachable: two agents driven into one corner land on the same point), the contact force
//! has MPE's magnitude along `+x` for the lower-numbered agent and `−x` for the other.
//!
//! Landmarks: the paper places them at the corners of the square and leaves open which
//! corners `N < 4` landmarks take. We take the first `N` of [`CORNERS`] in order: for `N = 2`
//! the two adjacent corners `(0,0)` and `(1,0)` (one side of the square, 1 apart; the
//! diagonal pair would be √2 apart and symmetric about the start), for `N = 3` three corners.
//!
//! Start: the paper puts all agents "at the center". With MPE's soft contact and radius 0.075,
//! agents overlapping at the centre are thrown about 1.2 units apart by the first step (with a
//! jitter on the diagonals, straight onto the corner landmarks: the task solves itself with
//! zero actions; see the test `agents_jittered_at_the_centre_explode_onto_the_landmarks`). So
//! the initial state packs the agents around the centre just out of contact: agent `i` at angle
//! `2πi/N` on the smallest circle whose neighbours are [`CoopNavConfig::start_gap`] (0.01) more
//! than two radii apart (circle radius 0.08, 0.092, 0.113 for N = 2, 3, 4), so zero actions
//! leave them at rest.
//!
//! Rewards: the task's reward is binary ([`CoopNavReward::Sparse`], +1 to every agent and the
//! episode ends when every landmark is occupied). [`CoopNavReward::Dense`] is MPE
//! `simple_spread`'s shaped reward, offered to check that the base learner learns the task at
//! all (DESIGN's "learnable" gate): every step each agent gets `−Σ_landmarks min_agents
//! distance`, minus 1 for every other agent in contact with it, and episodes never terminate.
//!
//! Observations per agent are MPE's without the (always zero) communication channel: own
//! velocity (2), own position (2), landmark positions relative to the agent (2N), other
//! agents' positions relative to the agent (2(N−1)), in agent order. `state()` is their
//! concatenation (PettingZoo's `state()`), agent by agent.
//!
//! The observation and the task's reward rule are also pure functions of a state and a
//! landmark set ([`observations_of`], [`team_outcome`], [`dense_rewards`];
//! [`agents_from_observations`] reads the state back): the env itself uses them, and HER
//! (`crate::rl::her`) uses them through [`HindsightGoals`] to replay an episode as if the
//! landmarks had been elsewhere.

use super::{
    ActionError, BoxSpace, GoalOutcome, HindsightGoals, InvalidState, ParallelEnv, ParallelStep,
    StartStates, check_finite, clamp_unit_action, seeded_rng, uniform_signed,
};
use thiserror::Error;

/// Seconds per step (MPE `World.dt`).
pub const DT: f32 = 0.1;
/// Velocity damping per step (MPE `World.damping`).
pub const DAMPING: f32 = 0.25;
/// Contact stiffness (MPE `World.contact_force`).
pub const CONTACT_FORCE: f32 = 1e2;
/// Contact softness length `k` (MPE `World.contact_margin`).
pub const CONTACT_MARGIN: f32 = 1e-3;
/// Agent mass (MPE `Entity.mass`).
pub const MASS: f32 = 1.0;
/// Agent radius in `[0,1]^2` units: MPE's `simple_spread` size 0.15 at half scale.
pub const AGENT_RADIUS: f32 = 0.075;
/// Action-to-force gain: MPE's default sensitivity 5.0 at half scale.
pub const SENSITIVITY: f32 = 2.5;
/// A landmark is occupied when an agent's centre is closer than this (the paper's 0.1).
pub const OCCUPY_RADIUS: f32 = 0.1;
/// Landmark positions; an env with `N` agents uses the first `N`.
pub const CORNERS: [[f32; 2]; 4] = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];

/// Cooperative Navigation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CoopNavConfig {
    /// Number of agents and landmarks, `2..=4` (default 3).
    pub num_agents: usize,
    /// Maximum steps per episode (default 50, paper Table 3).
    pub horizon: usize,
    /// Gap between neighbouring agents at the start, beyond contact (default 0.01): agents
    /// start on a circle around `(0.5, 0.5)`, agent `i` at angle `2πi/N`, neighbours
    /// `2·AGENT_RADIUS + start_gap` apart. Must exceed `−2·AGENT_RADIUS` (no coincident
    /// agents) and keep the circle inside the square.
    pub start_gap: f32,
    /// Half-width of a uniform random offset added to each start position at `reset`
    /// (default 0: the paper's fixed initial state).
    pub reset_noise: f32,
    /// The reward (default [`CoopNavReward::Sparse`], the paper's task).
    pub reward: CoopNavReward,
}

/// Which reward a [`CoopNav`] gives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CoopNavReward {
    /// The paper's: +1 to every agent when every landmark is occupied (the episode then
    /// terminates), else 0.
    #[default]
    Sparse,
    /// MPE `simple_spread`'s, per step: `−Σ_landmarks min_agents distance` to every agent,
    /// minus 1 per other agent in contact with it ([`dense_rewards`]); never terminates.
    Dense,
}

impl Default for CoopNavConfig {
    fn default() -> Self {
        Self {
            num_agents: 3,
            horizon: 50,
            start_gap: 0.01,
            reset_noise: 0.0,
            reward: CoopNavReward::Sparse,
        }
    }
}

/// A configuration the env cannot run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoopNavConfigError {
    /// `num_agents` is not in `2..=4`.
    #[error("num_agents must be 2..=4 (one landmark per corner), got {0}")]
    AgentCount(usize),
    /// `start_gap` would make agents coincide or put the start outside the square, or
    /// `reset_noise` is negative, or one of them is not finite.
    #[error(
        "start_gap must exceed -2·AGENT_RADIUS and keep the start inside [0,1]^2, reset_noise be non-negative, both finite"
    )]
    BadStart,
    /// `horizon` is zero.
    #[error("horizon must be at least 1")]
    ZeroHorizon,
}

/// Agent positions and velocities, in agent order.
pub type Agents = (Vec<[f32; 2]>, Vec<[f32; 2]>);

/// Appends agent `i`'s observation of the state `(pos, vel)` under `landmarks`: own velocity,
/// own position, landmarks relative to it, other agents relative to it. The one
/// implementation of the observation; callers check that `i < pos.len() == vel.len()`.
fn write_observation_of(
    i: usize,
    pos: &[[f32; 2]],
    vel: &[[f32; 2]],
    landmarks: &[[f32; 2]],
    out: &mut Vec<f32>,
) {
    let p = pos[i];
    out.extend_from_slice(&vel[i]);
    out.extend_from_slice(&p);
    for l in landmarks {
        out.extend_from_slice(&[l[0] - p[0], l[1] - p[1]]);
    }
    for (j, q) in pos.iter().enumerate() {
        if j != i {
            out.extend_from_slice(&[q[0] - p[0], q[1] - p[1]]);
        }
    }
}

/// Every agent's observation of the state with agent positions `pos` and velocities `vel`
/// when the landmarks are `landmarks`: what [`CoopNav`] observes, for any landmark set.
/// Errors: [`InvalidState::WrongLength`] when `pos` and `vel` differ in length (counted in
/// values, 2 per agent).
pub fn observations_of(
    pos: &[[f32; 2]],
    vel: &[[f32; 2]],
    landmarks: &[[f32; 2]],
) -> Result<Vec<Vec<f32>>, InvalidState> {
    if vel.len() != pos.len() {
        return Err(InvalidState::WrongLength {
            expected: 2 * pos.len(),
            got: 2 * vel.len(),
        });
    }
    let dim = 2 * (landmarks.len() + pos.len() + 1);
    Ok((0..pos.len())
        .map(|i| {
            let mut o = Vec::with_capacity(dim);
            write_observation_of(i, pos, vel, landmarks, &mut o);
            o
        })
        .collect())
}

/// Whether every landmark has an agent centre closer than [`OCCUPY_RADIUS`] (vacuously true
/// for no landmarks). One agent may occupy several landmarks, as in the paper's rule.
pub fn every_landmark_occupied(pos: &[[f32; 2]], landmarks: &[[f32; 2]]) -> bool {
    landmarks.iter().all(|l| {
        pos.iter().any(|p| {
            let (dx, dy) = (p[0] - l[0], p[1] - l[1]);
            dx * dx + dy * dy < OCCUPY_RADIUS * OCCUPY_RADIUS
        })
    })
}

/// The task's rule for a state reached by a step: `(reward to every agent, terminated)`,
/// `(1, true)` when every landmark is occupied, else `(0, false)`.
pub fn team_outcome(pos: &[[f32; 2]], landmarks: &[[f32; 2]]) -> (f32, bool) {
    let terminated = every_landmark_occupied(pos, landmarks);
    (if terminated { 1.0 } else { 0.0 }, terminated)
}

/// MPE `simple_spread`'s shaped reward of a state, one per agent: `−Σ_landmarks min_agents
/// ‖p_agent − landmark‖` (shared), minus 1 for every other agent whose centre is closer than
/// `2·AGENT_RADIUS` to this one (MPE's `is_collision`; PettingZoo's version, which does not
/// count an agent as colliding with itself).
pub fn dense_rewards(pos: &[[f32; 2]], landmarks: &[[f32; 2]]) -> Vec<f32> {
    let dist = |a: [f32; 2], b: [f32; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let cover: f32 = landmarks
        .iter()
        .map(|&l| {
            pos.iter()
                .map(|&p| dist(p, l))
                .fold(f32::INFINITY, f32::min)
        })
        .filter(|d| d.is_finite())
        .sum();
    (0..pos.len())
        .map(|i| {
            let contacts = (0..pos.len())
                .filter(|&j| j != i && dist(pos[i], pos[j]) < 2.0 * AGENT_RADIUS)
                .count();
            -cover - contacts as f32
        })
        .collect()
}

/// The agents' positions and velocities read back from their observations (each agent's
/// own velocity and position, its first four values; the relative parts are not read).
/// Errors: [`InvalidState::WrongLength`] unless every observation has `4N + 2` values for
/// `N = obs.len()` agents (an observation of this env), [`InvalidState::NonFinite`] for a
/// NaN or infinite value read (its index in the concatenated observations).
pub fn agents_from_observations(obs: &[Vec<f32>]) -> Result<Agents, InvalidState> {
    let d = 4 * obs.len() + 2;
    let (mut pos, mut vel) = (Vec::with_capacity(obs.len()), Vec::with_capacity(obs.len()));
    for (i, o) in obs.iter().enumerate() {
        if o.len() != d {
            return Err(InvalidState::WrongLength {
                expected: d,
                got: o.len(),
            });
        }
        if let Some(k) = o[..4].iter().position(|v| !v.is_finite()) {
            return Err(InvalidState::NonFinite { index: i * d + k });
        }
        vel.push([o[0], o[1]]);
        pos.push([o[2], o[3]]);
    }
    Ok((pos, vel))
}

/// The Cooperative Navigation env (PettingZoo parallel API through [`ParallelEnv`]).
#[derive(Debug, Clone)]
pub struct CoopNav {
    config: CoopNavConfig,
    pos: Vec<[f32; 2]>,
    vel: Vec<[f32; 2]>,
    steps: usize,
    done: bool,
    rng: rand_pcg::Pcg64Mcg,
}

/// MPE's contact penetration `logaddexp(0, −(dist − dist_min)/k)·k`, computed stably.
pub fn penetration(dist: f32, dist_min: f32) -> f32 {
    let x = -(dist - dist_min) / CONTACT_MARGIN;
    (x.max(0.0) + (-x.abs()).exp().ln_1p()) * CONTACT_MARGIN
}

impl CoopNav {
    /// An env at its initial state, RNG seeded with 0.
    pub fn new(config: CoopNavConfig) -> Result<Self, CoopNavConfigError> {
        if !(2..=4).contains(&config.num_agents) {
            return Err(CoopNavConfigError::AgentCount(config.num_agents));
        }
        let gap_ok = config.start_gap.is_finite() && config.start_gap > -2.0 * AGENT_RADIUS;
        let noise_ok = config.reset_noise.is_finite() && config.reset_noise >= 0.0;
        if !gap_ok || !noise_ok {
            return Err(CoopNavConfigError::BadStart);
        }
        if config.horizon == 0 {
            return Err(CoopNavConfigError::ZeroHorizon);
        }
        let n = config.num_agents;
        let mut env = Self {
            config,
            pos: vec![[0.0; 2]; n],
            vel: vec![[0.0; 2]; n],
            steps: 0,
            done: false,
            rng: seeded_rng(0),
        };
        env.pos = env.initial_positions();
        if !env.pos.iter().flatten().all(|c| (0.0..=1.0).contains(c)) {
            return Err(CoopNavConfigError::BadStart);
        }
        Ok(env)
    }

    /// The settings.
    pub fn config(&self) -> &CoopNavConfig {
        &self.config
    }

    /// Agent positions.
    pub fn positions(&self) -> &[[f32; 2]] {
        &self.pos
    }

    /// Agent velocities (units per second).
    pub fn velocities(&self) -> &[[f32; 2]] {
        &self.vel
    }

    /// The landmarks (the first `N` corners).
    pub fn landmarks(&self) -> &[[f32; 2]] {
        &CORNERS[..self.config.num_agents]
    }

    /// Steps taken in the current episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The default start: agents packed on a circle around the centre, just out of contact
    /// (see [`CoopNavConfig::start_gap`]).
    pub fn initial_positions(&self) -> Vec<[f32; 2]> {
        let n = self.config.num_agents;
        let chord = 2.0 * AGENT_RADIUS + self.config.start_gap;
        let r = chord / (2.0 * (core::f32::consts::PI / n as f32).sin());
        (0..n)
            .map(|i| {
                let angle = core::f32::consts::TAU * i as f32 / n as f32;
                [0.5 + r * angle.cos(), 0.5 + r * angle.sin()]
            })
            .collect()
    }

    /// Whether every landmark has an agent within [`OCCUPY_RADIUS`].
    pub fn all_occupied(&self) -> bool {
        every_landmark_occupied(&self.pos, self.landmarks())
    }

    /// Checks positions (in the square `[0,1]^2`, borders included) and velocities (finite).
    /// Coincident agents are valid: the border makes them reachable and the contact force
    /// separates them.
    fn check_agents(&self, pos: &[[f32; 2]], vel: &[[f32; 2]]) -> Result<(), InvalidState> {
        let n = self.config.num_agents;
        for got in [pos.len(), vel.len()] {
            if got != n {
                return Err(InvalidState::WrongLength {
                    expected: 2 * n,
                    got: 2 * got,
                });
            }
        }
        for (i, (p, v)) in pos.iter().zip(vel).enumerate() {
            if let Some(k) = p.iter().chain(v).position(|c| !c.is_finite()) {
                return Err(InvalidState::NonFinite { index: 4 * i + k });
            }
            if !(0.0..=1.0).contains(&p[0]) || !(0.0..=1.0).contains(&p[1]) {
                return Err(InvalidState::OutsideField { x: p[0], y: p[1] });
            }
        }
        Ok(())
    }

    /// The scripted policy's actions: agent `i` steers to landmark `target[i]` of the
    /// assignment of least total distance, by proportional-derivative steering
    /// (`4·(landmark − position) − velocity`).
    pub fn scripted_actions(&self) -> Vec<Vec<f32>> {
        let n = self.config.num_agents;
        let mut best: Option<(f32, Vec<usize>)> = None;
        for code in 0..n.pow(n as u32) {
            let perm: Vec<usize> = (0..n).map(|k| code / n.pow(k as u32) % n).collect();
            if !(0..n).all(|v| perm.contains(&v)) {
                continue;
            }
            let cost: f32 = perm
                .iter()
                .enumerate()
                .map(|(i, &l)| {
                    let (a, b) = (self.pos[i], self.landmarks()[l]);
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
                })
                .sum();
            if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                best = Some((cost, perm));
            }
        }
        let target = best.map(|(_, p)| p).unwrap_or_default();
        target
            .iter()
            .enumerate()
            .map(|(i, &l)| {
                let (p, v, g) = (self.pos[i], self.vel[i], self.landmarks()[l]);
                vec![4.0 * (g[0] - p[0]) - v[0], 4.0 * (g[1] - p[1]) - v[1]]
            })
            .collect()
    }

    /// One successful episode of [`CoopNav::scripted_actions`] from the initial state, as the
    /// generator states visited (start first): the Demonstration baseline's trajectory.
    /// `None` if the script does not occupy every landmark within the horizon. Runs on a
    /// copy: `self` is untouched.
    pub fn scripted_demonstration(&self) -> Option<Vec<Vec<f32>>> {
        let mut env = self.clone();
        env.reset(None);
        let mut states = vec![env.generator_state()];
        loop {
            let out = env.step(&env.scripted_actions()).ok()?;
            states.push(env.generator_state());
            if out.terminations.first().copied().unwrap_or(false) {
                return Some(states);
            }
            if out.truncations.first().copied().unwrap_or(true) {
                return None;
            }
        }
    }

    /// Starts a new episode with the given agent positions and velocities; a refused state
    /// (wrong count, non-finite, a position outside `[0,1]^2`) changes nothing.
    pub fn set_agents(&mut self, pos: &[[f32; 2]], vel: &[[f32; 2]]) -> Result<(), InvalidState> {
        self.check_agents(pos, vel)?;
        self.pos.copy_from_slice(pos);
        self.vel.copy_from_slice(vel);
        self.steps = 0;
        self.done = false;
        Ok(())
    }

    fn obs_dim(&self) -> usize {
        4 * self.config.num_agents + 2
    }

    fn write_observation(&self, i: usize, out: &mut Vec<f32>) {
        write_observation_of(i, &self.pos, &self.vel, self.landmarks(), out);
    }

    /// Parses a `state()` vector into positions and velocities, checking that its relative
    /// positions agree with its absolute ones (to 1e-4).
    fn parse_state(&self, state: &[f32]) -> Result<Agents, InvalidState> {
        let n = self.config.num_agents;
        let d = self.obs_dim();
        check_finite(state, n * d)?;
        let vel: Vec<[f32; 2]> = (0..n).map(|i| [state[i * d], state[i * d + 1]]).collect();
        let pos: Vec<[f32; 2]> = (0..n)
            .map(|i| [state[i * d + 2], state[i * d + 3]])
            .collect();
        let mut probe = self.clone();
        probe.pos.copy_from_slice(&pos);
        probe.vel.copy_from_slice(&vel);
        let mut expected = Vec::with_capacity(n * d);
        for i in 0..n {
            probe.write_observation(i, &mut expected);
        }
        if let Some(index) = expected
            .iter()
            .zip(state)
            .position(|(e, s)| (e - s).abs() > 1e-4)
        {
            return Err(InvalidState::Inconsistent { index });
        }
        Ok((pos, vel))
    }
}

impl CoopNav {
    fn parse_generator(&self, slice: &[f32]) -> Result<Agents, InvalidState> {
        check_finite(slice, self.generator_dim())?;
        let pos: Vec<[f32; 2]> = slice.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        let vel = vec![[0.0; 2]; pos.len()];
        Ok((pos, vel))
    }
}

impl StartStates for CoopNav {
    fn state_dim(&self) -> usize {
        self.config.num_agents * self.obs_dim()
    }

    fn state(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.state_dim());
        for i in 0..self.config.num_agents {
            self.write_observation(i, &mut out);
        }
        out
    }

    fn is_valid_state(&self, state: &[f32]) -> bool {
        self.parse_state(state)
            .and_then(|(p, v)| self.check_agents(&p, &v))
            .is_ok()
    }

    fn set_state(&mut self, state: &[f32]) -> Result<(), InvalidState> {
        let (pos, vel) = self.parse_state(state)?;
        self.set_agents(&pos, &vel)
    }

    fn generator_dim(&self) -> usize {
        2 * self.config.num_agents
    }

    /// All agents' positions, `[x0, y0, x1, y1, ...]`.
    fn generator_state(&self) -> Vec<f32> {
        self.pos.iter().flatten().copied().collect()
    }

    fn is_valid_generator_state(&self, slice: &[f32]) -> bool {
        self.parse_generator(slice)
            .and_then(|(p, v)| self.check_agents(&p, &v))
            .is_ok()
    }

    /// Clamps every finite position component into `[0, 1]`: a decoded position just outside
    /// the square becomes the nearest point of the border, where the border would hold an
    /// agent pushed there (README, "Cooperative Navigation as the paper sets it"). A wrong
    /// length or a non-finite component is left for the validity check to refuse.
    fn project_generator_state(&self, slice: &mut [f32]) -> bool {
        if slice.len() != self.generator_dim() || slice.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let mut changed = false;
        for v in slice.iter_mut() {
            let c = v.clamp(0.0, 1.0);
            changed |= c != *v;
            *v = c;
        }
        changed
    }

    /// Positions `[x0, y0, ...]`; velocities start at zero.
    fn set_generator_state(&mut self, slice: &[f32]) -> Result<(), InvalidState> {
        let (pos, vel) = self.parse_generator(slice)?;
        self.set_agents(&pos, &vel)
    }
}

impl ParallelEnv for CoopNav {
    fn num_agents(&self) -> usize {
        self.config.num_agents
    }

    /// Unbounded: positions stay in `[0,1]^2` (relative ones in `[-1,1]^2`), but velocities
    /// are not capped (contact forces can exceed the agents' own).
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(self.obs_dim(), f32::NEG_INFINITY, f32::INFINITY)
    }

    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(2, -1.0, 1.0)
    }

    fn state_space(&self) -> BoxSpace {
        BoxSpace::uniform(self.state_dim(), f32::NEG_INFINITY, f32::INFINITY)
    }

    fn horizon(&self) -> usize {
        self.config.horizon
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<Vec<f32>> {
        if let Some(seed) = seed {
            self.rng = seeded_rng(seed);
        }
        let mut pos = self.initial_positions();
        if self.config.reset_noise > 0.0 {
            for p in &mut pos {
                for c in p.iter_mut() {
                    *c += self.config.reset_noise * uniform_signed(&mut self.rng);
                    // The square holds a noisy start too.
                    *c = c.clamp(0.0, 1.0);
                }
            }
        }
        self.pos = pos;
        self.vel.iter_mut().for_each(|v| *v = [0.0; 2]);
        self.steps = 0;
        self.done = false;
        self.observations()
    }

    fn observations(&self) -> Vec<Vec<f32>> {
        (0..self.config.num_agents)
            .map(|i| {
                let mut o = Vec::with_capacity(self.obs_dim());
                self.write_observation(i, &mut o);
                o
            })
            .collect()
    }

    fn step(&mut self, actions: &[Vec<f32>]) -> Result<ParallelStep, ActionError> {
        let n = self.config.num_agents;
        if actions.len() != n {
            return Err(ActionError::WrongAgentCount {
                expected: n,
                got: actions.len(),
            });
        }
        // Agents' own forces, validated before anything changes.
        let mut force = [[0.0f32; 2]; 4];
        for (f, a) in force.iter_mut().zip(actions) {
            let a = clamp_unit_action::<2>(a)?;
            *f = [SENSITIVITY * a[0], SENSITIVITY * a[1]];
        }
        if self.done {
            return Err(ActionError::EpisodeOver);
        }
        // Contact forces between every pair a < b (MPE apply_environment_force).
        let dist_min = 2.0 * AGENT_RADIUS;
        for a in 0..n {
            for b in a + 1..n {
                let delta = [
                    self.pos[a][0] - self.pos[b][0],
                    self.pos[a][1] - self.pos[b][1],
                ];
                let dist = (delta[0] * delta[0] + delta[1] * delta[1]).sqrt();
                // MPE's direction Δpos/dist is undefined for coincident agents (two agents
                // driven into one corner are clamped onto the same point): push them apart
                // along +x for the first and −x for the second. In the square one of the
                // two can always move, so they separate.
                let (dir, dist) = if dist == 0.0 {
                    ([1.0, 0.0], 0.0)
                } else {
                    ([delta[0] / dist, delta[1] / dist], dist)
                };
                let k = CONTACT_FORCE * penetration(dist, dist_min);
                for c in 0..2 {
                    force[a][c] += k * dir[c];
                    force[b][c] -= k * dir[c];
                }
            }
        }
        // MPE integrate_state: damp, accelerate, move; then the square's border holds the
        // centre and stops the outward velocity (module docs).
        for ((p, v), f) in self.pos.iter_mut().zip(&mut self.vel).zip(&force) {
            for c in 0..2 {
                v[c] = v[c] * (1.0 - DAMPING) + f[c] / MASS * DT;
                p[c] += v[c] * DT;
                if p[c] < 0.0 {
                    p[c] = 0.0;
                    v[c] = v[c].max(0.0);
                } else if p[c] > 1.0 {
                    p[c] = 1.0;
                    v[c] = v[c].min(0.0);
                }
            }
        }
        self.steps += 1;
        let (rewards, terminated) = match self.config.reward {
            CoopNavReward::Sparse => {
                let (reward, terminated) = team_outcome(&self.pos, self.landmarks());
                (vec![reward; n], terminated)
            }
            CoopNavReward::Dense => (dense_rewards(&self.pos, self.landmarks()), false),
        };
        let truncated = !terminated && self.steps >= self.config.horizon;
        self.done = terminated || truncated;
        Ok(ParallelStep {
            observations: self.observations(),
            rewards,
            terminations: vec![terminated; n],
            truncations: vec![truncated; n],
        })
    }
}

/// Reads a flat `[x0, y0, x1, y1, ...]` goal of `n` points.
fn goal_points(goal: &[f32], n: usize) -> Result<Vec<[f32; 2]>, InvalidState> {
    check_finite(goal, 2 * n)?;
    Ok(goal.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
}

/// The goal is the landmark set `[x0, y0, ...]` (landmark `j` at `(x_j, y_j)`); the goal a
/// state achieves is the agents' positions in agent order (so landmark `j` goes where agent
/// `j` is). Rewards follow [`team_outcome`] (or [`dense_rewards`] for the dense variant),
/// observations [`observations_of`].
impl HindsightGoals for CoopNav {
    fn goal_dim(&self) -> usize {
        2 * self.config.num_agents
    }

    fn desired_goal(&self) -> Vec<f32> {
        self.landmarks().iter().flatten().copied().collect()
    }

    /// Errors: [`InvalidState::WrongLength`] for a wrong agent count or observation length,
    /// [`InvalidState::NonFinite`] for a NaN or infinite position or velocity.
    fn achieved_goal(&self, observations: &[Vec<f32>]) -> Result<Vec<f32>, InvalidState> {
        let (pos, _) = self.agents_of(observations)?;
        Ok(pos.iter().flatten().copied().collect())
    }

    /// Errors: as [`HindsightGoals::achieved_goal`], and for a goal of the wrong length or
    /// with a non-finite value.
    fn observations_for_goal(
        &self,
        observations: &[Vec<f32>],
        goal: &[f32],
    ) -> Result<Vec<Vec<f32>>, InvalidState> {
        let (pos, vel) = self.agents_of(observations)?;
        let landmarks = goal_points(goal, self.config.num_agents)?;
        observations_of(&pos, &vel, &landmarks)
    }

    /// Errors: [`InvalidState::WrongLength`] or [`InvalidState::NonFinite`] for either input.
    fn goal_outcome(&self, achieved: &[f32], goal: &[f32]) -> Result<GoalOutcome, InvalidState> {
        let n = self.config.num_agents;
        let pos = goal_points(achieved, n)?;
        let landmarks = goal_points(goal, n)?;
        Ok(match self.config.reward {
            CoopNavReward::Sparse => {
                let (reward, terminated) = team_outcome(&pos, &landmarks);
                GoalOutcome {
                    rewards: vec![reward; n],
                    terminated,
                }
            }
            CoopNavReward::Dense => GoalOutcome {
                rewards: dense_rewards(&pos, &landmarks),
                terminated: false,
            },
        })
    }
}

impl CoopNav {
    /// [`agents_from_observations`] for this env's agent count.
    fn agents_of(&self, observations: &[Vec<f32>]) -> Result<Agents, InvalidState> {
        let n = self.config.num_agents;
        if observations.len() != n {
            return Err(InvalidState::WrongLength {
                expected: n * self.obs_dim(),
                got: observations.iter().map(Vec::len).sum(),
            });
        }
        agents_from_observations(observations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::HindsightGoals;
    use proptest::prelude::*;

    fn env(n: usize) -> CoopNav {
        CoopNav::new(CoopNavConfig {
            num_agents: n,
            ..CoopNavConfig::default()
        })
        .unwrap()
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-6
    }

    #[test]
    fn one_step_of_two_agents_in_contact_matches_the_hand_computed_mpe_step() {
        // Agents 0.1 apart, dist_min 0.15: x = -(0.1 - 0.15)/1e-3 = 50, softplus(50) = 50 (to
        // 2e-22), penetration = 0.05, contact force = 100 · (−1, 0) · 0.05 = (−5, 0) on agent 0
        // and (+5, 0) on agent 1.
        // Agent 0: v = 0.2·0.75 + (−5)·0.1 = −0.35, x = 0.4 − 0.035 = 0.365.
        // Agent 1: force (5, 2.5·0.4 = 1), v = (0.5, 0.1), pos = (0.55, 0.51).
        let mut e = env(2);
        e.set_agents(&[[0.4, 0.5], [0.5, 0.5]], &[[0.2, 0.0], [0.0, 0.0]])
            .unwrap();
        let out = e.step(&[vec![0.0, 0.0], vec![0.0, 0.4]]).unwrap();
        let (p, v) = (e.positions(), e.velocities());
        assert!(close(v[0][0], -0.35) && close(v[0][1], 0.0), "{v:?}");
        assert!(close(p[0][0], 0.365) && close(p[0][1], 0.5), "{p:?}");
        assert!(close(v[1][0], 0.5) && close(v[1][1], 0.1), "{v:?}");
        assert!(close(p[1][0], 0.55) && close(p[1][1], 0.51), "{p:?}");
        // Observation of agent 0: vel, pos, landmarks (0,0),(1,0) relative, agent 1 relative.
        let o = &out.observations[0];
        assert_eq!(o.len(), 10);
        assert!(close(o[4], -0.365) && close(o[6], 1.0 - 0.365) && close(o[8], 0.55 - 0.365));
        assert_eq!(out.rewards, vec![0.0, 0.0]);
    }

    #[test]
    fn agents_out_of_contact_only_feel_damping_and_their_own_force() {
        // 0.2 apart: x = -50, penetration = 1e-3 · ln(1 + e^-50) ≈ 2e-25, no visible force.
        let mut e = env(2);
        e.set_agents(&[[0.3, 0.5], [0.5, 0.5]], &[[0.2, -0.4], [0.0, 0.0]])
            .unwrap();
        e.step(&[vec![-1.0, 0.0], vec![0.0, 0.0]]).unwrap();
        let (p, v) = (e.positions(), e.velocities());
        // v = 0.2·0.75 + (−2.5)·0.1 = −0.1; vy = −0.4·0.75 = −0.3.
        assert!(close(v[0][0], -0.1) && close(v[0][1], -0.3), "{v:?}");
        assert!(close(p[0][0], 0.29) && close(p[0][1], 0.47), "{p:?}");
        assert!(v[1].iter().all(|c| c.abs() < 1e-20), "{v:?}");
        assert_eq!(p[1], [0.5, 0.5]);
        assert!(close(penetration(0.15, 0.15), 1e-3 * 2f32.ln()));
    }

    #[test]
    fn reward_and_termination_only_when_every_landmark_is_occupied() {
        let mut e = env(3);
        // Two of three landmarks occupied: nothing.
        e.set_agents(&[[0.02, 0.02], [0.98, 0.02], [0.5, 0.5]], &[[0.0; 2]; 3])
            .unwrap();
        let out = e.step(&vec![vec![0.0, 0.0]; 3]).unwrap();
        assert_eq!(out.rewards, vec![0.0; 3]);
        assert_eq!(out.terminations, vec![false; 3]);
        // All three: +1 to every agent, terminated, not truncated.
        e.set_agents(&[[0.02, 0.02], [0.98, 0.02], [0.95, 0.97]], &[[0.0; 2]; 3])
            .unwrap();
        let out = e.step(&vec![vec![0.0, 0.0]; 3]).unwrap();
        assert_eq!(out.rewards, vec![1.0; 3]);
        assert_eq!(out.terminations, vec![true; 3]);
        assert_eq!(out.truncations, vec![false; 3]);
        assert_eq!(
            e.step(&vec![vec![0.0, 0.0]; 3]),
            Err(ActionError::EpisodeOver)
        );
    }

    #[test]
    fn scripted_agents_solve_it_for_every_n_within_the_horizon() {
        for n in 2..=4 {
            let mut e = env(n);
            e.reset(Some(1));
            let mut solved = false;
            for _ in 0..e.horizon() {
                let out = e.step(&e.scripted_actions()).unwrap();
                if out.terminations[0] {
                    solved = true;
                    break;
                }
                assert!(!out.truncations[0], "n = {n}");
            }
            assert!(solved, "n = {n}");
            assert!(e.steps() <= 25, "n = {n}: {} steps", e.steps());
            let demo = env(n)
                .scripted_demonstration()
                .expect("the script succeeds");
            assert!(demo.len() <= 26, "n = {n}: {} states", demo.len());
            assert_eq!(demo[0], env(n).generator_state());
            assert!(demo.iter().all(|s| e.is_valid_generator_state(s)));
        }
    }

    /// Whether every agent's centre is in the square and the env's own state is valid.
    fn inside(e: &CoopNav) -> bool {
        e.positions()
            .iter()
            .flatten()
            .all(|c| (0.0..=1.0).contains(c))
            && e.is_valid_state(&e.state())
    }

    #[test]
    fn no_agent_leaves_the_square_under_any_actions() {
        // Exhaustive extremes: every agent pushes with a constant action from
        // {-1, 0, 1}^2 for a whole episode, from the start and from a start on the border,
        // every combination for N = 2, 3 (9^N) and the 9 same-for-all ones plus 2,000
        // mixed ones for N = 4.
        let extremes: Vec<[f32; 2]> = [-1.0f32, 0.0, 1.0]
            .iter()
            .flat_map(|&x| [-1.0f32, 0.0, 1.0].map(|y| [x, y]))
            .collect();
        for n in 2..=4 {
            let combos: Vec<usize> = if n < 4 {
                (0..9usize.pow(n as u32)).collect()
            } else {
                (0..2000usize).map(|k| k * 3 + k / 7).collect()
            };
            let border: Vec<[f32; 2]> =
                [[0.0, 0.5], [1.0, 1.0], [0.5, 0.0], [0.0, 1.0]][..n].to_vec();
            for start in [None, Some(border)] {
                for &code in &combos {
                    let acts: Vec<Vec<f32>> = (0..n)
                        .map(|i| extremes[code / 9usize.pow(i as u32) % 9].to_vec())
                        .collect();
                    let mut e = env(n);
                    match &start {
                        None => {
                            e.reset(Some(0));
                        }
                        Some(pos) => e.set_agents(pos, &vec![[0.0; 2]; n]).unwrap(),
                    }
                    for _ in 0..e.horizon() {
                        let out = e.step(&acts).unwrap();
                        assert!(inside(&e), "n = {n}, actions {acts:?}: {:?}", e.positions());
                        if out.terminations[0] {
                            break;
                        }
                    }
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn random_actions_from_random_states_stay_in_the_square(
            n in 2usize..=4,
            start in proptest::collection::vec((0.0f32..=1.0, 0.0f32..=1.0, -3.0f32..3.0, -3.0f32..3.0), 4),
            actions in proptest::collection::vec(proptest::collection::vec(-1.5f32..1.5, 8), 1..60),
        ) {
            let mut e = env(n);
            let pos: Vec<[f32; 2]> = start[..n].iter().map(|s| [s.0, s.1]).collect();
            let vel: Vec<[f32; 2]> = start[..n].iter().map(|s| [s.2, s.3]).collect();
            prop_assume!(e.set_agents(&pos, &vel).is_ok());
            for a in actions {
                let acts: Vec<Vec<f32>> = a.chunks_exact(2).take(n).map(<[f32]>::to_vec).collect();
                match e.step(&acts) {
                    Ok(_) => {}
                    Err(ActionError::EpisodeOver) => break,
                    Err(err) => return Err(TestCaseError::fail(format!("{err}"))),
                }
                prop_assert!(inside(&e), "{:?}", e.positions());
            }
        }
    }

    #[test]
    fn the_border_holds_the_centre_and_stops_only_the_outward_velocity() {
        // Agent 0 at x = 0.02 moving out at 0.5 per second: v = −0.5·0.75 = −0.375, x would
        // be 0.02 − 0.0375 < 0: x = 0, vx = 0; y moves on (vy = 0.3·0.75 = 0.225,
        // y = 0.5 + 0.0225). Agent 1 pushes up into y = 1 at full force: vy = 2.5·0.1 = 0.25,
        // y = 0.99 + 0.025 > 1: y = 1, vy = 0.
        let mut e = env(2);
        e.set_agents(&[[0.02, 0.5], [0.6, 0.99]], &[[-0.5, 0.3], [0.0, 0.0]])
            .unwrap();
        e.step(&[vec![0.0, 0.0], vec![0.0, 1.0]]).unwrap();
        let (p, v) = (e.positions(), e.velocities());
        assert_eq!((p[0][0], v[0][0]), (0.0, 0.0));
        assert!(
            close(v[0][1], 0.225) && close(p[0][1], 0.5225),
            "{p:?} {v:?}"
        );
        assert_eq!((p[1][1], v[1][1]), (1.0, 0.0));
        assert_eq!((p[1][0], v[1][0]), (0.6, 0.0));
        // Pulling away from the border: the inward velocity is kept.
        e.step(&[vec![1.0, 0.0], vec![0.0, -1.0]]).unwrap();
        let (p, v) = (e.positions(), e.velocities());
        assert!(close(v[0][0], 0.25) && close(p[0][0], 0.025), "{p:?} {v:?}");
        assert!(
            close(v[1][1], -0.25) && close(p[1][1], 0.975),
            "{p:?} {v:?}"
        );
    }

    #[test]
    fn agents_clamped_onto_one_corner_are_pushed_apart() {
        // Both at (0,0): penetration(0, 0.15) = 0.15, force 100 · 0.15 = 15 along +x on agent
        // 0 (v = 1.5, x = 0.15), −x on agent 1 (held by the border at x = 0).
        let mut e = env(2);
        e.set_agents(&[[0.0, 0.0], [0.0, 0.0]], &[[0.0; 2]; 2])
            .unwrap();
        e.step(&[vec![0.0, 0.0], vec![0.0, 0.0]]).unwrap();
        let (p, v) = (e.positions(), e.velocities());
        assert!(close(p[0][0], 0.15) && close(v[0][0], 1.5), "{p:?} {v:?}");
        assert_eq!((p[1], v[1]), ([0.0, 0.0], [0.0, 0.0]));
        assert!(e.state().iter().all(|c| c.is_finite()));
    }

    #[test]
    fn a_state_outside_the_square_is_refused_with_a_typed_error() {
        let mut e = env(2);
        let zero = [[0.0; 2]; 2];
        for (x, y) in [(1.0001f32, 0.5f32), (0.5, -1e-4), (-0.5, 2.0)] {
            assert_eq!(
                e.set_agents(&[[0.3, 0.3], [x, y]], &zero),
                Err(InvalidState::OutsideField { x, y })
            );
            assert_eq!(
                e.set_generator_state(&[x, y, 0.3, 0.3]),
                Err(InvalidState::OutsideField { x, y })
            );
            assert!(!e.is_valid_generator_state(&[0.3, 0.3, x, y]));
        }
        // The border itself is inside.
        assert!(e.is_valid_generator_state(&[0.0, 0.0, 1.0, 1.0]));
        e.set_generator_state(&[0.0, 1.0, 1.0, 0.0]).unwrap();
        assert_eq!(e.positions(), &[[0.0, 1.0], [1.0, 0.0]]);
        // A config whose start circle leaves the square is refused too.
        assert_eq!(
            CoopNav::new(CoopNavConfig {
                num_agents: 4,
                start_gap: 0.6,
                ..CoopNavConfig::default()
            })
            .unwrap_err(),
            CoopNavConfigError::BadStart
        );
    }

    #[test]
    fn generated_positions_outside_are_projected_onto_the_border_and_inside_kept() {
        let e = env(2);
        // Inside (the border included): unchanged, bit for bit.
        let mut inside = [0.0, 1.0, 0.25, 0.75];
        assert!(!e.project_generator_state(&mut inside));
        assert_eq!(inside, [0.0, 1.0, 0.25, 0.75]);
        // Outside: each component clamped, i.e. the nearest point of the square.
        let mut out = [-0.02, 0.5, 1.3, -7.0];
        assert!(e.project_generator_state(&mut out));
        assert_eq!(out, [0.0, 0.5, 1.0, 0.0]);
        assert!(e.is_valid_generator_state(&out));
        // Bad slices are left alone for the validity check to refuse.
        for mut bad in [vec![f32::NAN, 2.0, 0.5, 0.5], vec![2.0, 0.5, 0.5]] {
            let before = bad.clone();
            assert!(!e.project_generator_state(&mut bad));
            assert_eq!(bad.len(), before.len());
            assert!(
                bad.iter()
                    .zip(&before)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
            assert!(!e.is_valid_generator_state(&bad));
        }
    }

    #[test]
    fn dense_reward_is_minus_the_cover_distance_minus_contacts() {
        // Landmarks (0,0), (1,0), (1,1); agents at (0, 0.3), (0.9, 0), (0.95, 0.05); agents
        // 1 and 2 are 0.0707 apart (< 0.15: in contact). Nearest agent: (0,0) ← agent 0 at
        // 0.3; (1,0) ← agent 2 at √0.005; (1,1) ← agent 2 at √(0.05² + 0.95²).
        let pos = [[0.0, 0.3], [0.9, 0.0], [0.95, 0.05]];
        let cover = 0.3 + 0.005f32.sqrt() + 0.905f32.sqrt();
        let r = dense_rewards(&pos, &CORNERS[..3]);
        assert!(close(r[0], -cover), "{r:?}");
        assert!(
            close(r[1], -cover - 1.0) && close(r[2], -cover - 1.0),
            "{r:?}"
        );
        // In the env: the same numbers every step, no termination even when all are occupied.
        let mut e = CoopNav::new(CoopNavConfig {
            reward: CoopNavReward::Dense,
            ..CoopNavConfig::default()
        })
        .unwrap();
        e.set_agents(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]], &[[0.0; 2]; 3])
            .unwrap();
        let out = e.step(&vec![vec![0.0, 0.0]; 3]).unwrap();
        assert_eq!(out.rewards, vec![0.0; 3]);
        assert_eq!(out.terminations, vec![false; 3]);
        let g = e.generator_state();
        let outcome = e.goal_outcome(&g, &e.desired_goal()).unwrap();
        assert_eq!((outcome.rewards, outcome.terminated), (vec![0.0; 3], false));
        for t in 2..=50 {
            let out = e.step(&vec![vec![0.0, 0.0]; 3]).unwrap();
            assert_eq!(out.truncations[0], t == 50);
        }
    }

    #[test]
    fn time_limit_truncates_at_50_steps() {
        let mut e = env(4);
        e.reset(None);
        for t in 1..=50 {
            let out = e.step(&vec![vec![0.0, 0.0]; 4]).unwrap();
            assert_eq!(out.truncations, vec![t == 50; 4]);
            assert_eq!(out.terminations, vec![false; 4]);
        }
    }

    #[test]
    fn start_is_packed_around_the_centre_and_stays_at_rest_under_zero_actions() {
        for n in 2..=4 {
            let mut e = env(n);
            e.reset(Some(0));
            let start = e.positions().to_vec();
            for (a, p) in start.iter().enumerate() {
                assert!(((p[0] - 0.5).powi(2) + (p[1] - 0.5).powi(2)).sqrt() < 0.12);
                for q in &start[a + 1..] {
                    let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                    assert!(d >= 2.0 * AGENT_RADIUS + 0.0099, "n = {n}: {d}");
                }
            }
            for _ in 0..50 {
                e.step(&vec![vec![0.0, 0.0]; n]).unwrap();
            }
            for (p, q) in e.positions().iter().zip(&start) {
                assert!(
                    (p[0] - q[0]).abs() < 1e-3 && (p[1] - q[1]).abs() < 1e-3,
                    "n = {n}"
                );
            }
        }
    }

    #[test]
    fn agents_jittered_at_the_centre_explode_onto_the_landmarks() {
        // Why the start is packed instead: overlapping agents at the centre (0.01 jitter on the
        // diagonals) are thrown onto the corners by MPE contact alone, solving the task.
        let mut e = env(4);
        let d = 0.01 / 2f32.sqrt();
        let pos = [
            [0.5 - d, 0.5 - d],
            [0.5 + d, 0.5 - d],
            [0.5 + d, 0.5 + d],
            [0.5 - d, 0.5 + d],
        ];
        e.set_agents(&pos, &[[0.0; 2]; 4]).unwrap();
        let mut terminated = false;
        for _ in 0..50 {
            let out = e.step(&vec![vec![0.0, 0.0]; 4]).unwrap();
            assert!(e.state().iter().all(|v| v.is_finite()));
            if out.terminations[0] {
                terminated = true;
                break;
            }
        }
        assert!(terminated);
    }

    #[test]
    fn set_state_round_trips_and_refused_states_change_nothing() {
        let mut e = env(3);
        e.reset(Some(3));
        for _ in 0..3 {
            e.step(&[vec![0.3, -0.2], vec![-1.0, 0.5], vec![0.0, 1.0]])
                .unwrap();
        }
        let s = e.state();
        assert_eq!(s.len(), e.state_dim());
        assert_eq!(s.len(), 3 * 14);
        let mut other = env(3);
        other.set_state(&s).unwrap();
        assert_eq!(other.state(), s);
        assert_eq!(other.steps(), 0);
        // Generator slice round trip (velocities reset to zero).
        let g = e.generator_state();
        assert_eq!(g.len(), 6);
        assert!(other.is_valid_generator_state(&g));
        other.set_generator_state(&g).unwrap();
        assert_eq!(other.generator_state(), g);
        assert!(other.velocities().iter().all(|v| *v == [0.0, 0.0]));
        let before = other.state();
        let mut inconsistent = s.clone();
        inconsistent[5] += 0.5; // a relative landmark position
        let mut outside = s.clone();
        outside[2] = 1.5;
        // Coincident agents are a state (the border makes them reachable).
        let mut coincident = g.clone();
        coincident[2] = g[0];
        coincident[3] = g[1];
        assert!(other.is_valid_generator_state(&coincident));
        let mut nan = s.clone();
        nan[0] = f32::NAN;
        for (bad, generator) in [
            (inconsistent, false),
            (nan, false),
            (s[..10].to_vec(), false),
            (vec![0.5, 2.2, 0.1, 0.1, 0.9, 0.9], true),
            (vec![-1.5, 0.5, 0.1, 0.1, 0.9, 0.9], true),
            (vec![0.5, 1.001, 0.1, 0.1, 0.9, 0.9], true),
            (vec![0.5, 0.5, -0.001, 0.1, 0.9, 0.9], true),
        ] {
            if generator {
                assert!(!other.is_valid_generator_state(&bad), "{bad:?}");
                assert!(other.set_generator_state(&bad).is_err(), "{bad:?}");
            } else {
                assert!(!other.is_valid_state(&bad), "{bad:?}");
                assert!(other.set_state(&bad).is_err(), "{bad:?}");
            }
            assert_eq!(other.state(), before, "refused {bad:?} changed the env");
        }
        assert!(matches!(
            other.set_state(&outside),
            Err(InvalidState::Inconsistent { .. }) | Err(InvalidState::OutsideField { .. })
        ));
    }

    #[test]
    fn bad_configs_and_actions_are_typed_errors() {
        for n in [0, 1, 5] {
            assert_eq!(
                CoopNav::new(CoopNavConfig {
                    num_agents: n,
                    ..CoopNavConfig::default()
                })
                .unwrap_err(),
                CoopNavConfigError::AgentCount(n)
            );
        }
        let mut e = env(2);
        e.reset(None);
        let before = e.state();
        assert!(matches!(
            e.step(&[vec![0.0, 0.0]]),
            Err(ActionError::WrongAgentCount { .. })
        ));
        assert!(matches!(
            e.step(&[vec![0.0, 0.0], vec![0.0, f32::INFINITY]]),
            Err(ActionError::NonFinite { index: 1 })
        ));
        assert_eq!(e.state(), before);
    }

    #[test]
    fn observations_of_a_state_match_the_envs_own_for_its_landmarks() {
        let mut rng = seeded_rng(5);
        for n in 2..=4 {
            let mut e = env(n);
            e.reset(Some(1));
            for _ in 0..20 {
                let acts: Vec<Vec<f32>> = (0..n)
                    .map(|_| vec![uniform_signed(&mut rng), uniform_signed(&mut rng)])
                    .collect();
                let out = e.step(&acts).unwrap();
                let bits = |o: &[Vec<f32>]| -> Vec<u32> {
                    o.iter().flatten().map(|v| v.to_bits()).collect()
                };
                let own = observations_of(e.positions(), e.velocities(), e.landmarks()).unwrap();
                assert_eq!(bits(&own), bits(&out.observations), "n = {n}");
                let (pos, vel) = agents_from_observations(&out.observations).unwrap();
                assert_eq!((&pos[..], &vel[..]), (e.positions(), e.velocities()));
                assert_eq!(
                    e.achieved_goal(&out.observations).unwrap(),
                    e.generator_state()
                );
                let same = e
                    .observations_for_goal(&out.observations, &e.desired_goal())
                    .unwrap();
                assert_eq!(bits(&same), bits(&out.observations), "n = {n}");
            }
        }
        // Other landmarks: only the relative landmark block changes, by the landmark shift.
        let e = env(2);
        let obs = e.observations();
        let moved = e
            .observations_for_goal(&obs, &[0.5, 0.0, 0.25, 1.0])
            .unwrap();
        let p = e.positions()[1];
        assert_eq!(moved[1][..4], obs[1][..4]);
        assert_eq!(moved[1][4..8], [0.5 - p[0], -p[1], 0.25 - p[0], 1.0 - p[1]]);
        assert_eq!(moved[1][8..], obs[1][8..]);
    }

    #[test]
    fn team_outcome_is_the_rule_step_rewards_by_for_any_landmarks() {
        let mut e = env(3);
        e.reset(Some(0));
        loop {
            let out = e.step(&e.scripted_actions()).unwrap();
            let (reward, terminated) = team_outcome(e.positions(), e.landmarks());
            assert_eq!(
                (vec![reward; 3], vec![terminated; 3]),
                (out.rewards, out.terminations)
            );
            let achieved = e.generator_state();
            let outcome = e.goal_outcome(&achieved, &e.desired_goal()).unwrap();
            assert_eq!(
                (outcome.rewards[0], outcome.terminated),
                (reward, terminated)
            );
            if terminated || out.truncations[0] {
                assert!(terminated, "the script solves N = 3");
                break;
            }
        }
        // Any state achieves its own positions as a goal; just inside the radius 0.1 counts,
        // just outside does not.
        let pos = [[0.3, 0.3], [0.6, 0.2], [0.4, 0.9]];
        assert_eq!(team_outcome(&pos, &pos), (1.0, true));
        let near = [[0.3, 0.399], [0.6, 0.2], [0.4, 0.9]];
        assert_eq!(team_outcome(&pos, &near), (1.0, true));
        let far = [[0.3, 0.401], [0.6, 0.2], [0.4, 0.9]];
        assert_eq!(team_outcome(&pos, &far), (0.0, false));
        // One agent may hold two landmarks that lie within the radius of it.
        let two = [[0.3, 0.3], [0.3, 0.35], [0.4, 0.9]];
        assert!(every_landmark_occupied(&pos, &two));
    }

    #[test]
    fn goal_functions_refuse_bad_lengths_and_values_with_typed_errors() {
        let e = env(2);
        let obs = e.observations();
        let goal = e.desired_goal();
        assert_eq!(
            observations_of(&[[0.0; 2]; 2], &[[0.0; 2]; 3], &CORNERS),
            Err(InvalidState::WrongLength {
                expected: 4,
                got: 6
            })
        );
        assert_eq!(
            e.achieved_goal(&obs[..1]),
            Err(InvalidState::WrongLength {
                expected: 20,
                got: 10
            })
        );
        let mut short = obs.clone();
        short[1].pop();
        assert_eq!(
            e.achieved_goal(&short),
            Err(InvalidState::WrongLength {
                expected: 10,
                got: 9
            })
        );
        let mut nan = obs.clone();
        nan[1][3] = f32::NAN;
        assert_eq!(
            e.observations_for_goal(&nan, &goal),
            Err(InvalidState::NonFinite { index: 13 })
        );
        assert!(matches!(
            e.observations_for_goal(&obs, &goal[..3]),
            Err(InvalidState::WrongLength { .. })
        ));
        assert!(matches!(
            e.goal_outcome(&goal, &[0.0, f32::INFINITY, 1.0, 0.0]),
            Err(InvalidState::NonFinite { index: 1 })
        ));
        assert!(e.goal_outcome(&goal[..2], &goal).is_err());
    }

    #[test]
    fn same_seed_gives_bit_identical_trajectories_and_seeds_matter() {
        let run = |seed: u64| {
            let mut e = CoopNav::new(CoopNavConfig {
                num_agents: 4,
                reset_noise: 0.02,
                ..CoopNavConfig::default()
            })
            .unwrap();
            let mut rng = seeded_rng(11);
            let mut bits = Vec::new();
            for _ in 0..2 {
                e.reset(Some(seed));
                for _ in 0..50 {
                    let acts: Vec<Vec<f32>> = (0..4)
                        .map(|_| vec![uniform_signed(&mut rng), uniform_signed(&mut rng)])
                        .collect();
                    let out = e.step(&acts).unwrap();
                    bits.extend(out.observations.iter().flatten().map(|v| v.to_bits()));
                    if out.truncations[0] || out.terminations[0] {
                        break;
                    }
                }
            }
            bits
        };
        assert_eq!(run(2), run(2));
        assert_ne!(run(2), run(3));
    }
}
