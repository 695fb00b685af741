//! Simulator invariants on inputs `properties.rs` does not reach: hand-made scenarios that
//! ignore the placement rules (overlapping cores and obstacles, obstacles on the start, any
//! start and goal, unwrapped initial headings), the paper-protocol scenarios themselves,
//! arbitrary vessel states (inside obstacles, on near-vertical beams), and regression tests
//! for the faults the reliability work found (`RELIABILITY.md`).
//!
//! After every action: forward speed in [0, max_speed] = [0, 2], heading in [0, 2 pi), the
//! observation, velocity and reward finite, every sonar distance at most the 10 m range,
//! the flow finite everywhere (core centres included), and the energy of the action in
//! {0, 1, 2}.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_6, PI, TAU};

use eddy_sim::scenario::MAX_SUBSTEPS;
use eddy_sim::scenario_file::{load_scenario_list, parse_scenarios, scenario_list_to_string};
use eddy_sim::{Action, Core, Mode, N_BEAMS, Obstacle, Scenario, ScenarioSet, World, flow_at};
use proptest::prelude::*;

const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/reference");

fn protocol(n: u32) -> &'static [Scenario] {
    static SETS: std::sync::OnceLock<[Vec<Scenario>; 2]> = std::sync::OnceLock::new();
    let sets = SETS.get_or_init(|| {
        [1, 2].map(|n| {
            load_scenario_list(format!("{REFERENCE}/paper_protocol/scenarios_tc{n}.json"))
                .unwrap_or_else(|e| panic!("{e}"))
                .scenarios
        })
    });
    &sets[n as usize - 1]
}

/// Every invariant of the state after an action.
fn check_after_step(world: &World, step: &eddy_sim::Step, action: Action) -> Result<(), TestCaseError> {
    let max_speed = world.robot().max_speed;
    prop_assert_eq!(max_speed, 2.0);
    let speed = world.speed();
    prop_assert!((0.0..=max_speed).contains(&speed), "speed {}", speed);
    let heading = world.heading();
    prop_assert!((0.0..TAU).contains(&heading), "heading {}", heading);
    prop_assert!(step.observation.iter().all(|v| v.is_finite()), "observation {:?}", step.observation);
    prop_assert!(world.velocity().iter().all(|v| v.is_finite()));
    prop_assert!(step.reward.is_finite());
    prop_assert!([0, 1, 2].contains(&action.energy()));
    let range = world.robot().sonar.range;
    prop_assert_eq!(range, 10.0);
    for hit in world.sonar_scan().iter().flatten() {
        prop_assert!(hit.distance >= 0.0 && hit.distance <= range, "sonar {} m", hit.distance);
    }
    for i in 0..N_BEAMS {
        let (x, y) = (step.observation[4 + 2 * i], step.observation[5 + 2 * i]);
        prop_assert!((x * x + y * y).sqrt() <= range + 1e-9, "beam {} at {} m", i, (x * x + y * y).sqrt());
    }
    let [x, y] = world.position();
    let flow = world.flow_at(x, y);
    prop_assert!(flow[0].is_finite() && flow[1].is_finite());
    Ok(())
}

fn run_actions(world: &mut World, actions: &[usize]) -> Result<(), TestCaseError> {
    for &a in actions {
        let action = eddy_sim::action::action(a).unwrap();
        let step = world.step(action);
        check_after_step(world, &step, action)?;
    }
    Ok(())
}

/// A scenario that passes `validate` but not the placement rules.
fn wild_scenario() -> impl Strategy<Value = Scenario> {
    let core = (-10.0f64..60.0, -10.0f64..60.0, any::<bool>(), prop_oneof![Just(0.0), 0.0f64..60.0])
        .prop_map(|(x, y, clockwise, gamma)| Core { x, y, clockwise, gamma });
    let obstacle = (-10.0f64..60.0, -10.0f64..60.0, 0.05f64..8.0).prop_map(|(x, y, r)| Obstacle { x, y, r });
    (
        prop::collection::vec(core, 0..12),
        0.1f64..3.0,
        prop::collection::vec(obstacle, 0..40),
        prop::array::uniform2(0.0f64..50.0),
        prop::array::uniform2(0.0f64..50.0),
        1u32..=20,
        prop_oneof![-50.0f64..50.0, Just(-TAU), Just(TAU), Just(-1e-300), Just(7.0 * TAU)],
        0.0f64..=2.0,
        any::<bool>(),
    )
        .prop_map(|(cores, core_radius, obstacles, start, goal, n, init_theta, init_speed, boundary)| {
            let mut s = Scenario::default();
            s.env.cores = cores;
            s.env.core_radius = core_radius;
            s.env.obstacles = obstacles;
            s.env.start = start;
            s.env.goal = goal;
            s.robot.n_substeps = n;
            s.robot.init_theta = init_theta;
            s.robot.init_speed = init_speed;
            s.set_boundary = boundary;
            s
        })
}

/// Headings that stress the sonar's branches: near-vertical beams (the compat branch is
/// within 1e-3 rad of pi/2 and 3 pi/2), exact multiples of pi/2, any angle.
fn heading() -> impl Strategy<Value = f64> {
    let rel = (0..N_BEAMS).prop_map(|i| -PI / 3.0 + i as f64 * PI / 15.0);
    prop_oneof![
        0.0f64..TAU,
        (rel.clone(), prop_oneof![Just(0.0), Just(1e-3), Just(-1e-3), Just(0.999e-3), Just(1e-12)])
            .prop_map(|(r, e)| FRAC_PI_2 - r + e),
        (rel, prop_oneof![Just(0.0), Just(1e-3), Just(-1e-3)]).prop_map(|(r, e)| 3.0 * FRAC_PI_2 - r + e),
        (0..8).prop_map(|k| f64::from(k) * FRAC_PI_2),
        -1e3f64..1e3,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn wild_scenarios_keep_every_invariant(
        s in wild_scenario(),
        strict in any::<bool>(),
        actions in prop::collection::vec(0usize..9, 1..60),
    ) {
        prop_assert!(s.validate().is_ok());
        let mode = if strict { Mode::Strict } else { Mode::Compat };
        let mut world = World::from_scenario(&s, mode).unwrap();
        prop_assert!(world.observation().iter().all(|v| v.is_finite()));
        run_actions(&mut world, &actions)?;
        for c in world.cores() {
            for (dx, dy) in [(0.0, 0.0), (1e-300, 0.0), (0.0, -1e-300), (5e-324, 5e-324), (s.env.core_radius, 0.0)] {
                let v = world.flow_at(c.x + dx, c.y + dy);
                prop_assert!(v[0].is_finite() && v[1].is_finite(), "flow {:?} at core {:?} + ({}, {})", v, c, dx, dy);
            }
        }
    }

    #[test]
    fn paper_protocol_scenarios_keep_every_invariant(
        case in 1u32..=2,
        index in 0usize..150,
        strict in any::<bool>(),
        actions in prop::collection::vec(0usize..9, 1..120),
    ) {
        let s = &protocol(case)[index];
        let mode = if strict { Mode::Strict } else { Mode::Compat };
        let mut world = World::from_scenario(s, mode).unwrap();
        run_actions(&mut world, &actions)?;
    }

    #[test]
    fn arbitrary_vessel_states_keep_every_invariant(
        index in 0usize..150,
        inside in prop::option::of((0usize..8, 0.0f64..1.0, 0.0f64..TAU)),
        x in -20.0f64..70.0,
        y in -20.0f64..70.0,
        theta in heading(),
        speed in 0.0f64..=2.0,
        strict in any::<bool>(),
        actions in prop::collection::vec(0usize..9, 1..10),
    ) {
        let s = &protocol(2)[index];
        let mode = if strict { Mode::Strict } else { Mode::Compat };
        let mut world = World::from_scenario(s, mode).unwrap();
        // Either anywhere, or inside obstacle k (fraction f of its radius, at angle a).
        let (x, y) = match inside {
            Some((k, f, a)) if !s.env.obstacles.is_empty() => {
                let o = s.env.obstacles[k % s.env.obstacles.len()];
                (o.x + f * o.r * a.cos(), o.y + f * o.r * a.sin())
            }
            _ => (x, y),
        };
        world.set_vessel_state(x, y, theta, speed).unwrap();
        let obs = world.observation();
        prop_assert!(obs.iter().all(|v| v.is_finite()));
        for hit in world.sonar_scan().iter().flatten() {
            prop_assert!(hit.distance <= 10.0, "sonar {} m at heading {}", hit.distance, theta);
        }
        run_actions(&mut world, &actions)?;
    }

    #[test]
    fn flow_is_finite_for_any_cores_and_point(
        cores in prop::collection::vec(
            (-1e3f64..1e3, -1e3f64..1e3, any::<bool>(), 0.0f64..1e3).prop_map(|(x, y, clockwise, gamma)| Core { x, y, clockwise, gamma }),
            0..24,
        ),
        r0 in prop_oneof![1e-6f64..10.0, Just(0.5)],
        point in prop_oneof![prop::array::uniform2(-1e6f64..1e6), prop::array::uniform2(-1.0f64..1.0)],
        on_core in prop::option::of((0usize..24, prop::array::uniform2(prop_oneof![Just(0.0), Just(1e-300), Just(-1e-300)]))),
        duplicate in any::<bool>(),
    ) {
        let mut cores = cores;
        if duplicate && !cores.is_empty() {
            let c = cores[0];
            cores.push(c); // two cores at one centre
            cores.push(Core { clockwise: !c.clockwise, ..c });
        }
        let (x, y) = match on_core {
            Some((k, d)) if !cores.is_empty() => {
                let c = cores[k % cores.len()];
                (c.x + d[0], c.y + d[1])
            }
            _ => (point[0], point[1]),
        };
        let v = flow_at(&cores, r0, x, y);
        prop_assert!(v[0].is_finite() && v[1].is_finite(), "flow {:?} at ({}, {})", v, x, y);
    }
}

#[test]
fn energy_of_every_action_is_0_1_or_2_and_agrees_with_eddy_core() {
    let robot = Scenario::default().robot;
    for action in Action::ALL {
        let energy = action.energy();
        assert!([0, 1, 2].contains(&energy));
        let a = robot.a[action.a_index()];
        let w = robot.w[action.w_index()];
        // pi/6 as the action table has it (FRAC_PI_6; `PI / 6.0` is one ulp off).
        assert_eq!(a.abs() / 0.4 + w.abs() / FRAC_PI_6, f64::from(energy), "action {}", action.index());
        let core = eddy_core::Action::from_index(action.index()).unwrap();
        assert_eq!(core.energy(), energy, "eddy-core and eddy-sim disagree on action {}", action.index());
        assert_eq!(core.acceleration(), action.acceleration());
        assert_eq!(core.turn_rate(), action.turn_rate());
    }
    let total: u32 = Action::ALL.iter().map(|a| u32::from(a.energy())).sum();
    assert_eq!(total, 12, "four corner actions cost 2, four edge actions 1, the centre 0");
}

/// Regression (RELIABILITY.md, fault S1): a scenario file with `"init_theta": 1e20` loaded
/// fine and then hung `World::step` forever (`theta - 2 pi == theta` at 1e20, so the wrap
/// loop never ended). Now the first sub-step reduces the heading, and since S4's fix
/// `validate` refuses headings beyond 1e6 rad outright.
#[test]
fn regression_huge_initial_heading_steps_in_bounded_time() {
    for theta in [1e20, -1e20, 1e300, -f64::MAX, f64::MAX, 64.0 * TAU, -64.0 * TAU, 1e6, -1e6, -7.5] {
        let mut s = Scenario::default();
        s.robot.init_theta = theta;
        if theta.abs() > 1e6 {
            let err = World::from_scenario(&s, Mode::Compat).unwrap_err().to_string();
            assert!(err.contains("robot.init_theta"), "{err}");
            continue;
        }
        for mode in [Mode::Compat, Mode::Strict] {
            let mut world = World::from_scenario(&s, mode).unwrap();
            for a in [0, 4, 8] {
                let step = world.step(eddy_sim::action::action(a).unwrap());
                assert!((0.0..TAU).contains(&world.heading()), "init_theta {theta}: heading {}", world.heading());
                assert!(step.observation.iter().all(|v| v.is_finite()), "init_theta {theta}");
            }
        }
    }
}

/// Regression (fault S2): a turn rate of 1e20 rad/s hung the first step the same way (now
/// refused beyond 1e6 rad/s; within, the heading wraps in bounded time).
#[test]
fn regression_huge_turn_rate_steps_in_bounded_time() {
    for w in [1e20, -1e20, 1e300, 1e6, 4e3] {
        let mut s = Scenario::default();
        s.robot.w = [-w, 0.0, w];
        if w.abs() > 1e6 {
            assert!(World::from_scenario(&s, Mode::Compat).unwrap_err().to_string().contains("robot.w[0]"));
            continue;
        }
        let mut world = World::from_scenario(&s, Mode::Compat).unwrap();
        for a in Action::ALL {
            world.step(a);
            assert!((0.0..TAU).contains(&world.heading()), "w {w}: heading {}", world.heading());
        }
    }
}

/// Regression (fault S3): `"N": 4294967295` loaded, and `World::from_scenario` then aborted
/// the process reserving 64 GiB for the sub-step trajectory. The loader now refuses it with
/// the field's path; `MAX_SUBSTEPS` itself still runs.
#[test]
fn regression_four_billion_substeps_are_refused_at_load() {
    let mut s = protocol(1)[0].clone();
    let set = ScenarioSet { description: None, scenarios: vec![s.clone()] };
    let text = scenario_list_to_string(&set).unwrap();
    assert!(text.contains("\"N\":5"));
    for n in [u64::from(u32::MAX), u64::from(MAX_SUBSTEPS) + 1, 100_000] {
        let err = parse_scenarios(&text.replace("\"N\":5", &format!("\"N\":{n}")), "tc1.json").unwrap_err();
        assert_eq!(
            err.to_string(),
            format!("tc1.json: scenarios[0].robot.N: must be at most {MAX_SUBSTEPS}, is {n}"),
            "N = {n}"
        );
    }
    s.robot.n_substeps = MAX_SUBSTEPS;
    let mut world = World::from_scenario(&s, Mode::Strict).unwrap();
    world.step(eddy_sim::action::action(7).unwrap());
    assert!(world.last_action_trajectory().len() <= MAX_SUBSTEPS as usize);
}

/// Fault S4 (RELIABILITY.md), fixed: `validate` bounds magnitudes, not only signs. The
/// scenario that gave a NaN speed (`a = 1e308`, `max_speed = 1e-300`: infinite resistance,
/// `inf * 0`) is refused, and the most extreme scenario it accepts (every magnitude at its
/// bound, the divisors at their minimum) steps with finite observations.
#[test]
fn absurd_scenarios_are_refused_and_extreme_valid_ones_stay_finite() {
    let mut s = Scenario::default();
    s.robot.a = [-1e308, 0.0, 1e308];
    s.robot.max_speed = 1e-300;
    let err = s.validate().unwrap_err().to_string();
    assert!(err.contains("robot.max_speed") || err.contains("robot.a"), "{err}");
    s.robot.max_speed = 1e-6;
    assert!(s.validate().unwrap_err().to_string().contains("robot.a[0]: must be at most 1e6 in magnitude"));
    for (field, edit) in [
        ("robot.dt", (|s: &mut Scenario| s.robot.dt = 11.0) as fn(&mut Scenario)),
        ("env.r", |s| s.env.core_radius = 1e-9),
        ("env.goal_reward", |s| s.env.goal_reward = 2e6),
    ] {
        let mut bad = Scenario::default();
        edit(&mut bad);
        assert!(bad.validate().unwrap_err().to_string().contains(field), "{field}");
    }

    // Every magnitude at the bounds validate allows.
    s.robot.a = [-1e6, 0.0, 1e6];
    s.robot.w = [-1e6, 0.0, 1e6];
    s.robot.max_speed = 1e-6;
    s.robot.dt = 10.0;
    s.robot.n_substeps = 10;
    s.env.core_radius = 1e-6;
    let [x, y] = s.env.start;
    s.env.cores = vec![
        Core { x, y, clockwise: true, gamma: 1e6 },
        Core { x: x + 1e-7, y, clockwise: false, gamma: 1e6 },
        Core { x: 1e6, y: -1e6, clockwise: true, gamma: 1e6 },
    ];
    s.validate().unwrap();
    for mode in [Mode::Compat, Mode::Strict] {
        let mut world = World::from_scenario(&s, mode).unwrap();
        for action in [8, 0, 4, 8, 6, 2, 8, 8] {
            let step = world.step(eddy_sim::action::action(action).unwrap());
            assert!(step.observation.iter().all(|v| v.is_finite()), "{mode:?}: {:?}", step.observation);
            assert!(step.reward.is_finite());
        }
    }
}
