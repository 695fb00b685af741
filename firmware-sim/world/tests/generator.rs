//! Generated scenarios respect every placement rule of SPEC section 1, checked by code written
//! here from the SPEC text, independently of `EnvConfig::accepts_core/accepts_obstacle`.

use std::f64::consts::{PI, TAU};

use eddy_sim::scenario::{CURRICULUM, PAPER_GOAL, PAPER_START};
use eddy_sim::{GenerationParams, Rng, Scenario, TestCase, generate_episode, generate_scenario};

const R0: f64 = 0.5;
const MAP: f64 = 50.0;
const CLEAR: f64 = 10.0;

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Every rule, with a message naming the broken one.
fn check_rules(s: &Scenario) -> Result<(), String> {
    let e = &s.env;
    for (j, c) in e.cores.iter().enumerate() {
        let p = [c.x, c.y];
        if c.x - R0 < 0.0 || c.x + R0 > MAP || c.y - R0 < 0.0 || c.y + R0 > MAP {
            return Err(format!("core {j} at {p:?} is not inside the map by r0"));
        }
        if dist(p, e.start) < R0 + CLEAR || dist(p, e.goal) < R0 + CLEAR {
            return Err(format!("core {j} is within r0 + 10 of start or goal"));
        }
        let v_edge = c.gamma / (2.0 * PI * R0);
        if !(5.0..10.0).contains(&v_edge) {
            return Err(format!("core {j} edge speed {v_edge} outside [5, 10)"));
        }
        for (i, other) in e.cores[..j].iter().enumerate() {
            let d = dist(p, [other.x, other.y]);
            if other.clockwise == c.clockwise {
                let limit = other.gamma / (2.0 * PI) + c.gamma / (2.0 * PI);
                if d < limit {
                    return Err(format!("same-spin cores {i} and {j} {d} m apart < {limit}"));
                }
            } else {
                let (gl, gs) = (other.gamma.max(c.gamma), other.gamma.min(c.gamma));
                // The authors' rule literally: closer than 2 r0 the left side is negative,
                // so such pairs are accepted (SPEC section 1).
                if gl / (2.0 * PI * (d - 2.0 * R0)) > 0.8 * gs / (2.0 * PI * R0) {
                    return Err(format!("opposite-spin cores {i} and {j} too close ({d} m)"));
                }
            }
        }
    }
    for (j, o) in e.obstacles.iter().enumerate() {
        let p = [o.x, o.y];
        if !(1.0..3.0).contains(&o.r) {
            return Err(format!("obstacle {j} radius {} outside [1, 3)", o.r));
        }
        if !(5.0..45.0).contains(&o.x) || !(5.0..45.0).contains(&o.y) {
            return Err(format!("obstacle {j} centre {p:?} outside [5, 45)^2"));
        }
        if o.x - o.r < 0.0 || o.x + o.r > MAP || o.y - o.r < 0.0 || o.y + o.r > MAP {
            return Err(format!("obstacle {j} is not inside the map by its radius"));
        }
        if dist(p, e.start) < o.r + CLEAR || dist(p, e.goal) < o.r + CLEAR {
            return Err(format!("obstacle {j} within r + 10 of start or goal"));
        }
        for (i, c) in e.cores.iter().enumerate() {
            if dist(p, [c.x, c.y]) <= R0 + o.r {
                return Err(format!("obstacle {j} overlaps core {i}"));
            }
        }
        for (i, other) in e.obstacles[..j].iter().enumerate() {
            if dist(p, [other.x, other.y]) <= other.r + o.r {
                return Err(format!("obstacles {i} and {j} overlap"));
            }
        }
    }
    Ok(())
}

#[test]
fn paper_test_scenarios_respect_every_rule() {
    for case in [TestCase::Tc1, TestCase::Tc2] {
        let params = GenerationParams::paper_test(case);
        let mut full = 0;
        for k in 0..300 {
            let s = generate_episode(&params, 2026, k);
            check_rules(&s).unwrap_or_else(|e| panic!("{case:?} episode {k}: {e}"));
            assert_eq!(s.env.start, PAPER_START);
            assert_eq!(s.env.goal, PAPER_GOAL);
            assert_eq!(s.robot.init_theta, std::f64::consts::FRAC_PI_4);
            assert_eq!(s.robot.init_speed, 0.0);
            assert_eq!(s.robot.n_substeps, 5);
            assert!(s.set_boundary);
            assert!(s.env.cores.len() <= params.num_cores);
            assert!(s.env.obstacles.len() <= params.num_obstacles);
            if s.env.cores.len() == params.num_cores && s.env.obstacles.len() == params.num_obstacles {
                full += 1;
            }
        }
        // 500 tries almost always place everything (the authors' sets are all complete).
        assert!(full >= 290, "{case:?}: only {full} of 300 scenarios complete");
    }
}

#[test]
fn training_scenarios_follow_the_curriculum_and_rules() {
    for stage in CURRICULUM {
        let params = GenerationParams::training(stage.from_step);
        assert_eq!(params.num_cores, stage.num_cores);
        assert_eq!(params.num_obstacles, stage.num_obstacles);
        let mut far_enough = 0;
        for k in 0..200 {
            let s = generate_episode(&params, 3, k);
            check_rules(&s).unwrap_or_else(|e| panic!("stage {}: episode {k}: {e}", stage.from_step));
            for p in [s.env.start, s.env.goal] {
                assert!(p.iter().all(|v| (2.0..48.0).contains(v)), "start/goal {p:?}");
            }
            if dist(s.env.start, s.env.goal) > stage.min_start_goal_dis {
                far_enough += 1;
            }
            assert!((0.0..TAU).contains(&s.robot.init_theta));
            assert!((0.0..2.0).contains(&s.robot.init_speed));
            assert_eq!(s.robot.n_substeps, 10);
            assert!(!s.set_boundary);
        }
        assert!(far_enough >= 195, "stage {}: {far_enough}/200", stage.from_step);
    }
}

#[test]
fn generation_is_deterministic_and_independent_of_order() {
    let params = GenerationParams::paper_test(TestCase::Tc2);
    let forward: Vec<String> = (0..20).map(|k| format!("{:?}", generate_episode(&params, 11, k))).collect();
    let backward: Vec<String> = (0..20).rev().map(|k| format!("{:?}", generate_episode(&params, 11, k))).collect();
    for (k, text) in forward.iter().enumerate() {
        assert_eq!(text, &backward[19 - k], "episode {k} depends on generation order");
    }
    assert_ne!(forward[0], forward[1]);
    assert_ne!(forward[0], format!("{:?}", generate_episode(&params, 12, 0)));

    let mut a = Rng::seed_from_u64(5);
    let mut b = Rng::seed_from_u64(5);
    let sa = generate_scenario(&params, &mut a);
    let sb = generate_scenario(&params, &mut b);
    assert_eq!(format!("{sa:?}"), format!("{sb:?}"));
    assert_eq!(a, b, "the same draws were consumed");
}
