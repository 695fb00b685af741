//! A fully connected layer `y = W x + b` with compile-time sizes.

/// A dense layer with `IN` inputs and `OUT` outputs.
///
/// The weight is kept transposed (`weight_t[i][o]` = PyTorch's `weight[o][i]`) so that the
/// forward pass is a sequence of `acc += x[i] * row_i` updates: they vectorise across
/// outputs without reordering any sum, so every target (x86 without FMA, the Cortex-M4)
/// computes the same bits.
///
/// Summation order, chosen by measurement against the authors' PyTorch outputs
/// (`core/tests/golden.rs`): each output accumulates `x[i] * w[o][i]` in input order from
/// zero and adds the bias last, as a GEMM kernel does (`C = A B`, then `+ bias`). The other
/// orders tried (bias first, 8 and 16 partial sums, f64 accumulation) were further from
/// torch's IQN outputs (figures in ARCHITECTURE.md, Numerics).
#[derive(Clone, Debug, PartialEq)]
pub struct Dense<const IN: usize, const OUT: usize> {
    /// Transposed weight, `[IN][OUT]`.
    pub weight_t: [[f32; OUT]; IN],
    /// Bias, `[OUT]`.
    pub bias: [f32; OUT],
}

impl<const IN: usize, const OUT: usize> Dense<IN, OUT> {
    /// A layer with every weight and bias zero.
    pub const fn zeroed() -> Self {
        Dense { weight_t: [[0.0; OUT]; IN], bias: [0.0; OUT] }
    }

    /// Number of parameters (weights and biases).
    pub const PARAMS: usize = IN * OUT + OUT;

    /// `out = W x + b` in f32 (summation order in the type's docs).
    #[inline]
    pub fn forward(&self, x: &[f32; IN], out: &mut [f32; OUT]) {
        *out = [0.0; OUT];
        for (&xi, row) in x.iter().zip(self.weight_t.iter()) {
            for (y, &w) in out.iter_mut().zip(row.iter()) {
                *y += xi * w;
            }
        }
        for (y, &b) in out.iter_mut().zip(self.bias.iter()) {
            *y += b;
        }
    }

    /// `out[b] = W x[b] + bias` for `B` inputs at once, bit-identical to `B` calls of
    /// [`Dense::forward`] (same summation order per output). Outputs go in tiles of
    /// [`TILE`]: a `B x TILE` block of accumulators stays in registers while the inputs
    /// stream past, so each weight is loaded once per block instead of once per input.
    #[inline]
    pub fn forward_block<const B: usize>(&self, x: &[[f32; IN]; B], out: &mut [[f32; OUT]; B]) {
        let tiles = OUT / TILE;
        // Inputs transposed, so that the B values of one input sit together.
        let mut xt = [[0.0f32; B]; IN];
        for (b, xb) in x.iter().enumerate() {
            for (dst, &v) in xt.iter_mut().zip(xb.iter()) {
                if let Some(d) = dst.get_mut(b) {
                    *d = v;
                }
            }
        }
        for tile in 0..tiles {
            let mut acc = [[0.0f32; TILE]; B];
            for (row, xi) in self.weight_t.iter().zip(xt.iter()) {
                let (row_tiles, _) = row.as_chunks::<TILE>();
                let Some(w) = row_tiles.get(tile) else { continue };
                for (a, &xib) in acc.iter_mut().zip(xi.iter()) {
                    for (ak, &wk) in a.iter_mut().zip(w.iter()) {
                        *ak += xib * wk;
                    }
                }
            }
            for (y, a) in out.iter_mut().zip(acc.iter()) {
                let (y_tiles, _) = y.as_chunks_mut::<TILE>();
                if let Some(yt) = y_tiles.get_mut(tile) {
                    *yt = *a;
                }
            }
        }
        // Outputs past the last full tile (only the 9 outputs of the last layers).
        let done = tiles * TILE;
        for (y, xb) in out.iter_mut().zip(x.iter()) {
            for o in done..OUT {
                let mut acc = 0.0f32;
                for (&xi, row) in xb.iter().zip(self.weight_t.iter()) {
                    acc += xi * row.get(o).copied().unwrap_or(0.0);
                }
                if let Some(yo) = y.get_mut(o) {
                    *yo = acc;
                }
            }
        }
        for y in out.iter_mut() {
            for (yo, &b) in y.iter_mut().zip(self.bias.iter()) {
                *yo += b;
            }
        }
    }

    /// `out = W x + b` with compensated (Kahan) f32 summation in input order, bias added
    /// last. Used by the DQN: it matches the authors' batch-1 PyTorch outputs about as
    /// closely as f64 accumulation (max |dQ| 1.37e-4 against 1.26e-4; plain f32 gives
    /// 4.3e-4) with f32 operations only, which the Cortex-M4's FPU has (f64 is software
    /// there: 5.4 M instructions per DQN decision instead of about 0.2 M).
    #[inline]
    pub fn forward_compensated(&self, x: &[f32; IN], out: &mut [f32; OUT]) {
        let mut sum = [0.0f32; OUT];
        let mut carry = [0.0f32; OUT];
        for (&xi, row) in x.iter().zip(self.weight_t.iter()) {
            for ((s, c), &w) in sum.iter_mut().zip(carry.iter_mut()).zip(row.iter()) {
                let y = xi * w - *c;
                let t = *s + y;
                *c = (t - *s) - y;
                *s = t;
            }
        }
        for ((y, s), &b) in out.iter_mut().zip(sum.iter()).zip(self.bias.iter()) {
            *y = *s + b;
        }
    }

    /// `out = ReLU(W x + b)`.
    #[inline]
    pub fn forward_relu(&self, x: &[f32; IN], out: &mut [f32; OUT]) {
        self.forward(x, out);
        relu_in_place(out);
    }

    /// The weight element PyTorch calls `weight[o][i]`, 0.0 outside the shape.
    pub fn weight_at(&self, o: usize, i: usize) -> f32 {
        self.weight_t.get(i).and_then(|row| row.get(o)).copied().unwrap_or(0.0)
    }

    /// Sets every parameter from a generator, in PyTorch order (weight `[OUT][IN]`
    /// row-major, then bias).
    pub fn fill_with(&mut self, mut next: impl FnMut() -> f32) {
        for o in 0..OUT {
            for row in self.weight_t.iter_mut() {
                if let Some(w) = row.get_mut(o) {
                    *w = next();
                }
            }
        }
        for b in self.bias.iter_mut() {
            *b = next();
        }
    }
}

/// Outputs per register tile of [`Dense::forward_block`]. The tile only changes the loop
/// order, never a sum's order, so every value is the same bits for any tile.
/// x86-64 (16 vector registers of 4): 4 inputs x 8 outputs = 8 accumulator registers.
#[cfg(not(target_arch = "arm"))]
pub const TILE: usize = 8;
/// Cortex-M4 (32 single-precision registers): 4 inputs x 4 outputs = 16 accumulators,
/// measured about half the instructions of 4 x 8 there (spills).
#[cfg(target_arch = "arm")]
pub const TILE: usize = 4;

/// ReLU as a compare and select (on the Cortex-M4 `f32::max` is a library call).
/// NaN maps to 0.
#[inline]
pub fn relu_in_place(values: &mut [f32]) {
    for v in values.iter_mut() {
        // `v > 0` is false for NaN, so NaN becomes 0 as well.
        *v = if *v > 0.0 { *v } else { 0.0 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_matches_pytorch_convention() {
        // weight [[1, 2, 3], [4, 5, 6]] in PyTorch layout, bias [0.5, -0.5]
        let mut layer = Dense::<3, 2>::zeroed();
        let mut values = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0, 0.5, -0.5].into_iter();
        layer.fill_with(|| values.next().unwrap());
        assert_eq!(layer.weight_at(1, 0), 4.0);
        let mut out = [0.0; 2];
        layer.forward(&[1.0, -1.0, 2.0], &mut out);
        assert_eq!(out, [1.0 - 2.0 + 6.0 + 0.5, 4.0 - 5.0 + 12.0 - 0.5]);
        let mut compensated = [0.0; 2];
        layer.forward_compensated(&[1.0, -1.0, 2.0], &mut compensated);
        assert_eq!(out, compensated);
        layer.forward_relu(&[-1.0, 0.0, 0.0], &mut out);
        assert_eq!(out, [0.0, 0.0]);
    }

    #[test]
    fn block_forward_is_bit_identical() {
        let mut layer = Dense::<13, 19>::zeroed();
        let mut k = 0u32;
        layer.fill_with(|| {
            k += 1;
            ((k * 2_654_435_761) % 1000) as f32 / 997.0 - 0.5
        });
        let x: [[f32; 13]; 3] = core::array::from_fn(|b| core::array::from_fn(|i| (b * 13 + i) as f32 * 0.37 - 3.0));
        let mut block = [[0.0f32; 19]; 3];
        layer.forward_block(&x, &mut block);
        for (xb, yb) in x.iter().zip(block.iter()) {
            let mut single = [0.0f32; 19];
            layer.forward(xb, &mut single);
            assert_eq!(single.map(f32::to_bits), yb.map(f32::to_bits));
        }
    }

    #[test]
    fn compensated_sum_keeps_what_plain_f32_loses() {
        // 1 + 1e-8 * 8 in f32: each small term alone vanishes against 1, their sum does not.
        let mut layer = Dense::<9, 1>::zeroed();
        layer.weight_t = [[1.0]; 9];
        let x = [1.0, 1e-8, 1e-8, 1e-8, 1e-8, 1e-8, 1e-8, 1e-8, 1e-8];
        let (mut plain, mut compensated) = ([0.0], [0.0]);
        layer.forward(&x, &mut plain);
        layer.forward_compensated(&x, &mut compensated);
        assert_eq!(plain, [1.0]);
        assert_eq!(compensated, [1.0 + 8e-8]);
    }

    #[test]
    fn bias_is_added_after_the_products() {
        // (1e8 + 1) - 1e8 in f32: adding the bias first would lose the 1.
        let mut layer = Dense::<2, 1>::zeroed();
        layer.weight_t = [[1.0], [-1.0]];
        layer.bias = [1.0];
        let mut out = [0.0];
        layer.forward(&[1e8, 1e8], &mut out);
        assert_eq!(out, [1.0]);
    }
}
