//! Property tests over generated scenarios and random action sequences, in both modes.

use std::f64::consts::TAU;

use eddy_sim::{Core, GenerationParams, InitialState, Mode, N_BEAMS, StartGoal, World, flow_at, generate_episode};
use proptest::prelude::*;

/// A random problem: what to generate, which mode, which actions.
#[derive(Debug, Clone)]
struct Problem {
    seed: u64,
    episode: u64,
    num_cores: usize,
    num_obstacles: usize,
    random_start: bool,
    n_substeps: u32,
    boundary: bool,
    strict: bool,
    actions: Vec<usize>,
}

fn problem() -> impl Strategy<Value = Problem> {
    (
        any::<u64>(),
        0u64..1_000_000,
        0usize..=8,
        0usize..=10,
        any::<bool>(),
        1u32..=10,
        any::<bool>(),
        any::<bool>(),
        prop::collection::vec(0usize..9, 1..80),
    )
        .prop_map(
            |(seed, episode, num_cores, num_obstacles, random_start, n_substeps, boundary, strict, actions)| Problem {
                seed,
                episode,
                num_cores,
                num_obstacles,
                random_start,
                n_substeps,
                boundary,
                strict,
                actions,
            },
        )
}

fn params(p: &Problem) -> GenerationParams {
    GenerationParams {
        num_cores: p.num_cores,
        num_obstacles: p.num_obstacles,
        start_goal: if p.random_start {
            StartGoal::Random { min_distance: 35.0 }
        } else {
            StartGoal::Fixed { start: [5.0, 5.0], goal: [45.0, 45.0] }
        },
        initial_state: InitialState::Random,
        n_substeps: p.n_substeps,
        set_boundary: p.boundary,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn vessel_state_observation_and_sonar_stay_in_range(p in problem()) {
        let scenario = generate_episode(&params(&p), p.seed, p.episode);
        let mode = if p.strict { Mode::Strict } else { Mode::Compat };
        let mut world = World::from_scenario(&scenario, mode).unwrap();
        let range = scenario.robot.sonar.range;
        prop_assert_eq!(range, 10.0);
        let first = world.reset();
        prop_assert!(first.iter().all(|v| v.is_finite()));
        for &a in &p.actions {
            let action = eddy_sim::action::action(a).unwrap();
            prop_assert!([0u8, 1, 2].contains(&action.energy()));
            let step = world.step(action);
            let speed = world.speed();
            prop_assert!((0.0..=2.0).contains(&speed), "speed {}", speed);
            let heading = world.heading();
            prop_assert!((0.0..TAU).contains(&heading), "heading {}", heading);
            prop_assert!(step.reward.is_finite());
            prop_assert!(step.observation.iter().all(|v| v.is_finite()));
            prop_assert!(world.velocity().iter().all(|v| v.is_finite()));
            for hit in world.sonar_scan().iter().flatten() {
                prop_assert!(hit.distance <= range, "sonar {} m", hit.distance);
            }
            for i in 0..N_BEAMS {
                let (x, y) = (step.observation[4 + 2 * i], step.observation[5 + 2 * i]);
                prop_assert!((x * x + y * y).sqrt() <= range + 1e-9);
            }
            prop_assert_eq!(step.terminated && step.truncated, false);
            prop_assert_eq!(step.done(), step.outcome.is_some());
            let sub = world.last_action_trajectory().len();
            prop_assert!(sub >= 1 && sub <= p.n_substeps as usize);
            if !p.strict {
                prop_assert_eq!(sub, p.n_substeps as usize);
            }
            if step.done() {
                break;
            }
        }
    }

    #[test]
    fn flow_is_finite_everywhere_including_core_centres(
        p in problem(),
        x in -20.0f64..70.0,
        y in -20.0f64..70.0,
    ) {
        let scenario = generate_episode(&params(&p), p.seed, p.episode);
        let world = World::from_scenario(&scenario, Mode::Compat).unwrap();
        let v = world.flow_at(x, y);
        prop_assert!(v[0].is_finite() && v[1].is_finite());
        for c in world.cores() {
            let v = world.flow_at(c.x, c.y);
            prop_assert!(v[0].is_finite() && v[1].is_finite());
            // Its own core adds nothing at its centre: the flow is the sum of the others.
            let others: Vec<Core> = world.cores().iter().copied().filter(|o| o != c).collect();
            let w = flow_at(&others, 0.5, c.x, c.y);
            prop_assert!((v[0] - w[0]).abs() < 1e-12 && (v[1] - w[1]).abs() < 1e-12);
            for (dx, dy) in [(1e-300, 0.0), (0.0, -1e-300), (0.5, 0.0), (0.0, 0.25)] {
                let v = world.flow_at(c.x + dx, c.y + dy);
                prop_assert!(v[0].is_finite() && v[1].is_finite());
            }
        }
    }

    #[test]
    fn same_seed_same_scenario_bits(p in problem()) {
        let a = generate_episode(&params(&p), p.seed, p.episode);
        let b = generate_episode(&params(&p), p.seed, p.episode);
        prop_assert_eq!(format!("{:?}", a), format!("{:?}", b));
    }

    #[test]
    fn generated_scenarios_pass_the_placement_checks(p in problem()) {
        let s = generate_episode(&params(&p), p.seed, p.episode);
        let mut env = s.env.clone();
        env.cores.clear();
        env.obstacles.clear();
        for c in &s.env.cores {
            prop_assert!(env.accepts_core(c));
            env.cores.push(*c);
        }
        for o in &s.env.obstacles {
            prop_assert!(env.accepts_obstacle(o));
            env.obstacles.push(*o);
        }
        prop_assert!(s.env.cores.len() <= p.num_cores);
        prop_assert!(s.env.obstacles.len() <= p.num_obstacles);
        prop_assert!(s.validate().is_ok());
    }
}
