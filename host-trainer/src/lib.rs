//! # eddy-trainer: IQN and DQN learning on the CPU
//!
//! The only crate of eddy that knows burn. It trains the learned planners of
//! `shared/SPEC.md` (sections 5 and 6; the multi-vessel ones of issue 30 too) and hands their
//! weights to eddy-core. burn holds the networks' definitions and records (checkpoints,
//! import); the gradient step runs on the host ([`hostnet`]) for new runs and on burn's
//! autodiff for runs made before ([`learner::GradientPath`], part of a run's configuration).
//!
//! The data flow, module by module:
//!
//! 1. [`env`]: the adapter to eddy-sim (training episodes by `(seed, episode)`, the
//!    curriculum, evaluation episodes). Nothing else touches eddy-sim.
//! 2. [`replay`]: the preallocated uniform replay buffer.
//! 3. [`model`] and [`model_multi`]: the networks as burn modules, field names = PyTorch
//!    names (the multi-vessel ones eddy's).
//! 4. [`convert`]: burn <-> eddy-core weights, bit for bit.
//! 5. [`learner`]: one gradient step (quantile Huber / Huber with their gradients on the
//!    host, the target rules) on the run's gradient path; [`hostnet`]: the networks' forward
//!    and backward passes on the host (matrixmultiply, one thread) over [`adam`]'s flat
//!    layout; [`adam`]: global gradient-norm clipping and Adam fused in one host pass, burn's
//!    arithmetic and record format.
//! 6. [`config`]: what defines a run ([`config::TrainConfig`]) and what it leaves in its
//!    directory (checkpoint metadata, the evaluation and validation records, file names).
//! 7. [`train`]: the schedule (epsilon, learning starts, update and target periods),
//!    acting through eddy-core, evaluation, checkpoints, resumption; [`multi_env`] and
//!    [`multi_train`]: the multi-vessel world and learners in that loop.
//! 8. [`eval`]: greedy and adaptive evaluation through eddy-core's planners.
//! 9. [`checkpoint`]: atomic, checksummed checkpoint files.
//! 10. [`import`] and [`export`]: PyTorch state dicts in, `.eddy` weight files (+ JSON) out.
//! 11. [`curves`] and [`sweep`]: learning-curve plots over seeds, parallel seed runs.
//! 12. [`profile`]: where a run's time goes (`eddy-train train --profile`), off by default.
//!
//! ## Commands (`eddy-train`)
//!
//! ```text
//! eddy-train import --pytorch ../shared/reference/iqn_seed3/network_params.pth --arch iqn --out W.eddy
//! eddy-train import --pytorch ../shared/reference/dqn_seed3/policy.pth --arch dqn --out W.eddy
//! eddy-train train --algo iqn|dqn --seed S --steps 3000000 --out DIR [--target-rule paper|authors] [--gradient host|burn]
//! eddy-train train --resume DIR
//! eddy-train export --checkpoint DIR --out weights/NAME.eddy      # + weights/NAME.json
//! eddy-train curves DIR... --out curves.png|svg
//! eddy-train sweep --algo iqn --seeds 0..5 --jobs 2 --out RUNS [-- TRAIN OPTIONS]
//! ```
//!
//! A run directory holds `config.json` (the [`config::TrainConfig`]), `eval.jsonl` (one
//! [`config::EvalRecord`] per evaluation) and `checkpoint.bin` (the last checkpoint, replay
//! buffer included: 215 MB when full, 0.5 s to write).
//!
//! Architecture invariant: a single vessel's acting never calls burn. After every gradient
//! step the online weights are copied into eddy-core's `IqnWeights`/`DqnWeights` and the
//! environment steps run eddy-core's forward pass, the same code the vessel runs. The
//! multi-vessel trainer acts for 3-7 vessels at once through one batched forward pass of the
//! online network instead ([`multi_train`]): on the host ([`hostnet`]) on the host gradient
//! path, through burn (an acting copy) on burn's, each run with the numerics it started with.
//! Evaluation and validation always run eddy-core's planners.

pub mod adam;
pub mod checkpoint;
pub mod choose;
pub mod config;
pub mod convert;
pub mod curves;
pub mod env;
pub mod eval;
pub mod export;
pub mod hostnet;
pub mod import;
pub mod learner;
pub mod model;
pub mod model_multi;
pub mod multi_env;
pub mod multi_train;
pub mod profile;
pub mod replay;
pub mod rng;
pub mod sweep;
pub mod sweep_cluster;
pub mod train;
