//! A two-hidden-layer MLP `in → H → H → out` evaluated in place from `f32` weights.
//!
//! Weight matrices `W` (`out × in`) are stored input-major: element `(i, j)`
//! at `j * out + i`, so each input's column is contiguous and a layer is a
//! sequence of `axpy`s that compilers vectorize (a row-major dot product is a
//! reduction, which they may not reorder).

use crate::{Activation, Real};

/// Borrowed weights of one MLP; all slices point into the blob.
#[derive(Clone, Copy, Debug)]
pub struct MlpView<'a> {
    /// Input width.
    pub inputs: usize,
    /// Hidden width (both hidden layers).
    pub hidden: usize,
    /// Output width.
    pub outputs: usize,
    /// Hidden activation.
    pub activation: Activation,
    /// First layer, `hidden × inputs`, input-major.
    pub w1: &'a [f32],
    /// First bias, `hidden`.
    pub b1: &'a [f32],
    /// Second layer, `hidden × hidden`, input-major.
    pub w2: &'a [f32],
    /// Second bias.
    pub b2: &'a [f32],
    /// Output layer, `outputs × hidden`, input-major.
    pub w3: &'a [f32],
    /// Output bias.
    pub b3: &'a [f32],
}

/// Number of `f32` parameters of an MLP with these widths.
pub const fn mlp_param_count(inputs: usize, hidden: usize, outputs: usize) -> usize {
    hidden * inputs + hidden + hidden * hidden + hidden + outputs * hidden + outputs
}

impl<'a> MlpView<'a> {
    /// Splits `params` (exactly [`mlp_param_count`] long, in the order
    /// w1, b1, w2, b2, w3, b3) into a view. Returns `None` on a length mismatch.
    pub fn from_slice(
        params: &'a [f32],
        inputs: usize,
        hidden: usize,
        outputs: usize,
        activation: Activation,
    ) -> Option<Self> {
        if params.len() != mlp_param_count(inputs, hidden, outputs) {
            return None;
        }
        let (w1, r) = params.split_at(hidden * inputs);
        let (b1, r) = r.split_at(hidden);
        let (w2, r) = r.split_at(hidden * hidden);
        let (b2, r) = r.split_at(hidden);
        let (w3, b3) = r.split_at(outputs * hidden);
        Some(Self {
            inputs,
            hidden,
            outputs,
            activation,
            w1,
            b1,
            w2,
            b2,
            w3,
            b3,
        })
    }

    /// `out = MLP(x)`. `x.len()` must be `inputs`, `out.len()` `outputs`, and
    /// `hidden <= HMAX` (checked when the blob is loaded); the work is fixed
    /// by the widths alone. Stack: `2 · HMAX` scalars.
    #[inline]
    pub fn eval<T: Real, const HMAX: usize>(&self, x: &[T], out: &mut [T]) {
        let mut h1 = [T::zero(); HMAX];
        let mut h2 = [T::zero(); HMAX];
        let h = self.hidden;
        affine(self.w1, self.b1, x, &mut h1[..h]);
        for v in h1[..h].iter_mut() {
            *v = self.activation.apply(*v);
        }
        affine(self.w2, self.b2, &h1[..h], &mut h2[..h]);
        for v in h2[..h].iter_mut() {
            *v = self.activation.apply(*v);
        }
        affine(self.w3, self.b3, &h2[..h], out);
    }

    /// Value and directional derivative: `(MLP(x), J_MLP(x)·dx)`, for `tanh`
    /// networks (the flow's conditioners). Stack: `4 · HMAX` scalars.
    #[inline]
    pub fn eval_jvp<T: Real, const HMAX: usize>(
        &self,
        x: &[T],
        dx: &[T],
        out: &mut [T],
        dout: &mut [T],
    ) {
        let mut h1 = [T::zero(); HMAX];
        let mut h2 = [T::zero(); HMAX];
        let mut d1 = [T::zero(); HMAX];
        let mut d2 = [T::zero(); HMAX];
        let h = self.hidden;
        let one = T::from_f32(1.0);
        affine(self.w1, self.b1, x, &mut h1[..h]);
        linear(self.w1, dx, &mut d1[..h]);
        for (v, d) in h1[..h].iter_mut().zip(d1[..h].iter_mut()) {
            *v = v.tanh();
            *d = *d * (one - *v * *v);
        }
        affine(self.w2, self.b2, &h1[..h], &mut h2[..h]);
        linear(self.w2, &d1[..h], &mut d2[..h]);
        for (v, d) in h2[..h].iter_mut().zip(d2[..h].iter_mut()) {
            *v = v.tanh();
            *d = *d * (one - *v * *v);
        }
        affine(self.w3, self.b3, &h2[..h], out);
        linear(self.w3, &d2[..h], dout);
    }
}

/// `y = W x + b` with `W` input-major.
#[inline(always)]
fn affine<T: Real>(w: &[f32], b: &[f32], x: &[T], y: &mut [T]) {
    for (yi, bi) in y.iter_mut().zip(b) {
        *yi = T::from_f32(*bi);
    }
    accumulate(w, x, y);
}

/// `y = W x` with `W` input-major.
#[inline(always)]
fn linear<T: Real>(w: &[f32], x: &[T], y: &mut [T]) {
    for yi in y.iter_mut() {
        *yi = T::zero();
    }
    accumulate(w, x, y);
}

/// Outputs accumulated in registers at once by [`accumulate`].
const BLOCK: usize = 8;

/// `y += W x` (`W` input-major: column `j` is contiguous). Outputs are taken
/// [`BLOCK`] at a time with their sums held in registers across all inputs,
/// so each multiply-add costs one weight load instead of a load and a store
/// of `y` too (measured on the Cortex-M4F image: see `docs/mcu.md`). The
/// summation order per output is unchanged (input by input).
#[inline(always)]
fn accumulate<T: Real>(w: &[f32], x: &[T], y: &mut [T]) {
    let n = y.len();
    let w = &w[..x.len() * n];
    let mut blocks = y.chunks_exact_mut(BLOCK);
    let mut start = 0;
    for out in &mut blocks {
        let mut acc = [T::zero(); BLOCK];
        acc.copy_from_slice(out);
        for (col, &xj) in w.chunks_exact(n).zip(x) {
            let c = &col[start..start + BLOCK];
            for k in 0..BLOCK {
                acc[k] += xj.scale(c[k]);
            }
        }
        out.copy_from_slice(&acc);
        start += BLOCK;
    }
    let rest = blocks.into_remainder();
    for (r, yi) in rest.iter_mut().enumerate() {
        let mut acc = *yi;
        for (col, &xj) in w.chunks_exact(n).zip(x) {
            acc += xj.scale(col[start + r]);
        }
        *yi = acc;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocked_accumulate_equals_the_plain_axpy_bit_for_bit() {
        let mut seed = 1u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1 << 23) as f32 - 1.0
        };
        for inputs in [1usize, 3, 8] {
            for n in [1usize, 5, 7, 8, 9, 16, 23, 100] {
                let w: std::vec::Vec<f32> = (0..inputs * n).map(|_| next()).collect();
                let x: std::vec::Vec<f32> = (0..inputs).map(|_| next()).collect();
                let y0: std::vec::Vec<f32> = (0..n).map(|_| next()).collect();
                let mut fast = y0.clone();
                accumulate(&w, &x, &mut fast);
                let mut plain = y0.clone();
                for (j, &xj) in x.iter().enumerate() {
                    for i in 0..n {
                        plain[i] += xj * w[j * n + i];
                    }
                }
                let bits = |v: &[f32]| v.iter().map(|c| c.to_bits()).collect::<std::vec::Vec<_>>();
                assert_eq!(bits(&fast), bits(&plain), "inputs {inputs}, outputs {n}");
            }
        }
    }
}
