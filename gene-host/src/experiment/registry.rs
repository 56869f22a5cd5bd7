//! The environment registry: one [`EnvEntry`] per environment says everything the runner, the
//! CLI, the sweep and the figures need to know of it: its name, GENE's `T`, the default
//! budget, the base learner, how to build the env and its learner for a run, what RCG walks
//! back from, its scripted demonstration, its scene for rendering and where the positions lie
//! in a generator state. The three environments of the paper are built in ([`BUILTIN`]);
//! [`register`] adds another at run time (see the module docs of [`crate::experiment`]).

use std::sync::RwLock;

use rand_pcg::Pcg64;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::rollout::{EnvCopy, MakeEnv};
use super::{RunError, RunSpec};
use crate::env::coop_nav::{CoopNav, CoopNavConfig};
use crate::env::goal_conditioned::GoalConditioned;
use crate::env::maze::Maze;
use crate::env::maze_ant::{GeneratorSlice, MazeAnt, MazeAntConfig};
use crate::env::render::Scene;
use crate::env::{MeasuredEnv, MovableGoal, ParallelEnv, StartStates};
use crate::rl::her::Her;
use crate::rl::maddpg::{Maddpg, MaddpgConfig};
use crate::rl::ppo::{Ppo, PpoConfig};
use crate::rl::rnd::{Rnd, RndConfig};
use crate::rl::trpo::{Trpo, TrpoConfig};
use crate::rl::{Agent, MultiAgent};
use crate::starts::{EnvWalk, ParallelEnvWalk, Rcg, RcgConfig};

use super::MethodKind;

/// What a run trains: an environment and its base learner, one agent or many.
pub enum Learner {
    /// A single-agent env ([`Env`](crate::env::Env), with its episode metrics) and its learner.
    Single {
        /// The environment.
        env: Box<dyn MeasuredEnv>,
        /// The learner.
        agent: Box<dyn Agent>,
        /// Makes fresh copies of `env` (same settings, same view) for waves of episodes on
        /// threads ([`crate::experiment::rollout`]); `None` when the env has none.
        copies: Option<Box<MakeEnv<'static>>>,
    },
    /// A multi-agent env ([`ParallelEnv`]) and its learner.
    Multi {
        /// The environment.
        env: Box<dyn ParallelEnv>,
        /// The learner.
        agent: Box<dyn MultiAgent>,
    },
}

impl Learner {
    /// Components of the env's generator slice.
    pub fn generator_dim(&self) -> usize {
        match self {
            Learner::Single { env, .. } => env.generator_dim(),
            Learner::Multi { env, .. } => env.generator_dim(),
        }
    }
}

/// An env's validity check of generator states.
pub type ValidityFn = Box<dyn FnMut(&[f32]) -> bool + Send>;
/// An env's projection of a generated state onto its valid set
/// ([`StartStates::project_generator_state`]): in place, `true` when it changed the state.
pub type ProjectionFn = Box<dyn FnMut(&mut [f32]) -> bool + Send>;
/// A scripted successful trajectory of generator states, made on demand.
pub type DemonstrationFn = Box<dyn FnOnce() -> Option<Vec<Vec<f32>>>>;
/// RCG for a config, from the env's goal and a walker copy of the env, made on demand.
pub type RcgFn = Box<dyn FnOnce(RcgConfig) -> Result<Rcg, RunError>>;

/// Everything [`EnvEntry::build`] makes for one run: the learner and the pieces start-state
/// methods may ask for (made only when a method asks).
pub struct Task {
    /// The env and its learner.
    pub learner: Learner,
    /// The env's own validity check of a generator state (on a second copy of the env).
    pub valid: ValidityFn,
    /// The env's projection of generated states, when it has one (Cooperative Navigation).
    pub project: Option<ProjectionFn>,
    /// A scripted successful trajectory from the initial state, when the env has one.
    pub demonstration: DemonstrationFn,
    /// RCG walking back from the env's goal.
    pub rcg: RcgFn,
}

/// What an environment offers beyond states, for the methods that need more.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Supports {
    /// A "high-dim" build whose generator slice is the full state (`gene-high-dim`).
    pub full_state_generator: bool,
    /// A movable single goal behind a goal-conditioned view (`goal-gan`).
    pub movable_goal: bool,
    /// A scripted demonstration within the horizon (`demonstration`).
    pub demonstration: bool,
    /// Landmark relabelling of the learner's replay (`her`).
    pub relabelling: bool,
}

/// Agent counts a multi-agent environment takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AgentCounts {
    /// When none is given.
    pub default: usize,
    /// Fewest.
    pub min: usize,
    /// Most.
    pub max: usize,
}

/// One environment of the registry.
pub struct EnvEntry {
    /// The CLI, record and directory name (`maze`, `maze-ant`, `coop-nav`).
    pub name: &'static str,
    /// The name in figures (`Maze`); multi-agent envs get ` N = {agents}` appended.
    pub label: &'static str,
    /// The base learner (paper Table 3), for help texts.
    pub learner: &'static str,
    /// GENE's refit period `T`, in episodes (paper Table 3).
    pub period: usize,
    /// Training episodes per run unless a run says otherwise.
    pub default_budget: usize,
    /// `None` for a single-agent env; the agent counts of a multi-agent one.
    pub agents: Option<AgentCounts>,
    /// What the env offers the methods that need more than states.
    pub supports: Supports,
    /// Builds the env (reset with the run's seed), its learner (drawing from `rng`, the run's
    /// stream) and the pieces start-state methods may ask for.
    pub build: fn(&RunSpec, &mut Pcg64) -> Result<Task, RunError>,
    /// The env's top view for figures (walls, start, goal, agents).
    pub scene: fn(EnvKind) -> Result<Box<dyn Scene>, RunError>,
    /// Where the bodies of a generator state lie in the `[0,1]^2` field, for figures.
    pub positions: fn(&[f32]) -> Vec<[f32; 2]>,
}

impl std::fmt::Debug for EnvEntry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvEntry")
            .field("name", &self.name)
            .finish()
    }
}

/// The paper's three environments.
pub static BUILTIN: [&EnvEntry; 3] = [&MAZE, &MAZE_ANT, &COOP_NAV];

/// Entries added with [`register`].
static REGISTERED: RwLock<Vec<&'static EnvEntry>> = RwLock::new(Vec::new());

/// Errors of the registry and of naming an environment.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum RegistryError {
    /// No environment has this name.
    #[error("unknown environment `{name}` (known: {known})")]
    Unknown {
        /// The name asked for.
        name: String,
        /// The registered names, comma-separated.
        known: String,
    },
    /// An environment of this name is already registered.
    #[error("an environment named `{0}` is already registered")]
    Taken(&'static str),
    /// The agent count does not suit the environment.
    #[error("{env}: {why}")]
    Agents {
        /// The environment.
        env: &'static str,
        /// What is wrong.
        why: String,
    },
}

/// Adds `entry` to the registry (for the process's lifetime). Refused when the name is taken.
pub fn register(entry: &'static EnvEntry) -> Result<(), RegistryError> {
    let mut extra = REGISTERED.write().unwrap_or_else(|p| p.into_inner());
    if lookup_in(&extra, entry.name).is_some() {
        return Err(RegistryError::Taken(entry.name));
    }
    extra.push(entry);
    Ok(())
}

fn lookup_in(extra: &[&'static EnvEntry], name: &str) -> Option<&'static EnvEntry> {
    BUILTIN
        .iter()
        .chain(extra)
        .find(|e| e.name == name)
        .copied()
}

/// Every environment: the built-in ones, then the registered ones in order.
pub fn entries() -> Vec<&'static EnvEntry> {
    let extra = REGISTERED.read().unwrap_or_else(|p| p.into_inner());
    BUILTIN.iter().chain(extra.iter()).copied().collect()
}

/// The environment named `name`.
pub fn lookup(name: &str) -> Result<&'static EnvEntry, RegistryError> {
    let extra = REGISTERED.read().unwrap_or_else(|p| p.into_inner());
    lookup_in(&extra, name).ok_or_else(|| RegistryError::Unknown {
        name: name.to_string(),
        known: names(),
    })
}

/// The registered names, comma-separated.
fn names() -> String {
    let extra = REGISTERED.read().unwrap_or_else(|p| p.into_inner());
    let names: Vec<&str> = BUILTIN.iter().chain(extra.iter()).map(|e| e.name).collect();
    names.join(", ")
}

/// An environment of the registry with its agent count: what a run is trained on.
/// Serialised as `{"name": "maze"}` or `{"name": "coop-nav", "agents": 2}`.
#[derive(Clone, Copy)]
pub struct EnvKind {
    entry: &'static EnvEntry,
    agents: Option<usize>,
}

impl EnvKind {
    /// The environment `name`; `agents` only for a multi-agent one (its default when `None`).
    pub fn new(name: &str, agents: Option<usize>) -> Result<Self, RegistryError> {
        let entry = lookup(name)?;
        let agents = match (entry.agents, agents) {
            (None, None) => None,
            (None, Some(_)) => {
                return Err(RegistryError::Agents {
                    env: entry.name,
                    why: "a single-agent environment takes no agent count".into(),
                });
            }
            (Some(c), n) => {
                let n = n.unwrap_or(c.default);
                if !(c.min..=c.max).contains(&n) {
                    return Err(RegistryError::Agents {
                        env: entry.name,
                        why: format!("{n} agents; it takes {}..={}", c.min, c.max),
                    });
                }
                Some(n)
            }
        };
        Ok(Self { entry, agents })
    }

    /// The environment of `entry` (its default agent count, if it has agents).
    pub fn of(entry: &'static EnvEntry) -> Self {
        Self {
            entry,
            agents: entry.agents.map(|c| c.default),
        }
    }

    /// Maze, with PPO.
    pub fn maze() -> Self {
        Self::of(&MAZE)
    }

    /// Maze Ant, with TRPO.
    pub fn maze_ant() -> Self {
        Self::of(&MAZE_ANT)
    }

    /// Cooperative Navigation with `agents` agents, with MADDPG (a count outside 2..=4 is
    /// refused when the run is built).
    pub fn coop_nav(agents: usize) -> Self {
        Self {
            entry: &COOP_NAV,
            agents: Some(agents),
        }
    }

    /// Its registry entry.
    pub fn entry(&self) -> &'static EnvEntry {
        self.entry
    }

    /// The CLI name (`maze`, `maze-ant`, `coop-nav`).
    pub fn name(&self) -> &'static str {
        self.entry.name
    }

    /// Agents, for a multi-agent environment.
    pub fn agents(&self) -> Option<usize> {
        self.agents
    }

    /// GENE's `T` for this environment (paper Table 3).
    pub fn period(&self) -> usize {
        self.entry.period
    }

    /// The name in file and directory names: `maze`, `coop-nav-3`.
    pub fn file_name(&self) -> String {
        match self.agents {
            Some(n) => format!("{}-{n}", self.entry.name),
            None => self.entry.name.to_string(),
        }
    }

    /// The name in figures: `Maze`, `Coop. Nav. N = 3`.
    pub fn label(&self) -> String {
        match self.agents {
            Some(n) => format!("{} N = {n}", self.entry.label),
            None => self.entry.label.to_string(),
        }
    }
}

impl PartialEq for EnvKind {
    fn eq(&self, other: &Self) -> bool {
        self.entry.name == other.entry.name && self.agents == other.agents
    }
}

impl Eq for EnvKind {}

impl std::fmt::Debug for EnvKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.file_name())
    }
}

/// The serialised form of [`EnvKind`].
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct EnvName {
    name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    agents: Option<usize>,
}

impl Serialize for EnvKind {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        EnvName {
            name: self.entry.name.to_string(),
            agents: self.agents,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for EnvKind {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let n = EnvName::deserialize(d)?;
        EnvKind::new(&n.name, n.agents).map_err(serde::de::Error::custom)
    }
}

/// An env's construction error as a run error.
fn env_error(e: impl std::fmt::Display) -> RunError {
    RunError::Env(e.to_string())
}

/// Goal GAN's learner sees the goal and its method sets it; the others see the env itself.
fn goal_view<E: MeasuredEnv + MovableGoal + Send + 'static>(env: E, goal_gan: bool) -> EnvCopy {
    if goal_gan {
        Box::new(GoalConditioned::new(env))
    } else {
        Box::new(env)
    }
}

/// The single-agent learner `base`, with RND's intrinsic reward when the run asks for it
/// (drawing RND's networks from `rng` right after the learner's).
fn with_bonus(
    base: Box<dyn Agent>,
    obs_dim: usize,
    spec: &RunSpec,
    rng: &mut Pcg64,
) -> Result<Box<dyn Agent>, RunError> {
    Ok(if spec.method == MethodKind::Rnd {
        Box::new(Rnd::new(base, obs_dim, RndConfig::default(), rng)?)
    } else {
        base
    })
}

/// The env's own check of generator states, on a second copy of it.
fn checker(copy: impl StartStates + Send + 'static) -> ValidityFn {
    Box::new(move |s| copy.is_valid_generator_state(s))
}

/// The first two components: the agent's or torso's `(x, y)`.
fn leading_position(state: &[f32]) -> Vec<[f32; 2]> {
    match state {
        [x, y, ..] => vec![[*x, *y]],
        _ => Vec::new(),
    }
}

/// A base learner for observations and actions of the given sizes, drawing from `rng`.
type MakeLearner = fn(usize, usize, &mut Pcg64) -> Result<Box<dyn Agent>, RunError>;

/// A single-agent task: `env` (behind Goal GAN's goal view when the run asks for it) reset
/// with the run's seed, its learner (with RND's bonus when asked), `copy` for the validity
/// check, RCG walking back from `goal` on a walker copy made by `walker`, and `make` for the
/// env copies of vectorised rollouts (each behind the same view).
#[allow(clippy::too_many_arguments)]
fn single_agent_task<E: MeasuredEnv + MovableGoal + StartStates + Send + 'static>(
    env: E,
    copy: E,
    learner: MakeLearner,
    spec: &RunSpec,
    rng: &mut Pcg64,
    demonstration: DemonstrationFn,
    walker: fn() -> Result<E, RunError>,
    make: impl Fn() -> Result<E, RunError> + Sync + 'static,
) -> Result<Task, RunError> {
    let goal_gan = spec.method == MethodKind::GoalGan;
    let mut env: Box<dyn MeasuredEnv> = goal_view(env, goal_gan);
    env.reset(Some(spec.seed));
    let (obs, act) = (env.observation_space().dim(), env.action_space().dim());
    let base = learner(obs, act, rng)?;
    Ok(Task {
        learner: Learner::Single {
            agent: with_bonus(base, obs, spec, rng)?,
            env,
            copies: Some(Box::new(move || Ok(goal_view(make()?, goal_gan)))),
        },
        valid: checker(copy),
        project: None,
        demonstration,
        rcg: Box::new(move |config| {
            let walker = walker()?;
            let goal = walker.goal();
            Ok(Rcg::new(&goal, EnvWalk::new(Box::new(walker)), config)?)
        }),
    })
}

/// Maze (paper Fig. 3a) with PPO, `T = 200`, 4,000 episodes.
pub static MAZE: EnvEntry = EnvEntry {
    name: "maze",
    label: "Maze",
    learner: "PPO",
    period: 200,
    default_budget: 4000,
    agents: None,
    supports: Supports {
        full_state_generator: false,
        movable_goal: true,
        demonstration: true,
        relabelling: false,
    },
    build: |spec, rng| {
        single_agent_task(
            Maze::default(),
            Maze::default(),
            |obs, act, rng| Ok(Box::new(Ppo::new(obs, act, PpoConfig::default(), rng)?)),
            spec,
            rng,
            Box::new(|| Maze::default().scripted_demonstration()),
            || Ok(Maze::default()),
            || Ok(Maze::default()),
        )
    },
    scene: |_| Ok(Box::new(Maze::default())),
    positions: leading_position,
};

/// Maze Ant with TRPO, `T = 100`, 1,000 episodes; the generator sees the torso position, or
/// the full state for `gene-high-dim`.
pub static MAZE_ANT: EnvEntry = EnvEntry {
    name: "maze-ant",
    label: "Maze Ant",
    learner: "TRPO",
    period: 100,
    default_budget: 1000,
    agents: None,
    supports: Supports {
        full_state_generator: true,
        movable_goal: true,
        demonstration: true,
        relabelling: false,
    },
    build: |spec, rng| {
        let config = MazeAntConfig {
            generator: if spec.method == MethodKind::GeneHighDim {
                GeneratorSlice::Full
            } else {
                GeneratorSlice::Position
            },
            ..Default::default()
        };
        let demo = MazeAnt::new(config.clone()).map_err(env_error)?;
        let copies = config.clone();
        single_agent_task(
            MazeAnt::new(config.clone()).map_err(env_error)?,
            MazeAnt::new(config).map_err(env_error)?,
            |obs, act, rng| Ok(Box::new(Trpo::new(obs, act, TrpoConfig::default(), rng)?)),
            spec,
            rng,
            // The scripted gait along the U (`maze_ant::ScriptedGait`).
            Box::new(move || demo.scripted_demonstration()),
            // RCG walks the torso position (the default slice).
            || MazeAnt::new(Default::default()).map_err(env_error),
            move || MazeAnt::new(copies.clone()).map_err(env_error),
        )
    },
    scene: |_| Ok(Box::new(MazeAnt::default())),
    positions: leading_position,
};

/// Cooperative Navigation in the bounded square with MADDPG (Table 3 settings, DDPG's
/// Ornstein-Uhlenbeck exploration), `T = 400`, 2..=4 agents (default 2). Budget 3,000
/// episodes: MADDPG's warm-up takes the first 1,024 (51,200 transitions), the remaining
/// ~1,976 give as many updates, about twice what MADDPG needed to reach the scripted
/// controller's return on the dense-reward variant (README, "Cooperative Navigation as the
/// paper sets it").
pub static COOP_NAV: EnvEntry = EnvEntry {
    name: "coop-nav",
    label: "Coop. Nav.",
    learner: "MADDPG",
    period: 400,
    default_budget: 3000,
    agents: Some(AgentCounts {
        default: 2,
        min: 2,
        max: 4,
    }),
    supports: Supports {
        full_state_generator: false,
        movable_goal: false,
        demonstration: true,
        relabelling: true,
    },
    build: |spec, rng| {
        let config = coop_nav_config(spec.env);
        let mut env = CoopNav::new(config.clone()).map_err(env_error)?;
        let copy = CoopNav::new(config).map_err(env_error)?;
        env.reset(Some(spec.seed));
        let maddpg = MaddpgConfig {
            num_agents: env.num_agents(),
            obs_dim: env.observation_space().dim(),
            action_dim: env.action_space().dim(),
            ..Default::default()
        };
        let agent = Maddpg::new(maddpg, rng)?;
        let agent: Box<dyn MultiAgent> = if spec.method == MethodKind::Her {
            Box::new(Her::new(agent, env.clone()))
        } else {
            Box::new(agent)
        };
        let (demo_env, rcg_env, projector) = (env.clone(), env.clone(), env.clone());
        Ok(Task {
            learner: Learner::Multi {
                env: Box::new(env),
                agent,
            },
            valid: checker(copy),
            project: Some(Box::new(move |s| projector.project_generator_state(s))),
            demonstration: Box::new(move || demo_env.scripted_demonstration()),
            rcg: Box::new(move |config| {
                // RCG's goal: every agent on its landmark.
                let goal: Vec<f32> = rcg_env.landmarks().iter().flatten().copied().collect();
                let walker = CoopNav::new(rcg_env.config().clone()).map_err(env_error)?;
                Ok(Rcg::new(
                    &goal,
                    ParallelEnvWalk::new(Box::new(walker)),
                    config,
                )?)
            }),
        })
    },
    scene: |kind| {
        let nav = CoopNav::new(coop_nav_config(kind)).map_err(env_error)?;
        Ok(Box::new(nav))
    },
    positions: |state| state.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
};

fn coop_nav_config(kind: EnvKind) -> CoopNavConfig {
    CoopNavConfig {
        num_agents: kind.agents().unwrap_or(2),
        ..Default::default()
    }
}
