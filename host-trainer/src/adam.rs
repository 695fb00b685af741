//! Global gradient-norm clipping and Adam fused into one host pass over the parameters
//! (issue 28 item 4), bit for bit burn's.
//!
//! burn's `ModuleOptimizer` with `AdamConfig` runs Adam as some 12 tensor operations per
//! parameter tensor (each with its own output allocation), after our clipping has scaled
//! every gradient tensor with one more; for the IQN's 14 parameter tensors (35,785 values)
//! that was 68 + 23 us per environment step of 745 (23 % of the gradient step), for the DQN's
//! 247 + 75 us of 994 (BENCHMARKS.md, "The trainer against the authors'"). Here one pass reads
//! each gradient once (the norm), a second scales and updates the moments and the parameter
//! in place, and the new values go back into the burn module as one fresh tensor per
//! parameter (same `ParamId`, `require_grad` and checkpointing as burn's own mapper gives).
//!
//! The arithmetic is burn 0.22.1's `AdaptiveMomentum::transform` and `Adam::step`
//! (burn-optim `optim/adam.rs`) operation by operation, in f32 as flex computes it (flex
//! turns each scalar into f64 and back to f32 and applies plain f32 operations, SIMD or not:
//! IEEE results do not depend on the lane):
//!
//! ```text
//! first step:  m = g * (1 - b1);           v = (g * g) * (1 - b2)
//! later steps: m = m * b1 + g * (1 - b1);  v = v * b2 + (g * g) * (1 - b2)
//! t += 1; s = sqrt(1 - b2^t); c = s / (1 - b1^t)            (f32, powi)
//! theta = theta - ((m * c) / (sqrt(v) + eps * s)) * (lr as f32)
//! ```
//!
//! and the clipping is `clip_global_norm`'s: the f64 sum of squares in the module's visit
//! order (each tensor's partial sum first), `norm = sqrt as f32`, `factor = max / (norm +
//! 1e-6)`, every gradient multiplied by `factor` (f32) when it is below 1. The tests
//! (`tests/adam.rs`) compare bits against burn over several steps.
//!
//! The state is written and read in burn's own optimizer record (burnpack: per parameter id
//! `{id}.momentum.moment_1`, `{id}.momentum.moment_2`, the scalars `{id}.momentum.time` and
//! `{id}.__rank`, the parameter's path as metadata), so checkpoints keep format version 1:
//! burn's `ModuleOptimizer::from_bytes` reads what this writes and this reads what burn wrote
//! (both directions tested), and a run resumed across the change continues where it stopped.

use anyhow::{Result, anyhow, bail};
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Tensor, TensorData};
use burn_pack::{Bytes, DType, Reader, Scalar, Writer};

/// One parameter tensor's place in the flat buffers.
#[derive(Clone, Debug)]
struct Slot {
    id: ParamId,
    /// The module path (`hidden_layer.weight`), burn's metadata in the record.
    path: String,
    shape: Vec<usize>,
    offset: usize,
    len: usize,
    /// Adam's step count for this parameter (0: no state yet, as burn before its first step).
    time: usize,
    /// Whether the current step has a gradient for it.
    has_grad: bool,
}

/// Adam (betas, epsilon as `AdamConfig`, no weight decay, no AMSGrad) with the global-norm
/// clipping, over flat host copies of the parameters, their gradients and both moments.
#[derive(Clone, Debug)]
pub struct HostAdam {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    slots: Vec<Slot>,
    /// The parameters' values (the master copy the burn module is rebuilt from).
    theta: Vec<f32>,
    moment_1: Vec<f32>,
    moment_2: Vec<f32>,
}

/// Collects the parameters' ids, paths, shapes and values in visit order.
struct Collect<'a> {
    path: Vec<String>,
    slots: &'a mut Vec<Slot>,
    theta: &'a mut Vec<f32>,
    failed: Option<String>,
}

impl ModuleVisitor for Collect<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let tensor = param.val();
        let shape = tensor.dims().to_vec();
        let data = tensor.into_data();
        let mut path = self.path.clone();
        // The parameter's own name is the last path element burn records ("weight"/"bias");
        // the visitor enters the parameter as a module too, so the path is already complete.
        if path.is_empty() {
            path.push(format!("{}", param.id));
        }
        match data.as_slice::<f32>() {
            Ok(values) => {
                let offset = self.theta.len();
                self.theta.extend_from_slice(values);
                self.slots.push(Slot {
                    id: param.id,
                    path: path.join("."),
                    shape,
                    offset,
                    len: values.len(),
                    time: 0,
                    has_grad: false,
                });
            }
            Err(e) => self.failed = Some(format!("parameter {}: {e:?}", path.join("."))),
        }
    }
}

/// Takes each parameter's gradient out of `grads` (so that reading its values copies
/// nothing) and sums their squares (f64, each tensor's partial sum first, in visit order:
/// `learner::global_grad_norm`'s order).
struct Gather<'a> {
    slots: &'a mut [Slot],
    taken: &'a mut Vec<Option<TensorData>>,
    grads: &'a mut GradientsParams,
    index: usize,
    sum_sq: f64,
    failed: Option<String>,
}

impl ModuleVisitor for Gather<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let index = self.index;
        self.index += 1;
        let Some(slot) = self.slots.get_mut(index) else {
            self.failed = Some(format!("the module has more parameters than the optimizer ({index})"));
            return;
        };
        if slot.id != param.id {
            self.failed = Some(format!("parameter {} is not the optimizer's {}", param.id, slot.path));
            return;
        }
        slot.has_grad = false;
        let Some(grad) = self.grads.remove::<D>(param.id) else {
            self.taken.push(None);
            return;
        };
        let data = grad.into_data();
        match data.as_slice::<f32>() {
            Ok(values) if values.len() == slot.len => {
                self.sum_sq += values.iter().map(|&g| f64::from(g) * f64::from(g)).sum::<f64>();
                slot.has_grad = true;
            }
            Ok(values) => {
                self.failed = Some(format!("gradient of {}: {} values, expected {}", slot.path, values.len(), slot.len))
            }
            Err(e) => self.failed = Some(format!("gradient of {}: {e:?}", slot.path)),
        }
        self.taken.push(Some(data));
    }
}

/// Puts the updated values back into the module (burn's `ModuleOptimizerMapper` and
/// `ParameterContext::restore`: same id, require_grad, checkpointing strategy).
struct WriteBack<'a> {
    slots: &'a [Slot],
    theta: &'a [f32],
    index: usize,
    /// Every parameter (a rebuild), not only those the step had a gradient for.
    all: bool,
}

/// Counts a module's parameters.
#[derive(Default)]
struct ParamCount(usize);

impl ModuleVisitor for ParamCount {
    fn visit_float<const D: usize>(&mut self, _param: &Param<Tensor<D>>) {
        self.0 += 1;
    }
}

impl ModuleMapper for WriteBack<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let index = self.index;
        self.index += 1;
        let Some(slot) = self.slots.get(index).filter(|s| s.id == param.id && (s.has_grad || self.all)) else {
            return param;
        };
        let (id, tensor, mapper) = param.consume();
        let values = self.theta[slot.offset..slot.offset + slot.len].to_vec();
        let mut updated = Tensor::<D>::from_data(TensorData::new(values, slot.shape.clone()), &tensor.device());
        if let Some(strategy) = tensor.gradient_checkpointing_strategy() {
            updated = updated.with_gradient_checkpointing_strategy(strategy);
        }
        if tensor.is_require_grad() {
            updated = updated.require_grad();
        }
        // (`is_distributed` asks an autodiff tensor only: a target network lives on the
        // plain device.)
        if tensor.is_autodiff() && tensor.is_distributed() {
            updated = updated.set_distributed(id);
        }
        Param::from_mapped_value(id, updated, mapper)
    }
}

/// The f64 sum of the squares of `g` in eight partial sums (element `i` into sum `i % 8`),
/// added pairwise at the end: one dependent chain of f64 additions was half of
/// [`HostAdam::step_flat`]'s time (`perf`, an IQN run on the host path).
pub fn sum_of_squares(g: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = g.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f64::from(v) * f64::from(v);
        }
    }
    for (a, &v) in acc.iter_mut().zip(rest) {
        *a += f64::from(v) * f64::from(v);
    }
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
}

fn moment_name(id: ParamId, which: usize) -> String {
    format!("{}.momentum.moment_{which}", id.val())
}

fn time_name(id: ParamId) -> String {
    format!("{}.momentum.time", id.val())
}

fn rank_name(id: ParamId) -> String {
    format!("{}.__rank", id.val())
}

fn f32_bytes(values: &[f32]) -> Bytes {
    let mut bytes = Vec::with_capacity(values.len() * 4);
    for v in values {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    Bytes::from_bytes_vec(bytes)
}

/// `model`'s parameter slots and values in visit order.
fn collect<M: Module>(model: &M) -> Result<(Vec<Slot>, Vec<f32>)> {
    let mut slots = Vec::new();
    let mut theta = Vec::new();
    let mut collect = Collect { path: Vec::new(), slots: &mut slots, theta: &mut theta, failed: None };
    model.visit(&mut collect);
    if let Some(e) = collect.failed {
        bail!("optimizer: {e}");
    }
    Ok((slots, theta))
}

impl HostAdam {
    /// An optimizer with no state yet for `model`'s parameters (burn's `AdamConfig` with
    /// these betas and epsilon, freshly `init`ed).
    pub fn new<M: Module>(model: &M, beta_1: f32, beta_2: f32, epsilon: f32) -> Result<Self> {
        let (slots, theta) = collect(model)?;
        let n = theta.len();
        Ok(HostAdam { beta_1, beta_2, epsilon, slots, theta, moment_1: vec![0.0; n], moment_2: vec![0.0; n] })
    }

    /// The number of parameter values.
    pub fn len(&self) -> usize {
        self.theta.len()
    }

    /// Whether there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.theta.is_empty()
    }

    /// The current values of the parameter `id` (after the last step), as the module holds
    /// them.
    pub fn values(&self, id: ParamId) -> Option<&[f32]> {
        self.slots.iter().find(|s| s.id == id).map(|s| &self.theta[s.offset..s.offset + s.len])
    }

    /// One step: clip `grads` to the global norm `max_norm` (PyTorch's `clip_grad_norm_`
    /// rule), then Adam with learning rate `lr`; returns the updated module and the norm
    /// before clipping. `model` must be the module this optimizer was made for (same
    /// parameters, same order), as it was after the previous step.
    pub fn step<M: Module>(
        &mut self,
        lr: f64,
        model: M,
        mut grads: GradientsParams,
        max_norm: f32,
    ) -> Result<(M, f32)> {
        let mut taken = Vec::with_capacity(self.slots.len());
        let mut gather = Gather {
            slots: &mut self.slots,
            taken: &mut taken,
            grads: &mut grads,
            index: 0,
            sum_sq: 0.0,
            failed: None,
        };
        model.visit(&mut gather);
        let (visited, failed, sum_sq) = (gather.index, gather.failed, gather.sum_sq);
        if let Some(e) = failed {
            bail!("optimizer: {e}");
        }
        if visited != self.slots.len() {
            bail!("optimizer: the module has {visited} parameters, the optimizer {}", self.slots.len());
        }
        let norm = self.descend(lr, sum_sq, max_norm, |slot, index| {
            taken[index].as_ref().and_then(|d| d.as_slice::<f32>().ok()).filter(|_| slot.has_grad)
        });
        let model = model.map(&mut WriteBack { slots: &self.slots, theta: &self.theta, index: 0, all: false });
        Ok((model, norm))
    }

    /// Clipping and Adam from the sum of squares of the gradients: `gradient(slot, index)`
    /// gives each slot's gradient (`None`: no step for it); returns the norm.
    fn descend<'g>(
        &mut self,
        lr: f64,
        sum_sq: f64,
        max_norm: f32,
        gradient: impl Fn(&Slot, usize) -> Option<&'g [f32]>,
    ) -> f32 {
        let norm = sum_sq.sqrt() as f32;
        let factor = max_norm / (norm + 1e-6);
        let lr = lr as f32;
        let (b1, b2, eps) = (self.beta_1, self.beta_2, self.epsilon);
        let (f1, f2) = (1.0 - b1, 1.0 - b2);
        let clip = factor < 1.0;
        for (index, slot) in self.slots.iter_mut().enumerate() {
            let Some(g) = gradient(slot, index) else {
                continue;
            };
            let range = slot.offset..slot.offset + slot.len;
            let m = &mut self.moment_1[range.clone()];
            let v = &mut self.moment_2[range.clone()];
            // burn scales the gradient tensor first (`mul_scalar(factor)`), then Adam reads it.
            let scaled = |g: f32| if clip { g * factor } else { g };
            if slot.time == 0 {
                for ((m, v), &g) in m.iter_mut().zip(v.iter_mut()).zip(g) {
                    let g = scaled(g);
                    *m = g * f1;
                    *v = (g * g) * f2;
                }
            } else {
                for ((m, v), &g) in m.iter_mut().zip(v.iter_mut()).zip(g) {
                    let g = scaled(g);
                    *m = *m * b1 + g * f1;
                    *v = *v * b2 + (g * g) * f2;
                }
            }
            slot.time += 1;
            let t = slot.time as i32;
            let s = (1.0 - b2.powi(t)).sqrt();
            let c = s / (1.0 - b1.powi(t));
            let e = eps * s;
            for ((p, &m), &v) in self.theta[range].iter_mut().zip(m.iter()).zip(v.iter()) {
                *p -= ((m * c) / (v.sqrt() + e)) * lr;
            }
        }
        norm
    }

    /// [`HostAdam::step`] for gradients already in the flat layout (every parameter has
    /// one; [`crate::hostnet`] computes them): the same clipping rule and the same Adam
    /// arithmetic; the f64 sum of squares runs in eight interleaved partial sums per slot
    /// ([`sum_of_squares`]) instead of one chain, so the norm may differ from
    /// [`HostAdam::step`]'s in its last bit (tests/host_gradient.rs). The values change here
    /// only; a burn module made for this optimizer is out of date until
    /// [`HostAdam::rebuild`]. Returns the norm before clipping.
    pub fn step_flat(&mut self, lr: f64, grads: &[f32], max_norm: f32) -> Result<f32> {
        if grads.len() != self.theta.len() {
            bail!("optimizer: {} gradient values for {} parameters", grads.len(), self.theta.len());
        }
        let mut sum_sq = 0.0f64;
        for slot in self.slots.iter_mut() {
            sum_sq += sum_of_squares(&grads[slot.offset..slot.offset + slot.len]);
            slot.has_grad = true;
        }
        Ok(self.descend(lr, sum_sq, max_norm, |slot, _| Some(&grads[slot.offset..slot.offset + slot.len])))
    }

    /// The parameters' values in the flat layout (slot order).
    pub fn theta(&self) -> &[f32] {
        &self.theta
    }

    /// The offset and shape of the parameter at module path `path` (`hidden_layer.weight`).
    pub fn slot(&self, path: &str) -> Option<(usize, &[usize])> {
        self.slots.iter().find(|s| s.path == path).map(|s| (s.offset, s.shape.as_slice()))
    }

    /// Each parameter's module path and place in the flat layout, in slot order.
    pub fn layout(&self) -> Vec<(String, std::ops::Range<usize>)> {
        self.slots.iter().map(|s| (s.path.clone(), s.offset..s.offset + s.len)).collect()
    }

    /// `model` (the module this optimizer was made for, or a copy of its structure with the
    /// same parameter ids, such as its target) holding `values` (the flat layout; the
    /// optimizer's own values when `None`), every parameter replaced.
    pub fn rebuild<M: Module>(&self, model: M, values: Option<&[f32]>) -> Result<M> {
        let theta = values.unwrap_or(&self.theta);
        if theta.len() != self.theta.len() {
            bail!("optimizer: {} values for {} parameters", theta.len(), self.theta.len());
        }
        let mut count = ParamCount::default();
        model.visit(&mut count);
        if count.0 != self.slots.len() {
            bail!("optimizer: the module has {} parameters, the optimizer {}", count.0, self.slots.len());
        }
        Ok(model.map(&mut WriteBack { slots: &self.slots, theta, index: 0, all: true }))
    }

    /// The values of `model`'s parameters in visit order (the flat layout of an optimizer
    /// made for it).
    pub fn values_of<M: Module>(model: &M) -> Result<Vec<f32>> {
        Ok(collect(model)?.1)
    }

    /// The state in burn's optimizer record format (see the module docs).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut tensors = Vec::new();
        let mut writer_scalars = Vec::new();
        let mut paths = Vec::new();
        for slot in self.slots.iter().filter(|s| s.time > 0) {
            let range = slot.offset..slot.offset + slot.len;
            for (which, values) in [(1, &self.moment_1[range.clone()]), (2, &self.moment_2[range.clone()])] {
                tensors.push(burn_pack::Tensor::new(
                    moment_name(slot.id, which),
                    DType::F32,
                    slot.shape.clone(),
                    Some(slot.id.val()),
                    f32_bytes(values),
                ));
            }
            writer_scalars.push((rank_name(slot.id), Scalar::from(slot.shape.len())));
            writer_scalars.push((time_name(slot.id), Scalar::from(slot.time)));
            paths.push((slot.id.val().to_string(), slot.path.clone()));
        }
        let mut writer = Writer::new(tensors);
        for (key, value) in &writer_scalars {
            writer = writer.with_scalar(key, *value);
        }
        for (key, value) in &paths {
            writer = writer.with_metadata(key, value);
        }
        Ok(writer.into_bytes().map_err(|e| anyhow!("optimizer state: {e:?}"))?.to_vec())
    }

    /// Loads a state written by [`HostAdam::to_bytes`] or by burn's `ModuleOptimizer` (Adam)
    /// for the same module. A parameter without state starts afresh (as burn's would); state
    /// for a parameter the module does not have, a shape mismatch or AMSGrad's extra moment
    /// is an error.
    pub fn load_bytes(&mut self, bytes: &[u8]) -> Result<()> {
        let reader =
            Reader::from_bytes(Bytes::from_bytes_vec(bytes.to_vec())).map_err(|e| anyhow!("optimizer state: {e:?}"))?;
        let scalars = reader.scalars().clone();
        let mut tensors = std::collections::BTreeMap::new();
        for tensor in reader.into_tensors().map_err(|e| anyhow!("optimizer state: {e:?}"))? {
            let (name, dtype, shape, _, bytes) = tensor.into_parts().map_err(|e| anyhow!("optimizer state: {e:?}"))?;
            tensors.insert(name, (dtype, shape.to_vec(), bytes));
        }
        for slot in self.slots.iter_mut() {
            slot.time = 0;
            let Some(time) = scalars.get(&time_name(slot.id)) else { continue };
            let time = usize::try_from(*time).map_err(|_| anyhow!("optimizer state: {}: bad step count", slot.path))?;
            for which in [1, 2] {
                let name = moment_name(slot.id, which);
                let (dtype, shape, bytes) =
                    tensors.remove(&name).ok_or_else(|| anyhow!("optimizer state: {name} ({}) missing", slot.path))?;
                if dtype != DType::F32 || shape != slot.shape {
                    bail!(
                        "optimizer state: {name} ({}) is {dtype:?} {shape:?}, expected F32 {:?}",
                        slot.path,
                        slot.shape
                    );
                }
                let dst = if which == 1 { &mut self.moment_1 } else { &mut self.moment_2 };
                for (d, chunk) in dst[slot.offset..slot.offset + slot.len].iter_mut().zip(bytes.chunks_exact(4)) {
                    *d = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
                }
            }
            slot.time = time;
        }
        if let Some(name) = tensors.keys().next() {
            bail!(
                "optimizer state: {name} belongs to no parameter of this network (or is AMSGrad's, which this Adam does not use)"
            );
        }
        Ok(())
    }
}
