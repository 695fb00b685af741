//! Robustness grids (issue 28, item 2; `eddy-sim grid`): the planners on harder water than
//! the two test cases, cell by cell.
//!
//! A grid has six axes ([`Axis`]), each a list of values; a cell is one value of each, and
//! the cells are the axes' product in [`Axis::ALL`] order, the last axis varying fastest. A
//! cell's scenarios are the authors' generator ([`stream_scenarios`]) with the cell's core and
//! obstacle counts in the paper's test setting (start (5, 5), goal (45, 45), heading pi/4,
//! speed 0, N = 5, boundary on), from the grid's stream and seed: on the `fresh` stream a
//! numpy `RandomState(seed)` per cell, so cells of the same counts run the same scenarios
//! (differences along the scale and noise axes are the axes', not the draws'). Then:
//!
//! - **vortex scale**: every core's circulation Gamma is multiplied by the scale after
//!   generation, so the generator's draws and placements are those of the unscaled scenario.
//!   The placement rule of `check_core` (SPEC section 1) was judged on the unscaled Gamma:
//!   above 1, two same-spin cores may be closer than `Gamma_i/2pi + Gamma_j/2pi` and an
//!   opposite-spin pair may exceed the 0.8 speed ratio, i.e. the scaled world is the same
//!   layout with stronger currents, not one the generator would draw at those strengths. The
//!   obstacle rules do not involve Gamma. [`crate::Scenario::validate`] asks only for a
//!   finite Gamma in `[0, 1e6]`: the scale is taken in `[0, 100]` (Gamma at most 3,142
//!   m^2/s); scale 0 is still water, and scale 1 leaves every bit as generated.
//! - **noise** (range, dropout, velocity): the cell's [`SensorNoise`] on what the planner
//!   sees ([`crate::noise`]), seeded per cell by [`cell_noise_seed`]`(seed, cell)` and per
//!   episode by the episode's number in the cell.
//!
//! With scale 1 and every noise 0 a cell is `eddy-sim eval` on the same scenarios, bit for
//! bit (planner `k` of episode `i` is instantiated with `i`, as eval's scenario `i`).
//! [`cell_json`] reports each planner's Table II figures with [`summarise`], the protocol's.

use serde_json::{Value, json};

use crate::noise::{MAX_SIGMA, SensorNoise};
use crate::protocol::{EpisodeResult, Summary, episode_json, finite_or_null, summarise, wilson95};
use crate::rng::Rng;
use crate::scenario::{GenerationParams, Scenario, Stream, StreamError, TestCase, stream_scenarios};
use crate::world::Outcome;

/// One axis of a grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Axis {
    /// Vortex cores asked of the generator (fewer if 500 tries do not place them).
    Cores,
    /// Obstacles asked of the generator.
    Obstacles,
    /// Factor on every core's strength.
    VortexScale,
    /// Sonar range noise, sigma in metres.
    RangeNoise,
    /// Probability that a beam reads "no return".
    Dropout,
    /// Noise on each observed velocity component, sigma in m/s.
    VelocityNoise,
}

/// The largest core or obstacle count of a grid (the authors' generator makes 500 tries).
pub const MAX_COUNT: f64 = 100.0;
/// The largest vortex scale (see the module docs).
pub const MAX_SCALE: f64 = 100.0;
/// The most values one axis may take.
pub const MAX_VALUES: usize = 1000;

impl Axis {
    /// Every axis, in cell order.
    pub const ALL: [Axis; 6] =
        [Axis::Cores, Axis::Obstacles, Axis::VortexScale, Axis::RangeNoise, Axis::Dropout, Axis::VelocityNoise];

    /// Its name in the JSON and in `--heatmap`.
    pub fn name(self) -> &'static str {
        match self {
            Axis::Cores => "cores",
            Axis::Obstacles => "obstacles",
            Axis::VortexScale => "vortex_scale",
            Axis::RangeNoise => "range_noise",
            Axis::Dropout => "dropout",
            Axis::VelocityNoise => "velocity_noise",
        }
    }

    /// Its description on a picture.
    pub fn description(self) -> &'static str {
        match self {
            Axis::Cores => "vortex cores",
            Axis::Obstacles => "obstacles",
            Axis::VortexScale => "vortex strength scale",
            Axis::RangeNoise => "sonar range noise sigma (m)",
            Axis::Dropout => "beam dropout probability",
            Axis::VelocityNoise => "velocity noise sigma (m/s)",
        }
    }

    /// The axis named `name` (`vortex_scale` or `vortex-scale`).
    pub fn from_name(name: &str) -> Option<Axis> {
        let name = name.trim().replace('-', "_");
        Axis::ALL.into_iter().find(|a| a.name() == name)
    }

    /// Whether its values are whole numbers (the counts).
    pub fn is_integer(self) -> bool {
        matches!(self, Axis::Cores | Axis::Obstacles)
    }

    /// The values it takes: `[low, high]`.
    pub fn bounds(self) -> (f64, f64) {
        match self {
            Axis::Cores | Axis::Obstacles => (0.0, MAX_COUNT),
            Axis::VortexScale => (0.0, MAX_SCALE),
            Axis::RangeNoise | Axis::VelocityNoise => (0.0, MAX_SIGMA),
            Axis::Dropout => (0.0, 1.0),
        }
    }

    fn check(self, value: f64) -> Result<f64, String> {
        let (lo, hi) = self.bounds();
        if !(value.is_finite() && (lo..=hi).contains(&value)) {
            return Err(format!("{value} is outside [{lo}, {hi}]"));
        }
        if self.is_integer() && value.fract() != 0.0 {
            return Err(format!("{value} is not a whole number"));
        }
        Ok(value)
    }

    /// The value a grid takes when the axis is not given: the test case's count, scale 1,
    /// no noise.
    pub fn default_value(self, case: TestCase) -> f64 {
        let params = GenerationParams::paper_test(case);
        match self {
            Axis::Cores => params.num_cores as f64,
            Axis::Obstacles => params.num_obstacles as f64,
            Axis::VortexScale => 1.0,
            Axis::RangeNoise | Axis::Dropout | Axis::VelocityNoise => 0.0,
        }
    }
}

/// The `--help` text of the axis syntax.
pub const AXIS_SYNTAX_HELP: &str = "An axis is a comma-separated list of items; an item is a value (`4`), \
`A..B` (every whole number from A to B, both included: `0..7`), or `A..B:N` (N >= 2 evenly spaced values from A \
to B, both included: `0.5..2.0:8` = 0.5, 0.714.., .., 2.0; on the count axes they must be whole numbers: `0..14:8` \
= 0, 2, .., 14). Items combine (`0,2..4,8`); a value may appear once.";

/// Parses the values of `axis` from `text` ([`AXIS_SYNTAX_HELP`]); the error says what is
/// wrong with which item.
pub fn parse_axis(axis: Axis, text: &str) -> Result<Vec<f64>, String> {
    let number = |s: &str, item: &str| -> Result<f64, String> {
        s.trim().parse::<f64>().map_err(|_| format!("`{item}`: `{}` is not a number", s.trim()))
    };
    let mut values: Vec<f64> = Vec::new();
    if text.trim().is_empty() {
        return Err(format!("{}: no value given ({AXIS_SYNTAX_HELP})", axis.name()));
    }
    for item in text.split(',') {
        let item = item.trim();
        let checked = |v: f64| axis.check(v).map_err(|e| format!("`{item}`: {e}"));
        let new: Vec<f64> = match item.split_once("..") {
            None => vec![checked(number(item, item)?)?],
            Some((a, rest)) => {
                let (b, count) = match rest.split_once(':') {
                    Some((b, n)) => {
                        let n: usize = n
                            .trim()
                            .parse()
                            .map_err(|_| format!("`{item}`: `{}` after `:` is not a number of values", n.trim()))?;
                        (b, Some(n))
                    }
                    None => (rest, None),
                };
                let (a, b) = (checked(number(a, item)?)?, checked(number(b, item)?)?);
                if a > b {
                    return Err(format!("`{item}`: a range goes up (A <= B)"));
                }
                match count {
                    None => {
                        if a.fract() != 0.0 || b.fract() != 0.0 {
                            return Err(format!("`{item}`: A..B steps by 1 between whole numbers; give A..B:N"));
                        }
                        let n = (b - a) as usize + 1;
                        if n > MAX_VALUES {
                            return Err(format!("`{item}`: more than {MAX_VALUES} values"));
                        }
                        (0..n).map(|i| a + i as f64).collect()
                    }
                    Some(n) if !(2..=MAX_VALUES).contains(&n) => {
                        return Err(format!("`{item}`: N must be in 2..={MAX_VALUES}, is {n}"));
                    }
                    Some(n) => (0..n)
                        .map(|i| if i + 1 == n { b } else { a + (b - a) * i as f64 / (n - 1) as f64 })
                        .map(&checked)
                        .collect::<Result<_, _>>()?,
                }
            }
        };
        for v in new {
            if values.contains(&v) {
                return Err(format!("`{item}`: {v} is given twice"));
            }
            values.push(v);
        }
    }
    if values.len() > MAX_VALUES {
        return Err(format!("{}: more than {MAX_VALUES} values", axis.name()));
    }
    Ok(values)
}

/// A grid: its axes' values, the scenarios per cell, their stream and the seed.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// The values of each axis, in [`Axis::ALL`] order (one value for an axis not varied).
    pub axes: [Vec<f64>; 6],
    /// Scenarios per cell.
    pub scenarios_per_cell: usize,
    /// Their stream ([`Stream::Fresh`] or [`Stream::Eddy`]).
    pub stream: Stream,
    /// The seed of the scenarios and (through [`cell_noise_seed`]) of the noise.
    pub seed: u64,
}

/// One cell of a grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    /// Its place in the grid's cell order.
    pub index: usize,
    /// Its value on each axis, in [`Axis::ALL`] order.
    pub values: [f64; 6],
}

impl Cell {
    /// Its value on `axis`.
    pub fn value(&self, axis: Axis) -> f64 {
        self.values[axis as usize]
    }

    /// `cores=4 obstacles=6 vortex_scale=1 range_noise=0 dropout=0 velocity_noise=0`.
    pub fn label(&self) -> String {
        Axis::ALL.iter().map(|a| format!("{}={}", a.name(), self.value(*a))).collect::<Vec<_>>().join(" ")
    }

    /// The generator's parameters: the paper's test setting with the cell's counts.
    pub fn params(&self) -> GenerationParams {
        GenerationParams {
            num_cores: self.value(Axis::Cores) as usize,
            num_obstacles: self.value(Axis::Obstacles) as usize,
            ..GenerationParams::paper_test(TestCase::Tc1)
        }
    }

    /// The cell's sensor noise with the grid seed `seed`.
    pub fn noise(&self, seed: u64) -> SensorNoise {
        SensorNoise {
            range_sigma: self.value(Axis::RangeNoise),
            dropout: self.value(Axis::Dropout),
            velocity_sigma: self.value(Axis::VelocityNoise),
            seed: cell_noise_seed(seed, self.index as u64),
        }
    }
}

/// Keeps the noise's seeds apart from the scenario streams of the same seed.
const NOISE_DOMAIN: u64 = 0x6E6F_6973_6520_2020; // "noise   "

/// The seed of cell `cell`'s noise streams in a grid seeded `seed`: the first output of
/// [`Rng::for_episode`]`(seed ^ NOISE_DOMAIN, cell)`; episode `i` of the cell then draws from
/// `Rng::for_episode(that, i)` ([`SensorNoise::sensors`]).
pub fn cell_noise_seed(seed: u64, cell: u64) -> u64 {
    Rng::for_episode(seed ^ NOISE_DOMAIN, cell).next_u64()
}

/// The string a stream is stored as in a grid's JSON, back.
fn stream_of(name: &str) -> Option<Stream> {
    [Stream::Paper, Stream::Fresh, Stream::Eddy].into_iter().find(|s| s.name() == name)
}

impl Grid {
    /// Every cell, in order.
    pub fn cells(&self) -> Vec<Cell> {
        let mut cells = vec![Cell { index: 0, values: [0.0; 6] }];
        for (a, values) in self.axes.iter().enumerate() {
            cells = cells
                .into_iter()
                .flat_map(|c| {
                    values.iter().map(move |&v| {
                        let mut c = c;
                        c.values[a] = v;
                        c
                    })
                })
                .collect();
        }
        for (i, c) in cells.iter_mut().enumerate() {
            c.index = i;
        }
        cells
    }

    /// The axes with more than one value.
    pub fn varied(&self) -> Vec<Axis> {
        Axis::ALL.into_iter().filter(|a| self.axes[*a as usize].len() > 1).collect()
    }

    /// Cell `cell`'s scenarios: the generator's with the cell's counts, scaled (module docs).
    /// Each records `index` (its place in the cell), `grid_cell`, `num_cores`, `num_obs`,
    /// `vortex_scale`, `stream` and `env_seed` as extra fields.
    pub fn scenarios(&self, cell: &Cell) -> Result<Vec<Scenario>, StreamError> {
        let params = cell.params();
        let scale = cell.value(Axis::VortexScale);
        let mut scenarios = stream_scenarios(&params, self.stream, self.seed, self.scenarios_per_cell)?;
        for (i, s) in scenarios.iter_mut().enumerate() {
            for core in &mut s.env.cores {
                core.gamma *= scale;
            }
            let extra = &mut s.extra;
            extra.insert("index".to_owned(), json!(i));
            extra.insert("grid_cell".to_owned(), json!(cell.index));
            extra.insert("num_cores".to_owned(), json!(params.num_cores));
            extra.insert("num_obs".to_owned(), json!(params.num_obstacles));
            extra.insert("vortex_scale".to_owned(), json!(scale));
            extra.insert("stream".to_owned(), json!(self.stream.name()));
            extra.insert("env_seed".to_owned(), json!(self.seed));
        }
        Ok(scenarios)
    }

    /// The `"grid"` object of the JSON: the axes by name, the scenarios, their stream and seed,
    /// the mode and the planners.
    pub fn to_json(&self, mode: &str, planners: &[String]) -> Value {
        let axes: serde_json::Map<String, Value> =
            Axis::ALL.iter().map(|a| (a.name().to_owned(), json!(self.axes[*a as usize]))).collect();
        json!({
            "axes": axes,
            "cell_order": Axis::ALL.iter().map(|a| a.name()).collect::<Vec<_>>(),
            "scenarios_per_cell": self.scenarios_per_cell,
            "stream": self.stream.name(),
            "seed": self.seed,
            "mode": mode,
            "planners": planners,
        })
    }

    /// The grid of a `"grid"` object ([`Grid::to_json`]), with its mode and planners.
    pub fn from_json(value: &Value) -> Result<(Grid, String, Vec<String>), String> {
        let field = |k: &str| value.get(k).ok_or_else(|| format!("the grid object has no `{k}`"));
        let mut axes: [Vec<f64>; 6] = Default::default();
        for a in Axis::ALL {
            let list = field("axes")?
                .get(a.name())
                .and_then(Value::as_array)
                .ok_or_else(|| format!("the grid has no axis `{}`", a.name()))?;
            axes[a as usize] = list
                .iter()
                .map(|v| v.as_f64().ok_or_else(|| format!("axis {}: {v} is not a number", a.name())))
                .collect::<Result<_, _>>()?;
        }
        let count = |k: &str| field(k)?.as_u64().ok_or_else(|| format!("`{k}` is not a whole number"));
        let text = |k: &str| field(k)?.as_str().map(str::to_owned).ok_or_else(|| format!("`{k}` is not a string"));
        let stream = text("stream")?;
        let grid = Grid {
            axes,
            scenarios_per_cell: usize::try_from(count("scenarios_per_cell")?).map_err(|e| e.to_string())?,
            stream: stream_of(&stream).ok_or_else(|| format!("unknown stream `{stream}`"))?,
            seed: count("seed")?,
        };
        let planners = field("planners")?
            .as_array()
            .ok_or("`planners` is not a list")?
            .iter()
            .map(|p| p.as_str().map(str::to_owned).ok_or_else(|| format!("planner {p} is not a string")))
            .collect::<Result<_, _>>()?;
        Ok((grid, text("mode")?, planners))
    }
}

/// Mean and 95 % interval (normal approximation, sample standard deviation) of `xs`; the
/// interval is `None` below two values.
fn mean_ci95(xs: &[f64]) -> Option<(f64, f64)> {
    if xs.len() < 2 {
        return None;
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
    let half = 1.96 * (var / n).sqrt();
    Some((mean - half, mean + half))
}

/// One planner's figures in one cell (or a pool of cells): `summary` as [`summarise`] gave
/// it, with the Wilson 95 % interval of every rate and the normal 95 % interval of the mean
/// time and energy over successful episodes (from `results`, that planner's episodes).
pub fn planner_json(summary: &Summary, results: &[&EpisodeResult]) -> Value {
    let n = results.len();
    let count = |o: Outcome| results.iter().filter(|r| r.record.outcome == o).count();
    let wins: Vec<&&EpisodeResult> = results.iter().filter(|r| r.record.outcome == Outcome::Goal).collect();
    let interval = |xs: Vec<f64>| mean_ci95(&xs).map_or(Value::Null, |(lo, hi)| json!([lo, hi]));
    let ci = |k: usize| {
        let (lo, hi) = wilson95(k, n);
        json!([lo, hi])
    };
    json!({
        "planner": summary.planner,
        "episodes": summary.episodes,
        "success": summary.success,
        "success_ci95": [summary.success_ci95.0, summary.success_ci95.1],
        "out_of_bounds": summary.out_of_bounds,
        "out_of_bounds_ci95": ci(count(Outcome::OutOfBounds)),
        "collision": summary.collision,
        "collision_ci95": ci(count(Outcome::Collision)),
        "timeout": summary.timeout,
        "timeout_ci95": ci(count(Outcome::Timeout)),
        "time": finite_or_null(summary.time),
        "time_ci95": interval(wins.iter().map(|r| r.record.time).collect()),
        "energy": finite_or_null(summary.energy),
        "energy_ci95": interval(wins.iter().map(|r| r.record.energy).collect()),
        "fallbacks": summary.fallbacks,
    })
}

/// A cell's entry of the JSON: its index, its value on each axis by name, and per planner
/// [`planner_json`] of `summaries` (one per planner, in order) and the cell's `results`.
pub fn cell_json(cell: &Cell, summaries: &[Summary], results: &[EpisodeResult]) -> Value {
    let mut entry = serde_json::Map::new();
    entry.insert("cell".to_owned(), json!(cell.index));
    for a in Axis::ALL {
        entry.insert(a.name().to_owned(), json!(cell.value(a)));
    }
    let planners: Vec<Value> = summaries
        .iter()
        .enumerate()
        .map(|(p, s)| planner_json(s, &results.iter().filter(|r| r.planner == p).collect::<Vec<_>>()))
        .collect();
    entry.insert("planners".to_owned(), json!(planners));
    Value::Object(entry)
}

/// A grid run's results: per cell, its episodes (every planner, in (planner, scenario)
/// order) and its summary rows.
#[derive(Clone, Debug)]
pub struct CellResults {
    /// The cell.
    pub cell: Cell,
    /// Its episodes.
    pub results: Vec<EpisodeResult>,
    /// One row per planner ([`summarise`], or merged shards' rows).
    pub summaries: Vec<Summary>,
}

/// The `--json` document of a grid run: `{"grid": ..., "cells": [...], "episodes": [...]}`,
/// an episode as `{"cell", "planner", "scenario", "outcome", "steps", "time", "energy",
/// "return"}` (the scenario's number in its cell).
pub fn grid_json(grid: &Grid, mode: &str, labels: &[String], cells: &[CellResults]) -> Value {
    let entries: Vec<Value> = cells.iter().map(|c| cell_json(&c.cell, &c.summaries, &c.results)).collect();
    let episodes: Vec<Value> = cells
        .iter()
        .flat_map(|c| {
            c.results.iter().map(move |r| {
                let mut e = episode_json(labels, r);
                if let Some(map) = e.as_object_mut() {
                    map.insert("cell".into(), json!(c.cell.index));
                }
                e
            })
        })
        .collect();
    json!({ "grid": grid.to_json(mode, labels), "cells": entries, "episodes": episodes })
}

/// The summary rows of the cells whose values on the `fixed` axes are the given ones, their
/// episodes pooled (a heatmap's pixel or a curve's point over the axes not drawn), with the
/// pooled episodes per planner for [`planner_json`].
pub fn pooled(labels: &[String], cells: &[CellResults], fixed: &[(Axis, f64)]) -> (Vec<Summary>, Vec<EpisodeResult>) {
    let results: Vec<EpisodeResult> = cells
        .iter()
        .filter(|c| fixed.iter().all(|(a, v)| c.cell.value(*a) == *v))
        .flat_map(|c| c.results.iter().cloned())
        .collect();
    (summarise(labels, &results), results)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_syntax() {
        assert_eq!(parse_axis(Axis::Cores, "2,4,6,8").unwrap(), [2.0, 4.0, 6.0, 8.0]);
        assert_eq!(parse_axis(Axis::Cores, "0..3").unwrap(), [0.0, 1.0, 2.0, 3.0]);
        assert_eq!(parse_axis(Axis::Obstacles, "0..14:8").unwrap(), [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0]);
        assert_eq!(parse_axis(Axis::Obstacles, "0, 2..3 ,9").unwrap(), [0.0, 2.0, 3.0, 9.0]);
        let s = parse_axis(Axis::VortexScale, "0.5..2.0:4").unwrap();
        assert_eq!(s, [0.5, 1.0, 1.5, 2.0]);
        assert_eq!(parse_axis(Axis::VortexScale, "0.5..2.0:8").unwrap().len(), 8);
        assert_eq!(parse_axis(Axis::Dropout, "0,0.1,0.3").unwrap(), [0.0, 0.1, 0.3]);
        for (axis, bad, says) in [
            (Axis::Cores, "", "no value"),
            (Axis::Cores, "2,x", "`x` is not a number"),
            (Axis::Cores, "2.5", "not a whole number"),
            (Axis::Cores, "0..13:8", "not a whole number"),
            (Axis::Cores, "5..2", "goes up"),
            (Axis::Cores, "0..4:1", "N must be in 2..="),
            (Axis::Cores, "0..4:z", "not a number of values"),
            (Axis::Cores, "1,1", "given twice"),
            (Axis::Cores, "101", "outside [0, 100]"),
            (Axis::VortexScale, "0.5..2.0", "give A..B:N"),
            (Axis::VortexScale, "-1", "outside"),
            (Axis::Dropout, "1.5", "outside [0, 1]"),
            (Axis::RangeNoise, "nan", "outside"),
        ] {
            let e = parse_axis(axis, bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
        assert_eq!(Axis::from_name("vortex-scale"), Some(Axis::VortexScale));
        assert_eq!(Axis::from_name("speed"), None);
    }

    #[test]
    fn cells_are_the_product_last_axis_fastest() {
        let grid = Grid {
            axes: [vec![2.0, 4.0], vec![1.0, 3.0, 5.0], vec![1.0], vec![0.0], vec![0.0, 0.5], vec![0.0]],
            scenarios_per_cell: 3,
            stream: Stream::Eddy,
            seed: 4,
        };
        let cells = grid.cells();
        assert_eq!(cells.len(), 12);
        assert_eq!(cells[1].values, [2.0, 1.0, 1.0, 0.0, 0.5, 0.0]);
        assert_eq!(cells[2].values, [2.0, 3.0, 1.0, 0.0, 0.0, 0.0]);
        assert_eq!(cells[11].values, [4.0, 5.0, 1.0, 0.0, 0.5, 0.0]);
        assert!(cells.iter().enumerate().all(|(i, c)| c.index == i));
        assert_eq!(grid.varied(), [Axis::Cores, Axis::Obstacles, Axis::Dropout]);
        let (back, mode, planners) = Grid::from_json(&grid.to_json("strict", &["apf".to_owned()])).unwrap();
        assert_eq!((back, mode.as_str(), planners), (grid.clone(), "strict", vec!["apf".to_owned()]));
        // Distinct noise seeds per cell, the same for the same cell.
        assert_ne!(cells[0].noise(4).seed, cells[1].noise(4).seed);
        assert_eq!(cells[3].noise(4), cells[3].noise(4));
    }

    #[test]
    fn the_scale_multiplies_gamma_after_the_same_draws() {
        let mut grid = Grid {
            axes: [vec![6.0], vec![4.0], vec![1.0, 0.0, 2.0], vec![0.0], vec![0.0], vec![0.0]],
            scenarios_per_cell: 4,
            stream: Stream::Fresh,
            seed: 3,
        };
        let cells = grid.cells();
        let sets: Vec<Vec<Scenario>> = cells.iter().map(|c| grid.scenarios(c).unwrap()).collect();
        assert_eq!(sets[0].len(), 4);
        for ((s1, s0), s2) in sets[0].iter().zip(&sets[1]).zip(&sets[2]) {
            let (one, zero, two) = (&s1.env, &s0.env, &s2.env);
            assert!(!one.cores.is_empty());
            assert_eq!(one.obstacles, two.obstacles);
            for ((a, b), c) in one.cores.iter().zip(&zero.cores).zip(&two.cores) {
                assert_eq!((a.x, a.y, a.clockwise), (c.x, c.y, c.clockwise));
                assert_eq!(b.gamma, 0.0);
                assert_eq!(c.gamma, 2.0 * a.gamma);
            }
            assert!(s2.validate().is_ok());
        }
        // Scale 1 leaves the generator's scenario as drawn.
        let plain = stream_scenarios(&cells[0].params(), Stream::Fresh, 3, 4).unwrap();
        for (a, b) in plain.iter().zip(&sets[0]) {
            assert_eq!(a.env, b.env);
            assert_eq!(a.robot, b.robot);
        }
        grid.stream = Stream::Paper;
        assert_eq!(grid.scenarios(&cells[0]).unwrap_err(), StreamError::PaperCounts);
    }
}
