//! Makes `N` adaptive-IQN decisions (default 1) on a fixed observation, for instruction
//! counting: `valgrind --tool=callgrind target/release/examples/count_decision N`; the
//! difference between two values of N, divided by their difference, is the cost of one
//! decision without the setup.

use eddy_core::{IqnPlanner, IqnWeights, NetworkWeights, Observation, Planner, Risk, TauSource, Xoshiro128pp};

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut weights = Box::new(IqnWeights::zeroed());
    let mut rng = Xoshiro128pp::seed_from_u64(1);
    for spec in IqnWeights::TENSORS {
        let data: Vec<f32> = (0..spec.len()).map(|_| (rng.next_unit_f32() - 0.5) * 0.6).collect();
        weights.set_tensor(spec.name, &data).expect("shape");
    }
    let mut obs = Observation::ZERO;
    obs.velocity = [1.2, -0.3];
    obs.goal = [28.0, 9.5];
    obs.sonar[4] = [4.0, -0.9];
    obs.sonar[5] = [4.3, 0.0];
    obs.sonar[6] = [4.9, 1.1];
    let mut planner = IqnPlanner::new(&weights, Risk::Adaptive, TauSource::Paper).expect("config");
    let mut checksum = 0usize;
    for _ in 0..n {
        checksum += planner.decide(std::hint::black_box(&obs)).action.index();
    }
    println!("{n} decisions, action sum {checksum}");
}
