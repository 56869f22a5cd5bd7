//! The start-state methods the runner builds: one [`MethodKind`] each, and one entry in
//! [`MethodKind::entry`] saying its name, whether it takes `p`, its default `k`, what it
//! needs of an environment and how to build it from a run's spec.

use serde::{Deserialize, Serialize};

use super::registry::{
    DemonstrationFn, EnvKind, ProjectionFn, RcgFn, Supports, ValidityFn, entries,
};
use super::{RunError, RunSpec};
use crate::starts::{
    Demonstration, Gene, GeneConfig, GoExplore, GoExploreConfig, GoalGan, GoalGanConfig, History,
    InitialOnly, RcgConfig, SkewFit, SkewFitConfig, StartStrategy, Uniform,
};

/// Start-state methods the runner builds (also the CLI's `--method` values, by
/// [`MethodKind::name`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum MethodKind {
    /// GENE, `f = |f0 − f1|`.
    Gene,
    /// GENE_e, `f = f0`.
    GeneE,
    /// "GENE w/ high-dim" (Maze Ant): GENE on the full 29-component state, `k = 5` by
    /// default.
    GeneHighDim,
    /// The base learner alone.
    None,
    /// Uniform valid states of the generator slice's unit box.
    Uniform,
    /// Uniform from the agent's past states.
    History,
    /// Uniform from one successful scripted trajectory (saved with the run).
    Demonstration,
    /// Reverse Curriculum Generation: random walks back from the goal, starts kept by their
    /// success rate (its probing rollouts are training episodes).
    Rcg,
    /// Random Network Distillation: an intrinsic reward for the learner, starts unchanged
    /// (single-agent tasks).
    Rnd,
    /// Hindsight Experience Replay, "final" strategy: MADDPG's replay also gets each episode
    /// relabelled with its final positions as the landmarks (Cooperative Navigation).
    Her,
    /// Goal GAN: a goal-conditioned learner trained on goals of intermediate difficulty from
    /// an LSGAN, evaluated on the target goal (Maze Ant, also Maze).
    GoalGan,
    /// Go-Explore: an archive of cells (the generator slice coarsened), a cell chosen with
    /// weight 1/sqrt(visits + 1), the episode started from its archived state.
    GoExplore,
    /// Skew-Fit: GENE's VAE and KDE on the period's states, starts resampled from them with
    /// weights p(s)^alpha, alpha = -1.
    SkewFit,
}

/// What a method needs of an environment beyond its states.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Needs {
    /// Nothing more.
    Nothing,
    /// A single-agent learner (RND's bonus wraps it).
    SingleAgent,
    /// [`Supports::full_state_generator`].
    FullState,
    /// [`Supports::movable_goal`].
    MovableGoal,
    /// [`Supports::demonstration`].
    Demonstration,
    /// [`Supports::relabelling`].
    Relabelling,
}

impl Needs {
    fn met_by(self, env: EnvKind) -> bool {
        let s: Supports = env.entry().supports;
        match self {
            Needs::Nothing => true,
            Needs::SingleAgent => env.entry().agents.is_none(),
            Needs::FullState => s.full_state_generator,
            Needs::MovableGoal => s.movable_goal,
            Needs::Demonstration => s.demonstration,
            Needs::Relabelling => s.relabelling,
        }
    }

    fn what(self) -> &'static str {
        match self {
            Needs::Nothing => "nothing",
            Needs::SingleAgent => "a single-agent learner",
            Needs::FullState => "a full-state generator slice",
            Needs::MovableGoal => "a movable goal",
            Needs::Demonstration => "a scripted demonstration",
            Needs::Relabelling => "landmark relabelling of the replay",
        }
    }
}

/// What building a method may use: the run, the env's generator slice and the env's pieces.
pub struct MethodInputs<'a> {
    /// The run.
    pub spec: &'a RunSpec,
    /// Components of the env's generator slice.
    pub dim: usize,
    /// The env's validity check of generator states.
    pub valid: ValidityFn,
    /// The env's projection of generated states, if it has one.
    pub project: Option<ProjectionFn>,
    /// The env's scripted demonstration.
    pub demonstration: DemonstrationFn,
    /// RCG on the env.
    pub rcg: RcgFn,
}

/// A built method.
pub struct BuiltMethod {
    /// The method.
    pub strategy: Box<dyn StartStrategy>,
    /// The trajectory the Demonstration baseline draws from (saved with the run).
    pub demonstration: Option<Vec<Vec<f32>>>,
}

impl BuiltMethod {
    fn of(strategy: impl StartStrategy + 'static) -> Self {
        Self {
            strategy: Box::new(strategy),
            demonstration: None,
        }
    }
}

/// One start-state method of the runner.
pub struct MethodEntry {
    /// The CLI and record name.
    pub name: &'static str,
    /// Whether it changes start states, and so takes `p`.
    pub uses_p: bool,
    /// Whether it trains GENE's VAE, and so takes `k`.
    pub uses_k: bool,
    /// GENE's encoding dimension by default (paper Table 3).
    pub default_k: usize,
    /// Whether it refits a generator every `T` episodes (for progress reports).
    pub refits: bool,
    /// What it needs of an environment.
    pub needs: Needs,
    /// Builds it for a run.
    pub build: fn(MethodInputs<'_>) -> Result<BuiltMethod, RunError>,
}

/// GENE (or GENE_e) for a run, its stream apart from the learner's and the environment's.
fn gene(inputs: MethodInputs<'_>, mode: gene_core::Mode) -> Result<BuiltMethod, RunError> {
    let spec = inputs.spec;
    let config = GeneConfig {
        period: spec.env.period(),
        p: spec.p,
        mode,
        vae: crate::vae::VaeConfig {
            latent_dim: spec.k,
            ..Default::default()
        },
        seed: spec.seed ^ 0x6e6e_5eed,
        ..Default::default()
    };
    let mut gene = Gene::new(inputs.dim, config)?.with_validity(inputs.valid);
    if let Some(project) = inputs.project {
        gene = gene.with_projection(project);
    }
    Ok(BuiltMethod::of(gene))
}

/// The base learner alone, or a method that changes the learner (RND, HER), not the start.
fn initial_only(_: MethodInputs<'_>) -> Result<BuiltMethod, RunError> {
    Ok(BuiltMethod::of(InitialOnly))
}

const fn entry(
    name: &'static str,
    uses_p: bool,
    needs: Needs,
    build: fn(MethodInputs<'_>) -> Result<BuiltMethod, RunError>,
) -> MethodEntry {
    MethodEntry {
        name,
        uses_p,
        uses_k: false,
        default_k: 1,
        refits: false,
        needs,
        build,
    }
}

static GENE: MethodEntry = MethodEntry {
    refits: true,
    uses_k: true,
    ..entry("gene", true, Needs::Nothing, |i| {
        gene(i, gene_core::Mode::Gene)
    })
};
static GENE_E: MethodEntry = MethodEntry {
    refits: true,
    uses_k: true,
    ..entry("gene-e", true, Needs::Nothing, |i| {
        gene(i, gene_core::Mode::GeneE)
    })
};
static GENE_HIGH_DIM: MethodEntry = MethodEntry {
    refits: true,
    uses_k: true,
    default_k: 5,
    ..entry("gene-high-dim", true, Needs::FullState, |i| {
        gene(i, gene_core::Mode::Gene)
    })
};
static NONE: MethodEntry = entry("none", false, Needs::Nothing, initial_only);
static RND: MethodEntry = entry("rnd", false, Needs::SingleAgent, initial_only);
static HER: MethodEntry = entry("her", false, Needs::Relabelling, initial_only);
static UNIFORM: MethodEntry = entry("uniform", true, Needs::Nothing, |i| {
    let (low, high) = (vec![0.0; i.dim], vec![1.0; i.dim]);
    Ok(BuiltMethod::of(Uniform::new(
        low, high, i.spec.p, 1000, i.valid,
    )?))
});
static HISTORY: MethodEntry = entry("history", true, Needs::Nothing, |i| {
    let capacity = GeneConfig::default().buffer_capacity;
    Ok(BuiltMethod::of(History::new(
        i.dim,
        i.spec.p,
        capacity,
        i.spec.seed ^ 0x4157_0e11,
    )?))
});
static DEMONSTRATION: MethodEntry = entry("demonstration", true, Needs::Demonstration, |i| {
    let demo = (i.demonstration)().ok_or_else(|| {
        RunError::Unsupported(format!(
            "the scripted demonstration of {} did not reach the goal",
            i.spec.env.name()
        ))
    })?;
    Ok(BuiltMethod {
        strategy: Box::new(Demonstration::new(demo.clone(), i.spec.p)?),
        demonstration: Some(demo),
    })
});
static RCG: MethodEntry = entry("rcg", true, Needs::Nothing, |i| {
    let config = RcgConfig {
        p: i.spec.p,
        seed: i.spec.seed ^ 0x5263_6700,
        ..RcgConfig::default()
    };
    Ok(BuiltMethod::of((i.rcg)(config)?))
});
static GOAL_GAN: MethodEntry = entry("goal-gan", true, Needs::MovableGoal, |i| {
    // The generator slice is the goal; `valid` picks the pretraining set's goals (where the
    // agent could stand).
    let config = GoalGanConfig {
        p: i.spec.p,
        seed: i.spec.seed ^ 0x6741_4e00,
        ..GoalGanConfig::default()
    };
    let (low, high) = (vec![0.0; i.dim], vec![1.0; i.dim]);
    Ok(BuiltMethod::of(GoalGan::new(low, high, config, i.valid)?))
});

/// Go-Explore's cell width per component of an environment's generator slice (which spans
/// `[0, 1]`): an eighth of the field, chosen on each environment's tuning seeds 0–4 by the
/// rule most runs solved, then the lower mean (README): on the Maze from 1/8, 1/16 and 1/32,
/// on Cooperative Navigation (per coordinate of each agent: `8^(2N)` joint cells) from 1/8,
/// 1/4 and 1/2; Maze Ant, on the Maze's field unit, takes the Maze's (1 m of its 8 m unit,
/// half a corridor; not measured there).
pub fn go_explore_cell_size(_env: EnvKind) -> f32 {
    0.125
}

static GO_EXPLORE: MethodEntry = entry("go-explore", true, Needs::Nothing, |i| {
    let config = GoExploreConfig {
        p: i.spec.p,
        cell_size: i.spec.cell_size.unwrap_or(go_explore_cell_size(i.spec.env)),
        report_every: i.spec.env.period() as u64,
    };
    Ok(BuiltMethod::of(GoExplore::new(i.dim, config, i.valid)?))
});
static SKEW_FIT: MethodEntry = MethodEntry {
    refits: true,
    uses_k: true,
    ..entry("skew-fit", true, Needs::Nothing, |i| {
        let config = SkewFitConfig {
            period: i.spec.env.period(),
            p: i.spec.p,
            vae: crate::vae::VaeConfig {
                latent_dim: i.spec.k,
                ..Default::default()
            },
            seed: i.spec.seed ^ 0x5e3f_1700,
            ..SkewFitConfig::default()
        };
        Ok(BuiltMethod::of(SkewFit::new(i.dim, config, i.valid)?))
    })
};

impl MethodKind {
    /// Its entry: everything the runner knows of it.
    pub fn entry(&self) -> &'static MethodEntry {
        match self {
            MethodKind::Gene => &GENE,
            MethodKind::GeneE => &GENE_E,
            MethodKind::GeneHighDim => &GENE_HIGH_DIM,
            MethodKind::None => &NONE,
            MethodKind::Uniform => &UNIFORM,
            MethodKind::History => &HISTORY,
            MethodKind::Demonstration => &DEMONSTRATION,
            MethodKind::Rcg => &RCG,
            MethodKind::Rnd => &RND,
            MethodKind::Her => &HER,
            MethodKind::GoalGan => &GOAL_GAN,
            MethodKind::GoExplore => &GO_EXPLORE,
            MethodKind::SkewFit => &SKEW_FIT,
        }
    }

    /// The CLI name.
    pub fn name(&self) -> &'static str {
        self.entry().name
    }

    /// Why the method cannot run on `env`, when it cannot (what it needs, and the envs that
    /// have it).
    pub fn unsupported_on(&self, env: EnvKind) -> Option<String> {
        let needs = self.entry().needs;
        if needs.met_by(env) {
            return None;
        }
        let able: Vec<&str> = entries()
            .into_iter()
            .filter(|e| needs.met_by(EnvKind::of(e)))
            .map(|e| e.name)
            .collect();
        Some(format!(
            "{} needs {}, which {} lacks (it runs on: {})",
            self.name(),
            needs.what(),
            env.name(),
            able.join(", ")
        ))
    }

    /// Whether the method changes start states, and so takes `p` (all but `none`, `rnd`
    /// and `her`).
    pub fn uses_p(&self) -> bool {
        self.entry().uses_p
    }

    /// Whether the method trains GENE's VAE, and so takes `k` (GENE, GENE_e, GENE w/
    /// high-dim, Skew-Fit).
    pub fn uses_k(&self) -> bool {
        self.entry().uses_k
    }
}
