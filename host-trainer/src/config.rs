//! What defines a run and what it leaves on disk: the [`TrainConfig`] (saved as
//! `DIR/config.json` and in every checkpoint), the checkpoint's [`Meta`], the records of
//! `eval.jsonl` and `validation.jsonl`, and the run directory's file names. `train` writes
//! them; `export`, `curves` and `choose` read them; this module imports none of those four,
//! so the module graph has no circle.

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::checkpoint;
use crate::env::{Curriculum, EpisodeCursor, MAX_BOUNDARY_PENALTY, MAX_ENERGY_PENALTY, Shaping};
use crate::eval::EvalSummary;
use crate::learner::LearnConfig;
use crate::rng::TrainRng;

/// Which learner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Implicit quantile network (distributional).
    Iqn,
    /// DQN (SB3 as the authors ran it).
    Dqn,
    /// The multi-vessel IQN (issue 30; the authors' ICRA 2024 `IQN_Policy`).
    #[value(name = "multi-iqn")]
    #[serde(rename = "multi-iqn")]
    MultiIqn,
    /// The multi-vessel DQN (the authors' ICRA 2024 `DQN_Policy`).
    #[value(name = "multi-dqn")]
    #[serde(rename = "multi-dqn")]
    MultiDqn,
}

impl Algo {
    /// A multi-vessel learner.
    pub fn is_multi(self) -> bool {
        matches!(self, Algo::MultiIqn | Algo::MultiDqn)
    }

    /// A distributional learner (IQN, single or multi-vessel).
    pub fn is_iqn(self) -> bool {
        matches!(self, Algo::Iqn | Algo::MultiIqn)
    }
}

/// The scenarios evaluated during training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum EvalSet {
    /// The default: 30 scenarios generated from `seed`, shaped like the authors'
    /// `eval_config.json` ([`crate::env::default_eval_scenarios`]).
    Generated {
        /// Their seed.
        seed: u64,
    },
    /// A file in the authors' `eval_config.json` layout.
    File {
        /// Its path.
        path: PathBuf,
    },
    /// Scenarios of the tiny curriculum generated from a seed.
    Tiny {
        /// How many.
        count: u64,
        /// Their seed.
        seed: u64,
    },
}

/// Everything that defines a run. Saved as `DIR/config.json` and in every checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The learner.
    pub algo: Algo,
    /// The run's seed.
    pub seed: u64,
    /// Environment steps in total.
    pub total_steps: u64,
    /// Where training episodes come from.
    pub curriculum: Curriculum,
    /// Replay capacity.
    pub buffer_size: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// No gradient step before this many environment steps.
    pub learning_starts: u64,
    /// A gradient step every this many environment steps.
    pub train_freq: u64,
    /// Hard target copy every this many environment steps.
    pub target_update: u64,
    /// Initial epsilon.
    pub eps_start: f64,
    /// Final epsilon.
    pub eps_end: f64,
    /// Fraction of `total_steps` over which epsilon decays linearly.
    pub eps_fraction: f64,
    /// Evaluation every this many steps.
    pub eval_every: u64,
    /// Checkpoint every this many steps.
    pub checkpoint_every: u64,
    /// The evaluation scenarios.
    pub eval_set: EvalSet,
    /// The learner's constants.
    pub learn: LearnConfig,
    /// Leaving the map in training: `None` is the paper's open map (no boundary); a value
    /// turns the boundary on, makes leaving it terminal and adds the value to that reward
    /// ([`crate::env::Boundary`]).
    #[serde(default)]
    pub boundary_penalty: Option<f64>,
    /// Energy-aware training (issue 28, beyond the paper): every action's reward loses this
    /// times the action's energy (`|a/0.4| + |w/(pi/6)|`, [`crate::env::Shaping`]). `None`
    /// is the paper's reward.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy_penalty: Option<f64>,
    /// Validation during the run (scenarios drawn like the test, never the test's).
    #[serde(default)]
    pub validation: Option<Validation>,
    /// Multi-vessel runs (beyond the authors' trainer): episodes reset at or after this step
    /// take the authors' five evaluation schedules in turn instead of the curriculum's stage
    /// ([`crate::multi_env::EpisodeSource`]). `None` is the authors' curriculum throughout.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub schedule_mix_from: Option<u64>,
}

/// The default seed of the generated training-evaluation set ([`EvalSet::Generated`]).
pub const DEFAULT_EVAL_SEED: u64 = 348;

/// Validation during training: at every `every` steps from `from` (and at the last step),
/// the online network is written as `DIR/snapshots/step-NNNNNNNN.eddy` and evaluated on each
/// file (IQN: adaptive phi and phi = 1, the paper's fixed taus; DQN: greedy), one line of
/// `DIR/validation.jsonl` per validation ([`ValidationRecord`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Validation {
    /// Scenario files (`eddy-sim scenarios` layout), absolute paths.
    pub files: Vec<PathBuf>,
    /// Validation period in steps.
    pub every: u64,
    /// First validated step.
    pub from: u64,
}

impl Validation {
    /// Is step `t` of a run of `total` steps validated?
    pub fn due(&self, t: u64, total: u64) -> bool {
        t == total || (t >= self.from && (t - self.from).is_multiple_of(self.every))
    }
}

/// One validation set's results at one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValidationSet {
    /// The file.
    pub file: PathBuf,
    /// Its scenarios' `test_case` field (TC1, TC2) when they all share one.
    pub test_case: Option<String>,
    /// Greedy (IQN: phi = 1).
    pub greedy: EvalSummary,
    /// Adaptive phi (IQN only).
    pub adaptive: Option<EvalSummary>,
}

/// One line of `validation.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValidationRecord {
    /// Environment steps done.
    pub step: u64,
    /// The snapshot evaluated, relative to the run directory.
    pub snapshot: PathBuf,
    /// SHA-256 of the snapshot.
    pub sha256: String,
    /// Seconds the validation took.
    pub seconds: f64,
    /// One entry per validation file, in the configuration's order.
    pub sets: Vec<ValidationSet>,
}

/// The validation log of a run directory.
pub fn validation_log_path(dir: &Path) -> PathBuf {
    dir.join("validation.jsonl")
}

/// The snapshot of step `step` in a run directory, relative to it.
pub fn snapshot_path(step: u64) -> PathBuf {
    PathBuf::from("snapshots").join(format!("step-{step:08}.eddy"))
}

/// Reads a run's `validation.jsonl` (empty if the run has none).
pub fn read_validation_log(dir: &Path) -> Result<Vec<ValidationRecord>> {
    let path = validation_log_path(dir);
    if !path.exists() {
        return Ok(Vec::new());
    }
    read_jsonl(&path, "a validation record")
}

/// Appends one record as a line to a JSON-lines file (created if missing).
pub fn append_jsonl<T: Serialize>(path: &Path, record: &T) -> Result<()> {
    let mut file = OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    writeln!(file, "{}", serde_json::to_string(record)?).with_context(|| format!("cannot write {}", path.display()))
}

/// Replaces a JSON-lines file by `records`, one a line, atomically.
pub fn write_jsonl<T: Serialize>(path: &Path, records: &[T]) -> Result<()> {
    let mut text = Vec::new();
    for r in records {
        text.extend_from_slice(serde_json::to_string(r)?.as_bytes());
        text.push(b'\n');
    }
    checkpoint::write_atomic(path, |out| Ok(out.write_all(&text)?))
}

/// The records of a JSON-lines file (blank lines skipped), with the line of a bad one.
fn read_jsonl<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<Vec<T>> {
    let text = fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).with_context(|| format!("{} line {}: not {what}", path.display(), i + 1)))
        .collect()
}

impl TrainConfig {
    /// The SPEC's configuration for `algo`; for a multi-vessel learner, the authors'
    /// multi-vessel trainer's ([`TrainConfig::multi`]).
    pub fn spec(algo: Algo, seed: u64, total_steps: u64, eval_set: EvalSet) -> Self {
        let (train_freq, max_grad_norm) = match algo {
            Algo::Iqn => (4, 0.5),
            Algo::Dqn => (1, 10.0),
            Algo::MultiIqn | Algo::MultiDqn => return Self::multi(algo, seed, total_steps, eval_set),
        };
        TrainConfig {
            algo,
            seed,
            total_steps,
            curriculum: Curriculum::Paper,
            buffer_size: 1_000_000,
            batch_size: 32,
            learning_starts: 10_000,
            train_freq,
            target_update: 10_000,
            eps_start: 1.0,
            eps_end: 0.05,
            eps_fraction: 0.1,
            eval_every: 10_000,
            checkpoint_every: 100_000,
            eval_set,
            learn: LearnConfig::spec(max_grad_norm),
            boundary_penalty: None,
            energy_penalty: None,
            validation: None,
            schedule_mix_from: None,
        }
    }

    /// The authors' multi-vessel trainer (`policy/trainer.py`, `policy/agent.py`,
    /// `config/config_IQN.json` at 889bfed): their curriculum, one shared replay of 1e6,
    /// batch 32, learning from step 2,000, an update every 4 env steps for both learners,
    /// a hard target copy every 10,000, epsilon 0.6 -> 0.05 over the first 25 %, Adam 1e-4,
    /// gradient norm 0.5 for both, IQN N = N' = 8 with the authors' per-fraction target max,
    /// evaluation every 60,000 steps.
    pub fn multi(algo: Algo, seed: u64, total_steps: u64, eval_set: EvalSet) -> Self {
        let mut learn = LearnConfig::spec(0.5);
        learn.target_rule = crate::learner::TargetRule::Authors;
        TrainConfig {
            algo,
            seed,
            total_steps,
            curriculum: Curriculum::MultiPaper,
            buffer_size: 1_000_000,
            batch_size: 32,
            learning_starts: 2_000,
            train_freq: 4,
            target_update: 10_000,
            eps_start: 0.6,
            eps_end: 0.05,
            eps_fraction: 0.25,
            eval_every: 60_000,
            checkpoint_every: 100_000,
            eval_set,
            learn,
            boundary_penalty: None,
            energy_penalty: None,
            validation: None,
            schedule_mix_from: None,
        }
    }

    /// Where a multi-vessel run's episodes take their counts from.
    pub fn episode_source(&self) -> crate::multi_env::EpisodeSource {
        crate::multi_env::EpisodeSource { curriculum: self.curriculum, mix_from: self.schedule_mix_from }
    }

    /// The training reward's shaping ([`Shaping::PAPER`] unless a variant is on).
    pub fn shaping(&self) -> Shaping {
        Shaping::new(self.boundary_penalty, self.energy_penalty)
    }

    /// Epsilon after `step` steps (SB3's `get_linear_fn`): linear from `eps_start` to
    /// `eps_end` over the first `eps_fraction` of the run, then `eps_end`.
    pub fn epsilon(&self, step: u64) -> f64 {
        let progress = step as f64 / self.total_steps.max(1) as f64;
        if progress > self.eps_fraction {
            self.eps_end
        } else {
            self.eps_start + progress * (self.eps_end - self.eps_start) / self.eps_fraction
        }
    }

    pub(crate) fn validate(&self) -> Result<()> {
        let positive = [
            ("total steps", self.total_steps),
            ("train freq", self.train_freq),
            ("target update", self.target_update),
            ("eval every", self.eval_every),
            ("checkpoint every", self.checkpoint_every),
        ];
        for (name, v) in positive {
            if v == 0 {
                bail!("{name} must be positive");
            }
        }
        if self.batch_size == 0 || self.buffer_size == 0 || self.learn.n_tau == 0 || self.learn.n_tau_target == 0 {
            bail!("batch size, buffer size and tau counts must be positive");
        }
        if !(self.eps_fraction > 0.0 && self.eps_fraction <= 1.0) {
            bail!("epsilon fraction must be in (0, 1]");
        }
        if let Some(p) = self.boundary_penalty
            && !(p.is_finite() && p.abs() <= MAX_BOUNDARY_PENALTY)
        {
            bail!("boundary penalty {p} must be finite and at most {} in magnitude", MAX_BOUNDARY_PENALTY);
        }
        if let Some(e) = self.energy_penalty
            && !(e.is_finite() && (0.0..=MAX_ENERGY_PENALTY).contains(&e))
        {
            bail!("energy penalty {e} must be in [0, {MAX_ENERGY_PENALTY}]");
        }
        if self.algo.is_multi() != self.curriculum.is_multi() {
            bail!(
                "learner {:?} and curriculum {:?} do not match: multi-iqn and multi-dqn train on multi-paper or multi-tiny, the others on paper or tiny",
                self.algo,
                self.curriculum
            );
        }
        if !self.algo.is_multi() && self.schedule_mix_from.is_some() {
            bail!("the schedule mix is a multi-vessel option: {:?} trains one vessel", self.algo);
        }
        if self.algo.is_multi() && self.boundary_penalty.is_some() {
            bail!("the multi-vessel training world has no boundary (the authors' env has none)");
        }
        if let Some(v) = &self.validation {
            if v.every == 0 {
                bail!("validation period must be positive");
            }
            if v.files.is_empty() {
                bail!("validation needs at least one scenario file");
            }
        }
        Ok(())
    }
}

/// One line of `eval.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// Environment steps done.
    pub step: u64,
    /// Gradient steps done.
    pub updates: u64,
    /// Training episodes finished.
    pub episodes: u64,
    /// Wall-clock seconds since the run started (summed over resumed sessions).
    pub wall_seconds: f64,
    /// Seconds this evaluation took.
    #[serde(default)]
    pub eval_seconds: f64,
    /// Greedy policy (IQN: phi = 1).
    pub greedy: EvalSummary,
    /// Adaptive risk (IQN only).
    pub adaptive: Option<EvalSummary>,
}

/// What a checkpoint's metadata section holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Meta {
    /// The run's configuration.
    pub config: TrainConfig,
    /// Environment steps done.
    pub step: u64,
    /// Gradient steps done.
    pub updates: u64,
    /// Training episodes finished.
    pub episodes: u64,
    /// The episode in progress (single vessel; default for a multi-vessel run).
    pub cursor: EpisodeCursor,
    /// The multi-vessel episode in progress.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub multi_cursor: Option<crate::multi_env::MultiCursor>,
    /// Acting stream.
    pub rng_act: TrainRng,
    /// Learning stream.
    pub rng_learn: TrainRng,
    /// Wall-clock seconds so far.
    pub wall_seconds: f64,
    /// The last evaluation.
    pub last_eval: Option<EvalRecord>,
    /// `git rev-parse HEAD` of the tree that trained, if known.
    pub git_revision: Option<String>,
}

/// `git rev-parse HEAD` in the current directory, if git answers.
pub fn git_revision() -> Option<String> {
    let out = std::process::Command::new("git").args(["rev-parse", "HEAD"]).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

/// The configuration of a run directory.
pub fn config_path(dir: &Path) -> PathBuf {
    dir.join("config.json")
}

/// The evaluation log of a run directory.
pub fn eval_log_path(dir: &Path) -> PathBuf {
    dir.join("eval.jsonl")
}

/// Reads a run's `eval.jsonl`.
pub fn read_eval_log(dir: &Path) -> Result<Vec<EvalRecord>> {
    read_jsonl(&eval_log_path(dir), "an evaluation record")
}
