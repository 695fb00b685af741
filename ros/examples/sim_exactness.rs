//! How far the observation an eddy-ros node builds from eddy-sim's messages (`eddy-sim eval
//! --planner ros:SPEC`, [`eddy_ros::sim`]) is from the host's, without DDS: every episode of
//! the scenario files runs with the host planner, and at each decision the messages eddy-sim
//! would publish go through the node's decode path ([`eddy_ros::sim::node_observation`]);
//! the host planner decides on both observations.
//!
//! `cargo run --release -p eddy-ros --example sim_exactness -- SPEC FILE...`
//!
//! Prints per file: decisions, those whose observations differ (by field: velocity, goal,
//! sonar), sonar points differing / with a reflection, the actions that differ, and the
//! smallest Q gap (best minus second-best action value of the host's decision) among the
//! decisions whose observations differ.

use eddy_core::{Decision, Observation, Planner};
use eddy_ros::sim::{goal_message, node_observation, odometry_message, scan_message};
use eddy_sim::harness::{LoopConfig, run_episode_at};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use eddy_sim::scenario_file::load_scenarios;
use eddy_sim::world::{Mode, World};

#[derive(Default, Debug)]
struct Tally {
    decisions: u64,
    differ: u64,
    velocity: u64,
    goal: u64,
    sonar_decisions: u64,
    sonar_points: u64,
    sonar_differ: u64,
    beam5_y_nonzero: u64,
    actions_differ: u64,
    min_gap_differ: f32,
    max_diff: f32,
    errors: u64,
}

struct Both<'a> {
    host: Box<dyn Planner + Send + 'a>,
    tally: Tally,
    t: i64,
}

fn bits(a: &[f32]) -> Vec<u32> {
    a.iter().map(|x| x.to_bits()).collect()
}

fn gap(d: &Decision) -> f32 {
    let Some(q) = d.q_values else { return f32::INFINITY };
    let best = q[d.action.index()];
    q.iter().enumerate().filter(|(i, _)| *i != d.action.index()).map(|(_, v)| best - v).fold(f32::INFINITY, f32::min)
}

impl Planner for Both<'_> {
    fn decide(&mut self, obs: &Observation) -> Decision {
        let d = self.host.decide(obs);
        self.t += 500_000_000;
        let tl = &mut self.tally;
        tl.decisions += 1;
        let seen =
            match node_observation(&goal_message(), &odometry_message(obs, self.t), &scan_message(obs, self.t), self.t)
            {
                Ok(s) => s,
                Err(_) => {
                    tl.errors += 1;
                    return d;
                }
            };
        let v = bits(&obs.velocity) != bits(&seen.velocity);
        let g = bits(&obs.goal) != bits(&seen.goal);
        let mut s = false;
        for (k, (a, b)) in obs.sonar.iter().zip(&seen.sonar).enumerate() {
            if *a != [0.0, 0.0] {
                tl.sonar_points += 1;
                if k == 5 && a[1] != 0.0 {
                    tl.beam5_y_nonzero += 1;
                }
            }
            if bits(a) != bits(b) {
                tl.sonar_differ += 1;
                s = true;
            }
        }
        tl.velocity += u64::from(v);
        tl.goal += u64::from(g);
        tl.sonar_decisions += u64::from(s);
        if v || g || s {
            tl.differ += 1;
            tl.max_diff = tl.max_diff.max(eddy_ros::sim::observation_difference(obs, &seen));
            let d2 = self.host.decide(&seen);
            if d2.action != d.action {
                tl.actions_differ += 1;
            }
            tl.min_gap_differ = tl.min_gap_differ.min(gap(&d));
        }
        d
    }
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (spec, files) = args.split_first().ok_or("usage: sim_exactness SPEC FILE...")?;
    let spec: PlannerSpec = spec.parse().map_err(|e: eddy_sim::planner_spec::SpecError| e.to_string())?;
    let loaded = LoadedPlanner::load(&spec).map_err(|e| e.to_string())?;
    for file in files {
        let scenarios = load_scenarios(std::path::Path::new(file)).map_err(|e| e.to_string())?.scenarios;
        let host = loaded.instantiate(0).map_err(|e| format!("{e:?}"))?;
        let mut both = Both { host, tally: Tally { min_gap_differ: f32::INFINITY, ..Tally::default() }, t: 0 };
        for (i, s) in scenarios.iter().enumerate() {
            let mut world = World::from_scenario(s, Mode::Compat).map_err(|e| e.to_string())?;
            run_episode_at(&mut world, &mut both, &LoopConfig::default(), i as u64);
        }
        println!("{file}: {:?}", both.tally);
    }
    Ok(())
}
