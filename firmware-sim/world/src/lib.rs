//! # eddy-sim: the simulated world of eddy
//!
//! A reimplementation of the authors' marine navigation simulator (Lin, McConnell and
//! Englot, IROS 2023; `shared/SPEC.md` sections 1-4 and 7), in f64, in two modes
//! ([`Mode`]): `Compat` reproduces the authors' code to the operation, quirks included
//! (checked against `golden_env.json` to 1e-9), `Strict` fixes what a real vessel would not
//! tolerate (sonar search, collision test).
//!
//! This crate is the only one that knows the world's truth (flow field, obstacle list,
//! vessel state); a planner sees only the 26-value [`Observation`].
//!
//! ## The data flow, module by module
//!
//! 1. [`action`]: the 9 discrete actions, `index = a_index * 3 + w_index`, checked once at
//!    the API boundary ([`Action::new`]).
//! 2. [`rng`]: the seeded generator all randomness comes from (xoshiro256++ via SplitMix64,
//!    per-episode streams for thread-count-independent evaluation).
//! 3. [`scenario`]: what a world is made of ([`Scenario`]), the authors' placement rules and
//!    generator, the curriculum and the paper's test setting.
//! 4. [`scenario_file`]: the authors' JSON layouts (`eval_config.json`, scenario lists), read
//!    with errors that name the file and the JSON path, written back bit-exactly.
//! 5. [`world`]: one scenario being run. Per action: N sub-steps of flow ([`flow_at`]) and
//!    kinematics, then the sonar ([`World::sonar_scan`]), the observation, the reward and the
//!    termination checks ([`World::step`]).
//! 6. [`noise`]: sensor noise on what the planner sees (sonar range, beam dropout, velocity),
//!    never on the physics; none by default.
//! 7. [`harness`], [`pool`], [`protocol`]: one episode tick by tick, episodes in parallel, the
//!    paper's tables; [`grid`]: robustness grids over counts, vortex strength and noise.
//! 8. [`multi`]: many vessels in one flow field (the authors' ICRA 2024 follow-up): its
//!    scenarios and generator, the object-list perception, vessel-vessel collisions and the
//!    caller-side deactivation; the same vessel motion and flow as [`world`].
//!
//! ```
//! use eddy_sim::{GenerationParams, Mode, TestCase, World, action, generate_episode};
//!
//! let scenario = generate_episode(&GenerationParams::paper_test(TestCase::Tc2), 15, 0);
//! let mut world = World::from_scenario(&scenario, Mode::Compat)?;
//! let first = world.reset();
//! assert_eq!(first.len(), 26);
//! let step = world.step(action(7)?); // +0.4 m/s^2, no turn
//! assert!(step.reward.is_finite());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod action;
pub mod grid;
pub mod harness;
pub mod multi;
pub mod noise;
pub mod numpy_rng;
pub mod paper;
pub mod planner_spec;
pub mod pool;
pub mod protocol;
pub mod replay;
pub mod rng;
pub mod scenario;
pub mod scenario_file;
pub mod shard;
pub mod weights_io;
pub mod world;

pub use action::{Action, InvalidAction, N_ACTIONS, action};
pub use numpy_rng::RandomState;
pub use rng::Rng;
pub use scenario::{
    Core, CurriculumStage, EnvConfig, GenerationParams, InitialState, InvalidScenario, N_BEAMS, Obstacle, RobotConfig,
    Scenario, ScenarioDraws, SonarConfig, StartGoal, Stream, StreamError, TestCase, generate_episode,
    generate_scenario, stream_scenarios, test_case_scenarios,
};
pub use scenario_file::{ScenarioFileError, ScenarioSet};
pub use world::{InvalidState, MAX_EPISODE_STEPS, Mode, N_OBS, Observation, Outcome, SonarHit, Step, World, flow_at};
