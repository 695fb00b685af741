//! Whole evaluations on boards: board workers in the world's episode pool
//! ([`eddy_sim::pool`]), one booted board per worker thread, and what they measure.
//!
//! Every worker configures its board for each episode with the episode's own seed, so the
//! results equal the host's evaluation of the same SPEC whatever the thread count; the pool
//! returns them in scenario order and stops at the first error.

use std::path::Path;

use eddy_link::{CostUnit, Message};
use eddy_sim::harness::{EpisodeRecord, LoopConfig, run_episode};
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
        let record = run_episode(&mut world, planner, self.config);
        match planner.take_error() {
            Some(e) => Err(e),
            None => Ok(record),
        }
    }
}

/// A planner that decides on a board and keeps the link's first failure (a failure cannot go
/// through [`eddy_core::Planner::decide`]).
trait BoardPlanner: eddy_core::Planner {
    fn take_error(&mut self) -> Option<FwError>;
}

impl BoardPlanner for FirmwarePlanner {
    fn take_error(&mut self) -> Option<FwError> {
        FirmwarePlanner::take_error(self)
    }
}

impl BoardPlanner for MavPlanner {
    fn take_error(&mut self) -> Option<FwError> {
        MavPlanner::take_error(self)
    }
}

impl<T: crate::wire::Transport> BoardPlanner for WirePlanner<'_, T> {
    fn take_error(&mut self) -> Option<FwError> {
        WirePlanner::take_error(self)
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

/// A board over eddy-link, for [`evaluate_fw`].
struct FwWorker<'a> {
    planner: FirmwarePlanner,
    spec: &'a PlannerSpec,
    episodes: Episodes<'a>,
}

impl Worker for FwWorker<'_> {
    type Output = FwEpisode;
    type Report = BoardReport;
    type Error = FwError;

    fn run(&mut self, index: usize) -> Result<FwEpisode, FwError> {
        self.planner.configure(planner_config(self.spec, index as u64))?;
        let record = self.episodes.run(index, &mut self.planner)?;
        Ok(FwEpisode { scenario: index, record, costs: self.planner.take_costs(), cycles: self.planner.take_cycles() })
    }

    fn finish(mut self) -> Result<BoardReport, FwError> {
        let stats = self.planner.board().stats()?;
        let unit = self.planner.board().boot_status().cost_unit;
        self.planner.into_board().shutdown()?;
        Ok(BoardReport { stack_used: stats.stack_used, unit })
    }
}

/// Boots `image`, checks that it embeds `spec`'s weights.
fn boot(image: &Path, spec: &PlannerSpec, options: &QemuOptions) -> Result<Board, FwError> {
    let (iqn, dqn) = spec_weights(spec);
    let board = Board::spawn_qemu(image, options)?;
    check_weights(board.boot_status(), iqn, dqn)?;
    Ok(board)
}

/// Runs `spec` (without the `fw:` prefix) on every scenario with every decision made inside
/// QEMU over eddy-link: `threads` boards in parallel ([`eddy_sim::pool::workers`]), each
/// episode configured with its own seed (so the results equal the host's `evaluate` for the
/// same SPEC, whatever the thread count).
pub fn evaluate_fw(
    spec: &PlannerSpec,
    scenarios: &[Scenario],
    mode: Mode,
    config: &LoopConfig,
    threads: usize,
    options: &QemuOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<FwEvaluation, FwError> {
    let (iqn, dqn) = spec_weights(spec);
    let image = build_image(iqn, dqn)?;
    let episodes = Episodes { scenarios, mode, config };
    let make = || Ok(FwWorker { planner: FirmwarePlanner::new(boot(&image, spec, options)?), spec, episodes });
    evaluation(spec, pool::run(scenarios.len(), threads, make, progress)?, scenarios.len())
}

/// A board in MAVLink mode, for [`evaluate_mav`].
struct MavWorker<'a> {
    planner: MavPlanner,
    spec: &'a PlannerSpec,
    episodes: Episodes<'a>,
}

impl Worker for MavWorker<'_> {
    type Output = FwEpisode;
    type Report = BoardReport;
    type Error = FwError;

    fn run(&mut self, index: usize) -> Result<FwEpisode, FwError> {
        self.planner.configure(&planner_config(self.spec, index as u64))?;
        let record = self.episodes.run(index, &mut self.planner)?;
        Ok(FwEpisode { scenario: index, record, costs: Vec::new(), cycles: Vec::new() })
    }

    fn finish(self) -> Result<BoardReport, FwError> {
        self.planner.into_board().shutdown();
        Ok(BoardReport { stack_used: 0, unit: CostUnit::Instructions })
    }
}

/// Runs `spec` on every scenario with every decision made by the firmware in QEMU over
/// MAVLink (`eddy-sim eval --planner mav:SPEC`), as [`evaluate_fw`]. The board reports no
/// cost over MAVLink: `costs` are empty.
pub fn evaluate_mav(
    spec: &PlannerSpec,
    scenarios: &[Scenario],
    mode: Mode,
    config: &LoopConfig,
    threads: usize,
    options: &QemuOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<FwEvaluation, FwError> {
    let (iqn, dqn) = spec_weights(spec);
    let image = build_mav_image(iqn, dqn)?;
    let episodes = Episodes { scenarios, mode, config };
    let make = || {
        let board = MavBoard::spawn_qemu(&image, options)?;
        board.check_weights(iqn, dqn)?;
        Ok(MavWorker { planner: MavPlanner::new(board), spec, episodes })
    };
    evaluation(spec, pool::run(scenarios.len(), threads, make, progress)?, scenarios.len())
}

/// A board behind a faulty wire, for [`evaluate_over_wire`].
struct WireWorker<'a> {
    planner: WirePlanner<'a, Board>,
    unit: CostUnit,
    options: &'a WireOptions,
    episodes: Episodes<'a>,
}

impl Worker for WireWorker<'_> {
    type Output = (FwEpisode, u64);
    type Report = (BoardReport, WireReport);
    type Error = FwError;

    fn run(&mut self, index: usize) -> Result<(FwEpisode, u64), FwError> {
        self.planner.start_episode(self.options.seed, index as u64)?;
        let lost_before = self.planner.link().counts().lost;
        let record = self.episodes.run(index, &mut self.planner)?;
        self.planner.link().settle()?;
        let lost = self.planner.link().counts().lost - lost_before;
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
        report.add_board(&link, (u64::from(stats.frames_ok), u64::from(stats.frames_bad)));
        match link.control(&Message::Shutdown)? {
            // SHUTDOWN on the clean wire; the board's process then ends (dropping the board reaps it).
            Message::Ack(k) if k == eddy_link::kind::SHUTDOWN => {}
            other => return Err(FwError::Protocol(format!("expected ACK of SHUTDOWN, got {other:?}"))),
        }
        Ok((BoardReport { stack_used: stats.stack_used, unit: self.unit }, report))
    }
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
        let board = boot(&image, spec, qemu)?;
        let unit = board.boot_status().cost_unit;
        let link = WireLink::new(board, FaultyWire::new(options.faults, options.seed), options.policy);
        Ok(WireWorker { planner: WirePlanner::new(link, &loaded), unit, options, episodes })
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
        (Link::Uart, None) => (evaluate_fw(planner, scenarios, mode, config, threads, qemu, progress)?, None),
        (Link::Mavlink, None) => (evaluate_mav(planner, scenarios, mode, config, threads, qemu, progress)?, None),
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
