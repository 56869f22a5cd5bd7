//! Maze Ant (GENE paper Section 5.2; appendix "Maze Ant"): the rllab / MuJoCo ant quadruped,
//! built with rapier3d, in a U-shaped maze on a 4×4-cell grid normalised to `[0,1]^2`.
//!
//! The ant (rllab's `vendor/mujoco_models/ant.xml`): a torso sphere of radius 0.25 m and four
//! legs at 45°, 135°, 225°, 315°. Each leg is three capsules of radius 0.08 m: a fixed "aux"
//! segment (0.2, 0.2) welded to the torso, a thigh (0.2, 0.2) on a hip hinge about the torso's
//! z axis (±30°), and a shin (0.4, 0.4) on an ankle hinge about the horizontal axis `z × leg`
//! (30°–70°, positive bends the shin down). Density 5 kg/m³ (0.91 kg in all), friction 1, no
//! self-collision, as in `ant.xml`. The legs hang from the torso by rapier **multibody**
//! joints (reduced coordinates: the 14-DoF tree is integrated in its generalized coordinates,
//! so a joint cannot come apart whatever the torque, which impulse joints did from 8 N·m on).
//! Each hinge has MuJoCo's joint `armature` (1 kg·m², as `ant.xml`) and viscous damping
//! ([`MazeAntConfig::joint_damping`], 20 N·m·s/rad) on its diagonal of the mass matrix.
//! Eight torque actuators: `τ = gear · a`, `a ∈ [-1,1]^8`, gear 150 N·m (`ant.xml`'s
//! `ctrlrange` ±150), applied as equal and opposite torques about the joint axis on the child
//! and parent body. Gravity 9.81 m/s², physics step 0.02 s (`ant.xml`'s timestep), which
//! rapier integrates in [`MazeAntConfig::solver_iterations`] = 2 substeps of 0.01 s (Gymnasium
//! Ant-v5's timestep; see the field for what fewer and more substeps measured).
//!
//! Scale and timing, calibrated with [`ScriptedGait`] (a trot steered along the U): one field
//! unit is [`MazeAntConfig::scale`] = 8 m, so a corridor is 2 m wide, as the cells of
//! rllab-curriculum's ant maze (`maze_size_scaling = 2`): room for the ant, which spans 1.5 m across a
//! corridor. The route along the corridor centres to the goal disc is 2.125
//! units, 17 m. A control step is `substeps · physics_dt` = 15 × 0.02 s = 0.3 s, so an episode
//! is 60 s. What was measured (the gait's PD gain, stride frequency and the two settings
//! below searched by hand; `reset_noise` 0.05): with `ant.xml`'s damping of 1, a joint
//! driven at 150 N·m rings from limit to limit between 0.2 s control steps and no PD gain
//! found tracked a gait; damping 20 makes a joint settle in 0.05 s. Then at a 0.2 s period
//! the best setting reached the goal on 4 of 5 seeds in 157–193 steps (of 200), at 0.24 s on
//! 5 of 5 in 129–139, and at 0.3 s on 10 of 10 in 111–115 steps (56–58% of the horizon,
//! 0.5 m/s): a longer period leaves a foot time to lift and land within a step. The bench
//! counts simulated seconds, so the longer period costs nothing per simulated second.
//! [`MazeAntConfig::reward`] offers a dense variant (metres gained along the route) to check
//! that a learner learns at all; the task itself pays only the goal.
//!
//! The maze: walls are the closed rectangle `[0.25, 0.75] × [0.25, 1]` (hanging from the top
//! edge between start and goal) plus the field's border; start `(0.125, 0.875)`, goal
//! `(0.875, 0.875)`, success when the torso centre is within 0.125 of the goal (normalised).
//!
//! Full state (29 components, [`STATE_DIM`]): torso `x, y` (normalised), torso `z` (m),
//! orientation quaternion `w, x, y, z`, the 8 joint angles (rad; leg 0 hip, leg 0 ankle, …,
//! leg 3 ankle), torso linear velocity (3, m/s), torso angular velocity (3, rad/s), the 8 joint
//! velocities (rad/s). The observation is the same numbers in the order torso height,
//! quaternion, joint angles, linear and angular velocity, joint velocities, then normalised
//! `x, y`. Legs' poses and velocities follow from the torso's by forward kinematics.
//! `set_state` also takes a torso `(x, y)` alone (normalised), in the default posture (hips 0,
//! ankles 45°, feet 1 cm above the floor) at rest; so does `set_generator_state` in the default
//! [`GeneratorSlice::Position`] mode. A state is refused when the torso or any limb would start
//! in a wall or across the border ([`InvalidState::LimbInWall`]): a leg started in a wall is
//! thrown out by the contact solver, the ant with it, over the walls and off the field. In the
//! default posture that keeps the torso about 0.5 m from the walls. Every `set_state` builds a fresh rapier world, so the
//! future of a set state does not depend on what the env did before.
//!
//! Gait (paper Fig. 8, "the standard deviation of the ant gait (the ant torso, e.g., the
//! joints' positions and orientations, in an episode)"): [`EpisodeMetrics::gait_std`] is the population
//! standard deviation over the episode's states so far (its start included) of each of the
//! first [`GAIT_DIM`] observation components (torso height, quaternion, joint angles), averaged
//! over them. A steady crawl keeps it small; falling, flipping or flailing make it large.

use super::maze::Rect;
use super::{
    ActionError, BoxSpace, Env, EpisodeMetrics, InvalidState, MovableGoal, StartStates, Step,
    check_finite, clamp_unit_action, seeded_rng, uniform_signed,
};
use rapier3d::prelude::*;

/// Components of the full state.
pub const STATE_DIM: usize = 29;
/// Number of actuated joints.
pub const NUM_JOINTS: usize = 8;
/// Observation components the gait statistic covers: torso height, quaternion, joint angles.
pub const GAIT_DIM: usize = 5 + NUM_JOINTS;
/// Torso sphere radius (m).
pub const TORSO_RADIUS: f32 = 0.25;
/// Limb capsule radius (m).
pub const LIMB_RADIUS: f32 = 0.08;
/// Hip range (rad): ±30°.
pub const HIP_RANGE: [f32; 2] = [-core::f32::consts::PI / 6.0, core::f32::consts::PI / 6.0];
/// Ankle range (rad): 30°–70°.
pub const ANKLE_RANGE: [f32; 2] = [
    30.0 * core::f32::consts::PI / 180.0,
    70.0 * core::f32::consts::PI / 180.0,
];
/// Ankle angle of the default posture (rad): 45°, mid-range.
pub const DEFAULT_ANKLE: f32 = core::f32::consts::FRAC_PI_4;
/// How far a set joint angle may lie past its limit (rad) and still be accepted: impulse joints
/// enforce limits softly, so states read back from a running ant sit slightly past them.
pub const JOINT_LIMIT_TOLERANCE: f32 = 0.15;
/// How far below the floor (m) a body may start: feet resting on the floor sink a little.
pub const FLOOR_TOLERANCE: f32 = 0.02;
/// How far (m) the torso sphere may overlap a wall or the border and still be accepted: a
/// torso leaning on a wall sits a fraction of a millimetre inside it (rapier's contact), so
/// without it `set_state(state())` refused states the ant itself produced (3 of the 4 states
/// within 0.8 mm of a wall in 10^4 random-torque steps, measured).
pub const WALL_TOLERANCE: f32 = 0.01;

const SQRT2: f32 = core::f32::consts::SQRT_2;
/// Lengths of the aux, thigh and shin segments: (0.2, 0.2), (0.2, 0.2), (0.4, 0.4) in `ant.xml`.
const SEGMENTS: [f32; 3] = [0.2 * SQRT2, 0.2 * SQRT2, 0.4 * SQRT2];
const DENSITY: f32 = 5.0;
const WALL_HEIGHT: f32 = 1.0;

/// Which slice of the state the generator sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeneratorSlice {
    /// The torso `(x, y)`, normalised (the paper's default).
    Position,
    /// The full 29-component state ("GENE w/ high-dim").
    Full,
}

/// What a step pays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MazeAntReward {
    /// +1 on reaching the goal, else 0 (the paper's task).
    #[default]
    Binary,
    /// A dense check of the learner, not the paper's task: the step's gain in
    /// [`route_progress`], in metres, plus 1 on reaching the goal.
    Progress,
}

/// Maze Ant settings.
#[derive(Debug, Clone, PartialEq)]
pub struct MazeAntConfig {
    /// Metres per field unit (default 8: 2 m cells).
    pub scale: f32,
    /// Physics timestep in seconds (default 0.02).
    pub physics_dt: f32,
    /// Physics steps per control step (default 15: a 0.3 s control period, a 60 s episode).
    pub substeps: usize,
    /// Maximum steps per episode (default 200).
    pub horizon: usize,
    /// Torque at `|a| = 1`, in N·m (default 150, as rllab's `ant.xml`: `ctrlrange` ±150).
    pub gear: f32,
    /// Viscous joint damping in N·m·s/rad (default 20; `ant.xml` has 1). With the armature of
    /// 1 kg·m² a joint then settles in `armature / damping` = 0.05 s, well inside a control
    /// period, so a torque held for a period moves a joint about `gear·a·period / damping`
    /// and a PD law closed once a period tracks a gait (at damping 1 it rings from limit to
    /// limit: measured with [`ScriptedGait`]).
    pub joint_damping: f32,
    /// Reflected rotor inertia of every hinge in kg·m² (MuJoCo's joint `armature`, added to
    /// the joint's diagonal of the multibody mass matrix; default 1, as `ant.xml`).
    pub armature: f32,
    /// Rapier solver iterations per physics step (default 2; rapier's default is 4). In rapier
    /// 0.36 these are substeps: each integrates `physics_dt / solver_iterations` and rebuilds
    /// the multibody mass matrix, which is most of an env step's time, so an env step's cost
    /// is about proportional to this. Measured (scripted gait from 30 jittered starts; 10^4
    /// physics steps of full-gear random torques from 10 seeds; one-thread env steps/s on one
    /// sitting): 8 → 30 / 30 reach the goal in 110–116 steps, worst joint-limit excess 0.011
    /// rad, 478 steps/s; 4 → 30 / 30 in 107–116, 0.023 rad, 880 /s; **2** → 30 / 30 in
    /// 107–115, 0.045 rad, 1,474 /s (a 0.01 s substep, Ant-v5's timestep, half of `ant.xml`'s
    /// 0.02 s); 1 → the ant thrown at a wall at 10 m/s dents it by more than half its torso
    /// (a test fails), 2,329 /s.
    pub solver_iterations: usize,
    /// Initial torso position, normalised (default `(0.125, 0.875)`).
    pub start: [f32; 2],
    /// Goal, normalised (default `(0.875, 0.875)`).
    pub goal: [f32; 2],
    /// Success radius, normalised (default 0.125).
    pub goal_radius: f32,
    /// Half-width of uniform noise added at `reset` to joint angles (rad, kept within limits)
    /// and joint velocities (rad/s) (default 0: the paper's fixed initial state).
    pub reset_noise: f32,
    /// The generator slice (default [`GeneratorSlice::Position`]).
    pub generator: GeneratorSlice,
    /// The reward (default [`MazeAntReward::Binary`]).
    pub reward: MazeAntReward,
}

impl Default for MazeAntConfig {
    fn default() -> Self {
        Self {
            scale: 8.0,
            physics_dt: 0.02,
            substeps: 15,
            horizon: 200,
            gear: 150.0,
            joint_damping: 20.0,
            armature: 1.0,
            solver_iterations: 2,
            start: [0.125, 0.875],
            goal: [0.875, 0.875],
            goal_radius: 0.125,
            reset_noise: 0.0,
            generator: GeneratorSlice::Position,
            reward: MazeAntReward::Binary,
        }
    }
}

impl MazeAntConfig {
    /// Simulated seconds per control step.
    pub fn control_period(&self) -> f32 {
        self.physics_dt * self.substeps as f32
    }
}

/// A Maze Ant configuration the env cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MazeAntConfigError {
    /// A parameter that must be positive and finite is not (scale, physics_dt, goal_radius).
    #[error("{name} must be positive and finite, got {value}")]
    NotPositive {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f32,
    },
    /// A parameter that must be non-negative and finite is not (gear, joint_damping,
    /// armature, reset_noise).
    #[error("{name} must be non-negative and finite, got {value}")]
    Negative {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f32,
    },
    /// `substeps`, `horizon` or `solver_iterations` is zero.
    #[error("{0} must be at least 1")]
    Zero(&'static str),
    /// The start is not a valid torso position for the default posture.
    #[error("invalid start: {0}")]
    Start(InvalidState),
    /// The goal lies outside the field.
    #[error("the goal must lie in [0,1]^2")]
    Goal,
}

/// The physical state of the ant, in metres and radians.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AntState {
    pos: Vector,
    rot: Rotation,
    joints: [f32; NUM_JOINTS],
    linvel: Vector,
    angvel: Vector,
    joint_vels: [f32; NUM_JOINTS],
}

/// Rapier handles of one leg.
#[derive(Debug, Clone, Copy)]
struct Leg {
    thigh: RigidBodyHandle,
    shin: RigidBodyHandle,
}

/// The Maze Ant env.
pub struct MazeAnt {
    config: MazeAntConfig,
    walls: Vec<Rect>,
    world: PhysicsWorld,
    torso: RigidBodyHandle,
    legs: [Leg; 4],
    /// The ant's multibody and, per joint (leg 0 hip, leg 0 ankle, …), its generalized
    /// coordinate's index.
    multibody: Option<MultibodyIndex>,
    dofs: [usize; NUM_JOINTS],
    steps: usize,
    done: bool,
    rng: rand_pcg::Pcg64Mcg,
    gait: Gait,
    /// [`route_progress`] of the torso after the last step (for [`MazeAntReward::Progress`]).
    progress: f32,
}

/// Welford accumulators of the gait components over the current episode.
#[derive(Debug, Clone, Copy)]
struct Gait {
    n: u64,
    mean: [f64; GAIT_DIM],
    m2: [f64; GAIT_DIM],
}

impl Gait {
    const EMPTY: Self = Self {
        n: 0,
        mean: [0.0; GAIT_DIM],
        m2: [0.0; GAIT_DIM],
    };

    fn push(&mut self, obs: &[f32]) {
        self.n += 1;
        let n = self.n as f64;
        for ((m, m2), &x) in self.mean.iter_mut().zip(&mut self.m2).zip(obs) {
            let x = f64::from(x);
            let d = x - *m;
            *m += d / n;
            *m2 += d * (x - *m);
        }
    }

    fn std(&self) -> f32 {
        if self.n == 0 {
            return 0.0;
        }
        let n = self.n as f64;
        (self
            .m2
            .iter()
            .map(|m2| (m2 / n).max(0.0).sqrt())
            .sum::<f64>()
            / GAIT_DIM as f64) as f32
    }
}

impl core::fmt::Debug for MazeAnt {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MazeAnt")
            .field("config", &self.config)
            .field("state", &self.state())
            .field("steps", &self.steps)
            .finish()
    }
}

/// Unit direction of leg `k` in the torso frame.
fn leg_dir(k: usize) -> Vector {
    let phi = core::f32::consts::FRAC_PI_4 + core::f32::consts::FRAC_PI_2 * k as f32;
    Vector::new(phi.cos(), phi.sin(), 0.0)
}

/// Ankle axis of leg `k` in the thigh frame: `z × leg`.
fn ankle_axis(k: usize) -> Vector {
    Vector::Z.cross(leg_dir(k))
}

/// Poses (body origins at their joints) of thigh and shin of leg `k`.
fn leg_poses(s: &AntState, k: usize) -> (Pose, Pose) {
    let d = leg_dir(k);
    let q_thigh = s.rot * Rotation::from_axis_angle(Vector::Z, s.joints[2 * k]);
    let p_hip = s.pos + s.rot * (SEGMENTS[0] * d);
    let q_shin = q_thigh * Rotation::from_axis_angle(ankle_axis(k), s.joints[2 * k + 1]);
    let p_ankle = p_hip + q_thigh * (SEGMENTS[1] * d);
    (
        Pose::from_parts(p_hip, q_thigh),
        Pose::from_parts(p_ankle, q_shin),
    )
}

/// The joints of leg `k` in state `s`, from the torso out: torso centre, hip, ankle, foot
/// (the leg's aux, thigh and shin capsules run between consecutive points).
fn leg_points(s: &AntState, k: usize) -> [Vector; 4] {
    let d = leg_dir(k);
    let (thigh, shin) = leg_poses(s, k);
    [
        s.pos,
        s.pos + s.rot * (SEGMENTS[0] * d),
        thigh.transform_point(SEGMENTS[1] * d),
        shin.transform_point(SEGMENTS[2] * d),
    ]
}

/// Lowest point (m) of any body of the ant in state `s`.
fn lowest_point(s: &AntState) -> f32 {
    let mut low = s.pos.z - TORSO_RADIUS;
    for k in 0..4 {
        for e in leg_points(s, k) {
            low = low.min(e.z - LIMB_RADIUS);
        }
    }
    low
}

impl MazeAnt {
    /// An ant at its start in the default posture, RNG seeded with 0.
    pub fn new(config: MazeAntConfig) -> Result<Self, MazeAntConfigError> {
        let c = &config;
        for (name, value) in [
            ("scale", c.scale),
            ("physics_dt", c.physics_dt),
            ("goal_radius", c.goal_radius),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(MazeAntConfigError::NotPositive { name, value });
            }
        }
        for (name, value) in [
            ("gear", c.gear),
            ("joint_damping", c.joint_damping),
            ("armature", c.armature),
            ("reset_noise", c.reset_noise),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(MazeAntConfigError::Negative { name, value });
            }
        }
        for (name, value) in [
            ("substeps", c.substeps),
            ("horizon", c.horizon),
            ("solver_iterations", c.solver_iterations),
        ] {
            if value == 0 {
                return Err(MazeAntConfigError::Zero(name));
            }
        }
        if !c.goal.iter().all(|v| (0.0..=1.0).contains(v)) {
            return Err(MazeAntConfigError::Goal);
        }
        let walls = vec![Rect {
            x0: 0.25,
            y0: 0.25,
            x1: 0.75,
            y1: 1.0,
        }];
        let mut ant = Self {
            world: PhysicsWorld::new(),
            torso: RigidBodyHandle::invalid(),
            legs: [Leg {
                thigh: RigidBodyHandle::invalid(),
                shin: RigidBodyHandle::invalid(),
            }; 4],
            multibody: None,
            dofs: [0; NUM_JOINTS],
            walls,
            steps: 0,
            done: false,
            rng: seeded_rng(0),
            gait: Gait::EMPTY,
            progress: 0.0,
            config,
        };
        let s = ant.default_posture(ant.config.start);
        ant.check(&s).map_err(MazeAntConfigError::Start)?;
        ant.build(&s);
        Ok(ant)
    }

    /// The settings.
    pub fn config(&self) -> &MazeAntConfig {
        &self.config
    }

    /// The maze's interior walls, normalised (the field border is a wall too).
    pub fn walls(&self) -> &[Rect] {
        &self.walls
    }

    /// The torso centre, normalised.
    pub fn torso_xy(&self) -> [f32; 2] {
        let p = self.world.bodies[self.torso].translation();
        [p.x / self.config.scale, p.y / self.config.scale]
    }

    /// Each leg as the polyline torso centre → hip → ankle → foot tip, normalised `(x, y)`
    /// (a top view of the ant).
    pub fn legs_xy(&self) -> [[[f32; 2]; 4]; 4] {
        let s = self.ant_state();
        let scale = self.config.scale;
        let xy = |v: Vector| [v.x / scale, v.y / scale];
        core::array::from_fn(|k| {
            let (thigh, shin) = leg_poses(&s, k);
            [
                xy(s.pos),
                xy(thigh.translation),
                xy(shin.translation),
                xy(shin.transform_point(SEGMENTS[2] * leg_dir(k))),
            ]
        })
    }

    /// The torso radius in field units.
    pub fn torso_radius_normalised(&self) -> f32 {
        TORSO_RADIUS / self.config.scale
    }

    /// Steps taken in the current episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The standing posture at normalised `(x, y)`: hips 0, ankles 45°, feet 1 cm above the
    /// floor, at rest.
    fn default_posture(&self, xy: [f32; 2]) -> AntState {
        let z = SEGMENTS[2] * DEFAULT_ANKLE.sin() + LIMB_RADIUS + 0.01;
        let mut joints = [0.0; NUM_JOINTS];
        for k in 0..4 {
            joints[2 * k + 1] = DEFAULT_ANKLE;
        }
        AntState {
            pos: Vector::new(xy[0] * self.config.scale, xy[1] * self.config.scale, z),
            rot: Rotation::IDENTITY,
            joints,
            linvel: Vector::ZERO,
            angvel: Vector::ZERO,
            joint_vels: [0.0; NUM_JOINTS],
        }
    }

    /// Builds a fresh rapier world holding the maze and the ant in state `s` (a fresh world
    /// makes a set state's future independent of the env's history).
    fn build(&mut self, s: &AntState) {
        let c = &self.config;
        let scale = c.scale;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = c.physics_dt;
        world.integration_parameters.num_solver_iterations = c.solver_iterations;
        let scenery = InteractionGroups::new(Group::GROUP_1, Group::ALL, InteractionTestMode::And);
        let body = InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);
        // Floor and walls.
        let fixed = world.insert_body(RigidBodyBuilder::fixed());
        world.insert_collider(
            ColliderBuilder::cuboid(scale, scale, 0.5)
                .translation(Vector::new(0.5 * scale, 0.5 * scale, -0.5))
                .friction(1.0)
                .collision_groups(scenery),
            Some(fixed),
        );
        let t = 0.5; // border half-thickness, m
        let border = [
            Rect {
                x0: -t / scale,
                y0: -t / scale,
                x1: 0.0,
                y1: 1.0 + t / scale,
            },
            Rect {
                x0: 1.0,
                y0: -t / scale,
                x1: 1.0 + t / scale,
                y1: 1.0 + t / scale,
            },
            Rect {
                x0: 0.0,
                y0: -t / scale,
                x1: 1.0,
                y1: 0.0,
            },
            Rect {
                x0: 0.0,
                y0: 1.0,
                x1: 1.0,
                y1: 1.0 + t / scale,
            },
        ];
        for w in self.walls.iter().chain(&border) {
            let (hx, hy) = (0.5 * (w.x1 - w.x0) * scale, 0.5 * (w.y1 - w.y0) * scale);
            let centre = Vector::new(
                0.5 * (w.x0 + w.x1) * scale,
                0.5 * (w.y0 + w.y1) * scale,
                0.5 * WALL_HEIGHT,
            );
            world.insert_collider(
                ColliderBuilder::cuboid(hx, hy, 0.5 * WALL_HEIGHT)
                    .translation(centre)
                    .friction(1.0)
                    .collision_groups(scenery),
                Some(fixed),
            );
        }
        // Torso with its four aux segments: the multibody's root (a free joint).
        let torso = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(s.pos, s.rot))
                .can_sleep(false),
        );
        world.insert_collider(
            ColliderBuilder::ball(TORSO_RADIUS)
                .density(DENSITY)
                .friction(1.0)
                .collision_groups(body),
            Some(torso),
        );
        for k in 0..4 {
            world.insert_collider(
                ColliderBuilder::capsule_from_endpoints(
                    Vector::ZERO,
                    SEGMENTS[0] * leg_dir(k),
                    LIMB_RADIUS,
                )
                .density(DENSITY)
                .friction(1.0)
                .collision_groups(body),
                Some(torso),
            );
        }
        let mut legs = [Leg {
            thigh: RigidBodyHandle::invalid(),
            shin: RigidBodyHandle::invalid(),
        }; 4];
        for (k, leg) in legs.iter_mut().enumerate() {
            let d = leg_dir(k);
            let (thigh_pose, shin_pose) = leg_poses(s, k);
            let mut segment = |pose: Pose, len: f32| {
                let h = world.insert_body(RigidBodyBuilder::dynamic().pose(pose).can_sleep(false));
                world.insert_collider(
                    ColliderBuilder::capsule_from_endpoints(Vector::ZERO, len * d, LIMB_RADIUS)
                        .density(DENSITY)
                        .friction(1.0)
                        .collision_groups(body),
                    Some(h),
                );
                h
            };
            leg.thigh = segment(thigh_pose, SEGMENTS[1]);
            leg.shin = segment(shin_pose, SEGMENTS[2]);
            let hinge = |axis: Vector, anchor1: Vector, limits: [f32; 2]| {
                RevoluteJointBuilder::new(axis)
                    .local_anchor1(anchor1)
                    .local_anchor2(Vector::ZERO)
                    .limits(limits)
                    .contacts_enabled(false)
                    .build()
            };
            // Reduced coordinates: a joint cannot come apart, whatever the torques.
            world
                .insert_multibody_joint(
                    torso,
                    leg.thigh,
                    hinge(Vector::Z, SEGMENTS[0] * d, HIP_RANGE),
                )
                .expect("a new leg joins the tree");
            world
                .insert_multibody_joint(
                    leg.thigh,
                    leg.shin,
                    hinge(ankle_axis(k), SEGMENTS[1] * d, ANKLE_RANGE),
                )
                .expect("a new leg joins the tree");
        }
        // The state in generalized coordinates: the root's pose comes from the torso body,
        // the joints start at 0 and are displaced to their angles; the root's velocity is the
        // torso's (its centre of mass is its origin), then the joint rates.
        let joints = &mut world.multibody_joints;
        let link_of = |joints: &MultibodyJointSet, h: RigidBodyHandle| {
            *joints
                .rigid_body_link(h)
                .expect("every ant body is a multibody link")
        };
        let root = link_of(joints, torso);
        let links: Vec<usize> = legs
            .iter()
            .flat_map(|l| [l.thigh, l.shin])
            .map(|h| link_of(joints, h).id)
            .collect();
        let mut dofs = [0; NUM_JOINTS];
        let mb = joints
            .get_multibody_mut(root.multibody)
            .expect("the ant's multibody exists");
        mb.set_self_contacts_enabled(false);
        let n = mb.ndofs();
        let (mut disp, mut vel) = (vec![0.0; n], vec![0.0; n]);
        vel[..3].copy_from_slice(&s.linvel.to_array());
        vel[3..6].copy_from_slice(&s.angvel.to_array());
        for (j, &id) in links.iter().enumerate() {
            let a = mb.link(id).expect("a leg link").assembly_id();
            dofs[j] = a;
            disp[a] = s.joints[j];
            vel[a] = s.joint_vels[j];
            mb.damping_mut()[a] = c.joint_damping;
            mb.armature_mut()[a] = c.armature;
        }
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().copy_from_slice(&vel);
        mb.forward_kinematics(&world.bodies, true);
        mb.update_rigid_bodies(&mut world.bodies, true);
        self.world = world;
        self.torso = torso;
        self.legs = legs;
        self.multibody = Some(root.multibody);
        self.dofs = dofs;
    }

    /// The ant's multibody.
    fn ant_multibody(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.multibody.expect("`new` builds the world"))
            .expect("the ant's multibody exists")
    }

    /// The physical state: the torso's pose from its body, velocities and joint angles from
    /// the multibody's generalized coordinates (the root's velocity is the torso's, in the
    /// world frame).
    fn ant_state(&self) -> AntState {
        let torso = &self.world.bodies[self.torso];
        let mb = self.ant_multibody();
        let v = mb.generalized_velocity();
        let mut joints = [0.0; NUM_JOINTS];
        let mut joint_vels = [0.0; NUM_JOINTS];
        for (j, &a) in self.dofs.iter().enumerate() {
            joint_vels[j] = v[a];
        }
        for link in mb.links().skip(1) {
            if let Some(j) = self.dofs.iter().position(|&a| a == link.assembly_id()) {
                // A revolute joint's angle is its first angular coordinate.
                joints[j] = link.joint().coords()[3];
            }
        }
        AntState {
            pos: torso.translation(),
            rot: *torso.rotation(),
            joints,
            linvel: Vector::new(v[0], v[1], v[2]),
            angvel: Vector::new(v[3], v[4], v[5]),
            joint_vels,
        }
    }

    /// Parses and validates a full state or a 2-D torso position.
    fn parse(&self, state: &[f32]) -> Result<AntState, InvalidState> {
        if state.len() == 2 {
            check_finite(state, 2)?;
            let s = self.default_posture([state[0], state[1]]);
            self.check(&s)?;
            Ok(s)
        } else {
            self.parse_full(state)
        }
    }

    /// Parses and validates a full state vector.
    fn parse_full(&self, state: &[f32]) -> Result<AntState, InvalidState> {
        check_finite(state, STATE_DIM)?;
        let scale = self.config.scale;
        let q = Rotation::from_xyzw(state[4], state[5], state[6], state[3]);
        let norm = q.length();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(InvalidState::NotUnitQuaternion { norm });
        }
        let mut joints = [0.0; NUM_JOINTS];
        joints.copy_from_slice(&state[7..15]);
        let mut joint_vels = [0.0; NUM_JOINTS];
        joint_vels.copy_from_slice(&state[21..29]);
        let s = AntState {
            pos: Vector::new(state[0] * scale, state[1] * scale, state[2]),
            rot: q.normalize(),
            joints,
            linvel: Vector::new(state[15], state[16], state[17]),
            angvel: Vector::new(state[18], state[19], state[20]),
            joint_vels,
        };
        self.check(&s)?;
        Ok(s)
    }

    /// Refuses states outside the field, with the torso sphere overlapping a wall or the
    /// border by more than [`WALL_TOLERANCE`], past joint limits (beyond
    /// [`JOINT_LIMIT_TOLERANCE`]) or below the floor (beyond [`FLOOR_TOLERANCE`]). Legs are not tested against walls: a foot in a wall is pushed out
    /// by the solver (at most rapier's corrective velocity), as happens in play.
    fn check(&self, s: &AntState) -> Result<(), InvalidState> {
        let scale = self.config.scale;
        let (x, y) = (s.pos.x / scale, s.pos.y / scale);
        if !(0.0..=1.0).contains(&x) || !(0.0..=1.0).contains(&y) {
            return Err(InvalidState::OutsideField { x, y });
        }
        let r = (TORSO_RADIUS - WALL_TOLERANCE) / scale;
        if x < r || x > 1.0 - r || y < r || y > 1.0 - r {
            return Err(InvalidState::InsideWall { x, y });
        }
        for w in &self.walls {
            let (cx, cy) = (x.clamp(w.x0, w.x1), y.clamp(w.y0, w.y1));
            if (cx - x).powi(2) + (cy - y).powi(2) <= r * r {
                return Err(InvalidState::InsideWall { x, y });
            }
        }
        // The legs too: a limb started inside a wall is pushed out by the contact solver at
        // speed, and the ant can be thrown over the walls and off the field (measured: from a
        // default posture 0.26 m from the border, random torques threw it 10 m out in 6
        // steps, and such states filled GENE's buffers with positions hundreds of metres
        // away). Each capsule's axis, seen from above, must keep its radius (less the
        // tolerance) from every wall (walls taken as of unbounded height: conservative for a
        // limb above a 1 m wall) and inside the border.
        let lr = (LIMB_RADIUS - WALL_TOLERANCE) / scale;
        let grown = |w: &Rect| Rect {
            x0: w.x0 - lr,
            y0: w.y0 - lr,
            x1: w.x1 + lr,
            y1: w.y1 + lr,
        };
        let off_field = |p: &[f32; 2]| p[0] < lr || p[0] > 1.0 - lr || p[1] < lr || p[1] > 1.0 - lr;
        for leg in 0..4 {
            let pts = leg_points(s, leg).map(|p| [p.x / scale, p.y / scale]);
            // The field is convex: a segment stays in it when its ends do.
            let bad = pts.iter().find(|p| off_field(p)).copied().or_else(|| {
                pts.windows(2)
                    .find(|seg| {
                        self.walls
                            .iter()
                            .any(|w| grown(w).meets_segment(seg[0], seg[1]))
                    })
                    .map(|seg| seg[1])
            });
            if let Some([x, y]) = bad {
                return Err(InvalidState::LimbInWall { leg, x, y });
            }
        }
        for (joint, &angle) in s.joints.iter().enumerate() {
            let [low, high] = if joint % 2 == 0 {
                HIP_RANGE
            } else {
                ANKLE_RANGE
            };
            if angle < low - JOINT_LIMIT_TOLERANCE || angle > high + JOINT_LIMIT_TOLERANCE {
                return Err(InvalidState::JointLimit {
                    joint,
                    angle,
                    low,
                    high,
                });
            }
        }
        let z = lowest_point(s);
        if z < -FLOOR_TOLERANCE {
            return Err(InvalidState::BelowFloor { z });
        }
        Ok(())
    }

    fn full_state(s: &AntState, scale: f32) -> Vec<f32> {
        let mut v = Vec::with_capacity(STATE_DIM);
        v.extend_from_slice(&[s.pos.x / scale, s.pos.y / scale, s.pos.z]);
        v.extend_from_slice(&[s.rot.w, s.rot.x, s.rot.y, s.rot.z]);
        v.extend_from_slice(&s.joints);
        v.extend_from_slice(&s.linvel.to_array());
        v.extend_from_slice(&s.angvel.to_array());
        v.extend_from_slice(&s.joint_vels);
        v
    }

    fn start_episode(&mut self, s: &AntState) {
        self.build(s);
        self.steps = 0;
        self.done = false;
        self.gait = Gait::EMPTY;
        self.gait.push(&self.observation()[..GAIT_DIM]);
        self.progress = route_progress(self.torso_xy());
    }

    /// One successful episode of [`ScriptedGait`] (default settings) from the initial state,
    /// as the generator states visited (the start first, the state that reached the goal
    /// last): the Demonstration baseline's trajectory. `None` when it does not reach the goal
    /// within the horizon. Runs on a copy built from the settings: `self` is untouched.
    /// Generator states the env would refuse as starts are left out: with
    /// [`GeneratorSlice::Position`] the gait's positions in the U's corners, where the default
    /// posture would put a leg in a wall (8 of 113).
    pub fn scripted_demonstration(&self) -> Option<Vec<Vec<f32>>> {
        let mut ant = Self::new(self.config.clone()).ok()?;
        let gait = ScriptedGait::default();
        let period = ant.config.control_period();
        let mut obs = ant.reset(None);
        let mut states = vec![ant.generator_state()];
        for t in 0.. {
            let out = ant.step(&gait.action(&obs, t, period)).ok()?;
            obs = out.observation;
            let g = ant.generator_state();
            if ant.is_valid_generator_state(&g) {
                states.push(g);
            }
            if out.terminated {
                return Some(states);
            }
            if out.truncated {
                return None;
            }
        }
        None
    }
}

impl Default for MazeAnt {
    fn default() -> Self {
        Self::new(MazeAntConfig::default()).expect("the default config is valid")
    }
}

impl StartStates for MazeAnt {
    fn state_dim(&self) -> usize {
        STATE_DIM
    }

    fn state(&self) -> Vec<f32> {
        Self::full_state(&self.ant_state(), self.config.scale)
    }

    /// Accepts the full state ([`STATE_DIM`] components) or a torso `(x, y)` (normalised) in
    /// the default posture at rest.
    fn is_valid_state(&self, state: &[f32]) -> bool {
        self.parse(state).is_ok()
    }

    /// Accepts the full state ([`STATE_DIM`] components) or a torso `(x, y)` (normalised) in
    /// the default posture at rest.
    fn set_state(&mut self, state: &[f32]) -> Result<(), InvalidState> {
        let s = self.parse(state)?;
        self.start_episode(&s);
        Ok(())
    }

    fn generator_dim(&self) -> usize {
        match self.config.generator {
            GeneratorSlice::Position => 2,
            GeneratorSlice::Full => STATE_DIM,
        }
    }

    fn generator_state(&self) -> Vec<f32> {
        match self.config.generator {
            GeneratorSlice::Position => self.torso_xy().to_vec(),
            GeneratorSlice::Full => self.state(),
        }
    }

    fn is_valid_generator_state(&self, slice: &[f32]) -> bool {
        slice.len() == self.generator_dim()
            && match self.config.generator {
                GeneratorSlice::Position => self.is_valid_state(slice),
                GeneratorSlice::Full => {
                    project_generated(slice).is_some_and(|s| self.is_valid_state(&s))
                }
            }
    }

    /// With [`GeneratorSlice::Position`], `(x, y)` normalised in the default posture at rest;
    /// with [`GeneratorSlice::Full`], the full state after [`project_generated`] (a generated
    /// state's quaternion is never exactly unit, nor its joints exactly within their ranges).
    fn set_generator_state(&mut self, slice: &[f32]) -> Result<(), InvalidState> {
        match self.config.generator {
            GeneratorSlice::Position => {
                check_finite(slice, 2)?;
                self.set_state(slice)
            }
            GeneratorSlice::Full => {
                check_finite(slice, STATE_DIM)?;
                let s = project_generated(slice).ok_or(InvalidState::NotUnitQuaternion {
                    norm: quaternion_norm(slice),
                })?;
                self.set_state(&s)
            }
        }
    }
}

fn quaternion_norm(state: &[f32]) -> f32 {
    state[3..7].iter().map(|v| v * v).sum::<f32>().sqrt()
}

/// A generated full state made a state the ant can be put in: the torso quaternion scaled
/// to unit length and the joint angles clamped into their ranges (plus the tolerance real
/// states get, so a real state passes unchanged; a decoder's output is
/// never exactly unit, nor exactly within the limits). Everything else — torso outside the
/// field or touching a wall, below the floor — is left for the validity check to refuse, as
/// the paper's "unreasonable" states. `None` for a wrong length, non-finite values or a
/// quaternion too short to have a direction (norm below 0.1).
pub fn project_generated(state: &[f32]) -> Option<Vec<f32>> {
    if state.len() != STATE_DIM || state.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let norm = quaternion_norm(state);
    if norm < 0.1 {
        return None;
    }
    let mut s = state.to_vec();
    for v in &mut s[3..7] {
        *v /= norm;
    }
    for (j, v) in s[7..7 + NUM_JOINTS].iter_mut().enumerate() {
        let [lo, hi] = if j % 2 == 0 { HIP_RANGE } else { ANKLE_RANGE };
        *v = v.clamp(lo - JOINT_LIMIT_TOLERANCE, hi + JOINT_LIMIT_TOLERANCE);
    }
    Some(s)
}

/// The U route's corners, normalised: the start, down the left corridor, across the bottom,
/// up the right corridor to the goal (the corridors' centre lines).
pub const ROUTE: [[f32; 2]; 4] = [
    [0.125, 0.875],
    [0.125, 0.125],
    [0.875, 0.125],
    [0.875, 0.875],
];

/// Distance travelled along [`ROUTE`] (normalised units) at the point of the route closest to
/// `xy`: 0 at the start, 2.25 at the goal.
pub fn route_progress(xy: [f32; 2]) -> f32 {
    let (mut best, mut best_d2, mut walked) = (0.0, f32::INFINITY, 0.0);
    for w in ROUTE.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let t = (((xy[0] - a[0]) * dx + (xy[1] - a[1]) * dy) / len2).clamp(0.0, 1.0);
        let (px, py) = (a[0] + t * dx, a[1] + t * dy);
        let d2 = (xy[0] - px).powi(2) + (xy[1] - py).powi(2);
        let len = len2.sqrt();
        if d2 < best_d2 {
            (best, best_d2) = (walked + t * len, d2);
        }
        walked += len;
    }
    best
}

/// The point of [`ROUTE`] at distance `s` along it (clamped to its ends).
pub fn route_point(s: f32) -> [f32; 2] {
    let mut left = s.max(0.0);
    for w in ROUTE.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        if left <= len {
            let t = left / len;
            return [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
        }
        left -= len;
    }
    ROUTE[ROUTE.len() - 1]
}

/// The torso's yaw (rad) from the observation's quaternion.
fn yaw_of(obs: &[f32]) -> f32 {
    let (w, x, y, z) = (obs[1], obs[2], obs[3], obs[4]);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// A scripted controller for Maze Ant: a periodic trot (diagonal leg pairs alternate) whose
/// direction of travel is steered, in the torso's frame, towards a point `lookahead` further
/// along [`ROUTE`] than the torso, while a yaw term holds the torso's heading at 0. Joint
/// targets are tracked by a PD law on the observed angles. The ant is four-fold symmetric, so
/// it walks the U's three legs without turning its body.
///
/// Hip targets: leg `k` at angle `φ_k` swings its foot along the tangent `t_k = (−sin φ_k,
/// cos φ_k)`; to push the torso along `u` the stance feet sweep along `−u`, so the hip's
/// amplitude is `A_h·c_k` with `c_k = −√2·(u·t_k) + g_yaw·yaw` (clamped to `[−1, 1]`), in phase
/// with its pair's stance. Ankles press the stance pair down (`mid + A_a·cos`).
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptedGait {
    /// Stride frequency in Hz.
    pub frequency: f32,
    /// Hip swing amplitude (rad).
    pub hip_amplitude: f32,
    /// Mean ankle angle (rad).
    pub ankle_mid: f32,
    /// Ankle amplitude (rad).
    pub ankle_amplitude: f32,
    /// Proportional gain, action units per rad.
    pub kp: f32,
    /// Derivative gain, action units per rad/s.
    pub kd: f32,
    /// How far ahead along the route the torso aims (normalised units).
    pub lookahead: f32,
    /// Yaw feedback, hip amplitude fraction per rad of heading error.
    pub yaw_gain: f32,
}

impl Default for ScriptedGait {
    fn default() -> Self {
        Self {
            frequency: 0.6,
            hip_amplitude: 0.52,
            ankle_mid: 0.87,
            ankle_amplitude: 0.35,
            kp: 0.5,
            kd: 0.0,
            lookahead: 0.08,
            yaw_gain: 1.0,
        }
    }
}

impl ScriptedGait {
    /// The action at control step `t` (of `period` seconds) for observation `obs`.
    pub fn action(&self, obs: &[f32], t: usize, period: f32) -> [f32; NUM_JOINTS] {
        let xy = [obs[STATE_DIM - 2], obs[STATE_DIM - 1]];
        let target = route_point(route_progress(xy) + self.lookahead);
        let (dx, dy) = (target[0] - xy[0], target[1] - xy[1]);
        let norm = (dx * dx + dy * dy).sqrt().max(1e-6);
        let yaw = yaw_of(obs);
        let (sin, cos) = yaw.sin_cos();
        // The direction of travel in the torso frame.
        let u = [(cos * dx + sin * dy) / norm, (-sin * dx + cos * dy) / norm];
        // The torque holds for the coming period: aim at where the gait will be at its end.
        let ph = core::f32::consts::TAU * self.frequency * (t + 1) as f32 * period;
        // Translation and turning shares of each hip's swing, scaled down together when one
        // would exceed the full swing (clamping them one by one would turn the ant).
        let mut c = [0.0f32; 4];
        for (k, ck) in c.iter_mut().enumerate() {
            let d = leg_dir(k);
            *ck = -SQRT2 * (u[0] * -d.y + u[1] * d.x) + self.yaw_gain * yaw;
        }
        let peak = c.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        let mut a = [0.0; NUM_JOINTS];
        for k in 0..4 {
            let pair = if k % 2 == 0 { 1.0 } else { -1.0 };
            let hip = (self.hip_amplitude * c[k] / peak * pair * ph.sin())
                .clamp(HIP_RANGE[0], HIP_RANGE[1]);
            let ankle = (self.ankle_mid + self.ankle_amplitude * pair * ph.cos())
                .clamp(ANKLE_RANGE[0], ANKLE_RANGE[1]);
            let (q, qd) = (5 + 2 * k, 19 + 2 * k);
            a[2 * k] = (self.kp * (hip - obs[q]) - self.kd * obs[qd]).clamp(-1.0, 1.0);
            a[2 * k + 1] =
                (self.kp * (ankle - obs[q + 1]) - self.kd * obs[qd + 1]).clamp(-1.0, 1.0);
        }
        a
    }
}

impl Env for MazeAnt {
    /// Torso height, quaternion and velocities unbounded; joint angles within their ranges
    /// (plus tolerance); `x, y` in `[0, 1]`.
    fn observation_space(&self) -> BoxSpace {
        let mut b = BoxSpace::uniform(STATE_DIM, f32::NEG_INFINITY, f32::INFINITY);
        for j in 0..NUM_JOINTS {
            let [lo, hi] = if j % 2 == 0 { HIP_RANGE } else { ANKLE_RANGE };
            b.low[5 + j] = lo - JOINT_LIMIT_TOLERANCE;
            b.high[5 + j] = hi + JOINT_LIMIT_TOLERANCE;
        }
        for i in [27, 28] {
            b.low[i] = 0.0;
            b.high[i] = 1.0;
        }
        b
    }

    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(NUM_JOINTS, -1.0, 1.0)
    }

    fn horizon(&self) -> usize {
        self.config.horizon
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        if let Some(seed) = seed {
            self.rng = seeded_rng(seed);
        }
        let mut s = self.default_posture(self.config.start);
        let n = self.config.reset_noise;
        if n > 0.0 {
            for j in 0..NUM_JOINTS {
                let [lo, hi] = if j % 2 == 0 { HIP_RANGE } else { ANKLE_RANGE };
                s.joints[j] = (s.joints[j] + n * uniform_signed(&mut self.rng)).clamp(lo, hi);
                s.joint_vels[j] = n * uniform_signed(&mut self.rng);
            }
            // Noise may lower a foot: lift the ant so nothing starts under the floor.
            let low = lowest_point(&s);
            if low < 0.005 {
                s.pos.z += 0.005 - low;
            }
        }
        self.start_episode(&s);
        self.observation()
    }

    fn observation(&self) -> Vec<f32> {
        let s = self.ant_state();
        let scale = self.config.scale;
        let mut v = Vec::with_capacity(STATE_DIM);
        v.push(s.pos.z);
        v.extend_from_slice(&[s.rot.w, s.rot.x, s.rot.y, s.rot.z]);
        v.extend_from_slice(&s.joints);
        v.extend_from_slice(&s.linvel.to_array());
        v.extend_from_slice(&s.angvel.to_array());
        v.extend_from_slice(&s.joint_vels);
        v.extend_from_slice(&[s.pos.x / scale, s.pos.y / scale]);
        v
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, ActionError> {
        let a = clamp_unit_action::<NUM_JOINTS>(action)?;
        if self.done {
            return Err(ActionError::EpisodeOver);
        }
        let gear = self.config.gear;
        for _ in 0..self.config.substeps {
            let b = &mut self.world.bodies;
            for h in [self.torso]
                .into_iter()
                .chain(self.legs.iter().flat_map(|l| [l.thigh, l.shin]))
            {
                b[h].reset_torques(false);
            }
            for (k, leg) in self.legs.iter().enumerate() {
                let hip_axis = *b[self.torso].rotation() * Vector::Z;
                let ankle_world = *b[leg.thigh].rotation() * ankle_axis(k);
                let hip = gear * a[2 * k] * hip_axis;
                let ankle = gear * a[2 * k + 1] * ankle_world;
                b[leg.thigh].add_torque(hip - ankle, true);
                b[self.torso].add_torque(-hip, true);
                b[leg.shin].add_torque(ankle, true);
            }
            self.world.step();
        }
        self.steps += 1;
        let [x, y] = self.torso_xy();
        let g = self.config.goal;
        let r = self.config.goal_radius;
        let terminated = (x - g[0]).powi(2) + (y - g[1]).powi(2) < r * r;
        let truncated = !terminated && self.steps >= self.config.horizon;
        self.done = terminated || truncated;
        let observation = self.observation();
        self.gait.push(&observation[..GAIT_DIM]);
        let success = if terminated { 1.0 } else { 0.0 };
        let progress = route_progress([x, y]);
        let reward = match self.config.reward {
            MazeAntReward::Binary => success,
            MazeAntReward::Progress => success + (progress - self.progress) * self.config.scale,
        };
        self.progress = progress;
        Ok(Step {
            observation,
            reward,
            terminated,
            truncated,
        })
    }
}

impl EpisodeMetrics for MazeAnt {
    fn gait_std(&self) -> Option<f32> {
        Some(self.gait.std())
    }
}

impl MovableGoal for MazeAnt {
    fn goal(&self) -> [f32; 2] {
        self.config.goal
    }

    fn set_goal(&mut self, goal: [f32; 2]) -> Result<(), InvalidState> {
        super::check_goal(goal)?;
        self.config.goal = goal;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scripted gait's action for `ant` at step `t`.
    fn scripted(ant: &MazeAnt, obs: &[f32], t: usize) -> [f32; NUM_JOINTS] {
        ScriptedGait::default().action(obs, t, ant.config().control_period())
    }

    fn random_action(rng: &mut rand_pcg::Pcg64Mcg) -> Vec<f32> {
        (0..NUM_JOINTS).map(|_| uniform_signed(rng)).collect()
    }

    #[test]
    fn default_posture_reads_back_as_set() {
        let mut ant = MazeAnt::default();
        ant.reset(Some(0));
        let s = ant.state();
        assert_eq!(s.len(), STATE_DIM);
        assert!((s[0] - 0.125).abs() < 1e-6 && (s[1] - 0.875).abs() < 1e-6);
        assert_eq!(&s[3..7], &[1.0, 0.0, 0.0, 0.0]);
        for k in 0..4 {
            assert!(s[7 + 2 * k].abs() < 1e-5, "hip {k}: {}", s[7 + 2 * k]);
            assert!((s[8 + 2 * k] - DEFAULT_ANKLE).abs() < 1e-5, "ankle {k}");
        }
        assert!(s[15..].iter().all(|v| *v == 0.0));
        let obs = ant.observation();
        assert_eq!(obs.len(), ant.observation_space().dim());
        assert!(ant.observation_space().contains(&obs));
        assert_eq!(&obs[27..], &s[..2]);
    }

    #[test]
    fn set_state_round_trips_a_running_state_and_its_future() {
        let mut ant = MazeAnt::default();
        ant.reset(Some(0));
        let mut rng = seeded_rng(4);
        for t in 0..30 {
            let obs = ant.observation();
            ant.step(&scripted(&ant, &obs, t)).unwrap();
        }
        let s = ant.state();
        let mut a = MazeAnt::default();
        let mut b = MazeAnt::default();
        a.set_state(&s).unwrap();
        for (i, (x, y)) in a.state().iter().zip(&s).enumerate() {
            assert!((x - y).abs() < 1e-4, "component {i}: {x} vs {y}");
        }
        assert_eq!(a.steps(), 0);
        // A set state's future does not depend on the env's history.
        b.reset(None);
        b.step(&random_action(&mut rng)).unwrap();
        b.set_state(&s).unwrap();
        for _ in 0..20 {
            let act = random_action(&mut rng);
            let (oa, ob) = (a.step(&act).unwrap(), b.step(&act).unwrap());
            let bits = |o: &Step| {
                o.observation
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&oa), bits(&ob));
        }
    }

    #[test]
    fn refused_states_are_typed_and_change_nothing() {
        let mut ant = MazeAnt::default();
        ant.reset(None);
        ant.step(&[0.3; NUM_JOINTS]).unwrap();
        let before = ant.state();
        let good = before.clone();
        let with = |i: usize, v: f32| {
            let mut s = good.clone();
            s[i] = v;
            s
        };
        let mut unnormalised = good.clone();
        unnormalised[3] = 0.5;
        type Case = (Vec<f32>, fn(&InvalidState) -> bool);
        let cases: Vec<Case> = vec![
            (with(0, 1.2), |e| {
                matches!(e, InvalidState::OutsideField { .. })
            }),
            (with(0, 0.5), |e| {
                matches!(e, InvalidState::InsideWall { .. })
            }),
            (with(0, 0.26), |e| {
                matches!(e, InvalidState::InsideWall { .. })
            }),
            (with(0, 0.01), |e| {
                matches!(e, InvalidState::InsideWall { .. })
            }),
            (with(7, 0.9), |e| {
                matches!(e, InvalidState::JointLimit { joint: 0, .. })
            }),
            (with(8, 0.1), |e| {
                matches!(e, InvalidState::JointLimit { joint: 1, .. })
            }),
            (with(2, 0.1), |e| {
                matches!(e, InvalidState::BelowFloor { .. })
            }),
            (unnormalised, |e| {
                matches!(e, InvalidState::NotUnitQuaternion { .. })
            }),
            (with(20, f32::NAN), |e| {
                matches!(e, InvalidState::NonFinite { index: 20 })
            }),
            (good[..28].to_vec(), |e| {
                matches!(e, InvalidState::WrongLength { .. })
            }),
        ];
        for (bad, kind) in cases {
            assert!(!ant.is_valid_state(&bad));
            let err = ant.set_state(&bad).unwrap_err();
            assert!(kind(&err), "{err:?}");
            assert_eq!(ant.state(), before, "refused state changed the env: {err}");
        }
        for bad in [[0.5, 0.5], [0.125, 1.01], [0.2375, 0.5], [f32::NAN, 0.5]] {
            assert!(!ant.is_valid_generator_state(&bad), "{bad:?}");
            assert!(ant.set_generator_state(&bad).is_err(), "{bad:?}");
            assert_eq!(ant.state(), before);
        }
        assert!(ant.is_valid_state(&good));
        assert_eq!(ant.steps(), 1, "refusals do not start an episode");
    }

    #[test]
    fn set_state_takes_a_2d_position_in_the_default_posture() {
        let mut ant = MazeAnt::default();
        ant.set_state(&[0.875, 0.125]).unwrap();
        let s = ant.state();
        let mut expected = MazeAnt::default();
        expected.reset(None);
        let mut e = expected.state();
        e[0] = 0.875;
        e[1] = 0.125;
        for (i, (a, b)) in s.iter().zip(&e).enumerate() {
            assert!((a - b).abs() < 1e-5, "component {i}: {a} vs {b}");
        }
        assert!(ant.is_valid_state(&[0.875, 0.125]));
        assert!(!ant.is_valid_state(&[0.5, 0.6]));
        assert!(matches!(
            ant.set_state(&[0.1, 0.2, 0.3]),
            Err(InvalidState::WrongLength {
                expected: STATE_DIM,
                got: 3
            })
        ));
    }

    #[test]
    fn generator_slices_position_and_full() {
        let mut ant = MazeAnt::default();
        ant.set_generator_state(&[0.125, 0.3]).unwrap();
        let g = ant.generator_state();
        assert!((g[0] - 0.125).abs() < 1e-6 && (g[1] - 0.3).abs() < 1e-6);
        assert_eq!(ant.generator_dim(), 2);
        let mut full = MazeAnt::new(MazeAntConfig {
            generator: GeneratorSlice::Full,
            ..MazeAntConfig::default()
        })
        .unwrap();
        assert_eq!(full.generator_dim(), STATE_DIM);
        assert!(!full.is_valid_generator_state(&[0.125, 0.5]));
        assert!(full.set_generator_state(&[0.125, 0.5]).is_err());
        ant.step(&[0.5; NUM_JOINTS]).unwrap();
        let s = ant.state();
        full.set_generator_state(&s).unwrap();
        let back = full.generator_state();
        assert!(back.iter().zip(&s).all(|(a, b)| (a - b).abs() < 1e-4));
        // A generated full state: quaternion 10% long, a hip 0.2 rad past its limit. The full
        // state itself is refused; as a generated one it is projected and accepted.
        let mut g = s.clone();
        for v in &mut g[3..7] {
            *v *= 1.1;
        }
        g[7] = HIP_RANGE[1] + 0.2;
        assert!(!full.is_valid_state(&g));
        assert!(full.is_valid_generator_state(&g));
        full.set_generator_state(&g).unwrap();
        let set = full.state();
        assert!((quaternion_norm(&set) - 1.0).abs() < 1e-4);
        assert!(set[7] <= HIP_RANGE[1] + JOINT_LIMIT_TOLERANCE + 1e-4);
        // What projection cannot mend stays refused: outside the field, no rotation at all.
        let mut outside = g.clone();
        outside[0] = 1.5;
        let mut no_rotation = g.clone();
        no_rotation[3..7].fill(0.0);
        for bad in [outside, no_rotation] {
            assert!(!full.is_valid_generator_state(&bad));
            assert!(full.set_generator_state(&bad).is_err());
        }
        assert_eq!(full.state(), set, "refused states change nothing");
    }

    #[test]
    fn reaching_the_goal_terminates_with_reward_one() {
        let mut ant = MazeAnt::default();
        ant.set_generator_state(&[0.875, 0.78]).unwrap();
        let out = ant.step(&[0.0; NUM_JOINTS]).unwrap();
        assert!(out.terminated && !out.truncated);
        assert_eq!(out.reward, 1.0);
        assert_eq!(ant.step(&[0.0; NUM_JOINTS]), Err(ActionError::EpisodeOver));
        ant.set_generator_state(&[0.875, 0.70]).unwrap();
        let out = ant.step(&[0.0; NUM_JOINTS]).unwrap();
        assert!(!out.terminated);
        assert_eq!(out.reward, 0.0);
    }

    #[test]
    fn a_moved_goal_is_where_the_episode_succeeds_and_bad_goals_are_refused() {
        let mut ant = MazeAnt::default();
        ant.set_goal([0.125, 0.78]).unwrap();
        ant.reset(Some(0));
        let out = ant.step(&[0.0; NUM_JOINTS]).unwrap();
        assert!(out.terminated && out.reward == 1.0);
        for bad in [[f32::NAN, 0.5], [0.5, 1.01], [-0.2, 0.5]] {
            assert!(ant.set_goal(bad).is_err());
            assert_eq!(ant.goal(), [0.125, 0.78]);
        }
    }

    #[test]
    fn gait_std_is_zero_at_the_start_and_grows_when_the_ant_flails() {
        let mut ant = MazeAnt::default();
        ant.reset(Some(0));
        assert_eq!(ant.gait_std(), Some(0.0));
        // Idle: the ant only sags into its rest posture (hips to their limit, ankles down).
        for _ in 0..50 {
            ant.step(&[0.0; NUM_JOINTS]).unwrap();
        }
        let idle = ant.gait_std().unwrap();
        let mut rng = seeded_rng(4);
        ant.reset(None);
        for _ in 0..50 {
            ant.step(&random_action(&mut rng)).unwrap();
        }
        let random = ant.gait_std().unwrap();
        // Measured: 0.072 idle, 0.233 under random torques.
        assert!(idle.is_finite() && idle > 0.0 && idle < 0.1, "idle {idle}");
        assert!(random > 2.0 * idle, "{random} vs {idle} idle");
        // A new episode starts a new statistic.
        ant.set_generator_state(&[0.125, 0.5]).unwrap();
        assert_eq!(ant.gait_std(), Some(0.0));
    }

    #[test]
    fn bad_configs_are_typed_errors() {
        let bad = |c: MazeAntConfig| MazeAnt::new(c).unwrap_err();
        let d = MazeAntConfig::default;
        assert_eq!(
            bad(MazeAntConfig { scale: 0.0, ..d() }),
            MazeAntConfigError::NotPositive {
                name: "scale",
                value: 0.0
            }
        );
        assert!(matches!(
            bad(MazeAntConfig {
                gear: f32::NAN,
                ..d()
            }),
            MazeAntConfigError::Negative { name: "gear", .. }
        ));
        assert_eq!(
            bad(MazeAntConfig { substeps: 0, ..d() }),
            MazeAntConfigError::Zero("substeps")
        );
        assert!(matches!(
            bad(MazeAntConfig {
                start: [0.5, 0.5],
                ..d()
            }),
            MazeAntConfigError::Start(InvalidState::InsideWall { .. })
        ));
        assert_eq!(
            bad(MazeAntConfig {
                goal: [1.5, 0.5],
                ..d()
            }),
            MazeAntConfigError::Goal
        );
    }

    #[test]
    fn bad_actions_are_typed_errors_and_change_nothing() {
        let mut ant = MazeAnt::default();
        ant.reset(None);
        let before = ant.state();
        let mut a = vec![0.0; NUM_JOINTS];
        a[3] = f32::NAN;
        assert_eq!(ant.step(&a), Err(ActionError::NonFinite { index: 3 }));
        assert!(matches!(
            ant.step(&[0.0; 7]),
            Err(ActionError::WrongLength { .. })
        ));
        assert_eq!(ant.state(), before);
        assert_eq!(ant.steps(), 0);
    }

    /// DESIGN's "Solvable" gate: from the initial state (joint angles and rates jittered by
    /// up to 0.05 with each seed), the scripted gait reaches the goal within 60% of the
    /// horizon on at least 9 of 10 seeds, and the torso stays up.
    #[test]
    fn the_scripted_gait_reaches_the_goal_within_60_percent_of_the_horizon() {
        let mut ant = MazeAnt::new(MazeAntConfig {
            reset_noise: 0.05,
            ..MazeAntConfig::default()
        })
        .unwrap();
        let limit = ant.horizon() * 3 / 5;
        let mut times = Vec::new();
        for seed in 0..10 {
            let mut obs = ant.reset(Some(seed));
            for t in 0..limit {
                let out = ant.step(&scripted(&ant, &obs, t)).unwrap();
                obs = out.observation;
                assert!(obs[0] > TORSO_RADIUS, "seed {seed} step {t}: torso down");
                if out.terminated {
                    times.push(t + 1);
                    break;
                }
            }
        }
        // Measured: 10 / 10, in 107–120 steps (32–36 s, 0.47–0.53 m/s along the 17 m route);
        // with 8 solver substeps instead of 2, in 111–115.
        eprintln!(
            "scripted gait: {} / 10 within {limit} steps: {times:?}",
            times.len()
        );
        assert!(times.len() >= 9, "{times:?}");
    }

    #[test]
    fn the_scripted_demonstration_runs_from_the_start_to_the_goal() {
        let ant = MazeAnt::default();
        let demo = ant
            .scripted_demonstration()
            .expect("the gait reaches the goal");
        assert_eq!(demo[0], vec![0.125, 0.875]);
        let last = demo.last().unwrap();
        assert!((last[0] - 0.875).powi(2) + (last[1] - 0.875).powi(2) < 0.125f32.powi(2));
        assert!(demo.len() <= ant.horizon() + 1);
        assert!(demo.iter().all(|s| ant.is_valid_generator_state(s)));
        // Measured: 105 of the gait's 113 positions; the 8 left out are in the corners.
        assert!(demo.len() >= 100, "{} states", demo.len());
        // Without torques the ant does not travel.
        let mut idle = MazeAnt::default();
        idle.reset(None);
        for _ in 0..50 {
            idle.step(&[0.0; NUM_JOINTS]).unwrap();
        }
        let e = idle.torso_xy();
        assert!(((e[0] - 0.125).powi(2) + (e[1] - 0.875).powi(2)).sqrt() * 8.0 < 0.3);
    }

    #[test]
    fn the_progress_reward_pays_the_metres_gained_along_the_route() {
        let mut ant = MazeAnt::new(MazeAntConfig {
            reward: MazeAntReward::Progress,
            ..MazeAntConfig::default()
        })
        .unwrap();
        let mut obs = ant.reset(Some(0));
        let (start, mut total) = (route_progress(ant.torso_xy()), 0.0f32);
        for t in 0..40 {
            let out = ant.step(&scripted(&ant, &obs, t)).unwrap();
            total += out.reward;
            obs = out.observation;
        }
        let gained = (route_progress(ant.torso_xy()) - start) * ant.config().scale;
        assert!(gained > 2.0, "the gait walks: {gained} m");
        assert!((total - gained).abs() < 1e-3, "{total} vs {gained}");
        assert_eq!(route_progress([0.125, 0.875]), 0.0);
        assert!((route_progress([0.875, 0.875]) - 2.25).abs() < 1e-6);
        assert!((route_progress([0.5, 0.1]) - 1.125).abs() < 1e-6);
        assert_eq!(route_point(1.125), [0.5, 0.125]);
    }

    #[test]
    fn an_ant_thrown_at_a_wall_does_not_pass_through_it() {
        let mut ant = MazeAnt::default();
        // Left corridor, 1 m from the hanging wall at x = 0.25 (2 m), flying at it at 10 m/s:
        // without the wall it would land about 4 m further on, at x ≈ 0.6.
        ant.set_generator_state(&[0.125, 0.5]).unwrap();
        let mut s = ant.state();
        s[2] = 0.6;
        s[15] = 10.0;
        ant.set_state(&s).unwrap();
        let (mut max_x, r) = (0.0f32, ant.torso_radius_normalised());
        let mut x = 0.0;
        for t in 0..50 {
            let obs = ant.step(&[0.0; NUM_JOINTS]).unwrap().observation;
            x = obs[27];
            max_x = max_x.max(x);
            // The impact may dent the contact (measured: 6 cm of the 25 cm radius, at 10 m/s),
            // never more than half the torso.
            assert!(x < 0.25 - 0.5 * r, "step {t}: torso centre at x = {x}");
            assert!(obs.iter().all(|v| v.is_finite()));
        }
        assert!(max_x > 0.15, "the ant reached the wall: max x {max_x}");
        let dent_m = (max_x - (0.25 - r)) * ant.config().scale;
        eprintln!("thrown at a wall at 10 m/s: the deepest dent {dent_m} m");
        assert!(
            x < 0.25 - r + 1e-3,
            "the ant rests outside the wall: x = {x}"
        );
        // Leaning on the wall, the ant is in a state it can be set to.
        let leaning = ant.state();
        let mut other = MazeAnt::default();
        assert_eq!(other.set_state(&leaning), Ok(()));
        let back = other.state();
        // The same state (the quaternion renormalised on the way in).
        assert!(
            back.iter().zip(&leaning).all(|(a, b)| (a - b).abs() < 1e-5),
            "{back:?}"
        );
        // The same state moved further in: its torso WALL_TOLERANCE past the wall's surface
        // is refused (its legs, which touch first, are then in the wall too).
        let tol = WALL_TOLERANCE / ant.config().scale;
        let mut deeper = leaning.clone();
        deeper[0] = 0.25 - r + 1.1 * tol;
        assert!(matches!(
            other.set_state(&deeper),
            Err(InvalidState::InsideWall { .. } | InvalidState::LimbInWall { .. })
        ));
        // The default posture where its legs would cross the wall, though its torso clears
        // it by 0.2 m, is refused (a leg started in a wall is thrown out by the contact
        // solver: see `no_accepted_start_is_thrown_out_of_the_field`).
        let near = 0.25 - (TORSO_RADIUS + 0.2) / ant.config().scale;
        assert!(matches!(
            other.set_generator_state(&[near, 0.5]),
            Err(InvalidState::LimbInWall { .. })
        ));
        assert!(other.set_generator_state(&[0.125, 0.5]).is_ok());
    }

    /// From any position `set_generator_state` accepts (the default posture, anywhere in the
    /// U), random full-gear torques never carry the ant out of the field. Before limbs were
    /// checked against the walls, a start 0.26 m from the border with its legs in the wall was
    /// thrown 10 m out within 6 steps, and GENE's buffers filled with such positions.
    #[test]
    fn no_accepted_start_is_thrown_out_of_the_field() {
        let mut ant = MazeAnt::default();
        let mut rng = seeded_rng(5);
        let (mut tried, mut refused) = (0, 0);
        // Positions within 0.1 (0.8 m) of the left border or of the hanging wall's left face,
        // where a default posture's legs may reach into the wall.
        for draw in 0..2000 {
            if tried == 60 {
                break;
            }
            let u = 0.5 * uniform_signed(&mut rng) + 0.5;
            let x = 0.1 * u;
            let x = if draw % 2 == 0 { x } else { 0.25 - x };
            let y = 0.3 + 0.6 * (0.5 * uniform_signed(&mut rng) + 0.5);
            let s = [x, y];
            if ant.set_generator_state(&s).is_err() {
                refused += 1;
                continue;
            }
            tried += 1;
            for t in 0..60 {
                let out = ant.step(&random_action(&mut rng)).unwrap();
                let [x, y] = ant.torso_xy();
                assert!(
                    (0.0..=1.0).contains(&x) && (0.0..=1.0).contains(&y),
                    "start {s:?}, step {t}: torso at ({x}, {y})"
                );
                if out.terminated || out.truncated {
                    break;
                }
            }
        }
        assert!(
            tried == 60 && refused > 0,
            "{tried} tried, {refused} refused"
        );
    }

    /// 10^4 physics steps (667 control steps of 15) of uniform random torques at full gear:
    /// nothing non-finite, no joint past its limit by more than 0.1 rad, the torso never in
    /// a wall and every limb inside the field.
    #[test]
    fn ten_thousand_random_torque_steps_stay_finite_within_limits_and_out_of_walls() {
        let mut ant = MazeAnt::default();
        ant.reset(Some(1));
        let mut rng = seeded_rng(2);
        let steps = 10_000usize.div_ceil(ant.config().substeps);
        let (mut worst, mut nearest) = (0.0f32, f32::INFINITY);
        for t in 0..steps {
            let out = ant.step(&random_action(&mut rng)).unwrap();
            let o = &out.observation;
            assert!(o.iter().all(|v| v.is_finite()), "step {t}: {o:?}");
            for j in 0..NUM_JOINTS {
                let [lo, hi] = if j % 2 == 0 { HIP_RANGE } else { ANKLE_RANGE };
                worst = worst.max(lo - o[5 + j]).max(o[5 + j] - hi);
            }
            let [x, y] = ant.torso_xy();
            for w in ant.walls() {
                let (cx, cy) = (x.clamp(w.x0, w.x1), y.clamp(w.y0, w.y1));
                nearest = nearest.min(((cx - x).powi(2) + (cy - y).powi(2)).sqrt());
            }
            nearest = nearest.min(x).min(y).min(1.0 - x).min(1.0 - y);
            for leg in ant.legs_xy() {
                for p in leg {
                    assert!(
                        p.iter().all(|v| (-0.01..=1.01).contains(v)),
                        "step {t}: {p:?}"
                    );
                }
            }
            if out.terminated || out.truncated {
                ant.reset(None);
            }
        }
        let r = ant.torso_radius_normalised();
        eprintln!("random torques: worst limit excess {worst} rad, nearest wall {nearest} (r {r})");
        assert!(worst < 0.1, "joint limits gave way by {worst} rad");
        assert!(
            nearest > 0.5 * r,
            "the torso sank into a wall: {nearest} vs radius {r}"
        );
    }

    #[test]
    fn same_seed_gives_bit_identical_trajectories_and_seeds_matter() {
        let run = |seed: u64| {
            let mut ant = MazeAnt::new(MazeAntConfig {
                reset_noise: 0.1,
                ..MazeAntConfig::default()
            })
            .unwrap();
            let mut rng = seeded_rng(3);
            let mut bits = Vec::new();
            for _ in 0..2 {
                ant.reset(Some(seed));
                for _ in 0..60 {
                    let out = ant.step(&random_action(&mut rng)).unwrap();
                    bits.extend(out.observation.iter().map(|v| v.to_bits()));
                }
            }
            bits
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }
}
