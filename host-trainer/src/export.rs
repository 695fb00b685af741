//! Writing eddy-core weight files (`.eddy`) and their JSON metadata.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use eddy_core::{DqnWeights, IqnWeights, NetworkWeights};
use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::checkpoint::{self, write_atomic};
use crate::config::{Algo, EvalRecord, Meta, TrainConfig};
use crate::learner::{DqnLearner, IqnLearner, TargetRule};

/// Encodes weights into eddy-core's format and checks that they decode to the same bits
/// (eddy-sim's `weights_io::encode_verified`, the one encoder of the workspace).
pub fn encode<W: NetworkWeights>(weights: &W, decoded: &mut W) -> Result<Vec<u8>> {
    eddy_sim::weights_io::encode_verified(weights, decoded).map_err(|e| anyhow!("{e}"))
}

/// Writes encoded weights to `path` atomically and returns their SHA-256 (hex).
pub fn write_weight_file(path: &Path, bytes: &[u8]) -> Result<String> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    eddy_sim::weights_io::write_atomic(path, bytes).map_err(|e| anyhow!("{e}"))?;
    Ok(sha256_hex(bytes))
}

/// SHA-256 of `bytes` as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The metadata written next to an exported weight file.
#[derive(Serialize)]
pub struct ExportMeta {
    /// `iqn` or `dqn`.
    pub architecture: Algo,
    /// The weight file's name.
    pub weights_file: String,
    /// SHA-256 of the weight file (hex).
    pub sha256: String,
    /// Its size in bytes.
    pub bytes: usize,
    /// Network parameters.
    pub parameters: usize,
    /// The run's seed.
    pub seed: u64,
    /// Environment steps trained.
    pub steps: u64,
    /// Gradient steps.
    pub updates: u64,
    /// The IQN target rule (`None` for DQN).
    pub target_rule: Option<TargetRule>,
    /// `git rev-parse HEAD` of the training tree.
    pub git_revision: Option<String>,
    /// The full training configuration.
    pub training_config: TrainConfig,
    /// The last evaluation (greedy and adaptive).
    pub final_evaluation: Option<EvalRecord>,
    /// The checkpoint exported.
    pub checkpoint: PathBuf,
    /// The exporting program.
    pub exported_by: String,
}

/// Exports a checkpoint's online network to `out` (`.eddy`) and `out` with `.json`.
pub fn export_checkpoint(checkpoint: &Path, out: &Path) -> Result<ExportMeta> {
    let (ckpt, loaded) = if checkpoint.is_dir() {
        match checkpoint::load_latest(checkpoint)? {
            Some((loaded, path)) => (path, loaded),
            None => bail!("{} holds no checkpoint", checkpoint.display()),
        }
    } else {
        (checkpoint.to_owned(), checkpoint::load(checkpoint)?)
    };
    let meta: Meta = serde_json::from_slice(&loaded.meta_json)
        .with_context(|| format!("{}: metadata section is not valid", ckpt.display()))?;
    let config = meta.config.clone();
    let (bytes, parameters) = match config.algo {
        Algo::Iqn => {
            let learner = IqnLearner::from_state(&loaded.learner, config.learn)?;
            let mut w = Box::new(IqnWeights::zeroed());
            learner.weights(&mut w)?;
            (encode(w.as_ref(), &mut Box::new(IqnWeights::zeroed()))?, IqnWeights::PARAMS)
        }
        Algo::Dqn => {
            let learner = DqnLearner::from_state(&loaded.learner, config.learn)?;
            let mut w = Box::new(DqnWeights::zeroed());
            learner.weights(&mut w)?;
            (encode(w.as_ref(), &mut Box::new(DqnWeights::zeroed()))?, DqnWeights::PARAMS)
        }
        Algo::MultiIqn | Algo::MultiDqn => crate::multi_train::export_multi(&config, &loaded.learner)?,
    };
    let sha256 = write_weight_file(out, &bytes)?;
    let export = ExportMeta {
        architecture: config.algo,
        weights_file: out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        sha256,
        bytes: bytes.len(),
        parameters,
        seed: config.seed,
        steps: meta.step,
        updates: meta.updates,
        target_rule: config.algo.is_iqn().then_some(config.learn.target_rule),
        git_revision: meta.git_revision.clone(),
        training_config: config,
        final_evaluation: meta.last_eval.clone(),
        checkpoint: ckpt,
        exported_by: format!("eddy-trainer {}", env!("CARGO_PKG_VERSION")),
    };
    let json = serde_json::to_vec_pretty(&export)?;
    write_atomic(&out.with_extension("json"), |w| Ok(w.write_all(&json)?))?;
    Ok(export)
}
