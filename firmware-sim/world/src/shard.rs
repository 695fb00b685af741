//! Sharded evaluations: `eddy-sim eval --shard I/N` runs the I-th of N disjoint slices of
//! each scenario set and writes a *part*, `eddy-sim merge` puts the parts back together.
//!
//! A part is the ordinary `--json` document of its slice (episodes numbered by their place in
//! the whole set, so each episode's planner is seeded as in the unsharded run; see
//! [`crate::protocol::evaluate_range`]) plus a `"shard"` object, [`PartInfo`]: which slice,
//! the command, the mode, each planner's weight file hash, each set's size and hash, and per
//! planner what the episode records do not carry (fallbacks, decision times as an
//! HdrHistogram).
//!
//! [`merge`] refuses parts of different modes, commands, weights or scenario sets, and a
//! missing or duplicated shard, then recomputes every summary from the episodes in
//! (planner, scenario) order, the unsharded run's order, with the unsharded run's code
//! ([`summarise`]): the merged document equals the unsharded run's bit for bit, except the
//! wall-clock decision times, which differ between any two runs (merged: count, overruns and
//! maximum pooled exactly, the mean from the exact integer sum, median and p99 from the pooled
//! histograms at 3 significant digits). [`compare`] checks that claim on two documents.

use std::fmt;
use std::ops::Range;
use std::path::Path;
use std::str::FromStr;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::harness::{EpisodeRecord, Timing, TimingSummary};
use crate::protocol::{EpisodeResult, Summary, combine_json, summarise, to_json};
use crate::scenario::Scenario;
use crate::world::Outcome;

/// The version of the `"shard"` object; [`merge`] refuses any other.
pub const PART_FORMAT: u32 = 1;

/// Significant decimal digits of the decision-time histograms (0.1 % resolution).
pub const HISTOGRAM_DIGITS: u8 = 3;

/// Slice `index` of `count` (`--shard I/N`, `0 <= I < N`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which slice, from 0.
    pub index: usize,
    /// How many slices.
    pub count: usize,
}

impl Shard {
    /// The scenarios of this slice of a set of `total`: contiguous, in order, sizes differing
    /// by at most one; the `count` slices cover `0..total` once.
    pub fn range(self, total: usize) -> Range<usize> {
        let at = |i: usize| ((total as u128 * i as u128) / self.count.max(1) as u128) as usize;
        at(self.index)..at(self.index + 1)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(text: &str) -> Result<Shard, String> {
        let bad = || format!("`{text}` is not a shard: give I/N with 0 <= I < N (e.g. 0/4 .. 3/4)");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) =
            (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// A planner of a part: its specification and, for a weight file, the file's SHA-256.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PartPlanner {
    /// The specification as written.
    pub spec: String,
    /// Hex SHA-256 of the weight file's bytes (`None` for apf, ba).
    pub weights_sha256: Option<String>,
}

/// One planner's figures on one slice that the episode records of the JSON do not carry.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlannerStats {
    /// Decisions that fell back to the safe action.
    pub fallbacks: u64,
    /// Decisions timed.
    pub decisions: u64,
    /// Decisions over budget.
    pub overruns: u64,
    /// Sum of the decision times, nanoseconds (saturating).
    pub sum_ns: u64,
    /// Slowest decision, nanoseconds.
    pub max_ns: u64,
    /// The decision times as an HdrHistogram ([`HISTOGRAM_DIGITS`]): `[value, count]` pairs,
    /// value the highest of its bucket.
    pub histogram: Vec<[u64; 2]>,
}

/// One scenario set (test case or file) of a part.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PartSet {
    /// The set's title (the JSON's `case` label when an invocation has several sets).
    pub title: String,
    /// `tc1` / `tc2` when the whole set is the paper's own test case (merge prints Table II
    /// beside the paper's then).
    pub paper_case: Option<String>,
    /// Scenarios in the whole set.
    pub scenarios: usize,
    /// [`scenarios_sha256`] of the whole set.
    pub scenarios_sha256: String,
    /// This slice: scenarios `first..end` of the set.
    pub first: usize,
    /// End of the slice (excluded).
    pub end: usize,
    /// Per planner, in order.
    pub planners: Vec<PlannerStats>,
}

/// The `"shard"` object of a part.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PartInfo {
    /// [`PART_FORMAT`].
    pub format: u32,
    /// The slice.
    pub index: usize,
    /// Of how many.
    pub count: usize,
    /// The evaluation's command with what does not change results left out (shard, output,
    /// threads, progress; the mode, weights and scenario files are checked by content below).
    pub command: String,
    /// `compat` or `strict`.
    pub mode: String,
    /// The planners, in order.
    pub planners: Vec<PartPlanner>,
    /// The scenario sets, in order.
    pub sets: Vec<PartSet>,
    /// The eddy-sim version that wrote it.
    pub eddy_sim: String,
}

impl PartInfo {
    /// A part of slice `shard` of `command` in `mode` (sets are added with [`PartInfo::add_set`]).
    pub fn new(shard: Shard, command: String, mode: &str, planners: Vec<PartPlanner>) -> PartInfo {
        PartInfo {
            format: PART_FORMAT,
            index: shard.index,
            count: shard.count,
            command,
            mode: mode.to_owned(),
            planners,
            sets: Vec::new(),
            eddy_sim: env!("CARGO_PKG_VERSION").to_owned(),
        }
    }

    /// The slice.
    pub fn shard(&self) -> Shard {
        Shard { index: self.index, count: self.count }
    }

    /// Adds a whole set (hashed here) and returns the range of it this part evaluates.
    pub fn add_set(&mut self, title: &str, paper_case: Option<&str>, all: &[Scenario]) -> Range<usize> {
        let range = self.shard().range(all.len());
        self.sets.push(PartSet {
            title: title.to_owned(),
            paper_case: paper_case.map(str::to_owned),
            scenarios: all.len(),
            scenarios_sha256: scenarios_sha256(all),
            first: range.start,
            end: range.end,
            planners: Vec::new(),
        });
        range
    }

    /// Records set `set`'s results (the slice's, all planners).
    pub fn set_results(&mut self, set: usize, results: &[EpisodeResult]) {
        let planners = self.planners.len();
        if let Some(s) = self.sets.get_mut(set) {
            s.planners = planner_stats(planners, results);
        }
    }

    /// Adds this object to a part's `--json` document as its `"shard"` field.
    pub fn attach(&self, document: &mut Value) -> Result<(), serde_json::Error> {
        if let Some(map) = document.as_object_mut() {
            map.insert("shard".to_owned(), serde_json::to_value(self)?);
        }
        Ok(())
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Hex SHA-256 of a file's bytes.
pub fn file_sha256(path: &Path) -> std::io::Result<String> {
    Ok(hex(&Sha256::digest(std::fs::read(path)?)))
}

/// Hex SHA-256 of a scenario set: per scenario, in order, its `episode_data()` record, its
/// boundary flag, label and extra fields as JSON, each preceded by its length.
pub fn scenarios_sha256(scenarios: &[Scenario]) -> String {
    let mut hasher = Sha256::new();
    hasher.update((scenarios.len() as u64).to_le_bytes());
    for s in scenarios {
        let record = serde_json::json!({
            "episode_data": s.episode_data(), "set_boundary": s.set_boundary, "label": s.label, "extra": s.extra,
        });
        let bytes = record.to_string().into_bytes();
        hasher.update((bytes.len() as u64).to_le_bytes());
        hasher.update(&bytes);
    }
    hex(&hasher.finalize())
}

fn new_histogram() -> Histogram<u64> {
    // 3 digits is a valid precision: creation cannot fail.
    Histogram::new(HISTOGRAM_DIGITS).unwrap_or_else(|_| unreachable!("3 significant digits are within 0..=5"))
}

/// Per planner `0..planners`, the figures of `results` that the JSON's episodes do not carry.
pub fn planner_stats(planners: usize, results: &[EpisodeResult]) -> Vec<PlannerStats> {
    (0..planners)
        .map(|p| {
            let mut stats = PlannerStats::default();
            let mut histogram = new_histogram();
            for r in results.iter().filter(|r| r.planner == p) {
                stats.fallbacks += u64::from(r.record.fallbacks);
                stats.overruns += r.record.timing.overruns;
                for &ns in &r.record.timing.samples_ns {
                    stats.decisions += 1;
                    stats.sum_ns = stats.sum_ns.saturating_add(ns);
                    stats.max_ns = stats.max_ns.max(ns);
                    if histogram.record(ns).is_err() {
                        histogram.saturating_record(ns);
                    }
                }
            }
            stats.histogram = histogram.iter_recorded().map(|v| [v.value_iterated_to(), v.count_at_value()]).collect();
            stats
        })
        .collect()
}

/// Why parts do not merge. Each names the files concerned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MergeError {
    /// No part given.
    NoParts,
    /// Not JSON, or no `"shard"` object (not written by `eval --shard`).
    NotAPart {
        /// The file.
        file: String,
        /// What is wrong.
        reason: String,
    },
    /// A `"shard"` object of another format version.
    Format {
        /// The file.
        file: String,
        /// Its version.
        found: u32,
    },
    /// Parts of different world modes.
    Mode {
        /// First file, its mode, the other file, its mode.
        first: (String, String),
        /// The other.
        other: (String, String),
    },
    /// Parts of different commands (planners, test cases, stream, seed, episodes, budget).
    Command {
        /// First file and its command.
        first: (String, String),
        /// The other.
        other: (String, String),
    },
    /// The same planner with different weights.
    Weights {
        /// The planner specification.
        planner: String,
        /// First file and its weights' hash.
        first: (String, String),
        /// The other.
        other: (String, String),
    },
    /// The same set with different scenarios.
    Scenarios {
        /// The set's title.
        set: String,
        /// First file, its set's size and hash.
        first: (String, String),
        /// The other.
        other: (String, String),
    },
    /// Parts that split the run into different numbers of shards.
    ShardCount {
        /// First file and its N.
        first: (String, usize),
        /// The other.
        other: (String, usize),
    },
    /// Two parts of the same shard.
    Duplicate {
        /// The shard index.
        index: usize,
        /// The two files.
        files: (String, String),
    },
    /// Shards not given.
    Missing {
        /// Their indices.
        missing: Vec<usize>,
        /// Of how many.
        count: usize,
    },
    /// A part whose content does not agree with its `"shard"` object.
    Malformed {
        /// The file.
        file: String,
        /// What is wrong.
        reason: String,
    },
}

impl fmt::Display for MergeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MergeError::NoParts => write!(f, "no parts to merge"),
            MergeError::NotAPart { file, reason } => {
                write!(
                    f,
                    "{file} is not a shard part ({reason}); parts are written by `eddy-sim eval --shard I/N --json FILE`"
                )
            }
            MergeError::Format { file, found } => {
                write!(f, "{file}: shard format {found}, this eddy-sim merges format {PART_FORMAT}")
            }
            MergeError::Mode { first, other } => {
                write!(f, "parts of different modes: {} is {} mode, {} is {} mode", first.0, first.1, other.0, other.1)
            }
            MergeError::Command { first, other } => {
                write!(f, "parts of different commands:\n  {}: {}\n  {}: {}", first.0, first.1, other.0, other.1)
            }
            MergeError::Weights { planner, first, other } => write!(
                f,
                "parts with different weights for planner {planner}: the file had SHA-256 {} for {} and {} for {} \
                 (it changed between shards)",
                first.1, first.0, other.1, other.0
            ),
            MergeError::Scenarios { set, first, other } => write!(
                f,
                "parts of different scenario sets for {set}: {} has {}, {} has {} (the scenario file or the \
                 generator changed between shards)",
                first.0, first.1, other.0, other.1
            ),
            MergeError::ShardCount { first, other } => write!(
                f,
                "parts of different splits: {} is one of {} shards, {} one of {}",
                first.0, first.1, other.0, other.1
            ),
            MergeError::Duplicate { index, files } => {
                write!(f, "shard {index} given twice: {} and {}", files.0, files.1)
            }
            MergeError::Missing { missing, count } => {
                let list: Vec<String> = missing.iter().map(|i| format!("{i}/{count}")).collect();
                write!(f, "missing shard{} {} of {count}", if missing.len() == 1 { "" } else { "s" }, list.join(", "))
            }
            MergeError::Malformed { file, reason } => write!(f, "{file}: {reason}"),
        }
    }
}

impl std::error::Error for MergeError {}

/// One scenario set, merged.
#[derive(Clone, Debug)]
pub struct MergedSet {
    /// Its title.
    pub title: String,
    /// `tc1` / `tc2` for the paper's own test case.
    pub paper_case: Option<String>,
    /// Every episode, in (planner, scenario) order.
    pub results: Vec<EpisodeResult>,
    /// The summary rows, as the unsharded run's.
    pub summaries: Vec<Summary>,
}

/// Parts merged.
#[derive(Clone, Debug)]
pub struct Merged {
    /// The first part's `"shard"` object (command, mode, planners).
    pub info: PartInfo,
    /// The planner labels.
    pub labels: Vec<String>,
    /// The sets.
    pub sets: Vec<MergedSet>,
}

impl Merged {
    /// The `--json` document the unsharded run writes.
    pub fn to_json(&self) -> Value {
        let several = self.sets.len() > 1;
        combine_json(
            self.sets
                .iter()
                .map(|s| to_json(&self.labels, &s.results, &s.summaries, several.then_some(s.title.as_str())))
                .collect(),
        )
    }
}

fn outcome_of(name: &str) -> Option<Outcome> {
    Some(match name {
        "goal" => Outcome::Goal,
        "collision" => Outcome::Collision,
        "out_of_bounds" => Outcome::OutOfBounds,
        "timeout" => Outcome::Timeout,
        _ => return None,
    })
}

/// An episode of a part's JSON back as a result (no timing, no fallbacks: those come from the
/// part's [`PlannerStats`]).
fn episode_of(e: &Value, planner: usize) -> Option<EpisodeResult> {
    let actions: Option<Vec<u8>> =
        e["actions"].as_array()?.iter().map(|a| a.as_u64().and_then(|a| u8::try_from(a).ok())).collect();
    Some(EpisodeResult {
        planner,
        scenario: usize::try_from(e["scenario"].as_u64()?).ok()?,
        record: EpisodeRecord {
            outcome: outcome_of(e["outcome"].as_str()?)?,
            steps: u32::try_from(e["steps"].as_u64()?).ok()?,
            time: e["time"].as_f64()?,
            energy: e["energy"].as_f64()?,
            total_reward: e["return"].as_f64()?,
            actions: actions?,
            fallbacks: 0,
            timing: Timing::default(),
            trajectory: Vec::new(),
        },
    })
}

fn merge_stats(parts: &[&PlannerStats]) -> (u64, TimingSummary) {
    let mut histogram = new_histogram();
    let (mut fallbacks, mut t) = (0u64, TimingSummary::default());
    let mut sum = 0u64;
    for s in parts {
        fallbacks += s.fallbacks;
        t.decisions += s.decisions;
        t.overruns += s.overruns;
        t.max_ns = t.max_ns.max(s.max_ns);
        sum = sum.saturating_add(s.sum_ns);
        for &[value, count] in &s.histogram {
            let _ = histogram.record_n(value, count);
        }
    }
    if t.decisions > 0 {
        t.mean_ns = sum as f64 / t.decisions as f64;
        t.median_ns = histogram.value_at_quantile(0.5).min(t.max_ns);
        t.p99_ns = histogram.value_at_quantile(0.99).min(t.max_ns);
    }
    (fallbacks, t)
}

/// Merges parts (`(file name, document)`, in any order) into the unsharded run's results.
pub fn merge(parts: &[(String, Value)]) -> Result<Merged, MergeError> {
    let mut merger = Merger::default();
    for (file, document) in parts {
        merger.add(file, document)?;
    }
    merger.finish()
}

/// [`merge`] one part at a time (a caller reading files can drop each document once added:
/// what is kept is the episodes' results and the planners' figures).
#[derive(Debug, Default)]
pub struct Merger {
    first: Option<(String, PartInfo)>,
    /// Per shard index: its file and, per set, its planners' figures.
    shards: Vec<Option<(String, Vec<Vec<PlannerStats>>)>>,
    /// Per set, the episodes so far.
    results: Vec<Vec<EpisodeResult>>,
}

impl Merger {
    /// Checks part `document` (read from `file`) against the parts added before and keeps its
    /// episodes.
    pub fn add(&mut self, file: &str, document: &Value) -> Result<(), MergeError> {
        let info = part_info(file, document)?;
        let Some((first_file, first)) = &self.first else {
            self.shards = vec![None; info.count];
            self.results = vec![Vec::new(); info.sets.len()];
            self.first = Some((file.to_owned(), info.clone()));
            return self.keep(file, document, info);
        };
        check_alike((first_file, first), (file, &info))?;
        self.keep(file, document, info)
    }

    fn keep(&mut self, file: &str, document: &Value, info: PartInfo) -> Result<(), MergeError> {
        let malformed = |reason: String| MergeError::Malformed { file: file.to_owned(), reason };
        let count = info.count;
        let slot = self
            .shards
            .get_mut(info.index)
            .ok_or_else(|| malformed(format!("shard {} of {count} does not exist", info.index)))?;
        if let Some((other, _)) = slot {
            return Err(MergeError::Duplicate { index: info.index, files: (other.clone(), file.to_owned()) });
        }
        let labels: Vec<&str> = info.planners.iter().map(|p| p.spec.as_str()).collect();
        let episodes = document["episodes"].as_array().ok_or_else(|| malformed("no \"episodes\" list".to_owned()))?;
        let mut remaining = episodes.iter();
        let mut kept: Vec<Vec<EpisodeResult>> = Vec::new();
        for set in &info.sets {
            let expected = info.shard().range(set.scenarios);
            if (set.first..set.end) != expected {
                return Err(malformed(format!(
                    "{}: scenarios {}..{}, but shard {} of a set of {} is {}..{}",
                    set.title,
                    set.first,
                    set.end,
                    info.shard(),
                    set.scenarios,
                    expected.start,
                    expected.end
                )));
            }
            if set.planners.len() != labels.len() {
                return Err(malformed(format!(
                    "{}: figures of {} planners, not {}",
                    set.title,
                    set.planners.len(),
                    labels.len()
                )));
            }
            let mut results = Vec::with_capacity(labels.len() * expected.len());
            for (p, label) in labels.iter().enumerate() {
                for scenario in expected.clone() {
                    let e = remaining.next().ok_or_else(|| malformed(format!("{}: too few episodes", set.title)))?;
                    let r = episode_of(e, p)
                        .filter(|r| r.scenario == scenario && e["planner"].as_str() == Some(*label))
                        .filter(|_| info.sets.len() == 1 || e["case"].as_str() == Some(set.title.as_str()))
                        .ok_or_else(|| {
                            malformed(format!(
                                "{}: episode {e} is not planner {label}'s scenario {scenario}",
                                set.title
                            ))
                        })?;
                    results.push(r);
                }
            }
            kept.push(results);
        }
        if remaining.next().is_some() {
            return Err(malformed("more episodes than its shard has".to_owned()));
        }
        for (all, mine) in self.results.iter_mut().zip(kept) {
            all.extend(mine);
        }
        *slot = Some((file.to_owned(), info.sets.into_iter().map(|s| s.planners).collect()));
        Ok(())
    }

    /// The merged results, once every shard is in.
    pub fn finish(self) -> Result<Merged, MergeError> {
        let Some((_, first)) = self.first else { return Err(MergeError::NoParts) };
        let count = first.count;
        let missing: Vec<usize> = (0..count).filter(|&i| self.shards[i].is_none()).collect();
        if !missing.is_empty() {
            return Err(MergeError::Missing { missing, count });
        }
        let labels: Vec<String> = first.planners.iter().map(|p| p.spec.clone()).collect();
        let mut sets = Vec::new();
        for (s, (set, mut results)) in first.sets.iter().zip(self.results).enumerate() {
            results.sort_by_key(|r| (r.planner, r.scenario));
            let mut summaries = summarise(&labels, &results);
            for (p, summary) in summaries.iter_mut().enumerate() {
                let stats: Vec<&PlannerStats> = self
                    .shards
                    .iter()
                    .flatten()
                    .filter_map(|(_, sets)| sets.get(s).and_then(|planners| planners.get(p)))
                    .collect();
                (summary.fallbacks, summary.timing) = merge_stats(&stats);
            }
            sets.push(MergedSet { title: set.title.clone(), paper_case: set.paper_case.clone(), results, summaries });
        }
        let mut info = first;
        info.index = 0;
        info.count = 1;
        Ok(Merged { info, labels, sets })
    }
}

/// The `"shard"` object of a part.
fn part_info(file: &str, document: &Value) -> Result<PartInfo, MergeError> {
    let shard = document.get("shard").ok_or_else(|| MergeError::NotAPart {
        file: file.to_owned(),
        reason: "it has no \"shard\" object".to_owned(),
    })?;
    if let Some(found) = shard.get("format").and_then(Value::as_u64)
        && found != u64::from(PART_FORMAT)
    {
        return Err(MergeError::Format { file: file.to_owned(), found: u32::try_from(found).unwrap_or(u32::MAX) });
    }
    serde_json::from_value(shard.clone())
        .map_err(|e| MergeError::NotAPart { file: file.to_owned(), reason: format!("its \"shard\" object: {e}") })
}

/// Refuses a part unlike the first: mode, command, weights, scenario sets, split, in that order.
fn check_alike((first_file, first): (&str, &PartInfo), (file, info): (&str, &PartInfo)) -> Result<(), MergeError> {
    let pair = |f: &str, s: &str| (f.to_owned(), s.to_owned());
    if info.mode != first.mode {
        return Err(MergeError::Mode { first: pair(first_file, &first.mode), other: pair(file, &info.mode) });
    }
    let specs = |i: &PartInfo| i.planners.iter().map(|p| p.spec.clone()).collect::<Vec<_>>();
    let titles = |i: &PartInfo| i.sets.iter().map(|s| s.title.clone()).collect::<Vec<_>>();
    if info.command != first.command || specs(info) != specs(first) || titles(info) != titles(first) {
        return Err(MergeError::Command { first: pair(first_file, &first.command), other: pair(file, &info.command) });
    }
    for (a, b) in first.planners.iter().zip(&info.planners) {
        if a.weights_sha256 != b.weights_sha256 {
            let hash = |p: &PartPlanner| p.weights_sha256.clone().unwrap_or_else(|| "(none)".to_owned());
            return Err(MergeError::Weights {
                planner: a.spec.clone(),
                first: pair(first_file, &hash(a)),
                other: pair(file, &hash(b)),
            });
        }
    }
    for (a, b) in first.sets.iter().zip(&info.sets) {
        if (a.scenarios, &a.scenarios_sha256) != (b.scenarios, &b.scenarios_sha256) {
            let what = |s: &PartSet| format!("{} scenarios, SHA-256 {}", s.scenarios, s.scenarios_sha256);
            return Err(MergeError::Scenarios {
                set: a.title.clone(),
                first: pair(first_file, &what(a)),
                other: pair(file, &what(b)),
            });
        }
    }
    if info.count != first.count {
        return Err(MergeError::ShardCount {
            first: (first_file.to_owned(), first.count),
            other: (file.to_owned(), info.count),
        });
    }
    Ok(())
}

/// The wall-clock fields of a summary's `decision_ns` (they differ between any two runs).
pub const WALL_CLOCK_FIELDS: [&str; 5] = ["mean", "median", "p99", "max", "overruns"];

/// Compares two `--json` documents: equal values, numbers bit for bit (as f64 bits, integers
/// exactly), except [`WALL_CLOCK_FIELDS`] of `summary[*].decision_ns`. The number of values
/// compared, or the first difference with its JSON path.
pub fn compare(a: &Value, b: &Value) -> Result<usize, String> {
    fn walk(a: &Value, b: &Value, path: &mut Vec<String>, n: &mut usize) -> Result<(), String> {
        let at = |path: &[String]| if path.is_empty() { "/".to_owned() } else { format!("/{}", path.join("/")) };
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                let wall = path.len() == 3 && path[0] == "summary" && path[2] == "decision_ns";
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    if wall && WALL_CLOCK_FIELDS.contains(&k.as_str()) {
                        continue;
                    }
                    path.push(k.clone());
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => walk(u, v, path, n)?,
                        _ => return Err(format!("{}: present in one document only", at(path))),
                    }
                    path.pop();
                }
                Ok(())
            }
            (Value::Array(x), Value::Array(y)) => {
                if x.len() != y.len() {
                    return Err(format!("{}: {} against {} entries", at(path), x.len(), y.len()));
                }
                for (i, (u, v)) in x.iter().zip(y).enumerate() {
                    path.push(i.to_string());
                    walk(u, v, path, n)?;
                    path.pop();
                }
                Ok(())
            }
            (Value::Number(x), Value::Number(y)) => {
                *n += 1;
                let same = match (x.as_u64(), y.as_u64(), x.as_i64(), y.as_i64()) {
                    (Some(u), Some(v), _, _) => u == v,
                    (_, _, Some(u), Some(v)) => u == v,
                    _ => x.is_f64() && y.is_f64() && x.as_f64().map(f64::to_bits) == y.as_f64().map(f64::to_bits),
                };
                if same { Ok(()) } else { Err(format!("{}: {x} against {y}", at(path))) }
            }
            _ => {
                *n += 1;
                if a == b { Ok(()) } else { Err(format!("{}: {a} against {b}", at(path))) }
            }
        }
    }
    let mut n = 0;
    walk(a, b, &mut Vec::new(), &mut n)?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_tile_the_set() {
        for total in [0usize, 1, 2, 7, 100, 1001] {
            for count in [1usize, 2, 3, 4, 7, 40] {
                let mut covered = Vec::new();
                for index in 0..count {
                    let r = Shard { index, count }.range(total);
                    assert!(r.len() <= total.div_ceil(count) && r.len() + 1 >= total / count, "{total} {count} {r:?}");
                    covered.extend(r);
                }
                assert_eq!(covered, (0..total).collect::<Vec<_>>(), "{total} in {count}");
            }
        }
    }

    #[test]
    fn shard_syntax() {
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { index: 2, count: 4 }));
        assert_eq!("0/1".parse::<Shard>(), Ok(Shard { index: 0, count: 1 }));
        for bad in ["4/4", "1/0", "-1/4", "1", "a/b", "1/4/5", ""] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.contains("0 <= I < N"), "{bad}: {e}");
        }
    }
}
