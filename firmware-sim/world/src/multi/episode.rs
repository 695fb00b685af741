//! The authors' multi-vessel evaluation (`run_experiments.evaluation`, ICRA 2024
//! repository), one episode at a time, and the planners it runs: the single vessel's
//! specifications (`iqn:W[,phi=..][,taus=..]`, `dqn:W`, `apf`) with multi-vessel weights
//! (the file's architecture id tells them apart), and `rvo`.
//!
//! Per step, as their loop: every active vessel decides on its last observation (one
//! planner for all vessels, in list order: the authors share one policy), the world steps,
//! then every vessel active before the step adds `0.99^t r` to its discounted reward, 0.5 s to
//! its time and `|a| / 0.4 + |w| / (pi / 6)` to its energy, and is deactivated on a
//! collision or at its goal. The episode ends when every vessel is deactivated or after
//! [`MULTI_MAX_ACTIONS`] actions.

use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use eddy_core::multi::quant::{MultiQuantIqnPlanner, MultiQuantIqnWeights};
use eddy_core::multi::{
    MultiApfPlanner, MultiDqnPlanner, MultiDqnWeights, MultiIqnPlanner, MultiIqnWeights, MultiObservation,
    MultiRvoPlanner,
};
use eddy_core::{Action, ConfigError, Planner};

use super::{MultiWorld, VesselOutcome};
use crate::planner_spec::{PlannerKind, PlannerSpec, SpecError, TauSpec, tau_source};
use crate::weights_io::{self, WeightsError};

/// The authors' evaluation stops after this many actions (`length >= 360` ends the loop
/// after the 361st).
pub const MULTI_MAX_ACTIONS: u32 = 361;
/// The discount of the evaluation's discounted reward (`agent.GAMMA`).
pub const GAMMA: f64 = 0.99;

/// A planner for many vessels, as a user writes it.
#[derive(Clone, Debug, PartialEq)]
pub enum MultiPlannerKind {
    /// A single-vessel specification (IQN, DQN with multi-vessel weights, or APF).
    Spec(PlannerSpec),
    /// The authors' RVO baseline.
    Rvo,
}

/// Parses a multi-vessel planner: `rvo`, or a single-vessel specification that has a
/// multi-vessel version (`ba` does not; `,quant` is the multi-vessel int16 path).
pub fn parse_multi_planner(text: &str) -> Result<MultiPlannerKind, SpecError> {
    if text == "rvo" {
        return Ok(MultiPlannerKind::Rvo);
    }
    let spec: PlannerSpec = text.parse()?;
    match &spec.kind {
        PlannerKind::Bug => Err(SpecError(format!("planner `{text}`: the Bug algorithm has no multi-vessel version"))),
        _ => Ok(MultiPlannerKind::Spec(spec)),
    }
}

/// A multi-vessel planner with its weights loaded, shareable across threads.
#[derive(Clone, Debug)]
pub struct MultiLoadedPlanner {
    /// What the user wrote.
    pub text: String,
    kind: MultiPlannerKind,
    iqn: Option<Arc<MultiIqnWeights>>,
    /// The int16 network quantised from `iqn` (`,quant`).
    quant: Option<Arc<MultiQuantIqnWeights>>,
    dqn: Option<Arc<MultiDqnWeights>>,
}

/// A planner that cannot be loaded.
#[derive(Debug)]
pub enum MultiPlannerError {
    /// The specification does not parse or has no multi-vessel version.
    Spec(SpecError),
    /// The weights cannot be read (a single-vessel file is refused with its architecture).
    Weights(WeightsError),
}

impl fmt::Display for MultiPlannerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MultiPlannerError::Spec(e) => e.fmt(f),
            MultiPlannerError::Weights(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for MultiPlannerError {}

impl MultiLoadedPlanner {
    /// Parses `text` and loads its weights.
    pub fn load(text: &str) -> Result<MultiLoadedPlanner, MultiPlannerError> {
        let kind = parse_multi_planner(text).map_err(MultiPlannerError::Spec)?;
        let (iqn, dqn) = match &kind {
            MultiPlannerKind::Spec(PlannerSpec { kind: PlannerKind::Iqn { weights: w, .. }, .. }) => {
                (Some(Arc::from(weights_io::load_multi_iqn(w).map_err(MultiPlannerError::Weights)?)), None)
            }
            MultiPlannerKind::Spec(PlannerSpec { kind: PlannerKind::Dqn { weights: w }, .. }) => {
                (None, Some(Arc::from(weights_io::load_multi_dqn(w).map_err(MultiPlannerError::Weights)?)))
            }
            _ => (None, None),
        };
        let quant = match (&kind, &iqn) {
            (MultiPlannerKind::Spec(PlannerSpec { kind: PlannerKind::Iqn { quant: true, .. }, .. }), Some(w)) => {
                let mut q = Box::new(MultiQuantIqnWeights::zeroed());
                q.quantize_from(w);
                Some(Arc::from(q))
            }
            _ => None,
        };
        Ok(MultiLoadedPlanner { text: text.to_owned(), kind, iqn, quant, dqn })
    }

    /// An IQN planner over weights already in memory (tests, the trainer).
    pub fn from_iqn(text: &str, weights: Arc<MultiIqnWeights>, risk: eddy_core::Risk, taus: TauSpec) -> Self {
        let spec = PlannerSpec {
            text: text.to_owned(),
            kind: PlannerKind::Iqn { weights: PathBuf::new(), risk, taus, quant: false },
        };
        MultiLoadedPlanner {
            text: text.to_owned(),
            kind: MultiPlannerKind::Spec(spec),
            iqn: Some(weights),
            quant: None,
            dqn: None,
        }
    }

    /// A DQN planner over weights already in memory (the trainer).
    pub fn from_dqn(text: &str, weights: Arc<MultiDqnWeights>) -> Self {
        let spec = PlannerSpec { text: text.to_owned(), kind: PlannerKind::Dqn { weights: PathBuf::new() } };
        MultiLoadedPlanner {
            text: text.to_owned(),
            kind: MultiPlannerKind::Spec(spec),
            iqn: None,
            quant: None,
            dqn: Some(weights),
        }
    }

    /// A fresh planner for episode `episode` (only random fractions depend on it).
    pub fn instantiate(&self, episode: u64) -> Result<Box<dyn Planner<MultiObservation> + Send + '_>, ConfigError> {
        Ok(match (&self.kind, &self.iqn, &self.dqn) {
            (MultiPlannerKind::Rvo, _, _) => Box::new(MultiRvoPlanner::new()),
            (MultiPlannerKind::Spec(spec), iqn, dqn) => match (&spec.kind, iqn, dqn) {
                (PlannerKind::Iqn { risk, taus, quant: true, .. }, Some(w), _) => match &self.quant {
                    Some(q) => Box::new(MultiQuantIqnPlanner::new(q.net(w), *risk, tau_source(*taus, episode))?),
                    None => return Err(ConfigError::PhiOutOfRange),
                },
                (PlannerKind::Iqn { risk, taus, .. }, Some(w), _) => {
                    Box::new(MultiIqnPlanner::new(w, *risk, tau_source(*taus, episode))?)
                }
                (PlannerKind::Dqn { .. }, _, Some(w)) => Box::new(MultiDqnPlanner::new(w)),
                (PlannerKind::Apf, _, _) => Box::new(MultiApfPlanner::new()),
                // Weights missing (never after `load`) or a kind `parse_multi_planner` refuses.
                _ => return Err(ConfigError::PhiOutOfRange),
            },
        })
    }
}

/// One vessel's episode.
#[derive(Clone, Debug, PartialEq)]
pub struct VesselResult {
    /// How it ended: goal, collision, out of bounds (strict) or timeout (neither after the
    /// last action). A vessel flagged with both collision and goal counts as at its goal,
    /// as the authors' success test counts it.
    pub outcome: VesselOutcome,
    /// Actions taken.
    pub steps: u32,
    /// Every action index, in order.
    pub actions: Vec<u8>,
    /// 0.5 s per action.
    pub time: f64,
    /// `sum |a| / max a + |w| / max w`.
    pub energy: f64,
    /// `sum 0.99^t r_t` over its actions, t the episode's step.
    pub discounted_reward: f64,
}

/// One multi-vessel episode.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiEpisode {
    /// Per vessel, in list order.
    pub vessels: Vec<VesselResult>,
    /// Every vessel reached its goal.
    pub success: bool,
    /// Env steps taken.
    pub steps: u32,
    /// Wall time of every decision, nanoseconds.
    pub decision_ns: Vec<u64>,
    /// Each vessel's positions: the start, then after each of its actions.
    pub trajectories: Vec<Vec<[f64; 2]>>,
}

/// Runs one episode from the world's current (reset) state with `planner` deciding for
/// every active vessel, at most `max_actions` env steps ([`MULTI_MAX_ACTIONS`] in the
/// authors' protocol).
pub fn run_multi_episode(
    world: &mut MultiWorld,
    planner: &mut dyn Planner<MultiObservation>,
    max_actions: u32,
) -> MultiEpisode {
    let n = world.len();
    let mut observations: Vec<Option<[f64; super::N_OBS_MULTI]>> = world.reset().into_iter().map(Some).collect();
    // The authors' loop deactivates after each step only; flags set by the first perception
    // are acted upon then too.
    let mut results: Vec<VesselResult> = (0..n)
        .map(|_| VesselResult {
            outcome: VesselOutcome::Timeout,
            steps: 0,
            actions: Vec::new(),
            time: 0.0,
            energy: 0.0,
            discounted_reward: 0.0,
        })
        .collect();
    let mut decision_ns = Vec::new();
    let mut trajectories: Vec<Vec<[f64; 2]>> =
        (0..n).map(|i| world.vessel(i).map(|v| vec![v.position()]).unwrap_or_default()).collect();
    let mut length: u32 = 0;
    let mut actions: Vec<Option<Action>> = vec![None; n];
    loop {
        for (i, slot) in actions.iter_mut().enumerate() {
            *slot = match (world.vessel(i).is_some_and(|v| !v.deactivated()), observations.get(i).copied().flatten()) {
                (true, Some(obs)) => {
                    let t0 = Instant::now();
                    let decision = planner.decide(&MultiObservation::from_f64(&obs));
                    decision_ns.push(u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX));
                    Some(decision.action)
                }
                _ => None,
            };
        }
        let active: Vec<bool> = (0..n).map(|i| world.vessel(i).is_some_and(|v| !v.deactivated())).collect();
        let Ok(steps) = world.step(&actions) else { break };
        let discount = GAMMA.powf(f64::from(length));
        for (i, (step, was_active)) in steps.iter().zip(&active).enumerate() {
            if let Some(slot) = observations.get_mut(i) {
                *slot = step.observation;
            }
            let (Some(r), Some(action), true) = (results.get_mut(i), actions.get(i).copied().flatten(), *was_active)
            else {
                continue;
            };
            r.discounted_reward += discount * step.reward;
            r.steps += 1;
            if let (Some(t), Some(v)) = (trajectories.get_mut(i), world.vessel(i)) {
                t.push(v.position());
            }
            r.actions.push(action.index() as u8);
            if let Some(v) = world.vessel(i) {
                let cfg = v.config();
                r.time += cfg.dt * f64::from(cfg.n_substeps);
                let a_max = cfg.a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let w_max = cfg.w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let (a, w) = (
                    cfg.a.get(action.a_index()).copied().unwrap_or(0.0),
                    cfg.w.get(action.w_index()).copied().unwrap_or(0.0),
                );
                r.energy += (a / a_max).abs() + (w / w_max).abs();
            }
        }
        world.deactivate_finished();
        let end = length >= max_actions.saturating_sub(1) || world.all_deactivated();
        length += 1;
        if end {
            break;
        }
    }
    for (i, r) in results.iter_mut().enumerate() {
        if let Some(v) = world.vessel(i) {
            r.outcome = if v.reach_goal() {
                VesselOutcome::Goal
            } else if v.collision() {
                VesselOutcome::Collision
            } else if v.out_of_bounds() {
                VesselOutcome::OutOfBounds
            } else {
                VesselOutcome::Timeout
            };
        }
    }
    MultiEpisode { vessels: results, success: world.all_reached_goal(), steps: length, decision_ns, trajectories }
}

/// One planner's episode of a scenario file.
#[derive(Clone, Debug)]
pub struct MultiRun {
    /// The planner's index in the list evaluated.
    pub planner: usize,
    /// The scenario's index in its file.
    pub scenario: usize,
    /// What happened.
    pub episode: MultiEpisode,
}

struct MultiWorker<'a> {
    planners: &'a [MultiLoadedPlanner],
    scenarios: &'a [super::MultiScenarioEntry],
    mode: crate::world::Mode,
    max_actions: u32,
}

impl crate::pool::Worker for MultiWorker<'_> {
    type Output = MultiRun;
    type Report = ();
    type Error = String;

    fn run(&mut self, job: usize) -> Result<MultiRun, String> {
        let per = self.scenarios.len().max(1);
        let (planner, scenario) = (job / per, job % per);
        let (Some(loaded), Some(entry)) = (self.planners.get(planner), self.scenarios.get(scenario)) else {
            return Err(format!("job {job} out of range"));
        };
        let mut world =
            MultiWorld::from_scenario(&entry.scenario, self.mode).map_err(|e| format!("scenario {scenario}: {e}"))?;
        let mut p = loaded.instantiate(scenario as u64).map_err(|e| format!("planner {}: {e}", loaded.text))?;
        Ok(MultiRun { planner, scenario, episode: run_multi_episode(&mut world, p.as_mut(), self.max_actions) })
    }

    fn finish(self) -> Result<(), String> {
        Ok(())
    }
}

/// Every planner on every scenario (planner-major job order, results in that order) on
/// `threads` workers of the episode pool; `progress` gets the number of episodes done.
/// Results do not depend on `threads` (random fractions come from the scenario's index).
pub fn evaluate_multi(
    planners: &[MultiLoadedPlanner],
    scenarios: &[super::MultiScenarioEntry],
    mode: crate::world::Mode,
    threads: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<MultiRun>, String> {
    let jobs = planners.len() * scenarios.len();
    let make = || Ok(MultiWorker { planners, scenarios, mode, max_actions: MULTI_MAX_ACTIONS });
    Ok(crate::pool::run(jobs, threads, make, progress)?.outputs)
}

/// One row of the authors' per-schedule summary.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiSummary {
    /// Episodes.
    pub episodes: usize,
    /// Episodes where every vessel reached its goal.
    pub success_rate: f64,
    /// Vessels at their goal / all vessels.
    pub goal_rate: f64,
    /// Vessels that collided.
    pub collision_rate: f64,
    /// Vessels with neither (361 actions).
    pub timeout_rate: f64,
    /// Mean time of the vessels at their goal, seconds.
    pub avg_time: f64,
    /// Mean energy of the vessels at their goal.
    pub avg_energy: f64,
    /// Mean discounted reward over all vessels.
    pub avg_discounted_reward: f64,
    /// Mean env steps per episode.
    pub mean_steps: f64,
    /// Mean and largest decision time, milliseconds (wall clock).
    pub decision_ms: (f64, f64),
}

/// The summary of some episodes (the authors' definitions, as `eval_results_multi.json`'s).
pub fn summarize(episodes: &[&MultiEpisode]) -> MultiSummary {
    let vessels: Vec<&VesselResult> = episodes.iter().flat_map(|e| &e.vessels).collect();
    let n = vessels.len().max(1) as f64;
    let count = |o: VesselOutcome| vessels.iter().filter(|v| v.outcome == o).count() as f64;
    let at_goal: Vec<&&VesselResult> = vessels.iter().filter(|v| v.outcome == VesselOutcome::Goal).collect();
    let mean = |xs: &mut dyn Iterator<Item = f64>, k: usize| if k == 0 { f64::NAN } else { xs.sum::<f64>() / k as f64 };
    let ns: Vec<u64> = episodes.iter().flat_map(|e| e.decision_ns.iter().copied()).collect();
    MultiSummary {
        episodes: episodes.len(),
        success_rate: episodes.iter().filter(|e| e.success).count() as f64 / episodes.len().max(1) as f64,
        goal_rate: count(VesselOutcome::Goal) / n,
        collision_rate: count(VesselOutcome::Collision) / n,
        timeout_rate: (count(VesselOutcome::Timeout) + count(VesselOutcome::OutOfBounds)) / n,
        avg_time: mean(&mut at_goal.iter().map(|v| v.time), at_goal.len()),
        avg_energy: mean(&mut at_goal.iter().map(|v| v.energy), at_goal.len()),
        avg_discounted_reward: mean(&mut vessels.iter().map(|v| v.discounted_reward), vessels.len()),
        mean_steps: mean(&mut episodes.iter().map(|e| f64::from(e.steps)), episodes.len()),
        decision_ms: (
            mean(&mut ns.iter().map(|&t| t as f64 / 1e6), ns.len()),
            ns.iter().copied().max().map_or(f64::NAN, |t| t as f64 / 1e6),
        ),
    }
}
