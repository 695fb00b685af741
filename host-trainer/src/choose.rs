//! Choosing the model to ship (issue 5): among the runs of one learner, the checkpoint whose
//! training-time evaluation is best. Only the training evaluation is read (the 30 fixed
//! training-evaluation scenarios of the run's config), never a test scenario.
//!
//! Each candidate is a run's newest checkpoint (what `export` would write), judged by the
//! evaluation made at that checkpoint's step (`last_eval` in its metadata). The key, best
//! first: finished runs before unfinished ones; then the success rate (IQN: the mean of the
//! greedy and the adaptive rate, both of which the paper reports; DQN: greedy); then the mean
//! return (IQN: the mean of both); then the lower seed.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use crate::checkpoint;
use crate::eval::EvalSummary;
use crate::learner::TargetRule;
use crate::train::{Algo, Meta, read_eval_log};

/// One run's newest checkpoint and its training-time evaluation.
#[derive(Clone, Debug)]
pub struct Candidate {
    /// The run directory.
    pub dir: PathBuf,
    /// The learner.
    pub algo: Algo,
    /// The IQN target rule (None for DQN).
    pub target_rule: Option<TargetRule>,
    /// The run's seed.
    pub seed: u64,
    /// Steps of the checkpoint.
    pub step: u64,
    /// Steps the run is configured for.
    pub total_steps: u64,
    /// Greedy evaluation at the checkpoint.
    pub greedy: EvalSummary,
    /// Adaptive evaluation at the checkpoint (IQN).
    pub adaptive: Option<EvalSummary>,
}

impl Candidate {
    /// The run reached its configured step count.
    pub fn finished(&self) -> bool {
        self.step >= self.total_steps
    }

    /// The success rate the ranking uses.
    pub fn success(&self) -> f64 {
        match &self.adaptive {
            Some(a) => 0.5 * (self.greedy.success_rate + a.success_rate),
            None => self.greedy.success_rate,
        }
    }

    /// The mean return the ranking uses.
    pub fn return_mean(&self) -> f64 {
        match &self.adaptive {
            Some(a) => 0.5 * (self.greedy.return_mean + a.return_mean),
            None => self.greedy.return_mean,
        }
    }

    fn order(&self, other: &Candidate) -> Ordering {
        other
            .finished()
            .cmp(&self.finished())
            .then(other.success().total_cmp(&self.success()))
            .then(other.return_mean().total_cmp(&self.return_mean()))
            .then(self.seed.cmp(&other.seed))
    }
}

/// Reads the candidate of one run directory.
pub fn candidate(dir: &Path) -> Result<Candidate> {
    let Some((loaded, _)) = checkpoint::load_latest(dir)? else {
        bail!("{} holds no checkpoint", dir.display());
    };
    let meta: Meta = serde_json::from_slice(&loaded.meta_json)
        .with_context(|| format!("{}: checkpoint metadata is not valid", dir.display()))?;
    let record = match meta.last_eval.filter(|r| r.step == meta.step) {
        Some(r) => r,
        None => read_eval_log(dir)?.into_iter().find(|r| r.step == meta.step).with_context(|| {
            format!("{}: no training evaluation at the checkpoint's step {}", dir.display(), meta.step)
        })?,
    };
    let config = meta.config;
    Ok(Candidate {
        dir: dir.to_owned(),
        algo: config.algo,
        target_rule: (config.algo == Algo::Iqn).then_some(config.learn.target_rule),
        seed: config.seed,
        step: meta.step,
        total_steps: config.total_steps,
        greedy: record.greedy,
        adaptive: record.adaptive,
    })
}

/// Ranks the runs in `dirs` (all of one learner), best first.
pub fn rank(dirs: &[PathBuf]) -> Result<Vec<Candidate>> {
    let mut all = dirs.iter().map(|d| candidate(d)).collect::<Result<Vec<_>>>()?;
    let Some(first) = all.first() else { bail!("no run directories given") };
    if let Some(other) = all.iter().find(|c| c.algo != first.algo) {
        bail!("{} and {} hold different learners; choose per learner", first.dir.display(), other.dir.display());
    }
    all.sort_by(Candidate::order);
    Ok(all)
}

/// The ranking as a Markdown table.
pub fn table(ranked: &[Candidate]) -> String {
    let mut out = String::from(
        "| rank | run | target rule | seed | checkpoint step | greedy success | adaptive success | greedy return | adaptive return |\n\
         |---:|---|---|---:|---:|---:|---:|---:|---:|\n",
    );
    for (i, c) in ranked.iter().enumerate() {
        let rule = c.target_rule.map_or("-".to_owned(), |r| format!("{r:?}").to_lowercase());
        let adaptive = |f: fn(&EvalSummary) -> f64, digits: usize| {
            c.adaptive.as_ref().map_or("-".to_owned(), |a| format!("{:.digits$}", f(a)))
        };
        out.push_str(&format!(
            "| {} | {} | {rule} | {} | {}{} | {:.3} | {} | {:.1} | {} |\n",
            i + 1,
            c.dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
            c.seed,
            c.step,
            if c.finished() { "" } else { " (unfinished)" },
            c.greedy.success_rate,
            adaptive(|a| a.success_rate, 3),
            c.greedy.return_mean,
            adaptive(|a| a.return_mean, 1),
        ));
    }
    out
}
