//! The multi-vessel training environment (issue 30): the authors' `MarineNavEnv2` with their
//! curriculum (`config/config_IQN.json` of their repository at 889bfed), through eddy-sim's
//! multi-vessel world, and the adapter's other uses of `eddy_sim::multi` (evaluation
//! episodes, scenario files). Like [`crate::env`] for the single vessel, this is the one
//! file of the trainer that touches the multi-vessel simulator.
//!
//! The authors' trainer (`policy/trainer.py`): one `MarineNavEnv2(seed)` is reset with the
//! curriculum stage of the total step count; every active vessel acts; each active vessel's
//! transition goes into ONE replay memory shared by all; after the step, vessels that
//! collided or reached their goal are deactivated; the episode ends after the 1001st step
//! (`ep_length >= 1000`, where the env marks every vessel done: "too long episode") or when
//! every vessel is deactivated. Here episode `e` of a run is generated from its own numpy
//! stream, `RandomState(u32 from (seed, e))` (`eddy_sim::multi::generate_multi_episode`, also
//! the Python `MultiVesselEnv`'s; the authors draw every episode from one stream), so that a
//! checkpoint stores only the episode index, its reset step and the actions so far
//! ([`MultiCursor`]), as for the single vessel.

use std::path::Path;

use anyhow::{Context, Result, bail};
use eddy_sim::multi::{
    MultiCounts, MultiEpisode, MultiLoadedPlanner, MultiScenarioEntry, MultiWorld, N_OBS_MULTI, evaluate_multi,
    generate_multi_episode, multi_stream,
};
use eddy_sim::{Action, Mode};
use serde::{Deserialize, Serialize};

use crate::env::{Curriculum, Shaping};
use crate::eval::{EvalSummary, mean_se};

/// One vessel's observation as the networks see it (`torch.tensor(state).float()`).
pub type MultiObs = [f32; N_OBS_MULTI];

/// The authors' env limit: the episode ends after the step at `ep_length >= 1000`.
pub const EPISODE_LIMIT: u32 = 1000;

/// The authors' training curriculum: from each step count on, the counts of the episodes
/// reset then (`timesteps`, `num_cooperative`, `num_cores`, `num_obstacles`,
/// `min_start_goal_dis`).
pub const MULTI_SCHEDULE: [(u64, usize, usize, usize, f64); 6] = [
    (0, 3, 4, 0, 30.0),
    (1_000_000, 5, 6, 0, 35.0),
    (2_000_000, 7, 8, 0, 40.0),
    (3_000_000, 7, 8, 6, 40.0),
    (4_000_000, 7, 8, 8, 40.0),
    (5_000_000, 7, 8, 10, 40.0),
];

/// The tiny multi-vessel world of the tests: 2 vessels, 1 core, 2 obstacles, 20 m apart.
pub const MULTI_TINY: (usize, usize, usize, f64) = (2, 1, 2, 20.0);

/// The authors' training evaluation (`eval_schedule`): 10 episodes of each of these counts,
/// from `MarineNavEnv2(253)`; eddy runs them with the test protocol's 361-action limit.
pub const MULTI_EVAL_SCHEDULE: [(usize, usize, usize); 6] =
    [(3, 4, 0), (5, 6, 0), (7, 8, 0), (3, 4, 6), (5, 6, 8), (7, 8, 10)];

/// The authors' training-evaluation env seed.
pub const MULTI_EVAL_SEED: u64 = 253;

/// The counts of an episode reset after `total_steps` training steps.
pub fn multi_counts(curriculum: Curriculum, total_steps: u64) -> Result<MultiCounts> {
    match curriculum {
        Curriculum::MultiPaper => {
            // numpy: idx = len(diffs[diffs <= 0]) - 1, the last stage that has begun.
            let stage = MULTI_SCHEDULE.iter().rev().find(|s| s.0 <= total_steps).unwrap_or(&MULTI_SCHEDULE[0]);
            Ok(MultiCounts::new(stage.1, stage.2, stage.3, stage.4))
        }
        Curriculum::MultiTiny => Ok(MultiCounts::new(MULTI_TINY.0, MULTI_TINY.1, MULTI_TINY.2, MULTI_TINY.3)),
        Curriculum::Paper | Curriculum::Tiny => bail!("curriculum {curriculum:?} is a single-vessel one"),
    }
}

/// Where a multi-vessel run's episodes take their counts from: its curriculum, and, from
/// step `mix_from` on (eddy's variant, beyond the authors' trainer), the authors' five
/// evaluation schedules in turn ([`MultiCounts::evaluation_schedules`]: episode `e` takes
/// schedule `e mod 5`) instead. The authors' curriculum ends on 7 vessels, 8 cores and 10
/// obstacles alone, so their network last saw 3 vessels in its first million steps, without
/// obstacles; the mix trains on the worlds the protocol tests, in equal parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EpisodeSource {
    /// The curriculum (episodes reset before `mix_from`, or all of them).
    pub curriculum: Curriculum,
    /// Episodes reset at or after this step take the evaluation schedules in turn.
    pub mix_from: Option<u64>,
}

impl From<Curriculum> for EpisodeSource {
    fn from(curriculum: Curriculum) -> Self {
        EpisodeSource { curriculum, mix_from: None }
    }
}

impl EpisodeSource {
    /// The counts of episode `episode`, reset after `total_steps` training steps.
    pub fn counts(&self, total_steps: u64, episode: u64) -> Result<MultiCounts> {
        let mut counts = multi_counts(self.curriculum, total_steps)?;
        if self.mix_from.is_some_and(|from| total_steps >= from) {
            let schedules = MultiCounts::evaluation_schedules();
            if let Some(&c) = schedules.get((episode % schedules.len() as u64) as usize) {
                counts = c;
            }
        }
        Ok(counts)
    }
}

/// Marks a deactivated vessel in [`MultiCursor::actions`].
const NO_ACTION: u8 = u8::MAX;

/// Where the current multi-vessel training episode stands, enough to rebuild it exactly.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiCursor {
    /// Index of the episode in the run's stream.
    pub episode: u64,
    /// Total training steps when it was reset (fixes its curriculum stage).
    pub reset_at_step: u64,
    /// Vessels in the episode.
    pub vessels: usize,
    /// The actions so far: one byte per vessel per env step, 255 for a deactivated vessel.
    pub actions: Vec<u8>,
    /// Sum of every vessel's training reward so far (checked bit for bit on restore).
    pub reward_sum: f64,
}

/// One active vessel's transition of an env step.
#[derive(Clone, Copy, Debug)]
pub struct MultiTransition {
    /// The vessel.
    pub vessel: usize,
    /// Its observation before the step.
    pub obs: MultiObs,
    /// Its action.
    pub action: usize,
    /// Its training reward.
    pub reward: f32,
    /// Its observation after the step.
    pub next_obs: MultiObs,
    /// The env's `done` for it (collision, goal, or the episode limit).
    pub done: bool,
}

/// The multi-vessel training environment: a stream of generated episodes.
pub struct MultiTrainEnv {
    world: MultiWorld,
    seed: u64,
    source: EpisodeSource,
    shaping: Shaping,
    cursor: MultiCursor,
    /// Each vessel's current observation; `None` once deactivated.
    obs: Vec<Option<MultiObs>>,
    /// The authors' `ep_length`: env steps done in the episode.
    length: u32,
}

fn sensed(values: &[f64; N_OBS_MULTI]) -> MultiObs {
    eddy_core::multi::MultiObservation::from_f64(values).values
}

fn action_of(index: usize) -> Action {
    eddy_sim::action::action(index.min(eddy_sim::N_ACTIONS - 1)).unwrap_or(Action::ALL[0])
}

impl MultiTrainEnv {
    /// Episode 0 of the stream seeded with `seed`.
    pub fn new(seed: u64, source: impl Into<EpisodeSource>, shaping: Shaping) -> Result<Self> {
        Self::restore(seed, source, shaping, MultiCursor::default())
    }

    /// Rebuilds an episode in progress by regenerating its scenario and replaying its actions.
    pub fn restore(seed: u64, source: impl Into<EpisodeSource>, shaping: Shaping, cursor: MultiCursor) -> Result<Self> {
        Self::rebuild(seed, source.into(), shaping, cursor, true)
    }

    /// The same episode under `shaping` from its start (a run lengthened with another energy
    /// penalty): the steps so far are replayed, and the reward sum becomes the new shaping's,
    /// so that a later checkpoint restores with the new shaping.
    pub fn reshaped(&self, shaping: Shaping) -> Result<Self> {
        self.remade(self.source, shaping)
    }

    /// The same cursor under another episode source and shaping (a run lengthened with other
    /// worlds): the episode is regenerated from `source` (the same one, unless it was reset
    /// at or after the new `mix_from`) and its steps so far replayed, so that a later resume
    /// rebuilds exactly what runs now.
    pub fn remade(&self, source: EpisodeSource, shaping: Shaping) -> Result<Self> {
        let mut cursor = self.cursor.clone();
        if source.counts(cursor.reset_at_step, cursor.episode)?
            != self.source.counts(cursor.reset_at_step, cursor.episode)?
        {
            // Another world: it starts from its beginning.
            cursor.actions.clear();
            cursor.vessels = 0;
        }
        Self::rebuild(self.seed, source, shaping, cursor, false)
    }

    fn rebuild(seed: u64, source: EpisodeSource, shaping: Shaping, cursor: MultiCursor, check: bool) -> Result<Self> {
        if shaping.boundary != crate::env::Boundary::Open {
            bail!("the multi-vessel training world has no boundary (the authors' env has none)");
        }
        let counts = source.counts(cursor.reset_at_step, cursor.episode)?;
        let scenario = generate_multi_episode(&counts, seed, cursor.episode);
        let mut world = MultiWorld::from_scenario(&scenario, Mode::Compat)
            .with_context(|| format!("generated multi-vessel training episode {} is invalid", cursor.episode))?;
        let obs = world.reset().iter().map(|o| Some(sensed(o))).collect();
        let replayed = cursor.actions.clone();
        let mut env = MultiTrainEnv {
            world,
            seed,
            source,
            shaping,
            cursor: MultiCursor { actions: Vec::new(), reward_sum: 0.0, vessels: 0, ..cursor.clone() },
            obs,
            length: 0,
        };
        env.cursor.vessels = env.world.len();
        if cursor.vessels != 0 && cursor.vessels != env.world.len() {
            bail!(
                "checkpointed multi-vessel episode {} had {} vessels, its regeneration {}: the simulator changed",
                cursor.episode,
                cursor.vessels,
                env.world.len()
            );
        }
        let n = env.world.len().max(1);
        for step in replayed.chunks(n) {
            let actions: Vec<Option<usize>> =
                step.iter().map(|&a| (a != NO_ACTION).then_some(usize::from(a))).collect();
            let (_, ended) = env.step(&actions)?;
            if ended {
                bail!(
                    "checkpointed multi-vessel episode {} ended during its replay: the simulator changed",
                    cursor.episode
                );
            }
        }
        if check && env.cursor.reward_sum.to_bits() != cursor.reward_sum.to_bits() {
            bail!(
                "replaying multi-vessel episode {} gave reward sum {}, the checkpoint says {}: the simulator changed",
                cursor.episode,
                env.cursor.reward_sum,
                cursor.reward_sum
            );
        }
        Ok(env)
    }

    /// Each vessel's observation; `None` for a deactivated one (it gets no action).
    pub fn observations(&self) -> &[Option<MultiObs>] {
        &self.obs
    }

    /// Where the episode stands (for a checkpoint).
    pub fn cursor(&self) -> &MultiCursor {
        &self.cursor
    }

    /// One env step with `actions[i]` for each active vessel (`None` for deactivated ones):
    /// the active vessels' transitions, and whether the episode ended with it.
    pub fn step(&mut self, actions: &[Option<usize>]) -> Result<(Vec<MultiTransition>, bool)> {
        let taken: Vec<Option<Action>> = actions.iter().map(|a| a.map(action_of)).collect();
        let steps = self.world.step(&taken).map_err(|e| anyhow::anyhow!("multi-vessel training step: {e}"))?;
        let mut out = Vec::with_capacity(steps.len());
        for (i, s) in steps.iter().enumerate() {
            let (Some(obs), Some(next), Some(action)) =
                (self.obs.get(i).copied().flatten(), s.observation.as_ref(), actions.get(i).copied().flatten())
            else {
                continue;
            };
            let mut reward = s.reward;
            if self.shaping.energy_penalty != 0.0 {
                reward -= self.shaping.energy_penalty * f64::from(action_of(action).energy());
            }
            self.cursor.reward_sum += reward;
            let next_obs = sensed(next);
            out.push(MultiTransition { vessel: i, obs, action, reward: reward as f32, next_obs, done: s.done });
            if let Some(slot) = self.obs.get_mut(i) {
                *slot = Some(next_obs);
            }
        }
        self.cursor.actions.extend(actions.iter().map(|a| a.map_or(NO_ACTION, |a| a.min(8) as u8)));
        self.world.deactivate_finished();
        for (i, slot) in self.obs.iter_mut().enumerate() {
            if self.world.vessel(i).is_none_or(|v| v.deactivated()) {
                *slot = None;
            }
        }
        let ended = self.length >= EPISODE_LIMIT || self.world.all_deactivated();
        self.length += 1;
        Ok((out, ended))
    }

    /// Starts the next episode of the stream; `total_steps` picks its curriculum stage.
    pub fn reset_next(&mut self, total_steps: u64) -> Result<()> {
        let cursor =
            MultiCursor { episode: self.cursor.episode + 1, reset_at_step: total_steps, ..MultiCursor::default() };
        *self = Self::restore(self.seed, self.source, self.shaping, cursor)?;
        Ok(())
    }
}

/// The training-evaluation scenarios of a generated set: the authors' `eval_schedule` (10 of
/// each of [`MULTI_EVAL_SCHEDULE`], 40 m apart) from one env seeded `seed`; the tiny
/// curriculum's world instead for [`Curriculum::MultiTiny`] (`count` of them).
pub fn multi_eval_scenarios(curriculum: Curriculum, seed: u64, count: usize) -> Result<Vec<MultiScenarioEntry>> {
    let seed = u32::try_from(seed).with_context(|| format!("evaluation seed {seed} is not a numpy seed (< 2^32)"))?;
    let counts: Vec<MultiCounts> = match curriculum {
        Curriculum::MultiTiny => vec![multi_counts(curriculum, 0)?; count],
        _ => MULTI_EVAL_SCHEDULE
            .iter()
            .flat_map(|&(v, c, o)| std::iter::repeat_n(MultiCounts::new(v, c, o, 40.0), 10))
            .collect(),
    };
    Ok(multi_stream(seed, counts)
        .into_iter()
        .enumerate()
        .map(|(i, scenario)| MultiScenarioEntry { config_index: None, episode: Some(i as u64), scenario })
        .collect())
}

/// A multi-vessel scenario file (`eddy-sim scenarios --multi` output, or the authors'
/// `eval_scenarios_multi.json`).
pub fn load_multi_scenarios(path: &Path) -> Result<Vec<MultiScenarioEntry>> {
    Ok(eddy_sim::multi::load_multi_scenarios(path)?)
}

/// `planner` on every scenario (the test protocol: compat, 361 actions, one thread), summed
/// up as the authors' training evaluation does: an episode succeeds when every vessel
/// reaches its goal; its return, time and energy are the means over its vessels; time and
/// energy are averaged over the successful episodes; collision and out-of-bounds rates count
/// episodes with at least one such vessel.
pub fn evaluate_multi_planner(planner: MultiLoadedPlanner, scenarios: &[MultiScenarioEntry]) -> Result<EvalSummary> {
    let runs = evaluate_multi(&[planner], scenarios, Mode::Compat, 1, &|_| {}).map_err(|e| anyhow::anyhow!("{e}"))?;
    let episodes: Vec<&MultiEpisode> = runs.iter().map(|r| &r.episode).collect();
    Ok(summary_of(&episodes))
}

fn summary_of(episodes: &[&MultiEpisode]) -> EvalSummary {
    use eddy_sim::multi::VesselOutcome;
    let n = episodes.len().max(1) as f64;
    let vessel_mean = |e: &MultiEpisode, f: fn(&eddy_sim::multi::VesselResult) -> f64| {
        e.vessels.iter().map(f).sum::<f64>() / e.vessels.len().max(1) as f64
    };
    let returns: Vec<f64> = episodes.iter().map(|e| vessel_mean(e, |v| v.discounted_reward)).collect();
    let (return_mean, return_se) = if returns.is_empty() { (0.0, 0.0) } else { mean_se(&returns) };
    let wins: Vec<&&MultiEpisode> = episodes.iter().filter(|e| e.success).collect();
    let over_wins = |f: fn(&eddy_sim::multi::VesselResult) -> f64| {
        (!wins.is_empty()).then(|| wins.iter().map(|e| vessel_mean(e, f)).sum::<f64>() / wins.len() as f64)
    };
    let any =
        |o: VesselOutcome| episodes.iter().filter(|e| e.vessels.iter().any(|v| v.outcome == o)).count() as f64 / n;
    let success = wins.len() as f64 / n;
    EvalSummary {
        episodes: episodes.len(),
        return_mean,
        return_se,
        success_rate: success,
        success_se: (success * (1.0 - success) / n).sqrt(),
        out_of_bounds_rate: any(VesselOutcome::OutOfBounds),
        collision_rate: any(VesselOutcome::Collision),
        time_mean: over_wins(|v| v.time),
        energy_mean: over_wins(|v| v.energy),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_is_the_authors_by_step_count() {
        let c = |t| multi_counts(Curriculum::MultiPaper, t).unwrap();
        assert_eq!((c(0).cooperative, c(0).cores, c(0).obstacles), (3, 4, 0));
        assert_eq!(c(999_999).cooperative, 3);
        assert_eq!((c(1_000_000).cooperative, c(1_000_000).min_start_goal_dis), (5, 35.0));
        assert_eq!(c(5_999_999).obstacles, 10);
        assert!(multi_counts(Curriculum::Paper, 0).is_err());
    }

    #[test]
    fn the_mix_takes_the_evaluation_schedules_in_turn_from_its_step() {
        let schedules = MultiCounts::evaluation_schedules();
        let paper = EpisodeSource::from(Curriculum::MultiPaper);
        let mixed = EpisodeSource { mix_from: Some(7_000_000), ..paper };
        for episode in 0..12 {
            // Before the mix, the curriculum's stage whatever the episode.
            assert_eq!(mixed.counts(6_999_999, episode).unwrap(), paper.counts(6_999_999, episode).unwrap());
            assert_eq!(mixed.counts(7_000_000, episode).unwrap(), schedules[episode as usize % schedules.len()]);
        }
        let late: Vec<usize> = (40..45).map(|e| mixed.counts(9_000_000, e).unwrap().cooperative).collect();
        assert_eq!(late, [3, 4, 5, 6, 7].to_vec());
        // A single-vessel curriculum is refused with or without the mix.
        assert!(EpisodeSource { curriculum: Curriculum::Paper, mix_from: Some(0) }.counts(1, 0).is_err());
    }

    #[test]
    fn a_remade_episode_is_the_same_world_unless_the_mix_reaches_it() {
        let paper = EpisodeSource::from(Curriculum::MultiPaper);
        let mut env = MultiTrainEnv::new(5, paper, Shaping::PAPER).unwrap();
        drive(&mut env, 40);
        let reset = env.cursor().reset_at_step;
        // A mix from a later step keeps the episode under way, steps and all.
        let later = env.remade(EpisodeSource { mix_from: Some(reset + 1), ..paper }, Shaping::PAPER).unwrap();
        assert_eq!(later.cursor(), env.cursor());
        assert_eq!(later.observations(), env.observations());
        // A mix from its reset step makes it the schedule's world, from its start, and a
        // restore from that cursor rebuilds the same.
        let source = EpisodeSource { mix_from: Some(reset), ..paper };
        let now = env.remade(source, Shaping::PAPER).unwrap();
        assert_ne!(source.counts(reset, 0).unwrap(), paper.counts(reset, 0).unwrap());
        let fresh = MultiCursor { episode: env.cursor().episode, reset_at_step: reset, ..MultiCursor::default() };
        let start = MultiTrainEnv::restore(5, source, Shaping::PAPER, fresh).unwrap();
        assert_eq!(now.observations(), start.observations());
        assert_ne!(now.observations(), env.observations());
        assert!(now.cursor().actions.is_empty());
        let again = MultiTrainEnv::restore(5, source, Shaping::PAPER, now.cursor().clone()).unwrap();
        assert_eq!(again.observations(), now.observations());
    }

    /// Steps `env` with a fixed action pattern until its episode ends or `limit` steps.
    fn drive(env: &mut MultiTrainEnv, limit: usize) -> (usize, Vec<MultiTransition>) {
        let mut all = Vec::new();
        for k in 0..limit {
            let actions: Vec<Option<usize>> =
                env.observations().iter().enumerate().map(|(i, o)| o.map(|_| (k * 7 + i * 3) % 9)).collect();
            let (t, ended) = env.step(&actions).unwrap();
            all.extend(t);
            if ended {
                return (k + 1, all);
            }
        }
        (limit, all)
    }

    #[test]
    fn a_restored_episode_goes_on_exactly() {
        let mut env = MultiTrainEnv::new(5, Curriculum::MultiPaper, Shaping::PAPER).unwrap();
        drive(&mut env, 40);
        let mut copy = MultiTrainEnv::restore(5, Curriculum::MultiPaper, Shaping::PAPER, env.cursor().clone()).unwrap();
        assert_eq!(copy.observations(), env.observations());
        let (a, ta) = drive(&mut env, 2000);
        let (b, tb) = drive(&mut copy, 2000);
        assert_eq!(a, b);
        assert_eq!(ta.len(), tb.len());
        for (x, y) in ta.iter().zip(&tb) {
            assert_eq!(
                (x.vessel, x.action, x.reward.to_bits(), x.done),
                (y.vessel, y.action, y.reward.to_bits(), y.done)
            );
            assert_eq!(x.next_obs.map(f32::to_bits), y.next_obs.map(f32::to_bits));
        }
        let mut damaged = env.cursor().clone();
        damaged.reward_sum += 1.0;
        assert!(MultiTrainEnv::restore(5, Curriculum::MultiPaper, Shaping::PAPER, damaged).is_err());
    }

    #[test]
    fn an_episode_ends_when_every_vessel_is_done_or_at_the_limit() {
        let mut env = MultiTrainEnv::new(1, Curriculum::MultiTiny, Shaping::PAPER).unwrap();
        let n = env.observations().len();
        let (steps, transitions) = drive(&mut env, 5000);
        assert!(steps as u32 <= EPISODE_LIMIT + 1, "{steps} steps");
        // Each vessel's transitions stop at its first `done`, and every vessel has one.
        for v in 0..n {
            let mine: Vec<&MultiTransition> = transitions.iter().filter(|t| t.vessel == v).collect();
            let first_done = mine.iter().position(|t| t.done).expect("every vessel ends");
            assert_eq!(first_done + 1, mine.len(), "vessel {v} acted after its end");
        }
        assert!(env.observations().iter().all(Option::is_none) || steps as u32 == EPISODE_LIMIT + 1);
    }
}
