//! Issue 15: faults on the board, in QEMU. A test image (the firmware's `fault-inject`
//! feature) is told to panic, to take a hard fault, or to hang inside a decision in the
//! middle of an episode. Each time the board must reset (a hang through its watchdog), say
//! why in its next HELLO, hold the safe action until the host configures it again, and the
//! episode must go on: every decision, the recovered one included, bit-identical to the
//! host's planner. Prints the host's time from the fault to the next good decision.
//!
//! Scenarios: the first episodes of `EDDY_PARITY_SCENARIOS` (default the authors' TC1 file);
//! weights: the authors' IQN (`EDDY_IQN_WEIGHTS_JSON` overrides).

mod common;

use eddy_core::{Decision, Observation, Planner};
use eddy_hil::{Board, FirmwarePlanner, FwError, QemuOptions, build_image, build_image_features, planner_config};
use eddy_link::{ErrorCode, FallbackReason, FaultKind, ResetCause};
use eddy_sim::harness::{LoopConfig, run_episode};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use eddy_sim::scenario_file::load_scenario_list;
use eddy_sim::world::{Mode, World};

/// The decision (0-based, within the episode) inside which the fault happens.
const FAULT_AT: u64 = 12;

/// The board next to the host's planner; arms `fault` before decision [`FAULT_AT`].
struct Faulty<'a, 'h> {
    board: &'a mut FirmwarePlanner,
    host: Box<dyn Planner + 'h>,
    fault: FaultKind,
    decisions: u64,
    mismatches: Vec<String>,
}

impl Planner for Faulty<'_, '_> {
    fn decide(&mut self, obs: &Observation) -> Decision {
        if self.decisions == FAULT_AT {
            self.board.board().inject_fault(self.fault).unwrap_or_else(|e| panic!("arming {:?}: {e}", self.fault));
        }
        let host = self.host.decide(obs);
        let board = self.board.decide(obs);
        let bits =
            |d: &Decision| (d.action, d.fallback, d.phi.map(f32::to_bits), d.q_values.map(|q| q.map(f32::to_bits)));
        if bits(&host) != bits(&board) && self.mismatches.len() < 5 {
            self.mismatches.push(format!("decision {}: host {host:?}, board {board:?}", self.decisions));
        }
        self.decisions += 1;
        board
    }
}

#[test]
fn the_board_resets_after_a_panic_a_fault_or_a_hang_and_the_episode_goes_on() {
    let (iqn, _) = common::authors_weight_files();
    let path = std::env::var_os("EDDY_PARITY_SCENARIOS")
        .map_or_else(|| common::reference().join("paper_protocol/scenarios_tc1.json"), std::path::PathBuf::from);
    let set = load_scenario_list(&path).unwrap_or_else(|e| panic!("{e}"));
    let spec: PlannerSpec = format!("iqn:{}", iqn.display()).parse().unwrap_or_else(|e| panic!("{e}"));
    let loaded = LoadedPlanner::load(&spec).unwrap_or_else(|e| panic!("{e}"));
    let image = build_image_features(Some(iqn), None, &["fault-inject"]).unwrap_or_else(|e| panic!("{e}"));
    let board = Board::spawn_qemu(&image, &QemuOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(board.boot_status().reset.cause, ResetCause::PowerOn);
    let mut planner = FirmwarePlanner::new(board);

    let faults = [
        (FaultKind::Panic, ResetCause::Panic),
        (FaultKind::HardFault, ResetCause::Fault),
        (FaultKind::Hang, ResetCause::Watchdog),
    ];
    let mut episodes = 0;
    for (index, scenario) in set.scenarios.iter().enumerate() {
        if episodes == faults.len() {
            break;
        }
        let (fault, cause) = faults[episodes];
        planner.configure(planner_config(&spec, index as u64)).unwrap_or_else(|e| panic!("{e}"));
        let host = loaded.instantiate(index as u64).expect("host planner");
        let mut world = World::from_scenario(scenario, Mode::Compat).expect("scenario");
        let mut faulty = Faulty { board: &mut planner, host, fault, decisions: 0, mismatches: Vec::new() };
        let record = run_episode(&mut world, &mut faulty, &LoopConfig::default());
        let (decisions, mismatches) = (faulty.decisions, std::mem::take(&mut faulty.mismatches));
        if decisions <= FAULT_AT {
            continue; // too short an episode to fault in (none in the paper's sets)
        }
        episodes += 1;
        if let Some(e) = planner.take_error() {
            panic!("{fault:?}: the link failed: {e}");
        }
        assert!(mismatches.is_empty(), "{fault:?}:\n{}", mismatches.join("\n"));
        assert_eq!(record.fallbacks, 0, "{fault:?}");
        let recoveries = planner.take_recoveries();
        assert_eq!(recoveries.len(), 1, "{fault:?}: {recoveries:?}");
        let r = recoveries[0];
        assert_eq!((r.cause, r.resets), (cause, episodes as u32), "{fault:?}");
        match cause {
            ResetCause::Panic => assert!(r.detail > 0, "a panic reports its source line"),
            // mps2-an386's code is in the first 4 MiB; a Thumb PC is even.
            ResetCause::Fault => assert!(r.detail < 0x40_0000 && r.detail.is_multiple_of(2), "pc {:#x}", r.detail),
            _ => {}
        }
        assert_eq!(planner.board().boot_status().reset.cause, cause);
        eprintln!(
            "{fault:?} in decision {FAULT_AT} of episode {index}: reset ({cause:?}, detail {:#x}), reconfigured, \
             next good decision after {:.1} ms (host wall time); {decisions} decisions equal to the host's",
            r.detail,
            r.seconds * 1e3
        );
    }
    assert_eq!(episodes, faults.len(), "not enough episodes longer than {FAULT_AT} decisions");

    // A reset board holds the safe action, saying why, until it is configured again.
    planner.board().inject_fault(FaultKind::Panic).expect("arm");
    let mut obs = Observation::ZERO;
    obs.goal = [30.0, 30.0];
    match planner.board().decide(&obs) {
        Err(FwError::Device { error, .. }) if error.code == ErrorCode::Panic => {}
        other => panic!("expected the panic's ERROR frame, got {other:?}"),
    }
    let boot = planner.board().wait_for_restart().expect("HELLO after the reset");
    assert_eq!(boot.reset.cause, ResetCause::Panic);
    let held = planner.board().decide(&obs).expect("decision");
    assert_eq!(held.fallback, Some(FallbackReason::AfterReset));
    assert_eq!(held.action, eddy_core::Action::SAFE.index() as u8);
    planner.into_board().shutdown().expect("shutdown");

    // An image without the test feature refuses to fault.
    let plain = build_image(None, None).unwrap_or_else(|e| panic!("{e}"));
    let mut board = Board::spawn_qemu(&plain, &QemuOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    match board.inject_fault(FaultKind::Hang) {
        Err(FwError::Device { error, .. }) => assert_eq!(error.code, ErrorCode::Unexpected),
        other => panic!("a production image obeyed INJECT_FAULT: {other:?}"),
    }
    board.shutdown().expect("shutdown");
}
