//! Decision latency on real observations: record the observations of real episodes once,
//! then time every planner on exactly those observations (`eddy-sim bench`).

use std::time::Instant;

use eddy_core::Observation as CoreObservation;

use crate::harness::{Timing, TimingSummary};
use crate::planner_spec::LoadedPlanner;
use crate::protocol::EvalError;
use crate::scenario::Scenario;
use crate::world::{MAX_EPISODE_STEPS, Mode, World};

/// The observations the `driver` planner sees when it runs every scenario (episode `i`
/// with planner instance `i`), in order.
pub fn record_observations(
    driver: &LoadedPlanner,
    scenarios: &[Scenario],
    mode: Mode,
) -> Result<Vec<CoreObservation>, EvalError> {
    let mut observations = Vec::new();
    for (index, scenario) in scenarios.iter().enumerate() {
        let mut world =
            World::from_scenario(scenario, mode).map_err(|e| EvalError::Scenario { index, reason: e.to_string() })?;
        let mut planner = driver
            .instantiate(index as u64)
            .map_err(|e| EvalError::Planner { spec: driver.spec.text.clone(), reason: e.to_string() })?;
        let mut obs = world.reset();
        for _ in 0..MAX_EPISODE_STEPS {
            let sensed = CoreObservation::from_f64(&obs);
            observations.push(sensed);
            let action = planner.decide(&sensed).action.index();
            let Ok(command) = crate::action::action(action) else { break };
            let step = world.step(command);
            if step.done() {
                break;
            }
            obs = step.observation;
        }
    }
    Ok(observations)
}

/// Times `planner` on every observation, one decision at a time, on this thread. The first
/// `warmup` observations are decided once beforehand (caches, branch predictors).
pub fn time_planner(
    planner: &LoadedPlanner,
    observations: &[CoreObservation],
    warmup: usize,
) -> Result<TimingSummary, EvalError> {
    let mut instance = planner
        .instantiate(0)
        .map_err(|e| EvalError::Planner { spec: planner.spec.text.clone(), reason: e.to_string() })?;
    let mut sink = 0usize;
    for obs in observations.iter().take(warmup) {
        sink = sink.wrapping_add(instance.decide(obs).action.index());
    }
    let mut timing = Timing { samples_ns: Vec::with_capacity(observations.len()), overruns: 0 };
    for obs in observations {
        let started = Instant::now();
        let decision = instance.decide(std::hint::black_box(obs));
        let elapsed = started.elapsed();
        sink = sink.wrapping_add(decision.action.index());
        timing.samples_ns.push(u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX));
    }
    std::hint::black_box(sink);
    Ok(timing.summary())
}
