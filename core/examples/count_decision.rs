//! Makes `N` decisions of one measured case (those of `benches/decide.rs`), for instruction
//! counting: `valgrind --tool=callgrind target/release/examples/count_decision CASE N`; the
//! difference between two values of N, divided by their difference, is the cost of one
//! decision without the setup. `count_decision list` prints the cases;
//! `core/count-instructions.sh` runs them all. `EDDY_KERNELS=baseline` counts the build's
//! own kernels (valgrind reports AVX2 but not AVX-512, so by default the AVX2 ones run).

#[allow(dead_code)]
#[path = "../benches/support/mod.rs"]
mod support;

fn main() {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "iqn_adaptive_phi_lt_1".to_owned());
    if name == "list" {
        support::CASES.iter().for_each(|c| println!("{c}"));
        return;
    }
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(1);
    support::select_kernels_from_env();
    let fixture = support::Fixture::new();
    let (mut planner, obs) = support::case(&fixture, &name);
    let mut checksum = 0usize;
    for _ in 0..n {
        checksum += planner.decide(std::hint::black_box(&obs)).action.index();
    }
    println!("{name}: {n} decisions, action sum {checksum}");
}
