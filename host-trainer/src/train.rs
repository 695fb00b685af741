//! The training loop (SPEC section 6): acting through eddy-core, learning through burn,
//! evaluation, checkpoints and resumption.
//!
//! Per environment step, in this order: epsilon-greedy action (greedy = eddy-core's forward
//! pass with the weights synced after the last update; IQN: K = 32 fresh fractions, phi = 1);
//! the world's step; the transition into the replay buffer; an episode end resets the next
//! episode with the curriculum stage of the current total step count. Then, with `t` the
//! number of steps done: a gradient step if `t >= learning_starts` and `t` is a multiple of
//! `train_freq` (4 for IQN, 1 for DQN), followed by a weight sync to eddy-core; a hard target
//! copy if `t` is a multiple of `target_update`; an evaluation if `t` is a multiple of
//! `eval_every`; a checkpoint if `t` is a multiple of `checkpoint_every`. The last step always
//! evaluates and checkpoints.
//!
//! Random streams: network initialisation, acting (epsilon draws, random actions, acting
//! fractions) and learning (minibatches, fractions) each have their own generator; the
//! episodes come from `(seed, episode index)`. A run is a pure function of its configuration.

use std::fs::{self, OpenOptions};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use eddy_core::{DqnWeights, IqnWeights, K, N_ACTIONS, Observation, Risk};
use eddy_sim::Scenario;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::checkpoint;
use crate::convert::pytorch_default_init;
use crate::env::{
    Boundary, Curriculum, EpisodeCursor, Obs, TrainEnv, default_eval_scenarios, load_eval_scenarios,
    load_validation_set, tiny_eval_scenarios,
};
use crate::eval::{EvalSummary, evaluate_dqn, evaluate_iqn};
use crate::export::{encode, write_weight_file};
use crate::learner::{DqnLearner, IqnLearner, LearnConfig, LearnerState, TargetRule, UpdateStats, first_argmax};
use crate::replay::{Batch, ReplayBuffer};
use crate::rng::TrainRng;

/// Which learner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Implicit quantile network (distributional).
    Iqn,
    /// DQN (SB3 as the authors ran it).
    Dqn,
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
    /// Validation during the run (scenarios drawn like the test, never the test's).
    #[serde(default)]
    pub validation: Option<Validation>,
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
    /// The SPEC's configuration for `algo`.
    pub fn spec(algo: Algo, seed: u64, total_steps: u64, eval_set: EvalSet) -> Self {
        let (train_freq, max_grad_norm) = match algo {
            Algo::Iqn => (4, 0.5),
            Algo::Dqn => (1, 10.0),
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
            learn: LearnConfig {
                gamma: 0.99,
                learning_rate: 1e-4,
                adam_epsilon: 1e-8,
                max_grad_norm,
                n_tau: 8,
                n_tau_target: 8,
                target_rule: TargetRule::Paper,
            },
            boundary_penalty: None,
            validation: None,
        }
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

    fn validate(&self) -> Result<()> {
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
            && !(p.is_finite() && p.abs() <= crate::env::MAX_BOUNDARY_PENALTY)
        {
            bail!("boundary penalty {p} must be finite and at most {} in magnitude", crate::env::MAX_BOUNDARY_PENALTY);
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
    /// The episode in progress.
    pub cursor: EpisodeCursor,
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

/// The learner and the eddy-core copy of its online weights that acting uses.
enum Agent {
    Iqn { learner: Box<IqnLearner>, weights: Box<IqnWeights> },
    Dqn { learner: Box<DqnLearner>, weights: Box<DqnWeights> },
}

impl Agent {
    fn new(config: &TrainConfig) -> Result<Self> {
        let mut rng = TrainRng::for_stream(config.seed, 0);
        Ok(match config.algo {
            Algo::Iqn => {
                let mut weights = Box::new(IqnWeights::zeroed());
                pytorch_default_init(weights.as_mut(), &mut rng);
                Agent::Iqn { learner: Box::new(IqnLearner::new(&weights, config.learn)), weights }
            }
            Algo::Dqn => {
                let mut weights = Box::new(DqnWeights::zeroed());
                pytorch_default_init(weights.as_mut(), &mut rng);
                Agent::Dqn { learner: Box::new(DqnLearner::new(&weights, config.learn)), weights }
            }
        })
    }

    fn from_state(config: &TrainConfig, state: &LearnerState) -> Result<Self> {
        let mut agent = match config.algo {
            Algo::Iqn => Agent::Iqn {
                learner: Box::new(IqnLearner::from_state(state, config.learn)?),
                weights: Box::new(IqnWeights::zeroed()),
            },
            Algo::Dqn => Agent::Dqn {
                learner: Box::new(DqnLearner::from_state(state, config.learn)?),
                weights: Box::new(DqnWeights::zeroed()),
            },
        };
        agent.sync()?;
        Ok(agent)
    }

    /// Copies the online network into the eddy-core weights.
    fn sync(&mut self) -> Result<()> {
        match self {
            Agent::Iqn { learner, weights } => learner.weights(weights),
            Agent::Dqn { learner, weights } => learner.weights(weights),
        }
    }

    /// The greedy action through eddy-core's forward pass.
    fn act(&self, obs: &Obs, rng: &mut TrainRng) -> usize {
        let o = Observation::from_array(obs);
        match self {
            Agent::Iqn { weights, .. } => {
                let taus: [f32; K] = std::array::from_fn(|_| rng.next_f32());
                let mut quantiles = [[0.0f32; N_ACTIONS]; K];
                let mut q = [0.0f32; N_ACTIONS];
                weights.forward(&o, &taus, 1.0, &mut quantiles, &mut q);
                first_argmax(&q)
            }
            Agent::Dqn { weights, .. } => {
                let mut q = [0.0f32; N_ACTIONS];
                weights.forward(&o, &mut q);
                first_argmax(&q)
            }
        }
    }

    fn update(&mut self, batch: &Batch, rng: &mut TrainRng) -> Result<UpdateStats> {
        let stats = match self {
            Agent::Iqn { learner, .. } => learner.update(batch, rng)?,
            Agent::Dqn { learner, .. } => learner.update(batch)?,
        };
        self.sync()?;
        Ok(stats)
    }

    fn copy_target(&mut self) {
        match self {
            Agent::Iqn { learner, .. } => learner.copy_target(),
            Agent::Dqn { learner, .. } => learner.copy_target(),
        }
    }

    fn state(&self) -> Result<LearnerState> {
        match self {
            Agent::Iqn { learner, .. } => learner.state(),
            Agent::Dqn { learner, .. } => learner.state(),
        }
    }

    /// The online network as an `.eddy` file.
    fn encoded(&self) -> Result<Vec<u8>> {
        match self {
            Agent::Iqn { weights, .. } => encode(weights.as_ref(), &mut Box::new(IqnWeights::zeroed())),
            Agent::Dqn { weights, .. } => encode(weights.as_ref(), &mut Box::new(DqnWeights::zeroed())),
        }
    }

    fn evaluate(&self, scenarios: &[Scenario]) -> Result<(EvalSummary, Option<EvalSummary>)> {
        match self {
            Agent::Iqn { weights, .. } => Ok((
                evaluate_iqn(weights, Risk::Fixed(1.0), scenarios)?,
                Some(evaluate_iqn(weights, Risk::Adaptive, scenarios)?),
            )),
            Agent::Dqn { weights, .. } => Ok((evaluate_dqn(weights, scenarios)?, None)),
        }
    }
}

/// `git rev-parse HEAD` in the current directory, if git answers.
pub fn git_revision() -> Option<String> {
    let out = std::process::Command::new("git").args(["rev-parse", "HEAD"]).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

/// The files of a run directory.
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

/// Options that do not change what is learned.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Stop (after a checkpoint) once this many steps are done; for tests and benchmarks.
    pub stop_after: Option<u64>,
    /// No progress bar or log lines.
    pub quiet: bool,
}

/// A run in progress.
pub struct Trainer {
    dir: PathBuf,
    config: TrainConfig,
    env: TrainEnv,
    replay: ReplayBuffer,
    agent: Agent,
    rng_act: TrainRng,
    rng_learn: TrainRng,
    step: u64,
    updates: u64,
    episodes: u64,
    wall_before: f64,
    started: Instant,
    scenarios: Vec<Scenario>,
    validation_sets: Vec<LoadedValidation>,
    batch: Batch,
    last_eval: Option<EvalRecord>,
    last_stats: UpdateStats,
    git_revision: Option<String>,
}

/// A validation file, its common test case and its scenarios.
type LoadedValidation = (PathBuf, Option<String>, Vec<Scenario>);

fn validation_sets(config: &TrainConfig) -> Result<Vec<LoadedValidation>> {
    let Some(v) = &config.validation else { return Ok(Vec::new()) };
    v.files
        .iter()
        .map(|f| {
            let (case, scenarios) = load_validation_set(f)?;
            Ok((f.clone(), case, scenarios))
        })
        .collect()
}

fn eval_scenarios(set: &EvalSet) -> Result<Vec<Scenario>> {
    match set {
        EvalSet::Generated { seed } => Ok(default_eval_scenarios(*seed)),
        EvalSet::File { path } => load_eval_scenarios(path),
        EvalSet::Tiny { count, seed } => Ok(tiny_eval_scenarios(*count, *seed)),
    }
}

impl Trainer {
    /// Starts a new run in `dir` (which must not already hold one).
    pub fn start(dir: &Path, config: TrainConfig) -> Result<Self> {
        config.validate()?;
        if checkpoint::checkpoint_path(dir).exists()
            || checkpoint::previous_checkpoint_path(dir).exists()
            || config_path(dir).exists()
        {
            bail!("{} already holds a run; continue it with --resume {}", dir.display(), dir.display());
        }
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let scenarios = eval_scenarios(&config.eval_set)?;
        let validation_sets = validation_sets(&config)?;
        let json = serde_json::to_vec_pretty(&config)?;
        checkpoint::write_atomic(&config_path(dir), |out| Ok(out.write_all(&json)?))?;
        fs::write(eval_log_path(dir), b"")
            .with_context(|| format!("cannot create {}", eval_log_path(dir).display()))?;
        Ok(Trainer {
            dir: dir.to_owned(),
            env: TrainEnv::with_boundary(
                config.seed,
                config.curriculum,
                Boundary::from_penalty(config.boundary_penalty),
            )?,
            replay: ReplayBuffer::new(config.buffer_size),
            agent: Agent::new(&config)?,
            rng_act: TrainRng::for_stream(config.seed, 1),
            rng_learn: TrainRng::for_stream(config.seed, 2),
            step: 0,
            updates: 0,
            episodes: 0,
            wall_before: 0.0,
            started: Instant::now(),
            scenarios,
            validation_sets,
            batch: Batch::default(),
            last_eval: None,
            last_stats: UpdateStats::default(),
            git_revision: git_revision(),
            config,
        })
    }

    /// Continues the run in `dir` from its last checkpoint (the previous one if the last is
    /// damaged; from the start if it was killed before its first checkpoint). Evaluation lines written after that checkpoint are dropped,
    /// since those steps run again.
    pub fn resume(dir: &Path) -> Result<Self> {
        let Some((loaded, ckpt)) = checkpoint::load_latest(dir)? else {
            let path = config_path(dir);
            let text = fs::read_to_string(&path)
                .with_context(|| format!("{} holds no run to resume (no checkpoint, no config.json)", dir.display()))?;
            let config: TrainConfig = serde_json::from_str(&text)
                .with_context(|| format!("{}: not a training configuration", path.display()))?;
            fs::remove_file(&path).with_context(|| format!("cannot replace {}", path.display()))?;
            return Trainer::start(dir, config);
        };
        let meta: Meta = serde_json::from_slice(&loaded.meta_json)
            .with_context(|| format!("{}: metadata section is not valid", ckpt.display()))?;
        let config = meta.config.clone();
        config.validate()?;
        let mut replay = ReplayBuffer::new(config.buffer_size);
        replay
            .read_from(&mut loaded.replay.as_slice())
            .with_context(|| format!("{}: replay section", ckpt.display()))?;
        let agent = Agent::from_state(&config, &loaded.learner)?;
        let env = TrainEnv::restore(
            config.seed,
            config.curriculum,
            Boundary::from_penalty(config.boundary_penalty),
            meta.cursor.clone(),
        )?;
        let log = eval_log_path(dir);
        let kept: Vec<EvalRecord> = if log.exists() {
            read_eval_log(dir)?.into_iter().filter(|r| r.step <= meta.step).collect()
        } else {
            Vec::new()
        };
        let mut text = Vec::new();
        for r in &kept {
            text.extend_from_slice(serde_json::to_string(r)?.as_bytes());
            text.push(b'\n');
        }
        checkpoint::write_atomic(&log, |out| Ok(out.write_all(&text)?))?;
        let vlog = validation_log_path(dir);
        if vlog.exists() {
            let mut text = Vec::new();
            for r in read_validation_log(dir)?.into_iter().filter(|r| r.step <= meta.step) {
                text.extend_from_slice(serde_json::to_string(&r)?.as_bytes());
                text.push(b'\n');
            }
            checkpoint::write_atomic(&vlog, |out| Ok(out.write_all(&text)?))?;
        }
        Ok(Trainer {
            dir: dir.to_owned(),
            scenarios: eval_scenarios(&config.eval_set)?,
            validation_sets: validation_sets(&config)?,
            env,
            replay,
            agent,
            rng_act: meta.rng_act,
            rng_learn: meta.rng_learn,
            step: meta.step,
            updates: meta.updates,
            episodes: meta.episodes,
            wall_before: meta.wall_seconds,
            started: Instant::now(),
            batch: Batch::default(),
            last_eval: meta.last_eval,
            last_stats: UpdateStats::default(),
            git_revision: meta.git_revision.or_else(git_revision),
            config,
        })
    }

    /// Lengthens a run to `total` steps (more than it was set to run): the run goes on in its
    /// last curriculum stage (stages are chosen by steps done) at the final epsilon (the decay
    /// ends at `eps_fraction` of the old total, which the new total only moves later, and a
    /// resumed run is past both). `config.json` is rewritten with the new total.
    pub fn extend_to(&mut self, total: u64) -> Result<()> {
        let old = self.config.total_steps;
        if total <= old {
            bail!("--extend-to {total}: the run is already set to {old} steps; give more");
        }
        if (self.step as f64) < self.config.eps_fraction * total as f64 {
            bail!(
                "--extend-to {total}: step {} is inside the epsilon decay of a {total}-step run; \
                 a run can only be lengthened past its exploration phase",
                self.step
            );
        }
        self.config.total_steps = total;
        let json = serde_json::to_vec_pretty(&self.config)?;
        checkpoint::write_atomic(&config_path(&self.dir), |out| Ok(out.write_all(&json)?))?;
        Ok(())
    }

    /// Steps done.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    fn wall_seconds(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    fn meta(&self) -> Meta {
        Meta {
            config: self.config.clone(),
            step: self.step,
            updates: self.updates,
            episodes: self.episodes,
            cursor: self.env.cursor().clone(),
            rng_act: self.rng_act.clone(),
            rng_learn: self.rng_learn.clone(),
            wall_seconds: self.wall_seconds(),
            last_eval: self.last_eval.clone(),
            git_revision: self.git_revision.clone(),
        }
    }

    /// Writes a checkpoint now.
    pub fn save_checkpoint(&self) -> Result<()> {
        let meta = serde_json::to_vec(&self.meta())?;
        checkpoint::save_rotating(&self.dir, &meta, &self.agent.state()?, &self.replay)
    }

    /// Evaluates now and appends the record to `eval.jsonl`.
    pub fn evaluate(&mut self) -> Result<EvalRecord> {
        let began = Instant::now();
        let (greedy, adaptive) = self.agent.evaluate(&self.scenarios)?;
        let record = EvalRecord {
            eval_seconds: began.elapsed().as_secs_f64(),
            step: self.step,
            updates: self.updates,
            episodes: self.episodes,
            wall_seconds: self.wall_seconds(),
            greedy,
            adaptive,
        };
        let path = eval_log_path(&self.dir);
        let mut file = OpenOptions::new()
            .append(true)
            .create(true)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        writeln!(file, "{}", serde_json::to_string(&record)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        self.last_eval = Some(record.clone());
        Ok(record)
    }

    /// Writes the online network as a snapshot, evaluates it on every validation file and
    /// appends the record to `validation.jsonl`.
    pub fn validate(&mut self) -> Result<ValidationRecord> {
        let began = Instant::now();
        let rel = snapshot_path(self.step);
        let bytes = self.agent.encoded()?;
        let sha256 = write_weight_file(&self.dir.join(&rel), &bytes)?;
        let mut sets = Vec::with_capacity(self.validation_sets.len());
        for (file, test_case, scenarios) in &self.validation_sets {
            let (greedy, adaptive) = self.agent.evaluate(scenarios)?;
            sets.push(ValidationSet { file: file.clone(), test_case: test_case.clone(), greedy, adaptive });
        }
        let record =
            ValidationRecord { step: self.step, snapshot: rel, sha256, seconds: began.elapsed().as_secs_f64(), sets };
        let path = validation_log_path(&self.dir);
        let mut file = OpenOptions::new()
            .append(true)
            .create(true)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        writeln!(file, "{}", serde_json::to_string(&record)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(record)
    }

    /// One environment step and whatever the schedule does after it.
    pub fn train_step(&mut self) -> Result<()> {
        let c = &self.config;
        let epsilon = c.epsilon(self.step);
        let obs = *self.env.obs();
        let action = if self.rng_act.next_f64() < epsilon {
            self.rng_act.below(N_ACTIONS as u64) as usize
        } else {
            self.agent.act(&obs, &mut self.rng_act)
        };
        let transition = self.env.step(action);
        self.replay.push(&obs, action, transition.reward, &transition.next_obs, transition.done);
        self.step += 1;
        let t = self.step;
        if transition.done {
            self.episodes += 1;
            self.env.reset_next(t)?;
        }
        let c = &self.config;
        if t >= c.learning_starts && t.is_multiple_of(c.train_freq) && self.replay.len() >= c.batch_size {
            self.replay.sample(c.batch_size, &mut self.rng_learn, &mut self.batch);
            self.last_stats = self.agent.update(&self.batch, &mut self.rng_learn)?;
            self.updates += 1;
        }
        if t.is_multiple_of(self.config.target_update) {
            self.agent.copy_target();
        }
        Ok(())
    }

    /// Runs to the end (or to `options.stop_after`).
    pub fn run(&mut self, options: &RunOptions) -> Result<()> {
        let total = self.config.total_steps;
        let bar = if options.quiet || !std::io::stderr().is_terminal() {
            ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden())
        } else {
            ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr())
        };
        let style =
            ProgressStyle::with_template("{elapsed_precise} [{wide_bar}] {pos}/{len} {per_sec} eta {eta} {msg}")
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        bar.set_style(style);
        bar.set_position(self.step);
        let log_lines = !options.quiet && !std::io::stderr().is_terminal();
        let mut window_start = (Instant::now(), self.step);
        while self.step < total {
            self.train_step()?;
            let t = self.step;
            let last = t == total;
            if t.is_multiple_of(self.config.eval_every) || last {
                let record = self.evaluate()?;
                if log_lines {
                    let (since, from) = window_start;
                    let rate = (t - from) as f64 / since.elapsed().as_secs_f64().max(1e-9);
                    eprintln!(
                        "step {t} eps {:.3} updates {} episodes {} loss {:.4} | eval return {:.1} success {:.2}{} ({:.1} s) | {:.0} steps/s",
                        self.config.epsilon(t),
                        self.updates,
                        self.episodes,
                        self.last_stats.loss,
                        record.greedy.return_mean,
                        record.greedy.success_rate,
                        record
                            .adaptive
                            .as_ref()
                            .map(|a| format!(" (adaptive {:.2})", a.success_rate))
                            .unwrap_or_default(),
                        record.eval_seconds,
                        rate
                    );
                    window_start = (Instant::now(), t);
                }
            }
            if self.config.validation.as_ref().is_some_and(|v| v.due(t, total)) {
                let record = self.validate()?;
                if log_lines {
                    let parts: Vec<String> = record
                        .sets
                        .iter()
                        .map(|s| {
                            let name = s.test_case.clone().unwrap_or_else(|| s.file.display().to_string());
                            match &s.adaptive {
                                Some(a) => format!(
                                    "{name} adaptive {:.3} (oob {:.3}) greedy {:.3}",
                                    a.success_rate, a.out_of_bounds_rate, s.greedy.success_rate
                                ),
                                None => format!(
                                    "{name} {:.3} (oob {:.3})",
                                    s.greedy.success_rate, s.greedy.out_of_bounds_rate
                                ),
                            }
                        })
                        .collect();
                    eprintln!("step {t} validation: {} ({:.1} s)", parts.join(", "), record.seconds);
                }
            }
            let stop = options.stop_after.is_some_and(|s| t >= s);
            if t.is_multiple_of(self.config.checkpoint_every) || last || stop {
                self.save_checkpoint()?;
            }
            if t.is_multiple_of(1000) || last {
                bar.set_position(t);
                let success = self.last_eval.as_ref().map(|e| e.greedy.success_rate);
                bar.set_message(format!(
                    "eps {:.3} success {} loss {:.3}",
                    self.config.epsilon(t),
                    success.map(|s| format!("{s:.2}")).unwrap_or_else(|| "-".into()),
                    self.last_stats.loss
                ));
            }
            if stop {
                break;
            }
        }
        bar.finish_and_clear();
        Ok(())
    }
}
