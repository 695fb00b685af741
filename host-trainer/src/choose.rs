//! Choosing the model to ship (issue 13): among the validated snapshots of a learner's runs,
//! the one with the best validation results. Only validation scenarios are read (drawn like
//! the test at other seeds: `scripts/validation-sets.sh`), never a test scenario.
//!
//! Candidates are (run, snapshot) pairs, one per line of each run's `validation.jsonl`, and
//! optionally, per run, the element-wise mean of its last K snapshots' weights
//! ([`average_snapshots`]), validated here on the run's own validation files. The key, best
//! first, of the policy that ships (IQN: adaptive phi; DQN: greedy):
//! 1. the Test Case 2 validation success rate;
//! 2. the Test Case 1 validation success rate;
//! 3. the out-of-bounds rate over both (lower first);
//! 4. the later step, then the run name.
//!
//! With [`Key::SuccessThenEnergy`] (`choose --energy-tie T`, issue 28) success still comes
//! first, but within a tolerance: a candidate's *shortfall* is its largest lag behind the
//! best candidate's success over the two test cases (0 for a candidate that is best in
//! both); every candidate whose shortfall is within `T` of the smallest one is tied on
//! success, and the tied ones are ordered by their energy per successful episode (the mean
//! of the two test cases'), lowest first, then by the key above. The rest follow by the key
//! above. A tolerance of about one standard error of a success rate (0.01-0.02 for 500
//! episodes) treats differences the validation cannot resolve as ties.
//!
//! Taking the maximum of many noisy candidates overrates the winner (its validation success
//! is the largest of ~100 draws, each with a standard error of ~0.017). With `--confirm
//! FILE...` the choice has a second stage ([`confirm`]): the best `--confirm-top N` candidates
//! of the first ranking are validated again on independent validation files (another seed),
//! and ranked by their success pooled over both stages' episodes, the same key; the shipped
//! candidate is the best of that second ranking. Both stages read validation scenarios only.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use eddy_core::{DqnWeights, IqnWeights, NetworkWeights, Risk, decode_into};
use serde::Serialize;

use crate::config::{Algo, TrainConfig, ValidationSet, config_path, read_validation_log};
use crate::env::load_validation_set;
use crate::eval::{EvalSummary, evaluate_dqn, evaluate_iqn};
use crate::export::{encode, sha256_hex, write_weight_file};
use crate::learner::TargetRule;

/// One validated network.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// The run directory.
    pub dir: PathBuf,
    /// The run's name (its directory's).
    pub run: String,
    /// What the candidate is: `step N` or `mean of K snapshots, steps A-B`.
    pub label: String,
    /// The learner.
    pub algo: Algo,
    /// The IQN target rule (None for DQN).
    pub target_rule: Option<TargetRule>,
    /// The boundary penalty of boundary-aware training (None: the paper's open map).
    pub boundary_penalty: Option<f64>,
    /// The run's seed.
    pub seed: u64,
    /// Step of the snapshot (the last one for a mean).
    pub step: u64,
    /// The `.eddy` file.
    pub weights: PathBuf,
    /// Its SHA-256.
    pub sha256: String,
    /// Validation results, one per file.
    pub sets: Vec<ValidationSet>,
    /// Second-stage validation results ([`confirm`]), one per confirmation file; empty
    /// when the candidate was not confirmed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub confirm: Vec<ValidationSet>,
}

/// The validation cases a single-vessel choice ranks by, first the one that decides first.
pub const SINGLE_CASES: &[&str] = &["TC2", "TC1"];

/// The one validation case of a multi-vessel choice ([`crate::multi_train::MULTI_CASE`]).
pub const MULTI_CASES: &[&str] = &[crate::multi_train::MULTI_CASE];

impl Candidate {
    /// The validation cases this candidate is ranked by ([`SINGLE_CASES`], [`MULTI_CASES`]).
    pub fn cases(&self) -> &'static [&'static str] {
        if self.algo.is_multi() { MULTI_CASES } else { SINGLE_CASES }
    }

    /// The shipped policy's results on the validation set of `case` (`TC1`, `TC2`, `multi`).
    pub fn policy(&self, case: &str) -> Option<&EvalSummary> {
        Self::summaries(&self.sets, case).next()
    }

    /// The shipped policy's results on the first confirmation set of `case` (the ranking pools every one).
    pub fn confirmed(&self, case: &str) -> Option<&EvalSummary> {
        Self::summaries(&self.confirm, case).next()
    }

    /// The shipped policy's results on every set of `case` in `sets` (several files of one
    /// case, e.g. the multi-vessel confirmation files of seeds 202 and 505, count each).
    fn summaries<'a, 'c>(
        sets: &'a [ValidationSet],
        case: &'c str,
    ) -> impl Iterator<Item = &'a EvalSummary> + use<'a, 'c> {
        sets.iter()
            .filter(move |s| s.test_case.as_deref() == Some(case))
            .map(|s| s.adaptive.as_ref().unwrap_or(&s.greedy))
    }

    /// (successes, out of bounds, episodes) of `case` over `summaries`; `None` without one.
    fn tally<'a>(summaries: impl Iterator<Item = &'a EvalSummary>) -> Option<(f64, f64, f64)> {
        summaries.fold(None, |acc, p| {
            let (s, o, n) = acc.unwrap_or((0.0, 0.0, 0.0));
            let m = p.episodes as f64;
            Some((s + p.success_rate * m, o + p.out_of_bounds_rate * m, n + m))
        })
    }

    /// The shipped policy's results on every file of `case`, both stages.
    fn both_stages<'a, 'c>(&'a self, case: &'c str) -> impl Iterator<Item = &'a EvalSummary> + use<'a, 'c> {
        Self::summaries(&self.sets, case).chain(Self::summaries(&self.confirm, case))
    }

    /// (successes, out of bounds, episodes) of `case`, over both stages and every file of it.
    fn pooled(&self, case: &str) -> Option<(f64, f64, f64)> {
        Self::tally(self.both_stages(case))
    }

    /// Success rate of `case` over both stages' episodes (the first stage's alone when the
    /// candidate was not confirmed).
    pub fn pooled_success(&self, case: &str) -> Option<f64> {
        self.pooled(case).map(|(s, _, n)| s / n)
    }

    fn success(&self, case: &str) -> f64 {
        self.pooled_success(case).unwrap_or(-1.0)
    }

    fn out_of_bounds(&self) -> f64 {
        self.cases().iter().rev().filter_map(|c| self.pooled(c)).map(|(_, o, n)| o / n).sum()
    }

    /// Energy per successful episode of `case`, over both stages (weighted by successes).
    fn pooled_energy(&self, case: &str) -> Option<f64> {
        let (mut energy, mut wins) = (0.0, 0.0);
        for p in self.both_stages(case) {
            let w = p.success_rate * p.episodes as f64;
            if let Some(e) = p.energy_mean {
                energy += e * w;
                wins += w;
            }
        }
        (wins > 0.0).then(|| energy / wins)
    }

    /// The mean over the cases (TC1 and TC2; multi) of [`Candidate::pooled_energy`]
    /// (infinite without a success in one).
    pub fn energy(&self) -> f64 {
        let energies: Option<Vec<f64>> = self.cases().iter().rev().map(|c| self.pooled_energy(c)).collect();
        match energies {
            Some(e) if !e.is_empty() => e.iter().sum::<f64>() / e.len() as f64,
            _ => f64::INFINITY,
        }
    }

    fn order(&self, other: &Candidate) -> Ordering {
        // Confirmed candidates first (the second stage's ranking), then the rest.
        self.confirm
            .is_empty()
            .cmp(&other.confirm.is_empty())
            .then_with(|| {
                self.cases().iter().fold(Ordering::Equal, |o, c| o.then(other.success(c).total_cmp(&self.success(c))))
            })
            .then(self.out_of_bounds().total_cmp(&other.out_of_bounds()))
            .then(other.step.cmp(&self.step))
            .then(self.run.cmp(&other.run))
    }
}

/// How candidates are ranked (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Key {
    /// TC2 success, TC1 success, out of bounds, the later step.
    Success,
    /// Success within `tie` of the best, then energy, then [`Key::Success`].
    SuccessThenEnergy {
        /// Shortfalls within this of the smallest count as tied on success.
        tie: f64,
    },
}

impl Key {
    /// The rule as written into the shipped metadata.
    pub fn describe(self) -> String {
        match self {
            Key::Success => "TC2 success of the shipped policy, then TC1 success, then out of bounds, then the later \
                             step"
                .to_owned(),
            Key::SuccessThenEnergy { tie } => format!(
                "success within {tie} of the best (the largest lag behind the best candidate over TC1 and TC2), then \
                 energy per successful episode (mean of TC1 and TC2), then TC2 success, TC1 success, out of bounds, \
                 the later step"
            ),
        }
    }
}

/// Sorts `all` best first by `key`; confirmed candidates (the second stage's) come first
/// and are ranked among themselves, on both stages' episodes pooled.
pub fn sort(all: &mut [Candidate], key: Key) {
    all.sort_by(Candidate::order);
    let Key::SuccessThenEnergy { tie } = key else { return };
    let confirmed = all.iter().take_while(|c| !c.confirm.is_empty()).count();
    let (first, rest) = all.split_at_mut(confirmed);
    for group in [first, rest] {
        let best = |case: &str| group.iter().map(|c| c.success(case)).fold(f64::NEG_INFINITY, f64::max);
        let cases = group.first().map_or(SINGLE_CASES, Candidate::cases);
        let bests: Vec<f64> = cases.iter().map(|c| best(c)).collect();
        let shortfall = |c: &Candidate| {
            cases.iter().zip(&bests).map(|(case, b)| b - c.success(case)).fold(f64::NEG_INFINITY, f64::max)
        };
        let least = group.iter().map(shortfall).fold(f64::INFINITY, f64::min);
        let tied = |c: &Candidate| shortfall(c) <= least + tie;
        group.sort_by(|a, b| {
            tied(b)
                .cmp(&tied(a))
                // equal so far: both tied or both not
                .then_with(|| if tied(a) { a.energy().total_cmp(&b.energy()) } else { Ordering::Equal })
                .then_with(|| a.order(b))
        });
    }
}

fn run_config(dir: &Path) -> Result<TrainConfig> {
    let path = config_path(dir);
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a training configuration", path.display()))
}

fn name(dir: &Path) -> String {
    dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| dir.display().to_string())
}

/// The validated snapshots of one run.
pub fn snapshots(dir: &Path) -> Result<Vec<Candidate>> {
    let config = run_config(dir)?;
    let log = read_validation_log(dir)?;
    if log.is_empty() {
        bail!(
            "{} has no validation.jsonl records: train with --validate FILE... (scripts/validation-sets.sh)",
            dir.display()
        );
    }
    Ok(log
        .into_iter()
        .map(|r| Candidate {
            dir: dir.to_owned(),
            run: name(dir),
            label: format!("step {}", r.step),
            algo: config.algo,
            target_rule: config.algo.is_iqn().then_some(config.learn.target_rule),
            boundary_penalty: config.boundary_penalty,
            seed: config.seed,
            step: r.step,
            weights: dir.join(&r.snapshot),
            sha256: r.sha256,
            sets: r.sets,
            confirm: Vec::new(),
        })
        .collect())
}

fn read_weights<W: NetworkWeights>(path: &Path, zeroed: fn() -> W) -> Result<Box<W>> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut w = Box::new(zeroed());
    decode_into(&bytes, w.as_mut()).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    Ok(w)
}

fn mean_of<W: NetworkWeights>(paths: &[PathBuf], zeroed: fn() -> W) -> Result<Vec<u8>> {
    let mut sum = vec![0.0f64; W::PARAMS];
    for path in paths {
        let w = read_weights(path, zeroed)?;
        let mut i = 0;
        w.for_each_param(&mut |v| {
            if let Some(s) = sum.get_mut(i) {
                *s += f64::from(v);
            }
            i += 1;
        });
    }
    let n = paths.len() as f64;
    let flat: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
    let mut out = Box::new(zeroed());
    let mut offset = 0;
    for t in W::TENSORS {
        let values = flat.get(offset..offset + t.len()).context("parameter count")?;
        out.set_tensor(t.name, values).map_err(|e| anyhow!("{}: {e}", t.name))?;
        offset += t.len();
    }
    encode(out.as_ref(), &mut Box::new(zeroed()))
}

/// The element-wise mean (in f64, rounded to f32) of the weights of `paths`, encoded.
pub fn average_snapshots(algo: Algo, paths: &[PathBuf]) -> Result<Vec<u8>> {
    if paths.is_empty() {
        bail!("nothing to average");
    }
    match algo {
        Algo::Iqn => mean_of(paths, IqnWeights::zeroed),
        Algo::Dqn => mean_of(paths, DqnWeights::zeroed),
        Algo::MultiIqn => mean_of(paths, eddy_core::multi::MultiIqnWeights::zeroed),
        Algo::MultiDqn => mean_of(paths, eddy_core::multi::MultiDqnWeights::zeroed),
    }
}

/// Validates the `.eddy` file `weights` (of `algo`) on `files`: IQN adaptive and phi = 1
/// with the paper's fixed fractions, DQN greedy.
pub fn validate_file(algo: Algo, weights: &Path, files: &[PathBuf]) -> Result<Vec<ValidationSet>> {
    // Decoded once, run on every file.
    let (iqn, dqn) = match algo {
        Algo::Iqn => (Some(read_weights(weights, IqnWeights::zeroed)?), None),
        Algo::Dqn => (None, Some(read_weights(weights, DqnWeights::zeroed)?)),
        Algo::MultiIqn | Algo::MultiDqn => return crate::multi_train::validate_multi_file(algo, weights, files),
    };
    let mut sets = Vec::new();
    for file in files {
        let (test_case, scenarios) = load_validation_set(file)?;
        let (greedy, adaptive) = match (&iqn, &dqn) {
            (Some(w), _) => {
                (evaluate_iqn(w, Risk::Fixed(1.0), &scenarios)?, Some(evaluate_iqn(w, Risk::Adaptive, &scenarios)?))
            }
            (None, Some(w)) => (evaluate_dqn(w, &scenarios)?, None),
            (None, None) => bail!("no weights"),
        };
        sets.push(ValidationSet { file: file.clone(), test_case, greedy, adaptive });
    }
    Ok(sets)
}

/// The mean of the last `k` of a run's validated snapshots (`snaps`, as [`snapshots`] read
/// them) as a candidate, written to `DIR/snapshots/mean-last-K.eddy` and validated on the
/// run's validation files.
pub fn averaged(dir: &Path, snaps: &[Candidate], k: usize) -> Result<Option<Candidate>> {
    let mut snaps = snaps.to_vec();
    snaps.sort_by_key(|c| c.step);
    if snaps.len() < k || k < 2 {
        return Ok(None);
    }
    let last = &snaps[snaps.len() - k..];
    let paths: Vec<PathBuf> = last.iter().map(|c| c.weights.clone()).collect();
    let first = &last[0];
    let bytes = average_snapshots(first.algo, &paths)?;
    let out = dir.join("snapshots").join(format!("mean-last-{k}.eddy"));
    let sha256 = write_weight_file(&out, &bytes)?;
    let files: Vec<PathBuf> = first.sets.iter().map(|s| s.file.clone()).collect();
    let sets = validate_file(first.algo, &out, &files)?;
    let end = &last[k - 1];
    Ok(Some(Candidate {
        label: format!("mean of {k} snapshots, steps {}-{}", first.step, end.step),
        step: end.step,
        weights: out,
        sha256,
        sets,
        ..end.clone()
    }))
}

/// Ranks the validated snapshots of `dirs` (all of one learner), best first; for each `k` of
/// `average`, each run's mean of its last k snapshots competes too.
pub fn rank(dirs: &[PathBuf], average: &[usize], key: Key) -> Result<Vec<Candidate>> {
    if let Some(k) = average.iter().find(|&&k| k < 2) {
        bail!("--average {k}: a mean needs at least 2 snapshots");
    }
    let mut all = Vec::new();
    for dir in dirs {
        let snaps = snapshots(dir)?;
        let mut means = Vec::new();
        for &k in average {
            means.extend(averaged(dir, &snaps, k)?);
        }
        all.extend(snaps);
        all.extend(means);
    }
    let Some(first) = all.first() else { bail!("no run directories given") };
    if let Some(other) = all.iter().find(|c| c.algo != first.algo) {
        bail!("{} and {} hold different learners; choose per learner", first.dir.display(), other.dir.display());
    }
    sort(&mut all, key);
    Ok(all)
}

/// The second stage of the choice: validates the best `top` candidates of `ranked` (a
/// [`rank`] result; candidates with the same weights, by SHA-256, count once and share the
/// results) on the independent validation `files`, and ranks again, confirmed candidates
/// first by their success pooled over both stages. The candidates are validated on `threads`
/// workers of eddy-sim's pool (one candidate a job; each validation is one thread's, so the
/// figures do not depend on `threads`); `progress` hears how many are done.
pub fn confirm(
    mut ranked: Vec<Candidate>,
    files: &[PathBuf],
    top: usize,
    key: Key,
    threads: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<Candidate>> {
    if files.is_empty() {
        bail!("--confirm needs at least one validation file");
    }
    let first: std::collections::BTreeSet<&Path> =
        ranked.iter().flat_map(|c| c.sets.iter().map(|s| s.file.as_path())).collect();
    if let Some(f) = files.iter().find(|f| first.contains(f.as_path())) {
        bail!("{}: a confirmation file must be independent of the first stage's validation files", f.display());
    }
    // The first `top` distinct weights, in rank order.
    let mut jobs: Vec<(String, Algo, PathBuf)> = Vec::new();
    for c in &ranked {
        if jobs.len() == top {
            break;
        }
        if !jobs.iter().any(|(sha, _, _)| *sha == c.sha256) {
            jobs.push((c.sha256.clone(), c.algo, c.weights.clone()));
        }
    }
    struct Confirmer<'a> {
        jobs: &'a [(String, Algo, PathBuf)],
        files: &'a [PathBuf],
    }
    impl eddy_sim::pool::Worker for Confirmer<'_> {
        type Output = Vec<ValidationSet>;
        type Report = ();
        type Error = anyhow::Error;
        fn run(&mut self, job: usize) -> Result<Vec<ValidationSet>> {
            let (_, algo, weights) = self.jobs.get(job).ok_or_else(|| anyhow::anyhow!("job {job} out of range"))?;
            validate_file(*algo, weights, self.files)
        }
        fn finish(self) -> Result<()> {
            Ok(())
        }
    }
    let pooled = eddy_sim::pool::run(jobs.len(), threads, || Ok(Confirmer { jobs: &jobs, files }), progress)?;
    let done: std::collections::BTreeMap<&str, Vec<ValidationSet>> =
        jobs.iter().map(|(sha, _, _)| sha.as_str()).zip(pooled.outputs).collect();
    for c in ranked.iter_mut() {
        c.confirm = done.get(c.sha256.as_str()).cloned().unwrap_or_default();
    }
    sort(&mut ranked, key);
    Ok(ranked)
}

fn cell(p: Option<&EvalSummary>) -> String {
    p.map_or("-".to_owned(), |p| format!("{:.3} +- {:.3}", p.success_rate, p.success_se))
}

fn oob(p: Option<&EvalSummary>) -> String {
    p.map_or("-".to_owned(), |p| format!("{:.3}", p.out_of_bounds_rate))
}

fn energy(p: Option<&EvalSummary>) -> String {
    p.and_then(|p| p.energy_mean).map_or("-".to_owned(), |e| format!("{e:.2}"))
}

/// The ranking as a Markdown table (the first `top` rows, and each run's best).
pub fn table(ranked: &[Candidate], top: usize) -> String {
    let policy = if ranked.first().is_some_and(|c| c.algo.is_iqn()) { "adaptive" } else { "greedy" };
    let cases = ranked.first().map_or(SINGLE_CASES, Candidate::cases);
    let mut header = String::from("| rank | run | candidate | target rule | boundary | seed |");
    let mut rule = String::from("|---:|---|---|---|---|---:|");
    for case in cases {
        header.push_str(&format!(" {case} success | {case} out of bounds | {case} energy |"));
        rule.push_str("---:|---:|---:|");
    }
    for case in cases {
        header.push_str(&format!(" {case} greedy |"));
        rule.push_str("---:|");
    }
    let mut out = format!(
        "Validation success ({policy} policy; +- one standard error, sqrt(p (1 - p) / n)), best first.\n\n{header}\n{rule}\n"
    );
    let mut seen = std::collections::BTreeSet::new();
    for (i, c) in ranked.iter().enumerate() {
        let first_of_run = seen.insert(c.run.clone());
        if i >= top && !first_of_run {
            continue;
        }
        let greedy = |case: &str| {
            let set = c.sets.iter().find(|s| s.test_case.as_deref() == Some(case));
            match set {
                Some(s) if s.adaptive.is_some() => format!("{:.3}", s.greedy.success_rate),
                _ => "-".to_owned(),
            }
        };
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |",
            i + 1,
            c.run,
            c.label,
            c.target_rule.map_or("-".to_owned(), |r| format!("{r:?}").to_lowercase()),
            c.boundary_penalty.map_or("open".to_owned(), |p| format!("terminal {p}")),
            c.seed,
        ));
        for case in cases {
            let p = c.policy(case);
            out.push_str(&format!(" {} | {} | {} |", cell(p), oob(p), energy(p)));
        }
        for case in cases {
            out.push_str(&format!(" {} |", greedy(case)));
        }
        out.push('\n');
    }
    out
}

/// The second stage's ranking as a Markdown table: every confirmed candidate, best first.
pub fn confirm_table(ranked: &[Candidate]) -> String {
    let cases = ranked.first().map_or(SINGLE_CASES, Candidate::cases);
    let mut header = String::from("| rank | run | candidate |");
    let mut rule = String::from("|---:|---|---|");
    for case in cases {
        header.push_str(&format!(" {case} first | {case} confirm | {case} pooled |"));
        rule.push_str("---:|---:|---:|");
    }
    let names =
        |sep: &str, order: &mut dyn Iterator<Item = &&str>| order.map(|c| c.to_string()).collect::<Vec<_>>().join(sep);
    header.push_str(&format!(
        " out of bounds pooled ({}) | energy pooled ({}) |",
        names(" + ", &mut cases.iter().rev()),
        names(" / ", &mut cases.iter())
    ));
    rule.push_str("---:|---:|");
    let mut out = format!(
        "Second stage (--confirm): the first stage's best, validated again on independent files; \
         ranked by success pooled over both stages (+- one standard error).\n\n{header}\n{rule}\n"
    );
    let rate = |t: Option<(f64, f64, f64)>| t.map_or("-".to_owned(), |(s, _, n)| format!("{:.3}", s / n));
    let pooled = |c: &Candidate, case: &str| match c.pooled(case) {
        Some((s, _, n)) => {
            let p = s / n;
            format!("{p:.3} +- {:.3}", (p * (1.0 - p) / n).sqrt())
        }
        None => "-".to_owned(),
    };
    for (i, c) in ranked.iter().take_while(|c| !c.confirm.is_empty()).enumerate() {
        out.push_str(&format!("| {} | {} | {} |", i + 1, c.run, c.label));
        for case in cases {
            let (first, second) = (
                Candidate::tally(Candidate::summaries(&c.sets, case)),
                Candidate::tally(Candidate::summaries(&c.confirm, case)),
            );
            out.push_str(&format!(" {} | {} | {} |", rate(first), rate(second), pooled(c, case)));
        }
        let energies: Vec<String> =
            cases.iter().map(|case| c.pooled_energy(case).map_or("-".to_owned(), |e| format!("{e:.2}"))).collect();
        out.push_str(&format!(" {:.3} | {} |\n", c.out_of_bounds(), energies.join(" / ")));
    }
    out
}

/// What `choose --out` writes next to the shipped `.eddy`.
#[derive(Serialize)]
pub struct ChosenMeta<'a> {
    /// `iqn` or `dqn`.
    pub architecture: Algo,
    /// The weight file's name.
    pub weights_file: String,
    /// SHA-256 of the weight file.
    pub sha256: String,
    /// Its size in bytes.
    pub bytes: usize,
    /// The candidate (run, snapshot, validation results).
    pub chosen: &'a Candidate,
    /// The run's training configuration.
    pub training_config: TrainConfig,
    /// The rule that chose it.
    pub rule: String,
    /// The exporting program.
    pub exported_by: String,
}

/// The selection rule, as written into the metadata: `key` on validation files only, in one
/// stage or (`confirmed`) two.
pub fn rule(key: Key, confirmed: bool) -> String {
    if confirmed {
        format!(
            "validation only (scripts/validation-sets.sh), two stages: the first stage's best candidates ({}) \
             validated again on independent files (another seed), ranked by the same key over both stages' \
             episodes pooled",
            key.describe()
        )
    } else {
        format!("validation only (scripts/validation-sets.sh): {}", key.describe())
    }
}

/// Copies the chosen candidate's weights to `out` and writes `out` with `.json`.
pub fn export(c: &Candidate, out: &Path, key: Key) -> Result<String> {
    let bytes = std::fs::read(&c.weights).with_context(|| format!("cannot read {}", c.weights.display()))?;
    if sha256_hex(&bytes) != c.sha256 {
        bail!("{}: its SHA-256 is not the validated one (the file changed after validation)", c.weights.display());
    }
    let sha256 = write_weight_file(out, &bytes)?;
    let meta = ChosenMeta {
        architecture: c.algo,
        weights_file: out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        sha256: sha256.clone(),
        bytes: bytes.len(),
        chosen: c,
        training_config: run_config(&c.dir)?,
        rule: rule(key, !c.confirm.is_empty()),
        exported_by: format!("eddy-trainer {}", env!("CARGO_PKG_VERSION")),
    };
    let json = serde_json::to_vec_pretty(&meta)?;
    crate::checkpoint::write_atomic(&out.with_extension("json"), |w| Ok(w.write_all(&json)?))?;
    Ok(sha256)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A candidate with these adaptive-policy validation results per test case: (success,
    /// energy per successful episode), 500 episodes each, and `confirm` as a second stage.
    fn candidate(run: &str, tc1: (f64, f64), tc2: (f64, f64), confirm: Option<((f64, f64), (f64, f64))>) -> Candidate {
        let summary = |(success, energy): (f64, f64)| EvalSummary {
            episodes: 500,
            return_mean: 0.0,
            return_se: 0.0,
            success_rate: success,
            success_se: (success * (1.0 - success) / 500.0).sqrt(),
            out_of_bounds_rate: 0.0,
            collision_rate: 1.0 - success,
            time_mean: Some(35.0),
            energy_mean: Some(energy),
        };
        let sets = |a, b| {
            [("TC1", a), ("TC2", b)]
                .into_iter()
                .map(|(case, r)| ValidationSet {
                    file: PathBuf::from(format!("{case}.json")),
                    test_case: Some(case.to_owned()),
                    greedy: summary(r),
                    adaptive: Some(summary(r)),
                })
                .collect::<Vec<_>>()
        };
        Candidate {
            dir: PathBuf::from(run),
            run: run.to_owned(),
            label: "step 1".to_owned(),
            algo: Algo::Iqn,
            target_rule: None,
            boundary_penalty: None,
            seed: 0,
            step: 1,
            weights: PathBuf::from(format!("{run}.eddy")),
            sha256: run.to_owned(),
            sets: sets(tc1, tc2),
            confirm: confirm.map(|(a, b)| sets(a, b)).unwrap_or_default(),
        }
    }

    fn runs(all: &[Candidate]) -> Vec<&str> {
        all.iter().map(|c| c.run.as_str()).collect()
    }

    #[test]
    fn success_then_energy_breaks_near_ties_by_energy() {
        // best: 0.96 / 0.82; b lags by 0.005 at 80 % of a's energy; c lags by 0.06.
        let all = [
            candidate("a", (0.96, 100.0), (0.82, 110.0), None),
            candidate("b", (0.955, 80.0), (0.815, 90.0), None),
            candidate("c", (0.90, 60.0), (0.80, 70.0), None),
            candidate("d", (0.97, 95.0), (0.70, 95.0), None),
        ];
        let ranked = |key| {
            let mut v = all.to_vec();
            sort(&mut v, key);
            v
        };
        assert_eq!(runs(&ranked(Key::Success)), ["a", "b", "c", "d"]);
        // d is best in TC1 (0.97), so a lags by 0.01 there and b by 0.015: both within 0.02.
        assert_eq!(runs(&ranked(Key::SuccessThenEnergy { tie: 0.02 })), ["b", "a", "c", "d"]);
        // With a tolerance of 0.004 b (0.015 behind) is no longer tied with a (0.01).
        assert_eq!(runs(&ranked(Key::SuccessThenEnergy { tie: 0.004 })), ["a", "b", "c", "d"]);
        // A wide tolerance ties everyone: energy alone.
        assert_eq!(runs(&ranked(Key::SuccessThenEnergy { tie: 1.0 })), ["c", "b", "d", "a"]);
    }

    #[test]
    fn energy_is_pooled_over_both_stages_by_successes() {
        let c = candidate("a", (0.5, 100.0), (1.0, 50.0), Some(((1.0, 40.0), (1.0, 50.0))));
        // TC1: 250 wins at 100 and 500 at 40: 60; TC2: 50 throughout.
        assert!((c.pooled_energy("TC1").unwrap() - 60.0).abs() < 1e-12);
        assert!((c.energy() - 55.0).abs() < 1e-12);
        // confirmed candidates stay first and are ranked among themselves.
        let mut v = vec![candidate("x", (0.99, 1.0), (0.99, 1.0), None), c];
        sort(&mut v, Key::SuccessThenEnergy { tie: 1.0 });
        assert_eq!(runs(&v), ["a", "x"]);
    }

    #[test]
    fn several_files_of_one_case_are_pooled_episode_by_episode() {
        // The multi-vessel second stage: two files of case `multi`, 100 and 500 episodes.
        let mut c = multi("a", (0.80, 90.0));
        c.sets[0].greedy.episodes = 100;
        c.sets[0].adaptive.as_mut().unwrap().episodes = 100;
        let mut small = c.sets[0].clone();
        small.file = PathBuf::from("seed202.json");
        for p in [&mut small.greedy, small.adaptive.as_mut().unwrap()] {
            p.success_rate = 0.60;
            p.energy_mean = Some(60.0);
        }
        let mut large = small.clone();
        large.file = PathBuf::from("seed505.json");
        for p in [&mut large.greedy, large.adaptive.as_mut().unwrap()] {
            p.episodes = 500;
            p.success_rate = 0.90;
            p.energy_mean = Some(30.0);
        }
        c.confirm = vec![small, large];
        // 80 + 60 + 450 successes of 700 episodes.
        let (s, _, n) = c.pooled("multi").unwrap();
        assert_eq!((s, n), (590.0, 700.0));
        assert!((c.pooled_success("multi").unwrap() - 590.0 / 700.0).abs() < 1e-12);
        // Energy per success: (80 * 90 + 60 * 60 + 450 * 30) / 590.
        let energy = (80.0 * 90.0 + 60.0 * 60.0 + 450.0 * 30.0) / 590.0;
        assert!((c.pooled_energy("multi").unwrap() - energy).abs() < 1e-9);
        // The table's confirm column pools the two files: 510 / 600.
        let t = confirm_table(std::slice::from_ref(&c));
        assert!(t.contains("| 0.800 | 0.850 | 0.843 +- 0.014 |"), "{t}");
    }

    /// A multi-vessel candidate: one validation set, case `multi`.
    fn multi(run: &str, (success, energy): (f64, f64)) -> Candidate {
        let mut c = candidate(run, (success, energy), (success, energy), None);
        c.algo = Algo::MultiIqn;
        c.sets.truncate(1);
        c.sets[0].test_case = Some(MULTI_CASES[0].to_owned());
        c
    }

    #[test]
    fn a_multi_vessel_choice_ranks_by_its_one_case() {
        let all = [multi("a", (0.80, 90.0)), multi("b", (0.79, 70.0)), multi("c", (0.60, 50.0))];
        let mut v = all.to_vec();
        sort(&mut v, Key::Success);
        assert_eq!(runs(&v), ["a", "b", "c"]);
        sort(&mut v, Key::SuccessThenEnergy { tie: 0.02 });
        assert_eq!(runs(&v), ["b", "a", "c"]);
        assert!((v[0].energy() - 70.0).abs() < 1e-12);
        let t = table(&v, 10);
        assert!(t.contains("| multi success | multi out of bounds | multi energy | multi greedy |"), "{t}");
        assert!(!t.contains("TC1"), "{t}");
        assert_eq!(t.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| rank")).count(), 3);
    }

    #[test]
    fn the_single_vessel_tables_keep_their_columns() {
        let mut c = candidate("a", (0.9, 80.0), (0.8, 90.0), None);
        let t = table(std::slice::from_ref(&c), 1);
        assert!(t.contains(
            "| rank | run | candidate | target rule | boundary | seed | TC2 success | TC2 out of bounds | TC2 energy | \
             TC1 success | TC1 out of bounds | TC1 energy | TC2 greedy | TC1 greedy |\n\
             |---:|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n"
        ));
        assert!(t.contains("| 1 | a | step 1 | - | open | 0 | 0.800 +- 0.018 | 0.000 | 90.00 | 0.900 +- 0.013 | 0.000 | 80.00 | 0.800 | 0.900 |"), "{t}");
        c.confirm = c.sets.clone();
        let t = confirm_table(std::slice::from_ref(&c));
        assert!(t.contains(
            "| rank | run | candidate | TC2 first | TC2 confirm | TC2 pooled | TC1 first | TC1 confirm | TC1 pooled | \
             out of bounds pooled (TC1 + TC2) | energy pooled (TC2 / TC1) |\n\
             |---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n"
        ), "{t}");
        assert!(t.contains("| 1 | a | step 1 | 0.800 | 0.800 | 0.800 +- 0.013 | 0.900 | 0.900 | 0.900 +- 0.009 | 0.000 | 90.00 / 80.00 |"), "{t}");
    }
}
