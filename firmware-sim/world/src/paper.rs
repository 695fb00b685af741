//! The paper's Table II (Lin, McConnell and Englot, IROS 2023), as published, to print beside
//! eddy's rows when eddy runs the paper's own scenarios (`--case tc1|tc2 --stream paper
//! --seed 15`, 500 per case).
//!
//! With the authors' pretrained IQN (paper fixed taus) and DQN, eddy's rows equal these
//! after rounding (RESULTS.md section 2). The paper's APF and BA time and energy come from
//! code that differs from the published one (SPEC section 7): their success and out-of-bounds
//! rates match within 0.01, their time and energy do not.

use crate::planner_spec::{PlannerKind, TauSpec};
use crate::scenario::TestCase;
use eddy_core::Risk;

/// The seed of the paper's test scenarios.
pub const PAPER_SEED: u64 = 15;
/// Scenarios per test case in the paper.
pub const PAPER_EPISODES: usize = 500;

/// One row of the paper's Table II.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    /// The agent, as the paper names it.
    pub agent: &'static str,
    /// Success rate.
    pub success: f64,
    /// Out-of-bounds rate.
    pub out_of_bounds: f64,
    /// Average time of successful episodes, seconds.
    pub time: f64,
    /// Average energy of successful episodes.
    pub energy: f64,
}

/// Table II as published, one line per agent: (agent, Test Case 1, Test Case 2), each case as
/// (success, out of bounds, time, energy).
const TABLE_II: [(&str, [f64; 4], [f64; 4]); 8] = [
    ("IQN adaptive", [0.95, 0.01, 35.32, 85.34], [0.81, 0.04, 36.76, 93.36]),
    ("IQN phi = 0.25", [0.87, 0.11, 36.80, 86.46], [0.60, 0.29, 39.38, 97.78]),
    ("IQN phi = 0.50", [0.94, 0.02, 35.35, 83.62], [0.76, 0.09, 37.39, 92.85]),
    ("IQN phi = 0.75", [0.94, 0.02, 35.43, 83.14], [0.78, 0.07, 35.90, 88.69]),
    ("IQN phi = 1.0", [0.94, 0.01, 34.73, 82.80], [0.76, 0.03, 35.42, 87.94]),
    ("DQN", [0.88, 0.02, 35.58, 106.16], [0.61, 0.04, 34.67, 106.19]),
    ("APF", [0.90, 0.01, 44.58, 124.47], [0.58, 0.07, 53.72, 165.03]),
    ("BA", [0.66, 0.00, 42.31, 104.35], [0.37, 0.01, 49.73, 133.15]),
];

/// One test case's column of [`TABLE_II`] (0: Test Case 1, 1: Test Case 2) as rows.
const fn case_rows(case: usize) -> [PaperRow; 8] {
    let mut rows = [PaperRow { agent: "", success: 0.0, out_of_bounds: 0.0, time: 0.0, energy: 0.0 }; 8];
    let mut i = 0;
    while i < rows.len() {
        let (agent, tc1, tc2) = TABLE_II[i];
        let [success, out_of_bounds, time, energy] = if case == 0 { tc1 } else { tc2 };
        rows[i] = PaperRow { agent, success, out_of_bounds, time, energy };
        i += 1;
    }
    rows
}

/// Table II, Test Case 1 (4 vortices, 6 obstacles).
pub const TABLE_II_TC1: [PaperRow; 8] = case_rows(0);

/// Table II, Test Case 2 (8 vortices, 10 obstacles).
pub const TABLE_II_TC2: [PaperRow; 8] = case_rows(1);

/// The paper's row for a planner of this kind: IQN with the paper's fixed fractions
/// (adaptive, or phi 0.25, 0.5, 0.75, 1.0; not the quantised path), DQN, APF, BA.
pub fn paper_row(case: TestCase, kind: &PlannerKind) -> Option<&'static PaperRow> {
    let table = match case {
        TestCase::Tc1 => &TABLE_II_TC1,
        TestCase::Tc2 => &TABLE_II_TC2,
    };
    let index = match kind {
        PlannerKind::Iqn { risk, taus: TauSpec::Paper, quant: false, .. } => match risk.canonical() {
            Risk::Adaptive => 0,
            Risk::Fixed(phi) if phi.to_bits() == 0.25f32.to_bits() => 1,
            Risk::Fixed(phi) if phi.to_bits() == 0.5f32.to_bits() => 2,
            Risk::Fixed(phi) if phi.to_bits() == 0.75f32.to_bits() => 3,
            Risk::Fixed(phi) if phi.to_bits() == 1.0f32.to_bits() => 4,
            _ => return None,
        },
        PlannerKind::Iqn { .. } => return None,
        PlannerKind::Dqn { .. } => 5,
        PlannerKind::Apf => 6,
        PlannerKind::Bug => 7,
    };
    table.get(index)
}
