//! The networks' forward and backward passes on the host (issue 28 item 4), outside burn's
//! autodiff graph: what [`crate::learner::GradientPath::Host`] trains with.
//!
//! burn's graph costs more in per-operation overhead (a node, an output allocation and an
//! aligned copy per operation) than the arithmetic of these small networks; here each layer
//! is one matrix product through matrixmultiply (ndarray's safe `general_mat_mul`, one
//! thread) plus one host pass for the bias and the ReLU, into buffers kept between steps.
//!
//! The parameters are read from, and the gradients written to, [`HostAdam`]'s flat layout
//! (the module's visit order, each `Linear` as its `[d_in, d_out]` weight then its bias), so
//! clipping and Adam run on them as they are ([`HostAdam::step_flat`]). The layers are found
//! by their module paths in the optimizer's slots ([`NetSpec`]), shapes checked.
//!
//! The passes, with the features `F [B, feat]` (the encoders' outputs concatenated; ReLU
//! after each encoder for the multi-vessel networks only):
//!
//! - IQN: `E = ReLU(C Wc + bc) [B*N, feat]` of the cosine features `C`, `H0 = E (.) F`
//!   (row `b*N + j` times `F[b]`), then the chain (`ReLU(H0 W1 + b1)`, `ReLU(. W2 + b2)`,
//!   `. W3 + b3`); backward the usual chain down to `dH0`, then
//!   `dF[b] = sum_j dH0[b*N+j] (.) E[b*N+j]`, `dE_pre = dH0 (.) F[b] (.) 1[E > 0]`,
//!   `dWc = C^T dE_pre`, and through the encoders (`dW_e = X_e^T dF[:, e]`).
//! - DQN: the chain from `F` (the single vessel's six layers, the multi-vessel's three).
//!
//! The results differ from burn's in the last bits (other summation orders inside the
//! products; tests/host_gradient.rs measures by how much).

use anyhow::{Context, Result, anyhow, bail};
use ndarray::linalg::general_mat_mul;
use ndarray::{ArrayView2, ArrayViewMut2, ShapeBuilder};

use crate::adam::HostAdam;

/// One `Linear` layer of a network: its module path (`hidden_layer`,
/// `q_net.q_net.layer_0`) and widths.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerSpec {
    /// The module path (the parameters are `{path}.weight` and `{path}.bias`).
    pub path: &'static str,
    /// Input width.
    pub d_in: usize,
    /// Output width.
    pub d_out: usize,
}

/// The layers of a network and how they connect.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NetSpec {
    /// Observation width.
    pub obs: usize,
    /// The encoders: the first observation column each reads (`d_in` columns) and the layer;
    /// their outputs are concatenated in this order.
    pub encoders: Vec<(usize, LayerSpec)>,
    /// ReLU after the encoders (the multi-vessel networks) or none (the single vessel's).
    pub encoder_relu: bool,
    /// The IQN's cosine embedding (`d_in` cosines -> the feature width, ReLU), multiplied
    /// into the features; `None` for a DQN.
    pub embedding: Option<LayerSpec>,
    /// The layers after the features (or their product with the embedding), each with
    /// whether a ReLU follows.
    pub chain: Vec<(LayerSpec, bool)>,
}

/// A layer resolved to offsets in the flat parameters.
#[derive(Clone, Copy, Debug)]
struct Layer {
    w: usize,
    b: usize,
    d_in: usize,
    d_out: usize,
}

impl Layer {
    fn weight<'a>(&self, theta: &'a [f32]) -> &'a [f32] {
        &theta[self.w..self.w + self.d_in * self.d_out]
    }

    fn bias<'a>(&self, theta: &'a [f32]) -> &'a [f32] {
        &theta[self.b..self.b + self.d_out]
    }

    /// The weight's and the bias's places in a flat buffer (disjoint: [`HostNet::new`] takes
    /// them from distinct optimizer slots).
    fn split_mut<'a>(&self, flat: &'a mut [f32]) -> (&'a mut [f32], &'a mut [f32]) {
        let (wn, bn) = (self.d_in * self.d_out, self.d_out);
        if self.w < self.b {
            let (low, high) = flat.split_at_mut(self.b);
            (&mut low[self.w..self.w + wn], &mut high[..bn])
        } else {
            let (low, high) = flat.split_at_mut(self.w);
            (&mut high[..wn], &mut low[self.b..self.b + bn])
        }
    }
}

/// A network's passes over flat parameters ([`HostAdam`]'s layout).
#[derive(Clone, Debug)]
pub struct HostNet {
    obs: usize,
    feat: usize,
    params: usize,
    /// (first observation column, first feature column, layer).
    encoders: Vec<(usize, usize, Layer)>,
    encoder_relu: bool,
    embedding: Option<Layer>,
    chain: Vec<(Layer, bool)>,
}

/// The activations of the last forward pass and the backward pass's scratch, kept between
/// steps (resized, never shrunk).
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    batch: usize,
    n_tau: usize,
    /// `F [B, feat]`, after the encoders' activation.
    features: Vec<f32>,
    /// `E [B*N, feat]`, after the ReLU (IQN).
    embedded: Vec<f32>,
    /// `H0 = E (.) F` (IQN).
    product: Vec<f32>,
    /// Each chain layer's output, after its activation.
    outputs: Vec<Vec<f32>>,
    grad_a: Vec<f32>,
    grad_b: Vec<f32>,
    grad_features: Vec<f32>,
}

/// A `[rows, cols]` view of `data` with rows `stride` apart.
fn view(data: &[f32], rows: usize, cols: usize, stride: usize) -> Result<ArrayView2<'_, f32>> {
    ArrayView2::from_shape((rows, cols).strides((stride, 1)), data)
        .map_err(|e| anyhow!("host network: a [{rows}, {cols}] view (stride {stride}) of {} values: {e}", data.len()))
}

/// [`view`], mutable.
fn view_mut(data: &mut [f32], rows: usize, cols: usize, stride: usize) -> Result<ArrayViewMut2<'_, f32>> {
    let len = data.len();
    ArrayViewMut2::from_shape((rows, cols).strides((stride, 1)), data)
        .map_err(|e| anyhow!("host network: a [{rows}, {cols}] view (stride {stride}) of {len} values: {e}"))
}

/// `c = a b` (`c` is overwritten, never read).
fn product(a: &ArrayView2<'_, f32>, b: &ArrayView2<'_, f32>, c: &mut ArrayViewMut2<'_, f32>) {
    general_mat_mul(1.0, a, b, 0.0, c);
}

/// Adds `bias` to every `stride`-apart row of `out` (its first `bias.len()` columns) and
/// applies the ReLU if `relu`.
fn bias_activation(out: &mut [f32], stride: usize, bias: &[f32], relu: bool) {
    for row in out.chunks_mut(stride) {
        for (v, &b) in row.iter_mut().zip(bias) {
            let x = *v + b;
            *v = if relu { x.max(0.0) } else { x };
        }
    }
}

/// The column sums of the first `dst.len()` columns of `stride`-apart rows of `d` (a bias's
/// gradient), rows in order.
fn column_sums(d: &[f32], stride: usize, dst: &mut [f32]) {
    dst.fill(0.0);
    for row in d.chunks(stride) {
        for (s, &g) in dst.iter_mut().zip(row) {
            *s += g;
        }
    }
}

/// Zeroes the gradient where the ReLU's output is not positive (a select, not a branch: the
/// branch compiled to a conditional store per lane, 7 % of an IQN run in `perf`).
fn relu_mask(d: &mut [f32], out: &[f32]) {
    for (g, &y) in d.iter_mut().zip(out) {
        *g = if y > 0.0 { *g } else { 0.0 };
    }
}

fn resize(v: &mut Vec<f32>, len: usize) {
    if v.len() != len {
        v.resize(len, 0.0);
    }
}

impl HostNet {
    /// Resolves `spec`'s layers in `optim`'s slots (paths and shapes checked; every
    /// parameter must belong to one of the layers).
    pub fn new(spec: &NetSpec, optim: &HostAdam) -> Result<Self> {
        let resolve = |l: &LayerSpec| -> Result<Layer> {
            let (w, w_shape) = optim
                .slot(&format!("{}.weight", l.path))
                .ok_or_else(|| anyhow!("host network: no parameter {}.weight", l.path))?;
            let (b, b_shape) = optim
                .slot(&format!("{}.bias", l.path))
                .ok_or_else(|| anyhow!("host network: no parameter {}.bias", l.path))?;
            if w_shape != [l.d_in, l.d_out] || b_shape != [l.d_out] {
                bail!(
                    "host network: {} is {w_shape:?} + {b_shape:?}, expected [{}, {}] + [{}]",
                    l.path,
                    l.d_in,
                    l.d_out,
                    l.d_out
                );
            }
            Ok(Layer { w, b, d_in: l.d_in, d_out: l.d_out })
        };
        let mut encoders = Vec::with_capacity(spec.encoders.len());
        let mut feat = 0;
        let mut count = 0;
        for (start, l) in &spec.encoders {
            if start + l.d_in > spec.obs {
                bail!("host network: encoder {} reads columns {start}..{} of {}", l.path, start + l.d_in, spec.obs);
            }
            encoders.push((*start, feat, resolve(l)?));
            feat += l.d_out;
            count += l.d_in * l.d_out + l.d_out;
        }
        let embedding = spec.embedding.as_ref().map(resolve).transpose()?;
        if let Some(e) = &embedding {
            if e.d_out != feat {
                bail!("host network: the embedding's width {} is not the features' {feat}", e.d_out);
            }
            count += e.d_in * e.d_out + e.d_out;
        }
        let mut chain = Vec::with_capacity(spec.chain.len());
        let mut width = feat;
        for (l, relu) in &spec.chain {
            if l.d_in != width {
                bail!("host network: {} takes {} values, its input has {width}", l.path, l.d_in);
            }
            chain.push((resolve(l)?, *relu));
            width = l.d_out;
            count += l.d_in * l.d_out + l.d_out;
        }
        if chain.is_empty() {
            bail!("host network: no layer after the features");
        }
        if count != optim.len() {
            bail!("host network: the layers hold {count} parameters, the optimizer {}", optim.len());
        }
        Ok(HostNet { obs: spec.obs, feat, params: count, encoders, encoder_relu: spec.encoder_relu, embedding, chain })
    }

    /// The number of parameters (the flat buffers' length).
    pub fn params(&self) -> usize {
        self.params
    }

    /// The output width.
    pub fn outputs(&self) -> usize {
        self.chain.last().map_or(0, |(l, _)| l.d_out)
    }

    fn check(&self, theta: &[f32], obs: &[f32]) -> Result<usize> {
        if theta.len() != self.params {
            bail!("host network: {} parameters, expected {}", theta.len(), self.params);
        }
        if obs.is_empty() || !obs.len().is_multiple_of(self.obs) {
            bail!("host network: {} observation values are not whole rows of {}", obs.len(), self.obs);
        }
        Ok(obs.len() / self.obs)
    }

    /// The forward pass of `obs` (`[B, obs]` row-major) with parameters `theta`: Q values
    /// `[B, outputs]` (DQN, `cosines` `None`) or quantile values `[B*N, outputs]` (IQN:
    /// `cosines` the `[B*N, d_in]` cosine features, row `b*N + j`, and N). Keeps in `ws`
    /// what [`HostNet::backward`] needs.
    pub fn forward<'w>(
        &self,
        theta: &[f32],
        obs: &[f32],
        cosines: Option<(&[f32], usize)>,
        ws: &'w mut Workspace,
    ) -> Result<&'w [f32]> {
        let batch = self.check(theta, obs)?;
        let feat = self.feat;
        ws.batch = batch;
        resize(&mut ws.features, batch * feat);
        for &(start, column, layer) in &self.encoders {
            let x = view(&obs[start..], batch, layer.d_in, self.obs)?;
            let w = view(layer.weight(theta), layer.d_in, layer.d_out, layer.d_out)?;
            let mut out = view_mut(&mut ws.features[column..], batch, layer.d_out, feat)?;
            product(&x, &w, &mut out);
            bias_activation(&mut ws.features[column..], feat, layer.bias(theta), self.encoder_relu);
        }
        let rows = match (&self.embedding, cosines) {
            (Some(e), Some((cos, n))) => {
                let rows = batch * n;
                if n == 0 || cos.len() != rows * e.d_in {
                    bail!("host network: {} cosine values for {batch} x {n} fractions of {}", cos.len(), e.d_in);
                }
                ws.n_tau = n;
                resize(&mut ws.embedded, rows * feat);
                resize(&mut ws.product, rows * feat);
                let c = view(cos, rows, e.d_in, e.d_in)?;
                let w = view(e.weight(theta), e.d_in, feat, feat)?;
                product(&c, &w, &mut view_mut(&mut ws.embedded, rows, feat, feat)?);
                bias_activation(&mut ws.embedded, feat, e.bias(theta), true);
                for ((h, e), f) in ws
                    .product
                    .chunks_exact_mut(n * feat)
                    .zip(ws.embedded.chunks_exact(n * feat))
                    .zip(ws.features.chunks_exact(feat))
                {
                    for (h, e) in h.chunks_exact_mut(feat).zip(e.chunks_exact(feat)) {
                        for ((h, &e), &f) in h.iter_mut().zip(e).zip(f) {
                            *h = e * f;
                        }
                    }
                }
                rows
            }
            (None, None) => {
                ws.n_tau = 0;
                batch
            }
            (Some(_), None) => bail!("host network: an IQN needs cosine features"),
            (None, Some(_)) => bail!("host network: a DQN takes no cosine features"),
        };
        ws.outputs.resize_with(self.chain.len(), Vec::new);
        for (i, &(layer, relu)) in self.chain.iter().enumerate() {
            let (before, rest) = ws.outputs.split_at_mut(i);
            let input: &[f32] = match before.last() {
                Some(previous) => previous,
                None if self.embedding.is_some() => &ws.product,
                None => &ws.features,
            };
            let out = &mut rest[0];
            resize(out, rows * layer.d_out);
            let x = view(input, rows, layer.d_in, layer.d_in)?;
            let w = view(layer.weight(theta), layer.d_in, layer.d_out, layer.d_out)?;
            product(&x, &w, &mut view_mut(out, rows, layer.d_out, layer.d_out)?);
            bias_activation(out, layer.d_out, layer.bias(theta), relu);
        }
        ws.outputs.last().map(Vec::as_slice).context("host network: no output")
    }

    /// The gradients of every parameter, into `grad` (the flat layout, every value written),
    /// from `d_out`, the loss's gradient with respect to the outputs of the last
    /// [`HostNet::forward`] in `ws`, whose `obs` and `cosines` must be passed again.
    pub fn backward(
        &self,
        theta: &[f32],
        obs: &[f32],
        cosines: Option<&[f32]>,
        ws: &mut Workspace,
        d_out: &[f32],
        grad: &mut [f32],
    ) -> Result<()> {
        let batch = self.check(theta, obs)?;
        if grad.len() != self.params {
            bail!("host network: {} gradient values, expected {}", grad.len(), self.params);
        }
        if batch != ws.batch || ws.outputs.len() != self.chain.len() {
            bail!("host network: backward of another batch than the last forward");
        }
        let feat = self.feat;
        let rows = if self.embedding.is_some() { batch * ws.n_tau } else { batch };
        if d_out.len() != rows * self.outputs() {
            bail!("host network: {} output gradients, expected {rows} x {}", d_out.len(), self.outputs());
        }
        let Workspace { features, embedded, product: h0, outputs, grad_a, grad_b, grad_features, .. } = ws;
        grad_a.clear();
        grad_a.extend_from_slice(d_out);
        for (i, &(layer, relu)) in self.chain.iter().enumerate().rev() {
            if relu {
                relu_mask(grad_a, &outputs[i]);
            }
            let input: &[f32] = match i.checked_sub(1) {
                Some(p) => &outputs[p],
                None if self.embedding.is_some() => h0,
                None => features,
            };
            let (d_in, d_out) = (layer.d_in, layer.d_out);
            let d = view(grad_a, rows, d_out, d_out)?;
            let x = view(input, rows, d_in, d_in)?;
            let (weights, bias) = layer.split_mut(grad);
            product(&x.t(), &d, &mut view_mut(weights, d_in, d_out, d_out)?);
            column_sums(grad_a, d_out, bias);
            // The input's gradient (the first layer's too: it flows into the features).
            resize(grad_b, rows * d_in);
            let w = view(layer.weight(theta), d_in, d_out, d_out)?;
            product(&d, &w.t(), &mut view_mut(grad_b, rows, d_in, d_in)?);
            std::mem::swap(grad_a, grad_b);
        }
        // grad_a: the gradient of the chain's input.
        resize(grad_features, batch * feat);
        match (&self.embedding, cosines) {
            (Some(e), Some(cos)) => {
                let n = ws.n_tau;
                if cos.len() != rows * e.d_in {
                    bail!("host network: {} cosine values, expected {rows} x {}", cos.len(), e.d_in);
                }
                for (((dh, emb), f), df) in grad_a
                    .chunks_exact_mut(n * feat)
                    .zip(embedded.chunks_exact(n * feat))
                    .zip(features.chunks_exact(feat))
                    .zip(grad_features.chunks_exact_mut(feat))
                {
                    df.fill(0.0);
                    for (dh, emb) in dh.chunks_exact_mut(feat).zip(emb.chunks_exact(feat)) {
                        for (((dh, &emb), &f), df) in dh.iter_mut().zip(emb).zip(f).zip(df.iter_mut()) {
                            *df += *dh * emb;
                            // dE_pre in place of dH0.
                            *dh = if emb > 0.0 { *dh * f } else { 0.0 };
                        }
                    }
                }
                let c = view(cos, rows, e.d_in, e.d_in)?;
                let d = view(grad_a, rows, feat, feat)?;
                let (weights, bias) = e.split_mut(grad);
                product(&c.t(), &d, &mut view_mut(weights, e.d_in, feat, feat)?);
                column_sums(grad_a, feat, bias);
            }
            (None, None) => grad_features.copy_from_slice(&grad_a[..batch * feat]),
            _ => bail!("host network: cosine features for an IQN, none for a DQN"),
        }
        if self.encoder_relu {
            relu_mask(grad_features, features);
        }
        for &(start, column, layer) in &self.encoders {
            let (d_in, d_out) = (layer.d_in, layer.d_out);
            let x = view(&obs[start..], batch, d_in, self.obs)?;
            let d = view(&grad_features[column..], batch, d_out, feat)?;
            let (weights, bias) = layer.split_mut(grad);
            product(&x.t(), &d, &mut view_mut(weights, d_in, d_out, d_out)?);
            bias.fill(0.0);
            for row in grad_features.chunks_exact(feat) {
                for (s, &g) in bias.iter_mut().zip(&row[column..column + d_out]) {
                    *s += g;
                }
            }
        }
        Ok(())
    }
}
