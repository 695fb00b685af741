//! The multi-vessel world's own rules beyond the golden data: errors, the caller-side
//! deactivation, the perception's order and padding, vessel-vessel contact, and strict mode
//! (boundary, contact within an action, the initial velocity with the flow).

use eddy_sim::multi::{
    InitialVelocity, MultiCounts, MultiEnv, MultiScenario, MultiStepError, MultiWorld, N_OBS_MULTI, VesselConfig,
    VesselOutcome, generate_multi, multi_stream,
};
use eddy_sim::{Action, Core, Mode, Obstacle, RandomState, action};

fn vessel(start: [f64; 2], goal: [f64; 2], theta: f64, speed: f64) -> VesselConfig {
    VesselConfig { start, goal, init_theta: theta, init_speed: speed, ..VesselConfig::default() }
}

fn scenario(vessels: Vec<VesselConfig>, obstacles: Vec<Obstacle>, cores: Vec<Core>) -> MultiScenario {
    MultiScenario {
        env: MultiEnv { obstacles, cores, ..MultiEnv::default() },
        vessels,
        initial_velocity: InitialVelocity::NoFlow,
    }
}

/// No acceleration, no turn.
const AHEAD: Action = match Action::from_index(4) {
    Some(a) => a,
    None => panic!("4 is an action"),
};

#[test]
fn a_step_needs_one_action_per_active_vessel_and_fails_without_moving() {
    let s = scenario(
        vec![vessel([10.0, 10.0], [40.0, 40.0], 0.0, 1.0), vessel([30.0, 10.0], [5.0, 40.0], 0.0, 1.0)],
        vec![],
        vec![],
    );
    let mut w = MultiWorld::from_scenario(&s, Mode::Compat).unwrap();
    assert_eq!(w.step(&[Some(AHEAD)]).unwrap_err(), MultiStepError::WrongCount { actions: 1, vessels: 2 });
    assert_eq!(w.step(&[Some(AHEAD), None]).unwrap_err(), MultiStepError::MissingAction { vessel: 1 });
    assert_eq!(w.vessel(0).unwrap().position(), [10.0, 10.0], "a refused step moves nobody");
    assert_eq!(w.step_count(), 0);
    assert!(w.step(&[Some(AHEAD), Some(AHEAD)]).is_ok());
    assert_eq!(w.step_count(), 1);
}

#[test]
fn a_boundary_is_strict_only_and_ends_a_vessel_that_leaves() {
    let s = scenario(
        vec![vessel([49.5, 25.0], [5.0, 5.0], 0.0, 2.0), vessel([10.0, 25.0], [40.0, 5.0], 0.0, 0.0)],
        vec![],
        vec![],
    );
    assert!(MultiWorld::from_scenario(&s, Mode::Compat).unwrap().with_boundary(true).is_err());
    // Compat: no boundary; the vessel just goes on.
    let mut compat = MultiWorld::from_scenario(&s, Mode::Compat).unwrap();
    let r = compat.step(&[Some(AHEAD), Some(AHEAD)]).unwrap();
    assert!(compat.vessel(0).unwrap().position()[0] > 50.0);
    assert_eq!(r[0].outcome, None);
    // Strict with the boundary: out of bounds, deactivated by the caller's rule, then absent.
    let mut strict = MultiWorld::from_scenario(&s, Mode::Strict).unwrap().with_boundary(true).unwrap();
    let r = strict.step(&[Some(AHEAD), Some(AHEAD)]).unwrap();
    assert_eq!(r[0].outcome, Some(VesselOutcome::OutOfBounds));
    assert!(r[0].done && !r[1].done);
    assert_eq!(strict.deactivate_finished(), 1);
    let r = strict.step(&[None, Some(AHEAD)]).unwrap();
    assert!(r[0].was_deactivated && r[0].observation.is_none() && r[0].reward == 0.0);
    assert_eq!(r[0].info_state(false, false), "deactivated after leaving the map");
}

#[test]
fn vessels_in_contact_both_collide_and_a_deactivated_vessel_vanishes_and_stays() {
    // Two vessels 1.5 m apart (contact: 1.6), a third far away.
    let s = scenario(
        vec![
            vessel([10.0, 10.0], [40.0, 40.0], 0.0, 0.0),
            vessel([11.5, 10.0], [40.0, 10.0], 0.0, 0.0),
            vessel([20.0, 10.0], [20.0, 45.0], 0.0, 0.0),
        ],
        vec![],
        vec![],
    );
    let mut w = MultiWorld::from_scenario(&s, Mode::Compat).unwrap();
    let first = w.reset();
    assert!(w.vessel(0).unwrap().collision() && w.vessel(1).unwrap().collision(), "perception flags both");
    assert!(!w.vessel(2).unwrap().collision());
    // Vessel 2 sees both others, nearest first (vessel 1 at 8.5 m before vessel 0 at 10 m).
    assert_eq!(w.vessel(2).unwrap().observed_vessels(), &[0, 1]);
    let dynamic = &first[2][19..];
    assert!((dynamic[0].hypot(dynamic[1]) - 8.5).abs() < 1e-12 && (dynamic[4].hypot(dynamic[5]) - 10.0).abs() < 1e-12);
    assert!(dynamic[8..].iter().all(|&x| x == 0.0), "padding is zeros");
    let stop = action(1).unwrap(); // a = -0.4, no turn: stays at speed 0
    let r = w.step(&[Some(stop), Some(stop), Some(stop)]).unwrap();
    assert_eq!(r[0].outcome, Some(VesselOutcome::Collision));
    assert_eq!(r[0].reward, -1.0 + 0.0 - 50.0);
    assert_eq!(w.deactivate_finished(), 2);
    let before = w.vessel(0).unwrap().position();
    let r = w.step(&[Some(AHEAD), Some(AHEAD), Some(stop)]).unwrap();
    assert_eq!(w.vessel(0).unwrap().position(), before, "a deactivated vessel does not move");
    assert!(r[0].was_deactivated && r[1].was_deactivated);
    assert_eq!(r[0].info_state(true, false), "deactivated after collision");
    let obs = r[2].observation.unwrap();
    assert!(obs[19..].iter().all(|&x| x == 0.0), "deactivated vessels are not perceived");
    assert!(w.vessel(2).unwrap().observed_vessels().is_empty());
    assert!(!w.all_deactivated() && !w.all_reached_goal());
}

#[test]
fn obstacles_nearest_first_at_most_five_beyond_range_unseen() {
    // Seven obstacles on the x axis ahead at 3, 4, ..., 9 m, listed farthest first, and one
    // 20 m away (beyond 15 + r).
    let mut obstacles: Vec<Obstacle> =
        (3..10).rev().map(|d| Obstacle { x: 10.0 + f64::from(d) * 3.0, y: 30.0, r: 1.0 }).collect();
    obstacles.push(Obstacle { x: 10.0, y: 10.0, r: 1.0 });
    let s = scenario(vec![vessel([10.0, 30.0], [45.0, 45.0], 0.0, 0.0)], obstacles, vec![]);
    let mut w = MultiWorld::from_scenario(&s, Mode::Compat).unwrap();
    let obs = w.reset()[0];
    assert_eq!(obs.len(), N_OBS_MULTI);
    // Detected: those within 15 + 1 = 16 m (9, 12, 15 m), list order.
    assert_eq!(w.vessel(0).unwrap().observed_obstacles(), &[4, 5, 6]);
    let statics = &obs[4..19];
    let xs: Vec<f64> = statics.chunks(3).map(|e| e[0]).collect();
    assert_eq!(&xs[..3], &[9.0, 12.0, 15.0], "nearest first, robot frame (heading 0: x ahead)");
    assert_eq!(statics.chunks(3).map(|e| e[2]).collect::<Vec<_>>(), vec![1.0, 1.0, 1.0, 0.0, 0.0]);
}

#[test]
fn strict_stops_a_vessel_at_the_contact_within_its_action() {
    // At 2 m/s a vessel covers about 1 m per action (10 sub-steps of 0.1 m); the contact with
    // an obstacle of r = 0.1 at x = 11.4 begins at x = 10.5, in the action's 6th sub-step.
    let s = scenario(
        vec![vessel([10.0, 30.0], [45.0, 30.0], 0.0, 2.0)],
        vec![Obstacle { x: 11.4, y: 30.0, r: 0.1 }],
        vec![],
    );
    let mut strict = MultiWorld::from_scenario(&s, Mode::Strict).unwrap();
    let r = strict.step(&[Some(AHEAD)]).unwrap();
    assert_eq!(r[0].outcome, Some(VesselOutcome::Collision));
    let x = strict.vessel(0).unwrap().position()[0];
    assert!((10.5..10.5 + 0.11).contains(&x), "strict stops at the first sub-step in contact, x = {x}");
    let mut compat = MultiWorld::from_scenario(&s, Mode::Compat).unwrap();
    let r = compat.step(&[Some(AHEAD)]).unwrap();
    assert_eq!(r[0].outcome, Some(VesselOutcome::Collision));
    assert!(compat.vessel(0).unwrap().position()[0] > x + 0.3, "compat runs all 10 sub-steps");
}

#[test]
fn the_initial_velocity_quirk_is_compat_only() {
    let core = Core { x: 20.0, y: 20.0, clockwise: true, gamma: 2.0 * std::f64::consts::PI * 0.5 * 8.0 };
    let s = scenario(vec![vessel([15.0, 20.0], [45.0, 45.0], 0.0, 1.0)], vec![], vec![core]);
    let compat = MultiWorld::from_scenario(&s, Mode::Compat).unwrap();
    assert_eq!(compat.vessel(0).unwrap().velocity(), [1.0, 0.0], "reset(): no flow");
    let strict = MultiWorld::from_scenario(&s, Mode::Strict).unwrap();
    let v = strict.vessel(0).unwrap().velocity();
    assert!((v[1] - 8.0 * 0.5 / 5.0).abs() < 1e-12 && v[0] == 1.0, "strict: with the flow, {v:?}");
    let given = MultiScenario { initial_velocity: InitialVelocity::Given(vec![[0.25, -0.5]]), ..s };
    let w = MultiWorld::from_scenario(&given, Mode::Strict).unwrap();
    assert_eq!(w.vessel(0).unwrap().velocity(), [0.25, -0.5], "given velocities are used as is");
}

#[test]
fn bad_scenarios_are_refused_with_a_reason() {
    let mut s = scenario(vec![vessel([10.0, 10.0], [40.0, 40.0], 0.0, 1.0)], vec![], vec![]);
    s.vessels[0].init_speed = f64::NAN;
    let e = MultiWorld::from_scenario(&s, Mode::Compat).unwrap_err();
    assert!(e.to_string().contains("init_speed"), "{e}");
    let empty = scenario(vec![], vec![], vec![]);
    assert!(MultiWorld::from_scenario(&empty, Mode::Compat).unwrap_err().to_string().contains("no vessel"));
    let short = MultiScenario {
        initial_velocity: InitialVelocity::Given(vec![]),
        ..scenario(vec![vessel([10.0, 10.0], [40.0, 40.0], 0.0, 1.0)], vec![], vec![])
    };
    assert!(MultiWorld::from_scenario(&short, Mode::Compat).is_err());
}

#[test]
fn generation_is_deterministic_and_keeps_its_rules() {
    let counts = MultiCounts::evaluation_schedules();
    let a = multi_stream(7, counts.iter().copied().cycle().take(20));
    let b = multi_stream(7, counts.iter().copied().cycle().take(20));
    assert_eq!(a, b, "same seed, same scenarios");
    let c = multi_stream(8, counts.iter().copied().cycle().take(20));
    assert_ne!(a, c);
    for (s, k) in a.iter().zip(counts.iter().cycle()) {
        assert_eq!(s.vessels.len(), k.cooperative);
        for (i, v) in s.vessels.iter().enumerate() {
            assert!((v.goal[0] - v.start[0]).hypot(v.goal[1] - v.start[1]) >= k.min_start_goal_dis - 1e-12);
            for w in &s.vessels[..i] {
                assert!((w.start[0] - v.start[0]).hypot(w.start[1] - v.start[1]) > 5.0 - 1e-12);
            }
            for o in &s.env.obstacles {
                assert!((o.x - v.start[0]).hypot(o.y - v.start[1]) >= o.r + 5.0 - 1e-12);
            }
        }
    }
    // One RandomState through consecutive resets is the stream.
    let mut rs = RandomState::new(7);
    let first = generate_multi(&counts[0], &mut rs);
    assert_eq!(first.vessels, a[0].vessels);
}
