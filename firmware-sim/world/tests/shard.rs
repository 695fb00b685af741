//! Sharded evaluations (issue 18): the parts of a split evaluation merge into the unsharded
//! run's results bit for bit (whatever the split, the thread counts or the order of the
//! parts), and `merge` refuses parts that do not belong together, each with its own error.

use std::path::PathBuf;

use eddy_sim::harness::LoopConfig;
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use eddy_sim::protocol::{EpisodeResult, evaluate, evaluate_range, summarise, to_json};
use eddy_sim::shard::{MergeError, PartInfo, PartPlanner, Shard, compare, file_sha256, merge, scenarios_sha256};
use eddy_sim::{Mode, Scenario, Stream, TestCase, test_case_scenarios};
use serde_json::Value;

const COMMAND: &str = "eddy-sim eval (test)";

fn weights(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../weights")).join(name)
}

/// apf, and the shipped IQN with random fractions (its draws depend on each episode's number,
/// so a shard that numbered its episodes from 0 would differ) and DQN.
fn planners() -> Vec<LoadedPlanner> {
    let iqn = format!("iqn:{},taus=random:7", weights("iqn.eddy").display());
    let dqn = format!("dqn:{}", weights("dqn.eddy").display());
    ["apf".to_owned(), iqn, dqn]
        .iter()
        .map(|s| LoadedPlanner::load(&s.parse::<PlannerSpec>().unwrap()).unwrap())
        .collect()
}

fn part_planners(planners: &[LoadedPlanner]) -> Vec<PartPlanner> {
    planners
        .iter()
        .map(|p| PartPlanner {
            spec: p.spec.text.clone(),
            weights_sha256: p.weights_path().map(|w| file_sha256(w).unwrap()),
        })
        .collect()
}

fn labels(planners: &[LoadedPlanner]) -> Vec<String> {
    planners.iter().map(|p| p.spec.text.clone()).collect()
}

fn sets() -> Vec<(String, Vec<Scenario>)> {
    vec![
        ("TC1".to_owned(), test_case_scenarios(TestCase::Tc1, Stream::Eddy, 21, 7).unwrap()),
        ("TC2".to_owned(), test_case_scenarios(TestCase::Tc2, Stream::Eddy, 21, 7).unwrap()),
    ]
}

/// The unsharded run's `--json` (as `eddy-sim eval` writes it for two test cases) and results.
fn unsharded(planners: &[LoadedPlanner], mode: Mode) -> (Value, Vec<Vec<EpisodeResult>>) {
    let mut documents = Vec::new();
    let mut all = Vec::new();
    for (title, scenarios) in sets() {
        let results = evaluate(planners, &scenarios, mode, &LoopConfig::default(), 2, &|_| {}).unwrap();
        let summaries = summarise(&labels(planners), &results);
        documents.push(to_json(&labels(planners), &results, &summaries, Some(&title)));
        all.push(results);
    }
    (eddy_sim::protocol::combine_json(documents), all)
}

/// One part, as `eddy-sim eval --shard` builds it.
fn part(planners: &[LoadedPlanner], mode: Mode, shard: Shard, threads: usize, command: &str) -> Value {
    let mut info = PartInfo::new(shard, command.to_owned(), mode.name(), part_planners(planners));
    let mut documents = Vec::new();
    for (k, (title, scenarios)) in sets().into_iter().enumerate() {
        let range = info.add_set(&title, None, &scenarios);
        let first = range.start;
        let slice = &scenarios[range];
        let mut results =
            evaluate_range(planners, slice, first, mode, &LoopConfig::default(), threads, &|_| {}).unwrap();
        results.sort_by_key(|r| (r.planner, r.scenario));
        info.set_results(k, &results);
        let summaries = summarise(&labels(planners), &results);
        documents.push(to_json(&labels(planners), &results, &summaries, Some(&title)));
    }
    let mut document = eddy_sim::protocol::combine_json(documents);
    info.attach(&mut document).unwrap();
    // Through the JSON text, as the files carry it.
    serde_json::from_str(&document.to_string()).unwrap()
}

fn parts(planners: &[LoadedPlanner], count: usize) -> Vec<(String, Value)> {
    (0..count)
        .map(|index| {
            let threads = 1 + index % 3;
            (format!("part-{index}.json"), part(planners, Mode::Compat, Shard { index, count }, threads, COMMAND))
        })
        .collect()
}

#[test]
fn merged_shards_equal_the_unsharded_run_bit_for_bit() {
    let planners = planners();
    let (full, full_results) = unsharded(&planners, Mode::Compat);
    // 7 scenarios per set: uneven slices, one scenario each, and empty slices (9 > 7).
    for count in [1usize, 2, 3, 7, 9] {
        let mut given = parts(&planners, count);
        given.reverse(); // any order
        let merged = merge(&given).unwrap();
        let document: Value = serde_json::from_str(&merged.to_json().to_string()).unwrap();
        let values = compare(&document, &full).unwrap_or_else(|e| panic!("{count} shards: {e}"));
        assert!(values > 1000, "{values}");
        // The results themselves, field by field, floats by their bits.
        for (set, expected) in merged.sets.iter().zip(&full_results) {
            assert_eq!(set.results.len(), expected.len());
            for (a, b) in set.results.iter().zip(expected) {
                assert_eq!((a.planner, a.scenario, a.record.outcome), (b.planner, b.scenario, b.record.outcome));
                assert_eq!((a.record.steps, &a.record.actions), (b.record.steps, &b.record.actions));
                for (x, y) in [(a.record.time, b.record.time), (a.record.energy, b.record.energy)] {
                    assert_eq!(x.to_bits(), y.to_bits());
                }
                assert_eq!(a.record.total_reward.to_bits(), b.record.total_reward.to_bits());
            }
            let expected_summaries = summarise(&merged.labels, expected);
            for (s, e) in set.summaries.iter().zip(&expected_summaries) {
                assert_eq!(s.success.to_bits(), e.success.to_bits());
                assert_eq!(s.time.to_bits(), e.time.to_bits());
                assert_eq!(s.energy.to_bits(), e.energy.to_bits());
                assert_eq!((s.fallbacks, s.timing.decisions), (e.fallbacks, e.timing.decisions));
                // Decision times: pooled; the median and p99 within the histogram's 0.1 %
                // of the shards' own samples (they are other measurements than the full run's).
                assert!(s.timing.median_ns <= s.timing.p99_ns && s.timing.p99_ns <= s.timing.max_ns);
            }
        }
    }
}

#[test]
fn the_pooled_decision_times_are_those_of_the_parts_samples() {
    let planners = planners();
    let given = parts(&planners, 3);
    let merged = merge(&given).unwrap();
    // The samples are in the parts only as histograms: rebuild the exact figures from the
    // parts' counts and compare with the merged summary.
    for (s, set) in merged.sets.iter().enumerate() {
        for (p, summary) in set.summaries.iter().enumerate() {
            let stats: Vec<_> = given.iter().map(|(_, d)| d["shard"]["sets"][s]["planners"][p].clone()).collect();
            let sum = |k: &str| stats.iter().map(|v| v[k].as_u64().unwrap()).sum::<u64>();
            assert_eq!(summary.timing.decisions, sum("decisions"));
            assert_eq!(summary.timing.overruns, sum("overruns"));
            assert_eq!(summary.fallbacks, sum("fallbacks"));
            assert_eq!(summary.timing.max_ns, stats.iter().map(|v| v["max_ns"].as_u64().unwrap()).max().unwrap());
            assert_eq!(summary.timing.mean_ns, sum("sum_ns") as f64 / sum("decisions") as f64);
            let mut values: Vec<u64> = Vec::new();
            for v in &stats {
                for pair in v["histogram"].as_array().unwrap() {
                    let (value, count) = (pair[0].as_u64().unwrap(), pair[1].as_u64().unwrap());
                    values.extend(std::iter::repeat_n(value, count as usize));
                }
            }
            values.sort_unstable();
            assert_eq!(values.len() as u64, summary.timing.decisions);
            let rank = |q: f64| values[((q * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1];
            assert_eq!(summary.timing.median_ns, rank(0.5).min(summary.timing.max_ns));
            assert_eq!(summary.timing.p99_ns, rank(0.99).min(summary.timing.max_ns));
        }
    }
}

fn refused(parts: &[(String, Value)]) -> MergeError {
    match merge(parts) {
        Ok(_) => panic!("merged parts that do not belong together"),
        Err(e) => {
            eprintln!("refused: {e}");
            e
        }
    }
}

#[test]
fn merge_refuses_parts_that_do_not_belong_together() {
    let planners = planners();
    let good = parts(&planners, 3);
    assert!(merge(&good).is_ok());
    let with = |index: usize, replacement: Value| {
        let mut p = good.clone();
        p[index].1 = replacement;
        p
    };

    // A different mode.
    let strict = part(&planners, Mode::Strict, Shard { index: 1, count: 3 }, 1, COMMAND);
    let e = refused(&with(1, strict));
    assert!(matches!(&e, MergeError::Mode { first, other } if first.1 == "compat" && other.1 == "strict"), "{e}");
    assert!(e.to_string().contains("part-1.json is strict mode"), "{e}");

    // A different command.
    let other = part(&planners, Mode::Compat, Shard { index: 2, count: 3 }, 1, "eddy-sim eval --seed 2");
    let e = refused(&with(2, other));
    assert!(matches!(&e, MergeError::Command { other, .. } if other.1 == "eddy-sim eval --seed 2"), "{e}");

    // Other weights under the same specification (the file changed between shards).
    let mut changed = good[1].1.clone();
    changed["shard"]["planners"][2]["weights_sha256"] = Value::from("0".repeat(64));
    let e = refused(&with(1, changed));
    assert!(matches!(&e, MergeError::Weights { planner, .. } if planner.starts_with("dqn:")), "{e}");
    // ... as the real hash of another file.
    assert_ne!(file_sha256(&weights("iqn.eddy")).unwrap(), file_sha256(&weights("dqn.eddy")).unwrap());

    // Another scenario set under the same command.
    let mut moved = sets();
    moved[1].1.swap(0, 1);
    let mut changed = good[2].1.clone();
    changed["shard"]["sets"][1]["scenarios_sha256"] = Value::from(scenarios_sha256(&moved[1].1));
    let e = refused(&with(2, changed));
    assert!(matches!(&e, MergeError::Scenarios { set, .. } if set == "TC2"), "{e}");
    assert_ne!(scenarios_sha256(&moved[1].1), scenarios_sha256(&sets()[1].1));

    // A part of another split.
    let four = part(&planners, Mode::Compat, Shard { index: 1, count: 4 }, 1, COMMAND);
    let e = refused(&with(1, four));
    assert!(matches!(e, MergeError::ShardCount { first: (_, 3), other: (_, 4) }), "{e}");

    // A shard missing, two missing, a shard given twice.
    let e = refused(&good[..2]);
    assert_eq!(e, MergeError::Missing { missing: vec![2], count: 3 });
    assert_eq!(e.to_string(), "missing shard 2/3 of 3");
    let e = refused(&good[1..2]);
    assert_eq!(e, MergeError::Missing { missing: vec![0, 2], count: 3 });
    let mut twice = good.clone();
    twice.push(("copy-of-part-0.json".to_owned(), good[0].1.clone()));
    let e = refused(&twice);
    assert_eq!(e, MergeError::Duplicate { index: 0, files: ("part-0.json".into(), "copy-of-part-0.json".into()) });

    // An unsharded run's JSON, another format, no part at all.
    let (full, _) = unsharded(&planners, Mode::Compat);
    let e = refused(&with(0, full));
    assert!(matches!(&e, MergeError::NotAPart { file, .. } if file == "part-0.json"), "{e}");
    let mut future = good[0].1.clone();
    future["shard"]["format"] = Value::from(99);
    assert_eq!(refused(&with(0, future)), MergeError::Format { file: "part-0.json".into(), found: 99 });
    assert_eq!(refused(&[]), MergeError::NoParts);

    // A part whose episodes do not match its "shard" object (an episode lost, or edited).
    let mut lost = good[1].1.clone();
    lost["episodes"].as_array_mut().unwrap().pop();
    assert!(matches!(refused(&with(1, lost)), MergeError::Malformed { .. }));
    let mut edited = good[1].1.clone();
    edited["episodes"][0]["scenario"] = Value::from(0);
    assert!(matches!(refused(&with(1, edited)), MergeError::Malformed { .. }));
}

#[test]
fn compare_finds_one_bit_and_ignores_only_the_wall_clock() {
    let planners = planners();
    let merged: Value = serde_json::from_str(&merge(&parts(&planners, 2)).unwrap().to_json().to_string()).unwrap();
    let (full, _) = unsharded(&planners, Mode::Compat);
    assert!(compare(&merged, &full).is_ok());
    // One ulp of one episode's energy.
    let mut off = merged.clone();
    let energy = off["episodes"][3]["energy"].as_f64().unwrap();
    off["episodes"][3]["energy"] = Value::from(f64::from_bits(energy.to_bits() + 1));
    let e = compare(&off, &full).unwrap_err();
    assert!(e.starts_with("/episodes/3/energy:"), "{e}");
    // The decision count is not a wall-clock figure; the median is.
    let mut off = merged.clone();
    off["summary"][0]["decision_ns"]["decisions"] = Value::from(1);
    assert!(compare(&off, &full).unwrap_err().contains("/summary/0/decision_ns/decisions"));
    let mut off = merged.clone();
    off["summary"][0]["decision_ns"]["median"] = Value::from(123_456_789);
    assert!(compare(&off, &full).is_ok());
    // A field in one document only.
    let mut off = merged;
    off["summary"][1]["extra"] = Value::from(true);
    assert!(compare(&off, &full).unwrap_err().contains("present in one document only"));
}
