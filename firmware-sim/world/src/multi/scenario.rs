//! What a multi-vessel world is made of ([`MultiScenario`]), the authors' generator
//! (`MarineNavEnv2.reset`, their numpy stream, draw for draw) and their JSON layout
//! (`episode_data()`: the `scenario` of `golden_env_multi.json`, each entry of
//! `eval_scenarios_multi.json`).
//!
//! `shared/reference-multi/README.md` section 2 states the rules; they are quoted at each
//! function.

use core::f64::consts::{PI, TAU};
use core::fmt;

use serde_json::{Map, Value, json};

use crate::world::Rounding;

/// How the multi-vessel reference data rounds numpy's norms and 2x2 products (plain: see
/// [`Rounding`]); the whole multi-vessel world rounds this way.
pub(crate) const ROUNDING: Rounding = Rounding::Plain;
use crate::numpy_rng::RandomState;
use crate::scenario::{
    Core, InvalidScenario, MAX_DT, MAX_SUBSTEPS, Obstacle, cores_compatible, distance, finite, invalid, non_negative,
    positive, water_of,
};
use crate::scenario_file::{FileErrorKind, ScenarioFileError, parse_json, read};
use crate::world::vessel::Kinematics;

/// numpy's norm of a pair, rounded as the multi-vessel reference data rounds it.
fn numpy_norm(x: f64, y: f64) -> f64 {
    ROUNDING.squared(x, y).sqrt()
}

/// The authors' placement budget: every placement loop (all vessels together, the cores, the
/// obstacles) makes at most this many tries.
pub const PLACEMENT_TRIES: usize = 500;

/// The water: map, vortex cores, obstacles and the reward constants (the `env` block of the
/// authors' `episode_data()`).
#[derive(Clone, Debug, PartialEq)]
pub struct MultiEnv {
    /// `env.seed` as recorded (the seed of the env that drew the scenario).
    pub seed: u64,
    /// Map size, metres: used by generation (and the strict boundary), not by the compat world.
    pub width: f64,
    /// Map height, metres.
    pub height: f64,
    /// Vortex core radius `r`, metres.
    pub core_radius: f64,
    /// Largest allowed speed of two currents running towards each other (core placement).
    pub v_rel_max: f64,
    /// Largest allowed relative speed at another core (core placement).
    pub p: f64,
    /// Range of the cores' edge speed, m/s.
    pub v_range: [f64; 2],
    /// Range of the obstacle radius, metres.
    pub obs_r_range: [f64; 2],
    /// Keep-out radius around every start and goal, metres.
    pub clear_r: f64,
    /// Reward per action.
    pub timestep_penalty: f64,
    /// Reward added on a collision.
    pub collision_penalty: f64,
    /// Reward added on reaching the goal.
    pub goal_reward: f64,
    /// The vortex cores, in placement order.
    pub cores: Vec<Core>,
    /// The obstacles, in placement order.
    pub obstacles: Vec<Obstacle>,
}

impl Default for MultiEnv {
    /// The authors' `MarineNavEnv2.__init__` constants, no cores, no obstacles.
    fn default() -> Self {
        MultiEnv {
            seed: 0,
            width: 50.0,
            height: 50.0,
            core_radius: 0.5,
            v_rel_max: 1.0,
            p: 0.8,
            v_range: [5.0, 10.0],
            obs_r_range: [1.0, 1.0],
            clear_r: 5.0,
            timestep_penalty: -1.0,
            collision_penalty: -50.0,
            goal_reward: 100.0,
            cores: Vec::new(),
            obstacles: Vec::new(),
        }
    }
}

/// One vessel (the authors' `Robot`): its constants, start, goal and initial state.
#[derive(Clone, Debug, PartialEq)]
pub struct VesselConfig {
    /// A cooperative vessel sees the others; a non-cooperative one gets an all-zero dynamic
    /// block (the authors' evaluation has cooperative vessels only).
    pub cooperative: bool,
    /// Sub-step, seconds (0.05).
    pub dt: f64,
    /// Sub-steps per action (10).
    pub n_substeps: u32,
    /// Hull length, metres (recorded; used for `detect_r`).
    pub length: f64,
    /// Hull width, metres (recorded; used for `detect_r`).
    pub width: f64,
    /// Collision radius (0.8).
    pub r: f64,
    /// The radius others detect this vessel with (`0.5 sqrt(length^2 + width^2)`).
    pub detect_r: f64,
    /// Goal reached within this distance (2.0).
    pub goal_dis: f64,
    /// Recorded, unused by the authors' code (5.0).
    pub obs_dis: f64,
    /// Top forward speed, m/s.
    pub max_speed: f64,
    /// Linear accelerations, m/s^2.
    pub a: [f64; 3],
    /// Angular velocities, rad/s.
    pub w: [f64; 3],
    /// Start position, metres.
    pub start: [f64; 2],
    /// Goal position, metres.
    pub goal: [f64; 2],
    /// Initial heading, radians (used as given).
    pub init_theta: f64,
    /// Initial forward speed, m/s.
    pub init_speed: f64,
    /// Perception range, metres (15).
    pub perception_range: f64,
    /// Perception angle, radians (2 pi: every direction).
    pub perception_angle: f64,
}

impl Default for VesselConfig {
    /// The authors' `Robot.__init__` constants at the origin.
    fn default() -> Self {
        VesselConfig {
            cooperative: true,
            dt: 0.05,
            n_substeps: 10,
            length: 1.0,
            width: 0.5,
            r: 0.8,
            detect_r: 0.5 * (1.0f64 * 1.0 + 0.5 * 0.5).sqrt(),
            goal_dis: 2.0,
            obs_dis: 5.0,
            max_speed: 2.0,
            a: [-0.4, 0.0, 0.4],
            w: [-PI / 6.0, 0.0, PI / 6.0],
            start: [0.0; 2],
            goal: [0.0; 2],
            init_theta: 0.0,
            init_speed: 0.0,
            perception_range: 15.0,
            perception_angle: TAU,
        }
    }
}

/// The velocity each vessel starts with.
#[derive(Clone, Debug, PartialEq)]
pub enum InitialVelocity {
    /// As the authors' `reset()` leaves it: `init_speed (cos, sin) init_theta` WITHOUT the flow
    /// at the start (their vessels are placed before the cores exist; README section 2,
    /// "Quirk (initial velocity)"). The compat default of a generated scenario.
    NoFlow,
    /// Steering velocity + the flow at the start (their `reset_with_eval_config`; strict).
    WithFlow,
    /// Given per vessel (a scenario file's recorded `initial_velocity`), used as is.
    Given(Vec<[f64; 2]>),
}

/// A multi-vessel scenario: the water and every vessel.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiScenario {
    /// The water.
    pub env: MultiEnv,
    /// The vessels, in list order (the order they move and perceive in).
    pub vessels: Vec<VesselConfig>,
    /// Their initial velocities.
    pub initial_velocity: InitialVelocity,
}

/// The most vessels one scenario may hold in this build: 64, or `EDDY_MAX_VESSELS` at build
/// time (a whole number >= 1; anything else is a build error). A file with more is refused
/// before any world is made. The world itself has no fixed arrays; the bound is what a build
/// promises its callers (the protocol's per-vessel records, the Python env's fixed agent list,
/// the perception's O(N^2) cost per sub-step), checked in one place.
pub const MAX_VESSELS: usize = match option_env!("EDDY_MAX_VESSELS") {
    None => 64,
    Some(text) => parse_capacity(text),
};

/// `text` as a whole number >= 1, at compile time (a build error otherwise).
const fn parse_capacity(text: &str) -> usize {
    let bytes = text.as_bytes();
    assert!(!bytes.is_empty(), "EDDY_MAX_VESSELS is empty");
    let mut n = 0usize;
    let mut i = 0;
    while i < bytes.len() {
        let d = bytes[i];
        assert!(d.is_ascii_digit(), "EDDY_MAX_VESSELS is not a whole number");
        n = n * 10 + (d - b'0') as usize;
        i += 1;
    }
    assert!(n >= 1, "EDDY_MAX_VESSELS must be at least 1");
    n
}

/// A multi-vessel scenario that cannot be run: the single vessel's error, the field named
/// in the `episode_data()` layout's terms (`robots.dt[1]`, `env.obstacles.r[3]`,
/// `initial_velocity[0][1]`, ...).
pub type InvalidMultiScenario = InvalidScenario;

impl MultiScenario {
    /// Checks what the world relies on, naming the first bad field, with the single
    /// vessel's bounds ([`Scenario::validate`](crate::Scenario::validate): every number finite
    /// and at most [`MAX_MAGNITUDE`](crate::scenario::MAX_MAGNITUDE) in magnitude, lengths,
    /// radii and time steps at least [`MIN_POSITIVE`](crate::scenario::MIN_POSITIVE), the
    /// sub-step at most [`MAX_DT`], 1 to [`MAX_SUBSTEPS`] sub-steps), and:
    /// - 1 to [`MAX_VESSELS`] vessels;
    /// - as many given initial velocities as vessels.
    ///
    /// A world can start with vessels in contact (the authors' env runs them: they collide at
    /// once); a scenario file may not ([`MultiScenario::check_starts`]).
    pub fn validate(&self) -> Result<(), InvalidMultiScenario> {
        let n = self.vessels.len();
        if n == 0 {
            return Err(invalid("robots.cooperative", "no vessel (a scenario needs at least one)"));
        }
        if n > MAX_VESSELS {
            return Err(invalid(
                "robots.cooperative",
                format!("{n} vessels; this build supports at most {MAX_VESSELS}"),
            ));
        }
        let e = &self.env;
        water_of!(e).validate()?;
        finite("env.timestep_penalty", e.timestep_penalty)?;
        finite("env.collision_penalty", e.collision_penalty)?;
        finite("env.goal_reward", e.goal_reward)?;
        for (i, v) in self.vessels.iter().enumerate() {
            let at = |key: &str| format!("robots.{key}[{i}]");
            positive(&at("dt"), v.dt)?;
            if v.dt > MAX_DT {
                return Err(invalid(at("dt"), format!("must be at most {MAX_DT}, is {}", v.dt)));
            }
            if v.n_substeps == 0 {
                return Err(invalid(at("N"), "must be at least 1"));
            }
            if v.n_substeps > MAX_SUBSTEPS {
                return Err(invalid(at("N"), format!("must be at most {MAX_SUBSTEPS}, is {}", v.n_substeps)));
            }
            finite(&at("length"), v.length)?;
            finite(&at("width"), v.width)?;
            non_negative(&at("r"), v.r)?;
            non_negative(&at("detect_r"), v.detect_r)?;
            finite(&at("goal_dis"), v.goal_dis)?;
            finite(&at("obs_dis"), v.obs_dis)?;
            positive(&at("max_speed"), v.max_speed)?;
            for (key, values) in [("a", &v.a), ("w", &v.w)] {
                for (k, x) in values.iter().enumerate() {
                    finite(&format!("robots.{key}[{i}][{k}]"), *x)?;
                }
            }
            for (key, [x, y]) in [("start", v.start), ("goal", v.goal)] {
                finite(&format!("robots.{key}[{i}][0]"), x)?;
                finite(&format!("robots.{key}[{i}][1]"), y)?;
            }
            finite(&at("init_theta"), v.init_theta)?;
            non_negative(&at("init_speed"), v.init_speed)?;
            non_negative(&format!("robots.perception.range[{i}]"), v.perception_range)?;
            finite(&format!("robots.perception.angle[{i}]"), v.perception_angle)?;
        }
        if let InitialVelocity::Given(given) = &self.initial_velocity {
            if given.len() != n {
                return Err(invalid("initial_velocity", format!("{} entries for {n} vessels", given.len())));
            }
            for (i, [x, y]) in given.iter().enumerate() {
                finite(&format!("initial_velocity[{i}][0]"), *x)?;
                finite(&format!("initial_velocity[{i}][1]"), *y)?;
            }
        }
        Ok(())
    }

    /// What a scenario file must also be (checked by [`MultiScenario::from_episode_data`]):
    /// no two vessels overlapping at their starts, and no vessel starting inside an obstacle
    /// (`distance - r_i - r_j <= 0`, the perception's own collision test: such a vessel
    /// would collide before its first decision). The authors' generator keeps every start
    /// `clear_r` from the others and `r + clear_r` from every obstacle.
    pub fn check_starts(&self) -> Result<(), InvalidMultiScenario> {
        for (j, b) in self.vessels.iter().enumerate() {
            let [x, y] = b.start;
            for (i, a) in self.vessels.iter().enumerate().take(j) {
                let gap = distance(a.start[0], a.start[1], x, y) - a.r - b.r;
                if gap <= 0.0 {
                    return Err(invalid(
                        format!("robots.start[{j}]"),
                        format!("vessel {j} starts overlapping vessel {i} (gap {gap} m)"),
                    ));
                }
            }
            for (k, o) in self.env.obstacles.iter().enumerate() {
                let gap = distance(o.x, o.y, x, y) - o.r - b.r;
                if gap <= 0.0 {
                    return Err(invalid(
                        format!("robots.start[{j}]"),
                        format!("vessel {j} starts inside obstacle {k} (gap {gap} m)"),
                    ));
                }
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Generation (`MarineNavEnv2.reset`).
// ---------------------------------------------------------------------------------------

/// The counts of one scenario (the authors' `num_cooperative`, `num_non_cooperative`,
/// `num_cores`, `num_obs`, `min_start_goal_dis`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MultiCounts {
    /// Cooperative vessels (they see each other).
    pub cooperative: usize,
    /// Non-cooperative vessels (placed after the cooperative ones).
    pub non_cooperative: usize,
    /// Vortex cores.
    pub cores: usize,
    /// Obstacles.
    pub obstacles: usize,
    /// Least start-goal distance of each vessel, metres.
    pub min_start_goal_dis: f64,
}

impl MultiCounts {
    /// Cooperative vessels only (as in every configuration and evaluation of the authors').
    pub fn new(vessels: usize, cores: usize, obstacles: usize, min_start_goal_dis: f64) -> MultiCounts {
        MultiCounts { cooperative: vessels, non_cooperative: 0, cores, obstacles, min_start_goal_dis }
    }

    /// The authors' evaluation schedules (`run_experiments.py`): (vessels, cores, obstacles) =
    /// (3,4,4), (4,5,5), (5,6,6), (6,7,7), (7,8,8), 40 m apart.
    pub fn evaluation_schedules() -> [MultiCounts; 5] {
        [3, 4, 5, 6, 7].map(|n| MultiCounts::new(n, n + 1, n + 1, 40.0))
    }
}

/// `check_start_and_goal`: far enough apart (`norm(goal - start) >= min`), and start and goal
/// each more than `clear_r` from every placed vessel's (refused on `<=`). Norms as numpy's.
fn accepts_start_goal(placed: &[VesselConfig], start: [f64; 2], goal: [f64; 2], min: f64, clear_r: f64) -> bool {
    if numpy_norm(goal[0] - start[0], goal[1] - start[1]) < min {
        return false;
    }
    placed.iter().all(|v| {
        numpy_norm(v.start[0] - start[0], v.start[1] - start[1]) > clear_r
            && numpy_norm(v.goal[0] - goal[0], v.goal[1] - goal[1]) > clear_r
    })
}

/// Whether `p` is at least `clear` from every vessel's start and goal (`norm(p - start) <
/// clear` refuses; numpy's norm).
fn clear_of_vessels(vessels: &[VesselConfig], p: [f64; 2], clear: f64) -> bool {
    vessels.iter().all(|v| {
        numpy_norm(p[0] - v.start[0], p[1] - v.start[1]) >= clear
            && numpy_norm(p[0] - v.goal[0], p[1] - v.goal[1]) >= clear
    })
}

impl MultiEnv {
    /// `check_core`: inside the map by r (y compared with the width, as coded), at least
    /// `r + clear_r` from every start and goal, and compatible with every placed core.
    #[allow(clippy::neg_cmp_op_on_partial_ord, reason = "the authors' refusal tests, NaN included")]
    fn accepts_core(&self, vessels: &[VesselConfig], core: &Core) -> bool {
        let r0 = self.core_radius;
        if core.x - r0 < 0.0 || core.x + r0 > self.width || core.y - r0 < 0.0 || core.y + r0 > self.width {
            return false;
        }
        clear_of_vessels(vessels, [core.x, core.y], r0 + self.clear_r)
            && self.cores.iter().all(|placed| cores_compatible(placed, core, r0, self.v_rel_max, self.p))
    }

    /// `check_obstacle`: inside the map by its radius, at least `r + clear_r` from every start
    /// and goal, centre distance `> r0 + r` to every core and `> r_i + r` to every placed
    /// obstacle (plain square roots there).
    fn accepts_obstacle(&self, vessels: &[VesselConfig], obs: &Obstacle) -> bool {
        if obs.x - obs.r < 0.0 || obs.x + obs.r > self.width || obs.y - obs.r < 0.0 || obs.y + obs.r > self.height {
            return false;
        }
        clear_of_vessels(vessels, [obs.x, obs.y], obs.r + self.clear_r)
            && !self.cores.iter().any(|c| distance(c.x, c.y, obs.x, obs.y) <= self.core_radius + obs.r)
            && !self.obstacles.iter().any(|o| distance(o.x, o.y, obs.x, obs.y) <= o.r + obs.r)
    }
}

/// The next scenario of the authors' `MarineNavEnv2` whose generator is `rs`: their
/// `reset()`, draw for draw.
///
/// 1. Vessels, [`PLACEMENT_TRIES`] tries shared by all: per try `start = uniform([2,2],
///    [w-2,h-2])`, `goal` likewise (x then y); accepted by `check_start_and_goal`, then
///    `init_theta = uniform(0, 2 pi)`, `init_speed = uniform(0, max_speed)`. Cooperative
///    vessels first. Fewer vessels when the tries run out.
/// 2. Cores (if any asked): per try `centre = uniform([0,0], [w,h])`, `clockwise =
///    binomial(1, 0.5)`, `v_edge = uniform(v_range)`, `Gamma = 2 pi r v_edge`.
/// 3. Obstacles (if any asked): per try `centre = uniform([5,5], [w-5,h-5])`, `r =
///    uniform(obs_r_range)` (a draw even when the range is one value).
///
/// The initial velocity is [`InitialVelocity::NoFlow`], as `reset()` leaves it.
pub fn generate_multi(counts: &MultiCounts, rs: &mut RandomState) -> MultiScenario {
    let mut env = MultiEnv { seed: 0, ..MultiEnv::default() };
    let proto = VesselConfig::default();
    let wanted = counts.cooperative + counts.non_cooperative;
    let mut vessels: Vec<VesselConfig> = Vec::with_capacity(wanted);
    if wanted > 0 {
        let (hi_x, hi_y) = (env.width - 2.0, env.height - 2.0);
        for _ in 0..PLACEMENT_TRIES {
            let start = [rs.uniform(2.0, hi_x), rs.uniform(2.0, hi_y)];
            let goal = [rs.uniform(2.0, hi_x), rs.uniform(2.0, hi_y)];
            if accepts_start_goal(&vessels, start, goal, counts.min_start_goal_dis, env.clear_r) {
                let init_theta = rs.uniform(0.0, 2.0 * PI);
                let init_speed = rs.uniform(0.0, proto.max_speed);
                let cooperative = vessels.len() < counts.cooperative;
                vessels.push(VesselConfig { cooperative, start, goal, init_theta, init_speed, ..proto.clone() });
            }
            if vessels.len() == wanted {
                break;
            }
        }
    }
    if counts.cores > 0 {
        for _ in 0..PLACEMENT_TRIES {
            let x = rs.uniform(0.0, env.width);
            let y = rs.uniform(0.0, env.height);
            let clockwise = rs.binomial_half();
            let v_edge = rs.uniform(env.v_range[0], env.v_range[1]);
            let core = Core { x, y, clockwise, gamma: 2.0 * PI * env.core_radius * v_edge };
            if env.accepts_core(&vessels, &core) {
                env.cores.push(core);
                if env.cores.len() == counts.cores {
                    break;
                }
            }
        }
    }
    if counts.obstacles > 0 {
        for _ in 0..PLACEMENT_TRIES {
            let x = rs.uniform(5.0, env.width - 5.0);
            let y = rs.uniform(5.0, env.height - 5.0);
            let r = rs.uniform(env.obs_r_range[0], env.obs_r_range[1]);
            let obs = Obstacle { x, y, r };
            if env.accepts_obstacle(&vessels, &obs) {
                env.obstacles.push(obs);
                if env.obstacles.len() == counts.obstacles {
                    break;
                }
            }
        }
    }
    MultiScenario { env, vessels, initial_velocity: InitialVelocity::NoFlow }
}

/// Episode `episode` of the generated stream seeded `seed` (the trainer's training episodes,
/// the Python `MultiVesselEnv`'s): [`generate_multi`] on its own numpy stream,
/// `RandomState(u32 of stream 2^32 + episode of Rng::for_stream(seed))` (the authors draw
/// every episode from one stream; here any episode can be regenerated alone, so that a
/// checkpoint or a pickled environment stores only the episode index and its actions).
pub fn generate_multi_episode(counts: &MultiCounts, seed: u64, episode: u64) -> MultiScenario {
    // Streams 0..99 of the run's generator are the trainer's own; 2^32 + e gives episode e's seed.
    let numpy_seed = crate::Rng::for_stream(seed, (1 << 32) + episode).next_u64() as u32;
    generate_multi(counts, &mut RandomState::new(numpy_seed))
}

/// The authors' evaluation scenarios (`run_experiments.py`): one `MarineNavEnv2(seed)` reset
/// `per_schedule` times with each of `schedules` in turn (theirs:
/// [`MultiCounts::evaluation_schedules`], 100 each, seed 3), each entry with its schedule
/// index, episode and the initial velocities `reset()` leaves (no flow), as
/// `eval_scenarios_multi.json` records them.
pub fn evaluation_set(seed: u32, schedules: &[MultiCounts], per_schedule: usize) -> Vec<MultiScenarioEntry> {
    let mut rs = RandomState::new(seed);
    let mut out = Vec::with_capacity(schedules.len() * per_schedule);
    for (ci, counts) in schedules.iter().enumerate() {
        for episode in 0..per_schedule {
            let mut scenario = generate_multi(counts, &mut rs);
            scenario.env.seed = u64::from(seed);
            let velocities = scenario.vessels.iter().map(reset_velocity).collect();
            scenario.initial_velocity = InitialVelocity::Given(velocities);
            out.push(MultiScenarioEntry { config_index: Some(ci as u64), episode: Some(episode as u64), scenario });
        }
    }
    out
}

/// `reset()`'s initial velocity of a vessel: steering plus a zero flow.
fn reset_velocity(v: &VesselConfig) -> [f64; 2] {
    Kinematics { theta: v.init_theta, speed: v.init_speed, ..Kinematics::default() }.steering_plus([0.0; 2])
}

/// The authors' `eval_schedules` dict for `schedules`, `per_schedule` episodes each.
pub fn schedules_json(schedules: &[MultiCounts], per_schedule: usize) -> Value {
    json!({
        "num_episodes": vec![per_schedule; schedules.len()],
        "num_cooperative": schedules.iter().map(|c| c.cooperative).collect::<Vec<_>>(),
        "num_non_cooperative": schedules.iter().map(|c| c.non_cooperative).collect::<Vec<_>>(),
        "num_cores": schedules.iter().map(|c| c.cores).collect::<Vec<_>>(),
        "num_obstacles": schedules.iter().map(|c| c.obstacles).collect::<Vec<_>>(),
        "min_start_goal_dis": schedules.iter().map(|c| c.min_start_goal_dis).collect::<Vec<_>>(),
    })
}

/// The authors' generator as a stream: `MarineNavEnv2(seed)` reset once per entry of
/// `counts`, in order (their evaluation resets one env through all five schedules).
pub fn multi_stream(seed: u32, counts: impl IntoIterator<Item = MultiCounts>) -> Vec<MultiScenario> {
    let mut rs = RandomState::new(seed);
    counts
        .into_iter()
        .map(|c| {
            let mut s = generate_multi(&c, &mut rs);
            s.env.seed = u64::from(seed);
            s
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// JSON (`episode_data()` layout).
// ---------------------------------------------------------------------------------------

/// A JSON scenario that does not parse, with the JSON path of the problem.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MultiJsonError {
    /// Where, e.g. `robots.start[2]`.
    pub path: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for MultiJsonError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path, self.message)
    }
}

impl std::error::Error for MultiJsonError {}

fn err<T>(path: &str, message: impl Into<String>) -> Result<T, MultiJsonError> {
    Err(MultiJsonError { path: path.to_owned(), message: message.into() })
}

fn field<'a>(v: &'a Value, path: &str, key: &str) -> Result<&'a Value, MultiJsonError> {
    match v.get(key) {
        Some(x) => Ok(x),
        None => err(&join(path, key), "missing"),
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() { key.to_owned() } else { format!("{path}.{key}") }
}

fn num(v: &Value, path: &str) -> Result<f64, MultiJsonError> {
    match v.as_f64() {
        Some(x) => Ok(x),
        None => err(path, format!("expected a number, found {v}")),
    }
}

fn array<'a>(v: &'a Value, path: &str) -> Result<&'a [Value], MultiJsonError> {
    match v.as_array() {
        Some(a) => Ok(a),
        None => err(path, "expected an array"),
    }
}

fn pair(v: &Value, path: &str) -> Result<[f64; 2], MultiJsonError> {
    let a = array(v, path)?;
    match a {
        [x, y] => Ok([num(x, &format!("{path}[0]"))?, num(y, &format!("{path}[1]"))?]),
        _ => err(path, format!("expected 2 numbers, found {}", a.len())),
    }
}

fn triple(v: &Value, path: &str) -> Result<[f64; 3], MultiJsonError> {
    let a = array(v, path)?;
    match a {
        [x, y, z] => {
            Ok([num(x, &format!("{path}[0]"))?, num(y, &format!("{path}[1]"))?, num(z, &format!("{path}[2]"))?])
        }
        _ => err(path, format!("expected 3 numbers, found {}", a.len())),
    }
}

/// `true`/`false` or the 0/1 their numpy `binomial` leaves in the files.
fn flag(v: &Value, path: &str) -> Result<bool, MultiJsonError> {
    match v {
        Value::Bool(b) => Ok(*b),
        Value::Number(n) if n.as_u64() == Some(0) => Ok(false),
        Value::Number(n) if n.as_u64() == Some(1) => Ok(true),
        _ => err(path, format!("expected true/false or 0/1, found {v}")),
    }
}

/// The per-vessel list `robots.KEY`, of length `n`, each element read by `read`.
fn per_vessel<T>(
    robots: &Value,
    key: &str,
    n: usize,
    read: impl Fn(&Value, &str) -> Result<T, MultiJsonError>,
) -> Result<Vec<T>, MultiJsonError> {
    let path = join("robots", key);
    let a = array(field(robots, "robots", key)?, &path)?;
    if a.len() != n {
        return err(&path, format!("{} entries for {n} vessels", a.len()));
    }
    a.iter().enumerate().map(|(i, x)| read(x, &format!("{path}[{i}]"))).collect()
}

impl MultiScenario {
    /// A scenario in the authors' `episode_data()` layout (`{"env": {...}, "robots": {...}}`;
    /// `action_history`/`trajectory` ignored). The initial velocity is `initial_velocity` if
    /// given (one `[vx, vy]` per vessel, used as is), else [`InitialVelocity::NoFlow`].
    pub fn from_episode_data(v: &Value, initial_velocity: Option<&Value>) -> Result<MultiScenario, MultiJsonError> {
        let e = field(v, "", "env")?;
        let n = |key: &str| num(field(e, "env", key)?, &join("env", key));
        let seed = field(e, "env", "seed")?;
        let Some(seed) = seed.as_u64() else { return err("env.seed", format!("expected a seed, found {seed}")) };
        let cores_v = field(e, "env", "cores")?;
        let positions = array(field(cores_v, "env.cores", "positions")?, "env.cores.positions")?;
        let clockwise = array(field(cores_v, "env.cores", "clockwise")?, "env.cores.clockwise")?;
        let gammas = array(field(cores_v, "env.cores", "Gamma")?, "env.cores.Gamma")?;
        if clockwise.len() != positions.len() || gammas.len() != positions.len() {
            return err("env.cores", "positions, clockwise and Gamma differ in length");
        }
        let mut cores = Vec::with_capacity(positions.len());
        for (i, ((p, c), g)) in positions.iter().zip(clockwise).zip(gammas).enumerate() {
            let [x, y] = pair(p, &format!("env.cores.positions[{i}]"))?;
            cores.push(Core {
                x,
                y,
                clockwise: flag(c, &format!("env.cores.clockwise[{i}]"))?,
                gamma: num(g, &format!("env.cores.Gamma[{i}]"))?,
            });
        }
        let obs_v = field(e, "env", "obstacles")?;
        let positions = array(field(obs_v, "env.obstacles", "positions")?, "env.obstacles.positions")?;
        let radii = array(field(obs_v, "env.obstacles", "r")?, "env.obstacles.r")?;
        if radii.len() != positions.len() {
            return err("env.obstacles", "positions and r differ in length");
        }
        let mut obstacles = Vec::with_capacity(positions.len());
        for (i, (p, r)) in positions.iter().zip(radii).enumerate() {
            let [x, y] = pair(p, &format!("env.obstacles.positions[{i}]"))?;
            obstacles.push(Obstacle { x, y, r: num(r, &format!("env.obstacles.r[{i}]"))? });
        }
        let env = MultiEnv {
            seed,
            width: n("width")?,
            height: n("height")?,
            core_radius: n("r")?,
            v_rel_max: n("v_rel_max")?,
            p: n("p")?,
            v_range: pair(field(e, "env", "v_range")?, "env.v_range")?,
            obs_r_range: pair(field(e, "env", "obs_r_range")?, "env.obs_r_range")?,
            clear_r: n("clear_r")?,
            timestep_penalty: n("timestep_penalty")?,
            collision_penalty: n("collision_penalty")?,
            goal_reward: n("goal_reward")?,
            cores,
            obstacles,
        };

        let r = field(v, "", "robots")?;
        let count = array(field(r, "robots", "cooperative")?, "robots.cooperative")?.len();
        let cooperative = per_vessel(r, "cooperative", count, flag)?;
        let f = |key: &str| per_vessel(r, key, count, num);
        let (dt, big_n, length, width, radius) =
            (f("dt")?, per_vessel(r, "N", count, num)?, f("length")?, f("width")?, f("r")?);
        let (detect_r, goal_dis, obs_dis, max_speed) = (f("detect_r")?, f("goal_dis")?, f("obs_dis")?, f("max_speed")?);
        let (a, w) = (per_vessel(r, "a", count, triple)?, per_vessel(r, "w", count, triple)?);
        let (start, goal) = (per_vessel(r, "start", count, pair)?, per_vessel(r, "goal", count, pair)?);
        let (init_theta, init_speed) = (f("init_theta")?, f("init_speed")?);
        let perception = field(r, "robots", "perception")?;
        let read_p = |key: &str| -> Result<Vec<f64>, MultiJsonError> {
            let path = format!("robots.perception.{key}");
            let a = array(field(perception, "robots.perception", key)?, &path)?;
            if a.len() != count {
                return err(&path, format!("{} entries for {count} vessels", a.len()));
            }
            a.iter().enumerate().map(|(i, x)| num(x, &format!("{path}[{i}]"))).collect()
        };
        let (range, angle) = (read_p("range")?, read_p("angle")?);
        let mut vessels = Vec::with_capacity(count);
        for i in 0..count {
            let n_sub = big_n[i];
            if !((1.0..=f64::from(MAX_SUBSTEPS)).contains(&n_sub) && n_sub.fract() == 0.0) {
                return err(
                    &format!("robots.N[{i}]"),
                    format!("expected a whole number of sub-steps from 1 to {MAX_SUBSTEPS}, found {n_sub}"),
                );
            }
            vessels.push(VesselConfig {
                cooperative: cooperative[i],
                dt: dt[i],
                n_substeps: n_sub as u32,
                length: length[i],
                width: width[i],
                r: radius[i],
                detect_r: detect_r[i],
                goal_dis: goal_dis[i],
                obs_dis: obs_dis[i],
                max_speed: max_speed[i],
                a: a[i],
                w: w[i],
                start: start[i],
                goal: goal[i],
                init_theta: init_theta[i],
                init_speed: init_speed[i],
                perception_range: range[i],
                perception_angle: angle[i],
            });
        }
        let initial_velocity = match initial_velocity {
            None => InitialVelocity::NoFlow,
            Some(iv) => {
                let a = array(iv, "initial_velocity")?;
                let given: Vec<[f64; 2]> = a
                    .iter()
                    .enumerate()
                    .map(|(i, x)| pair(x, &format!("initial_velocity[{i}]")))
                    .collect::<Result<_, _>>()?;
                InitialVelocity::Given(given)
            }
        };
        let scenario = MultiScenario { env, vessels, initial_velocity };
        if let Err(e) = scenario.validate().and_then(|()| scenario.check_starts()) {
            return err(&e.field, e.reason);
        }
        Ok(scenario)
    }

    /// The scenario in the authors' `episode_data()` layout (the inverse of
    /// [`MultiScenario::from_episode_data`]; f64 values round-trip exactly). Empty
    /// `action_history` and `trajectory`, as a scenario file has them.
    pub fn to_episode_data(&self) -> Value {
        let e = &self.env;
        let per = |f: &dyn Fn(&VesselConfig) -> Value| Value::Array(self.vessels.iter().map(f).collect());
        json!({
            "env": {
                "seed": e.seed, "width": e.width, "height": e.height, "r": e.core_radius,
                "v_rel_max": e.v_rel_max, "p": e.p, "v_range": e.v_range, "obs_r_range": e.obs_r_range,
                "clear_r": e.clear_r, "timestep_penalty": e.timestep_penalty,
                "collision_penalty": e.collision_penalty, "goal_reward": e.goal_reward,
                "cores": {
                    "positions": e.cores.iter().map(|c| [c.x, c.y]).collect::<Vec<_>>(),
                    "clockwise": e.cores.iter().map(|c| u8::from(c.clockwise)).collect::<Vec<_>>(),
                    "Gamma": e.cores.iter().map(|c| c.gamma).collect::<Vec<_>>(),
                },
                "obstacles": {
                    "positions": e.obstacles.iter().map(|o| [o.x, o.y]).collect::<Vec<_>>(),
                    "r": e.obstacles.iter().map(|o| o.r).collect::<Vec<_>>(),
                },
            },
            "robots": {
                "cooperative": per(&|v| json!(v.cooperative)),
                "dt": per(&|v| json!(v.dt)),
                "N": per(&|v| json!(v.n_substeps)),
                "length": per(&|v| json!(v.length)),
                "width": per(&|v| json!(v.width)),
                "r": per(&|v| json!(v.r)),
                "detect_r": per(&|v| json!(v.detect_r)),
                "goal_dis": per(&|v| json!(v.goal_dis)),
                "obs_dis": per(&|v| json!(v.obs_dis)),
                "max_speed": per(&|v| json!(v.max_speed)),
                "a": per(&|v| json!(v.a)),
                "w": per(&|v| json!(v.w)),
                "start": per(&|v| json!(v.start)),
                "goal": per(&|v| json!(v.goal)),
                "init_theta": per(&|v| json!(v.init_theta)),
                "init_speed": per(&|v| json!(v.init_speed)),
                "perception": { "range": per(&|v| json!(v.perception_range)), "angle": per(&|v| json!(v.perception_angle)) },
                "action_history": per(&|_| json!([])),
                "trajectory": per(&|_| json!([])),
            },
        })
    }
}

/// One entry of a scenario file in the layout of `eval_scenarios_multi.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiScenarioEntry {
    /// The schedule's index (`config_index`), if recorded.
    pub config_index: Option<u64>,
    /// The episode within its schedule, if recorded.
    pub episode: Option<u64>,
    /// The scenario.
    pub scenario: MultiScenario,
}

/// Reads a multi-vessel scenario file: `{"scenarios": [{"config_index", "episode",
/// "initial_velocity", "scenario": episode_data}, ...]}` (the layout of
/// `eval_scenarios_multi.json`), or a bare list of such entries.
pub fn read_multi_scenarios(v: &Value) -> Result<Vec<MultiScenarioEntry>, MultiJsonError> {
    let list = match v.get("scenarios") {
        Some(s) => array(s, "scenarios")?,
        None => array(v, "")?,
    };
    list.iter()
        .enumerate()
        .map(|(i, entry)| {
            // Paths inside the entry: `initial_velocity` is the entry's, the rest the scenario's.
            let at = |e: MultiJsonError| {
                let inner =
                    if e.path.starts_with("initial_velocity") || e.path == "scenario" { "" } else { "scenario." };
                MultiJsonError { path: format!("scenarios[{i}].{inner}{}", e.path), message: e.message }
            };
            let scenario = MultiScenario::from_episode_data(
                field(entry, "", "scenario").map_err(at)?,
                entry.get("initial_velocity"),
            )
            .map_err(at)?;
            Ok(MultiScenarioEntry {
                config_index: entry.get("config_index").and_then(Value::as_u64),
                episode: entry.get("episode").and_then(Value::as_u64),
                scenario,
            })
        })
        .collect()
}

/// A multi-vessel scenario file's text ([`read_multi_scenarios`]'s layouts), `name` naming
/// it in errors (the single vessel's [`ScenarioFileError`]). Refused: text that is not JSON
/// (NaN and infinities are not JSON), any field [`read_multi_scenarios`] refuses (its JSON
/// path and why), and a file without scenarios.
pub fn parse_multi_scenarios(text: &str, name: &str) -> Result<Vec<MultiScenarioEntry>, ScenarioFileError> {
    let invalid = |path: String, reason: String| ScenarioFileError {
        file: name.to_owned(),
        kind: FileErrorKind::Invalid { path, reason },
    };
    let value = parse_json(text, name)?;
    let entries = read_multi_scenarios(&value).map_err(|e| invalid(e.path, e.message))?;
    if entries.is_empty() {
        return Err(invalid("scenarios".into(), "no scenarios".into()));
    }
    Ok(entries)
}

/// [`parse_multi_scenarios`] of the file at `path`.
pub fn load_multi_scenarios(path: &std::path::Path) -> Result<Vec<MultiScenarioEntry>, ScenarioFileError> {
    let (name, text) = read(path)?;
    parse_multi_scenarios(&text, &name)
}

/// Writes scenario entries in the layout [`read_multi_scenarios`] reads (with the initial
/// velocities when given).
pub fn write_multi_scenarios(entries: &[MultiScenarioEntry]) -> Value {
    let list: Vec<Value> = entries
        .iter()
        .map(|e| {
            let mut m = Map::new();
            if let Some(c) = e.config_index {
                m.insert("config_index".into(), json!(c));
            }
            if let Some(k) = e.episode {
                m.insert("episode".into(), json!(k));
            }
            m.insert("num_robots".into(), json!(e.scenario.vessels.len()));
            m.insert("num_cores".into(), json!(e.scenario.env.cores.len()));
            m.insert("num_obstacles".into(), json!(e.scenario.env.obstacles.len()));
            if let InitialVelocity::Given(v) = &e.scenario.initial_velocity {
                m.insert("initial_velocity".into(), json!(v));
            }
            m.insert("scenario".into(), e.scenario.to_episode_data());
            Value::Object(m)
        })
        .collect();
    json!({ "scenarios": list })
}
