//! # eddy for Python: the native module `eddy._eddy`
//!
//! The Python package `eddy` (`pysrc/eddy/`) wraps these classes in Gymnasium's (and
//! PettingZoo's) API:
//!
//! - [`EnvCore`]: one world (eddy-sim's [`World`]) with its scenario source (generated with the
//!   training curriculum, the paper's test cases and streams, or a scenario list), its
//!   1000-action limit and its trajectory (for `render`);
//! - [`VecEnvCore`]: many of them, stepped in one call with the GIL released, with Gymnasium
//!   1.x's autoreset modes (next-step, same-step, disabled);
//! - [`PlannerCore`]: any planner `eddy-sim` accepts (`apf`, `ba`, `dqn:W`, `iqn:W,...`), also
//!   from the authors' JSON state dicts;
//! - [`multi::MultiEnvCore`]: the multi-vessel world (`eddy_sim::multi`, the authors' ICRA
//!   2024 env) with generated scenarios (counts) or a scenario list, per-vessel observations,
//!   rewards and ends, and the caller-side deactivation (PettingZoo's `ParallelEnv`,
//!   `eddy.MultiVesselEnv`).
//!
//! One episode loop: [`episode::EnvState`] (scenario source, limits, counters, the running
//! episode, its saved state as scenario plus actions) is the only place an episode is run,
//! generic over the world behind [`episode::Episode`] (start on a scenario, step, the action
//! log, the values a replay must give back): `EnvCore` holds one over the single vessel
//! ([`Single`]), `VecEnvCore` many, `MultiEnvCore` one over the multi-vessel world
//! ([`multi::Multi`]).
//!
//! Randomness: a generated scenario is `eddy_sim::generate_episode(params, base_seed,
//! episode)` (multi-vessel: `eddy_sim::multi::generate_multi_episode(counts, base_seed,
//! episode)`, the trainer's), where `base_seed` comes from the environment's `np_random`
//! (drawn by the Python side at `reset(seed=...)`) and `episode` counts the resets since then:
//! same seed, same bits, in a single environment or in any sub-environment of a vector one.

mod episode;
mod multi;

use std::path::Path;
use std::sync::Arc;

use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyTuple};
use serde::{Deserialize, Serialize};

use eddy_core::{IqnPlanner, Observation as CoreObservation, Planner as CorePlanner};
use eddy_plot::render::{FIELD_SIZE, Track, field_rgb, track_label};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerKind, PlannerSpec, TauSpec};
use eddy_sim::scenario_file::{ScenarioFileError, load_scenarios, parse_scenarios, scenario_list_to_string};
use eddy_sim::weights_io::{self, WeightsError};
use eddy_sim::{
    GenerationParams, MAX_EPISODE_STEPS, Mode, N_OBS, Outcome, Scenario, ScenarioSet, Stream, TestCase, World,
};

type Obs = [f64; N_OBS];

/// Which step count picks a generated episode's curriculum stage (on top of `total_steps`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
enum Clock {
    /// None: the stage of `total_steps`, fixed.
    Fixed,
    /// The actions this environment (or sub-environment) has taken.
    Instance,
    /// The actions all sub-environments of a vector environment have taken together (a
    /// single environment: its own).
    Shared,
}

impl Clock {
    fn parse(text: &str) -> PyResult<Clock> {
        match text {
            "fixed" => Ok(Clock::Fixed),
            "instance" => Ok(Clock::Instance),
            "shared" => Ok(Clock::Shared),
            other => Err(PyValueError::new_err(format!(
                "curriculum must be True, False, 'instance', 'shared' or 'fixed', got {other:?}"
            ))),
        }
    }
}

/// A generated single-vessel source: eddy-sim's generator in the training setting
/// (curriculum stage by `total_steps` plus the clock's steps), counts overridable.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SingleGenerator {
    clock: Clock,
    total_steps: u64,
    num_cores: Option<usize>,
    num_obstacles: Option<usize>,
}

/// What applies to every single-vessel scenario: the mode, the overrides, recording.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SingleSettings {
    #[serde(with = "episode::mode_name")]
    mode: Mode,
    n_substeps: Option<u32>,
    boundary: Option<bool>,
    record: bool,
}

type Source = episode::SourceOf<Single>;
type EnvState = episode::EnvState<Single>;

fn outcome_code(outcome: Option<Outcome>) -> i8 {
    match outcome {
        None => -1,
        Some(Outcome::Goal) => 0,
        Some(Outcome::Collision) => 1,
        Some(Outcome::OutOfBounds) => 2,
        Some(Outcome::Timeout) => 3,
    }
}

fn outcome_str(outcome: Option<Outcome>) -> Option<&'static str> {
    outcome.map(eddy_sim::protocol::outcome_name)
}

/// What one action did.
#[derive(Clone, Copy, Debug)]
struct StepOut {
    obs: Obs,
    reward: f64,
    terminated: bool,
    truncated: bool,
    outcome: Option<Outcome>,
}

/// A running single-vessel episode: the world and the episode's tallies and trajectory.
#[derive(Clone, Debug)]
struct Single {
    world: World,
    episode_return: f64,
    energy: f64,
    outcome: Option<Outcome>,
    last_obs: Obs,
    trajectory: Vec<[f64; 2]>,
}

/// A single-vessel episode's [`episode::Episode::Check`].
#[derive(Serialize, Deserialize, PartialEq)]
struct SingleCheck {
    outcome: i8,
    episode_return: u64,
    energy: u64,
    last_obs: Vec<u64>,
}

impl episode::Episode for Single {
    type Scenario = Scenario;
    type Generator = SingleGenerator;
    type Settings = SingleSettings;
    type Actions = usize;
    type Out = StepOut;
    type Check = SingleCheck;
    const LIST_OPTIONS: &'static str = "case= or scenarios=";

    fn generate(g: &SingleGenerator, seed: u64, episode: u64, steps: u64, shared: Option<u64>) -> Scenario {
        let at = match g.clock {
            Clock::Fixed => g.total_steps,
            Clock::Instance => g.total_steps.saturating_add(steps),
            Clock::Shared => g.total_steps.saturating_add(shared.unwrap_or(steps)),
        };
        let mut params = GenerationParams::training(at);
        if let Some(n) = g.num_cores {
            params.num_cores = n;
        }
        if let Some(n) = g.num_obstacles {
            params.num_obstacles = n;
        }
        eddy_sim::generate_episode(&params, seed, episode)
    }

    fn prepare(settings: &SingleSettings, mut scenario: Scenario) -> Scenario {
        if let Some(n) = settings.n_substeps {
            scenario.robot.n_substeps = n;
        }
        if let Some(b) = settings.boundary {
            scenario.set_boundary = b;
        }
        scenario
    }

    fn start(scenario: &Scenario, settings: &SingleSettings) -> Result<Single, String> {
        let mut world = World::from_scenario(scenario, settings.mode).map_err(|e| format!("invalid scenario: {e}"))?;
        let last_obs = world.reset();
        let trajectory = if settings.record { vec![world.position()] } else { Vec::new() };
        Ok(Single { world, episode_return: 0.0, energy: 0.0, outcome: None, last_obs, trajectory })
    }

    fn step(
        &mut self,
        &action: &usize,
        settings: &SingleSettings,
        steps: u32,
        max_steps: u32,
        log: &mut Vec<u8>,
    ) -> Result<(StepOut, bool), String> {
        let command = eddy_sim::action::action(action).map_err(|e| format!("{e}"))?;
        let step = self.world.step(command);
        log.push(action as u8);
        self.episode_return += step.reward;
        self.energy += f64::from(command.energy());
        if settings.record {
            self.trajectory.extend_from_slice(self.world.last_action_trajectory());
        }
        let terminated = step.terminated;
        // The 1000-action limit of the paper's evaluation (the authors' loop stops there),
        // never the world's own 1001st-action timeout.
        let truncated = !terminated && (step.truncated || steps >= max_steps);
        let outcome = if truncated { Some(Outcome::Timeout) } else { step.outcome };
        self.outcome = outcome;
        self.last_obs = step.observation;
        let out = StepOut { obs: step.observation, reward: step.reward, terminated, truncated, outcome };
        Ok((out, terminated || truncated))
    }

    fn replay(&self, log: &[u8]) -> Result<Vec<usize>, String> {
        Ok(log.iter().map(|&a| usize::from(a)).collect())
    }

    fn check(run: Option<&Single>) -> SingleCheck {
        let (outcome, episode_return, energy, last_obs) =
            run.map_or((None, 0.0, 0.0, [0.0; N_OBS]), |r| (r.outcome, r.episode_return, r.energy, r.last_obs));
        SingleCheck {
            outcome: outcome_code(outcome),
            episode_return: episode_return.to_bits(),
            energy: energy.to_bits(),
            last_obs: last_obs.iter().map(|v| v.to_bits()).collect(),
        }
    }

    fn scenarios_text(scenarios: &[Scenario]) -> Result<String, String> {
        let set = ScenarioSet { description: None, scenarios: scenarios.to_vec() };
        scenario_list_to_string(&set).map_err(|e| e.to_string())
    }

    fn scenarios_of(text: &str) -> Result<Vec<Scenario>, String> {
        parse_scenarios(text, "(a saved environment)").map(|set| set.scenarios).map_err(|e| e.to_string())
    }
}

/// The single-vessel view of the loop's state.
impl EnvState {
    fn world(&self) -> Option<&World> {
        self.run.as_ref().map(|r| &r.world)
    }

    /// The current observation (zeros before the first reset).
    fn last_obs(&self) -> Obs {
        self.run.as_ref().map_or([0.0; N_OBS], |r| r.last_obs)
    }

    fn episode_return(&self) -> f64 {
        self.run.as_ref().map_or(0.0, |r| r.episode_return)
    }

    fn energy(&self) -> f64 {
        self.run.as_ref().map_or(0.0, |r| r.energy)
    }

    fn outcome(&self) -> Option<Outcome> {
        self.run.as_ref().and_then(|r| r.outcome)
    }

    /// The largest |value| of each of the 26 observation components over every episode this
    /// environment can run (its `observation_space`): velocity over ground at most the
    /// vessel's top speed plus every core's edge speed (a Rankine core is fastest at its
    /// radius, and the flow is their sum); the goal at most its distance at the start plus
    /// that speed times the episode's length (without a boundary) or, with one, the map's
    /// farthest corner plus one action's travel (the episode ends on leaving the map); a
    /// sonar point within the sonar's range.
    fn obs_bounds(&self) -> [f64; N_OBS] {
        struct Case {
            v_max: f64,
            start_goal: f64,
            corner: f64,
            action_s: f64,
            boundary: bool,
            range: f64,
        }
        let settings = &self.settings;
        let cases: Vec<Case> = match &self.source {
            episode::Source::Generated(g) => {
                let env = eddy_sim::EnvConfig::default();
                let robot = eddy_sim::RobotConfig::default();
                let cores = g
                    .num_cores
                    .unwrap_or_else(|| eddy_sim::scenario::CURRICULUM.iter().map(|s| s.num_cores).max().unwrap_or(0));
                let n = settings.n_substeps.unwrap_or(eddy_sim::scenario::TRAINING_N_SUBSTEPS);
                let diag = env.width.hypot(env.height);
                vec![Case {
                    v_max: robot.max_speed + cores as f64 * env.v_range[1],
                    start_goal: diag,
                    corner: diag,
                    action_s: robot.dt * f64::from(n),
                    boundary: settings.boundary.unwrap_or(false),
                    range: robot.sonar.range,
                }]
            }
            episode::Source::List(list) => list
                .iter()
                .map(|sc| {
                    let (env, robot) = (&sc.env, &sc.robot);
                    let edge: f64 =
                        env.cores.iter().map(|c| c.gamma / (2.0 * std::f64::consts::PI * env.core_radius)).sum();
                    let [gx, gy] = env.goal;
                    let corner = [(0.0, 0.0), (env.width, 0.0), (0.0, env.height), (env.width, env.height)]
                        .iter()
                        .map(|&(x, y)| (x - gx).hypot(y - gy))
                        .fold(0.0, f64::max);
                    Case {
                        v_max: robot.max_speed.max(robot.init_speed) + edge,
                        start_goal: (env.start[0] - gx).hypot(env.start[1] - gy),
                        corner,
                        action_s: robot.dt * f64::from(settings.n_substeps.unwrap_or(robot.n_substeps)),
                        boundary: settings.boundary.unwrap_or(sc.set_boundary),
                        range: robot.sonar.range,
                    }
                })
                .collect(),
        };
        let mut high = [0.0f64; N_OBS];
        for c in cases {
            let goal = if c.boundary {
                c.start_goal.max(c.corner) + c.v_max * c.action_s
            } else {
                c.start_goal + c.v_max * c.action_s * f64::from(self.max_steps)
            };
            for (i, h) in high.iter_mut().enumerate() {
                let v = match i {
                    0 | 1 => c.v_max,
                    2 | 3 => goal,
                    _ => c.range,
                };
                *h = h.max(v);
            }
        }
        high
    }

    fn render(&self, label: &str) -> Result<Vec<u8>, String> {
        let run = self.run.as_ref().ok_or("call reset() before render()")?;
        let points = if self.settings.record { &run.trajectory[..] } else { &[] };
        let tracks = [Track { label: track_label(label, run.outcome, self.steps), points }];
        field_rgb(&run.world, &tracks).map_err(|e| e.to_string())
    }
}

// ---------------------------------------------------------------------------------------
// Saved state (pickle, copy.deepcopy): `episode::SavedEnv` for one environment, its
// pieces for a vector one, and the planner's.
// ---------------------------------------------------------------------------------------

/// The format of every saved state ([`episode::SavedEnv`] of either world, [`SavedVecEnv`],
/// [`SavedPlanner`]); a state of another version is refused.
const STATE_VERSION: u32 = 1;

type SavedSource = episode::SavedSource<Single>;
type SavedEnvState = episode::SavedEnvState<Single>;

#[derive(Serialize, Deserialize)]
struct SavedVecEnv {
    /// Shared by every sub-environment.
    source: SavedSource,
    envs: Vec<SavedEnvState>,
    f64_obs: bool,
    autoreset: u8,
    pending: Vec<bool>,
    shared_steps: u64,
}

/// A saved state on the wire: the format, then the state.
#[derive(Serialize, Deserialize)]
struct Versioned<T> {
    version: u32,
    state: T,
}

/// `state` as the bytes `save` returns (JSON, with [`STATE_VERSION`]).
fn saved_bytes<'py, T: Serialize>(py: Python<'py>, state: T) -> PyResult<Bound<'py, PyBytes>> {
    let bytes = serde_json::to_vec(&Versioned { version: STATE_VERSION, state })
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(PyBytes::new(py, &bytes))
}

/// The state in `bytes` (from [`saved_bytes`]), refused with a `ValueError` naming `what`
/// if it does not parse or is of another format.
fn read_saved<T: serde::de::DeserializeOwned>(bytes: &[u8], what: &str) -> PyResult<T> {
    let saved: Versioned<T> = serde_json::from_slice(bytes).map_err(|e| state_error(what)(e.to_string()))?;
    if saved.version != STATE_VERSION {
        return Err(state_error(what)(format!(
            "a saved state of format {}; this eddy reads format {STATE_VERSION}",
            saved.version
        )));
    }
    Ok(saved.state)
}

fn state_error(what: &str) -> impl Fn(String) -> PyErr + '_ {
    move |e| PyValueError::new_err(format!("cannot restore the {what}: {e}"))
}

/// A one-environment core's state (`EnvCore`, `MultiEnvCore`) as the bytes `save` returns.
fn save_env<'py, W: episode::Episode>(
    py: Python<'py>,
    state: &episode::EnvState<W>,
    f64_obs: bool,
) -> PyResult<Bound<'py, PyBytes>> {
    saved_bytes(py, episode::SavedEnv::of(state, f64_obs).map_err(PyRuntimeError::new_err)?)
}

/// The state and `f64_obs` of a one-environment core from [`save_env`]'s bytes (`what`: the
/// environment's name in the errors).
fn restore_env<W: episode::Episode>(bytes: &[u8], what: &str) -> PyResult<(episode::EnvState<W>, bool)> {
    let saved: episode::SavedEnv<W> = read_saved(bytes, what)?;
    saved.restore().map_err(state_error(what))
}

/// `(restore function of this module, (bytes,))`: what `__reduce__` returns.
fn reduce<'py>(py: Python<'py>, restore: &str, bytes: &[u8]) -> PyResult<Bound<'py, PyTuple>> {
    let f = py.import("eddy._eddy")?.getattr(restore)?;
    let args = PyTuple::new(py, [PyBytes::new(py, bytes)])?;
    PyTuple::new(py, [f, args.into_any()])
}

fn mode_of(mode: &str) -> PyResult<Mode> {
    Mode::from_name(mode)
        .ok_or_else(|| PyValueError::new_err(format!("mode must be 'compat' or 'strict', got {mode:?}")))
}

fn scenario_error(e: ScenarioFileError) -> PyErr {
    if let eddy_sim::scenario_file::FileErrorKind::Io(io) = &e.kind
        && io.kind() == std::io::ErrorKind::NotFound
    {
        return PyFileNotFoundError::new_err(e.to_string());
    }
    PyValueError::new_err(e.to_string())
}

/// Builds a source from the Python-side options (checked there for types).
#[allow(clippy::too_many_arguments)]
fn source_of(
    case: Option<&str>,
    stream: &str,
    seed: u64,
    episodes: Option<usize>,
    scenarios_path: Option<&str>,
    scenarios_json: Option<&str>,
    curriculum: &str,
    total_steps: u64,
    num_cores: Option<usize>,
    num_obstacles: Option<usize>,
) -> PyResult<Source> {
    let clock = Clock::parse(curriculum)?;
    let given = [case.is_some(), scenarios_path.is_some(), scenarios_json.is_some()];
    if given.iter().filter(|&&g| g).count() > 1 {
        return Err(PyValueError::new_err("give at most one of case= and scenarios="));
    }
    if let Some(case) = case {
        let case = match case.to_ascii_lowercase().as_str() {
            "tc1" => TestCase::Tc1,
            "tc2" => TestCase::Tc2,
            other => return Err(PyValueError::new_err(format!("case must be 'tc1' or 'tc2', got {other:?}"))),
        };
        let stream = match stream {
            "paper" => Stream::Paper,
            "fresh" => Stream::Fresh,
            "eddy" => Stream::Eddy,
            other => {
                return Err(PyValueError::new_err(format!("stream must be 'paper', 'fresh' or 'eddy', got {other:?}")));
            }
        };
        let n = episodes.unwrap_or(eddy_sim::scenario::PAPER_RESETS_PER_CASE);
        if n == 0 {
            return Err(PyValueError::new_err("episodes must be at least 1"));
        }
        let list =
            eddy_sim::test_case_scenarios(case, stream, seed, n).map_err(|e| PyValueError::new_err(e.to_string()))?;
        return Ok(episode::Source::List(Arc::new(list)));
    }
    let set = match (scenarios_path, scenarios_json) {
        (Some(path), _) => Some(load_scenarios(path).map_err(scenario_error)?),
        (None, Some(text)) => Some(parse_scenarios(text, "(scenarios given from Python)").map_err(scenario_error)?),
        (None, None) => None,
    };
    if let Some(set) = set {
        if set.scenarios.is_empty() {
            return Err(PyValueError::new_err("the scenario list is empty"));
        }
        let mut list = set.scenarios;
        if let Some(n) = episodes {
            list.truncate(n.max(1));
        }
        return Ok(episode::Source::List(Arc::new(list)));
    }
    Ok(Source::Generated(SingleGenerator { clock, total_steps, num_cores, num_obstacles }))
}

fn check_settings(n_substeps: Option<u32>, max_steps: u32) -> PyResult<()> {
    if let Some(n) = n_substeps
        && !(1..=eddy_sim::scenario::MAX_SUBSTEPS).contains(&n)
    {
        return Err(PyValueError::new_err(format!(
            "N (sub-steps per action) must be in 1..={}, got {n}",
            eddy_sim::scenario::MAX_SUBSTEPS
        )));
    }
    if !(1..=MAX_EPISODE_STEPS).contains(&max_steps) {
        return Err(PyValueError::new_err(format!("max_episode_steps must be in 1..={MAX_EPISODE_STEPS}")));
    }
    Ok(())
}

fn obs_f32(obs: &Obs) -> Vec<f32> {
    // The board's view: eddy-core's `Observation::from_f64` (each value rounded to f32).
    CoreObservation::from_f64(obs).to_array().to_vec()
}

fn obs_array<'py>(py: Python<'py>, obs: &Obs, f64_obs: bool) -> Bound<'py, PyAny> {
    if f64_obs { PyArray1::from_slice(py, obs).into_any() } else { PyArray1::from_vec(py, obs_f32(obs)).into_any() }
}

fn rgb_array(py: Python<'_>, rgb: Vec<u8>) -> PyResult<Bound<'_, PyArray3<u8>>> {
    let (w, h) = FIELD_SIZE;
    let array = Array3::from_shape_vec((h as usize, w as usize, 3), rgb)
        .map_err(|e| PyRuntimeError::new_err(format!("picture buffer: {e}")))?;
    Ok(array.into_pyarray(py))
}

/// One environment (the Python class `eddy.MarineNavEnv` wraps it).
#[pyclass(module = "eddy._eddy")]
#[derive(Clone)]
struct EnvCore {
    state: EnvState,
    f64_obs: bool,
}

#[pymethods]
impl EnvCore {
    #[new]
    #[pyo3(signature = (*, mode, n_substeps, boundary, max_steps, case, stream, seed, episodes, scenarios_path,
                        scenarios_json, curriculum, total_steps, num_cores, num_obstacles, f64_obs, record))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        mode: &str,
        n_substeps: Option<u32>,
        boundary: Option<bool>,
        max_steps: u32,
        case: Option<&str>,
        stream: &str,
        seed: u64,
        episodes: Option<usize>,
        scenarios_path: Option<&str>,
        scenarios_json: Option<&str>,
        curriculum: &str,
        total_steps: u64,
        num_cores: Option<usize>,
        num_obstacles: Option<usize>,
        f64_obs: bool,
        record: bool,
    ) -> PyResult<Self> {
        check_settings(n_substeps, max_steps)?;
        let source = source_of(
            case,
            stream,
            seed,
            episodes,
            scenarios_path,
            scenarios_json,
            curriculum,
            total_steps,
            num_cores,
            num_obstacles,
        )?;
        let settings = SingleSettings { mode: mode_of(mode)?, n_substeps, boundary, record };
        let state = EnvState::new(source, settings, max_steps);
        Ok(EnvCore { state, f64_obs })
    }

    /// Starts the episode stream again from `base_seed` (episode 0, the list's first scenario).
    fn seed(&mut self, base_seed: u64) {
        self.state.seed(base_seed);
    }

    /// The whole state as bytes (`pickle`): settings, counters, and the running episode as
    /// its scenario and actions, replayed bit for bit by `_restore_env`.
    fn save<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        save_env(py, &self.state, self.f64_obs)
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let bytes = self.save(py)?;
        reduce(py, "_restore_env", bytes.as_bytes())
    }

    /// An independent copy (its own world and counters).
    fn __copy__(&self) -> Self {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }

    /// The next episode (or scenario `index` of a list); returns the first observation.
    #[pyo3(signature = (index=None))]
    fn reset<'py>(&mut self, py: Python<'py>, index: Option<usize>) -> PyResult<Bound<'py, PyAny>> {
        let obs = self.state.reset(index, None).map_err(PyValueError::new_err)?.last_obs;
        Ok(obs_array(py, &obs, self.f64_obs))
    }

    /// One action: (obs, reward, terminated, truncated, outcome or None).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(Bound<'py, PyAny>, f64, bool, bool, Option<&'static str>)> {
        let index = usize::try_from(action)
            .map_err(|_| PyValueError::new_err(format!("action {action} is not one of 0..8")))?;
        if index >= eddy_sim::N_ACTIONS {
            return Err(PyValueError::new_err(format!("action {action} is not one of 0..8")));
        }
        let out = self.state.step(&index).map_err(PyRuntimeError::new_err)?;
        Ok((obs_array(py, &out.obs, self.f64_obs), out.reward, out.terminated, out.truncated, outcome_str(out.outcome)))
    }

    /// Actions taken in this episode.
    #[getter]
    fn steps(&self) -> u32 {
        self.state.steps
    }
    /// The largest |value| of each observation component (`EnvState::obs_bounds`).
    fn obs_bounds(&self) -> Vec<f64> {
        self.state.obs_bounds().to_vec()
    }
    /// The episode's action limit (`truncated`, outcome "timeout" when reached).
    #[getter]
    fn max_steps(&self) -> u32 {
        self.state.max_steps
    }
    #[setter]
    fn set_max_steps(&mut self, max_steps: u32) -> PyResult<()> {
        check_settings(None, max_steps)?;
        self.state.max_steps = max_steps;
        Ok(())
    }
    /// Actions taken since the environment was made (the curriculum's clock).
    #[getter]
    fn total_steps(&self) -> u64 {
        self.state.total_env_steps
    }
    /// Undiscounted return of this episode so far.
    #[getter]
    fn episode_return(&self) -> f64 {
        self.state.episode_return()
    }
    /// Sum over this episode's actions of |a|/0.4 + |w|/(pi/6).
    #[getter]
    fn energy(&self) -> f64 {
        self.state.energy()
    }
    /// The list index of the running scenario (None for generated ones).
    #[getter]
    fn scenario_index(&self) -> Option<usize> {
        self.state.scenario_index
    }
    /// Scenarios in the list (None for generated ones).
    #[getter]
    fn num_scenarios(&self) -> Option<usize> {
        self.state.list_len()
    }
    /// Seconds per action (dt x N) of the running scenario.
    #[getter]
    fn seconds_per_action(&self) -> Option<f64> {
        self.state.world().map(|w| w.robot().dt * f64::from(w.robot().n_substeps))
    }
    /// Vessel (x, y, heading, speed), world frame.
    #[getter]
    fn vessel(&self) -> Option<(f64, f64, f64, f64)> {
        self.state.world().map(|w| {
            let p = w.position();
            (p[0], p[1], w.heading(), w.speed())
        })
    }
    /// Velocity over ground (world frame) of the last sub-step.
    #[getter]
    fn velocity(&self) -> Option<(f64, f64)> {
        self.state.world().map(|w| (w.velocity()[0], w.velocity()[1]))
    }
    /// The authors' `info["state"]` of the last action.
    #[getter]
    fn info_state(&self) -> &'static str {
        match self.state.outcome() {
            None | Some(Outcome::Timeout) => "normal",
            Some(o) => o.info_state(),
        }
    }
    /// The episode's positions after every sub-step, the start first (when recording).
    fn trajectory<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let trajectory = self.state.run.as_ref().map_or(&[][..], |r| &r.trajectory[..]);
        let flat: Vec<f64> = trajectory.iter().flatten().copied().collect();
        let n = trajectory.len();
        let array = Array2::from_shape_vec((n, 2), flat).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(array.into_pyarray(py))
    }
    /// The `eddy-sim render` picture of this episode: (800, 900, 3) uint8.
    fn render<'py>(&self, py: Python<'py>, label: &str) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let rgb = self.state.render(label).map_err(PyRuntimeError::new_err)?;
        rgb_array(py, rgb)
    }
}

/// Many environments stepped in one call, the GIL released (the Python class
/// `eddy.MarineNavVectorEnv` wraps it).
#[pyclass(module = "eddy._eddy")]
#[derive(Clone)]
struct VecEnvCore {
    envs: Vec<EnvState>,
    f64_obs: bool,
    /// 0 next-step, 1 same-step, 2 disabled.
    autoreset: u8,
    pending: Vec<bool>,
    /// Actions of all sub-environments together: the curriculum clock `shared`.
    shared_steps: u64,
}

type VecStep<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<i8>>,
    Option<(Bound<'py, PyAny>, Bound<'py, PyArray1<bool>>)>,
    Bound<'py, PyArray2<f64>>,
);

impl VecEnvCore {
    fn batch<'py>(&self, py: Python<'py>, obs: &[Obs]) -> PyResult<Bound<'py, PyAny>> {
        let n = obs.len();
        Ok(if self.f64_obs {
            let flat: Vec<f64> = obs.iter().flatten().copied().collect();
            Array2::from_shape_vec((n, N_OBS), flat)
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
                .into_pyarray(py)
                .into_any()
        } else {
            let flat: Vec<f32> = obs.iter().flat_map(obs_f32).collect();
            Array2::from_shape_vec((n, N_OBS), flat)
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
                .into_pyarray(py)
                .into_any()
        })
    }
}

#[pymethods]
impl VecEnvCore {
    #[new]
    #[pyo3(signature = (num_envs, *, mode, n_substeps, boundary, max_steps, case, stream, seed, episodes,
                        scenarios_path, scenarios_json, curriculum, total_steps, num_cores, num_obstacles,
                        f64_obs, autoreset))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: usize,
        mode: &str,
        n_substeps: Option<u32>,
        boundary: Option<bool>,
        max_steps: u32,
        case: Option<&str>,
        stream: &str,
        seed: u64,
        episodes: Option<usize>,
        scenarios_path: Option<&str>,
        scenarios_json: Option<&str>,
        curriculum: &str,
        total_steps: u64,
        num_cores: Option<usize>,
        num_obstacles: Option<usize>,
        f64_obs: bool,
        autoreset: &str,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        check_settings(n_substeps, max_steps)?;
        let autoreset = match autoreset {
            "NextStep" => 0,
            "SameStep" => 1,
            "Disabled" => 2,
            other => return Err(PyValueError::new_err(format!("unknown autoreset mode {other:?}"))),
        };
        let source = source_of(
            case,
            stream,
            seed,
            episodes,
            scenarios_path,
            scenarios_json,
            curriculum,
            total_steps,
            num_cores,
            num_obstacles,
        )?;
        let settings = SingleSettings { mode: mode_of(mode)?, n_substeps, boundary, record: false };
        let template = EnvState::new(source, settings, max_steps);
        let envs = (0..num_envs)
            .map(|i| {
                let mut e = template.clone();
                if e.list_len().is_some() {
                    e.offset = i;
                    e.stride = num_envs;
                    e.next_index = i;
                }
                e
            })
            .collect();
        Ok(VecEnvCore { envs, f64_obs, autoreset, pending: vec![false; num_envs], shared_steps: 0 })
    }

    /// Starts sub-environment `i`'s episode stream again from `base_seed`.
    fn seed(&mut self, i: usize, base_seed: u64) -> PyResult<()> {
        let env = self.envs.get_mut(i).ok_or_else(|| PyIndexError::new_err(format!("no sub-environment {i}")))?;
        env.seed(base_seed);
        Ok(())
    }

    /// The whole state as bytes (`pickle`), as `EnvCore.save` for every sub-environment.
    fn save<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let first = self.envs.first().ok_or_else(|| PyRuntimeError::new_err("no sub-environment"))?;
        let envs = self.envs.iter().map(SavedEnvState::of).collect::<Result<Vec<_>, _>>();
        let saved = SavedVecEnv {
            source: SavedSource::of(&first.source).map_err(PyRuntimeError::new_err)?,
            envs: envs.map_err(PyRuntimeError::new_err)?,
            f64_obs: self.f64_obs,
            autoreset: self.autoreset,
            pending: self.pending.clone(),
            shared_steps: self.shared_steps,
        };
        saved_bytes(py, saved)
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let bytes = self.save(py)?;
        reduce(py, "_restore_vec_env", bytes.as_bytes())
    }

    /// An independent copy (its own worlds and counters).
    fn __copy__(&self) -> Self {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }

    /// Resets the sub-environments in `mask` (all if None); returns every sub-environment's
    /// current observation.
    #[pyo3(signature = (mask=None, index=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        mask: Option<Vec<bool>>,
        index: Option<usize>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let n = self.envs.len();
        let mask = mask.unwrap_or_else(|| vec![true; n]);
        if mask.len() != n {
            return Err(PyValueError::new_err(format!(
                "reset mask has {} entries for {n} sub-environments",
                mask.len()
            )));
        }
        for (i, env) in self.envs.iter_mut().enumerate() {
            if mask[i] {
                env.reset(index, Some(self.shared_steps)).map_err(PyValueError::new_err)?;
                self.pending[i] = false;
            }
        }
        let obs: Vec<Obs> = self.envs.iter().map(EnvState::last_obs).collect();
        self.batch(py, &obs)
    }

    /// One action per sub-environment, the GIL released. Returns (obs, rewards, terminated,
    /// truncated, outcome codes (-1 none, 0 goal, 1 collision, 2 out of bounds, 3 timeout),
    /// (final obs, mask) in same-step mode, and per sub-env [steps, return, energy] of the
    /// episode the step ended (zeros elsewhere).
    fn step<'py>(&mut self, py: Python<'py>, actions: PyReadonlyArray1<'py, i64>) -> PyResult<VecStep<'py>> {
        let n = self.envs.len();
        if actions.len() != n {
            return Err(PyValueError::new_err(format!("{} actions for {n} sub-environments", actions.len())));
        }
        let actions: Vec<i64> = actions.as_array().to_vec();
        for (i, &a) in actions.iter().enumerate() {
            if !(0..eddy_sim::N_ACTIONS as i64).contains(&a) {
                return Err(PyValueError::new_err(format!("action {a} of sub-environment {i} is not one of 0..8")));
            }
            if self.autoreset == 2 && self.pending[i] {
                return Err(PyRuntimeError::new_err(format!(
                    "sub-environment {i} has ended: reset it with options={{'reset_mask': ...}}"
                )));
            }
        }
        let autoreset = self.autoreset;
        let envs = &mut self.envs;
        let pending = &mut self.pending;
        let shared = &mut self.shared_steps;
        let result = py.detach(move || -> Result<_, String> {
            let mut obs = vec![[0.0; N_OBS]; n];
            let mut rewards = vec![0.0; n];
            let mut term = vec![false; n];
            let mut trunc = vec![false; n];
            let mut codes = vec![-1i8; n];
            let mut finals = vec![[0.0; N_OBS]; n];
            let mut final_mask = vec![false; n];
            let mut ended = vec![0.0; 3 * n];
            for (i, env) in envs.iter_mut().enumerate() {
                if autoreset == 0 && pending[i] {
                    obs[i] = env.reset(None, Some(*shared))?.last_obs;
                    pending[i] = false;
                    continue;
                }
                let out = env.step(&(actions[i] as usize))?;
                *shared += 1;
                rewards[i] = out.reward;
                term[i] = out.terminated;
                trunc[i] = out.truncated;
                codes[i] = outcome_code(out.outcome);
                obs[i] = out.obs;
                if out.terminated || out.truncated {
                    ended[3 * i] = f64::from(env.steps);
                    ended[3 * i + 1] = env.episode_return();
                    ended[3 * i + 2] = env.energy();
                    if autoreset == 1 {
                        finals[i] = out.obs;
                        final_mask[i] = true;
                        obs[i] = env.reset(None, Some(*shared))?.last_obs;
                    } else {
                        pending[i] = true;
                    }
                }
            }
            Ok((obs, rewards, term, trunc, codes, finals, final_mask, ended))
        });
        let (obs, rewards, term, trunc, codes, finals, final_mask, ended) = result.map_err(PyRuntimeError::new_err)?;
        let finals = if self.autoreset == 1 {
            Some((self.batch(py, &finals)?, PyArray1::from_vec(py, final_mask)))
        } else {
            None
        };
        let ended = Array2::from_shape_vec((n, 3), ended).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok((
            self.batch(py, &obs)?,
            PyArray1::from_vec(py, rewards),
            PyArray1::from_vec(py, term),
            PyArray1::from_vec(py, trunc),
            PyArray1::from_vec(py, codes),
            finals,
            ended.into_pyarray(py),
        ))
    }

    /// The largest |value| of each observation component over every sub-environment.
    fn obs_bounds(&self) -> Vec<f64> {
        let mut high = [0.0f64; N_OBS];
        for e in &self.envs {
            for (h, v) in high.iter_mut().zip(e.obs_bounds()) {
                *h = h.max(v);
            }
        }
        high.to_vec()
    }

    /// Scenario list index of each sub-environment's running scenario (-1: generated).
    fn scenario_indices(&self) -> Vec<i64> {
        self.envs.iter().map(|e| e.scenario_index.map_or(-1, |i| i as i64)).collect()
    }
}

// ---------------------------------------------------------------------------------------
// Planners.
// ---------------------------------------------------------------------------------------

/// A planner instance: IQN (with its quantiles) or any other.
enum Instance<'a> {
    Iqn(Box<IqnPlanner<'a>>),
    Other(Box<dyn CorePlanner + Send + 'a>),
}

type InstanceOf<'a> = Instance<'a>;

self_cell::self_cell!(
    struct PlannerCell {
        owner: LoadedPlanner,
        #[not_covariant]
        dependent: InstanceOf,
    }
);

fn weights_error(e: WeightsError) -> PyErr {
    if let WeightsError::Io { source, .. } = &e
        && source.kind() == std::io::ErrorKind::NotFound
    {
        return PyFileNotFoundError::new_err(e.to_string());
    }
    PyValueError::new_err(e.to_string())
}

fn load_planner(spec: &PlannerSpec) -> PyResult<LoadedPlanner> {
    let json_path = |p: &Path| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"));
    match &spec.kind {
        PlannerKind::Iqn { weights, risk, taus, quant } if json_path(weights) => {
            if *quant {
                return Err(PyValueError::new_err(format!(
                    "planner `{}`: ,quant needs a .eddy file (convert the JSON with eddy.import_weights first)",
                    spec.text
                )));
            }
            let text = read_text(weights)?;
            let w =
                weights_io::from_state_dict_json(&text, &weights.display().to_string(), eddy_core::IqnWeights::zeroed)
                    .map_err(weights_error)?;
            Ok(LoadedPlanner::from_iqn_risk(&spec.text, Arc::from(w), *risk, *taus))
        }
        PlannerKind::Dqn { weights } if json_path(weights) => {
            let text = read_text(weights)?;
            let w =
                weights_io::from_state_dict_json(&text, &weights.display().to_string(), eddy_core::DqnWeights::zeroed)
                    .map_err(weights_error)?;
            Ok(LoadedPlanner::from_dqn(&spec.text, Arc::from(w)))
        }
        _ => LoadedPlanner::load(spec).map_err(weights_error),
    }
}

fn read_text(path: &Path) -> PyResult<String> {
    std::fs::read_to_string(path)
        .map_err(|source| weights_error(WeightsError::Io { path: path.display().to_string(), source }))
}

fn instantiate(loaded: LoadedPlanner, episode: u64) -> PyResult<PlannerCell> {
    let is_iqn = matches!(loaded.spec.kind, PlannerKind::Iqn { quant: false, .. });
    PlannerCell::try_new(loaded, |owner| {
        if is_iqn {
            owner.instantiate_iqn(episode).map(|p| Instance::Iqn(Box::new(p)))
        } else {
            owner.instantiate(episode).map(Instance::Other)
        }
    })
    .map_err(|e| PyValueError::new_err(format!("{e}")))
}

/// What one decision returns to Python, before the arrays are made.
struct Decided {
    decision: eddy_core::Decision,
    quantiles: Option<Vec<f32>>,
}

/// One planner with what its saved state needs: the episode it was made for, the decisions
/// since, and the last observation.
struct PlannerState {
    cell: PlannerCell,
    episode: u64,
    decisions: u64,
    last: Option<Obs>,
}

impl PlannerState {
    fn new(loaded: LoadedPlanner, episode: u64) -> PyResult<Self> {
        Ok(PlannerState { cell: instantiate(loaded, episode)?, episode, decisions: 0, last: None })
    }

    fn decide(&mut self, values: &Obs) -> Decided {
        let sensed = CoreObservation::from_f64(values);
        self.decisions += 1;
        self.last = Some(*values);
        self.cell.with_dependent_mut(|_, instance| match instance {
            Instance::Iqn(p) => {
                let decision = p.decide(&sensed);
                Decided { decision, quantiles: Some(p.quantiles().iter().flatten().copied().collect()) }
            }
            Instance::Other(p) => Decided { decision: p.decide(&sensed), quantiles: None },
        })
    }

    /// Brings a fresh planner to the state after `decisions` decisions, the last on `last`:
    /// a planner's only state across decisions is its random fractions' generator, which
    /// draws once per decision whatever the observation (a non-finite one is decided at
    /// once), so the first `decisions - 1` are decided on NaN; the last one restores the
    /// last decision's results (fractions, quantiles).
    fn replay(&mut self, decisions: u64, last: Option<Obs>) {
        let random = matches!(self.cell.borrow_owner().spec.kind, PlannerKind::Iqn { taus: TauSpec::Random(_), .. });
        if let Some(last) = last {
            if random {
                let nan = CoreObservation::from_f64(&[f64::NAN; N_OBS]);
                for _ in 1..decisions {
                    self.cell.with_dependent_mut(|_, instance| match instance {
                        Instance::Iqn(p) => _ = p.decide(&nan),
                        Instance::Other(p) => _ = p.decide(&nan),
                    });
                }
            }
            self.decide(&last);
        }
        self.decisions = decisions;
    }
}

/// A planner (the Python class `eddy.Planner` wraps it). Usable from any thread (one call
/// at a time: a call from another thread while one runs waits for it).
#[pyclass(module = "eddy._eddy")]
struct PlannerCore {
    state: std::sync::Mutex<PlannerState>,
}

type DecideOut<'py> =
    (usize, Option<Bound<'py, PyArray1<f32>>>, Option<f32>, Option<Bound<'py, PyArray2<f32>>>, Option<&'static str>);

/// The 26 values of an observation, checked: finite, and finite in f32.
fn checked_obs(view: numpy::ndarray::ArrayView1<'_, f64>, row: Option<usize>) -> PyResult<Obs> {
    let at = |i: usize| match row {
        Some(r) => format!("observation[{r}, {i}]"),
        None => format!("observation[{i}]"),
    };
    if view.len() != N_OBS {
        return Err(PyValueError::new_err(format!("an observation has {N_OBS} values, got {}", view.len())));
    }
    let mut values = [0.0f64; N_OBS];
    for (i, (dst, src)) in values.iter_mut().zip(view.iter()).enumerate() {
        if !src.is_finite() {
            return Err(PyValueError::new_err(format!(
                "{} = {src} is not finite (a planner takes finite observations only)",
                at(i)
            )));
        }
        *dst = *src;
    }
    if let Some(i) = CoreObservation::from_f64(&values).to_array().iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{} = {} overflows float32 (a planner takes finite observations only)",
            at(i),
            values[i]
        )));
    }
    Ok(values)
}

fn fallback_name(f: eddy_core::Fallback) -> &'static str {
    match f {
        eddy_core::Fallback::NonFiniteObservation => "non-finite observation",
        eddy_core::Fallback::NonFiniteOutput => "non-finite output",
        _ => "fallback",
    }
}

impl PlannerCore {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, PlannerState>> {
        self.state.lock().map_err(|_| PyRuntimeError::new_err("the planner failed in another thread"))
    }
}

#[pymethods]
impl PlannerCore {
    #[new]
    #[pyo3(signature = (spec, episode=0))]
    fn new(spec: &str, episode: u64) -> PyResult<Self> {
        let parsed: PlannerSpec =
            spec.parse().map_err(|e: eddy_sim::planner_spec::SpecError| PyValueError::new_err(e.0))?;
        Ok(PlannerCore { state: std::sync::Mutex::new(PlannerState::new(load_planner(&parsed)?, episode)?) })
    }

    /// A fresh instance for episode `episode` (only `taus=random:SEED` depends on it).
    fn reset(&self, episode: u64) -> PyResult<()> {
        let mut state = self.lock()?;
        let loaded = state.cell.borrow_owner().clone();
        *state = PlannerState::new(loaded, episode)?;
        Ok(())
    }

    /// The specification as given.
    #[getter]
    fn spec(&self) -> PyResult<String> {
        Ok(self.lock()?.cell.borrow_owner().spec.text.clone())
    }

    /// One decision on a 26-value observation (f64 values are rounded to f32 first, as the
    /// board sees them): (action, Q values or None, phi or None, quantiles [32, 9] or None,
    /// fallback reason or None).
    fn decide<'py>(&self, py: Python<'py>, obs: PyReadonlyArray1<'py, f64>) -> PyResult<DecideOut<'py>> {
        let values = checked_obs(obs.as_array(), None)?;
        let Decided { decision, quantiles } = self.lock()?.decide(&values);
        let quantiles = match quantiles {
            Some(q) => Some(
                Array2::from_shape_vec((eddy_core::K, eddy_core::N_ACTIONS), q)
                    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
                    .into_pyarray(py),
            ),
            None => None,
        };
        Ok((
            decision.action.index(),
            decision.q_values.map(|q| PyArray1::from_slice(py, &q)),
            decision.phi,
            quantiles,
            decision.fallback.map(fallback_name),
        ))
    }

    /// Decisions on many observations ([n, 26]) in order, as `decide` one after the other,
    /// with the GIL released: (actions [n], Q values [n, 9] (zeros where a planner gives
    /// none), phi [n] (NaN where none)).
    #[allow(clippy::type_complexity)]
    fn decide_batch<'py>(
        &self,
        py: Python<'py>,
        obs: numpy::PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>)> {
        let view = obs.as_array();
        if view.ncols() != N_OBS {
            return Err(PyValueError::new_err(format!("observations have shape (n, {N_OBS}), got {:?}", view.shape())));
        }
        let rows = view.rows().into_iter().enumerate().map(|(r, row)| checked_obs(row, Some(r)));
        let rows = rows.collect::<PyResult<Vec<Obs>>>()?;
        let state = &self.state;
        let out = py.detach(move || -> Result<_, String> {
            let mut state = state.lock().map_err(|_| "the planner failed in another thread".to_owned())?;
            let n = rows.len();
            let (mut actions, mut q, mut phi) =
                (vec![0i64; n], vec![0.0f32; n * eddy_core::N_ACTIONS], vec![f32::NAN; n]);
            for (i, row) in rows.iter().enumerate() {
                let d = state.decide(row).decision;
                actions[i] = d.action.index() as i64;
                if let (Some(values), Some(dst)) = (d.q_values, q.chunks_mut(eddy_core::N_ACTIONS).nth(i)) {
                    dst.copy_from_slice(&values);
                }
                phi[i] = d.phi.unwrap_or(f32::NAN);
            }
            Ok((actions, q, phi))
        });
        let (actions, q, phi) = out.map_err(PyRuntimeError::new_err)?;
        let n = actions.len();
        let q =
            Array2::from_shape_vec((n, eddy_core::N_ACTIONS), q).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok((PyArray1::from_vec(py, actions), q.into_pyarray(py), PyArray1::from_vec(py, phi)))
    }

    /// The quantile fractions of the last IQN decision (None for other planners).
    fn taus<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray1<f32>>>> {
        let mut state = self.lock()?;
        Ok(state.cell.with_dependent_mut(|_, instance| match instance {
            Instance::Iqn(p) => Some(PyArray1::from_slice(py, p.taus())),
            Instance::Other(_) => None,
        }))
    }

    /// The whole state as bytes (`pickle`): the specification, the weights themselves (a
    /// `.eddy` file's bytes: the restored planner does not read the file again), the
    /// episode, the decisions since and the last observation.
    fn save<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let state = self.lock()?;
        let loaded = state.cell.borrow_owner();
        let weights = match (loaded.iqn_weights(), loaded.dqn_weights()) {
            (Some(w), _) => Some(weights_io::encode_verified(w, &mut Box::new(eddy_core::IqnWeights::zeroed()))),
            (None, Some(w)) => Some(weights_io::encode_verified(w, &mut Box::new(eddy_core::DqnWeights::zeroed()))),
            (None, None) => None,
        };
        let weights = weights.transpose().map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let saved = SavedPlanner {
            spec: loaded.spec.text.clone(),
            weights,
            episode: state.episode,
            decisions: state.decisions,
            last: state.last.map(|o| o.iter().map(|v| v.to_bits()).collect()),
        };
        saved_bytes(py, saved)
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let bytes = self.save(py)?;
        reduce(py, "_restore_planner", bytes.as_bytes())
    }

    fn __copy__(&self, py: Python<'_>) -> PyResult<Self> {
        let bytes = self.save(py)?;
        _restore_planner(bytes.as_bytes())
    }

    fn __deepcopy__(&self, py: Python<'_>, _memo: &Bound<'_, PyAny>) -> PyResult<Self> {
        self.__copy__(py)
    }
}

/// A [`PlannerCore`], saved.
#[derive(Serialize, Deserialize)]
struct SavedPlanner {
    spec: String,
    weights: Option<Vec<u8>>,
    episode: u64,
    decisions: u64,
    last: Option<Vec<u64>>,
}

/// A `PlannerCore` from `PlannerCore.save`'s bytes (pickle's constructor).
#[pyfunction]
fn _restore_planner(state: &[u8]) -> PyResult<PlannerCore> {
    let what = state_error("planner");
    let saved: SavedPlanner = read_saved(state, "planner")?;
    let spec: PlannerSpec = saved.spec.parse().map_err(|e: eddy_sim::planner_spec::SpecError| what(e.0))?;
    let (mut iqn, mut dqn) = (None, None);
    if let Some(bytes) = &saved.weights {
        match &spec.kind {
            PlannerKind::Iqn { .. } => {
                let mut w = Box::new(eddy_core::IqnWeights::zeroed());
                eddy_core::decode_into(bytes, w.as_mut()).map_err(|e| what(format!("its IQN weights: {e}")))?;
                iqn = Some(Arc::from(w));
            }
            PlannerKind::Dqn { .. } => {
                let mut w = Box::new(eddy_core::DqnWeights::zeroed());
                eddy_core::decode_into(bytes, w.as_mut()).map_err(|e| what(format!("its DQN weights: {e}")))?;
                dqn = Some(Arc::from(w));
            }
            PlannerKind::Apf | PlannerKind::Bug => {}
        }
    }
    let last = match saved.last {
        Some(bits) => {
            let values: Vec<f64> = bits.into_iter().map(f64::from_bits).collect();
            Some(<Obs>::try_from(values.as_slice()).map_err(|_| what("its last observation".into()))?)
        }
        None => None,
    };
    let loaded = LoadedPlanner::with_weights(spec, iqn, dqn);
    let mut state = PlannerState::new(loaded, saved.episode)?;
    state.replay(saved.decisions, last);
    Ok(PlannerCore { state: std::sync::Mutex::new(state) })
}

/// An `EnvCore` from `EnvCore.save`'s bytes (pickle's constructor).
#[pyfunction]
fn _restore_env(state: &[u8]) -> PyResult<EnvCore> {
    let (state, f64_obs) = restore_env(state, "environment")?;
    Ok(EnvCore { state, f64_obs })
}

/// A `VecEnvCore` from `VecEnvCore.save`'s bytes (pickle's constructor).
#[pyfunction]
fn _restore_vec_env(state: &[u8]) -> PyResult<VecEnvCore> {
    let what = state_error("vector environment");
    let saved: SavedVecEnv = read_saved(state, "vector environment")?;
    if saved.envs.is_empty() || saved.pending.len() != saved.envs.len() || saved.autoreset > 2 {
        return Err(what("its sub-environments do not match".into()));
    }
    let source = saved.source.source().map_err(&what)?;
    let envs = saved.envs.iter().map(|e| e.restore(source.clone())).collect::<Result<Vec<_>, _>>().map_err(&what)?;
    Ok(VecEnvCore {
        envs,
        f64_obs: saved.f64_obs,
        autoreset: saved.autoreset,
        pending: saved.pending,
        shared_steps: saved.shared_steps,
    })
}

/// Converts the authors' JSON state dict (`arch` "iqn" or "dqn") into a `.eddy` file.
#[pyfunction]
fn import_weights(json_path: &str, out_path: &str, arch: &str) -> PyResult<()> {
    let arch = match arch {
        "iqn" => eddy_core::Architecture::Iqn,
        "dqn" => eddy_core::Architecture::Dqn,
        other => return Err(PyValueError::new_err(format!("arch must be 'iqn' or 'dqn', got {other:?}"))),
    };
    let bytes = weights_io::import_json(Path::new(json_path), arch).map_err(weights_error)?;
    weights_io::write_atomic(Path::new(out_path), &bytes).map_err(weights_error)
}

#[pymodule]
fn _eddy(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<EnvCore>()?;
    m.add_class::<VecEnvCore>()?;
    m.add_class::<PlannerCore>()?;
    m.add_class::<multi::MultiEnvCore>()?;
    m.add_function(wrap_pyfunction!(import_weights, m)?)?;
    m.add_function(wrap_pyfunction!(_restore_env, m)?)?;
    m.add_function(wrap_pyfunction!(_restore_vec_env, m)?)?;
    m.add_function(wrap_pyfunction!(_restore_planner, m)?)?;
    m.add_function(wrap_pyfunction!(multi::_restore_multi_env, m)?)?;
    m.add("N_OBS", N_OBS)?;
    m.add("N_ACTIONS", eddy_sim::N_ACTIONS)?;
    m.add("N_OBS_MULTI", eddy_sim::multi::N_OBS_MULTI)?;
    m.add("MULTI_MAX_STEPS", multi::MULTI_MAX_STEPS)?;
    m.add("MAX_EPISODE_STEPS", MAX_EPISODE_STEPS)?;
    m.add("OUTCOMES", ["goal", "collision", "out_of_bounds", "timeout"])?;
    Ok(())
}
