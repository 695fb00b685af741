//! The simulated world, in the order the data flows through one action: the current
//! ([`flow_at`]), the vessel's sub-steps, the sonar ([`World::sonar_scan`]), the observation,
//! then reward and termination ([`World::step`]). All arithmetic is f64.

mod flow;
mod sonar;
pub(crate) mod vessel;

use core::fmt;

pub use flow::flow_at;
pub(crate) use flow::{Rounding, flow_rounded, numpy_norm};
pub use sonar::{SonarHit, VERTICAL_TOLERANCE};

use crate::action::Action;
use crate::scenario::{Core, EnvConfig, InvalidScenario, N_BEAMS, Obstacle, RobotConfig, Scenario};
use sonar::Pose;
use vessel::{Hull, Kinematics};

/// Number of values in an observation: velocity (2), goal (2), 11 sonar points (22).
pub const N_OBS: usize = 4 + 2 * N_BEAMS;

/// The authors' episode limit: the action that finds the counter at this value (the 1001st)
/// ends with [`Outcome::Timeout`]. Evaluation loops (the paper's protocol) stop after 1000
/// actions themselves and record the last state as "normal"; see [`World::step`].
pub const MAX_EPISODE_STEPS: u32 = 1000;

/// `[velocity (2), goal (2), 11 sonar points (22)]`, all in the robot frame (x forward,
/// y to the left); a beam without reflection is `(0, 0)`.
pub type Observation = [f64; N_OBS];

/// Which semantics the world follows where the authors' simulator is questionable.
///
/// Every difference between the two modes:
///
/// | | `Compat` (the authors' code, needed for the golden data and the paper's numbers) | `Strict` (physically correct) |
/// |---|---|---|
/// | sonar search | per beam, obstacles in list order; once the beam has a reflection, the first later obstacle whose hit is not closer ends the search (`break`), so a closer obstacle later in the list can be missed | the nearest hit over all obstacles |
/// | sonar geometry | the beam's infinite line `y = y0 + tan(angle) (x - x0)` meets the circle; the nearer of the two intersections is kept, then dropped if behind the vessel or beyond range | the ray from the vessel: the first intersection at distance `t >= 0`, dropped beyond range |
/// | near-vertical beams | within 1e-3 rad of pi/2 or 3 pi/2 (beam angle `theta + rel`, not wrapped) the beam is taken as the exact vertical `x = x0` (up to 6 cm off) | no special case |
/// | vessel inside a circle | the nearer intersection may be the one behind: that obstacle gives no reflection although the exit point ahead is in range | the exit point ahead is the reflection |
/// | collision test | only the obstacle whose centre is nearest: `distance <= r + robot r` | any obstacle within `r + robot r` |
/// | collision timing | checked once, after the N sub-steps (a fast vessel can pass through an obstacle) | checked after every sub-step; the action ends at the sub-step of contact (the remaining sub-steps do not run, the vessel stays at the contact position) |
///
/// The same in both modes: the flow (sum of all cores in order of increasing distance, zero
/// contribution from a core at distance exactly 0), the sub-step kinematics, the observation
/// layout and robot-frame transform, the reward, the termination order (out of bounds ->
/// time limit -> collision -> goal), out-of-bounds and goal tested after the action only,
/// the 1000-action limit.
///
/// Rounding, in both modes, follows the authors' numpy code: norms are `sqrt(fma(y, y, x x))`
/// (BLAS `ddot`), 2x2 matrix products use FMA, the robot frame is `R^T p + (-R^T) X`, and the
/// flow terms are added nearest core first. On `golden_env.json` the compat vessel state,
/// velocity, reward, sub-step trajectory and flow are bit-identical; sonar points differ where
/// the authors' `np.tan` is 1 or 2 ulp off the correctly rounded tangent this crate uses, which
/// the line formula amplifies near vertical beams (at most 1.6e-10 m in the golden data).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Mode {
    /// The authors' semantics, to the operation (the default, so that results compare with
    /// the paper's tables).
    #[default]
    Compat,
    /// The physically correct semantics.
    Strict,
}

impl Mode {
    /// `compat` or `strict` (the CLIs' `--mode`, the JSON, Python's `mode=`).
    pub fn name(self) -> &'static str {
        match self {
            Mode::Compat => "compat",
            Mode::Strict => "strict",
        }
    }

    /// The mode [`Mode::name`] names, if any.
    pub fn from_name(name: &str) -> Option<Mode> {
        [Mode::Compat, Mode::Strict].into_iter().find(|m| m.name() == name)
    }
}

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Outcome {
    /// Within `goal_dis` of the goal.
    Goal,
    /// In contact with an obstacle.
    Collision,
    /// Outside the map with the boundary flag on.
    OutOfBounds,
    /// The 1000-action limit (the authors' "too long episode").
    Timeout,
}

impl Outcome {
    /// The authors' `info["state"]` string for this outcome.
    pub const fn info_state(self) -> &'static str {
        match self {
            Outcome::Goal => "reach goal",
            Outcome::Collision => "collision",
            Outcome::OutOfBounds => "out of boundary",
            Outcome::Timeout => "too long episode",
        }
    }
}

/// The result of one action, Gymnasium style.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The observation after the action.
    pub observation: Observation,
    /// `timestep_penalty + (d_before - d_after)`, plus the collision penalty or goal reward.
    pub reward: f64,
    /// The episode ended in a terminal state: goal, collision or out of bounds.
    pub terminated: bool,
    /// The episode was cut by the time limit ([`Outcome::Timeout`]).
    pub truncated: bool,
    /// Why the episode ended, if it did.
    pub outcome: Option<Outcome>,
}

impl Step {
    /// `terminated || truncated` (the authors' `done`).
    pub const fn done(&self) -> bool {
        self.terminated || self.truncated
    }

    /// The authors' `info["state"]`: the outcome's string, or "normal".
    pub const fn info_state(&self) -> &'static str {
        match self.outcome {
            Some(o) => o.info_state(),
            None => "normal",
        }
    }
}

/// A vessel state that cannot be set (a non-finite number or a negative speed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InvalidState {
    /// The offending quantity: "x", "y", "theta" or "speed".
    pub field: &'static str,
    /// Its value.
    pub value: f64,
}

impl fmt::Display for InvalidState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "vessel {} = {} is not allowed (must be finite", self.field, self.value)?;
        if self.field == "speed" {
            write!(f, " and >= 0")?;
        }
        write!(f, ")")
    }
}

impl std::error::Error for InvalidState {}

/// One scenario being run: the truth (flow field, obstacles, vessel state) and the
/// Gymnasium-style `reset` / `step`.
#[derive(Clone, Debug)]
pub struct World {
    mode: Mode,
    env: EnvConfig,
    robot: RobotConfig,
    set_boundary: bool,
    hull: Hull,
    rel_angles: [f64; N_BEAMS],
    vessel: Kinematics,
    steps: u32,
    substeps: Vec<[f64; 2]>,
}

impl World {
    /// A world running `scenario` in `mode`, already reset (see [`World::observation`] for the
    /// first observation, or call [`World::reset`]).
    pub fn from_scenario(scenario: &Scenario, mode: Mode) -> Result<World, InvalidScenario> {
        scenario.validate()?;
        let robot = scenario.robot;
        let mut world = World {
            mode,
            env: scenario.env.clone(),
            robot,
            set_boundary: scenario.set_boundary,
            hull: Hull {
                dt: robot.dt,
                resistance: robot.a.iter().copied().fold(f64::NEG_INFINITY, f64::max) / robot.max_speed,
                max_speed: robot.max_speed,
            },
            rel_angles: sonar::beam_angles(robot.sonar.angle),
            vessel: Kinematics::default(),
            steps: 0,
            substeps: Vec::with_capacity(robot.n_substeps as usize),
        };
        world.reset();
        Ok(world)
    }

    /// Back to the scenario's initial state (the authors' `reset_robot` with their state):
    /// the start position, `init_theta` as given (not wrapped), `init_speed`, velocity =
    /// steering velocity + flow at the start, step counter 0. Returns the first observation.
    pub fn reset(&mut self) -> Observation {
        self.vessel = Kinematics {
            x: self.env.start[0],
            y: self.env.start[1],
            theta: self.robot.init_theta,
            speed: self.robot.init_speed,
            velocity: [0.0; 2],
        };
        self.vessel.velocity = self.steering_plus_flow();
        self.steps = 0;
        self.substeps.clear();
        self.observation()
    }

    /// Runs another scenario, in this world's mode, from its initial state; returns the first
    /// observation. On error the world is unchanged.
    pub fn reset_to(&mut self, scenario: &Scenario) -> Result<Observation, InvalidScenario> {
        *self = World::from_scenario(scenario, self.mode)?;
        Ok(self.observation())
    }

    // -------------------------------------------------------------------------------
    // Flow and kinematics.
    // -------------------------------------------------------------------------------

    /// The current (m/s, world frame) at `(x, y)`; see [`flow_at`].
    pub fn flow_at(&self, x: f64, y: f64) -> [f64; 2] {
        flow_at(&self.env.cores, self.env.core_radius, x, y)
    }

    fn steering_plus_flow(&self) -> [f64; 2] {
        self.vessel.steering_plus(self.flow_at(self.vessel.x, self.vessel.y))
    }

    // -------------------------------------------------------------------------------
    // Sensing.
    // -------------------------------------------------------------------------------

    /// The 11 beams' reflections in beam order (rightmost first), world frame; `None` where a
    /// beam has none. Compat or strict search by the world's mode.
    pub fn sonar_scan(&self) -> [Option<SonarHit>; N_BEAMS] {
        let pose = Pose { x: self.vessel.x, y: self.vessel.y, theta: self.vessel.theta };
        let range = self.robot.sonar.range;
        let beam: sonar::Beam = match self.mode {
            Mode::Compat => sonar::compat_beam,
            Mode::Strict => sonar::strict_beam,
        };
        sonar::scan(beam, &pose, &self.env.obstacles, &self.rel_angles, range)
    }

    /// The observation of the current state: velocity, goal and sonar points in the robot
    /// frame.
    ///
    /// Rounded as the authors round it: their transform is `R^T p + t` with `t = (-R^T) X`
    /// (not `R^T (p - X)`), and each 2x2 matrix-vector product goes through BLAS, whose dot
    /// products contract to a fused multiply-add. Both choices are needed for the golden
    /// observations to match bit for bit.
    pub fn observation(&self) -> Observation {
        let frame = self.vessel.frame(Rounding::Fused);
        let mut obs = [0.0; N_OBS];
        let v = frame.vector(self.vessel.velocity);
        obs[0] = v[0];
        obs[1] = v[1];
        let g = frame.point(self.env.goal);
        obs[2] = g[0];
        obs[3] = g[1];
        for (i, hit) in self.sonar_scan().iter().enumerate() {
            if let Some(hit) = hit {
                let p = frame.point(hit.point);
                obs[4 + 2 * i] = p[0];
                obs[5 + 2 * i] = p[1];
            }
        }
        obs
    }

    // -------------------------------------------------------------------------------
    // Events.
    // -------------------------------------------------------------------------------

    /// Whether the vessel touches an obstacle by the world's mode: compat tests only the
    /// obstacle with the nearest centre, strict tests all (both `distance <= r + robot r`).
    pub fn in_collision(&self) -> bool {
        match self.mode {
            Mode::Compat => self.nearest_obstacle_contact(),
            Mode::Strict => self.any_obstacle_contact(),
        }
    }

    fn nearest_obstacle_contact(&self) -> bool {
        let mut nearest: Option<(f64, &Obstacle)> = None;
        for o in &self.env.obstacles {
            let dx = self.vessel.x - o.x;
            let dy = self.vessel.y - o.y;
            let d2 = dx * dx + dy * dy;
            if nearest.is_none_or(|(best, _)| d2 < best) {
                nearest = Some((d2, o));
            }
        }
        nearest.is_some_and(|(d2, o)| d2.sqrt() <= o.r + self.robot.r)
    }

    fn any_obstacle_contact(&self) -> bool {
        self.env.obstacles.iter().any(|o| {
            let dx = self.vessel.x - o.x;
            let dy = self.vessel.y - o.y;
            (dx * dx + dy * dy).sqrt() <= o.r + self.robot.r
        })
    }

    /// Distance from the vessel to the goal, metres.
    pub fn distance_to_goal(&self) -> f64 {
        numpy_norm(self.env.goal[0] - self.vessel.x, self.env.goal[1] - self.vessel.y)
    }

    /// Whether the vessel is within `goal_dis` of the goal.
    pub fn goal_reached(&self) -> bool {
        self.distance_to_goal() <= self.env.goal_dis
    }

    /// Whether the vessel is outside `[0, width] x [0, height]` (whatever the boundary flag).
    pub fn out_of_bounds(&self) -> bool {
        let [x, y] = self.position();
        x < 0.0 || x > self.env.width || y < 0.0 || y > self.env.height
    }

    // -------------------------------------------------------------------------------
    // The action.
    // -------------------------------------------------------------------------------

    /// Runs one action: N sub-steps (strict: fewer if contact happens earlier), then the
    /// observation, the reward and the checks in the authors' order:
    ///
    /// 1. boundary flag on and outside the map -> [`Outcome::OutOfBounds`], no penalty;
    /// 2. the step counter (0 at reset, incremented after these checks) is already
    ///    [`MAX_EPISODE_STEPS`] -> [`Outcome::Timeout`], no penalty, `truncated`;
    /// 3. collision ([`World::in_collision`]) -> [`Outcome::Collision`], collision penalty;
    /// 4. within `goal_dis` of the goal -> [`Outcome::Goal`], goal reward.
    ///
    /// So Timeout comes with the 1001st action, as in the authors' env. A loop that allows at
    /// most 1000 actions (the paper's evaluation) stops when [`World::step_count`] reaches
    /// [`MAX_EPISODE_STEPS`] and counts a timeout itself.
    ///
    /// Stepping after the episode ended keeps simulating, as the authors' env does.
    pub fn step(&mut self, action: Action) -> Step {
        let a = self.robot.a[action.a_index()];
        let w = self.robot.w[action.w_index()];
        let d_before = self.distance_to_goal();
        self.substeps.clear();
        for _ in 0..self.robot.n_substeps {
            let flow = self.flow_at(self.vessel.x, self.vessel.y);
            self.vessel.substep(&self.hull, flow, a, w);
            self.substeps.push(self.position());
            if self.mode == Mode::Strict && self.any_obstacle_contact() {
                break;
            }
        }
        let d_after = self.distance_to_goal();
        let observation = self.observation();
        let mut reward = self.env.timestep_penalty + (d_before - d_after);

        let outcome = if self.set_boundary && self.out_of_bounds() {
            Some(Outcome::OutOfBounds)
        } else if self.steps >= MAX_EPISODE_STEPS {
            Some(Outcome::Timeout)
        } else if self.in_collision() {
            reward += self.env.collision_penalty;
            Some(Outcome::Collision)
        } else if self.goal_reached() {
            reward += self.env.goal_reward;
            Some(Outcome::Goal)
        } else {
            None
        };
        self.steps = self.steps.saturating_add(1);

        Step {
            observation,
            reward,
            terminated: matches!(outcome, Some(Outcome::Goal | Outcome::Collision | Outcome::OutOfBounds)),
            truncated: outcome == Some(Outcome::Timeout),
            outcome,
        }
    }

    /// Puts the vessel at `(x, y)` with heading `theta` (used as given, not wrapped) and
    /// forward speed `speed`; velocity = steering velocity + flow there. The step counter is
    /// kept. For hand-made test states (the golden `special_cases`).
    pub fn set_vessel_state(&mut self, x: f64, y: f64, theta: f64, speed: f64) -> Result<(), InvalidState> {
        for (field, value) in [("x", x), ("y", y), ("theta", theta), ("speed", speed)] {
            if !value.is_finite() || (field == "speed" && value < 0.0) {
                return Err(InvalidState { field, value });
            }
        }
        self.vessel = Kinematics { x, y, theta, speed, velocity: [0.0; 2] };
        self.vessel.velocity = self.steering_plus_flow();
        Ok(())
    }

    /// Turns the boundary rule on or off (the authors' `env.set_boundary`).
    pub fn set_boundary(&mut self, on: bool) {
        self.set_boundary = on;
    }

    // -------------------------------------------------------------------------------
    // Read-only truth for the harness.
    // -------------------------------------------------------------------------------

    /// The mode the world runs in.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Whether leaving the map ends the episode.
    pub fn boundary(&self) -> bool {
        self.set_boundary
    }

    /// Vessel position `(x, y)`, metres.
    pub fn position(&self) -> [f64; 2] {
        [self.vessel.x, self.vessel.y]
    }

    /// Vessel heading, radians: `[0, 2 pi)` after the first sub-step; at reset the
    /// scenario's `init_theta` as given.
    pub fn heading(&self) -> f64 {
        self.vessel.theta
    }

    /// Forward (steering) speed in `[0, max_speed]`, m/s.
    pub fn speed(&self) -> f64 {
        self.vessel.speed
    }

    /// Velocity over ground (steering + flow), world frame, m/s: the one of the last sub-step,
    /// computed before that sub-step's move.
    pub fn velocity(&self) -> [f64; 2] {
        self.vessel.velocity
    }

    /// Actions taken since reset (the authors' `episode_timesteps`).
    pub fn step_count(&self) -> u32 {
        self.steps
    }

    /// The positions after each sub-step of the last action (N of them; fewer in strict mode
    /// after a contact). Empty after reset.
    pub fn last_action_trajectory(&self) -> &[[f64; 2]] {
        &self.substeps
    }

    /// The environment being run (cores, obstacles, start, goal, constants).
    pub fn env(&self) -> &EnvConfig {
        &self.env
    }

    /// The vessel constants.
    pub fn robot(&self) -> &RobotConfig {
        &self.robot
    }

    /// The vortex cores.
    pub fn cores(&self) -> &[Core] {
        &self.env.cores
    }

    /// The obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.env.obstacles
    }

    /// The goal position.
    pub fn goal(&self) -> [f64; 2] {
        self.env.goal
    }
}
