//! Scenarios: what a world is made of (vortex cores, obstacles, start, goal, vessel
//! constants), how the authors' generator places them (SPEC section 1), the training
//! curriculum and the paper's test setting.
//!
//! The types mirror the authors' `episode_data()` layout field for field, so that a scenario
//! read from their JSON and written back loses nothing ([`crate::scenario_file`]).

use core::f64::consts::{FRAC_PI_4, PI, TAU};
use core::fmt;

use crate::action::{ACCELERATIONS, TURN_RATES};
use crate::numpy_rng::{RandomState, SeedOutOfRange};
use crate::rng::Rng;

/// Number of sonar beams the observation has room for.
pub use eddy_core::N_BEAMS;

/// Most sub-steps per action a scenario may ask for ([`Scenario::validate`]): the world keeps
/// each action's sub-step trajectory, so `N` bounds memory and time per action (the paper
/// uses 5 and 10; `N` = 4,294,967,295 from a file aborted on a 64 GiB allocation).
pub const MAX_SUBSTEPS: u32 = 10_000;

/// Tries the authors' generator makes for each of: the start/goal pair, the cores, the
/// obstacles.
pub const PLACEMENT_TRIES: u32 = 500;

/// One Rankine vortex core.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Core {
    /// Centre x in metres.
    pub x: f64,
    /// Centre y in metres.
    pub y: f64,
    /// Spin direction (the authors store it as 0/1).
    pub clockwise: bool,
    /// Circulation Gamma = 2 pi r0 v_edge in m^2/s.
    pub gamma: f64,
}

/// One circular obstacle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    /// Centre x in metres.
    pub x: f64,
    /// Centre y in metres.
    pub y: f64,
    /// Radius in metres.
    pub r: f64,
}

/// The environment half of a scenario (`episode_data()["env"]`).
#[derive(Clone, Debug, PartialEq)]
pub struct EnvConfig {
    /// The seed the scenario was drawn with (informative only: nothing is re-drawn from it).
    pub seed: u64,
    /// Map width in metres (x in `[0, width]`).
    pub width: f64,
    /// Map height in metres (y in `[0, height]`).
    pub height: f64,
    /// Vortex core radius r0 in metres (the authors' `r`).
    pub core_radius: f64,
    /// Same-spin rule of `check_core`: the largest speed allowed where two currents meet, m/s.
    pub v_rel_max: f64,
    /// Opposite-spin rule of `check_core`: the largest allowed ratio of the stronger core's speed
    /// at the weaker core's edge to the weaker core's edge speed.
    pub p: f64,
    /// Range of the edge speed v_edge in m/s, `[low, high)`.
    pub v_range: [f64; 2],
    /// Range of obstacle radii in metres, `[low, high)`.
    pub obs_r_range: [f64; 2],
    /// Clear radius around start and goal in metres (no core or obstacle within it + its radius).
    pub clear_r: f64,
    /// Start position.
    pub start: [f64; 2],
    /// Goal position.
    pub goal: [f64; 2],
    /// Distance to the goal counted as reached, metres.
    pub goal_dis: f64,
    /// Reward added at every action.
    pub timestep_penalty: f64,
    /// Reward added on collision.
    pub collision_penalty: f64,
    /// Reward added on reaching the goal.
    pub goal_reward: f64,
    /// Discount factor of the task (informative: the simulator does not use it).
    pub discount: f64,
    /// Vortex cores, in the order the flow sum breaks distance ties.
    pub cores: Vec<Core>,
    /// Obstacles, in the order the compat sonar scans them.
    pub obstacles: Vec<Obstacle>,
}

impl Default for EnvConfig {
    /// The authors' constants, start (5, 5), goal (45, 45), no cores, no obstacles, seed 0.
    fn default() -> Self {
        EnvConfig {
            seed: 0,
            width: 50.0,
            height: 50.0,
            core_radius: 0.5,
            v_rel_max: 1.0,
            p: 0.8,
            v_range: [5.0, 10.0],
            obs_r_range: [1.0, 3.0],
            clear_r: 10.0,
            start: [5.0, 5.0],
            goal: [45.0, 45.0],
            goal_dis: 2.0,
            timestep_penalty: -1.0,
            collision_penalty: -50.0,
            goal_reward: 100.0,
            discount: 0.99,
            cores: Vec::new(),
            obstacles: Vec::new(),
        }
    }
}

/// The sonar constants (`episode_data()["robot"]["sonar"]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SonarConfig {
    /// Beam range in metres.
    pub range: f64,
    /// Total spread of the beams in radians (the beams are `angle / (num_beams - 1)` apart).
    pub angle: f64,
    /// Number of beams; the simulator requires [`N_BEAMS`].
    pub num_beams: u64,
}

impl Default for SonarConfig {
    /// 11 beams over 120 degrees, 10 m.
    fn default() -> Self {
        SonarConfig { range: 10.0, angle: 2.0 * PI / 3.0, num_beams: N_BEAMS as u64 }
    }
}

/// The vessel half of a scenario (`episode_data()["robot"]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotConfig {
    /// Sub-step length in seconds.
    pub dt: f64,
    /// Sub-steps per action (the authors' `N`: 10 in training, 5 in the paper's tests).
    pub n_substeps: u32,
    /// Hull length in metres (informative: the vessel is a point).
    pub length: f64,
    /// Hull width in metres (informative).
    pub width: f64,
    /// Collision radius in metres.
    pub r: f64,
    /// Largest forward speed in m/s; the speed is clipped to `[0, max_speed]`.
    pub max_speed: f64,
    /// Accelerations in m/s^2 by `a_index`.
    pub a: [f64; 3],
    /// Turn rates in rad/s by `w_index`.
    pub w: [f64; 3],
    /// Heading at reset, radians (used as given: the authors do not wrap it at reset).
    pub init_theta: f64,
    /// Forward speed at reset, m/s.
    pub init_speed: f64,
    /// Sonar constants.
    pub sonar: SonarConfig,
}

impl Default for RobotConfig {
    /// The authors' vessel with N = 10, heading pi/4 and speed 0 at reset.
    fn default() -> Self {
        RobotConfig {
            dt: 0.1,
            n_substeps: 10,
            length: 1.0,
            width: 0.5,
            r: 0.8,
            max_speed: 2.0,
            a: ACCELERATIONS,
            w: TURN_RATES,
            init_theta: FRAC_PI_4,
            init_speed: 0.0,
            sonar: SonarConfig::default(),
        }
    }
}

/// Everything needed to run one episode: the authors' `episode_data()` plus the boundary flag.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Scenario {
    /// The environment.
    pub env: EnvConfig,
    /// The vessel.
    pub robot: RobotConfig,
    /// Leaving `[0, width] x [0, height]` ends the episode (the paper's tests); `false` in
    /// training and in the authors' `eval_config.json`, which has no such flag.
    pub set_boundary: bool,
    /// The scenario's name where its file gives one (the key `env_7` of `eval_config.json`).
    pub label: Option<String>,
    /// Other fields of the scenario's record (`index`, `test_case`, ...), written back as read.
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// A scenario that the simulator cannot run, with the field at fault.
#[derive(Clone, Debug, PartialEq)]
pub struct InvalidScenario {
    /// The field, as a path inside the scenario record (`env.obstacles.r[2]`).
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl fmt::Display for InvalidScenario {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.reason)
    }
}

impl std::error::Error for InvalidScenario {}

pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> InvalidScenario {
    InvalidScenario { field: field.into(), reason: reason.into() }
}

/// The largest magnitude [`Scenario::validate`] accepts for any number of a scenario
/// (lengths, positions, speeds, accelerations, turn rates, circulations, rewards): the
/// authors' worlds use at most a few hundred. With it, and [`MIN_POSITIVE`] for the numbers
/// the world divides by, every intermediate of a step stays far inside f64 (RELIABILITY.md, S4).
pub const MAX_MAGNITUDE: f64 = 1e6;
/// The smallest value [`Scenario::validate`] accepts where a number must be positive (the
/// world divides by `max_speed` and the core radius).
pub const MIN_POSITIVE: f64 = 1e-6;
/// The longest sub-step [`Scenario::validate`] accepts, seconds (the authors': 0.05).
pub const MAX_DT: f64 = 10.0;

pub(crate) fn finite(field: &str, value: f64) -> Result<(), InvalidScenario> {
    if !value.is_finite() {
        Err(invalid(field, format!("must be finite, is {value}")))
    } else if value.abs() > MAX_MAGNITUDE {
        Err(invalid(field, format!("must be at most {MAX_MAGNITUDE:e} in magnitude, is {value:e}")))
    } else {
        Ok(())
    }
}

pub(crate) fn positive(field: &str, value: f64) -> Result<(), InvalidScenario> {
    if !(value.is_finite() && value > 0.0) {
        Err(invalid(field, format!("must be finite and > 0, is {value}")))
    } else if value < MIN_POSITIVE {
        Err(invalid(field, format!("must be at least {MIN_POSITIVE:e}, is {value:e}")))
    } else {
        finite(field, value)
    }
}

pub(crate) fn non_negative(field: &str, value: f64) -> Result<(), InvalidScenario> {
    if value.is_finite() && value >= 0.0 {
        finite(field, value)
    } else {
        Err(invalid(field, format!("must be finite and >= 0, is {value}")))
    }
}

/// The [`Water`] of an `env` block with these fields (one vessel's `Env`, many vessels'
/// `MultiEnv`).
macro_rules! water_of {
    ($e:expr) => {
        $crate::scenario::Water {
            width: $e.width,
            height: $e.height,
            core_radius: $e.core_radius,
            v_rel_max: $e.v_rel_max,
            p: $e.p,
            v_range: $e.v_range,
            obs_r_range: $e.obs_r_range,
            clear_r: $e.clear_r,
            cores: &$e.cores,
            obstacles: &$e.obstacles,
        }
    };
}
pub(crate) use water_of;

/// The water's numbers that one vessel's and many vessels' scenarios share (`env.*`),
/// checked with the same bounds ([`Scenario::validate`]).
pub(crate) struct Water<'a> {
    pub(crate) width: f64,
    pub(crate) height: f64,
    pub(crate) core_radius: f64,
    pub(crate) v_rel_max: f64,
    pub(crate) p: f64,
    pub(crate) v_range: [f64; 2],
    pub(crate) obs_r_range: [f64; 2],
    pub(crate) clear_r: f64,
    pub(crate) cores: &'a [Core],
    pub(crate) obstacles: &'a [Obstacle],
}

impl Water<'_> {
    /// Map size and core radius positive, the generator's numbers finite, every core's centre
    /// finite and its circulation `>= 0`, every obstacle's centre finite and radius positive.
    pub(crate) fn validate(&self) -> Result<(), InvalidScenario> {
        positive("env.width", self.width)?;
        positive("env.height", self.height)?;
        positive("env.r", self.core_radius)?;
        finite("env.v_rel_max", self.v_rel_max)?;
        finite("env.p", self.p)?;
        for (i, v) in self.v_range.iter().enumerate() {
            finite(&format!("env.v_range[{i}]"), *v)?;
        }
        for (i, v) in self.obs_r_range.iter().enumerate() {
            finite(&format!("env.obs_r_range[{i}]"), *v)?;
        }
        finite("env.clear_r", self.clear_r)?;
        for (i, c) in self.cores.iter().enumerate() {
            finite(&format!("env.cores.positions[{i}][0]"), c.x)?;
            finite(&format!("env.cores.positions[{i}][1]"), c.y)?;
            non_negative(&format!("env.cores.Gamma[{i}]"), c.gamma)?;
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            finite(&format!("env.obstacles.positions[{i}][0]"), o.x)?;
            finite(&format!("env.obstacles.positions[{i}][1]"), o.y)?;
            positive(&format!("env.obstacles.r[{i}]"), o.r)?;
        }
        Ok(())
    }
}

impl Scenario {
    /// Checks what the simulator relies on: every number finite and at most
    /// [`MAX_MAGNITUDE`] in magnitude, lengths, radii and time steps at least
    /// [`MIN_POSITIVE`], the sub-step at most [`MAX_DT`], at least one sub-step, exactly
    /// [`N_BEAMS`] sonar beams. After this check no step of the world can produce a NaN or an
    /// infinity from the scenario's numbers (the speed is clamped to `[0, max_speed]`, the
    /// resistance is at most 1e12, the flow of one core at most 1.6e11 m/s).
    pub fn validate(&self) -> Result<(), InvalidScenario> {
        let e = &self.env;
        water_of!(e).validate()?;
        for (i, v) in e.start.iter().enumerate() {
            finite(&format!("env.start[{i}]"), *v)?;
        }
        for (i, v) in e.goal.iter().enumerate() {
            finite(&format!("env.goal[{i}]"), *v)?;
        }
        finite("env.goal_dis", e.goal_dis)?;
        finite("env.timestep_penalty", e.timestep_penalty)?;
        finite("env.collision_penalty", e.collision_penalty)?;
        finite("env.goal_reward", e.goal_reward)?;
        finite("env.discount", e.discount)?;
        let r = &self.robot;
        positive("robot.dt", r.dt)?;
        if r.dt > MAX_DT {
            return Err(invalid("robot.dt", format!("must be at most {MAX_DT}, is {}", r.dt)));
        }
        if r.n_substeps == 0 {
            return Err(invalid("robot.N", "must be at least 1"));
        }
        if r.n_substeps > MAX_SUBSTEPS {
            return Err(invalid("robot.N", format!("must be at most {MAX_SUBSTEPS}, is {}", r.n_substeps)));
        }
        finite("robot.length", r.length)?;
        finite("robot.width", r.width)?;
        non_negative("robot.r", r.r)?;
        positive("robot.max_speed", r.max_speed)?;
        for (i, v) in r.a.iter().enumerate() {
            finite(&format!("robot.a[{i}]"), *v)?;
        }
        for (i, v) in r.w.iter().enumerate() {
            finite(&format!("robot.w[{i}]"), *v)?;
        }
        finite("robot.init_theta", r.init_theta)?;
        non_negative("robot.init_speed", r.init_speed)?;
        positive("robot.sonar.range", r.sonar.range)?;
        finite("robot.sonar.angle", r.sonar.angle)?;
        if r.sonar.num_beams != N_BEAMS as u64 {
            return Err(invalid(
                "robot.sonar.num_beams",
                format!("must be {N_BEAMS} (the observation has 11 beams), is {}", r.sonar.num_beams),
            ));
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Placement rules (the authors' check_core / check_obstacle).
// ---------------------------------------------------------------------------------------

pub(crate) fn distance(ax: f64, ay: f64, bx: f64, by: f64) -> f64 {
    let dx = ax - bx;
    let dy = ay - by;
    (dx * dx + dy * dy).sqrt()
}

/// The authors' rule between a placed core and a candidate (`check_core`'s loop body, the
/// same in their single- and multi-vessel code), at centre distance `dis` (plain
/// `sqrt(dx dx + dy dy)`): same spin -> refused if `dis < Gamma_i/(2 pi v_rel_max) +
/// Gamma_j/(2 pi v_rel_max)`; opposite spin -> refused if `Gl/(2 pi (dis - 2 r0)) > p *
/// Gs/(2 pi r0)` with Gl, Gs the larger and smaller circulation.
///
/// As the authors' formula, literally: opposite-spin cores less than `2 r0` apart give a
/// negative "speed" and are accepted (a quirk kept for their scenario distribution); exactly
/// `2 r0` apart, IEEE division gives +inf and they are refused. Written as negated refusals,
/// so that a NaN (a non-finite scenario) is accepted as their code accepts it.
#[allow(clippy::neg_cmp_op_on_partial_ord, reason = "the authors' refusal tests, NaN included")]
pub(crate) fn cores_compatible(placed: &Core, core: &Core, r0: f64, v_rel_max: f64, p: f64) -> bool {
    let dis = distance(placed.x, placed.y, core.x, core.y);
    if placed.clockwise == core.clockwise {
        let boundary_i = placed.gamma / (2.0 * PI * v_rel_max);
        let boundary_j = core.gamma / (2.0 * PI * v_rel_max);
        !(dis < boundary_i + boundary_j)
    } else {
        let gamma_l = placed.gamma.max(core.gamma);
        let gamma_s = placed.gamma.min(core.gamma);
        let v_1 = gamma_l / (2.0 * PI * (dis - 2.0 * r0));
        let v_2 = gamma_s / (2.0 * PI * r0);
        !(v_1 > p * v_2)
    }
}

impl EnvConfig {
    /// The authors' `check_core`: may `core` join the cores placed so far (`self.cores`)?
    ///
    /// - inside the map by r0 (`x - r0 >= 0`, `x + r0 <= width`, same for y; the authors
    ///   compare y with the width, the same number on their square map);
    /// - at least `r0 + clear_r` from start and from goal;
    /// - against every placed core i at centre distance `dis`: same spin -> reject if
    ///   `dis < Gamma_i/(2 pi v_rel_max) + Gamma_j/(2 pi v_rel_max)`; opposite spin -> reject
    ///   if `Gl/(2 pi (dis - 2 r0)) > p * Gs/(2 pi r0)` with Gl, Gs the larger and smaller
    ///   circulation.
    ///
    /// As the authors' formula, literally: opposite-spin cores less than `2 r0` apart give a
    /// negative "speed" and are accepted; exactly `2 r0` apart, IEEE division gives +inf and
    /// they are refused. Needed to reproduce the authors' streams ([`Stream::Paper`]).
    pub fn accepts_core(&self, core: &Core) -> bool {
        let r0 = self.core_radius;
        if core.x - r0 < 0.0 || core.x + r0 > self.width {
            return false;
        }
        if core.y - r0 < 0.0 || core.y + r0 > self.height {
            return false;
        }
        let clear = r0 + self.clear_r;
        if distance(core.x, core.y, self.start[0], self.start[1]) < clear
            || distance(core.x, core.y, self.goal[0], self.goal[1]) < clear
        {
            return false;
        }
        self.cores.iter().all(|placed| cores_compatible(placed, core, r0, self.v_rel_max, self.p))
    }

    /// The authors' `check_obstacle`: may `obs` join the obstacles placed so far?
    ///
    /// Inside the map by its radius; at least `r + clear_r` from start and goal; centre
    /// distance to every core `> r0 + r`; to every placed obstacle `> r_i + r`.
    pub fn accepts_obstacle(&self, obs: &Obstacle) -> bool {
        if obs.x - obs.r < 0.0 || obs.x + obs.r > self.width {
            return false;
        }
        if obs.y - obs.r < 0.0 || obs.y + obs.r > self.height {
            return false;
        }
        let clear = obs.r + self.clear_r;
        if distance(obs.x, obs.y, self.start[0], self.start[1]) < clear
            || distance(obs.x, obs.y, self.goal[0], self.goal[1]) < clear
        {
            return false;
        }
        if self.cores.iter().any(|c| distance(c.x, c.y, obs.x, obs.y) <= self.core_radius + obs.r) {
            return false;
        }
        !self.obstacles.iter().any(|o| distance(o.x, o.y, obs.x, obs.y) <= o.r + obs.r)
    }
}

// ---------------------------------------------------------------------------------------
// Generation.
// ---------------------------------------------------------------------------------------

/// Where start and goal come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StartGoal {
    /// Given positions (the paper's tests and the training evaluation: (5, 5) -> (45, 45)).
    Fixed {
        /// Start position.
        start: [f64; 2],
        /// Goal position.
        goal: [f64; 2],
    },
    /// The authors' `reset_start_and_goal`: up to 500 pairs drawn from `U[2, 48]^2` each,
    /// keeping the farthest apart so far, until its distance exceeds `min_distance`.
    Random {
        /// The distance the pair should exceed, metres.
        min_distance: f64,
    },
}

/// Where the vessel's state at reset comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InitialState {
    /// Given heading (radians) and forward speed (m/s).
    Fixed {
        /// Heading in radians.
        heading: f64,
        /// Forward speed in m/s.
        speed: f64,
    },
    /// Training: heading ~ U[0, 2 pi), speed ~ U[0, max_speed).
    Random,
}

/// What to generate: counts, start/goal rule, initial state, sub-steps, boundary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GenerationParams {
    /// Vortex cores wanted (fewer if 500 tries do not place them).
    pub num_cores: usize,
    /// Obstacles wanted (fewer if 500 tries do not place them).
    pub num_obstacles: usize,
    /// Start and goal.
    pub start_goal: StartGoal,
    /// Vessel state at reset.
    pub initial_state: InitialState,
    /// Sub-steps per action.
    pub n_substeps: u32,
    /// Whether leaving the map ends the episode.
    pub set_boundary: bool,
}

/// The paper's two test cases (SPEC section 7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TestCase {
    /// 4 cores, 6 obstacles.
    Tc1,
    /// 8 cores, 10 obstacles.
    Tc2,
}

/// Start of the paper's tests and of the training evaluation.
pub const PAPER_START: [f64; 2] = [5.0, 5.0];
/// Goal of the paper's tests and of the training evaluation.
pub const PAPER_GOAL: [f64; 2] = [45.0, 45.0];
/// Heading at reset in the paper's tests (pi/4).
pub const PAPER_HEADING: f64 = FRAC_PI_4;
/// Sub-steps per action in the paper's tests (0.5 s per action).
pub const PAPER_N_SUBSTEPS: u32 = 5;
/// Sub-steps per action in training (1.0 s per action).
pub const TRAINING_N_SUBSTEPS: u32 = 10;

impl GenerationParams {
    /// The paper's test setting: start (5, 5), goal (45, 45), heading pi/4, speed 0, N = 5,
    /// boundary on; TC1 4 cores / 6 obstacles, TC2 8 / 10.
    pub fn paper_test(case: TestCase) -> Self {
        let (num_cores, num_obstacles) = match case {
            TestCase::Tc1 => (4, 6),
            TestCase::Tc2 => (8, 10),
        };
        GenerationParams {
            num_cores,
            num_obstacles,
            start_goal: StartGoal::Fixed { start: PAPER_START, goal: PAPER_GOAL },
            initial_state: InitialState::Fixed { heading: PAPER_HEADING, speed: 0.0 },
            n_substeps: PAPER_N_SUBSTEPS,
            set_boundary: true,
        }
    }

    /// Training episodes at `total_steps` environment steps so far: the curriculum stage's
    /// counts and start-goal distance, random start/goal, random initial state, N = 10,
    /// no boundary.
    pub fn training(total_steps: u64) -> Self {
        let stage = CurriculumStage::at(total_steps);
        GenerationParams {
            num_cores: stage.num_cores,
            num_obstacles: stage.num_obstacles,
            start_goal: StartGoal::Random { min_distance: stage.min_start_goal_dis },
            initial_state: InitialState::Random,
            n_substeps: TRAINING_N_SUBSTEPS,
            set_boundary: false,
        }
    }

    /// The training-time evaluation scenarios (SPEC section 6): start (5, 5), goal (45, 45),
    /// random initial heading and speed, N = 10, no boundary.
    pub fn training_evaluation(num_cores: usize, num_obstacles: usize) -> Self {
        GenerationParams {
            num_cores,
            num_obstacles,
            start_goal: StartGoal::Fixed { start: PAPER_START, goal: PAPER_GOAL },
            initial_state: InitialState::Random,
            n_substeps: TRAINING_N_SUBSTEPS,
            set_boundary: false,
        }
    }
}

/// One stage of the training curriculum (the paper's Table I).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurriculumStage {
    /// First total training step of the stage.
    pub from_step: u64,
    /// Vortex cores per scenario.
    pub num_cores: usize,
    /// Obstacles per scenario.
    pub num_obstacles: usize,
    /// Distance the random start-goal pair should exceed, metres.
    pub min_start_goal_dis: f64,
}

/// The curriculum of the authors' `training_schedule.json`.
pub const CURRICULUM: [CurriculumStage; 3] = [
    CurriculumStage { from_step: 0, num_cores: 4, num_obstacles: 6, min_start_goal_dis: 30.0 },
    CurriculumStage { from_step: 1_000_000, num_cores: 6, num_obstacles: 8, min_start_goal_dis: 35.0 },
    CurriculumStage { from_step: 2_000_000, num_cores: 8, num_obstacles: 10, min_start_goal_dis: 40.0 },
];

impl CurriculumStage {
    /// The stage in force after `total_steps` training steps: the last stage whose
    /// `from_step <= total_steps` (the authors' `len(diffs[diffs <= 0]) - 1`), the last stage
    /// also beyond 3M steps.
    pub fn at(total_steps: u64) -> CurriculumStage {
        let mut stage = CURRICULUM[0];
        for s in CURRICULUM {
            if s.from_step <= total_steps {
                stage = s;
            }
        }
        stage
    }
}

/// The two kinds of draw the scenario generator makes: eddy-sim's own [`Rng`] and numpy's
/// legacy [`RandomState`] (the authors' stream) both provide them.
pub trait ScenarioDraws {
    /// A uniform draw from `[low, high)`, `low + (high - low) * u`.
    fn uniform(&mut self, low: f64, high: f64) -> f64;
    /// A fair coin (the authors' `binomial(1, 0.5)`): the spin of a core.
    fn coin(&mut self) -> bool;
}

impl ScenarioDraws for Rng {
    fn uniform(&mut self, low: f64, high: f64) -> f64 {
        Rng::uniform(self, low, high)
    }
    fn coin(&mut self) -> bool {
        Rng::coin(self)
    }
}

impl ScenarioDraws for RandomState {
    fn uniform(&mut self, low: f64, high: f64) -> f64 {
        RandomState::uniform(self, low, high)
    }
    fn coin(&mut self) -> bool {
        self.binomial_half()
    }
}

/// Draws one scenario with the authors' placement procedure, in their order of draws:
/// start/goal pairs (if random), then cores (centre x, centre y, spin, edge speed per try),
/// then obstacles (centre x, centre y, radius per try), then the initial state (heading,
/// speed; if random). Each of the three placements makes at most [`PLACEMENT_TRIES`] tries
/// and keeps fewer items when they run out (no retry: the stream simply goes on).
/// `env.seed` is left at 0; [`generate_episode`] and [`test_case_scenarios`] record it.
pub fn generate_scenario<R: ScenarioDraws>(params: &GenerationParams, rng: &mut R) -> Scenario {
    let mut env = EnvConfig::default();
    let mut robot = RobotConfig { n_substeps: params.n_substeps, ..RobotConfig::default() };

    match params.start_goal {
        StartGoal::Fixed { start, goal } => {
            env.start = start;
            env.goal = goal;
        }
        StartGoal::Random { min_distance } => {
            let (lo_x, hi_x) = (2.0, env.width - 2.0);
            let (lo_y, hi_y) = (2.0, env.height - 2.0);
            let mut max_dist = 0.0;
            for _ in 0..PLACEMENT_TRIES {
                let start = [rng.uniform(lo_x, hi_x), rng.uniform(lo_y, hi_y)];
                let goal = [rng.uniform(lo_x, hi_x), rng.uniform(lo_y, hi_y)];
                let d = distance(goal[0], goal[1], start[0], start[1]);
                if d > max_dist {
                    max_dist = d;
                    env.start = start;
                    env.goal = goal;
                }
                if max_dist > min_distance {
                    break;
                }
            }
        }
    }

    if params.num_cores > 0 {
        for _ in 0..PLACEMENT_TRIES {
            let x = rng.uniform(0.0, env.width);
            let y = rng.uniform(0.0, env.height);
            let clockwise = rng.coin();
            let v_edge = rng.uniform(env.v_range[0], env.v_range[1]);
            let core = Core { x, y, clockwise, gamma: 2.0 * PI * env.core_radius * v_edge };
            if env.accepts_core(&core) {
                env.cores.push(core);
                if env.cores.len() == params.num_cores {
                    break;
                }
            }
        }
    }

    if params.num_obstacles > 0 {
        for _ in 0..PLACEMENT_TRIES {
            let x = rng.uniform(5.0, env.width - 5.0);
            let y = rng.uniform(5.0, env.height - 5.0);
            let r = rng.uniform(env.obs_r_range[0], env.obs_r_range[1]);
            let obs = Obstacle { x, y, r };
            if env.accepts_obstacle(&obs) {
                env.obstacles.push(obs);
                if env.obstacles.len() == params.num_obstacles {
                    break;
                }
            }
        }
    }

    match params.initial_state {
        InitialState::Fixed { heading, speed } => {
            robot.init_theta = heading;
            robot.init_speed = speed;
        }
        InitialState::Random => {
            robot.init_theta = rng.uniform(0.0, TAU);
            robot.init_speed = rng.uniform(0.0, robot.max_speed);
        }
    }

    Scenario { env, robot, set_boundary: params.set_boundary, label: None, extra: serde_json::Map::new() }
}

/// Scenario `episode` of the run seeded with `seed`, drawn from [`Rng::for_episode`]: the same
/// `(seed, episode)` gives the same scenario bits whatever else is generated, in any order or
/// thread. Records `env.seed = seed` and `extra["episode"] = episode`.
pub fn generate_episode(params: &GenerationParams, seed: u64, episode: u64) -> Scenario {
    let mut rng = Rng::for_episode(seed, episode);
    let mut scenario = generate_scenario(params, &mut rng);
    scenario.env.seed = seed;
    scenario.extra.insert("episode".to_owned(), serde_json::Value::from(episode));
    scenario
}

/// The first `episodes` scenarios of `params` from `stream` seeded with `seed`, unlabelled:
/// [`Stream::Fresh`] draws them one after the other from one numpy `RandomState(seed)` (the
/// authors' generator and stream, as their code draws any counts), [`Stream::Eddy`] scenario
/// `i` is [`generate_episode`]`(params, seed, i)`. [`Stream::Paper`] is refused
/// ([`StreamError::PaperCounts`]): it is defined for the two test cases only
/// ([`test_case_scenarios`]). With the paper's test counts these are the test case's scenarios
/// of [`test_case_scenarios`] but for the extra fields it records.
pub fn stream_scenarios(
    params: &GenerationParams,
    stream: Stream,
    seed: u64,
    episodes: usize,
) -> Result<Vec<Scenario>, StreamError> {
    match stream {
        Stream::Eddy => Ok((0..episodes).map(|i| generate_episode(params, seed, i as u64)).collect()),
        Stream::Fresh => {
            let mut rs = RandomState::from_u64(seed).map_err(StreamError::Seed)?;
            Ok((0..episodes)
                .map(|_| {
                    let mut s = generate_scenario(params, &mut rs);
                    s.env.seed = seed;
                    s
                })
                .collect())
        }
        Stream::Paper => Err(StreamError::PaperCounts),
    }
}

/// Resets per test case in the authors' `run_experiments.py` (and so the most scenarios the
/// paper stream has per case).
pub const PAPER_RESETS_PER_CASE: usize = 500;

/// Where the test cases' scenarios come from (`eddy-sim --stream`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stream {
    /// The paper's own: one numpy `RandomState(seed)` for both test cases, as the authors'
    /// `run_experiments.py` uses it (Test Case 2 first, on the same env objects): Test Case 2
    /// scenario i is reset i, Test Case 1 scenario i is reset 500 + i. At most 500 per case.
    Paper,
    /// A fresh numpy `RandomState(seed)` per test case, resets 0..N-1 (how the public
    /// seed-2026 files of `reference/paper_protocol/` were drawn). Any N.
    Fresh,
    /// eddy-sim's own per-episode generator ([`generate_episode`], xoshiro256++): the
    /// authors' placement rules on another stream; what training draws from.
    Eddy,
}

impl Stream {
    /// The name `--stream` takes.
    pub fn name(self) -> &'static str {
        match self {
            Stream::Paper => "paper",
            Stream::Fresh => "fresh",
            Stream::Eddy => "eddy",
        }
    }
}

/// Test-case scenarios that a stream cannot give.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StreamError {
    /// numpy takes seeds in `[0, 2^32 - 1]` only.
    Seed(SeedOutOfRange),
    /// The paper stream has 500 resets per test case.
    TooMany {
        /// Scenarios asked for.
        episodes: usize,
    },
    /// The paper stream is the authors' two test cases on one stream: it has no scenarios of
    /// other counts ([`stream_scenarios`]).
    PaperCounts,
}

impl fmt::Display for StreamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StreamError::Seed(e) => write!(f, "{e} (the paper and fresh streams are numpy's)"),
            StreamError::TooMany { episodes } => write!(
                f,
                "the paper stream has {PAPER_RESETS_PER_CASE} scenarios per test case (the authors' \
                 run_experiments.py), {episodes} asked for; use --stream fresh for more"
            ),
            StreamError::PaperCounts => write!(
                f,
                "the paper stream holds the two test cases only (Test Case 2 then Test Case 1 on one numpy \
                 stream); for other core and obstacle counts use --stream fresh (a numpy RandomState(SEED) per \
                 set, the authors' generator) or --stream eddy"
            ),
        }
    }
}

impl std::error::Error for StreamError {}

fn case_label(case: TestCase) -> &'static str {
    match case {
        TestCase::Tc1 => "TC1",
        TestCase::Tc2 => "TC2",
    }
}

fn record_test_scenario(
    mut s: Scenario,
    case: TestCase,
    stream: Stream,
    seed: u64,
    index: usize,
    reset: usize,
) -> Scenario {
    let params = GenerationParams::paper_test(case);
    s.env.seed = seed;
    let extra = &mut s.extra;
    extra.insert("index".to_owned(), serde_json::Value::from(index));
    extra.insert("test_case".to_owned(), serde_json::Value::from(case_label(case)));
    extra.insert("env_seed".to_owned(), serde_json::Value::from(seed));
    extra.insert("num_obs".to_owned(), serde_json::Value::from(params.num_obstacles));
    extra.insert("num_cores".to_owned(), serde_json::Value::from(params.num_cores));
    extra.insert("stream".to_owned(), serde_json::Value::from(stream.name()));
    extra.insert("reset".to_owned(), serde_json::Value::from(reset));
    s
}

/// The first `episodes` scenarios of the paper's test case `case` (start (5, 5), goal
/// (45, 45), heading pi/4, speed 0, N = 5, boundary on) from `stream` seeded with `seed`.
///
/// Each scenario records `env.seed = seed` and, as extra fields, `index` (its place in the
/// set), `test_case`, `env_seed`, `num_obs`, `num_cores` (the counts asked for), `stream` and
/// `reset` (the reset of the stream it is: `500 + index` for Test Case 1 on the paper
/// stream, the index otherwise).
pub fn test_case_scenarios(
    case: TestCase,
    stream: Stream,
    seed: u64,
    episodes: usize,
) -> Result<Vec<Scenario>, StreamError> {
    let params = GenerationParams::paper_test(case);
    match stream {
        Stream::Eddy | Stream::Fresh => Ok(stream_scenarios(&params, stream, seed, episodes)?
            .into_iter()
            .enumerate()
            .map(|(i, s)| record_test_scenario(s, case, stream, seed, i, i))
            .collect()),
        Stream::Paper => {
            if episodes > PAPER_RESETS_PER_CASE {
                return Err(StreamError::TooMany { episodes });
            }
            let mut rs = RandomState::from_u64(seed).map_err(StreamError::Seed)?;
            let mut first_reset = 0;
            if case == TestCase::Tc1 {
                let tc2 = GenerationParams::paper_test(TestCase::Tc2);
                for _ in 0..PAPER_RESETS_PER_CASE {
                    generate_scenario(&tc2, &mut rs);
                }
                first_reset = PAPER_RESETS_PER_CASE;
            }
            Ok((0..episodes)
                .map(|i| {
                    record_test_scenario(generate_scenario(&params, &mut rs), case, stream, seed, i, first_reset + i)
                })
                .collect())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curriculum_by_total_steps() {
        assert_eq!(CurriculumStage::at(0).num_cores, 4);
        assert_eq!(CurriculumStage::at(999_999).num_obstacles, 6);
        assert_eq!(CurriculumStage::at(1_000_000).num_cores, 6);
        assert_eq!(CurriculumStage::at(1_999_999).min_start_goal_dis, 35.0);
        assert_eq!(CurriculumStage::at(2_000_000).num_obstacles, 10);
        assert_eq!(CurriculumStage::at(3_000_000).min_start_goal_dis, 40.0);
        assert_eq!(CurriculumStage::at(u64::MAX).num_cores, 8);
    }

    #[test]
    fn opposite_spin_cores_follow_the_authors_formula_literally() {
        let mut env = EnvConfig::default();
        env.cores.push(Core { x: 25.0, y: 25.0, clockwise: true, gamma: 20.0 });
        // Closer than 2 r0: Gl / (2 pi (dis - 2 r0)) is negative, so the authors accept it.
        let overlapping = Core { x: 25.6, y: 25.0, clockwise: false, gamma: 20.0 };
        assert!(env.accepts_core(&overlapping));
        // Exactly 2 r0: division by zero gives +inf, refused.
        let touching = Core { x: 26.0, y: 25.0, clockwise: false, gamma: 20.0 };
        assert!(!env.accepts_core(&touching));
        // Just outside 2 r0 the induced speed is huge: refused.
        let near = Core { x: 26.1, y: 25.0, clockwise: false, gamma: 20.0 };
        assert!(!env.accepts_core(&near));
        // Far enough: accepted.
        let far = Core { x: 35.0, y: 25.0, clockwise: false, gamma: 20.0 };
        assert!(env.accepts_core(&far));
    }

    #[test]
    fn default_scenario_is_valid() {
        assert_eq!(Scenario::default().validate(), Ok(()));
        let mut s = Scenario::default();
        s.robot.sonar.num_beams = 12;
        assert_eq!(s.validate().unwrap_err().field, "robot.sonar.num_beams");
    }
}
