//! PyTorch state dicts -> eddy-core weights, through burn-store's PyTorch reader.
//!
//! The IQN file (`network_params.pth`) is the authors' `ObsEncoder` state dict, whose keys
//! are the field names of [`IqnNet`]. The DQN file (`policy.pth`) is SB3's policy state dict:
//! `q_net.*` (loaded) and `q_net_target.*` (a copy, ignored); the head's `q_net.q_net.N`
//! keys are remapped to the `layer_N` fields (see [`crate::model`]).

use std::path::Path;

use anyhow::{Context, Result, bail};
use burn::store::{ApplyResult, ModuleSnapshot, PytorchStore};
use burn::tensor::Device;
use eddy_core::{DqnWeights, IqnWeights, NetworkWeights};

use crate::convert;
use crate::model::{DqnNet, IqnNet};

fn check(result: &ApplyResult, expected: usize, path: &Path, ignorable: &str) -> Result<()> {
    let unused: Vec<&String> =
        result.unused.iter().filter(|k| ignorable.is_empty() || !k.starts_with(ignorable)).collect();
    if !unused.is_empty() {
        bail!("{}: tensors that the network does not have: {unused:?}", path.display());
    }
    if result.applied.len() != expected {
        bail!("{}: {} tensors loaded, the network has {expected}: {result}", path.display(), result.applied.len());
    }
    Ok(())
}

fn store(path: &Path) -> Result<PytorchStore> {
    if !path.is_file() {
        bail!("{}: no such file", path.display());
    }
    Ok(PytorchStore::from_file(path).map_indices_contiguous(false))
}

/// Reads the authors' IQN state dict into eddy-core weights.
pub fn import_iqn(path: &Path) -> Result<Box<IqnWeights>> {
    let device = Device::flex();
    let mut net = IqnNet::new(&device);
    let mut store = store(path)?;
    let result = net.load_from(&mut store).with_context(|| format!("{}: not an IQN state dict", path.display()))?;
    check(&result, IqnWeights::TENSORS.len(), path, "")?;
    let mut weights = Box::new(IqnWeights::zeroed());
    convert::iqn_to_core(&net, &mut weights)?;
    Ok(weights)
}

/// Reads SB3's DQN policy state dict (keys under `q_net.`) into eddy-core weights.
pub fn import_dqn(path: &Path) -> Result<Box<DqnWeights>> {
    let device = Device::flex();
    let mut net = DqnNet::new(&device);
    let mut store = store(path)?.with_key_remapping(r"^q_net\.q_net\.([024])\.", "q_net.q_net.layer_$1.");
    let result = net.load_from(&mut store).with_context(|| format!("{}: not an SB3 DQN policy", path.display()))?;
    check(&result, DqnWeights::TENSORS.len(), path, "q_net_target.")?;
    let mut weights = Box::new(DqnWeights::zeroed());
    convert::dqn_to_core(&net, &mut weights)?;
    Ok(weights)
}
