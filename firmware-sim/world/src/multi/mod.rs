//! Many vessels in one flow field: the authors' decentralized multi-USV simulator (Lin, Huang,
//! Chen, Englot, ICRA 2024; `MarineNavEnv2` and `Robot` at commit 889bfed), compat to the
//! operation and strict where the physics asks for it. `shared/reference-multi/README.md`
//! section 2 states the rules; `tests/golden_env_multi.rs` checks every value of their
//! golden episodes bit for bit.
//!
//! The motion of each vessel and its frame are the single vessel's
//! ([`crate::world::vessel`]); the flow is [`flow_at`]. What is new: per-vessel goals, the
//! object-list perception ([`MultiObservation`]: goal, velocity, the 5 nearest obstacles and
//! the 5 nearest other vessels), vessel-vessel collisions and the caller-side deactivation
//! ([`MultiWorld::deactivate_finished`]).
//!
//! | | `Compat` (the authors' code) | `Strict` |
//! |---|---|---|
//! | boundary | none: vessels may leave the map | optional ([`MultiWorld::with_boundary`]): leaving `[0, w] x [0, h]` ends the vessel ([`VesselOutcome::OutOfBounds`]) |
//! | obstacle contact | tested once after all vessels moved, against the detected obstacles | also after every sub-step: the vessel stops at the contact (its remaining sub-steps do not run) |
//! | initial velocity of a generated scenario | `reset()`'s: without the flow at the start | with the flow |
//!
//! The same in both: vessels move one after the other in list order, then every vessel's
//! perception runs in list order (flags `reach_goal`, `collision` are sticky); a vessel that
//! collided in this step is still seen (and collided with) until the caller deactivates it;
//! a deactivated vessel does not move and is absent from the others' perception.

pub mod episode;
mod perception;
pub mod scenario;

use core::fmt;

pub use episode::{
    GAMMA, MULTI_MAX_ACTIONS, MultiEpisode, MultiLoadedPlanner, MultiPlannerError, MultiPlannerKind, MultiRun,
    MultiSummary, VesselResult, evaluate_multi, parse_multi_planner, run_multi_episode, summarize,
};
pub use perception::{MultiObservation, N_DYNAMIC, N_OBS_MULTI, N_STATIC};
pub use scenario::{
    InitialVelocity, InvalidMultiScenario, MAX_VESSELS, MultiCounts, MultiEnv, MultiJsonError, MultiScenario,
    MultiScenarioEntry, PLACEMENT_TRIES, VesselConfig, evaluation_set, generate_multi, generate_multi_episode,
    load_multi_scenarios, multi_stream, parse_multi_scenarios, read_multi_scenarios, schedules_json,
    write_multi_scenarios,
};

use crate::action::Action;
use crate::world::vessel::{Hull, Kinematics};
use crate::world::{MAX_EPISODE_STEPS, Mode, flow_rounded};
use scenario::ROUNDING;

/// How one vessel's episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VesselOutcome {
    /// Within `goal_dis` of its goal.
    Goal,
    /// In contact with an obstacle or another vessel.
    Collision,
    /// Outside the map (strict mode with the boundary on).
    OutOfBounds,
    /// The env's 1000-action limit (the authors' "too long episode").
    Timeout,
}

impl VesselOutcome {
    /// The authors' `info["state"]`.
    pub const fn info_state(self) -> &'static str {
        match self {
            VesselOutcome::Goal => "reach goal",
            VesselOutcome::Collision => "collision",
            VesselOutcome::OutOfBounds => "out of boundary",
            VesselOutcome::Timeout => "too long episode",
        }
    }

    /// The name `eddy-sim eval --json` writes: "goal", "collision", "out_of_bounds", "timeout".
    pub const fn name(self) -> &'static str {
        match self {
            VesselOutcome::Goal => "goal",
            VesselOutcome::Collision => "collision",
            VesselOutcome::OutOfBounds => "out_of_bounds",
            VesselOutcome::Timeout => "timeout",
        }
    }
}

/// One vessel's result of a [`MultiWorld::step`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VesselStep {
    /// The observation after the step; `None` for a vessel deactivated before it.
    pub observation: Option<MultiObservation>,
    /// `timestep_penalty + (d_before - d_after)` plus the collision penalty or the goal reward;
    /// 0 for a deactivated vessel.
    pub reward: f64,
    /// The authors' `done`: deactivated, or this step ended the vessel.
    pub done: bool,
    /// Why this step ended the vessel, if it did (`None` for one already deactivated).
    pub outcome: Option<VesselOutcome>,
    /// The vessel was deactivated before this step.
    pub was_deactivated: bool,
}

impl VesselStep {
    /// The authors' `info["state"]`: "normal", an outcome's string, or "deactivated after
    /// collision" / "deactivated after reaching goal" (or "... leaving the map", strict).
    pub fn info_state(&self, collision: bool, reach_goal: bool) -> &'static str {
        if self.was_deactivated {
            if collision {
                "deactivated after collision"
            } else if reach_goal {
                "deactivated after reaching goal"
            } else {
                "deactivated after leaving the map"
            }
        } else {
            match self.outcome {
                Some(o) => o.info_state(),
                None => "normal",
            }
        }
    }
}

/// A step that cannot be taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MultiStepError {
    /// `actions` must have one entry per vessel.
    WrongCount {
        /// Actions given.
        actions: usize,
        /// Vessels in the world.
        vessels: usize,
    },
    /// An active vessel was given no action.
    MissingAction {
        /// The vessel's index.
        vessel: usize,
    },
}

impl fmt::Display for MultiStepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MultiStepError::WrongCount { actions, vessels } => write!(f, "{actions} actions for {vessels} vessels"),
            MultiStepError::MissingAction { vessel } => write!(f, "vessel {vessel} is active and was given no action"),
        }
    }
}

impl std::error::Error for MultiStepError {}

/// One vessel being run.
#[derive(Clone, Debug)]
struct VesselRun {
    cfg: VesselConfig,
    hull: Hull,
    state: Kinematics,
    collision: bool,
    reach_goal: bool,
    out_of_bounds: bool,
    deactivated: bool,
    observed_obs: Vec<usize>,
    observed_objs: Vec<usize>,
}

impl VesselRun {
    fn distance_to_goal(&self) -> f64 {
        ROUNDING.squared(self.cfg.goal[0] - self.state.x, self.cfg.goal[1] - self.state.y).sqrt()
    }
}

/// A multi-vessel scenario being run: the authors' `MarineNavEnv2.reset` / `step`, plus the
/// caller-side deactivation of their loops.
#[derive(Clone, Debug)]
pub struct MultiWorld {
    mode: Mode,
    boundary: bool,
    env: MultiEnv,
    initial_velocity: InitialVelocity,
    vessels: Vec<VesselRun>,
    steps: u32,
    scratch: perception::Scratch,
}

/// A boundary was asked for in compat mode (the authors' env has none).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BoundaryNeedsStrict;

impl fmt::Display for BoundaryNeedsStrict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("the multi-vessel boundary is a strict-mode option: the authors' env has none")
    }
}

impl std::error::Error for BoundaryNeedsStrict {}

impl MultiWorld {
    /// A world running `scenario` in `mode` (no boundary), already reset.
    pub fn from_scenario(scenario: &MultiScenario, mode: Mode) -> Result<MultiWorld, InvalidMultiScenario> {
        scenario.validate()?;
        let vessels = scenario
            .vessels
            .iter()
            .map(|cfg| VesselRun {
                hull: Hull {
                    dt: cfg.dt,
                    resistance: cfg.a.iter().copied().fold(f64::NEG_INFINITY, f64::max) / cfg.max_speed,
                    max_speed: cfg.max_speed,
                },
                cfg: cfg.clone(),
                state: Kinematics::default(),
                collision: false,
                reach_goal: false,
                out_of_bounds: false,
                deactivated: false,
                observed_obs: Vec::with_capacity(scenario.env.obstacles.len()),
                observed_objs: Vec::with_capacity(scenario.vessels.len()),
            })
            .collect();
        let mut world = MultiWorld {
            mode,
            boundary: false,
            env: scenario.env.clone(),
            initial_velocity: scenario.initial_velocity.clone(),
            vessels,
            steps: 0,
            scratch: perception::Scratch::default(),
        };
        world.reset();
        Ok(world)
    }

    /// Turns the strict-mode boundary on or off; refused in compat mode.
    pub fn with_boundary(mut self, on: bool) -> Result<MultiWorld, BoundaryNeedsStrict> {
        if on && self.mode == Mode::Compat {
            return Err(BoundaryNeedsStrict);
        }
        self.boundary = on;
        Ok(self)
    }

    /// Back to the initial state: every vessel at its start with `init_theta` (as given) and
    /// `init_speed`, its initial velocity by [`InitialVelocity`] (a generated scenario's
    /// `NoFlow` becomes `WithFlow` in strict mode), flags cleared, counter 0; then the
    /// authors' `get_observations()` (which may already set `reach_goal` or `collision`).
    /// Returns the observations, one per vessel.
    pub fn reset(&mut self) -> Vec<MultiObservation> {
        self.steps = 0;
        for (i, v) in self.vessels.iter_mut().enumerate() {
            v.state = Kinematics {
                x: v.cfg.start[0],
                y: v.cfg.start[1],
                theta: v.cfg.init_theta,
                speed: v.cfg.init_speed,
                velocity: [0.0; 2],
            };
            v.state.velocity = match (&self.initial_velocity, self.mode) {
                (InitialVelocity::Given(given), _) => given.get(i).copied().unwrap_or([0.0; 2]),
                (InitialVelocity::NoFlow, Mode::Compat) => v.state.steering_plus([0.0; 2]),
                (InitialVelocity::NoFlow | InitialVelocity::WithFlow, _) => v.state.steering_plus(flow_rounded(
                    &self.env.cores,
                    self.env.core_radius,
                    v.state.x,
                    v.state.y,
                    ROUNDING,
                )),
            };
            v.collision = false;
            v.reach_goal = false;
            v.out_of_bounds = false;
            v.deactivated = false;
        }
        let mut out = vec![[0.0; N_OBS_MULTI]; self.vessels.len()];
        self.observe_all(&mut out);
        out
    }

    /// Every active vessel's perception in list order (the authors' `get_observations`).
    fn observe_all(&mut self, out: &mut [MultiObservation]) {
        for (i, slot) in out.iter_mut().enumerate() {
            if self.vessels.get(i).is_some_and(|v| !v.deactivated) {
                *slot = perception::perceive(&mut self.vessels, i, &self.env, &mut self.scratch);
            }
        }
    }

    /// One action for every vessel (`None`, or anything, for a deactivated one): the active
    /// vessels move in list order (N sub-steps each; strict: stopping at an obstacle contact),
    /// then every active vessel perceives, then rewards and ends in the authors' order: the
    /// env's 1000-action limit, collision (penalty), goal (reward). Deactivated vessels get
    /// reward 0 and `done`. The env does not deactivate: call
    /// [`MultiWorld::deactivate_finished`] after the step, as the authors' loops do.
    pub fn step(&mut self, actions: &[Option<Action>]) -> Result<Vec<VesselStep>, MultiStepError> {
        if actions.len() != self.vessels.len() {
            return Err(MultiStepError::WrongCount { actions: actions.len(), vessels: self.vessels.len() });
        }
        if let Some(vessel) = self.vessels.iter().zip(actions).position(|(v, a)| !v.deactivated && a.is_none()) {
            return Err(MultiStepError::MissingAction { vessel });
        }
        let mut rewards = vec![0.0; self.vessels.len()];
        let (cores, r0) = (&self.env.cores, self.env.core_radius);
        for (i, (v, action)) in self.vessels.iter_mut().zip(actions).enumerate() {
            let (false, Some(action)) = (v.deactivated, action) else { continue };
            let a = v.cfg.a[action.a_index()];
            let w = v.cfg.w[action.w_index()];
            let before = v.distance_to_goal();
            for _ in 0..v.cfg.n_substeps {
                let flow = flow_rounded(cores, r0, v.state.x, v.state.y, ROUNDING);
                v.state.substep(&v.hull, flow, a, w);
                if self.mode == Mode::Strict && perception::touches_obstacle(v, &self.env.obstacles) {
                    v.collision = true;
                    break;
                }
            }
            let after = v.distance_to_goal();
            // The authors' `rewards[i] = 0; += timestep_penalty; += dis_before - dis_after`.
            rewards[i] = 0.0 + self.env.timestep_penalty + (before - after);
        }
        let mut observations = vec![[0.0; N_OBS_MULTI]; self.vessels.len()];
        self.observe_all(&mut observations);
        let mut out = Vec::with_capacity(self.vessels.len());
        for ((v, reward), observation) in self.vessels.iter_mut().zip(rewards).zip(observations) {
            if v.deactivated {
                out.push(VesselStep {
                    observation: None,
                    reward: 0.0,
                    done: true,
                    outcome: None,
                    was_deactivated: true,
                });
                continue;
            }
            if self.boundary && !v.out_of_bounds {
                let (x, y) = (v.state.x, v.state.y);
                v.out_of_bounds = x < 0.0 || x > self.env.width || y < 0.0 || y > self.env.height;
            }
            // Strict's boundary first, as the single vessel's; then the authors' order.
            let (outcome, reward) = if v.out_of_bounds {
                (Some(VesselOutcome::OutOfBounds), reward)
            } else if self.steps >= MAX_EPISODE_STEPS {
                (Some(VesselOutcome::Timeout), reward)
            } else if v.collision {
                (Some(VesselOutcome::Collision), reward + self.env.collision_penalty)
            } else if v.reach_goal {
                (Some(VesselOutcome::Goal), reward + self.env.goal_reward)
            } else {
                (None, reward)
            };
            out.push(VesselStep {
                observation: Some(observation),
                reward,
                done: outcome.is_some(),
                outcome,
                was_deactivated: false,
            });
        }
        self.steps = self.steps.saturating_add(1);
        Ok(out)
    }

    /// The authors' loops after each step: every active vessel with `collision` or
    /// `reach_goal` (or, strict with the boundary, out of bounds) is deactivated. Returns how
    /// many were.
    pub fn deactivate_finished(&mut self) -> usize {
        let mut n = 0;
        for v in &mut self.vessels {
            if !v.deactivated && (v.collision || v.reach_goal || v.out_of_bounds) {
                v.deactivated = true;
                n += 1;
            }
        }
        n
    }

    /// Every vessel deactivated (the authors' `check_all_deactivated`).
    pub fn all_deactivated(&self) -> bool {
        self.vessels.iter().all(|v| v.deactivated)
    }

    /// Every vessel reached its goal (the authors' `check_all_reach_goal`: success).
    pub fn all_reached_goal(&self) -> bool {
        self.vessels.iter().all(|v| v.reach_goal)
    }

    /// The mode the world runs in.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Whether leaving the map ends a vessel (strict only).
    pub fn boundary(&self) -> bool {
        self.boundary
    }

    /// Number of vessels.
    pub fn len(&self) -> usize {
        self.vessels.len()
    }

    /// Whether there is no vessel (never, for a valid scenario).
    pub fn is_empty(&self) -> bool {
        self.vessels.is_empty()
    }

    /// Actions taken since reset (the env's `episode_timesteps`).
    pub fn step_count(&self) -> u32 {
        self.steps
    }

    /// The water.
    pub fn env(&self) -> &MultiEnv {
        &self.env
    }

    /// The read-only state of vessel `i`, if it exists.
    pub fn vessel(&self, i: usize) -> Option<VesselView<'_>> {
        self.vessels.get(i).map(|run| VesselView { run })
    }
}

/// What can be read of one vessel.
#[derive(Clone, Copy, Debug)]
pub struct VesselView<'a> {
    run: &'a VesselRun,
}

impl VesselView<'_> {
    /// Position, metres.
    pub fn position(&self) -> [f64; 2] {
        [self.run.state.x, self.run.state.y]
    }
    /// Heading, radians.
    pub fn heading(&self) -> f64 {
        self.run.state.theta
    }
    /// Forward speed, m/s.
    pub fn speed(&self) -> f64 {
        self.run.state.speed
    }
    /// Velocity over ground, world frame (the last sub-step's).
    pub fn velocity(&self) -> [f64; 2] {
        self.run.state.velocity
    }
    /// Sticky collision flag.
    pub fn collision(&self) -> bool {
        self.run.collision
    }
    /// Sticky goal flag.
    pub fn reach_goal(&self) -> bool {
        self.run.reach_goal
    }
    /// Left the map (strict with the boundary).
    pub fn out_of_bounds(&self) -> bool {
        self.run.out_of_bounds
    }
    /// Deactivated by the caller.
    pub fn deactivated(&self) -> bool {
        self.run.deactivated
    }
    /// Indices of the obstacles detected by the last perception, list order.
    pub fn observed_obstacles(&self) -> &[usize] {
        &self.run.observed_obs
    }
    /// Indices of the other vessels detected by the last perception, list order.
    pub fn observed_vessels(&self) -> &[usize] {
        &self.run.observed_objs
    }
    /// The vessel's constants, start and goal.
    pub fn config(&self) -> &VesselConfig {
        &self.run.cfg
    }
}
