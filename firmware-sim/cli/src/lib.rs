//! # eddy-sim-cli: the tooling around eddy's simulated world
//!
//! The `eddy-sim` command line (`src/main.rs`), and the two parts of it that are more than
//! argument parsing:
//!
//! - [`fw_link`]: builds the firmware image (`cargo build` in `../firmware`), starts QEMU
//!   (`mps2-an386`), and wraps the board as an `eddy_core::Planner` that answers over the
//!   eddy-link UART protocol; whole evaluations inside the emulated Cortex-M4.
//! - [`faulty_wire`]: a seeded fault-injecting proxy on that link (bytes dropped, flipped,
//!   duplicated, delayed, silences) and the host's retry, deadline and fallback policy over it.
//! - [`mav_link`]: the same firmware in its MAVLink mode, with eddy-sim as the autopilot
//!   (`mav:SPEC`): the vessel's stream out, the board's setpoints applied to the world.
//! - [`render`]: the paper's Fig. 1 (trajectories over the flow field) and Fig. 5 (return
//!   distributions at one IQN decision) with plotters.
//!
//! The world itself (flow, vessel, sonar, scenarios, the simulated firmware loop, the
//! protocol) is the `eddy-sim` library, which depends on none of clap, plotters, indicatif or
//! process spawning; the trainer depends on that library only.

pub mod cluster;
pub mod cycles;
pub mod faulty_wire;
pub mod fw_link;
pub mod mav_link;
pub mod render;
pub mod risk_figure;
