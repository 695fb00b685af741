//! The adapter between the trainer and eddy-sim: every use of the simulator's API is in this
//! file, so that a rename in eddy-sim is a one-file change.
//!
//! The trainer runs the evaluator's tick: evaluation episodes are
//! `eddy_sim::harness::run_episode` itself (the planner sees `eddy_core::Observation::from_f64`
//! of the world's observation, its action goes to `World::step`), and a training step is the
//! same `World::step` and the same conversion, with the exploring policy deciding between
//! ticks.
//!
//! Training episodes are drawn with eddy-sim's `generate_episode(params, seed, episode)`,
//! which derives each scenario from `(seed, episode index)` alone; a checkpoint therefore
//! only stores the episode index, the step count at its reset (which fixed its curriculum
//! stage) and the actions taken so far, and [`TrainEnv::restore`] replays them to the exact
//! mid-episode state (eddy-sim's `World` cannot be serialised or set mid-episode).

use std::path::Path;

use anyhow::{Context, Result, bail};
use eddy_core::Planner;
use eddy_sim::harness::LoopConfig;
use eddy_sim::scenario_file::load_eval_config;
use eddy_sim::{Action, GenerationParams, Mode, Outcome, Scenario, StartGoal, World};
use serde::{Deserialize, Serialize};

/// Observation as the networks see it (the f64 observation rounded to f32, as
/// `torch.from_numpy(o).float()`), in eddy-core's flat order.
pub type Obs = [f32; eddy_core::N_OBS];

/// Which worlds training episodes are drawn from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Curriculum {
    /// The paper's Table I by total step count (4/6/30 m, 6/8/35 m, 8/10/40 m).
    Paper,
    /// A small fixed world for tests: 1 core, 2 obstacles, start and goal more than 20 m apart.
    Tiny,
    /// Many vessels (issue 30): the authors' multi-vessel curriculum
    /// ([`crate::multi_env::MULTI_SCHEDULE`]: 3 -> 7 vessels, 4 -> 8 cores, 0 -> 10 obstacles).
    #[value(name = "multi-paper")]
    #[serde(rename = "multi-paper")]
    MultiPaper,
    /// Many vessels, a small fixed world for tests ([`crate::multi_env::MULTI_TINY`]).
    #[value(name = "multi-tiny")]
    #[serde(rename = "multi-tiny")]
    MultiTiny,
}

/// The largest out-of-bounds penalty magnitude a run may set (a reward scale far beyond the
/// task's: the goal gives +100, a collision -50).
pub const MAX_BOUNDARY_PENALTY: f64 = 1e4;

/// The tiny curriculum's world: cores, obstacles, start-goal distance.
pub const TINY_WORLD: (usize, usize, f64) = (1, 2, 20.0);

impl Curriculum {
    /// Whether its worlds hold many vessels.
    pub fn is_multi(self) -> bool {
        matches!(self, Curriculum::MultiPaper | Curriculum::MultiTiny)
    }

    /// Generation parameters for a single-vessel episode reset after `total_steps` training
    /// steps (a multi-vessel curriculum's are [`crate::multi_env::multi_counts`]).
    pub fn params(self, total_steps: u64) -> GenerationParams {
        let mut params = GenerationParams::training(total_steps);
        if self == Curriculum::Tiny {
            params.num_cores = TINY_WORLD.0;
            params.num_obstacles = TINY_WORLD.1;
            params.start_goal = StartGoal::Random { min_distance: TINY_WORLD.2 };
        }
        params
    }
}

/// What the board senses of the world's observation: the harness's conversion
/// (`eddy_core::Observation::from_f64`), flattened for the replay buffer.
fn sensed(obs: &eddy_sim::Observation) -> Obs {
    eddy_core::Observation::from_f64(obs).to_array()
}

fn action_index(action: usize) -> Action {
    // Actions come from `0..9` by construction (argmax over 9 values or a draw below 9).
    eddy_sim::action::action(action.min(eddy_sim::N_ACTIONS - 1)).unwrap_or(Action::ALL[0])
}

/// One transition's outcome.
#[derive(Clone, Copy, Debug)]
pub struct Transition {
    /// Observation after the action.
    pub next_obs: Obs,
    /// Reward of the action.
    pub reward: f32,
    /// The episode ended (goal, collision, or the time limit: all terminal in training).
    pub done: bool,
    /// Why it ended.
    pub outcome: Option<Outcome>,
}

/// Where the current training episode stands, enough to rebuild it exactly.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeCursor {
    /// Index of the episode in the run's stream.
    pub episode: u64,
    /// Total training steps when it was reset (fixes its curriculum stage).
    pub reset_at_step: u64,
    /// Actions taken in it so far.
    pub actions: Vec<u8>,
    /// Return so far.
    pub episode_return: f64,
}

/// What leaving the map does in training worlds.
///
/// The paper's training has no boundary (SPEC section 6): a vessel may wander off the 50 m map
/// and come back, so its network never learns that leaving the map ends a test episode.
/// [`Boundary::Terminal`] is eddy's boundary-aware variant (beyond the paper): the world's
/// boundary is on, leaving it ends the episode (a true terminal: no bootstrapping) and adds
/// `penalty` to that action's reward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Boundary {
    /// The paper's: no boundary in training.
    Open,
    /// Leaving the map is terminal, with this reward added (negative).
    Terminal {
        /// Added to the reward of the action that leaves the map.
        penalty: f64,
    },
}

impl Boundary {
    /// From the run configuration's `boundary_penalty` (None: the paper's open map).
    pub fn from_penalty(penalty: Option<f64>) -> Self {
        match penalty {
            None => Boundary::Open,
            Some(penalty) => Boundary::Terminal { penalty },
        }
    }
}

/// The largest energy penalty a run may set per unit of energy (the time cost of an action
/// is 1; a penalty of 100 per unit would drown every other term of the reward).
pub const MAX_ENERGY_PENALTY: f64 = 100.0;

/// How training rewards differ from the paper's (SPEC section 4): eddy's documented recipe
/// variants, all off in the faithful recipe ([`Shaping::PAPER`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shaping {
    /// What leaving the map does.
    pub boundary: Boundary,
    /// Energy-aware variant (issue 28): subtracted from every action's reward, times that
    /// action's energy as the test protocol counts it (`|a/0.4| + |w/(pi/6)|`, 0, 1 or 2).
    /// 0 is the paper's reward.
    pub energy_penalty: f64,
}

impl Shaping {
    /// The paper's reward: open map, no energy term.
    pub const PAPER: Shaping = Shaping { boundary: Boundary::Open, energy_penalty: 0.0 };

    /// A run configuration's shaping (None: off).
    pub fn new(boundary_penalty: Option<f64>, energy_penalty: Option<f64>) -> Self {
        Shaping { boundary: Boundary::from_penalty(boundary_penalty), energy_penalty: energy_penalty.unwrap_or(0.0) }
    }

    pub(crate) fn check(&self) -> Result<()> {
        if let Boundary::Terminal { penalty } = self.boundary
            && !(penalty.is_finite() && penalty.abs() <= MAX_BOUNDARY_PENALTY)
        {
            bail!("boundary penalty {penalty} must be finite and at most {MAX_BOUNDARY_PENALTY} in magnitude");
        }
        let e = self.energy_penalty;
        if !(e.is_finite() && (0.0..=MAX_ENERGY_PENALTY).contains(&e)) {
            bail!("energy penalty {e} must be in [0, {MAX_ENERGY_PENALTY}]");
        }
        Ok(())
    }

    /// The training reward of one world step taken with `action`.
    fn reward(&self, action: Action, step: &eddy_sim::Step) -> f64 {
        let mut reward = step.reward;
        if let (Boundary::Terminal { penalty }, Some(Outcome::OutOfBounds)) = (self.boundary, step.outcome) {
            reward += penalty;
        }
        if self.energy_penalty != 0.0 {
            reward -= self.energy_penalty * f64::from(action.energy());
        }
        reward
    }
}

/// The training environment: a stream of generated episodes.
pub struct TrainEnv {
    world: World,
    seed: u64,
    curriculum: Curriculum,
    shaping: Shaping,
    cursor: EpisodeCursor,
    obs: Obs,
}

impl TrainEnv {
    /// Episode 0 of the stream seeded with `seed`, the paper's reward.
    pub fn new(seed: u64, curriculum: Curriculum) -> Result<Self> {
        Self::with_shaping(seed, curriculum, Shaping::PAPER)
    }

    /// Episode 0 of the stream seeded with `seed`.
    pub fn with_shaping(seed: u64, curriculum: Curriculum, shaping: Shaping) -> Result<Self> {
        let cursor = EpisodeCursor { episode: 0, reset_at_step: 0, actions: Vec::new(), episode_return: 0.0 };
        Self::restore(seed, curriculum, shaping, cursor)
    }

    /// Rebuilds an episode in progress by regenerating its scenario and replaying its actions.
    pub fn restore(seed: u64, curriculum: Curriculum, shaping: Shaping, cursor: EpisodeCursor) -> Result<Self> {
        Self::rebuild(seed, curriculum, shaping, cursor, true)
    }

    /// The same episode under `shaping` from its start (a run lengthened with another energy
    /// penalty): the steps so far are replayed, and the return becomes the new shaping's, so
    /// that a later checkpoint restores with the new shaping.
    pub fn reshaped(&self, shaping: Shaping) -> Result<Self> {
        Self::rebuild(self.seed, self.curriculum, shaping, self.cursor.clone(), false)
    }

    fn rebuild(
        seed: u64,
        curriculum: Curriculum,
        shaping: Shaping,
        mut cursor: EpisodeCursor,
        check: bool,
    ) -> Result<Self> {
        shaping.check()?;
        if curriculum.is_multi() {
            bail!("curriculum {curriculum:?} is a multi-vessel one: it trains the multi-iqn or multi-dqn learner");
        }
        let mut scenario = eddy_sim::generate_episode(&curriculum.params(cursor.reset_at_step), seed, cursor.episode);
        if let Boundary::Terminal { .. } = shaping.boundary {
            scenario.set_boundary = true;
        }
        let mut world = World::from_scenario(&scenario, Mode::Compat)
            .with_context(|| format!("generated training episode {} is invalid", cursor.episode))?;
        let mut obs = sensed(&world.reset());
        let mut episode_return = 0.0;
        for &a in &cursor.actions {
            let action = action_index(a.into());
            let step = world.step(action);
            episode_return += shaping.reward(action, &step);
            obs = sensed(&step.observation);
            if step.done() {
                bail!("checkpointed episode {} ended during its replay: the simulator changed", cursor.episode);
            }
        }
        if check && episode_return.to_bits() != cursor.episode_return.to_bits() {
            bail!(
                "replaying episode {} gave return {episode_return}, the checkpoint says {}: the simulator changed",
                cursor.episode,
                cursor.episode_return
            );
        }
        cursor.episode_return = episode_return;
        Ok(TrainEnv { world, seed, curriculum, shaping, cursor, obs })
    }

    /// The current observation.
    pub fn obs(&self) -> &Obs {
        &self.obs
    }

    /// Where the episode stands (for a checkpoint).
    pub fn cursor(&self) -> &EpisodeCursor {
        &self.cursor
    }

    /// One action.
    pub fn step(&mut self, action: usize) -> Transition {
        let taken = action_index(action);
        let step = self.world.step(taken);
        let reward = self.shaping.reward(taken, &step);
        self.cursor.actions.push(action as u8);
        self.cursor.episode_return += reward;
        self.obs = sensed(&step.observation);
        Transition { next_obs: self.obs, reward: reward as f32, done: step.done(), outcome: step.outcome }
    }

    /// Starts the next episode of the stream; `total_steps` picks its curriculum stage.
    pub fn reset_next(&mut self, total_steps: u64) -> Result<()> {
        let cursor = EpisodeCursor {
            episode: self.cursor.episode + 1,
            reset_at_step: total_steps,
            actions: Vec::new(),
            episode_return: 0.0,
        };
        *self = Self::restore(self.seed, self.curriculum, self.shaping, cursor)?;
        Ok(())
    }
}

/// The result of one evaluation episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeResult {
    /// Sum of rewards.
    pub episode_return: f64,
    /// Reached the goal.
    pub success: bool,
    /// Actions taken.
    pub steps: u32,
    /// Seconds of simulated time (actions x N x dt).
    pub time: f64,
    /// Sum over actions of |a/0.4| + |w/(pi/6)|.
    pub energy: f64,
    /// How it ended (None: the 1000-action limit of the loop).
    pub outcome: Option<Outcome>,
}

/// Runs one evaluation episode through the simulated firmware loop
/// (`eddy_sim::harness::run_episode`, compat mode): at most 1000 actions, the authors'
/// evaluation loop, which stops before the simulator's own time limit fires.
pub fn run_episode(scenario: &Scenario, planner: &mut dyn Planner) -> Result<EpisodeResult> {
    let mut world = World::from_scenario(scenario, Mode::Compat).context("evaluation scenario is invalid")?;
    let record = eddy_sim::harness::run_episode(&mut world, planner, &LoopConfig::default());
    // The loop's own limit comes first (the world's Timeout fires at the 1001st action only).
    let outcome = (record.outcome != Outcome::Timeout).then_some(record.outcome);
    Ok(EpisodeResult {
        episode_return: record.total_reward,
        success: outcome == Some(Outcome::Goal),
        steps: record.steps,
        time: record.time,
        energy: record.energy,
        outcome,
    })
}

/// The 30 training-evaluation scenarios of the authors' `eval_config.json`.
pub fn load_eval_scenarios(path: &Path) -> Result<Vec<Scenario>> {
    let set = load_eval_config(path).with_context(|| format!("cannot load evaluation scenarios {}", path.display()))?;
    if set.scenarios.is_empty() {
        bail!("{}: no scenarios", path.display());
    }
    Ok(set.scenarios)
}

/// The default training-evaluation set: 30 scenarios shaped like the authors'
/// `eval_config.json` (start (5, 5), goal (45, 45), random initial heading and speed, N = 10,
/// no boundary), 10 each with 4 cores / 6 obstacles, 6 / 8 and 8 / 10 (the curriculum's
/// stages), drawn by eddy-sim's generator from `seed`. No file needed.
pub fn default_eval_scenarios(seed: u64) -> Vec<Scenario> {
    let mut out = Vec::with_capacity(30);
    for (stage, &(cores, obstacles)) in [(4, 6), (6, 8), (8, 10)].iter().enumerate() {
        let params = GenerationParams::training_evaluation(cores, obstacles);
        for k in 0..10u64 {
            out.push(eddy_sim::generate_episode(&params, seed, stage as u64 * 10 + k));
        }
    }
    out
}

/// `count` evaluation scenarios of the tiny curriculum, fixed by `seed` (for short test runs).
pub fn tiny_eval_scenarios(count: u64, seed: u64) -> Vec<Scenario> {
    (0..count).map(|k| eddy_sim::generate_episode(&Curriculum::Tiny.params(0), seed, k)).collect()
}

/// A validation file's scenarios and their common `test_case`.
pub fn load_validation_set(path: &Path) -> Result<(Option<String>, Vec<Scenario>)> {
    let set = eddy_sim::scenario_file::load_scenarios(path)
        .with_context(|| format!("cannot load validation scenarios {}", path.display()))?;
    if set.scenarios.is_empty() {
        bail!("{}: no scenarios", path.display());
    }
    let case = |s: &Scenario| s.extra.get("test_case").and_then(|v| v.as_str()).map(str::to_owned);
    let first = case(&set.scenarios[0]);
    let common = set.scenarios.iter().all(|s| case(s) == first).then_some(first).flatten();
    Ok((common, set.scenarios))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps `env` through `actions` (starting over after an episode ends); the energies of
    /// the actions taken in the last episode.
    fn run(env: &mut TrainEnv, actions: &[usize]) -> u32 {
        let mut energy = 0;
        for &a in actions {
            let t = env.step(a);
            energy += u32::from(action_index(a).energy());
            if t.done {
                env.reset_next(0).unwrap();
                energy = 0;
            }
        }
        energy
    }

    fn actions(n: usize) -> Vec<usize> {
        // Every action, in an order that changes course often (a 7-cycle against 9 actions).
        (0..n).map(|i| (i * 7 + i / 9) % eddy_sim::N_ACTIONS).collect()
    }

    #[test]
    fn energy_penalty_costs_its_weight_per_unit_of_energy() {
        let seed = 11;
        let weight = 0.375;
        let mut paper = TrainEnv::new(seed, Curriculum::Tiny).unwrap();
        let shaping = Shaping { energy_penalty: weight, ..Shaping::PAPER };
        let mut shaped = TrainEnv::with_shaping(seed, Curriculum::Tiny, shaping).unwrap();
        let acts = actions(40);
        let e_paper = run(&mut paper, &acts);
        let e_shaped = run(&mut shaped, &acts);
        assert_eq!(e_paper, e_shaped, "the penalty must not change the world");
        assert_eq!(paper.cursor().episode, shaped.cursor().episode);
        assert_eq!(paper.obs(), shaped.obs());
        assert!(e_paper > 0, "the test needs actions that cost energy");
        let expected = paper.cursor().episode_return - weight * f64::from(e_paper);
        let got = shaped.cursor().episode_return;
        assert!((got - expected).abs() <= 1e-12 * expected.abs().max(1.0), "{got} != {expected}");
    }

    #[test]
    fn a_checkpointed_episode_replays_with_its_shaping_only() {
        let seed = 5;
        let shaping = Shaping::new(Some(-50.0), Some(0.25));
        let mut env = TrainEnv::with_shaping(seed, Curriculum::Tiny, shaping).unwrap();
        let acts = actions(25);
        let mut left = acts.as_slice();
        while let Some((&a, rest)) = left.split_first() {
            left = rest;
            if env.step(a).done {
                env.reset_next(0).unwrap();
            }
        }
        let cursor = env.cursor().clone();
        assert!(!cursor.actions.is_empty(), "the test needs an episode in progress");
        let back = TrainEnv::restore(seed, Curriculum::Tiny, shaping, cursor.clone()).unwrap();
        assert_eq!(back.obs(), env.obs());
        assert_eq!(back.cursor().episode_return.to_bits(), env.cursor().episode_return.to_bits());
        // The same actions under the paper's reward give another return: refused.
        assert!(TrainEnv::restore(seed, Curriculum::Tiny, Shaping::PAPER, cursor).is_err());
    }

    #[test]
    fn bad_penalties_are_refused() {
        for e in [f64::NAN, f64::INFINITY, -0.5, MAX_ENERGY_PENALTY * 2.0] {
            let shaping = Shaping { energy_penalty: e, ..Shaping::PAPER };
            let err = TrainEnv::with_shaping(1, Curriculum::Tiny, shaping).err().map(|e| e.to_string());
            assert!(err.as_deref().is_some_and(|m| m.contains("energy penalty")), "{e}: {err:?}");
        }
        let shaping = Shaping::new(Some(f64::NAN), None);
        assert!(TrainEnv::with_shaping(1, Curriculum::Tiny, shaping).is_err());
    }
}
