//! Random scenario files, valid and invalid, never panic the loader (proptest over JSON
//! values), and whatever it accepts is runnable: every scenario validates, writes back and
//! reads back identically, and drives a world in both modes for a few actions.
//!
//! Three generators: any JSON value (keys drawn mostly from the record's own field names, so
//! that the loader gets past the first checks), a real paper-protocol record with one
//! random edit somewhere in its tree (replace, delete, add a key, resize an array), and
//! arbitrary text.

use eddy_sim::scenario_file::{parse_eval_config, parse_scenario_list, parse_scenarios, scenario_list_to_string};
use eddy_sim::{Mode, World};
use proptest::prelude::*;
use serde_json::{Map, Value};

const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/reference");

const KEYS: [&str; 44] = [
    "env",
    "robot",
    "set_boundary",
    "label",
    "description",
    "scenarios",
    "seed",
    "width",
    "height",
    "r",
    "v_rel_max",
    "p",
    "v_range",
    "obs_r_range",
    "clear_r",
    "start",
    "goal",
    "goal_dis",
    "timestep_penalty",
    "collision_penalty",
    "goal_reward",
    "discount",
    "cores",
    "positions",
    "clockwise",
    "Gamma",
    "obstacles",
    "dt",
    "N",
    "length",
    "max_speed",
    "a",
    "w",
    "init_theta",
    "init_speed",
    "sonar",
    "range",
    "angle",
    "num_beams",
    "env_0",
    "env_1",
    "env_01",
    "env_",
    "index",
];

fn number() -> impl Strategy<Value = Value> {
    prop_oneof![
        any::<i64>().prop_map(Value::from),
        any::<u64>().prop_map(Value::from),
        prop::num::f64::NORMAL.prop_map(Value::from),
        prop_oneof![
            Just(0.0),
            Just(-0.0),
            Just(5e-324),
            Just(f64::MAX),
            Just(-f64::MAX),
            Just(1e20),
            Just(4294967295.0),
            Just(11.0),
            Just(10.0),
            Just(0.1),
            Just(2.0)
        ]
        .prop_map(Value::from),
        (0u64..20).prop_map(Value::from),
    ]
}

fn key() -> impl Strategy<Value = String> {
    prop_oneof![4 => prop::sample::select(&KEYS[..]).prop_map(str::to_owned), 1 => "[a-z_0-9]{0,8}"]
}

fn json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        number(),
        number(),
        "\\PC{0,12}".prop_map(Value::String),
    ];
    leaf.prop_recursive(5, 96, 8, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..8).prop_map(Value::Array),
            prop::collection::vec((key(), inner), 0..10).prop_map(|kv| Value::Object(kv.into_iter().collect())),
        ]
    })
}

fn real_file() -> &'static Value {
    static FILE: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    FILE.get_or_init(|| {
        let path = format!("{REFERENCE}/paper_protocol/scenarios_tc2.json");
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let mut v: Value = serde_json::from_str(&text).unwrap();
        let keep: Vec<Value> = v["scenarios"].as_array().unwrap()[..2].to_vec();
        v["scenarios"] = Value::Array(keep);
        v
    })
}

#[derive(Clone, Debug)]
enum Edit {
    Replace(Value),
    Delete,
    AddKey(String, Value),
    Truncate(usize),
    Duplicate,
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        3 => json().prop_map(Edit::Replace),
        3 => number().prop_map(Edit::Replace),
        2 => Just(Edit::Delete),
        1 => (key(), json()).prop_map(|(k, v)| Edit::AddKey(k, v)),
        1 => (0usize..4).prop_map(Edit::Truncate),
        1 => Just(Edit::Duplicate),
    ]
}

/// Walks down `value` following `path` (each step picks a child by index modulo the count)
/// and applies `edit` to the node it stops at (or to its parent for Delete).
fn apply(value: &mut Value, path: &[usize], edit: &Edit) {
    let children = match value {
        Value::Object(m) => m.len(),
        Value::Array(a) => a.len(),
        _ => 0,
    };
    if let (Some((&step, rest)), true) = (path.split_first(), children > 0) {
        let i = step % children;
        if rest.is_empty() && matches!(edit, Edit::Delete) {
            match value {
                Value::Object(m) => {
                    let k = m.keys().nth(i).unwrap().clone();
                    m.remove(&k);
                }
                Value::Array(a) => {
                    a.remove(i);
                }
                _ => {}
            }
            return;
        }
        let child = match value {
            Value::Object(m) => m.values_mut().nth(i).unwrap(),
            Value::Array(a) => &mut a[i],
            _ => unreachable!(),
        };
        return apply(child, rest, edit);
    }
    match (edit, &mut *value) {
        (Edit::Replace(v), _) => *value = v.clone(),
        (Edit::AddKey(k, v), Value::Object(m)) => {
            m.insert(k.clone(), v.clone());
        }
        (Edit::Truncate(n), Value::Array(a)) => a.truncate(*n),
        (Edit::Duplicate, Value::Array(a)) if !a.is_empty() => a.push(a[0].clone()),
        _ => *value = Value::Null,
    }
}

/// Every parser on `text`: no panic; what is accepted validates, round-trips bit for bit and
/// runs.
fn load_and_run(text: &str) -> Result<usize, TestCaseError> {
    let mut accepted = 0;
    for parse in [parse_scenarios, parse_eval_config, parse_scenario_list] {
        match parse(text, "random.json") {
            Err(e) => prop_assert!(e.to_string().starts_with("random.json: ")),
            Ok(set) => {
                accepted += 1;
                let written = scenario_list_to_string(&set).unwrap();
                let back = parse_scenario_list(&written, "written.json").unwrap();
                prop_assert_eq!(format!("{set:?}"), format!("{back:?}"));
                for s in set.scenarios.iter().take(2) {
                    prop_assert!(s.validate().is_ok());
                    for mode in [Mode::Compat, Mode::Strict] {
                        let mut world = World::from_scenario(s, mode).unwrap();
                        for a in [8, 0, 4] {
                            world.step(eddy_sim::action::action(a).unwrap());
                        }
                    }
                }
            }
        }
    }
    Ok(accepted)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn any_json_value_never_panics_the_loader(root in json(), wrap in 0u8..4) {
        // Also as a record inside each layout, so that the deeper checks run.
        let root = match wrap {
            0 => root,
            1 => Value::Object(Map::from_iter([("scenarios".to_owned(), Value::Array(vec![root]))])),
            2 => Value::Object(Map::from_iter([("env_3".to_owned(), root)])),
            _ => {
                let mut record = real_file()["scenarios"][0].clone();
                record["env"] = root;
                record
            }
        };
        load_and_run(&root.to_string())?;
    }

    #[test]
    fn one_random_edit_of_a_real_file_never_panics_the_loader(
        path in prop::collection::vec(any::<usize>(), 0..7),
        edit in edit(),
        second in prop::option::of((prop::collection::vec(any::<usize>(), 0..7), edit())),
        pretty in any::<bool>(),
    ) {
        let mut file = real_file().clone();
        apply(&mut file, &path, &edit);
        if let Some((path, edit)) = &second {
            apply(&mut file, path, edit);
        }
        let text = if pretty { serde_json::to_string_pretty(&file).unwrap() } else { file.to_string() };
        load_and_run(&text)?;
    }

    #[test]
    fn arbitrary_text_never_panics_the_loader(text in "\\PC{0,200}", prefix in prop::sample::select(vec!["", "{", "{\"scenarios\":[", "{\"env_0\":"])) {
        load_and_run(&format!("{prefix}{text}"))?;
    }
}

/// The unedited file is accepted by the two parsers that read its layout: the generators
/// above start from a valid file, not from noise.
#[test]
fn the_unedited_file_loads() {
    let text = real_file().to_string();
    assert_eq!(load_and_run(&text).unwrap(), 2);
}
