//! Evaluation on fixed scenarios, greedy (phi = 1) and adaptive, through eddy-core's
//! planners: exactly the code path the vessel runs.

use anyhow::{Result, anyhow};
use eddy_core::{
    Action, Decision, DqnPlanner, DqnWeights, IqnPlanner, IqnWeights, Observation, Planner, Risk, TauSource,
};
use eddy_sim::{Outcome, Scenario};
use serde::{Deserialize, Serialize};

use crate::env::{EpisodeResult, run_episode};

/// Mean and standard error of the mean (sample standard deviation / sqrt(n); 0 for fewer
/// than two values, NaN mean for none): the one such helper of the trainer.
pub fn mean_se(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// Summary of one policy over a scenario set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    /// Episodes run.
    pub episodes: usize,
    /// Mean return.
    pub return_mean: f64,
    /// Standard error of the mean return.
    pub return_se: f64,
    /// Fraction of episodes that reached the goal.
    pub success_rate: f64,
    /// Standard error of the success rate, sqrt(p (1 - p) / n).
    #[serde(default)]
    pub success_se: f64,
    /// Fraction of episodes that left the map (boundary on).
    #[serde(default)]
    pub out_of_bounds_rate: f64,
    /// Fraction of episodes that ended in a collision.
    #[serde(default)]
    pub collision_rate: f64,
    /// Mean time (s) over successful episodes, if any.
    pub time_mean: Option<f64>,
    /// Mean energy over successful episodes, if any.
    pub energy_mean: Option<f64>,
}

impl EvalSummary {
    /// Summarises episode results.
    pub fn from_results(results: &[EpisodeResult]) -> Self {
        let n = results.len().max(1) as f64;
        let (mean, return_se) = if results.is_empty() {
            (0.0, 0.0)
        } else {
            mean_se(&results.iter().map(|r| r.episode_return).collect::<Vec<_>>())
        };
        let wins: Vec<&EpisodeResult> = results.iter().filter(|r| r.success).collect();
        let over_wins = |f: fn(&EpisodeResult) -> f64| {
            (!wins.is_empty()).then(|| wins.iter().map(|r| f(r)).sum::<f64>() / wins.len() as f64)
        };
        let rate = |o: Outcome| results.iter().filter(|r| r.outcome == Some(o)).count() as f64 / n;
        let success = wins.len() as f64 / n;
        EvalSummary {
            episodes: results.len(),
            return_mean: mean,
            return_se,
            success_rate: success,
            success_se: (success * (1.0 - success) / n).sqrt(),
            out_of_bounds_rate: rate(Outcome::OutOfBounds),
            collision_rate: rate(Outcome::Collision),
            time_mean: over_wins(|r| r.time),
            energy_mean: over_wins(|r| r.energy),
        }
    }
}

/// Runs an IQN policy (the paper's fixed fractions, so evaluation is deterministic) with
/// risk rule `risk` over `scenarios`.
pub fn evaluate_iqn(weights: &IqnWeights, risk: Risk, scenarios: &[Scenario]) -> Result<EvalSummary> {
    let mut results = Vec::with_capacity(scenarios.len());
    for scenario in scenarios {
        let mut planner = IqnPlanner::new(weights, risk, TauSource::Paper).map_err(|e| anyhow!("{e}"))?;
        results.push(run_episode(scenario, &mut planner)?);
    }
    Ok(EvalSummary::from_results(&results))
}

/// Runs the greedy DQN over `scenarios`.
pub fn evaluate_dqn(weights: &DqnWeights, scenarios: &[Scenario]) -> Result<EvalSummary> {
    let mut results = Vec::with_capacity(scenarios.len());
    for scenario in scenarios {
        let mut planner = DqnPlanner::new(weights);
        results.push(run_episode(scenario, &mut planner)?);
    }
    Ok(EvalSummary::from_results(&results))
}

/// A uniformly random action each decision, whatever it observes.
struct RandomPlanner(crate::rng::TrainRng);

impl Planner for RandomPlanner {
    fn decide(&mut self, _: &Observation) -> Decision {
        let index = self.0.below(Action::ALL.len() as u64) as usize;
        Decision::action_only(Action::ALL[index])
    }
}

/// Runs a uniformly random policy (the baseline the learning tests compare against).
pub fn evaluate_random(scenarios: &[Scenario], seed: u64) -> Result<EvalSummary> {
    let mut planner = RandomPlanner(crate::rng::TrainRng::for_stream(seed, 99));
    let mut results = Vec::with_capacity(scenarios.len());
    for scenario in scenarios {
        results.push(run_episode(scenario, &mut planner)?);
    }
    Ok(EvalSummary::from_results(&results))
}
