//! The authors' scenario stream (issue 12): numpy's legacy `RandomState` as eddy-sim
//! reimplements it, against numpy's own draws (`tests/data/numpy_stream.json`, written by
//! `scripts/numpy-stream-vectors.py`), and `eddy-sim scenarios` against the public
//! paper-protocol files, every number bit for bit.
//!
//! What each file is compared with is derived from the file itself (its seed, its test case,
//! its length), so held-out files of the same format (`EDDY_PAPER_PROTOCOL=DIR` holding
//! `scenarios_tc1.json` and `scenarios_tc2.json`, drawn at another seed) run the same checks.

use std::path::{Path, PathBuf};
use std::process::Command;

use eddy_sim::scenario_file::load_scenarios;
use eddy_sim::{RandomState, Scenario, Stream, StreamError, TestCase, test_case_scenarios};
use serde_json::Value;

fn protocol_dir() -> PathBuf {
    std::env::var("EDDY_PAPER_PROTOCOL").map(PathBuf::from).unwrap_or_else(|_| {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/reference/paper_protocol"))
    })
}

fn bits(hex: &Value) -> u64 {
    u64::from_str_radix(hex.as_str().expect("hex string"), 16).expect("hex bits")
}

fn vectors() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/numpy_stream.json");
    serde_json::from_str(&std::fs::read_to_string(path).expect("numpy_stream.json")).expect("json")
}

#[test]
fn random_state_draws_equal_numpy() {
    let doc = vectors();
    let cases = doc["cases"].as_array().expect("cases");
    assert!(!cases.is_empty());
    for case in cases {
        let seed = case["seed"].as_u64().expect("seed");
        let new = || RandomState::from_u64(seed).expect("numpy seed range");

        let mut rs = new();
        for (i, want) in case["random_sample"].as_array().expect("random_sample").iter().enumerate() {
            assert_eq!(rs.random_sample().to_bits(), bits(want), "seed {seed}: random_sample #{i}");
        }

        // One round: uniform([0,0],[50,50]), uniform(5,10), uniform(5,[45,45]), uniform(1,3),
        // uniform(-2.5,7.25): the bounds of the script's pattern.
        let rounds: [(f64, f64); 7] =
            [(0.0, 50.0), (0.0, 50.0), (5.0, 10.0), (5.0, 45.0), (5.0, 45.0), (1.0, 3.0), (-2.5, 7.25)];
        let values = case["uniform"]["values"].as_array().expect("uniform");
        assert_eq!(values.len() % rounds.len(), 0);
        let mut rs = new();
        for (i, want) in values.iter().enumerate() {
            let (lo, hi) = rounds[i % rounds.len()];
            assert_eq!(rs.uniform(lo, hi).to_bits(), bits(want), "seed {seed}: uniform #{i} ({lo}, {hi})");
        }

        let mut rs = new();
        let coins = case["binomial_1_half"]["values"].as_array().expect("binomial");
        for (i, want) in coins.iter().enumerate() {
            assert_eq!(u64::from(rs.binomial_half()), want.as_u64().expect("0/1"), "seed {seed}: binomial #{i}");
        }
        // binomial(1, 0.5) consumed exactly one double each.
        assert_eq!(rs.random_sample().to_bits(), bits(&case["binomial_1_half"]["next_random_sample"]));

        let mut rs = new();
        for (i, t) in case["core_tries"].as_array().expect("core_tries").iter().enumerate() {
            let x = rs.uniform(0.0, 50.0);
            let y = rs.uniform(0.0, 50.0);
            let c = rs.binomial_half();
            let v = rs.uniform(5.0, 10.0);
            assert_eq!(
                (x.to_bits(), y.to_bits(), u64::from(c), v.to_bits()),
                (bits(&t[0]), bits(&t[1]), t[2].as_u64().expect("0/1"), bits(&t[3])),
                "seed {seed}: core try {i}"
            );
        }
    }
}

/// Every number of one scenario that the stream draws or the test setting fixes, as bits.
fn fingerprint(s: &Scenario) -> Vec<u64> {
    let e = &s.env;
    let mut out = vec![e.cores.len() as u64, e.obstacles.len() as u64];
    for c in &e.cores {
        out.extend([c.x.to_bits(), c.y.to_bits(), u64::from(c.clockwise), c.gamma.to_bits()]);
    }
    for o in &e.obstacles {
        out.extend([o.x.to_bits(), o.y.to_bits(), o.r.to_bits()]);
    }
    out.extend(e.start.iter().chain(&e.goal).map(|v| v.to_bits()));
    out.extend([
        s.robot.init_theta.to_bits(),
        s.robot.init_speed.to_bits(),
        u64::from(s.robot.n_substeps),
        u64::from(s.set_boundary),
    ]);
    out
}

struct PublicFile {
    path: PathBuf,
    case: TestCase,
    seed: u64,
    scenarios: Vec<Scenario>,
}

fn public_file(name: &str) -> PublicFile {
    let path = protocol_dir().join(name);
    let scenarios = load_scenarios(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (the public paper-protocol scenarios)", path.display()))
        .scenarios;
    assert!(!scenarios.is_empty(), "{}: no scenarios", path.display());
    let field = |s: &Scenario, k: &str| s.extra.get(k).cloned().unwrap_or(Value::Null);
    let seed = field(&scenarios[0], "env_seed").as_u64().expect("env_seed");
    let case = match field(&scenarios[0], "test_case").as_str() {
        Some("TC1") => TestCase::Tc1,
        Some("TC2") => TestCase::Tc2,
        other => panic!("{}: test_case {other:?}", path.display()),
    };
    for (i, s) in scenarios.iter().enumerate() {
        assert_eq!(field(s, "env_seed").as_u64(), Some(seed), "{}: scenario {i} has another seed", path.display());
        assert_eq!(field(s, "index").as_u64(), Some(i as u64), "{}: scenario {i} is out of order", path.display());
    }
    PublicFile { path, case, seed, scenarios }
}

fn case_arg(case: TestCase) -> &'static str {
    match case {
        TestCase::Tc1 => "tc1",
        TestCase::Tc2 => "tc2",
    }
}

/// `eddy-sim scenarios` (the binary, as a user runs it) into a temporary file.
fn cli_scenarios(case: TestCase, stream: &str, seed: u64, episodes: usize) -> Vec<Scenario> {
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!(
        "paper-stream-{}-{stream}-{seed}-{episodes}-{}.json",
        case_arg(case),
        std::process::id()
    ));
    let status = Command::new(env!("CARGO_BIN_EXE_eddy-sim"))
        .args(["scenarios", "--case", case_arg(case), "--stream", stream, "--seed", &seed.to_string()])
        .args(["--episodes", &episodes.to_string(), "--out"])
        .arg(&out)
        .status()
        .expect("run eddy-sim");
    assert!(status.success(), "eddy-sim scenarios failed");
    let set = load_scenarios(&out).expect("eddy-sim's own output loads");
    let _ = std::fs::remove_file(&out);
    set.scenarios
}

fn assert_same(ours: &[Scenario], file: &PublicFile, what: &str) {
    assert_eq!(ours.len(), file.scenarios.len(), "{what}: count");
    let mismatched: Vec<usize> =
        (0..ours.len()).filter(|&i| fingerprint(&ours[i]) != fingerprint(&file.scenarios[i])).collect();
    assert!(
        mismatched.is_empty(),
        "{what}: {} of {} scenarios differ from {} (first: {:?})",
        mismatched.len(),
        ours.len(),
        file.path.display(),
        mismatched.first()
    );
}

#[test]
fn fresh_stream_reproduces_both_public_files_bit_for_bit() {
    for name in ["scenarios_tc1.json", "scenarios_tc2.json"] {
        let file = public_file(name);
        let ours = cli_scenarios(file.case, "fresh", file.seed, file.scenarios.len());
        assert_same(&ours, &file, &format!("--stream fresh --seed {} --case {}", file.seed, case_arg(file.case)));
        println!("{}: {} scenarios equal, bit for bit", file.path.display(), ours.len());
    }
}

#[test]
fn paper_stream_test_case_2_is_the_fresh_stream() {
    // The paper stream runs Test Case 2 first on RandomState(seed): its Test Case 2 scenarios
    // are resets 0..N-1, the public TC2 file's.
    let file = public_file("scenarios_tc2.json");
    let ours = cli_scenarios(TestCase::Tc2, "paper", file.seed, file.scenarios.len());
    assert_same(&ours, &file, "--stream paper --case tc2");
}

#[test]
fn paper_stream_test_case_1_follows_500_test_case_2_resets() {
    let seed = 2026;
    let tc2 = test_case_scenarios(TestCase::Tc2, Stream::Paper, seed, 500).expect("500 fit");
    let tc1 = test_case_scenarios(TestCase::Tc1, Stream::Paper, seed, 20).expect("20 fit");
    let fresh_tc1 = test_case_scenarios(TestCase::Tc1, Stream::Fresh, seed, 20).expect("fresh");
    // Test Case 1 continues the stream: not the fresh TC1 draws, and not the TC2 ones.
    assert_ne!(fingerprint(&tc1[0]), fingerprint(&fresh_tc1[0]));
    for (i, s) in tc1.iter().enumerate() {
        assert_eq!(s.extra["reset"].as_u64(), Some(500 + i as u64));
        assert_eq!(s.extra["index"].as_u64(), Some(i as u64));
        assert_eq!((s.env.cores.len() <= 4, s.env.obstacles.len() <= 6), (true, true));
    }
    assert_eq!(tc2[499].extra["reset"].as_u64(), Some(499));
    // The first N of a longer request are the same scenarios.
    let short = test_case_scenarios(TestCase::Tc1, Stream::Paper, seed, 5).expect("5 fit");
    for (a, b) in short.iter().zip(&tc1) {
        assert_eq!(fingerprint(a), fingerprint(b));
    }
}

#[test]
fn the_paper_stream_refuses_what_it_does_not_have() {
    assert_eq!(
        test_case_scenarios(TestCase::Tc1, Stream::Paper, 15, 501).unwrap_err(),
        StreamError::TooMany { episodes: 501 }
    );
    let message = StreamError::TooMany { episodes: 501 }.to_string();
    assert!(message.contains("--stream fresh"), "{message}");
    assert!(matches!(test_case_scenarios(TestCase::Tc2, Stream::Fresh, 1 << 32, 1), Err(StreamError::Seed(_))));
    assert_eq!(test_case_scenarios(TestCase::Tc2, Stream::Fresh, 15, 600).map(|v| v.len()), Ok(600));
    // The CLI says so too, and writes nothing.
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("paper-stream-refused.json");
    let _ = std::fs::remove_file(&out);
    let run = Command::new(env!("CARGO_BIN_EXE_eddy-sim"))
        .args(["scenarios", "--case", "tc1", "--episodes", "501", "--out"])
        .arg(&out)
        .output()
        .expect("run eddy-sim");
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("--stream fresh"));
    assert!(!Path::new(&out).exists());
}
