//! The training loop (SPEC section 6): acting through eddy-core, learning on the run's
//! gradient path (`LearnConfig::gradient`), evaluation, checkpoints and resumption.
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

use std::fs;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use eddy_core::{DqnWeights, IqnWeights, K, N_ACTIONS, Observation, Risk};
use eddy_sim::Scenario;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::checkpoint;
use crate::config::{
    Algo, EvalRecord, EvalSet, Meta, TrainConfig, ValidationRecord, ValidationSet, append_jsonl, config_path,
    eval_log_path, git_revision, read_eval_log, read_validation_log, snapshot_path, validation_log_path, write_jsonl,
};
use crate::convert::pytorch_default_init;
use crate::env::{
    Obs, TrainEnv, default_eval_scenarios, load_eval_scenarios, load_validation_set, tiny_eval_scenarios,
};
use crate::eval::{EvalSummary, evaluate_dqn, evaluate_iqn};
use crate::export::{encode, write_weight_file};
use crate::learner::{DqnLearner, IqnLearner, LearnerState, UpdateStats, first_argmax};
use crate::multi_env::{MultiTrainEnv, load_multi_scenarios, multi_eval_scenarios};
use crate::multi_train::MultiAgent;
use crate::profile::{self, Phase};
use crate::replay::{Batch, ReplayBuffer};
use crate::rng::TrainRng;
use eddy_sim::multi::MultiScenarioEntry;

/// The learner and the eddy-core copy of its online weights that acting uses (a
/// multi-vessel learner acts through its own copy, [`MultiAgent`]).
enum Agent {
    Iqn { learner: Box<IqnLearner>, weights: Box<IqnWeights> },
    Dqn { learner: Box<DqnLearner>, weights: Box<DqnWeights> },
    Multi(Box<MultiAgent>),
}

/// The training world: one vessel's episode stream, or many vessels'.
enum Env {
    Single(Box<TrainEnv>),
    Multi(Box<MultiTrainEnv>),
}

/// Evaluation or validation scenarios of the run's kind.
enum Scenarios {
    Single(Vec<Scenario>),
    Multi(Vec<MultiScenarioEntry>),
}

impl Agent {
    fn new(config: &TrainConfig) -> Result<Self> {
        let mut rng = TrainRng::for_stream(config.seed, 0);
        Ok(match config.algo {
            Algo::Iqn => {
                let mut weights = Box::new(IqnWeights::zeroed());
                pytorch_default_init(weights.as_mut(), &mut rng);
                Agent::Iqn { learner: Box::new(IqnLearner::new(&weights, config.learn)?), weights }
            }
            Algo::Dqn => {
                let mut weights = Box::new(DqnWeights::zeroed());
                pytorch_default_init(weights.as_mut(), &mut rng);
                Agent::Dqn { learner: Box::new(DqnLearner::new(&weights, config.learn)?), weights }
            }
            Algo::MultiIqn | Algo::MultiDqn => Agent::Multi(Box::new(MultiAgent::new(config)?)),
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
            Algo::MultiIqn | Algo::MultiDqn => Agent::Multi(Box::new(MultiAgent::from_state(config, state)?)),
        };
        agent.sync()?;
        Ok(agent)
    }

    /// Copies the online network into the eddy-core weights.
    fn sync(&mut self) -> Result<()> {
        match self {
            Agent::Iqn { learner, weights } => learner.weights(weights),
            Agent::Dqn { learner, weights } => learner.weights(weights),
            Agent::Multi(_) => Ok(()),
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
            // Never called: a multi-vessel run acts through `MultiAgent::act_all`.
            Agent::Multi(_) => eddy_core::Action::SAFE.index(),
        }
    }

    fn update(&mut self, batch: &Batch, rng: &mut TrainRng) -> Result<UpdateStats> {
        let stats = match self {
            Agent::Iqn { learner, .. } => learner.update(batch, rng)?,
            Agent::Dqn { learner, .. } => learner.update(batch)?,
            Agent::Multi(m) => m.update(batch, rng)?,
        };
        profile::time(Phase::Sync, || self.sync())?;
        Ok(stats)
    }

    fn copy_target(&mut self) {
        match self {
            Agent::Iqn { learner, .. } => learner.copy_target(),
            Agent::Dqn { learner, .. } => learner.copy_target(),
            Agent::Multi(m) => m.copy_target(),
        }
    }

    fn state(&self) -> Result<LearnerState> {
        match self {
            Agent::Iqn { learner, .. } => learner.state(),
            Agent::Dqn { learner, .. } => learner.state(),
            Agent::Multi(m) => m.state(),
        }
    }

    /// The online network as an `.eddy` file.
    fn encoded(&self) -> Result<Vec<u8>> {
        match self {
            Agent::Iqn { weights, .. } => encode(weights.as_ref(), &mut Box::new(IqnWeights::zeroed())),
            Agent::Dqn { weights, .. } => encode(weights.as_ref(), &mut Box::new(DqnWeights::zeroed())),
            Agent::Multi(m) => m.encoded(),
        }
    }

    fn evaluate(&self, scenarios: &Scenarios) -> Result<(EvalSummary, Option<EvalSummary>)> {
        match (self, scenarios) {
            (Agent::Iqn { weights, .. }, Scenarios::Single(scenarios)) => Ok((
                evaluate_iqn(weights, Risk::Fixed(1.0), scenarios)?,
                Some(evaluate_iqn(weights, Risk::Adaptive, scenarios)?),
            )),
            (Agent::Dqn { weights, .. }, Scenarios::Single(scenarios)) => Ok((evaluate_dqn(weights, scenarios)?, None)),
            (Agent::Multi(m), Scenarios::Multi(scenarios)) => m.evaluate(scenarios),
            _ => bail!("evaluation scenarios of the other kind (one vessel / many vessels) than the learner"),
        }
    }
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
    env: Env,
    replay: ReplayBuffer,
    agent: Agent,
    rng_act: TrainRng,
    rng_learn: TrainRng,
    step: u64,
    updates: u64,
    episodes: u64,
    wall_before: f64,
    started: Instant,
    scenarios: Scenarios,
    validation_sets: Vec<LoadedValidation>,
    batch: Batch,
    last_eval: Option<EvalRecord>,
    last_stats: UpdateStats,
    git_revision: Option<String>,
}

/// A validation file, its common test case and its scenarios.
type LoadedValidation = (PathBuf, Option<String>, Scenarios);

fn validation_sets(config: &TrainConfig) -> Result<Vec<LoadedValidation>> {
    let Some(v) = &config.validation else { return Ok(Vec::new()) };
    v.files
        .iter()
        .map(|f| {
            if config.algo.is_multi() {
                let entries = load_multi_scenarios(f).context("multi-vessel validation scenarios")?;
                return Ok((f.clone(), Some(crate::multi_train::MULTI_CASE.to_owned()), Scenarios::Multi(entries)));
            }
            let (case, scenarios) = load_validation_set(f)?;
            Ok((f.clone(), case, Scenarios::Single(scenarios)))
        })
        .collect()
}

fn eval_scenarios(config: &TrainConfig) -> Result<Scenarios> {
    if config.algo.is_multi() {
        return Ok(Scenarios::Multi(match &config.eval_set {
            EvalSet::Generated { seed } => multi_eval_scenarios(config.curriculum, *seed, 0)?,
            EvalSet::File { path } => load_multi_scenarios(path)?,
            EvalSet::Tiny { count, seed } => {
                multi_eval_scenarios(crate::env::Curriculum::MultiTiny, *seed, *count as usize)?
            }
        }));
    }
    Ok(Scenarios::Single(match &config.eval_set {
        EvalSet::Generated { seed } => default_eval_scenarios(*seed),
        EvalSet::File { path } => load_eval_scenarios(path)?,
        EvalSet::Tiny { count, seed } => tiny_eval_scenarios(*count, *seed),
    }))
}

/// A fresh training world for `config`.
fn new_env(config: &TrainConfig) -> Result<Env> {
    Ok(if config.algo.is_multi() {
        Env::Multi(Box::new(MultiTrainEnv::new(config.seed, config.episode_source(), config.shaping())?))
    } else {
        Env::Single(Box::new(TrainEnv::with_shaping(config.seed, config.curriculum, config.shaping())?))
    })
}

/// The replay buffer of `config`'s observation width.
fn new_replay(config: &TrainConfig) -> ReplayBuffer {
    let width = if config.algo.is_multi() { eddy_core::multi::N_MULTI_OBS } else { eddy_core::N_OBS };
    ReplayBuffer::with_width(config.buffer_size, width)
}

/// What changes when a run is lengthened ([`Trainer::extend_to`]); the default changes
/// nothing but the length.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Extension {
    /// The added steps' learning rate (`--extend-learning-rate`).
    pub learning_rate: Option<f64>,
    /// The added steps' energy penalty (`--extend-energy-penalty`; 0 is the paper's reward).
    pub energy_penalty: Option<f64>,
    /// From now on, multi-vessel episodes take the evaluation schedules in turn
    /// (`--extend-mix-schedules`, [`crate::multi_env::EpisodeSource`]).
    pub mix_schedules: bool,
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
        let scenarios = eval_scenarios(&config)?;
        let validation_sets = validation_sets(&config)?;
        let json = serde_json::to_vec_pretty(&config)?;
        checkpoint::write_atomic(&config_path(dir), |out| Ok(out.write_all(&json)?))?;
        fs::write(eval_log_path(dir), b"")
            .with_context(|| format!("cannot create {}", eval_log_path(dir).display()))?;
        Ok(Trainer {
            dir: dir.to_owned(),
            env: new_env(&config)?,
            replay: new_replay(&config),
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
        let mut replay = new_replay(&config);
        replay
            .read_from(&mut loaded.replay.as_slice())
            .with_context(|| format!("{}: replay section", ckpt.display()))?;
        let agent = Agent::from_state(&config, &loaded.learner)?;
        let env = if config.algo.is_multi() {
            let cursor = meta
                .multi_cursor
                .clone()
                .with_context(|| format!("{}: a multi-vessel run without its episode cursor", ckpt.display()))?;
            Env::Multi(Box::new(MultiTrainEnv::restore(
                config.seed,
                config.episode_source(),
                config.shaping(),
                cursor,
            )?))
        } else {
            Env::Single(Box::new(TrainEnv::restore(
                config.seed,
                config.curriculum,
                config.shaping(),
                meta.cursor.clone(),
            )?))
        };
        let log = eval_log_path(dir);
        let kept: Vec<EvalRecord> = if log.exists() {
            read_eval_log(dir)?.into_iter().filter(|r| r.step <= meta.step).collect()
        } else {
            Vec::new()
        };
        write_jsonl(&log, &kept)?;
        let vlog = validation_log_path(dir);
        if vlog.exists() {
            let kept: Vec<ValidationRecord> =
                read_validation_log(dir)?.into_iter().filter(|r| r.step <= meta.step).collect();
            write_jsonl(&vlog, &kept)?;
        }
        Ok(Trainer {
            dir: dir.to_owned(),
            scenarios: eval_scenarios(&config)?,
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
    /// resumed run is past both). [`Extension`] says what else changes for the added steps:
    /// their learning rate (an annealed last stage; Adam's moments and every other state are
    /// kept), their rewards' energy penalty (the replay buffer keeps the rewards it holds), and
    /// the multi-vessel schedule mix from now on. The episode under way is rebuilt from its
    /// cursor under the new rewards and worlds (it stays the same world unless it was reset at
    /// this very step), so that a later resume rebuilds exactly what runs now. Every option
    /// is checked before anything changes. `config.json` is rewritten with the new total
    /// (and rate, penalty, mix).
    pub fn extend_to(&mut self, total: u64, extension: &Extension) -> Result<()> {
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
        let mut config = self.config.clone();
        if let Some(rate) = extension.learning_rate {
            if !(rate.is_finite() && rate > 0.0) {
                bail!("--extend-learning-rate {rate}: give a positive, finite learning rate");
            }
            config.learn.learning_rate = rate;
        }
        if let Some(penalty) = extension.energy_penalty {
            if !(penalty.is_finite() && penalty >= 0.0) {
                bail!("--extend-energy-penalty {penalty}: give a finite, non-negative energy penalty");
            }
            config.energy_penalty = (penalty != 0.0).then_some(penalty);
        }
        if extension.mix_schedules {
            if !config.algo.is_multi() {
                bail!("--extend-mix-schedules: the schedule mix is a multi-vessel option; this run trains one vessel");
            }
            if let Some(from) = config.schedule_mix_from {
                bail!("--extend-mix-schedules: the run already mixes the schedules from step {from}");
            }
            config.schedule_mix_from = Some(self.step);
        }
        config.validate()?;
        if extension.learning_rate.is_some() {
            // The learner reads its rate from its configuration: rebuilt from its own state.
            let state = self.agent.state()?;
            self.agent = Agent::from_state(&config, &state)?;
        }
        if extension.energy_penalty.is_some() || extension.mix_schedules {
            self.env = match &self.env {
                Env::Single(env) => Env::Single(Box::new(env.reshaped(config.shaping())?)),
                Env::Multi(env) => Env::Multi(Box::new(env.remade(config.episode_source(), config.shaping())?)),
            };
        }
        self.config = config;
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
            cursor: match &self.env {
                Env::Single(env) => env.cursor().clone(),
                Env::Multi(_) => crate::env::EpisodeCursor::default(),
            },
            multi_cursor: match &self.env {
                Env::Single(_) => None,
                Env::Multi(env) => Some(env.cursor().clone()),
            },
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
        append_jsonl(&eval_log_path(&self.dir), &record)?;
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
        append_jsonl(&validation_log_path(&self.dir), &record)?;
        Ok(record)
    }

    /// One environment step and whatever the schedule does after it.
    pub fn train_step(&mut self) -> Result<()> {
        let epsilon = self.config.epsilon(self.step);
        let ended = match &mut self.env {
            Env::Single(env) => {
                let obs = *env.obs();
                let (agent, rng) = (&self.agent, &mut self.rng_act);
                let action = profile::time(Phase::Act, || {
                    if rng.next_f64() < epsilon { rng.below(N_ACTIONS as u64) as usize } else { agent.act(&obs, rng) }
                });
                let transition = profile::time(Phase::Env, || env.step(action));
                profile::time(Phase::ReplayPush, || {
                    self.replay.push(&obs, action, transition.reward, &transition.next_obs, transition.done)
                });
                transition.done
            }
            Env::Multi(env) => {
                let Agent::Multi(agent) = &mut self.agent else {
                    bail!("a multi-vessel world with a single-vessel learner")
                };
                let rng = &mut self.rng_act;
                let actions = profile::time(Phase::Act, || agent.act_all(env.observations(), epsilon, rng))?;
                let (transitions, ended) = profile::time(Phase::Env, || env.step(&actions))?;
                profile::time(Phase::ReplayPush, || {
                    for t in &transitions {
                        self.replay.push(&t.obs, t.action, t.reward, &t.next_obs, t.done);
                    }
                });
                ended
            }
        };
        self.step += 1;
        let t = self.step;
        if ended {
            self.episodes += 1;
            profile::time(Phase::Env, || match &mut self.env {
                Env::Single(env) => env.reset_next(t),
                Env::Multi(env) => env.reset_next(t),
            })?;
        }
        let c = &self.config;
        if t >= c.learning_starts && t.is_multiple_of(c.train_freq) && self.replay.len() >= c.batch_size {
            profile::time(Phase::ReplaySample, || {
                self.replay.sample(c.batch_size, &mut self.rng_learn, &mut self.batch)
            });
            self.last_stats = self.agent.update(&self.batch, &mut self.rng_learn)?;
            self.updates += 1;
        }
        if t.is_multiple_of(self.config.target_update) {
            profile::time(Phase::TargetCopy, || self.agent.copy_target());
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
        // Steps and seconds of the training steps alone, before and while learning
        // (evaluations and checkpoints excluded), for the profile report.
        let mut stretches = [profile::Stretch::default(); 2];
        // CPU time at the start of the current stretch.
        let mut cpu_mark: Option<(usize, f64)> = None;
        while self.step < total {
            if profile::enabled() {
                let learning = usize::from(self.step + 1 >= self.config.learning_starts);
                if cpu_mark.is_none_or(|(k, _)| k != learning) {
                    let now = profile::thread_cpu_seconds().unwrap_or(0.0);
                    if let Some((k, since)) = cpu_mark {
                        stretches[k].cpu_seconds += now - since;
                    }
                    cpu_mark = Some((learning, now));
                }
                profile::set_learning(learning == 1);
                let began = Instant::now();
                self.train_step()?;
                let s = &mut stretches[learning];
                s.steps += 1;
                s.seconds += began.elapsed().as_secs_f64();
                let t = self.step;
                if t == total || options.stop_after.is_some_and(|s| t >= s) {
                    let now = profile::thread_cpu_seconds().unwrap_or(0.0);
                    if let Some((k, since)) = cpu_mark.take() {
                        stretches[k].cpu_seconds += now - since;
                    }
                }
            } else {
                self.train_step()?;
            }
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
        if profile::enabled() {
            eprint!("{}", profile::report(&stretches));
        }
        Ok(())
    }
}
