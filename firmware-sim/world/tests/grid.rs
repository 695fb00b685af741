//! Robustness grids and sensor noise (issue 28, items 2 and 3): a grid cell with every noise
//! 0 and scale 1 is the protocol's evaluation of the same scenarios bit for bit; noise changes
//! what the planner sees, never the physics, and its draws repeat with the seed whatever the
//! thread count.

use std::path::PathBuf;

use eddy_core::{Action, Decision, Observation as CoreObservation, Planner};
use eddy_sim::grid::{Axis, Grid};
use eddy_sim::harness::{EpisodeRecord, LoopConfig, run_episode_at};
use eddy_sim::noise::SensorNoise;
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use eddy_sim::protocol::{EpisodeResult, evaluate, evaluate_range};
use eddy_sim::{Mode, Stream, TestCase, World, test_case_scenarios};

fn weights(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../weights")).join(name)
}

/// apf, the shipped adaptive IQN with random fractions (drawn per episode number: a cell
/// that numbered its episodes otherwise would differ) and DQN.
fn planners() -> Vec<LoadedPlanner> {
    let iqn = format!("iqn:{},taus=random:5", weights("iqn.eddy").display());
    let dqn = format!("dqn:{}", weights("dqn.eddy").display());
    ["apf".to_owned(), iqn, dqn]
        .iter()
        .map(|s| LoadedPlanner::load(&s.parse::<PlannerSpec>().unwrap()).unwrap())
        .collect()
}

/// Everything of a record but the wall-clock decision times, as bits.
fn key(r: &EpisodeResult) -> (usize, usize, String, u32, u64, u64, u64, Vec<u8>, u32) {
    let e = &r.record;
    (
        r.planner,
        r.scenario,
        format!("{:?}", e.outcome),
        e.steps,
        e.time.to_bits(),
        e.energy.to_bits(),
        e.total_reward.to_bits(),
        e.actions.clone(),
        e.fallbacks,
    )
}

fn grid_with(axes: [Vec<f64>; 6], stream: Stream, seed: u64, n: usize) -> Grid {
    Grid { axes, scenarios_per_cell: n, stream, seed }
}

fn tc1_axes() -> [Vec<f64>; 6] {
    Axis::ALL.map(|a| vec![a.default_value(TestCase::Tc1)])
}

/// Runs one cell as `eddy-sim grid` does: its scenarios, its noise, the protocol's pool.
fn run_cell(grid: &Grid, cell: usize, threads: usize) -> Vec<EpisodeResult> {
    let cell = grid.cells()[cell];
    let scenarios = grid.scenarios(&cell).unwrap();
    let config = LoopConfig { noise: cell.noise(grid.seed), ..LoopConfig::default() };
    evaluate_range(&planners(), &scenarios, 0, Mode::Compat, &config, threads, &|_| {}).unwrap()
}

#[test]
fn a_noiseless_unscaled_cell_is_eval_on_the_same_scenarios_bit_for_bit() {
    for (stream, seed) in [(Stream::Fresh, 2026), (Stream::Eddy, 9)] {
        let n = 12;
        let grid = grid_with(tc1_axes(), stream, seed, n);
        let cell = run_cell(&grid, 0, 2);
        // eval --case tc1 --stream S --seed SEED --episodes n
        let scenarios = test_case_scenarios(TestCase::Tc1, stream, seed, n).unwrap();
        let eval = evaluate(&planners(), &scenarios, Mode::Compat, &LoopConfig::default(), 2, &|_| {}).unwrap();
        assert_eq!(cell.len(), 3 * n);
        let (a, b): (Vec<_>, Vec<_>) = (cell.iter().map(key).collect(), eval.iter().map(key).collect());
        assert_eq!(a, b, "{stream:?}");
        // Not a vacuous equality: the episodes end in more than one way.
        let outcomes: std::collections::BTreeSet<String> = a.iter().map(|k| k.2.clone()).collect();
        assert!(outcomes.len() > 1, "{outcomes:?}");
    }
}

#[test]
fn noise_and_scale_change_results_and_repeat_whatever_the_threads() {
    let mut axes = tc1_axes();
    axes[Axis::VortexScale as usize] = vec![1.0, 2.0];
    axes[Axis::RangeNoise as usize] = vec![0.0, 1.0];
    axes[Axis::Dropout as usize] = vec![0.0, 0.3];
    axes[Axis::VelocityNoise as usize] = vec![0.0, 0.5];
    let grid = grid_with(axes, Stream::Fresh, 3, 8);
    let cells = grid.cells();
    assert_eq!(cells.len(), 16);
    let runs: Vec<Vec<_>> = (0..cells.len()).map(|c| run_cell(&grid, c, 1).iter().map(key).collect()).collect();
    for (c, run) in runs.iter().enumerate() {
        let again: Vec<_> = run_cell(&grid, c, 3).iter().map(key).collect();
        assert_eq!(run, &again, "cell {c}: 1 thread against 3");
    }
    // Every setting but the first changes some episode (the actions, at least).
    for (c, run) in runs.iter().enumerate().skip(1) {
        assert_ne!(run, &runs[0], "cell {} ({}) is the noiseless run", c, cells[c].label());
    }
    // The grid built again from its seed gives the same bits; another seed other results.
    let rebuilt = grid_with(grid.axes.clone(), Stream::Fresh, 3, 8);
    assert_eq!(run_cell(&rebuilt, 15, 2).iter().map(key).collect::<Vec<_>>(), runs[15]);
    let reseeded = grid_with(grid.axes.clone(), Stream::Fresh, 4, 8);
    assert_ne!(run_cell(&reseeded, 15, 2).iter().map(key).collect::<Vec<_>>(), runs[15]);
}

/// A planner that always takes one action and keeps what it is shown.
struct Fixed {
    action: Action,
    seen: Vec<CoreObservation>,
}

impl Planner for Fixed {
    fn decide(&mut self, obs: &CoreObservation) -> Decision {
        self.seen.push(*obs);
        Decision::action_only(self.action)
    }
}

fn bits(o: &CoreObservation) -> Vec<u32> {
    o.velocity.iter().chain(&o.goal).chain(o.sonar.iter().flatten()).map(|v| v.to_bits()).collect()
}

fn episode(noise: SensorNoise, episode: u64) -> (EpisodeRecord, Vec<CoreObservation>) {
    // A TC2 scenario with obstacles in sight; straight ahead at +0.4 m/s^2.
    let scenario = test_case_scenarios(TestCase::Tc2, Stream::Fresh, 2026, 3).unwrap().remove(2);
    let mut world = World::from_scenario(&scenario, Mode::Compat).unwrap();
    let mut planner = Fixed { action: Action::from_index(7).unwrap(), seen: Vec::new() };
    let config = LoopConfig { noise, record_trajectory: true, ..LoopConfig::default() };
    let record = run_episode_at(&mut world, &mut planner, &config, episode);
    (record, planner.seen)
}

#[test]
fn noise_changes_what_the_planner_sees_not_the_physics() {
    let (truth, clean) = episode(SensorNoise::NONE, 0);
    assert!(clean.iter().any(|o| o.sonar.iter().any(|p| *p != [0.0, 0.0])), "the test needs sonar returns");
    let noisy = SensorNoise { range_sigma: 0.5, dropout: 0.2, velocity_sigma: 0.2, seed: 77 };
    let (record, seen) = episode(noisy, 4);
    // The same actions, so the same physics: trajectory, outcome, reward bit for bit.
    assert_eq!(record.trajectory, truth.trajectory);
    assert_eq!(
        (record.outcome, record.steps, record.total_reward.to_bits()),
        (truth.outcome, truth.steps, truth.total_reward.to_bits())
    );
    // What the planner saw differs at every tick (velocity noise) and the goal is untouched.
    assert_eq!(seen.len(), clean.len());
    for (s, c) in seen.iter().zip(&clean) {
        assert_ne!(s.velocity, c.velocity);
        assert_eq!(s.goal, c.goal);
    }
    let dropped = seen
        .iter()
        .zip(&clean)
        .flat_map(|(s, c)| s.sonar.iter().zip(&c.sonar))
        .filter(|(s, c)| **s == [0.0, 0.0] && **c != [0.0, 0.0])
        .count();
    assert!(dropped > 0, "dropout removed no return");
    // Reproducible: same (seed, episode) same bits; another episode other draws.
    let again = episode(noisy, 4).1;
    assert_eq!(seen.iter().map(bits).collect::<Vec<_>>(), again.iter().map(bits).collect::<Vec<_>>());
    let other = episode(noisy, 5).1;
    assert_ne!(seen.iter().map(bits).collect::<Vec<_>>(), other.iter().map(bits).collect::<Vec<_>>());
    // No noise: the observation untouched, whatever the seed and episode.
    let (_, zero) = episode(SensorNoise { seed: 99, ..SensorNoise::NONE }, 8);
    assert_eq!(zero.iter().map(bits).collect::<Vec<_>>(), clean.iter().map(bits).collect::<Vec<_>>());
}
