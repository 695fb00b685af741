//! [`FirmwarePlanner`]: an [`eddy_core::Planner`] whose every decision is made on the board.

use std::time::Instant;

use eddy_core::{Decision, Fallback, Observation as CoreObservation, Planner};
use eddy_link::{BootStatus, DecisionReport, ErrorCode, PlannerConfig};
use eddy_sim::planner_spec::PlannerSpec;

use crate::board::{Board, check_weights};
use crate::cycles::DecisionCycles;
use crate::error::FwError;
use crate::image::build_image;
use crate::qemu::QemuOptions;
use crate::spec::{planner_config, spec_weights};

// ---------------------------------------------------------------------------------------
// The planner

/// A planner that decides on the board. Link failures cannot go through
/// [`Planner::decide`]: the first one is kept ([`FirmwarePlanner::take_error`]) and every
/// decision from then on is the safe action, so an episode ends cleanly and the caller
/// reports the error.
#[derive(Debug)]
pub struct FirmwarePlanner {
    board: Board,
    costs: Vec<u32>,
    cycles: Vec<DecisionCycles>,
    reports: Vec<DecisionReport>,
    keep_reports: bool,
    error: Option<FwError>,
    config: Option<PlannerConfig>,
    recoveries: Vec<Recovery>,
}

/// Board resets one decision may survive before the link counts as failed.
pub const MAX_RESETS_PER_DECISION: u32 = 2;

/// A decision the board answered only after it reset (watchdog, panic, fault) and the host
/// configured it again ([`FirmwarePlanner`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Recovery {
    /// Why the board reset, from its HELLO.
    pub cause: eddy_link::ResetCause,
    /// The cause's detail (a panic's line, a fault's program counter).
    pub detail: u32,
    /// Resets since power on, from its HELLO.
    pub resets: u32,
    /// Host wall time from sending the observation to the good decision that answered it.
    pub seconds: f64,
}

impl FirmwarePlanner {
    /// Wraps a booted board (configure it with [`FirmwarePlanner::configure`]).
    pub fn new(board: Board) -> Self {
        FirmwarePlanner {
            board,
            costs: Vec::new(),
            cycles: Vec::new(),
            reports: Vec::new(),
            keep_reports: false,
            error: None,
            config: None,
            recoveries: Vec::new(),
        }
    }

    /// Boots the image for `spec` (building it if needed), checks its weights and
    /// configures it for episode 0.
    pub fn for_spec(spec: &PlannerSpec, options: &QemuOptions) -> Result<Self, FwError> {
        let (iqn, dqn) = spec_weights(spec);
        let image = build_image(iqn, dqn)?;
        let board = Board::spawn_qemu(&image, options)?;
        check_weights(board.boot_status(), iqn, dqn)?;
        let mut planner = FirmwarePlanner::new(board);
        planner.configure(planner_config(spec, 0))?;
        Ok(planner)
    }

    /// Keeps every [`DecisionReport`] (Q values, phi, cost) for [`FirmwarePlanner::take_reports`].
    pub fn keep_reports(&mut self, keep: bool) {
        self.keep_reports = keep;
    }

    /// Selects and restarts the board's planner (once per episode).
    pub fn configure(&mut self, config: PlannerConfig) -> Result<(), FwError> {
        self.board.configure(config)?;
        self.config = Some(config);
        Ok(())
    }

    /// The decisions that needed a board reset and a new CONFIG, since the last call.
    pub fn take_recoveries(&mut self) -> Vec<Recovery> {
        std::mem::take(&mut self.recoveries)
    }

    /// After a reset: the board holds the safe action until it is configured again. A
    /// planner with random fractions starts its generator again, so from here on its
    /// fractions are not the host planner's.
    fn reconfigure(&mut self, boot: &BootStatus) -> Result<(), FwError> {
        let Some(config) = self.config else {
            return Err(FwError::BoardReset(Box::new(*boot)));
        };
        self.board.configure(config)
    }

    fn decide_on_board(&mut self, obs: &CoreObservation) -> Result<DecisionReport, FwError> {
        let started = Instant::now();
        let mut resets = 0;
        loop {
            let boot = match self.board.decide(obs) {
                Ok(report) => {
                    if resets > 0 {
                        let reset = self.board.boot_status().reset;
                        self.recoveries.push(Recovery {
                            cause: reset.cause,
                            detail: reset.detail,
                            resets: reset.resets,
                            seconds: started.elapsed().as_secs_f64(),
                        });
                    }
                    return Ok(report);
                }
                Err(FwError::BoardReset(boot)) if resets < MAX_RESETS_PER_DECISION => *boot,
                Err(FwError::Device { error, .. })
                    if matches!(error.code, ErrorCode::Panic | ErrorCode::Fault)
                        && resets < MAX_RESETS_PER_DECISION =>
                {
                    self.board.wait_for_restart()?
                }
                Err(e) => return Err(e),
            };
            resets += 1;
            self.reconfigure(&boot)?;
        }
    }

    /// The board.
    pub fn board(&mut self) -> &mut Board {
        &mut self.board
    }

    /// Gives back the board.
    pub fn into_board(self) -> Board {
        self.board
    }

    /// The cost of every decision since the last call, in the board's unit.
    pub fn take_costs(&mut self) -> Vec<u32> {
        std::mem::take(&mut self.costs)
    }

    /// The cycle estimates of every decision since the last call (QEMU with
    /// [`QemuOptions::cycles`]; else empty).
    pub fn take_cycles(&mut self) -> Vec<DecisionCycles> {
        std::mem::take(&mut self.cycles)
    }

    /// The reports since the last call (if kept).
    pub fn take_reports(&mut self) -> Vec<DecisionReport> {
        std::mem::take(&mut self.reports)
    }

    /// The first link failure since the last call.
    pub fn take_error(&mut self) -> Option<FwError> {
        self.error.take()
    }
}

impl Planner for FirmwarePlanner {
    fn decide(&mut self, obs: &CoreObservation) -> Decision {
        if self.error.is_some() {
            return Decision::fallback(Fallback::NonFiniteOutput);
        }
        match self.decide_on_board(obs) {
            Ok(report) => {
                self.costs.push(report.cost);
                match self.board.decision_cycles() {
                    Ok(Some(c)) => self.cycles.push(c),
                    Ok(None) => {}
                    Err(e) => {
                        self.error = Some(e);
                        return Decision::fallback(Fallback::NonFiniteOutput);
                    }
                }
                if self.keep_reports {
                    self.reports.push(report);
                }
                match report.to_decision() {
                    Some(decision) => decision,
                    None => {
                        self.error =
                            Some(FwError::Protocol(format!("the board holds the safe action: {:?}", report.fallback)));
                        Decision::fallback(Fallback::NonFiniteOutput)
                    }
                }
            }
            Err(e) => {
                self.error = Some(e);
                Decision::fallback(Fallback::NonFiniteOutput)
            }
        }
    }
}
