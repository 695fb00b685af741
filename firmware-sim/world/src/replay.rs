//! Decision latency on real observations: record the observations of real episodes once,
//! then time every planner on exactly those observations (`eddy-sim bench`).

use std::time::Instant;

use eddy_core::{Decision, Observation as CoreObservation, Planner};

use crate::harness::{LoopConfig, Timing, TimingSummary, run_episode};
use crate::planner_spec::LoadedPlanner;
use crate::protocol::EvalError;
use crate::scenario::Scenario;
use crate::world::{Mode, World};

/// The observations the `driver` planner sees when it runs every scenario (episode `i`
/// with planner instance `i`), in order: the episodes are the harness's
/// ([`run_episode`]), with a planner that keeps what it is shown.
pub fn record_observations(
    driver: &LoadedPlanner,
    scenarios: &[Scenario],
    mode: Mode,
) -> Result<Vec<CoreObservation>, EvalError> {
    let mut observations = Vec::new();
    for (index, scenario) in scenarios.iter().enumerate() {
        let mut world =
            World::from_scenario(scenario, mode).map_err(|e| EvalError::Scenario { index, reason: e.to_string() })?;
        let planner = driver
            .instantiate(index as u64)
            .map_err(|e| EvalError::Planner { spec: driver.spec.text.clone(), reason: e.to_string() })?;
        let mut recording = Recording { planner, seen: &mut observations };
        run_episode(&mut world, &mut recording, &LoopConfig::default());
    }
    Ok(observations)
}

/// A planner that keeps every observation it decides on.
struct Recording<'a> {
    planner: Box<dyn Planner + 'a>,
    seen: &'a mut Vec<CoreObservation>,
}

impl Planner for Recording<'_> {
    fn decide(&mut self, obs: &CoreObservation) -> Decision {
        self.seen.push(*obs);
        self.planner.decide(obs)
    }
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
