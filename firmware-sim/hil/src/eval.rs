//! Whole evaluations on boards: board workers in the world's episode pool
//! ([`eddy_sim::pool`]), one booted board per worker thread, and what they measure.
//!
//! Every worker configures its board for each episode with the episode's own seed, so the
//! results equal the host's evaluation of the same SPEC whatever the thread count; the pool
//! returns them in scenario order and stops at the first error.

use std::path::Path;

use eddy_link::{CostUnit, Message};
use eddy_sim::harness::{EpisodeRecord, LoopConfig, run_episode_at};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use eddy_sim::pool::{self, Pooled, Worker};
use eddy_sim::protocol::EpisodeResult;
use eddy_sim::scenario::Scenario;
use eddy_sim::world::{Mode, World};

use crate::board::{Board, check_weights};
use crate::cycles::{BUDGET_CYCLES, CycleSummary, DecisionCycles, MCU_HZ};
use crate::error::FwError;
use crate::image::{build_image, build_mav_image};
use crate::mav::{MavBoard, MavPlanner};
use crate::planner::FirmwarePlanner;
use crate::qemu::QemuOptions;
use crate::spec::{BoardSpec, Link, planner_config, spec_weights};
use crate::wire::{FaultyWire, WireLink, WireOptions, WirePlanner, WireReport};

/// Costs of many decisions.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CostSummary {
    /// Decisions.
    pub decisions: u64,
    /// Mean cost.
    pub mean: f64,
    /// Largest cost.
    pub max: u32,
    /// Decisions whose cost exceeded the budget.
    pub overruns: u64,
}

impl CostSummary {
    /// Summary of these costs against [`BUDGET_CYCLES`].
    pub fn of(costs: &[u32]) -> Self {
        let n = costs.len() as u64;
        CostSummary {
            decisions: n,
            mean: if n == 0 { 0.0 } else { costs.iter().map(|&c| f64::from(c)).sum::<f64>() / n as f64 },
            max: costs.iter().copied().max().unwrap_or(0),
            overruns: costs.iter().filter(|&&c| c > BUDGET_CYCLES).count() as u64,
        }
    }

    /// Milliseconds at 168 MHz if one unit took one cycle (optimistic for instructions).
    pub fn ms_at_168mhz(cost: f64) -> f64 {
        cost / MCU_HZ * 1e3
    }

    /// Budget left at the mean, as a fraction of the budget (negative when over).
    pub fn margin_mean(&self) -> f64 {
        1.0 - self.mean / f64::from(BUDGET_CYCLES)
    }

    /// Budget left at the maximum, as a fraction of the budget.
    pub fn margin_max(&self) -> f64 {
        1.0 - f64::from(self.max) / f64::from(BUDGET_CYCLES)
    }
}

/// One episode run on the board.
#[derive(Clone, Debug, PartialEq)]
pub struct FwEpisode {
    /// Index into the scenario list.
    pub scenario: usize,
    /// The episode, as `harness::run_episode` records it (its `timing` is host wall time
    /// of the round trip, not the board's cost).
    pub record: EpisodeRecord,
    /// The board's cost of each decision, in [`FwEvaluation::cost_unit`].
    pub costs: Vec<u32>,
    /// The cycle model's estimate of each decision (empty unless asked for).
    pub cycles: Vec<DecisionCycles>,
}

/// The result of [`evaluate_fw`].
#[derive(Clone, Debug, PartialEq)]
pub struct FwEvaluation {
    /// The SPEC without `fw:`.
    pub spec: String,
    /// Episodes in scenario order.
    pub episodes: Vec<FwEpisode>,
    /// Unit of the costs (instructions under QEMU).
    pub cost_unit: CostUnit,
    /// The board's stack high-water mark over the run, bytes.
    pub stack_used: u32,
}

impl FwEvaluation {
    /// The cost summary over every decision of every episode.
    pub fn summary(&self) -> CostSummary {
        let all: Vec<u32> = self.episodes.iter().flat_map(|e| e.costs.iter().copied()).collect();
        CostSummary::of(&all)
    }

    /// The cycle model's summary over every decision, if the run estimated cycles.
    pub fn cycle_summary(&self) -> Option<CycleSummary> {
        let all: Vec<DecisionCycles> = self.episodes.iter().flat_map(|e| e.cycles.iter().copied()).collect();
        (!all.is_empty()).then(|| CycleSummary::of(&all, u64::from(BUDGET_CYCLES)))
    }

    /// The episodes as `protocol::evaluate` returns them, for Tables II and III and the JSON
    /// (`planner` is this planner's index in the caller's list).
    pub fn results(&self, planner: usize) -> Vec<EpisodeResult> {
        self.episodes
            .iter()
            .map(|e| EpisodeResult { planner, scenario: e.scenario, record: e.record.clone() })
            .collect()
    }

    /// The board's cost figures for a Table III row or the `--json` summary: unit, mean and
    /// max per decision, overruns, the implied milliseconds at 168 MHz (one cycle per unit),
    /// the margin to the budget (fraction, negative when over) and the stack high-water mark.
    pub fn cost_json(&self) -> serde_json::Value {
        let s = self.summary();
        let unit = match self.cost_unit {
            CostUnit::Instructions => "instructions",
            CostUnit::Cycles => "cycles",
        };
        serde_json::json!({
            "unit": unit,
            "decisions": s.decisions,
            "mean": s.mean,
            "max": s.max,
            "overruns": s.overruns,
            "budget_cycles": BUDGET_CYCLES,
            "ms_at_168mhz_mean": CostSummary::ms_at_168mhz(s.mean),
            "ms_at_168mhz_max": CostSummary::ms_at_168mhz(f64::from(s.max)),
            "margin_mean": s.margin_mean(),
            "margin_max": s.margin_max(),
            "stack_high_water_bytes": self.stack_used,
            "cycles": self.cycle_summary().map(|c| serde_json::json!({
                "model": "firmware/README.md, Counting cycles (TRM r0p1; STM32F407 at 168 MHz, 5 wait states, ART)",
                "decisions": c.decisions,
                "instructions_mean": c.instructions_mean,
                "instructions_max": c.instructions_max,
                "optimistic_mean": c.optimistic_mean,
                "optimistic_max": c.optimistic_max,
                "pessimistic_mean": c.pessimistic_mean,
                "pessimistic_max": c.pessimistic_max,
                "overruns_optimistic": c.overruns_optimistic,
                "overruns_pessimistic": c.overruns_pessimistic,
                "margin_max_pessimistic": 1.0 - c.pessimistic_max as f64 / f64::from(BUDGET_CYCLES),
                "unresolved_loads": c.unresolved_loads,
            })),
        })
    }
}

/// What every board evaluation shares: the scenarios, the world and the loop.
#[derive(Clone, Copy)]
struct Episodes<'a> {
    scenarios: &'a [Scenario],
    mode: Mode,
    config: &'a LoopConfig,
}

impl Episodes<'_> {
    /// Runs episode `index` with `planner` (configured for it): the link's first failure,
    /// which the planner keeps, is the episode's error.
    fn run(&self, index: usize, planner: &mut impl BoardPlanner) -> Result<EpisodeRecord, FwError> {
        let scenario = self.scenarios.get(index).ok_or_else(|| FwError::Spec(format!("no scenario {index}")))?;
        let mut world =
            World::from_scenario(scenario, self.mode).map_err(|e| FwError::Spec(format!("scenario {index}: {e}")))?;
        let record = run_episode_at(&mut world, planner, self.config, index as u64);
        match planner.take_error() {
            Some(e) => Err(e),
            None => Ok(record),
        }
    }
}

/// What a board worker needs of its planner besides decisions: a planner that decides on
/// a board, keeps the link's first failure (a failure cannot go through
/// [`eddy_core::Planner::decide`]), starts each episode on the board and hands back the
/// board's counters at the end.
trait BoardPlanner: eddy_core::Planner + Sized {
    /// One episode's result.
    type Output: Send;
    /// The board's counters at the end.
    type Report: Send;
    /// Configures the board for episode `index` of `spec` (its own seed).
    fn start(&mut self, spec: &PlannerSpec, index: usize) -> Result<(), FwError>;
    /// The link's first failure since the last call.
    fn take_error(&mut self) -> Option<FwError>;
    /// The episode's result from its record (and what the board counted over it).
    fn episode(&mut self, index: usize, record: EpisodeRecord) -> Result<Self::Output, FwError>;
    /// The board's last counters; shuts it down.
    fn finish(self) -> Result<Self::Report, FwError>;
}

/// One worker of a board evaluation: a booted board's planner, the SPEC it runs, the episodes.
struct BoardWorker<'a, P> {
    planner: P,
    spec: &'a PlannerSpec,
    episodes: Episodes<'a>,
}

impl<P: BoardPlanner> Worker for BoardWorker<'_, P> {
    type Output = P::Output;
    type Report = P::Report;
    type Error = FwError;

    fn run(&mut self, index: usize) -> Result<P::Output, FwError> {
        self.planner.start(self.spec, index)?;
        let record = self.episodes.run(index, &mut self.planner)?;
        self.planner.episode(index, record)
    }

    fn finish(self) -> Result<P::Report, FwError> {
        self.planner.finish()
    }
}

impl BoardPlanner for FirmwarePlanner {
    type Output = FwEpisode;
    type Report = BoardReport;

    fn start(&mut self, spec: &PlannerSpec, index: usize) -> Result<(), FwError> {
        self.configure(planner_config(spec, index as u64))
    }

    fn take_error(&mut self) -> Option<FwError> {
        FirmwarePlanner::take_error(self)
    }

    fn episode(&mut self, index: usize, record: EpisodeRecord) -> Result<FwEpisode, FwError> {
        Ok(FwEpisode { scenario: index, record, costs: self.take_costs(), cycles: self.take_cycles() })
    }

    fn finish(mut self) -> Result<BoardReport, FwError> {
        let stats = self.board().stats()?;
        let unit = self.board().boot_status().cost_unit;
        self.into_board().shutdown()?;
        Ok(BoardReport { stack_used: stats.stack_used, unit })
    }
}

impl BoardPlanner for MavPlanner {
    type Output = FwEpisode;
    type Report = BoardReport;

    fn start(&mut self, spec: &PlannerSpec, index: usize) -> Result<(), FwError> {
        self.configure(&planner_config(spec, index as u64))
    }

    fn take_error(&mut self) -> Option<FwError> {
        MavPlanner::take_error(self)
    }

    fn episode(&mut self, index: usize, record: EpisodeRecord) -> Result<FwEpisode, FwError> {
        Ok(FwEpisode { scenario: index, record, costs: Vec::new(), cycles: Vec::new() })
    }

    fn finish(self) -> Result<BoardReport, FwError> {
        self.into_board().shutdown();
        Ok(BoardReport { stack_used: 0, unit: CostUnit::Instructions })
    }
}

/// A planner over the faulty wire, with the faults' seed and the lost decisions so far.
struct WireBoard<'a> {
    planner: WirePlanner<'a, Board>,
    seed: u64,
    lost_before: u64,
}

impl eddy_core::Planner for WireBoard<'_> {
    fn decide(&mut self, obs: &eddy_core::Observation) -> eddy_core::Decision {
        self.planner.decide(obs)
    }
}

impl BoardPlanner for WireBoard<'_> {
    /// The episode and the decisions lost in it.
    type Output = (FwEpisode, u64);
    type Report = (BoardReport, WireReport);

    fn start(&mut self, _spec: &PlannerSpec, index: usize) -> Result<(), FwError> {
        self.planner.start_episode(self.seed, index as u64)?;
        self.lost_before = self.planner.link().counts().lost;
        Ok(())
    }

    fn take_error(&mut self) -> Option<FwError> {
        self.planner.take_error()
    }

    fn episode(&mut self, index: usize, record: EpisodeRecord) -> Result<(FwEpisode, u64), FwError> {
        self.planner.link().settle()?;
        let lost = self.planner.link().counts().lost - self.lost_before;
        let costs = self.planner.take_costs();
        Ok((FwEpisode { scenario: index, record, costs, cycles: Vec::new() }, lost))
    }

    fn finish(self) -> Result<(BoardReport, WireReport), FwError> {
        let mut link = self.planner.into_link();
        link.finish_faults()?;
        let stats = match link.control(&Message::StatsRequest)? {
            Message::Stats(stats) => stats,
            other => return Err(FwError::Protocol(format!("expected STATS, got {other:?}"))),
        };
        let mut report = WireReport::default();
        report.add_board(&link, (u64::from(stats.frames_ok), u64::from(stats.frames_bad)), u64::from(stats.decisions));
        match link.control(&Message::Shutdown)? {
            // SHUTDOWN on the clean wire; the board's process then ends (dropping the board reaps it).
            Message::Ack(k) if k == eddy_link::kind::SHUTDOWN => {}
            other => return Err(FwError::Protocol(format!("expected ACK of SHUTDOWN, got {other:?}"))),
        }
        let unit = link.into_transport().boot_status().cost_unit;
        Ok((BoardReport { stack_used: stats.stack_used, unit }, report))
    }
}

/// A board's last counters, from its STATS (or none, over MAVLink).
#[derive(Clone, Copy, Debug)]
struct BoardReport {
    stack_used: u32,
    unit: CostUnit,
}

/// The evaluation of one board planner from the pool's outputs and reports.
fn evaluation(
    spec: &PlannerSpec,
    pooled: Pooled<FwEpisode, BoardReport>,
    scenarios: usize,
) -> Result<FwEvaluation, FwError> {
    if pooled.outputs.len() != scenarios {
        return Err(FwError::Protocol(format!("{} of {scenarios} episodes ran", pooled.outputs.len())));
    }
    Ok(FwEvaluation {
        spec: spec.text.clone(),
        episodes: pooled.outputs,
        cost_unit: pooled.reports.iter().map(|r| r.unit).next().unwrap_or(CostUnit::Instructions),
        stack_used: pooled.reports.iter().map(|r| r.stack_used).max().unwrap_or(0),
    })
}

/// Boots `image`, checks that it embeds `spec`'s weights.
fn boot(image: &Path, spec: &PlannerSpec, options: &QemuOptions) -> Result<Board, FwError> {
    let (iqn, dqn) = spec_weights(spec);
    let board = Board::spawn_qemu(image, options)?;
    check_weights(board.boot_status(), iqn, dqn)?;
    Ok(board)
}

/// Runs `spec` (the SPEC after `fw:` or `mav:`) on every scenario with every decision made
/// inside QEMU, over eddy-link (`Link::Uart`) or MAVLink with eddy-sim as the autopilot
/// (`Link::Mavlink`, which reports no cost: `costs` are empty): `threads` boards in parallel
/// ([`eddy_sim::pool::workers`]), each episode configured with its own seed (so the results
/// equal the host's `evaluate` for the same SPEC, whatever the thread count).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_fw(
    spec: &PlannerSpec,
    link: Link,
    scenarios: &[Scenario],
    mode: Mode,
    config: &LoopConfig,
    threads: usize,
    options: &QemuOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<FwEvaluation, FwError> {
    let (iqn, dqn) = spec_weights(spec);
    let episodes = Episodes { scenarios, mode, config };
    let pooled = match link {
        Link::Uart => {
            let image = build_image(iqn, dqn)?;
            let make =
                || Ok(BoardWorker { planner: FirmwarePlanner::new(boot(&image, spec, options)?), spec, episodes });
            pool::run(scenarios.len(), threads, make, progress)?
        }
        Link::Mavlink => {
            let image = build_mav_image(iqn, dqn)?;
            let make = || {
                let board = MavBoard::spawn_qemu(&image, options)?;
                board.check_weights(iqn, dqn)?;
                Ok(BoardWorker { planner: MavPlanner::new(board), spec, episodes })
            };
            pool::run(scenarios.len(), threads, make, progress)?
        }
    };
    evaluation(spec, pooled, scenarios.len())
}

/// [`evaluate_fw`] over a faulty wire: every decision made inside QEMU, the wire between each
/// board and the host. Each episode starts on a settled, resynchronised wire with its own
/// fault stream ([`WireLink::start_episode`]), so the result does not depend on the thread
/// count. Returns the evaluation (the episodes as run, fallbacks included) and the wire's
/// counters.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_over_wire(
    spec: &PlannerSpec,
    scenarios: &[Scenario],
    mode: Mode,
    config: &LoopConfig,
    threads: usize,
    qemu: &QemuOptions,
    options: &WireOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(FwEvaluation, WireReport), FwError> {
    let loaded = LoadedPlanner::load(spec).map_err(|e| FwError::Spec(e.to_string()))?;
    let (iqn, dqn) = spec_weights(spec);
    let image = build_image(iqn, dqn)?;
    let episodes = Episodes { scenarios, mode, config };
    let make = || {
        let link =
            WireLink::new(boot(&image, spec, qemu)?, FaultyWire::new(options.faults, options.seed), options.policy);
        let planner = WireBoard { planner: WirePlanner::new(link, &loaded), seed: options.seed, lost_before: 0 };
        Ok(BoardWorker { planner, spec, episodes })
    };
    let pooled = pool::run(scenarios.len(), threads, make, progress)?;
    let mut report = WireReport {
        faults: options.faults.to_string(),
        seed: options.seed,
        attempts: options.policy.attempts.max(1),
        ..WireReport::default()
    };
    let mut boards = Vec::with_capacity(pooled.reports.len());
    for (board, wire) in pooled.reports {
        report.add(&wire);
        boards.push(board);
    }
    let mut episodes = Vec::with_capacity(pooled.outputs.len());
    for (episode, lost) in pooled.outputs {
        report.lost_per_episode.push(lost);
        episodes.push(episode);
    }
    let evaluation = evaluation(spec, Pooled { outputs: episodes, reports: boards }, scenarios.len())?;
    Ok((evaluation, report))
}

/// A board planner's evaluation, as `eddy-sim eval` prints it.
#[derive(Clone, Debug, PartialEq)]
pub struct BoardEvaluation {
    /// The episodes and the board's costs.
    pub evaluation: FwEvaluation,
    /// What the faulty wire did, when there was one.
    pub wire: Option<WireReport>,
    /// The link the board was driven over.
    pub link: Link,
}

impl BoardEvaluation {
    /// The board's row of Table III on the board (`None` over MAVLink: the board reports no
    /// cost there), with the wire's report under `wire`.
    pub fn board_json(&self) -> Option<serde_json::Value> {
        if self.link == Link::Mavlink {
            return None;
        }
        let mut board = self.evaluation.cost_json();
        if let Some(wire) = &self.wire {
            board["wire"] = wire.json();
        }
        Some(board)
    }
}

/// Evaluates a board planner (`fw:SPEC` or `mav:SPEC`), over a faulty wire when `wire` is
/// given (eddy-link boards only): what `eddy-sim eval` runs for each board planner.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_board(
    spec: &BoardSpec,
    scenarios: &[Scenario],
    mode: Mode,
    config: &LoopConfig,
    threads: usize,
    qemu: &QemuOptions,
    wire: Option<&WireOptions>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<BoardEvaluation, FwError> {
    let planner = &spec.planner;
    let (evaluation, wire) = match (spec.link, wire) {
        (link, None) => (evaluate_fw(planner, link, scenarios, mode, config, threads, qemu, progress)?, None),
        (Link::Uart, Some(options)) => {
            let (evaluation, report) =
                evaluate_over_wire(planner, scenarios, mode, config, threads, qemu, options, progress)?;
            (evaluation, Some(report))
        }
        (Link::Mavlink, Some(_)) => {
            return Err(FwError::Spec(format!("--faults applies to fw: planners, not to {}", spec.text)));
        }
    };
    Ok(BoardEvaluation { evaluation, wire, link: spec.link })
}
