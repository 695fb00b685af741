//! One vessel's motion and frame, shared by the single-vessel [`World`](super::World) and the
//! multi-vessel [`MultiWorld`](crate::multi::MultiWorld): the authors' sub-step (their
//! `Robot.update_state`, the same code in both of their repositories) and their world ->
//! robot transform, rounded as numpy rounds them.

use core::f64::consts::TAU;

use super::flow::Rounding;

/// Position, heading, forward speed and velocity over ground of one vessel.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Kinematics {
    pub x: f64,
    pub y: f64,
    /// Heading, radians: `[0, 2 pi)` after the first sub-step; at reset as the scenario gives it.
    pub theta: f64,
    /// Forward (steering) speed, `[0, max_speed]`.
    pub speed: f64,
    /// Steering velocity + flow, world frame: the one of the last sub-step, computed before
    /// its move.
    pub velocity: [f64; 2],
}

/// The constants of a hull that the sub-step needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Hull {
    /// Sub-step length, seconds.
    pub dt: f64,
    /// Water resistance `max(a) / max_speed`.
    pub resistance: f64,
    pub max_speed: f64,
}

impl Kinematics {
    /// `speed * (cos theta, sin theta) + flow` (the authors' `update_velocity`).
    pub fn steering_plus(&self, flow: [f64; 2]) -> [f64; 2] {
        [self.speed * self.theta.cos() + flow[0], self.speed * self.theta.sin() + flow[1]]
    }

    /// One sub-step in the authors' order: the velocity from the state before the move and
    /// `flow` (the current at the position before the move), the move, then speed (clipped
    /// to `[0, max_speed]`) and heading (wrapped to `[0, 2 pi)` by their while loops).
    pub fn substep(&mut self, hull: &Hull, flow: [f64; 2], a: f64, w: f64) {
        let dt = hull.dt;
        self.velocity = self.steering_plus(flow);
        self.x += self.velocity[0] * dt;
        self.y += self.velocity[1] * dt;
        self.speed += (a - hull.resistance * self.speed) * dt;
        self.speed = self.speed.clamp(0.0, hull.max_speed);
        self.theta += w * dt;
        // Beyond a few turns the loops below take unbounded time (at 1e20 rad, `theta - TAU`
        // is `theta`: forever), so a scenario's huge `init_theta` or turn rate is reduced
        // first. Within 64 turns the authors' loops run unchanged, bit for bit.
        if self.theta.abs() >= 64.0 * TAU {
            self.theta = self.theta.rem_euclid(TAU);
        }
        while self.theta < 0.0 {
            self.theta += TAU;
        }
        while self.theta >= TAU {
            self.theta -= TAU;
        }
    }

    /// The world -> robot transform at this pose, its products rounded `rounding`'s way.
    pub fn frame(&self, rounding: Rounding) -> RobotFrame {
        RobotFrame::new(self.x, self.y, self.theta, rounding)
    }
}

/// The world -> robot transform of a pose, rounded as the authors round it: `R^T p + t` with
/// `t = (-R^T) X` (not `R^T (p - X)`), each 2x2 matrix-vector product through numpy's BLAS
/// ([`Rounding`]: fused for the single-vessel reference data, plain for the multi-vessel
/// one). Both choices are needed for the golden observations to match bit for bit.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RobotFrame {
    r_rw: [[f64; 2]; 2],
    t: [f64; 2],
    rounding: Rounding,
}

fn mat(m: [[f64; 2]; 2], p: [f64; 2], rounding: Rounding) -> [f64; 2] {
    [rounding.dot(m[0], p), rounding.dot(m[1], p)]
}

impl RobotFrame {
    pub fn new(x: f64, y: f64, theta: f64, rounding: Rounding) -> RobotFrame {
        let (s, c) = theta.sin_cos();
        RobotFrame { r_rw: [[c, s], [-s, c]], t: mat([[-c, -s], [s, -c]], [x, y], rounding), rounding }
    }

    /// A world point in the robot frame.
    pub fn point(&self, p: [f64; 2]) -> [f64; 2] {
        let q = mat(self.r_rw, p, self.rounding);
        [q[0] + self.t[0], q[1] + self.t[1]]
    }

    /// A world vector (a velocity) in the robot frame.
    pub fn vector(&self, v: [f64; 2]) -> [f64; 2] {
        mat(self.r_rw, v, self.rounding)
    }
}
