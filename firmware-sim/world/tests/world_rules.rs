//! Hand-made situations for the rules the golden episodes do not separate: termination order,
//! the time limit, strict per-sub-step contact, the vessel inside a circle, bad inputs.

use eddy_sim::{Action, Mode, Obstacle, Outcome, Scenario, World};

/// No current, given obstacles and goal, start (5, 5), standing still.
fn scenario(obstacles: &[(f64, f64, f64)], goal: [f64; 2], boundary: bool) -> Scenario {
    let mut s = Scenario::default();
    s.env.goal = goal;
    s.env.obstacles = obstacles.iter().map(|&(x, y, r)| Obstacle { x, y, r }).collect();
    s.set_boundary = boundary;
    s
}

const HOLD: Action = Action::ALL[4]; // a = 0, w = 0

#[test]
fn timeout_comes_with_the_1001st_action() {
    let s = scenario(&[], [45.0, 45.0], true);
    let mut world = World::from_scenario(&s, Mode::Compat).unwrap();
    for k in 1..=1000 {
        let step = world.step(HOLD);
        assert_eq!(step.outcome, None, "action {k}");
        assert_eq!(step.reward, -1.0);
    }
    assert_eq!(world.step_count(), eddy_sim::MAX_EPISODE_STEPS);
    let step = world.step(HOLD);
    assert_eq!(step.outcome, Some(Outcome::Timeout));
    assert!(step.truncated && !step.terminated && step.done());
    assert_eq!(step.info_state(), "too long episode");
    assert_eq!(step.reward, -1.0, "no penalty on timeout");
}

#[test]
fn collision_is_checked_before_the_goal() {
    // At (19.5, 20): 0.5 m from the goal and 1.5 m from an r = 1 obstacle (contact at 1.8).
    let s = scenario(&[(21.0, 20.0, 1.0)], [20.0, 20.0], false);
    for mode in [Mode::Compat, Mode::Strict] {
        let mut world = World::from_scenario(&s, mode).unwrap();
        world.set_vessel_state(19.5, 20.0, 0.0, 0.0).unwrap();
        assert!(world.goal_reached() && world.in_collision());
        let step = world.step(HOLD);
        assert_eq!(step.outcome, Some(Outcome::Collision), "{mode:?}");
        assert_eq!(step.reward, -1.0 - 50.0);
    }
}

#[test]
fn out_of_bounds_is_checked_before_collision_and_only_with_the_flag() {
    let s = scenario(&[(0.5, 10.0, 1.0)], [45.0, 45.0], true);
    let mut world = World::from_scenario(&s, Mode::Compat).unwrap();
    world.set_vessel_state(-0.1, 10.0, 0.0, 0.0).unwrap();
    let step = world.step(HOLD);
    assert_eq!(step.outcome, Some(Outcome::OutOfBounds));
    assert_eq!(step.info_state(), "out of boundary");
    assert!(step.terminated && !step.truncated);
    assert_eq!(step.reward, -1.0, "no penalty for leaving the map");

    world.set_boundary(false);
    world.set_vessel_state(-0.1, 10.0, 0.0, 0.0).unwrap();
    assert_eq!(world.step(HOLD).outcome, Some(Outcome::Collision));
}

#[test]
fn goal_reward() {
    let s = scenario(&[], [10.0, 10.0], true);
    let mut world = World::from_scenario(&s, Mode::Compat).unwrap();
    world.set_vessel_state(8.5, 10.0, 0.0, 0.0).unwrap();
    let step = world.step(HOLD);
    assert_eq!(step.outcome, Some(Outcome::Goal));
    assert_eq!(step.reward, -1.0 + 100.0);
}

#[test]
fn strict_catches_contact_between_the_end_points_of_an_action() {
    // Contact distance 0.05 + 0.8 = 0.85. From full speed the vessel runs 1.83 m in the 10
    // sub-steps (speed decays by 2 % per sub-step) and passes the obstacle: 0.95 m away at the
    // start, 0.75 m after the first sub-step, 0.88 m beyond it at the end.
    let s = scenario(&[(10.95, 10.0, 0.05)], [45.0, 45.0], false);

    let mut compat = World::from_scenario(&s, Mode::Compat).unwrap();
    compat.set_vessel_state(10.0, 10.0, 0.0, 2.0).unwrap();
    let step = compat.step(HOLD);
    assert_eq!(step.outcome, None, "compat only looks after the N sub-steps");
    assert_eq!(compat.last_action_trajectory().len(), 10);
    assert!((compat.position()[0] - 11.829).abs() < 1e-3);

    let mut strict = World::from_scenario(&s, Mode::Strict).unwrap();
    strict.set_vessel_state(10.0, 10.0, 0.0, 2.0).unwrap();
    let step = strict.step(HOLD);
    assert_eq!(step.outcome, Some(Outcome::Collision));
    assert_eq!(strict.last_action_trajectory().len(), 1, "stops at the contact sub-step");
    assert_eq!(strict.position(), [10.2, 10.0]);
}

#[test]
fn strict_tests_every_obstacle_compat_only_the_nearest_centre() {
    // The golden special case collision_nearest_centre_quirk, restated.
    let s = scenario(&[(20.0, 20.0, 1.0), (24.5, 20.0, 3.0)], [45.0, 45.0], false);
    let mut compat = World::from_scenario(&s, Mode::Compat).unwrap();
    compat.set_vessel_state(22.2, 22.2, 0.0, 0.0).unwrap();
    assert!(!compat.in_collision());
    let mut strict = World::from_scenario(&s, Mode::Strict).unwrap();
    strict.set_vessel_state(22.2, 22.2, 0.0, 0.0).unwrap();
    assert!(strict.in_collision());
}

#[test]
fn vessel_inside_a_circle() {
    // At (19, 20) inside the r = 3 circle around (20, 20), heading 0: the straight-ahead
    // beam's line meets the circle at x = 17 (2 m, behind) and x = 23 (4 m, ahead).
    let s = scenario(&[(20.0, 20.0, 3.0)], [45.0, 45.0], false);
    let mut compat = World::from_scenario(&s, Mode::Compat).unwrap();
    compat.set_vessel_state(19.0, 20.0, 0.0, 0.0).unwrap();
    assert_eq!(compat.sonar_scan()[5], None, "the nearer intersection is behind: no return");
    let obs = compat.observation();
    assert_eq!((obs[14], obs[15]), (0.0, 0.0));

    let mut strict = World::from_scenario(&s, Mode::Strict).unwrap();
    strict.set_vessel_state(19.0, 20.0, 0.0, 0.0).unwrap();
    let hit = strict.sonar_scan()[5].expect("the exit point ahead");
    assert_eq!(hit.distance, 4.0);
    let obs = strict.observation();
    assert!((obs[14] - 4.0).abs() < 1e-12 && obs[15].abs() < 1e-12);
}

#[test]
fn bad_inputs_are_errors() {
    assert_eq!(eddy_sim::action::action(9).unwrap_err().to_string(), "action index 9 is out of range (expected 0..9)");
    let s = scenario(&[], [45.0, 45.0], false);
    let mut world = World::from_scenario(&s, Mode::Compat).unwrap();
    let err = world.set_vessel_state(f64::NAN, 1.0, 0.0, 0.0).unwrap_err();
    assert_eq!(err.to_string(), "vessel x = NaN is not allowed (must be finite)");
    let err = world.set_vessel_state(1.0, 1.0, 0.0, -1.0).unwrap_err();
    assert_eq!(err.to_string(), "vessel speed = -1 is not allowed (must be finite and >= 0)");

    let mut bad = s.clone();
    bad.robot.dt = 0.0;
    let err = World::from_scenario(&bad, Mode::Compat).unwrap_err();
    assert_eq!(err.to_string(), "robot.dt: must be finite and > 0, is 0");
}

#[test]
fn reset_restores_the_initial_state() {
    let mut s = scenario(&[(20.0, 20.0, 2.0)], [45.0, 45.0], false);
    s.env.cores.push(eddy_sim::Core { x: 30.0, y: 12.0, clockwise: true, gamma: 25.0 });
    s.robot.init_speed = 1.0;
    let mut world = World::from_scenario(&s, Mode::Compat).unwrap();
    let first = world.observation();
    let start = (world.position(), world.heading(), world.speed(), world.velocity());
    for a in [8, 8, 2, 5] {
        world.step(eddy_sim::action::action(a).unwrap());
    }
    assert_eq!(world.reset(), first);
    assert_eq!((world.position(), world.heading(), world.speed(), world.velocity()), start);
    assert_eq!(world.step_count(), 0);
    assert!(world.last_action_trajectory().is_empty());

    let other = scenario(&[], [30.0, 30.0], true);
    let obs = world.reset_to(&other).unwrap();
    assert_eq!(world.goal(), [30.0, 30.0]);
    assert!(world.boundary());
    assert_eq!(obs, World::from_scenario(&other, Mode::Compat).unwrap().observation());
}
