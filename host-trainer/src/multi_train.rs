//! The multi-vessel learners in the training loop (issue 30): acting for every active vessel
//! at once, the updates (the single vessel's learner code over the multi-vessel networks),
//! evaluation through eddy-core's multi-vessel planners.
//!
//! Acting does not run eddy-core: its multi-vessel IQN forward pass runs on portable kernels
//! (439 us for one vessel's K = 32 decision, BENCHMARKS.md), and 3-7 vessels act at every env
//! step, so the trainer runs one batched forward pass of the online network for all vessels
//! that act greedily (the authors' `act`: K = 32 fresh fractions, phi = 1, the mean over
//! fractions, the first maximum): on the host ([`crate::hostnet`], the learner's own values,
//! no copy) when the run's gradient path is the host's, through burn (an acting copy of the
//! online network on the plain device, refreshed after every update) for a run on burn's
//! path, so that each run keeps the numerics it started with. Evaluation and validation run
//! eddy-core's planners, the vessel's code.

use std::sync::Arc;

use anyhow::{Context, Result, anyhow};
use burn::module::Module;
use burn::tensor::Device;
use eddy_core::multi::{MultiDqnWeights, MultiIqnWeights, N_MULTI_OBS};
use eddy_core::{K, N_ACTIONS, Risk};
use eddy_sim::multi::{MultiLoadedPlanner, MultiScenarioEntry};
use eddy_sim::planner_spec::TauSpec;

use crate::config::{Algo, TrainConfig, ValidationSet};
use crate::convert::pytorch_default_init;
use crate::eval::EvalSummary;
use crate::learner::{
    GradientPath, LearnerState, MultiDqnLearner, MultiIqnLearner, QuantileNet, UpdateStats, ValueNet, first_argmax,
};
use crate::model::{obs_tensor_of_width, training_cosine_tensor, training_cosines};
use crate::model_multi::{MultiDqnNet, MultiIqnNet};
use crate::multi_env::{MultiObs, evaluate_multi_planner};
use crate::replay::Batch;
use crate::rng::TrainRng;

fn encode<W: eddy_core::NetworkWeights>(w: &W, scratch: &mut W) -> Result<Vec<u8>> {
    eddy_sim::weights_io::encode_verified(w, scratch).map_err(|e| anyhow!("{e}"))
}

/// The `test_case` of a multi-vessel validation set in `validation.jsonl`.
pub const MULTI_CASE: &str = "multi";

/// A multi-vessel learner and, on burn's gradient path, the copy of its online network
/// that acts (on the plain device, refreshed after every update; `None` on the host path,
/// which acts through the learner's host forward).
pub enum MultiAgent {
    /// IQN.
    Iqn {
        /// The learner.
        learner: Box<MultiIqnLearner>,
        /// The acting copy (burn's path).
        acting: Option<MultiIqnNet>,
    },
    /// DQN.
    Dqn {
        /// The learner.
        learner: Box<MultiDqnLearner>,
        /// The acting copy (burn's path).
        acting: Option<MultiDqnNet>,
    },
}

/// The acting copy of `model` for a run on `path`.
fn acting_copy<N: burn::module::Module>(path: GradientPath, model: impl FnOnce() -> Result<N>) -> Result<Option<N>> {
    Ok(match path {
        GradientPath::Burn => Some(model()?.valid()),
        GradientPath::Host => None,
    })
}

fn tensor_values<const D: usize>(t: burn::tensor::Tensor<D>) -> Result<Vec<f32>> {
    t.into_data().try_into_vec::<f32>().map_err(|e| anyhow!("reading a tensor: {e:?}"))
}

impl MultiAgent {
    /// A fresh learner: PyTorch's default initialisation from stream (seed, 0).
    pub fn new(config: &TrainConfig) -> Result<Self> {
        let mut rng = TrainRng::for_stream(config.seed, 0);
        Ok(match config.algo {
            Algo::MultiIqn => {
                let mut w = Box::new(MultiIqnWeights::zeroed());
                pytorch_default_init(w.as_mut(), &mut rng);
                let learner = Box::new(MultiIqnLearner::new(&w, config.learn)?);
                MultiAgent::Iqn { acting: acting_copy(config.learn.gradient, || learner.model())?, learner }
            }
            Algo::MultiDqn => {
                let mut w = Box::new(MultiDqnWeights::zeroed());
                pytorch_default_init(w.as_mut(), &mut rng);
                let learner = Box::new(MultiDqnLearner::new(&w, config.learn)?);
                MultiAgent::Dqn { acting: acting_copy(config.learn.gradient, || learner.model())?, learner }
            }
            other => return Err(anyhow!("{other:?} is not a multi-vessel learner")),
        })
    }

    /// A learner from a checkpoint's state.
    pub fn from_state(config: &TrainConfig, state: &LearnerState) -> Result<Self> {
        Ok(match config.algo {
            Algo::MultiIqn => {
                let learner = Box::new(MultiIqnLearner::from_state(state, config.learn)?);
                MultiAgent::Iqn { acting: acting_copy(config.learn.gradient, || learner.model())?, learner }
            }
            Algo::MultiDqn => {
                let learner = Box::new(MultiDqnLearner::from_state(state, config.learn)?);
                MultiAgent::Dqn { acting: acting_copy(config.learn.gradient, || learner.model())?, learner }
            }
            other => return Err(anyhow!("{other:?} is not a multi-vessel learner")),
        })
    }

    /// Epsilon-greedy actions of every active vessel (`None` for deactivated ones): per
    /// active vessel in order, a draw below `epsilon` takes a uniformly random action (a
    /// second draw); the others act greedily, in one batched forward pass (IQN: K fresh
    /// fractions per vessel from `rng`, after the epsilon draws).
    pub fn act_all(
        &mut self,
        obs: &[Option<MultiObs>],
        epsilon: f64,
        rng: &mut TrainRng,
    ) -> Result<Vec<Option<usize>>> {
        let mut actions = vec![None; obs.len()];
        let mut greedy = Vec::with_capacity(obs.len());
        for (i, o) in obs.iter().enumerate() {
            if o.is_some() {
                if rng.next_f64() < epsilon {
                    actions[i] = Some(rng.below(N_ACTIONS as u64) as usize);
                } else {
                    greedy.push(i);
                }
            }
        }
        if greedy.is_empty() {
            return Ok(actions);
        }
        let flat: Vec<f32> = greedy.iter().filter_map(|&i| obs[i]).flatten().collect();
        let q: Vec<f32> = match self {
            MultiAgent::Iqn { learner, acting } => {
                let taus: Vec<f32> = (0..greedy.len() * K).map(|_| rng.next_f32()).collect();
                let z = match acting {
                    Some(acting) => {
                        let device = Device::flex();
                        tensor_values(acting.quantile_values(
                            obs_tensor_of_width(&flat, N_MULTI_OBS, &device),
                            training_cosine_tensor(&taus, &device),
                            K,
                        ))?
                    }
                    None => learner.host_quantiles(&flat, &training_cosines(&taus), K)?.to_vec(),
                };
                let mut q = vec![0.0f32; greedy.len() * N_ACTIONS];
                for (qv, zv) in q.chunks_exact_mut(N_ACTIONS).zip(z.chunks_exact(K * N_ACTIONS)) {
                    for row in zv.chunks_exact(N_ACTIONS) {
                        for (a, b) in qv.iter_mut().zip(row) {
                            *a += *b;
                        }
                    }
                    for a in qv.iter_mut() {
                        *a /= K as f32;
                    }
                }
                q
            }
            MultiAgent::Dqn { learner, acting } => match acting {
                Some(acting) => tensor_values(acting.values(obs_tensor_of_width(&flat, N_MULTI_OBS, &Device::flex())))?,
                None => learner.host_values(&flat)?.to_vec(),
            },
        };
        for (&i, qv) in greedy.iter().zip(q.chunks_exact(N_ACTIONS)) {
            let mut values = [0.0f32; N_ACTIONS];
            values.copy_from_slice(qv);
            actions[i] = Some(first_argmax(&values));
        }
        Ok(actions)
    }

    /// One gradient step, then the acting copy (if any) refreshed.
    pub fn update(&mut self, batch: &Batch, rng: &mut TrainRng) -> Result<UpdateStats> {
        Ok(match self {
            MultiAgent::Iqn { learner, acting } => {
                let stats = learner.update(batch, rng)?;
                if let Some(acting) = acting {
                    *acting = learner.model()?.valid();
                }
                stats
            }
            MultiAgent::Dqn { learner, acting } => {
                let stats = learner.update(batch)?;
                if let Some(acting) = acting {
                    *acting = learner.model()?.valid();
                }
                stats
            }
        })
    }

    /// Hard copy online -> target.
    pub fn copy_target(&mut self) {
        match self {
            MultiAgent::Iqn { learner, .. } => learner.copy_target(),
            MultiAgent::Dqn { learner, .. } => learner.copy_target(),
        }
    }

    /// Networks and optimizer as bytes.
    pub fn state(&self) -> Result<LearnerState> {
        match self {
            MultiAgent::Iqn { learner, .. } => learner.state(),
            MultiAgent::Dqn { learner, .. } => learner.state(),
        }
    }

    /// The online network in eddy-core's layout, as a planner for `MultiLoadedPlanner`.
    fn planners(&self) -> Result<(MultiLoadedPlanner, Option<MultiLoadedPlanner>)> {
        match self {
            MultiAgent::Iqn { learner, .. } => {
                let mut w = Box::new(MultiIqnWeights::zeroed());
                learner.weights(&mut w)?;
                let w: Arc<MultiIqnWeights> = Arc::from(w);
                Ok((
                    MultiLoadedPlanner::from_iqn("iqn:online,phi=1.0", w.clone(), Risk::Fixed(1.0), TauSpec::Paper),
                    Some(MultiLoadedPlanner::from_iqn("iqn:online", w, Risk::Adaptive, TauSpec::Paper)),
                ))
            }
            MultiAgent::Dqn { learner, .. } => {
                let mut w = Box::new(MultiDqnWeights::zeroed());
                learner.weights(&mut w)?;
                Ok((MultiLoadedPlanner::from_dqn("dqn:online", Arc::from(w)), None))
            }
        }
    }

    /// The online network as an `.eddy` file (architecture 3 or 4), checked to decode to the
    /// same bits (eddy-sim's encoder, as `export::encode`).
    pub fn encoded(&self) -> Result<Vec<u8>> {
        match self {
            MultiAgent::Iqn { learner, .. } => {
                let mut w = Box::new(MultiIqnWeights::zeroed());
                learner.weights(&mut w)?;
                encode(w.as_ref(), &mut Box::new(MultiIqnWeights::zeroed()))
            }
            MultiAgent::Dqn { learner, .. } => {
                let mut w = Box::new(MultiDqnWeights::zeroed());
                learner.weights(&mut w)?;
                encode(w.as_ref(), &mut Box::new(MultiDqnWeights::zeroed()))
            }
        }
    }

    /// Greedy (IQN: phi = 1) and, for the IQN, adaptive evaluation on `scenarios` (the
    /// paper's fixed fractions).
    pub fn evaluate(&self, scenarios: &[MultiScenarioEntry]) -> Result<(EvalSummary, Option<EvalSummary>)> {
        let (greedy, adaptive) = self.planners()?;
        let g = evaluate_multi_planner(greedy, scenarios).context("multi-vessel evaluation, greedy")?;
        let a = adaptive
            .map(|p| evaluate_multi_planner(p, scenarios).context("multi-vessel evaluation, adaptive"))
            .transpose()?;
        Ok((g, a))
    }
}

/// Validates the multi-vessel `.eddy` file `weights` (of `algo`) on the multi-vessel scenario
/// `files`: IQN adaptive and phi = 1 with the paper's fixed fractions, DQN greedy.
pub fn validate_multi_file(
    algo: Algo,
    weights: &std::path::Path,
    files: &[std::path::PathBuf],
) -> Result<Vec<ValidationSet>> {
    let (greedy, adaptive) = match algo {
        Algo::MultiIqn => {
            let w: Arc<MultiIqnWeights> =
                Arc::from(eddy_sim::weights_io::load_multi_iqn(weights).map_err(|e| anyhow!("{e}"))?);
            let text = format!("iqn:{}", weights.display());
            (
                MultiLoadedPlanner::from_iqn(&format!("{text},phi=1.0"), w.clone(), Risk::Fixed(1.0), TauSpec::Paper),
                Some(MultiLoadedPlanner::from_iqn(&text, w, Risk::Adaptive, TauSpec::Paper)),
            )
        }
        Algo::MultiDqn => {
            let w = eddy_sim::weights_io::load_multi_dqn(weights).map_err(|e| anyhow!("{e}"))?;
            (MultiLoadedPlanner::from_dqn(&format!("dqn:{}", weights.display()), Arc::from(w)), None)
        }
        other => return Err(anyhow!("{other:?} is not a multi-vessel learner")),
    };
    let mut sets = Vec::with_capacity(files.len());
    for file in files {
        let scenarios = crate::multi_env::load_multi_scenarios(file)?;
        let g = evaluate_multi_planner(greedy.clone(), &scenarios)?;
        let a = adaptive.as_ref().map(|p| evaluate_multi_planner(p.clone(), &scenarios)).transpose()?;
        sets.push(ValidationSet { file: file.clone(), test_case: Some(MULTI_CASE.to_owned()), greedy: g, adaptive: a });
    }
    Ok(sets)
}

/// A multi-vessel checkpoint's online network as an `.eddy` file and its parameter count.
pub fn export_multi(config: &TrainConfig, state: &LearnerState) -> Result<(Vec<u8>, usize)> {
    use eddy_core::NetworkWeights;
    let agent = MultiAgent::from_state(config, state)?;
    let params = match config.algo {
        Algo::MultiIqn => MultiIqnWeights::PARAMS,
        _ => MultiDqnWeights::PARAMS,
    };
    Ok((agent.encoded()?, params))
}
