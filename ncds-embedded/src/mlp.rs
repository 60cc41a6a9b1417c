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

    /// Scratch scalars [`Self::eval_lanes`] needs for `lanes` lanes.
    pub const fn scratch_len(&self, lanes: usize) -> usize {
        2 * crate::scratch::padded(self.hidden * lanes)
    }

    /// Scratch scalars [`Self::eval_jvp`] needs.
    pub const fn jvp_scratch_len(&self) -> usize {
        4 * crate::scratch::padded(self.hidden)
    }

    /// `out = MLP(x)`. `x.len()` must be `inputs`, `out.len()` `outputs`,
    /// and `scratch` at least [`Self::scratch_len`]`(1)` long (the model
    /// sizes it at load); the work is fixed by the widths alone. One lane of
    /// [`Self::eval_lanes`].
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn eval<T: Real>(&self, x: &[T], out: &mut [T], scratch: &mut [T]) {
        self.eval_lanes::<T, 1>(x.as_chunks::<1>().0, out.as_chunks_mut::<1>().0, scratch);
    }

    /// Value and directional derivative: `(MLP(x), J_MLP(x)·dx)`, for `tanh`
    /// networks (the flow's conditioners). Value and tangent are kept
    /// in separate arrays and accumulated in the same pass over each layer's
    /// weights (`accumulate_pair`), so every weight is loaded once for both
    /// and the sums are contiguous vectors. The value is bit-identical to
    /// [`Self::eval`] (tested). `scratch`: at least [`Self::jvp_scratch_len`].
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn eval_jvp<T: Real>(
        &self,
        x: &[T],
        dx: &[T],
        out: &mut [T],
        dout: &mut [T],
        scratch: &mut [T],
    ) {
        let h = self.hidden;
        let mut rest = scratch;
        let h1 = crate::scratch::take(&mut rest, h);
        let d1 = crate::scratch::take(&mut rest, h);
        let h2 = crate::scratch::take(&mut rest, h);
        let d2 = crate::scratch::take(&mut rest, h);
        jvp_layer(self.w1, self.b1, (x, dx), (&mut *h1, &mut *d1));
        tanh_jvp(h1, d1);
        jvp_layer(self.w2, self.b2, (h1, d1), (&mut *h2, &mut *d2));
        tanh_jvp(h2, d2);
        jvp_layer(self.w3, self.b3, (h2, d2), (out, dout));
    }
}

/// `(value, tangent) ↦ (W value + b, W tangent)` over all units.
#[inline(always)]
fn jvp_layer<T: Real>(w: &[f32], b: &[f32], x: (&[T], &[T]), y: (&mut [T], &mut [T])) {
    for ((v, d), &bi) in y.0.iter_mut().zip(y.1.iter_mut()).zip(b) {
        *v = T::from_f32(bi);
        *d = T::zero();
    }
    accumulate_pair(w, x, y);
}

/// `(a, da) ↦ (tanh a, (1 − tanh² a) da)` for every unit.
#[inline(always)]
fn tanh_jvp<T: Real>(h: &mut [T], d: &mut [T]) {
    let one = T::from_f32(1.0);
    for (v, dv) in h.iter_mut().zip(d.iter_mut()) {
        let t = v.tanh();
        *dv = *dv * (one - t * t);
        *v = t;
    }
}

/// `(yv, yd) += (W xv, W xd)`, `W` input-major: [`accumulate_lanes`] for
/// two vectors that share the weights, blocked the same way (a block's
/// `2 · B` sums in registers across all inputs, within [`ACC_SCALARS`]:
/// measured on x86-64, 64 sums ran ≈ 15 % slower than 32), so each sum's
/// order is input by input whatever the blocking.
#[cfg_attr(target_arch = "x86_64", inline(always))]
#[cfg_attr(not(target_arch = "x86_64"), inline)]
fn accumulate_pair<T: Real>(w: &[f32], x: (&[T], &[T]), y: (&mut [T], &mut [T])) {
    let w = &w[..x.0.len() * y.0.len()];
    let mut start = 0;
    start = accumulate_pair_blocks::<T, 32>(w, x, (&mut *y.0, &mut *y.1), start);
    start = accumulate_pair_blocks::<T, 16>(w, x, (&mut *y.0, &mut *y.1), start);
    start = accumulate_pair_blocks::<T, 8>(w, x, (&mut *y.0, &mut *y.1), start);
    start = accumulate_pair_blocks::<T, 4>(w, x, (&mut *y.0, &mut *y.1), start);
    start = accumulate_pair_blocks::<T, 2>(w, x, (&mut *y.0, &mut *y.1), start);
    accumulate_pair_blocks::<T, 1>(w, x, y, start);
}

/// Whole `B`-output blocks of [`accumulate_pair`] from output `start`
/// (none if the `2 · B` sums exceed [`ACC_SCALARS`] and `B > 1`); returns
/// the first output left.
#[inline(always)]
fn accumulate_pair_blocks<T: Real, const B: usize>(
    w: &[f32],
    x: (&[T], &[T]),
    y: (&mut [T], &mut [T]),
    mut start: usize,
) -> usize {
    let words = core::mem::size_of::<T>() / core::mem::size_of::<f32>();
    if B > 1 && 2 * B * words > ACC_SCALARS {
        return start;
    }
    let n = y.0.len();
    while start + B <= n {
        let mut acc_v = [T::zero(); B];
        let mut acc_d = [T::zero(); B];
        acc_v.copy_from_slice(&y.0[start..start + B]);
        acc_d.copy_from_slice(&y.1[start..start + B]);
        for ((col, &xv), &xd) in w.chunks_exact(n).zip(x.0).zip(x.1) {
            let c = &col[start..start + B];
            for k in 0..B {
                acc_v[k] += xv.scale(c[k]);
                acc_d[k] += xd.scale(c[k]);
            }
        }
        y.0[start..start + B].copy_from_slice(&acc_v);
        y.1[start..start + B].copy_from_slice(&acc_d);
        start += B;
    }
    start
}

impl MlpView<'_> {
    /// `out[o][l] = MLP(x[·][l])[o]` for `NB` points ("lanes") at once:
    /// `x[i]` holds input `i` of every lane. Each weight is loaded once and
    /// used for all lanes, and the lane loops are what compilers vectorize.
    /// Per lane the operations and their order do not depend on `NB` (only
    /// the output blocking does, which keeps each sum's order), so the
    /// results are bit-identical to `NB` one-lane calls (tested).
    /// `scratch`: at least [`Self::scratch_len`]`(NB)` scalars.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn eval_lanes<T: Real, const NB: usize>(
        &self,
        x: &[[T; NB]],
        out: &mut [[T; NB]],
        scratch: &mut [T],
    ) {
        let h = self.hidden;
        let mut rest = scratch;
        let h1 = crate::scratch::take(&mut rest, h * NB)
            .as_chunks_mut::<NB>()
            .0;
        let h2 = crate::scratch::take(&mut rest, h * NB)
            .as_chunks_mut::<NB>()
            .0;
        affine_lanes(self.w1, self.b1, x, h1);
        activate_lanes(self.activation, h1);
        affine_lanes(self.w2, self.b2, h1, h2);
        activate_lanes(self.activation, h2);
        affine_lanes(self.w3, self.b3, h2, out);
    }
}

/// Applies `act` to every lane of every unit (the match hoisted out of the loop).
#[inline(always)]
fn activate_lanes<T: Real, const NB: usize>(act: Activation, h: &mut [[T; NB]]) {
    match act {
        Activation::Tanh => {
            for unit in h.iter_mut() {
                for v in unit.iter_mut() {
                    *v = v.tanh();
                }
            }
        }
        Activation::Softplus => {
            for unit in h.iter_mut() {
                for v in unit.iter_mut() {
                    *v = v.softplus();
                }
            }
        }
        Activation::Sigmoid => {
            for unit in h.iter_mut() {
                for v in unit.iter_mut() {
                    *v = v.sigmoid();
                }
            }
        }
    }
}

/// `y = W x + b` over lanes, `W` input-major.
#[inline(always)]
fn affine_lanes<T: Real, const NB: usize>(w: &[f32], b: &[f32], x: &[[T; NB]], y: &mut [[T; NB]]) {
    for (yi, &bi) in y.iter_mut().zip(b) {
        *yi = [T::from_f32(bi); NB];
    }
    accumulate_lanes(w, x, y);
}

/// How many running sums [`accumulate_lanes`] keeps in registers: four
/// 8-wide AVX registers on x86-64 (measured: 64 made LLVM spill them and
/// ran 6× slower), half the 32 single-precision registers of a Cortex-M4F
/// elsewhere (the rest hold inputs and weights).
#[cfg(target_arch = "x86_64")]
const ACC_SCALARS: usize = 32;
#[cfg(not(target_arch = "x86_64"))]
const ACC_SCALARS: usize = 16;

/// `y += W x` over lanes. Outputs are taken in blocks of `B` with their
/// `B · NB` sums held in registers across all inputs, so a weight load is
/// shared by `NB` multiply-adds and a load of an input's lanes by `B`; the
/// block size is the largest of 32, 16, 8, 4, 2, 1 whose sums fit
/// [`ACC_SCALARS`] (counted in `f32` words), and smaller blocks take the
/// outputs left over. The
/// summation order per output and lane is input by input whatever the
/// blocking (tested against the plain loop), so results do not depend on it.
#[cfg_attr(target_arch = "x86_64", inline(always))]
#[cfg_attr(not(target_arch = "x86_64"), inline)]
fn accumulate_lanes<T: Real, const NB: usize>(w: &[f32], x: &[[T; NB]], y: &mut [[T; NB]]) {
    let w = &w[..x.len() * y.len()];
    let mut start = 0;
    start = accumulate_blocks::<T, NB, 32>(w, x, y, start);
    start = accumulate_blocks::<T, NB, 16>(w, x, y, start);
    start = accumulate_blocks::<T, NB, 8>(w, x, y, start);
    start = accumulate_blocks::<T, NB, 4>(w, x, y, start);
    start = accumulate_blocks::<T, NB, 2>(w, x, y, start);
    accumulate_blocks::<T, NB, 1>(w, x, y, start);
}

/// Accumulates as many whole `B`-output blocks as fit from output `start`
/// (none if `B · NB` exceeds [`ACC_SCALARS`] and `B > 1`); returns the first
/// output left.
#[inline(always)]
fn accumulate_blocks<T: Real, const NB: usize, const B: usize>(
    w: &[f32],
    x: &[[T; NB]],
    y: &mut [[T; NB]],
    mut start: usize,
) -> usize {
    // Register budget in f32 units (an f64 counts two, a dual number its size).
    let words = core::mem::size_of::<T>() / core::mem::size_of::<f32>();
    if B > 1 && B * NB * words > ACC_SCALARS {
        return start;
    }
    let n = y.len();
    while start + B <= n {
        let out = &mut y[start..start + B];
        let mut acc = [[T::zero(); NB]; B];
        acc.copy_from_slice(out);
        for (col, xj) in w.chunks_exact(n).zip(x) {
            let c = &col[start..start + B];
            for k in 0..B {
                for l in 0..NB {
                    acc[k][l] += xj[l].scale(c[k]);
                }
            }
        }
        out.copy_from_slice(&acc);
        start += B;
    }
    start
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocked_accumulate_equals_the_plain_axpy_bit_for_bit() {
        let mut rng = crate::TestRng::new(1);
        let mut next = || rng.next_f32();
        for inputs in [1usize, 3, 8] {
            for n in [1usize, 5, 7, 8, 9, 16, 23, 100] {
                let w: std::vec::Vec<f32> = (0..inputs * n).map(|_| next()).collect();
                let x: std::vec::Vec<f32> = (0..inputs).map(|_| next()).collect();
                let y0: std::vec::Vec<f32> = (0..n).map(|_| next()).collect();
                let mut fast = y0.clone();
                // One lane: the blocking `eval` uses.
                accumulate_lanes::<f32, 1>(&w, x.as_chunks::<1>().0, fast.as_chunks_mut::<1>().0);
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
    #[test]
    fn jvp_value_is_eval_bit_for_bit_and_its_tangent_the_derivative() {
        let mut rng = crate::TestRng::new(11);
        let mut next = || 2.0 * rng.next_f32();
        // Widths that exercise every block size of the pair accumulation.
        for (inputs, hidden, outputs) in [(1usize, 64usize, 2usize), (2, 37, 4), (4, 100, 8)] {
            let params: std::vec::Vec<f32> = (0..mlp_param_count(inputs, hidden, outputs))
                .map(|_| 0.3 * next())
                .collect();
            let net =
                MlpView::from_slice(&params, inputs, hidden, outputs, Activation::Tanh).unwrap();
            let x: std::vec::Vec<f32> = (0..inputs).map(|_| next()).collect();
            let dx: std::vec::Vec<f32> = (0..inputs).map(|_| next()).collect();
            let (mut v, mut dv) = ([0.0f32; 8], [0.0f32; 8]);
            let mut scratch = std::vec![0.0f32; net.jvp_scratch_len()];
            net.eval_jvp(&x, &dx, &mut v[..outputs], &mut dv[..outputs], &mut scratch);
            let mut plain = [0.0f32; 8];
            net.eval(&x, &mut plain[..outputs], &mut scratch);
            // The tangent against forward mode in f64 along dx.
            let xd: std::vec::Vec<crate::Dual<f64, 1>> = x
                .iter()
                .zip(&dx)
                .map(|(&a, &d)| crate::Dual {
                    v: a as f64,
                    d: [d as f64],
                })
                .collect();
            let mut exact = [crate::Dual::<f64, 1>::constant(0.0); 8];
            let mut dual_scratch =
                std::vec![crate::Dual::<f64, 1>::constant(0.0); net.scratch_len(1)];
            net.eval(&xd, &mut exact[..outputs], &mut dual_scratch);
            for o in 0..outputs {
                assert_eq!(
                    v[o].to_bits(),
                    plain[o].to_bits(),
                    "{inputs}-{hidden}-{outputs} value {o}"
                );
                let want = exact[o].d[0];
                assert!(
                    (dv[o] as f64 - want).abs() <= 1e-4 * (1.0 + want.abs()),
                    "{inputs}-{hidden}-{outputs} tangent {o}: {} vs {want}",
                    dv[o]
                );
            }
        }
    }
    #[test]
    fn lanes_equal_separate_calls_bit_for_bit() {
        let mut rng = crate::TestRng::new(7);
        let mut next = || 2.0 * rng.next_f32();
        for act in [Activation::Tanh, Activation::Softplus, Activation::Sigmoid] {
            for (inputs, hidden, outputs) in [(2usize, 16usize, 4usize), (3, 21, 12), (8, 33, 92)] {
                let params: std::vec::Vec<f32> = (0..mlp_param_count(inputs, hidden, outputs))
                    .map(|_| 0.4 * next())
                    .collect();
                let net = MlpView::from_slice(&params, inputs, hidden, outputs, act).unwrap();
                let mut x = [[0.0f32; 8]; 8];
                for row in x.iter_mut().take(inputs) {
                    for v in row.iter_mut() {
                        *v = next();
                    }
                }
                let mut lanes = [[0.0f32; 8]; 92];
                let mut scratch = std::vec![0.0f32; net.scratch_len(8)];
                net.eval_lanes::<f32, 8>(&x[..inputs], &mut lanes[..outputs], &mut scratch);
                for l in 0..8 {
                    let xl: std::vec::Vec<f32> = (0..inputs).map(|i| x[i][l]).collect();
                    let mut single = [0.0f32; 92];
                    net.eval(
                        &xl,
                        &mut single[..outputs],
                        &mut scratch[..net.scratch_len(1)],
                    );
                    for o in 0..outputs {
                        assert_eq!(
                            lanes[o][l].to_bits(),
                            single[o].to_bits(),
                            "{act:?} {inputs}-{hidden}-{outputs} lane {l} output {o}"
                        );
                    }
                }
            }
        }
    }
}
