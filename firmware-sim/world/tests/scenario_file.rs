//! Reading the authors' scenario files, writing them back, and the errors on malformed input.

use eddy_sim::scenario_file::{
    FileErrorKind, load_eval_config, load_scenario_list, load_scenarios, parse_eval_config, parse_scenario_list,
    parse_scenarios, scenario_list_to_string, write_scenario_list,
};
use eddy_sim::{GenerationParams, Mode, Scenario, ScenarioFileError, ScenarioSet, TestCase, World, generate_episode};
use proptest::prelude::*;
use serde_json::Value;

const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/reference");

fn reference(name: &str) -> String {
    format!("{REFERENCE}/{name}")
}

fn eval_config() -> ScenarioSet {
    load_eval_config(reference("iqn_seed3/eval_config.json")).unwrap_or_else(|e| panic!("{e}"))
}

fn tc(n: u32) -> ScenarioSet {
    load_scenario_list(reference(&format!("paper_protocol/scenarios_tc{n}.json"))).unwrap_or_else(|e| panic!("{e}"))
}

/// Debug output shows every f64 in shortest round-trip form (and -0.0 apart from 0.0): equal
/// Debug strings mean equal bits.
fn same_bits(a: &ScenarioSet, b: &ScenarioSet) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

#[test]
fn eval_config_loads_30_scenarios_in_numeric_key_order() {
    let set = eval_config();
    assert_eq!(set.scenarios.len(), 30);
    for (i, s) in set.scenarios.iter().enumerate() {
        assert_eq!(s.label.as_deref(), Some(format!("env_{i}").as_str()));
        assert!(!s.set_boundary, "eval_config has no boundary flag: off");
        assert_eq!(s.robot.n_substeps, 10);
        assert_eq!(s.env.start, [5.0, 5.0]);
        assert_eq!(s.env.goal, [45.0, 45.0]);
        let expected = match i {
            0..=9 => (4, 6),
            10..=19 => (6, 8),
            _ => (8, 10),
        };
        assert_eq!((s.env.cores.len(), s.env.obstacles.len()), expected, "env_{i}");
    }
    let first = &set.scenarios[0];
    assert_eq!(first.env.seed, 348);
    assert_eq!(first.env.cores[0].x, 13.64289014508875);
    assert_eq!(first.env.cores[0].gamma, 31.00119397817679);
    assert_eq!(first.robot.init_theta, 6.216914141553118);
    // The auto-detecting loader agrees.
    let auto = load_scenarios(reference("iqn_seed3/eval_config.json")).unwrap();
    assert!(same_bits(&auto, &set));
}

#[test]
fn eval_config_order_is_numeric_not_lexicographic() {
    let record = eval_config().scenarios[0].episode_data();
    let mut root = serde_json::Map::new();
    for key in ["env_10", "env_2", "env_1", "env_0"] {
        let mut r = record.clone();
        r["env"]["seed"] = Value::from(key[4..].parse::<u64>().unwrap());
        root.insert(key.to_owned(), r);
    }
    let set = parse_eval_config(&Value::Object(root).to_string(), "order.json").unwrap();
    let labels: Vec<_> = set.scenarios.iter().map(|s| s.label.clone().unwrap()).collect();
    assert_eq!(labels, ["env_0", "env_1", "env_2", "env_10"]);
    let seeds: Vec<_> = set.scenarios.iter().map(|s| s.env.seed).collect();
    assert_eq!(seeds, [0, 1, 2, 10]);
}

#[test]
fn paper_protocol_sets_load_150_each() {
    for (n, case, cores, obstacles) in [(1, "TC1", 4, 6), (2, "TC2", 8, 10)] {
        let set = tc(n);
        assert_eq!(set.scenarios.len(), 150, "TC{n}");
        assert!(set.description.is_some());
        for (i, s) in set.scenarios.iter().enumerate() {
            assert!(s.set_boundary);
            assert_eq!(s.robot.n_substeps, 5);
            assert_eq!(s.robot.init_theta, std::f64::consts::FRAC_PI_4);
            assert_eq!(s.robot.init_speed, 0.0);
            assert_eq!(s.extra["index"], Value::from(i));
            assert_eq!(s.extra["test_case"], Value::from(case));
            assert_eq!(s.env.cores.len(), cores);
            assert_eq!(s.env.obstacles.len(), obstacles);
            World::from_scenario(s, Mode::Compat).expect("runnable");
        }
    }
}

#[test]
fn write_then_read_is_identical() {
    let dir = std::env::temp_dir().join(format!("eddy-sim-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let generated = ScenarioSet {
        description: Some("generated TC2".to_owned()),
        scenarios: (0..20)
            .map(|k| generate_episode(&GenerationParams::paper_test(TestCase::Tc2), 99, k))
            .chain((0..20).map(|k| generate_episode(&GenerationParams::training(2_500_000), 7, k)))
            .collect(),
    };
    for (name, set) in [("tc1", tc(1)), ("tc2", tc(2)), ("eval_config", eval_config()), ("generated", generated)] {
        let text = scenario_list_to_string(&set).unwrap();
        let back = parse_scenario_list(&text, name).unwrap_or_else(|e| panic!("{e}"));
        assert!(same_bits(&set, &back), "{name}: in-memory round trip differs");
        assert_eq!(set, back);

        let path = dir.join(format!("{name}.json"));
        write_scenario_list(&path, &set).unwrap();
        let back = load_scenarios(&path).unwrap();
        assert!(same_bits(&set, &back), "{name}: file round trip differs");
        // Writing what was read gives the same text again.
        assert_eq!(scenario_list_to_string(&back).unwrap(), text);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn written_records_keep_the_authors_layout() {
    let set = tc(1);
    let text = scenario_list_to_string(&set).unwrap();
    let value: Value = serde_json::from_str(&text).unwrap();
    let record = &value["scenarios"][0];
    assert_eq!(record["set_boundary"], Value::Bool(true));
    assert_eq!(record["index"], Value::from(0));
    assert_eq!(record["robot"]["N"], Value::from(5));
    assert_eq!(record["robot"]["sonar"]["num_beams"], Value::from(11));
    assert_eq!(record["env"]["cores"]["clockwise"], serde_json::json!([1, 0, 0, 0]));
    assert_eq!(record["env"]["seed"], Value::from(2026));
    // The episode_data() form, as the authors' reset_with_eval_config reads it.
    let data = set.scenarios[0].episode_data();
    let back = Scenario::from_episode_data(&data, "record").unwrap();
    assert_eq!(back.env, set.scenarios[0].env);
    assert_eq!(back.robot, set.scenarios[0].robot);
}

// ---------------------------------------------------------------------------------------
// Malformed input.
// ---------------------------------------------------------------------------------------

/// The text of TC1 with `edit` applied to scenario 3's JSON.
fn tc1_edited(edit: impl FnOnce(&mut Value)) -> String {
    let text = std::fs::read_to_string(reference("paper_protocol/scenarios_tc1.json")).unwrap();
    let mut value: Value = serde_json::from_str(&text).unwrap();
    edit(&mut value["scenarios"][3]);
    value.to_string()
}

fn error_of(text: &str) -> ScenarioFileError {
    match parse_scenarios(text, "tc1.json") {
        Ok(_) => panic!("accepted malformed input"),
        Err(e) => e,
    }
}

fn message_of(text: &str) -> String {
    error_of(text).to_string()
}

#[test]
fn wrong_types_name_the_json_path() {
    let msg = message_of(&tc1_edited(|s| s["env"]["cores"]["Gamma"] = Value::from("abc")));
    assert_eq!(msg, "tc1.json: scenarios[3].env.cores.Gamma: expected an array of numbers, found a string (\"abc\")");
    let msg = message_of(&tc1_edited(|s| s["env"]["cores"]["Gamma"][1] = Value::from("1.5")));
    assert_eq!(msg, "tc1.json: scenarios[3].env.cores.Gamma[1]: expected a number, found a string (\"1.5\")");
    let msg = message_of(&tc1_edited(|s| s["env"]["obstacles"]["positions"][2] = serde_json::json!([1.0])));
    assert_eq!(
        msg,
        "tc1.json: scenarios[3].env.obstacles.positions[2]: expected an array of 2 numbers, found an array of 1 values"
    );
    let msg = message_of(&tc1_edited(|s| s["robot"]["N"] = Value::from(5.5)));
    assert_eq!(msg, "tc1.json: scenarios[3].robot.N: expected a non-negative integer, found the number 5.5");
    let msg = message_of(&tc1_edited(|s| s["set_boundary"] = Value::from("yes")));
    assert_eq!(msg, "tc1.json: scenarios[3].set_boundary: expected a boolean, found a string (\"yes\")");
    let msg = message_of(&tc1_edited(|s| s["env"]["cores"]["clockwise"][0] = Value::from(2)));
    assert_eq!(msg, "tc1.json: scenarios[3].env.cores.clockwise[0]: expected 0 or 1, found the number 2");
    let msg = message_of(&tc1_edited(|s| s["robot"] = Value::Null));
    assert_eq!(msg, "tc1.json: scenarios[3].robot: expected an object, found null");
}

#[test]
fn missing_fields_name_the_json_path() {
    let msg = message_of(&tc1_edited(|s| {
        s["robot"].as_object_mut().unwrap().remove("N");
    }));
    assert_eq!(msg, "tc1.json: scenarios[3].robot.N: expected a non-negative integer, found no such field");
    let msg = message_of(&tc1_edited(|s| {
        s["env"]["cores"].as_object_mut().unwrap().remove("Gamma");
    }));
    assert_eq!(msg, "tc1.json: scenarios[3].env.cores.Gamma: expected an array of numbers, found no such field");
    let msg = message_of(&tc1_edited(|s| {
        s.as_object_mut().unwrap().remove("set_boundary");
    }));
    assert_eq!(msg, "tc1.json: scenarios[3].set_boundary: expected a boolean, found no such field");
    let msg = message_of(&tc1_edited(|s| {
        s["env"]["cores"]["clockwise"].as_array_mut().unwrap().pop();
    }));
    assert_eq!(msg, "tc1.json: scenarios[3].env.cores.clockwise: expected 4 values (one per position), found 3");
}

#[test]
fn nan_like_values_are_rejected() {
    // A string that looks like a number is not one.
    let msg = message_of(&tc1_edited(|s| s["env"]["start"][0] = Value::from("NaN")));
    assert_eq!(msg, "tc1.json: scenarios[3].env.start[0]: expected a number, found a string (\"NaN\")");
    let msg = message_of(&tc1_edited(|s| s["robot"]["dt"] = Value::from("Infinity")));
    assert_eq!(msg, "tc1.json: scenarios[3].robot.dt: expected a number, found a string (\"Infinity\")");
    // Python's json.dump writes a float NaN as a bare NaN token: not JSON.
    let text = tc1_edited(|s| s["env"]["goal_dis"] = Value::from(123.456)).replace("123.456", "NaN");
    let err = error_of(&text);
    assert!(matches!(err.kind, FileErrorKind::Syntax { .. }), "{err}");
    assert!(err.to_string().starts_with("tc1.json: invalid JSON at line 1, column "), "{err}");
    // A number too large for f64 is rejected by the parser, not turned into infinity.
    let text = tc1_edited(|s| s["env"]["goal_dis"] = Value::from(123.456)).replace("123.456", "1e999");
    let err = error_of(&text);
    assert!(matches!(err.kind, FileErrorKind::Syntax { .. }), "{err}");
}

#[test]
fn values_the_simulator_cannot_run_are_rejected() {
    let msg = message_of(&tc1_edited(|s| s["robot"]["sonar"]["num_beams"] = Value::from(12)));
    assert_eq!(msg, "tc1.json: scenarios[3].robot.sonar.num_beams: must be 11 (the observation has 11 beams), is 12");
    let msg = message_of(&tc1_edited(|s| s["env"]["obstacles"]["r"][4] = Value::from(-1.0)));
    assert_eq!(msg, "tc1.json: scenarios[3].env.obstacles.r[4]: must be finite and > 0, is -1");
    let msg = message_of(&tc1_edited(|s| s["robot"]["N"] = Value::from(0)));
    assert_eq!(msg, "tc1.json: scenarios[3].robot.N: must be at least 1");
}

#[test]
fn malformed_files_and_layouts() {
    let text = std::fs::read_to_string(reference("paper_protocol/scenarios_tc1.json")).unwrap();
    // Truncated.
    let err = error_of(&text[..text.len() / 2]);
    assert!(matches!(err.kind, FileErrorKind::Syntax { .. }), "{err}");
    assert!(err.to_string().contains("EOF"), "{err}");
    // Empty.
    assert!(matches!(error_of("").kind, FileErrorKind::Syntax { .. }));
    // Not an object.
    assert_eq!(message_of("[1, 2]"), "tc1.json: (root): expected an object, found an array of 2 values");
    // Neither layout.
    assert_eq!(
        message_of(r#"{"foo": 1}"#),
        "tc1.json: foo: expected keys of the form env_<n> (the authors' eval_config.json layout) \
         or a \"scenarios\" array, found the key \"foo\""
    );
    assert_eq!(
        message_of(r#"{"scenarios": {}}"#),
        "tc1.json: scenarios: expected an array of scenario records, found an object"
    );
    // A missing file names the file.
    let err = load_scenarios("/nonexistent/eddy/scenarios.json").unwrap_err();
    assert!(matches!(err.kind, FileErrorKind::Io(_)));
    assert!(err.to_string().starts_with("/nonexistent/eddy/scenarios.json: "), "{err}");
    // In the eval_config layout the key is the path.
    let mut root: serde_json::Map<String, Value> =
        serde_json::from_str(&std::fs::read_to_string(reference("iqn_seed3/eval_config.json")).unwrap()).unwrap();
    root["env_17"]["env"]["cores"]["Gamma"] = Value::Bool(true);
    assert_eq!(
        message_of(&Value::Object(root).to_string()),
        "tc1.json: env_17.env.cores.Gamma: expected an array of numbers, found a boolean (true)"
    );
}

#[test]
fn writing_a_nan_is_an_error_not_a_null() {
    let mut set = tc(1);
    set.scenarios[2].env.obstacles[0].r = f64::NAN;
    let err = scenario_list_to_string(&set).unwrap_err();
    assert_eq!(err.to_string(), "(output): scenarios[2].env.obstacles.r[0]: must be finite and > 0, is NaN");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Any corruption of a valid file (cut anywhere, one byte replaced) is an Ok or an Err,
    /// never a panic.
    #[test]
    fn corrupted_files_never_panic(cut in 0usize..4000, at in 0usize..4000, byte in 0u8..128) {
        static TEXT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
        let text = TEXT.get_or_init(|| {
            let set = ScenarioSet {
                description: None,
                scenarios: vec![tc(1).scenarios[0].clone()],
            };
            scenario_list_to_string(&set).unwrap()
        });
        let mut bytes = text.clone().into_bytes();
        let at = at % bytes.len();
        bytes[at] = byte;
        bytes.truncate(cut.min(bytes.len()));
        let corrupted = String::from_utf8_lossy(&bytes);
        let _ = parse_scenarios(&corrupted, "fuzz.json");
        let _ = parse_eval_config(&corrupted, "fuzz.json");
    }
}
