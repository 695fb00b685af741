//! # eddy-tests: the workspace-level tests
//!
//! No code: the tests in `tests/tests/` cross crates, so they live here rather than in any one
//! crate (the design card's top-level `tests/`).
//!
//! - `end_to_end.rs`: a tiny training run (eddy-trainer) -> export -> eddy-core decode ->
//!   eddy-sim episodes -> the same episodes inside the firmware on QEMU, identical actions and
//!   Q bits.
//! - `firmware_parity.rs`: every planner inside the firmware against the host, bit for bit,
//!   and the instruction budget report.
//! - `paper_protocol.rs`: eddy against the authors' per-episode outcomes on the public
//!   paper-protocol sets (RESULTS.md section 1).
//! - `paper_tables.rs`: the authors' networks on the paper's own scenarios give the paper's
//!   Table II.
