//! Time of one environment step (N = 10 and N = 5), one sonar scan and one flow evaluation on
//! a Test Case 2 scenario (8 cores, 10 obstacles), among its obstacles: the first scenario of
//! `shared/reference/paper_protocol/scenarios_tc2.json`, or a generated TC2 scenario if that
//! file is missing. The authors' Python step takes 4.9 ms at N = 10; the target is 4.9 us.
//!
//! `CARGO_TARGET_DIR=/tmp/target-sim cargo bench -p eddy-sim --bench world`

// `criterion_group!` defines a public function without a doc comment.
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use eddy_sim::scenario_file::load_scenario_list;
use eddy_sim::{Action, GenerationParams, Mode, Scenario, TestCase, World, generate_episode};

const TC2: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/reference/paper_protocol/scenarios_tc2.json");

fn tc2_scenario() -> Scenario {
    match load_scenario_list(TC2) {
        Ok(set) if !set.scenarios.is_empty() => set.scenarios[0].clone(),
        Ok(_) | Err(_) => {
            eprintln!("{TC2} not usable, benchmarking a generated TC2 scenario instead");
            generate_episode(&GenerationParams::paper_test(TestCase::Tc2), 15, 0)
        }
    }
}

/// Collision-free poses (1 m grid, 8 headings) with at least 6 of 11 beams reflecting, from
/// which no action runs into an obstacle in either mode: steps among the obstacles, the
/// expensive case for the sonar, without the short-cut of a strict contact.
fn busy_poses(scenario: &Scenario) -> Vec<[f64; 3]> {
    let compat = World::from_scenario(scenario, Mode::Compat).expect("valid scenario");
    let strict = World::from_scenario(scenario, Mode::Strict).expect("valid scenario");
    let mut poses = Vec::new();
    for xi in 5..=45 {
        for yi in 5..=45 {
            for k in 0..8 {
                let pose = [f64::from(xi), f64::from(yi), f64::from(k) * std::f64::consts::FRAC_PI_4];
                let mut w = compat.clone();
                w.set_vessel_state(pose[0], pose[1], pose[2], 1.0).expect("finite pose");
                if w.sonar_scan().iter().flatten().count() < 6 {
                    continue;
                }
                let safe = Action::ALL.iter().all(|&a| {
                    [&compat, &strict].iter().all(|base| {
                        let mut w = (*base).clone();
                        w.set_vessel_state(pose[0], pose[1], pose[2], 1.0).expect("finite pose");
                        !w.in_collision() && w.step(a).outcome.is_none()
                    })
                });
                if safe {
                    poses.push(pose);
                }
            }
        }
    }
    poses
}

/// Actions cycling through all 9, so that speed and heading vary.
fn action(i: usize) -> Action {
    Action::ALL[(i * 7 + 3) % 9]
}

fn bench_world(c: &mut Criterion) {
    let base = tc2_scenario();
    let poses = busy_poses(&base);
    assert!(!poses.is_empty(), "no busy pose found");
    eprintln!("{} busy poses (x, y, heading), the first {:?}", poses.len(), poses[0]);

    for (mode, mode_name) in [(Mode::Compat, "compat"), (Mode::Strict, "strict")] {
        for n in [10u32, 5] {
            let mut scenario = base.clone();
            scenario.robot.n_substeps = n;
            let template = World::from_scenario(&scenario, mode).expect("valid scenario");
            let mut k = 0usize;
            c.bench_function(&format!("step/{mode_name}/N={n}"), |b| {
                // The set-up (a copy of the world put at the next busy pose) is not timed.
                b.iter_batched_ref(
                    || {
                        k += 1;
                        let p = poses[k % poses.len()];
                        let mut world = template.clone();
                        // One untimed step first: a cloned world's sub-step buffer has no
                        // capacity yet, and the timed step should not pay its allocation.
                        world.step(action(0));
                        world.set_vessel_state(p[0], p[1], p[2], 1.0).expect("finite pose");
                        (world, action(k))
                    },
                    |(world, a)| world.step(*a),
                    BatchSize::SmallInput,
                )
            });
        }
    }

    for (mode, mode_name) in [(Mode::Compat, "compat"), (Mode::Strict, "strict")] {
        let mut world = World::from_scenario(&base, mode).expect("valid scenario");
        let p = poses[0];
        world.set_vessel_state(p[0], p[1], p[2], 1.0).expect("finite pose");
        c.bench_function(&format!("sonar_scan/{mode_name}"), |b| b.iter(|| black_box(black_box(&world).sonar_scan())));
        c.bench_function(&format!("observation/{mode_name}"), |b| {
            b.iter(|| black_box(black_box(&world).observation()))
        });
    }

    let world = World::from_scenario(&base, Mode::Compat).expect("valid scenario");
    c.bench_function("flow_at/8_cores", |b| b.iter(|| black_box(world.flow_at(black_box(23.5), black_box(27.25)))));
}

criterion_group!(benches, bench_world);
criterion_main!(benches);
