//! Reading and writing scenarios in the authors' JSON layout.
//!
//! A scenario record is the authors' `episode_data()` (`{"env": {...}, "robot": {...}}`, see
//! `shared/reference/README.md` section 2) plus our `set_boundary` flag. Two file layouts are
//! read:
//!
//! - the authors' `eval_config.json`: an object of records keyed `env_0`, `env_1`, ...; loaded
//!   in numeric key order (`env_2` before `env_10`), each with the boundary off (their records
//!   have no flag; one that has `set_boundary` keeps it) and its key as label;
//! - a scenario list `{"description": "...", "scenarios": [record, ...]}` where each record also
//!   has `"set_boundary": bool` (the layout of `paper_protocol/scenarios_tc*.json`).
//!
//! [`scenario_list_to_string`] writes the list layout; numbers keep their exact bits (shortest
//! round-trip representation), so writing and reading back gives an identical [`ScenarioSet`].
//! Record fields we do not interpret (`index`, `test_case`, ...) are kept in
//! [`Scenario::extra`] and written back. Unknown fields inside `env` and `robot` (the authors'
//! `action_history`, `trajectory`) are ignored.
//!
//! Every failure is a [`ScenarioFileError`] naming the file, the JSON path of the field and
//! what was expected, e.g. `tc2.json: scenarios[3].env.cores.Gamma: expected an array of
//! numbers, found a string ("1.5")`. Nothing here panics on any input.

use core::fmt;
use std::path::Path;

use serde_json::{Map, Value};

use crate::scenario::{Core, EnvConfig, Obstacle, RobotConfig, Scenario, SonarConfig};

/// Scenarios read from one file, in file order.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ScenarioSet {
    /// The file's `description`, if any.
    pub description: Option<String>,
    /// The scenarios.
    pub scenarios: Vec<Scenario>,
}

/// A scenario file that cannot be read or written.
#[derive(Debug)]
pub struct ScenarioFileError {
    /// The file (or the name given to a parsed string).
    pub file: String,
    /// What went wrong.
    pub kind: FileErrorKind,
}

/// What went wrong with a scenario file.
#[derive(Debug)]
#[non_exhaustive]
pub enum FileErrorKind {
    /// The file could not be read or written.
    Io(std::io::Error),
    /// The text is not valid JSON (truncated, a bare `NaN`, a number out of range, ...).
    Syntax {
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// serde_json's description.
        message: String,
    },
    /// A field is missing or has the wrong type or length.
    Field {
        /// JSON path of the field (`scenarios[3].env.cores.Gamma`).
        path: String,
        /// What was expected there.
        expected: String,
        /// What was found.
        found: String,
    },
    /// A field has the right type but a value the simulator cannot run (a negative radius, 12
    /// sonar beams, ...).
    Invalid {
        /// JSON path of the field.
        path: String,
        /// Why it is rejected.
        reason: String,
    },
}

impl fmt::Display for ScenarioFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: ", self.file)?;
        match &self.kind {
            FileErrorKind::Io(e) => write!(f, "{e}"),
            FileErrorKind::Syntax { line, column, message } => {
                write!(f, "invalid JSON at line {line}, column {column}: {message}")
            }
            FileErrorKind::Field { path, expected, found } => write!(f, "{path}: expected {expected}, found {found}"),
            FileErrorKind::Invalid { path, reason } => write!(f, "{path}: {reason}"),
        }
    }
}

impl std::error::Error for ScenarioFileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match &self.kind {
            FileErrorKind::Io(e) => Some(e),
            _ => None,
        }
    }
}

// ---------------------------------------------------------------------------------------
// Public entry points.
// ---------------------------------------------------------------------------------------

/// Reads a scenario file of either layout (a `scenarios` list, an `eval_config.json` object,
/// or a single `episode_data()` record).
pub fn load_scenarios(path: impl AsRef<Path>) -> Result<ScenarioSet, ScenarioFileError> {
    let (name, text) = read(path.as_ref())?;
    parse_scenarios(&text, &name)
}

/// Reads the authors' `eval_config.json` layout.
pub fn load_eval_config(path: impl AsRef<Path>) -> Result<ScenarioSet, ScenarioFileError> {
    let (name, text) = read(path.as_ref())?;
    parse_eval_config(&text, &name)
}

/// Reads the `{"scenarios": [...]}` layout.
pub fn load_scenario_list(path: impl AsRef<Path>) -> Result<ScenarioSet, ScenarioFileError> {
    let (name, text) = read(path.as_ref())?;
    parse_scenario_list(&text, &name)
}

/// Parses a scenario file of either layout; `name` is used in error messages.
pub fn parse_scenarios(text: &str, name: &str) -> Result<ScenarioSet, ScenarioFileError> {
    let root = parse_json(text, name)?;
    let at = |kind| ScenarioFileError { file: name.to_owned(), kind };
    let Value::Object(map) = &root else {
        return Err(at(field_error("(root)", "an object", &root)));
    };
    let result = if map.contains_key("scenarios") {
        list_from_value(map)
    } else if map.contains_key("env") && map.contains_key("robot") {
        record_from_value(&root, "", None, false).map(|s| ScenarioSet { description: None, scenarios: vec![s] })
    } else {
        eval_config_from_value(map)
    };
    result.map_err(at)
}

/// Parses the authors' `eval_config.json` layout; `name` is used in error messages.
pub fn parse_eval_config(text: &str, name: &str) -> Result<ScenarioSet, ScenarioFileError> {
    parse_object(text, name, "an object of env_<n> records", eval_config_from_value)
}

/// Parses the `{"scenarios": [...]}` layout; `name` is used in error messages.
pub fn parse_scenario_list(text: &str, name: &str) -> Result<ScenarioSet, ScenarioFileError> {
    parse_object(text, name, "an object with a \"scenarios\" array", list_from_value)
}

/// Parses `text` as a JSON object (`expected` says which, in the error) read by `read`.
fn parse_object(
    text: &str,
    name: &str,
    expected: &str,
    read: fn(&Map<String, Value>) -> Read<ScenarioSet>,
) -> Result<ScenarioSet, ScenarioFileError> {
    let root = parse_json(text, name)?;
    let at = |kind| ScenarioFileError { file: name.to_owned(), kind };
    match &root {
        Value::Object(map) => read(map).map_err(at),
        other => Err(at(field_error("(root)", expected, other))),
    }
}

/// The `{"description"?, "scenarios": [...]}` text of `set` (compact JSON, newline at the
/// end). Fails, naming the field, if a scenario does not [`Scenario::validate`] (a NaN has no
/// JSON representation).
pub fn scenario_list_to_string(set: &ScenarioSet) -> Result<String, ScenarioFileError> {
    let value = scenario_list_to_value(set).map_err(|kind| ScenarioFileError { file: "(output)".to_owned(), kind })?;
    let mut text = value.to_string();
    text.push('\n');
    Ok(text)
}

/// Writes `set` in the list layout to `path`.
pub fn write_scenario_list(path: impl AsRef<Path>, set: &ScenarioSet) -> Result<(), ScenarioFileError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let text = scenario_list_to_string(set).map_err(|e| ScenarioFileError { file: name.clone(), kind: e.kind })?;
    std::fs::write(path, text).map_err(|e| ScenarioFileError { file: name, kind: FileErrorKind::Io(e) })
}

impl Scenario {
    /// A scenario from an `episode_data()` record already parsed as JSON (the `config` of a
    /// golden episode, say). The boundary flag is the record's `set_boundary` if present, else
    /// off; `name` is used in error messages.
    pub fn from_episode_data(record: &Value, name: &str) -> Result<Scenario, ScenarioFileError> {
        record_from_value(record, "", None, false).map_err(|kind| ScenarioFileError { file: name.to_owned(), kind })
    }

    /// The authors' `episode_data()` record of this scenario: `{"env": {...}, "robot": {...}}`
    /// (without `set_boundary`, `label` and the extra fields). Numbers that are not finite are
    /// written as `null`; [`Scenario::validate`] first to avoid that.
    pub fn episode_data(&self) -> Value {
        let mut record = Map::new();
        record.insert("env".to_owned(), env_to_value(&self.env));
        record.insert("robot".to_owned(), robot_to_value(&self.robot));
        Value::Object(record)
    }
}

// ---------------------------------------------------------------------------------------
// Reading.
// ---------------------------------------------------------------------------------------

pub(crate) fn read(path: &Path) -> Result<(String, String), ScenarioFileError> {
    let name = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => Ok((name, text)),
        Err(e) => Err(ScenarioFileError { file: name, kind: FileErrorKind::Io(e) }),
    }
}

pub(crate) fn parse_json(text: &str, name: &str) -> Result<Value, ScenarioFileError> {
    serde_json::from_str(text).map_err(|e| ScenarioFileError {
        file: name.to_owned(),
        kind: FileErrorKind::Syntax { line: e.line(), column: e.column(), message: e.to_string() },
    })
}

fn describe(value: &Value) -> String {
    match value {
        Value::Null => "null".to_owned(),
        Value::Bool(b) => format!("a boolean ({b})"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => {
            let shown: String = s.chars().take(40).collect();
            format!("a string ({shown:?})")
        }
        Value::Array(a) => format!("an array of {} values", a.len()),
        Value::Object(_) => "an object".to_owned(),
    }
}

fn field_error(path: &str, expected: &str, found: &Value) -> FileErrorKind {
    FileErrorKind::Field { path: path.to_owned(), expected: expected.to_owned(), found: describe(found) }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() { key.to_owned() } else { format!("{path}.{key}") }
}

fn index(path: &str, i: usize) -> String {
    format!("{path}[{i}]")
}

type Read<T> = Result<T, FileErrorKind>;

fn object<'v>(value: &'v Value, path: &str) -> Read<&'v Map<String, Value>> {
    value.as_object().ok_or_else(|| field_error(path, "an object", value))
}

/// The field `key` of `map` at `path`, with its own path; missing is an error whose message
/// says what the field should have held.
fn field<'v>(map: &'v Map<String, Value>, path: &str, key: &str, expected: &str) -> Read<(&'v Value, String)> {
    let p = join(path, key);
    match map.get(key) {
        Some(v) => Ok((v, p)),
        None => Err(FileErrorKind::Field { path: p, expected: expected.to_owned(), found: "no such field".to_owned() }),
    }
}

const NUMBER: &str = "a number";
const PAIR: &str = "an array of 2 numbers";
const TRIPLE: &str = "an array of 3 numbers";
const NUMBERS: &str = "an array of numbers";
const POINTS: &str = "an array of [x, y] pairs";
const FLAGS: &str = "an array of 0/1 flags";

fn number(value: &Value, path: &str) -> Read<f64> {
    value.as_f64().ok_or_else(|| field_error(path, NUMBER, value))
}

fn number_field(map: &Map<String, Value>, path: &str, key: &str) -> Read<f64> {
    let (v, p) = field(map, path, key, NUMBER)?;
    number(v, &p)
}

fn uint_field(map: &Map<String, Value>, path: &str, key: &str) -> Read<u64> {
    const EXPECTED: &str = "a non-negative integer";
    let (v, p) = field(map, path, key, EXPECTED)?;
    v.as_u64().ok_or_else(|| field_error(&p, EXPECTED, v))
}

fn array<'v>(value: &'v Value, path: &str, expected: &str) -> Read<&'v Vec<Value>> {
    value.as_array().ok_or_else(|| field_error(path, expected, value))
}

fn numbers(value: &Value, path: &str, expected: &str) -> Read<Vec<f64>> {
    let items = array(value, path, expected)?;
    items.iter().enumerate().map(|(i, v)| number(v, &index(path, i))).collect()
}

fn fixed<const N: usize>(value: &Value, path: &str, expected: &str) -> Read<[f64; N]> {
    let items = array(value, path, expected)?;
    if items.len() != N {
        return Err(field_error(path, expected, value));
    }
    let mut out = [0.0; N];
    for (i, (slot, v)) in out.iter_mut().zip(items).enumerate() {
        *slot = number(v, &index(path, i))?;
    }
    Ok(out)
}

fn fixed_field<const N: usize>(map: &Map<String, Value>, path: &str, key: &str, expected: &str) -> Read<[f64; N]> {
    let (v, p) = field(map, path, key, expected)?;
    fixed::<N>(v, &p, expected)
}

fn points(value: &Value, path: &str) -> Read<Vec<[f64; 2]>> {
    let items = array(value, path, POINTS)?;
    items.iter().enumerate().map(|(i, v)| fixed::<2>(v, &index(path, i), PAIR)).collect()
}

fn flags(value: &Value, path: &str) -> Read<Vec<bool>> {
    let items = array(value, path, FLAGS)?;
    items
        .iter()
        .enumerate()
        .map(|(i, v)| match v {
            Value::Bool(b) => Ok(*b),
            Value::Number(n) if n.as_u64() == Some(0) => Ok(false),
            Value::Number(n) if n.as_u64() == Some(1) => Ok(true),
            other => Err(field_error(&index(path, i), "0 or 1", other)),
        })
        .collect()
}

fn same_length(path: &str, what: &str, expected: usize, found: usize) -> Read<()> {
    if expected == found {
        Ok(())
    } else {
        Err(FileErrorKind::Field {
            path: path.to_owned(),
            expected: format!("{expected} values (one per {what})"),
            found: format!("{found}"),
        })
    }
}

fn env_from_value(value: &Value, path: &str) -> Read<EnvConfig> {
    let m = object(value, path)?;
    let defaults = EnvConfig::default();
    let optional_number = |key: &str, default: f64| -> Read<f64> {
        match m.get(key) {
            Some(v) => number(v, &join(path, key)),
            None => Ok(default),
        }
    };

    let (cores_v, cores_p) = field(m, path, "cores", "an object")?;
    let cores_m = object(cores_v, &cores_p)?;
    let (v, p) = field(cores_m, &cores_p, "positions", POINTS)?;
    let core_positions = points(v, &p)?;
    let (v, p) = field(cores_m, &cores_p, "clockwise", FLAGS)?;
    let clockwise = flags(v, &p)?;
    same_length(&p, "position", core_positions.len(), clockwise.len())?;
    let (v, p) = field(cores_m, &cores_p, "Gamma", NUMBERS)?;
    let gamma = numbers(v, &p, NUMBERS)?;
    same_length(&p, "position", core_positions.len(), gamma.len())?;
    let cores = core_positions
        .iter()
        .zip(clockwise)
        .zip(gamma)
        .map(|((pos, clockwise), gamma)| Core { x: pos[0], y: pos[1], clockwise, gamma })
        .collect();

    let (obs_v, obs_p) = field(m, path, "obstacles", "an object")?;
    let obs_m = object(obs_v, &obs_p)?;
    let (v, p) = field(obs_m, &obs_p, "positions", POINTS)?;
    let obs_positions = points(v, &p)?;
    let (v, p) = field(obs_m, &obs_p, "r", NUMBERS)?;
    let radii = numbers(v, &p, NUMBERS)?;
    same_length(&p, "position", obs_positions.len(), radii.len())?;
    let obstacles = obs_positions.iter().zip(radii).map(|(pos, r)| Obstacle { x: pos[0], y: pos[1], r }).collect();

    Ok(EnvConfig {
        seed: uint_field(m, path, "seed")?,
        width: number_field(m, path, "width")?,
        height: number_field(m, path, "height")?,
        core_radius: number_field(m, path, "r")?,
        // Read by the authors' generator only; absent from some hand-written records.
        v_rel_max: optional_number("v_rel_max", defaults.v_rel_max)?,
        p: optional_number("p", defaults.p)?,
        v_range: fixed_field::<2>(m, path, "v_range", PAIR)?,
        obs_r_range: fixed_field::<2>(m, path, "obs_r_range", PAIR)?,
        clear_r: number_field(m, path, "clear_r")?,
        start: fixed_field::<2>(m, path, "start", PAIR)?,
        goal: fixed_field::<2>(m, path, "goal", PAIR)?,
        goal_dis: number_field(m, path, "goal_dis")?,
        timestep_penalty: number_field(m, path, "timestep_penalty")?,
        collision_penalty: number_field(m, path, "collision_penalty")?,
        goal_reward: number_field(m, path, "goal_reward")?,
        discount: number_field(m, path, "discount")?,
        cores,
        obstacles,
    })
}

fn robot_from_value(value: &Value, path: &str) -> Read<RobotConfig> {
    let m = object(value, path)?;
    let (sonar_v, sonar_p) = field(m, path, "sonar", "an object")?;
    let sm = object(sonar_v, &sonar_p)?;
    let n = uint_field(m, path, "N")?;
    let n_substeps = u32::try_from(n).map_err(|_| FileErrorKind::Invalid {
        path: join(path, "N"),
        reason: format!("{n} sub-steps per action is too many"),
    })?;
    Ok(RobotConfig {
        dt: number_field(m, path, "dt")?,
        n_substeps,
        length: number_field(m, path, "length")?,
        width: number_field(m, path, "width")?,
        r: number_field(m, path, "r")?,
        max_speed: number_field(m, path, "max_speed")?,
        a: fixed_field::<3>(m, path, "a", TRIPLE)?,
        w: fixed_field::<3>(m, path, "w", TRIPLE)?,
        init_theta: number_field(m, path, "init_theta")?,
        init_speed: number_field(m, path, "init_speed")?,
        sonar: SonarConfig {
            range: number_field(sm, &sonar_p, "range")?,
            angle: number_field(sm, &sonar_p, "angle")?,
            num_beams: uint_field(sm, &sonar_p, "num_beams")?,
        },
    })
}

const RECORD_KEYS: [&str; 4] = ["env", "robot", "set_boundary", "label"];

/// One record at `path`. `label` is the eval_config key; `boundary_required` is true in the
/// list layout, where a missing flag would silently turn the paper's boundary rule off.
fn record_from_value(value: &Value, path: &str, label: Option<String>, boundary_required: bool) -> Read<Scenario> {
    let m = object(value, if path.is_empty() { "(root)" } else { path })?;
    let (env_v, env_p) = field(m, path, "env", "an object")?;
    let (robot_v, robot_p) = field(m, path, "robot", "an object")?;
    let env = env_from_value(env_v, &env_p)?;
    let robot = robot_from_value(robot_v, &robot_p)?;
    let set_boundary = match m.get("set_boundary") {
        Some(Value::Bool(b)) => *b,
        Some(other) => return Err(field_error(&join(path, "set_boundary"), "a boolean", other)),
        None if boundary_required => {
            return Err(FileErrorKind::Field {
                path: join(path, "set_boundary"),
                expected: "a boolean".to_owned(),
                found: "no such field".to_owned(),
            });
        }
        None => false,
    };
    let label = match m.get("label") {
        Some(Value::String(s)) => Some(s.clone()),
        Some(other) => return Err(field_error(&join(path, "label"), "a string", other)),
        None => label,
    };
    let extra =
        m.iter().filter(|(k, _)| !RECORD_KEYS.contains(&k.as_str())).map(|(k, v)| (k.clone(), v.clone())).collect();
    let scenario = Scenario { env, robot, set_boundary, label, extra };
    scenario.validate().map_err(|e| FileErrorKind::Invalid { path: join(path, &e.field), reason: e.reason })?;
    Ok(scenario)
}

fn list_from_value(map: &Map<String, Value>) -> Read<ScenarioSet> {
    let description = match map.get("description") {
        None => None,
        Some(Value::String(s)) => Some(s.clone()),
        Some(other) => return Err(field_error("description", "a string", other)),
    };
    let (v, p) = field(map, "", "scenarios", "an array of scenario records")?;
    let records = array(v, &p, "an array of scenario records")?;
    let scenarios = records
        .iter()
        .enumerate()
        .map(|(i, r)| record_from_value(r, &index(&p, i), None, true))
        .collect::<Read<Vec<_>>>()?;
    Ok(ScenarioSet { description, scenarios })
}

fn eval_config_key_number(key: &str) -> Option<u64> {
    let digits = key.strip_prefix("env_")?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

fn eval_config_from_value(map: &Map<String, Value>) -> Read<ScenarioSet> {
    let mut keyed = Vec::with_capacity(map.len());
    for (key, value) in map {
        let Some(n) = eval_config_key_number(key) else {
            return Err(FileErrorKind::Field {
                path: key.clone(),
                expected: "keys of the form env_<n> (the authors' eval_config.json layout) or \
                           a \"scenarios\" array"
                    .to_owned(),
                found: format!("the key {key:?}"),
            });
        };
        keyed.push((n, key, value));
    }
    if keyed.is_empty() {
        return Err(FileErrorKind::Field {
            path: "(root)".to_owned(),
            expected: "at least one env_<n> record".to_owned(),
            found: "an empty object".to_owned(),
        });
    }
    // `env_01` and `env_1` name the same number: keep both, in key order, rather than guess.
    keyed.sort_by(|a, b| a.0.cmp(&b.0).then_with(|| a.1.cmp(b.1)));
    let scenarios = keyed
        .into_iter()
        .map(|(_, key, value)| record_from_value(value, key, Some(key.clone()), false))
        .collect::<Read<Vec<_>>>()?;
    Ok(ScenarioSet { description: None, scenarios })
}

// ---------------------------------------------------------------------------------------
// Writing.
// ---------------------------------------------------------------------------------------

fn f(x: f64) -> Value {
    Value::from(x)
}

fn pair(p: [f64; 2]) -> Value {
    Value::Array(vec![f(p[0]), f(p[1])])
}

fn env_to_value(e: &EnvConfig) -> Value {
    let mut cores = Map::new();
    cores.insert("positions".to_owned(), Value::Array(e.cores.iter().map(|c| pair([c.x, c.y])).collect()));
    cores.insert(
        "clockwise".to_owned(),
        Value::Array(e.cores.iter().map(|c| Value::from(u8::from(c.clockwise))).collect()),
    );
    cores.insert("Gamma".to_owned(), Value::Array(e.cores.iter().map(|c| f(c.gamma)).collect()));
    let mut obstacles = Map::new();
    obstacles.insert("positions".to_owned(), Value::Array(e.obstacles.iter().map(|o| pair([o.x, o.y])).collect()));
    obstacles.insert("r".to_owned(), Value::Array(e.obstacles.iter().map(|o| f(o.r)).collect()));

    let mut m = Map::new();
    m.insert("seed".to_owned(), Value::from(e.seed));
    m.insert("width".to_owned(), f(e.width));
    m.insert("height".to_owned(), f(e.height));
    m.insert("r".to_owned(), f(e.core_radius));
    m.insert("v_rel_max".to_owned(), f(e.v_rel_max));
    m.insert("p".to_owned(), f(e.p));
    m.insert("v_range".to_owned(), pair(e.v_range));
    m.insert("obs_r_range".to_owned(), pair(e.obs_r_range));
    m.insert("clear_r".to_owned(), f(e.clear_r));
    m.insert("start".to_owned(), pair(e.start));
    m.insert("goal".to_owned(), pair(e.goal));
    m.insert("goal_dis".to_owned(), f(e.goal_dis));
    m.insert("timestep_penalty".to_owned(), f(e.timestep_penalty));
    m.insert("collision_penalty".to_owned(), f(e.collision_penalty));
    m.insert("goal_reward".to_owned(), f(e.goal_reward));
    m.insert("discount".to_owned(), f(e.discount));
    m.insert("cores".to_owned(), Value::Object(cores));
    m.insert("obstacles".to_owned(), Value::Object(obstacles));
    Value::Object(m)
}

fn robot_to_value(r: &RobotConfig) -> Value {
    let mut sonar = Map::new();
    sonar.insert("range".to_owned(), f(r.sonar.range));
    sonar.insert("angle".to_owned(), f(r.sonar.angle));
    sonar.insert("num_beams".to_owned(), Value::from(r.sonar.num_beams));
    let mut m = Map::new();
    m.insert("dt".to_owned(), f(r.dt));
    m.insert("N".to_owned(), Value::from(r.n_substeps));
    m.insert("length".to_owned(), f(r.length));
    m.insert("width".to_owned(), f(r.width));
    m.insert("r".to_owned(), f(r.r));
    m.insert("max_speed".to_owned(), f(r.max_speed));
    m.insert("a".to_owned(), Value::Array(r.a.iter().copied().map(f).collect()));
    m.insert("w".to_owned(), Value::Array(r.w.iter().copied().map(f).collect()));
    m.insert("init_theta".to_owned(), f(r.init_theta));
    m.insert("init_speed".to_owned(), f(r.init_speed));
    m.insert("sonar".to_owned(), Value::Object(sonar));
    Value::Object(m)
}

fn scenario_list_to_value(set: &ScenarioSet) -> Read<Value> {
    let mut records = Vec::with_capacity(set.scenarios.len());
    for (i, s) in set.scenarios.iter().enumerate() {
        let path = index("scenarios", i);
        s.validate().map_err(|e| FileErrorKind::Invalid { path: join(&path, &e.field), reason: e.reason })?;
        let mut record = s.extra.clone();
        if let Some(k) = RECORD_KEYS.iter().find(|k| record.contains_key(**k)) {
            return Err(FileErrorKind::Invalid {
                path: join(&path, k),
                reason: "is a reserved record field and cannot be an extra field".to_owned(),
            });
        }
        record.insert("env".to_owned(), env_to_value(&s.env));
        record.insert("robot".to_owned(), robot_to_value(&s.robot));
        record.insert("set_boundary".to_owned(), Value::Bool(s.set_boundary));
        if let Some(label) = &s.label {
            record.insert("label".to_owned(), Value::String(label.clone()));
        }
        records.push(Value::Object(record));
    }
    let mut root = Map::new();
    if let Some(d) = &set.description {
        root.insert("description".to_owned(), Value::String(d.clone()));
    }
    root.insert("scenarios".to_owned(), Value::Array(records));
    Ok(Value::Object(root))
}
