//! The one episode loop of every environment of the package: [`EnvState`] (scenario source,
//! limits, counters, the running episode, its saved state as scenario plus actions), generic
//! over the world it runs behind [`Episode`]: the single vessel ([`crate::Single`], held by
//! `EnvCore` and, many times, `VecEnvCore`) and the multi-vessel world ([`crate::multi::Multi`],
//! held by `MultiEnvCore`).
//!
//! Saved states (pickle, `copy.deepcopy`): an environment is its settings, its counters, and
//! the running episode as (scenario, actions so far); restoring replays the actions on a new
//! world, which is deterministic, so the restored environment continues bit for bit, and is
//! refused if the replay does not give back the saved [`Episode::Check`].

use std::sync::Arc;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// What the episode loop needs of a world: a scenario to start on, steps, and what a saved
/// state needs (the scenarios as text, the action log, the values a replay must give back).
/// `Self` is the running episode: the world and the tallies of its episode.
pub(crate) trait Episode: Clone + Sized {
    /// A scenario: what a list holds and what a saved episode is.
    type Scenario: Clone;
    /// How a generated source draws its scenarios (saved with the source).
    type Generator: Clone + Serialize + DeserializeOwned;
    /// What applies to every scenario and episode: overrides, mode, recording (saved).
    type Settings: Clone + Serialize + DeserializeOwned;
    /// One step's actions.
    type Actions;
    /// What one step gives back.
    type Out;
    /// The values that replaying a saved episode must give back bit for bit (saved).
    type Check: Serialize + DeserializeOwned + PartialEq;
    /// The options that make a list source, for the error of an index without one.
    const LIST_OPTIONS: &'static str;

    /// Generated episode `episode` of the stream `seed`; `steps`: the actions this
    /// environment has taken, `shared`: a vector environment's actions of all its
    /// sub-environments (the curriculum clocks).
    fn generate(
        generator: &Self::Generator,
        seed: u64,
        episode: u64,
        steps: u64,
        shared: Option<u64>,
    ) -> Self::Scenario;
    /// `scenario` with the settings' overrides applied: what is run, and saved.
    fn prepare(settings: &Self::Settings, scenario: Self::Scenario) -> Self::Scenario;
    /// A new episode on `scenario` (already prepared), reset.
    fn start(scenario: &Self::Scenario, settings: &Self::Settings) -> Result<Self, String>;
    /// One step; `steps`: the episode's actions with this one, `max_steps` its limit. Returns
    /// what the step gave and whether the episode ended with it, and appends the step's
    /// actions to `log` (what [`Episode::replay`] reads back).
    fn step(
        &mut self,
        actions: &Self::Actions,
        settings: &Self::Settings,
        steps: u32,
        max_steps: u32,
        log: &mut Vec<u8>,
    ) -> Result<(Self::Out, bool), String>;
    /// The steps of an action log of this episode (as [`Episode::step`] wrote it).
    fn replay(&self, log: &[u8]) -> Result<Vec<Self::Actions>, String>;
    /// The check of the running episode (`None`: none was started).
    fn check(run: Option<&Self>) -> Self::Check;
    /// Scenarios as text (exact: every f64 round-trips).
    fn scenarios_text(scenarios: &[Self::Scenario]) -> Result<String, String>;
    /// Scenarios from [`Episode::scenarios_text`]'s text.
    fn scenarios_of(text: &str) -> Result<Vec<Self::Scenario>, String>;
}

/// Where an environment's scenarios come from.
#[derive(Clone, Debug)]
pub(crate) enum Source<G, S> {
    /// Drawn per episode from the environment's stream.
    Generated(G),
    /// A fixed list (test case, scenario file), taken in order.
    List(Arc<Vec<S>>),
}

pub(crate) type SourceOf<W> = Source<<W as Episode>::Generator, <W as Episode>::Scenario>;

/// One environment: the source, the settings applied to every scenario, the episode state.
#[derive(Clone)]
pub(crate) struct EnvState<W: Episode> {
    pub(crate) source: SourceOf<W>,
    pub(crate) settings: W::Settings,
    pub(crate) max_steps: u32,
    /// List sources: the first index and the step between episodes (a vector env's sub-env
    /// `i` of `n` takes scenarios i, i + n, ...).
    pub(crate) offset: usize,
    pub(crate) stride: usize,
    base_seed: u64,
    episode: u64,
    pub(crate) next_index: usize,
    /// The running episode (`None` before the first reset).
    pub(crate) run: Option<W>,
    pub(crate) scenario_index: Option<usize>,
    /// Actions (steps) of this episode.
    pub(crate) steps: u32,
    /// Actions (steps) since the environment was made.
    pub(crate) total_env_steps: u64,
    pub(crate) done: bool,
    /// The running episode's scenario (with the overrides applied) and its actions so far:
    /// what a saved environment replays to rebuild its world bit for bit.
    current: Option<W::Scenario>,
    actions: Vec<u8>,
}

impl<W: Episode> EnvState<W> {
    pub(crate) fn new(source: SourceOf<W>, settings: W::Settings, max_steps: u32) -> Self {
        EnvState {
            source,
            settings,
            max_steps,
            offset: 0,
            stride: 1,
            base_seed: 0,
            episode: 0,
            next_index: 0,
            run: None,
            scenario_index: None,
            steps: 0,
            total_env_steps: 0,
            done: false,
            current: None,
            actions: Vec::new(),
        }
    }

    /// Starts the episode stream again from `base_seed` (episode 0, the list's first scenario).
    pub(crate) fn seed(&mut self, base_seed: u64) {
        self.base_seed = base_seed;
        self.episode = 0;
        self.next_index = self.offset;
    }

    pub(crate) fn list_len(&self) -> Option<usize> {
        match &self.source {
            Source::List(list) => Some(list.len()),
            Source::Generated(_) => None,
        }
    }

    /// The next episode's scenario (or scenario `index` of a list); `shared`: the vector
    /// environment's step count, for its shared curriculum clock.
    fn scenario(&mut self, index: Option<usize>, shared: Option<u64>) -> Result<W::Scenario, String> {
        let scenario = match &self.source {
            Source::Generated(generator) => {
                if index.is_some() {
                    return Err(format!("options['index'] needs a scenario list ({})", W::LIST_OPTIONS));
                }
                self.scenario_index = None;
                W::generate(generator, self.base_seed, self.episode, self.total_env_steps, shared)
            }
            Source::List(list) => {
                let i = match index {
                    Some(i) if i >= list.len() => {
                        return Err(format!("scenario index {i} is out of range: the list has {}", list.len()));
                    }
                    Some(i) => i,
                    None => self.next_index % list.len(),
                };
                self.next_index = (i + self.stride) % list.len();
                self.scenario_index = Some(i);
                list[i].clone()
            }
        };
        Ok(scenario)
    }

    /// Starts the next episode (or scenario `index` of a list); returns it.
    pub(crate) fn reset(&mut self, index: Option<usize>, shared: Option<u64>) -> Result<&W, String> {
        let scenario = self.scenario(index, shared)?;
        self.episode = self.episode.wrapping_add(1);
        let scenario = W::prepare(&self.settings, scenario);
        self.start(scenario)
    }

    /// Starts an episode on `scenario` (the overrides already applied).
    fn start(&mut self, scenario: W::Scenario) -> Result<&W, String> {
        let run = W::start(&scenario, &self.settings)?;
        self.current = Some(scenario);
        self.actions.clear();
        self.steps = 0;
        self.done = false;
        Ok(self.run.insert(run))
    }

    /// One step of the running episode.
    pub(crate) fn step(&mut self, actions: &W::Actions) -> Result<W::Out, String> {
        if self.done {
            return Err("the episode has ended: call reset() first".into());
        }
        let run = self.run.as_mut().ok_or("call reset() before step()")?;
        let steps = self.steps + 1;
        let (out, done) = run.step(actions, &self.settings, steps, self.max_steps, &mut self.actions)?;
        self.steps = steps;
        self.total_env_steps += 1;
        self.done = done;
        Ok(out)
    }
}

/// A [`Source`], saved: a generated source's generator (flattened), or a list's scenarios.
#[derive(Serialize, Deserialize)]
#[serde(bound = "")]
pub(crate) struct SavedSource<W: Episode> {
    #[serde(flatten)]
    generated: Option<W::Generator>,
    /// A list's scenarios ([`Episode::scenarios_text`]).
    scenarios: Option<String>,
}

impl<W: Episode> SavedSource<W> {
    pub(crate) fn of(source: &SourceOf<W>) -> Result<Self, String> {
        Ok(match source {
            Source::Generated(generator) => SavedSource { generated: Some(generator.clone()), scenarios: None },
            Source::List(list) => SavedSource { generated: None, scenarios: Some(W::scenarios_text(list)?) },
        })
    }

    pub(crate) fn source(&self) -> Result<SourceOf<W>, String> {
        match (&self.generated, &self.scenarios) {
            (Some(generator), None) => Ok(Source::Generated(generator.clone())),
            (None, Some(text)) => Ok(Source::List(Arc::new(W::scenarios_of(text)?))),
            _ => Err("a saved source is either generated or a list".into()),
        }
    }
}

/// An [`EnvState`] without its source, saved; `steps`, `done` and the check are what
/// replaying the episode must give back (checked).
#[derive(Serialize, Deserialize)]
#[serde(bound = "")]
pub(crate) struct SavedEnvState<W: Episode> {
    #[serde(flatten)]
    settings: W::Settings,
    max_steps: u32,
    offset: usize,
    stride: usize,
    base_seed: u64,
    episode: u64,
    next_index: usize,
    scenario_index: Option<usize>,
    total_env_steps: u64,
    /// The running episode's scenario (its own list), if an episode was started.
    scenario: Option<String>,
    actions: Vec<u8>,
    steps: u32,
    done: bool,
    #[serde(flatten)]
    check: W::Check,
}

impl<W: Episode> SavedEnvState<W> {
    pub(crate) fn of(e: &EnvState<W>) -> Result<Self, String> {
        let scenario = match &e.current {
            Some(sc) => Some(W::scenarios_text(std::slice::from_ref(sc))?),
            None => None,
        };
        Ok(SavedEnvState {
            settings: e.settings.clone(),
            max_steps: e.max_steps,
            offset: e.offset,
            stride: e.stride,
            base_seed: e.base_seed,
            episode: e.episode,
            next_index: e.next_index,
            scenario_index: e.scenario_index,
            total_env_steps: e.total_env_steps,
            scenario,
            actions: e.actions.clone(),
            steps: e.steps,
            done: e.done,
            check: W::check(e.run.as_ref()),
        })
    }

    /// The environment, its episode replayed; refused if the replay does not give back the
    /// saved counters and check bit for bit (a state from another build of eddy).
    pub(crate) fn restore(&self, source: SourceOf<W>) -> Result<EnvState<W>, String> {
        let mut e = EnvState::<W>::new(source, self.settings.clone(), self.max_steps);
        e.offset = self.offset;
        e.stride = self.stride;
        if let Some(text) = &self.scenario {
            let mut list = W::scenarios_of(text)?;
            let scenario = list.pop().filter(|_| list.is_empty()).ok_or("a saved episode has one scenario")?;
            let steps = e.start(scenario)?.replay(&self.actions)?;
            let replayed = u64::try_from(steps.len()).map_err(|e| e.to_string())?;
            e.total_env_steps = self.total_env_steps.checked_sub(replayed).ok_or("more actions than steps")?;
            for actions in &steps {
                e.step(actions)?;
            }
        }
        e.total_env_steps = self.total_env_steps;
        e.base_seed = self.base_seed;
        e.episode = self.episode;
        e.next_index = self.next_index;
        e.scenario_index = self.scenario_index;
        let same = e.steps == self.steps && e.done == self.done && W::check(e.run.as_ref()) == self.check;
        if !same {
            return Err("the saved episode does not replay to its saved state (saved by another build of eddy?)".into());
        }
        Ok(e)
    }
}

/// A one-environment core (`EnvCore`, `MultiEnvCore`), saved.
#[derive(Serialize, Deserialize)]
#[serde(bound = "")]
pub(crate) struct SavedEnv<W: Episode> {
    pub(crate) source: SavedSource<W>,
    pub(crate) env: SavedEnvState<W>,
    pub(crate) f64_obs: bool,
}

impl<W: Episode> SavedEnv<W> {
    pub(crate) fn of(state: &EnvState<W>, f64_obs: bool) -> Result<Self, String> {
        Ok(SavedEnv { source: SavedSource::of(&state.source)?, env: SavedEnvState::of(state)?, f64_obs })
    }

    /// The environment and its `f64_obs`.
    pub(crate) fn restore(&self) -> Result<(EnvState<W>, bool), String> {
        Ok((self.env.restore(self.source.source()?)?, self.f64_obs))
    }
}

/// Serde for a [`eddy_sim::Mode`] as its name ("compat", "strict").
pub(crate) mod mode_name {
    use eddy_sim::Mode;
    use serde::{Deserialize, Deserializer, Serializer};

    pub(crate) fn serialize<S: Serializer>(mode: &Mode, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(mode.name())
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Mode, D::Error> {
        let name = String::deserialize(d)?;
        Mode::from_name(&name).ok_or_else(|| serde::de::Error::custom(format!("unknown mode {name:?}")))
    }
}
