//! The multi-vessel world (`eddy_sim::multi`, the authors' ICRA 2024 `MarineNavEnv2`) behind
//! the one episode loop ([`crate::episode::EnvState`]): [`Multi`] is a running episode,
//! [`MultiEnvCore`] the class the Python `eddy.MultiVesselEnv` (a PettingZoo `ParallelEnv`)
//! wraps.
//!
//! One step takes one action per vessel still in the episode, the world moves them in list
//! order, and then, as the authors' training and evaluation loops do, deactivates the
//! vessels that collided or reached their goal. A vessel is `terminated` by a collision, its
//! goal or (strict, with the boundary) leaving the map; `truncated` by the episode's limit
//! (`max_steps`, by default the trainer's 1001 steps, where the world marks every vessel
//! "too long episode"). The episode ends when every vessel has ended. The action log holds
//! one byte per vessel per step ([`NO_ACTION`] for a vessel that had ended), as the
//! trainer's checkpoints do.
//!
//! Generated scenarios: `eddy_sim::multi::generate_multi_episode(counts, base_seed,
//! episode)`, the trainer's generator and seeding (the authors' numpy stream per episode),
//! `base_seed` drawn from the Python side's `np_random` at `reset(seed=...)`.

use std::sync::Arc;

use eddy_sim::multi::{
    InitialVelocity, MultiCounts, MultiScenario, MultiScenarioEntry, MultiWorld, N_OBS_MULTI, VesselOutcome,
    generate_multi_episode, read_multi_scenarios, write_multi_scenarios,
};
use eddy_sim::{MAX_EPISODE_STEPS, Mode};
use numpy::PyArray1;
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyTuple};
use serde::{Deserialize, Serialize};

use crate::episode::{self, Episode, Source};
use crate::{mode_of, reduce, restore_env, save_env};

type MultiObs = [f64; N_OBS_MULTI];

/// Marks a vessel that took no action (it had ended) in the action log.
const NO_ACTION: u8 = u8::MAX;

/// The multi-vessel episode limit: the trainer's (the authors' `ep_length >= 1000` ends the
/// episode after its 1001st step, the one where the world marks every vessel "too long
/// episode").
pub(crate) const MULTI_MAX_STEPS: u32 = MAX_EPISODE_STEPS + 1;

/// A generated multi-vessel source: the counts of every episode (the authors'
/// `num_cooperative`, `num_cores`, `num_obs`, `min_start_goal_dis`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct MultiGenerator {
    vessels: usize,
    cores: usize,
    obstacles: usize,
    min_start_goal_dis: f64,
}

impl MultiGenerator {
    fn counts(&self) -> MultiCounts {
        MultiCounts::new(self.vessels, self.cores, self.obstacles, self.min_start_goal_dis)
    }
}

/// What applies to every multi-vessel episode.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct MultiSettings {
    #[serde(with = "episode::mode_name")]
    mode: Mode,
    /// Leaving the map ends a vessel (strict only).
    boundary: bool,
}

/// One vessel's result of a step (for the vessels that acted in it).
#[derive(Clone, Copy, Debug)]
pub(crate) struct VesselOut {
    obs: MultiObs,
    reward: f64,
    terminated: bool,
    truncated: bool,
    /// How the vessel ended (`Timeout` when truncated), if it did.
    outcome: Option<VesselOutcome>,
    /// The authors' `info["state"]` of the step.
    info_state: &'static str,
}

/// A running multi-vessel episode: the world and each vessel's tallies.
#[derive(Clone, Debug)]
pub(crate) struct Multi {
    world: MultiWorld,
    /// How each vessel ended (`None`: still in the episode).
    ended: Vec<Option<VesselOutcome>>,
    returns: Vec<f64>,
    /// Each vessel's last observation (its final one once it ended).
    last_obs: Vec<MultiObs>,
}

/// A multi-vessel episode's [`Episode::Check`].
#[derive(Serialize, Deserialize, PartialEq)]
pub(crate) struct MultiCheck {
    /// How each vessel ended (`VesselOutcome::name`), if it did.
    outcomes: Vec<Option<String>>,
    returns: Vec<u64>,
    last_obs: Vec<Vec<u64>>,
}

fn entries(scenarios: &[MultiScenario]) -> Vec<MultiScenarioEntry> {
    scenarios.iter().map(|s| MultiScenarioEntry { config_index: None, episode: None, scenario: s.clone() }).collect()
}

impl Episode for Multi {
    type Scenario = MultiScenario;
    type Generator = MultiGenerator;
    type Settings = MultiSettings;
    /// One entry per vessel of the episode: an action for each vessel still in it, `None`
    /// for each that has ended.
    type Actions = Vec<Option<usize>>;
    /// One entry per vessel: `None` for those that had ended before the step.
    type Out = Vec<Option<VesselOut>>;
    type Check = MultiCheck;
    const LIST_OPTIONS: &'static str = "scenarios=";

    fn generate(g: &MultiGenerator, seed: u64, episode: u64, _steps: u64, _shared: Option<u64>) -> MultiScenario {
        generate_multi_episode(&g.counts(), seed, episode)
    }

    fn prepare(_settings: &MultiSettings, scenario: MultiScenario) -> MultiScenario {
        scenario
    }

    fn start(scenario: &MultiScenario, settings: &MultiSettings) -> Result<Multi, String> {
        let world = MultiWorld::from_scenario(scenario, settings.mode).map_err(|e| e.to_string())?;
        let mut world = world.with_boundary(settings.boundary).map_err(|e| e.to_string())?;
        let last_obs = world.reset();
        let n = world.len();
        Ok(Multi { world, ended: vec![None; n], returns: vec![0.0; n], last_obs })
    }

    fn step(
        &mut self,
        actions: &Vec<Option<usize>>,
        _settings: &MultiSettings,
        steps: u32,
        max_steps: u32,
        log: &mut Vec<u8>,
    ) -> Result<(Vec<Option<VesselOut>>, bool), String> {
        let n = self.world.len();
        if actions.len() != n {
            return Err(format!("{} actions for the episode's {n} vessels", actions.len()));
        }
        let mut taken = Vec::with_capacity(n);
        for (i, (action, ended)) in actions.iter().zip(&self.ended).enumerate() {
            taken.push(match (action, ended) {
                (Some(a), None) => Some(eddy_sim::action::action(*a).map_err(|e| format!("vessel {i}: {e}"))?),
                (None, None) => return Err(format!("vessel {i} is in the episode and was given no action")),
                (Some(_), Some(_)) => return Err(format!("vessel {i} has ended: it takes no action")),
                (None, Some(_)) => None,
            });
        }
        let results = self.world.step(&taken).map_err(|e| e.to_string())?;
        log.extend(actions.iter().map(|a| a.map_or(NO_ACTION, |a| a as u8)));
        let mut out = Vec::with_capacity(n);
        for (i, r) in results.iter().enumerate() {
            let (Some(obs), None) = (r.observation, self.ended[i]) else {
                out.push(None);
                continue;
            };
            let terminated =
                matches!(r.outcome, Some(VesselOutcome::Goal | VesselOutcome::Collision | VesselOutcome::OutOfBounds));
            let truncated = !terminated && (r.outcome == Some(VesselOutcome::Timeout) || steps >= max_steps);
            let outcome = if truncated { Some(VesselOutcome::Timeout) } else { r.outcome };
            self.returns[i] += r.reward;
            self.last_obs[i] = obs;
            self.ended[i] = outcome;
            let info_state = r.outcome.map_or("normal", VesselOutcome::info_state);
            out.push(Some(VesselOut { obs, reward: r.reward, terminated, truncated, outcome, info_state }));
        }
        // The authors' loops: deactivate after the step every vessel that collided or reached
        // its goal (each of them has ended with it above).
        self.world.deactivate_finished();
        let done = self.ended.iter().all(Option::is_some);
        Ok((out, done))
    }

    fn replay(&self, log: &[u8]) -> Result<Vec<Vec<Option<usize>>>, String> {
        let n = self.world.len();
        if !log.len().is_multiple_of(n) {
            return Err(format!("{} logged actions are not whole steps of {n} vessels", log.len()));
        }
        Ok(log
            .chunks(n)
            .map(|step| step.iter().map(|&a| (a != NO_ACTION).then_some(usize::from(a))).collect())
            .collect())
    }

    fn check(run: Option<&Multi>) -> MultiCheck {
        let Some(run) = run else { return MultiCheck { outcomes: vec![], returns: vec![], last_obs: vec![] } };
        MultiCheck {
            outcomes: run.ended.iter().map(|o| o.map(|o| o.name().to_owned())).collect(),
            returns: run.returns.iter().map(|r| r.to_bits()).collect(),
            last_obs: run.last_obs.iter().map(|o| o.iter().map(|v| v.to_bits()).collect()).collect(),
        }
    }

    fn scenarios_text(scenarios: &[MultiScenario]) -> Result<String, String> {
        serde_json::to_string(&write_multi_scenarios(&entries(scenarios))).map_err(|e| e.to_string())
    }

    fn scenarios_of(text: &str) -> Result<Vec<MultiScenario>, String> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let list = read_multi_scenarios(&value).map_err(|e| e.to_string())?;
        Ok(list.into_iter().map(|e| e.scenario).collect())
    }
}

type MultiState = episode::EnvState<Multi>;

/// The multi-vessel view of the loop's state.
impl MultiState {
    /// The most vessels an episode of this environment can have (its `possible_agents`).
    fn max_vessels(&self) -> usize {
        match &self.source {
            Source::Generated(g) => g.vessels,
            Source::List(list) => list.iter().map(|s| s.vessels.len()).max().unwrap_or(0),
        }
    }

    /// The largest |value| of each of the 39 observation components over every episode this
    /// environment can run (at most [`MULTI_MAX_STEPS`] steps; its `observation_space`): a
    /// velocity over ground (own or another vessel's) at most the top speed (or a larger
    /// initial speed or given initial velocity) plus every core's edge speed; the goal at
    /// most its distance at the start plus that speed times the longest episode (no
    /// boundary); an obstacle's or vessel's position within the perception range plus its
    /// radius (`r`, `detect_r`), an obstacle's radius its largest.
    fn obs_bounds(&self) -> [f64; N_OBS_MULTI] {
        let env = eddy_sim::multi::MultiEnv::default();
        let proto = eddy_sim::multi::VesselConfig::default();
        // (v_max, start-goal distance, seconds per action, range, largest obstacle radius, detect_r)
        let cases: Vec<[f64; 6]> = match &self.source {
            Source::Generated(g) => {
                let corner = [env.width - 4.0, env.height - 4.0]; // starts and goals in [2, w - 2]
                vec![[
                    proto.max_speed + g.cores as f64 * env.v_range[1],
                    corner[0].hypot(corner[1]),
                    proto.dt * f64::from(proto.n_substeps),
                    proto.perception_range,
                    env.obs_r_range[1],
                    proto.detect_r,
                ]]
            }
            Source::List(list) => list
                .iter()
                .map(|sc| {
                    let e = &sc.env;
                    let edge: f64 =
                        e.cores.iter().map(|c| c.gamma.abs() / (2.0 * std::f64::consts::PI * e.core_radius)).sum();
                    let given = match &sc.initial_velocity {
                        InitialVelocity::Given(v) => v.iter().map(|[x, y]| x.hypot(*y)).fold(0.0, f64::max),
                        _ => 0.0,
                    };
                    let max = |f: &dyn Fn(&eddy_sim::multi::VesselConfig) -> f64| {
                        sc.vessels.iter().map(f).fold(0.0, f64::max)
                    };
                    let speed = max(&|v| v.max_speed.max(v.init_speed));
                    [
                        (speed + edge).max(given),
                        max(&|v| (v.goal[0] - v.start[0]).hypot(v.goal[1] - v.start[1])),
                        max(&|v| v.dt * f64::from(v.n_substeps)),
                        max(&|v| v.perception_range),
                        e.obstacles.iter().map(|o| o.r).fold(0.0, f64::max),
                        max(&|v| v.detect_r),
                    ]
                })
                .collect(),
        };
        let mut high = [0.0f64; N_OBS_MULTI];
        for [v_max, start_goal, action_s, range, obs_r, detect_r] in cases {
            let goal = start_goal + v_max * action_s * f64::from(MULTI_MAX_STEPS);
            for (i, h) in high.iter_mut().enumerate() {
                let v = match i {
                    0 | 1 => goal,
                    2 | 3 => v_max,
                    4..19 => range + obs_r,
                    _ if (i - 19) % 4 < 2 => range + detect_r,
                    _ => v_max,
                };
                *h = h.max(v);
            }
        }
        high
    }
}

fn multi_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The multi-vessel environment (the Python class `eddy.MultiVesselEnv` wraps it).
#[pyclass(module = "eddy._eddy")]
#[derive(Clone)]
pub(crate) struct MultiEnvCore {
    state: MultiState,
    f64_obs: bool,
}

type Obs<'py> = Option<Bound<'py, PyAny>>;
type MultiStepOut<'py> =
    (Vec<Obs<'py>>, Vec<Option<f64>>, Vec<bool>, Vec<bool>, Vec<Option<&'static str>>, Vec<Option<&'static str>>);

impl MultiEnvCore {
    fn obs<'py>(&self, py: Python<'py>, obs: &MultiObs) -> Bound<'py, PyAny> {
        if self.f64_obs {
            PyArray1::from_slice(py, obs).into_any()
        } else {
            // The networks' view (`torch.tensor(obs).float()`): each value rounded to f32.
            PyArray1::from_slice(py, &eddy_core::multi::MultiObservation::from_f64(obs).values).into_any()
        }
    }

    fn run(&self) -> PyResult<&Multi> {
        self.state.run.as_ref().ok_or_else(|| PyRuntimeError::new_err("call reset() first"))
    }
}

fn check_max_steps(max_steps: u32) -> PyResult<()> {
    if !(1..=MULTI_MAX_STEPS).contains(&max_steps) {
        return Err(PyValueError::new_err(format!("max_cycles must be in 1..={MULTI_MAX_STEPS}, got {max_steps}")));
    }
    Ok(())
}

#[pymethods]
impl MultiEnvCore {
    /// A generated source (`vessels`, `cores`, `obstacles`, `min_start_goal_dis`) unless a
    /// scenario file (`scenarios_path`) or its text (`scenarios_json`) is given (the layout of
    /// `eval_scenarios_multi.json`), of which `episodes` are kept if given.
    #[new]
    #[pyo3(signature = (*, vessels, cores, obstacles, min_start_goal_dis, scenarios_path, scenarios_json, episodes,
                        mode, boundary, max_steps, f64_obs))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        vessels: usize,
        cores: usize,
        obstacles: usize,
        min_start_goal_dis: f64,
        scenarios_path: Option<&str>,
        scenarios_json: Option<&str>,
        episodes: Option<usize>,
        mode: &str,
        boundary: bool,
        max_steps: u32,
        f64_obs: bool,
    ) -> PyResult<Self> {
        check_max_steps(max_steps)?;
        let mode = mode_of(mode)?;
        if boundary && mode == Mode::Compat {
            return Err(PyValueError::new_err(eddy_sim::multi::BoundaryNeedsStrict.to_string()));
        }
        let text = match (scenarios_path, scenarios_json) {
            (Some(_), Some(_)) => return Err(PyValueError::new_err("give a scenario file or its text, not both")),
            (Some(path), None) => Some(std::fs::read_to_string(path).map_err(|e| {
                if e.kind() == std::io::ErrorKind::NotFound {
                    PyFileNotFoundError::new_err(format!("{path}: {e}"))
                } else {
                    PyValueError::new_err(format!("{path}: {e}"))
                }
            })?),
            (None, Some(text)) => Some(text.to_owned()),
            (None, None) => None,
        };
        let source = match text {
            Some(text) => {
                let what = scenarios_path.unwrap_or("(scenarios given from Python)");
                let mut list = Multi::scenarios_of(&text).map_err(|e| multi_error(format!("{what}: {e}")))?;
                if let Some(n) = episodes {
                    list.truncate(n.max(1));
                }
                if list.is_empty() {
                    return Err(PyValueError::new_err(format!("{what}: the scenario list is empty")));
                }
                Source::List(Arc::new(list))
            }
            None => {
                if vessels == 0 {
                    return Err(PyValueError::new_err("vessels must be at least 1"));
                }
                if !(min_start_goal_dis.is_finite() && min_start_goal_dis >= 0.0) {
                    return Err(PyValueError::new_err(format!(
                        "min_start_goal_dis must be a finite distance >= 0, got {min_start_goal_dis}"
                    )));
                }
                Source::Generated(MultiGenerator { vessels, cores, obstacles, min_start_goal_dis })
            }
        };
        let state = episode::EnvState::new(source, MultiSettings { mode, boundary }, max_steps);
        Ok(MultiEnvCore { state, f64_obs })
    }

    /// Starts the episode stream again from `base_seed` (episode 0, the list's first scenario).
    fn seed(&mut self, base_seed: u64) {
        self.state.seed(base_seed);
    }

    /// The next episode (or scenario `index` of a list): every vessel's first observation.
    #[pyo3(signature = (index=None))]
    fn reset<'py>(&mut self, py: Python<'py>, index: Option<usize>) -> PyResult<Vec<Bound<'py, PyAny>>> {
        let run = self.state.reset(index, None).map_err(multi_error)?;
        let first = run.last_obs.clone();
        Ok(first.iter().map(|o| self.obs(py, o)).collect())
    }

    /// One step: `actions[i]` for each vessel still in the episode, None for each that has
    /// ended. Returns, per vessel (None or False for those that had ended): observation,
    /// reward, terminated, truncated, outcome ("goal", "collision", "out_of_bounds",
    /// "timeout" or None), the authors' info state.
    fn step<'py>(&mut self, py: Python<'py>, actions: Vec<Option<i64>>) -> PyResult<MultiStepOut<'py>> {
        let mut checked = Vec::with_capacity(actions.len());
        for (i, a) in actions.iter().enumerate() {
            checked.push(match a {
                Some(a) if !(0..eddy_sim::N_ACTIONS as i64).contains(a) => {
                    return Err(PyValueError::new_err(format!("action {a} of vessel {i} is not one of 0..8")));
                }
                Some(a) => Some(*a as usize),
                None => None,
            });
        }
        let out = self.state.step(&checked).map_err(PyRuntimeError::new_err)?;
        let mut result: MultiStepOut<'py> = Default::default();
        for v in &out {
            result.0.push(v.as_ref().map(|v| self.obs(py, &v.obs)));
            result.1.push(v.map(|v| v.reward));
            result.2.push(v.is_some_and(|v| v.terminated));
            result.3.push(v.is_some_and(|v| v.truncated));
            result.4.push(v.and_then(|v| v.outcome).map(VesselOutcome::name));
            result.5.push(v.map(|v| v.info_state));
        }
        Ok(result)
    }

    /// Vessels of the running episode.
    #[getter]
    fn num_vessels(&self) -> PyResult<usize> {
        Ok(self.run()?.world.len())
    }
    /// The most vessels an episode can have.
    #[getter]
    fn max_vessels(&self) -> usize {
        self.state.max_vessels()
    }
    /// Which vessels are still in the episode.
    fn active(&self) -> PyResult<Vec<bool>> {
        Ok(self.run()?.ended.iter().map(Option::is_none).collect())
    }
    /// Each vessel's undiscounted return so far.
    fn returns(&self) -> PyResult<Vec<f64>> {
        Ok(self.run()?.returns.clone())
    }
    /// Each vessel's (x, y, heading, speed, vx, vy), world frame.
    fn vessels(&self) -> PyResult<Vec<[f64; 6]>> {
        let world = &self.run()?.world;
        Ok((0..world.len())
            .filter_map(|i| world.vessel(i))
            .map(|v| {
                let ([x, y], [vx, vy]) = (v.position(), v.velocity());
                [x, y, v.heading(), v.speed(), vx, vy]
            })
            .collect())
    }
    /// Steps taken in this episode.
    #[getter]
    fn steps(&self) -> u32 {
        self.state.steps
    }
    /// Steps since the environment was made.
    #[getter]
    fn total_steps(&self) -> u64 {
        self.state.total_env_steps
    }
    /// The episode's step limit (every vessel still in it is truncated there).
    #[getter]
    fn max_steps(&self) -> u32 {
        self.state.max_steps
    }
    #[setter]
    fn set_max_steps(&mut self, max_steps: u32) -> PyResult<()> {
        check_max_steps(max_steps)?;
        self.state.max_steps = max_steps;
        Ok(())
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
    /// The largest |value| of each observation component (`obs_bounds` of the state).
    fn obs_bounds(&self) -> Vec<f64> {
        self.state.obs_bounds().to_vec()
    }

    /// The whole state as bytes (`pickle`): settings, counters, and the running episode as
    /// its scenario and actions, replayed bit for bit by `_restore_multi_env`.
    fn save<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        save_env(py, &self.state, self.f64_obs)
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let bytes = self.save(py)?;
        reduce(py, "_restore_multi_env", bytes.as_bytes())
    }

    /// An independent copy (its own world and counters).
    fn __copy__(&self) -> Self {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }
}

/// A `MultiEnvCore` from `MultiEnvCore.save`'s bytes (pickle's constructor).
#[pyfunction]
pub(crate) fn _restore_multi_env(state: &[u8]) -> PyResult<MultiEnvCore> {
    let (state, f64_obs) = restore_env(state, "multi-vessel environment")?;
    Ok(MultiEnvCore { state, f64_obs })
}
