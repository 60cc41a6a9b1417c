//! A diffeomorphism `ψ: R^D → R^D` as a stack of affine coupling layers.
//!
//! Layer `k` splits the state into a conditioning set `A_k` and the rest
//! `B_k` (see [`in_conditioning_set`]) and maps `b ↦ b ⊙ e^{s(a)} + t(a)`
//! with `s = s_max · tanh(s_raw / s_max)`: every layer is a smooth bijection of
//! `R^D` with a smooth inverse, and so is the stack. The log-scales are
//! bounded by `s_max`, which bounds the condition number of `J_ψ` by
//! `e^{2 K s_max}` up to the shear terms.
//!
//! `D` is the length of the slices passed in; working memory comes from the
//! caller (the `*_scratch_len` functions say how much).

use crate::scratch::{padded, take};
use crate::{MlpView, Real};

/// The largest number of coupling layers.
pub const MAX_LAYERS: usize = 16;

/// Whether coordinate `i` of a `d`-dimensional state conditions layer `k`
/// (is in `A_k`). Alternates even/odd indices; for `d ≥ 4` also alternates
/// first/second half, so that every pair of coordinates interacts.
#[inline(always)]
pub fn in_conditioning_set(k: usize, i: usize, d: usize) -> bool {
    let pattern = if d >= 4 { k % 4 } else { k % 2 };
    match pattern {
        0 => i.is_multiple_of(2),
        1 => !i.is_multiple_of(2),
        2 => i < d / 2,
        _ => i >= d / 2,
    }
}

/// Sizes `(|A_k|, |B_k|)` of layer `k`.
pub fn split_sizes(k: usize, d: usize) -> (usize, usize) {
    let na = (0..d).filter(|&i| in_conditioning_set(k, i, d)).count();
    (na, d - na)
}

/// Borrowed coupling layers.
#[derive(Clone, Debug)]
pub struct CouplingFlow<'a> {
    /// Conditioner of each layer: `|A_k| → H → H → 2|B_k|` (log-scales, shifts).
    pub layers: heapless::Vec<MlpView<'a>, MAX_LAYERS>,
    /// Bound on each log-scale.
    pub max_log_scale: f32,
}

/// What [`CouplingFlow::forward_traced`] keeps of each layer for
/// [`CouplingFlow::pullback`], in caller memory: its input and, per
/// transformed coordinate, the scale `e^s`, the slope `1 − (s / s_max)²` of
/// the log-scale bound, and for a layer conditioned on a single coordinate
/// `a` the derivatives `∂s/∂a`, `∂t/∂a` (so the pullback needs no network
/// call there). Each array is `layers × D`, row `k` for layer `k`.
#[derive(Debug)]
pub struct FlowTrace<'s, T> {
    inputs: &'s mut [T],
    scale: &'s mut [T],
    bound_slope: &'s mut [T],
    ds_da: &'s mut [T],
    dt_da: &'s mut [T],
}

impl<'s, T> FlowTrace<'s, T> {
    /// Scalars a trace of `layers` layers at dimension `d` takes.
    pub const fn len(layers: usize, d: usize) -> usize {
        5 * padded(layers * d)
    }

    /// A trace in the first [`Self::len`] scalars cut off `rest`.
    pub fn new(rest: &mut &'s mut [T], layers: usize, d: usize) -> Self {
        let n = layers * d;
        Self {
            inputs: take(rest, n),
            scale: take(rest, n),
            bound_slope: take(rest, n),
            ds_da: take(rest, n),
            dt_da: take(rest, n),
        }
    }
}

/// Gathers `z[A_k]` into `a`; returns `|A_k|`.
#[inline(always)]
fn gather<T: Real>(z: &[T], k: usize, a: &mut [T]) -> usize {
    let d = z.len();
    let mut na = 0;
    for (i, &zi) in z.iter().enumerate() {
        if in_conditioning_set(k, i, d) {
            a[na] = zi;
            na += 1;
        }
    }
    na
}

/// The indices of `B_k`, in order.
#[inline(always)]
fn transformed(k: usize, d: usize) -> impl Iterator<Item = usize> {
    (0..d).filter(move |&i| !in_conditioning_set(k, i, d))
}

impl CouplingFlow<'_> {
    /// The widest conditioner.
    fn hidden(&self) -> usize {
        self.layers.iter().map(|n| n.hidden).max().unwrap_or(0)
    }

    /// Scratch scalars [`Self::forward`] needs at dimension `d`.
    pub fn forward_scratch_len(&self, d: usize) -> usize {
        padded(d) + padded(2 * d) + 2 * padded(self.hidden())
    }

    /// Scratch scalars [`Self::forward_traced`] and [`Self::pullback`] each
    /// need at dimension `d` (the trace itself not included).
    pub fn traced_scratch_len(&self, d: usize) -> usize {
        2 * padded(d) + 2 * padded(2 * d) + 4 * padded(self.hidden())
    }

    /// `z = ψ(x)` (both `D` long).
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn forward<T: Real>(&self, x: &[T], z: &mut [T], scratch: &mut [T]) {
        let d = x.len();
        z.copy_from_slice(x);
        let mut rest = scratch;
        let a = take(&mut rest, d);
        let o = take(&mut rest, 2 * d);
        for (k, net) in self.layers.iter().enumerate() {
            let na = gather(z, k, a);
            let nb = d - na;
            net.eval(&a[..na], &mut o[..2 * nb], rest);
            for (j, i) in transformed(k, d).enumerate() {
                let s = self.log_scale(o[j]);
                z[i] = z[i] * s.exp() + o[nb + j];
            }
        }
    }

    /// `x = ψ⁻¹(z)` (both `D` long), exact up to rounding: the layers in
    /// reverse, each `b = (b' − t(a)) ⊙ e^{−s(a)}` with `a` unchanged by the
    /// layer; `scratch` as for [`Self::forward`].
    pub fn inverse<T: Real>(&self, z: &[T], x: &mut [T], scratch: &mut [T]) {
        let d = z.len();
        x.copy_from_slice(z);
        let mut rest = scratch;
        let a = take(&mut rest, d);
        let o = take(&mut rest, 2 * d);
        for (k, net) in self.layers.iter().enumerate().rev() {
            let na = gather(x, k, a);
            let nb = d - na;
            net.eval(&a[..na], &mut o[..2 * nb], rest);
            for (j, i) in transformed(k, d).enumerate() {
                let s = self.log_scale(o[j]);
                x[i] = (x[i] - o[nb + j]) * (-s).exp();
            }
        }
    }

    /// `z = ψ(x)`, keeping in `trace` what [`Self::pullback`] needs at `x`.
    /// Same `z` as [`Self::forward`], bit for bit.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn forward_traced<T: Real>(
        &self,
        x: &[T],
        z: &mut [T],
        trace: &mut FlowTrace<'_, T>,
        scratch: &mut [T],
    ) {
        let d = x.len();
        z.copy_from_slice(x);
        let one = T::from_f32(1.0);
        let mut rest = scratch;
        let a = take(&mut rest, d);
        let o = take(&mut rest, 2 * d);
        let d_o = take(&mut rest, 2 * d);
        for (k, net) in self.layers.iter().enumerate() {
            let row = k * d..(k + 1) * d;
            trace.inputs[row.clone()].copy_from_slice(z);
            let na = gather(z, k, a);
            let nb = d - na;
            if na == 1 {
                // One conditioning coordinate: its tangent costs one more
                // lane now and spares the pullback a network evaluation.
                net.eval_jvp(&a[..1], &[one], &mut o[..2 * nb], &mut d_o[..2 * nb], rest);
            } else {
                net.eval(&a[..na], &mut o[..2 * nb], rest);
                d_o[..2 * nb].fill(T::zero());
            }
            let scale = &mut trace.scale[row.clone()];
            let bound_slope = &mut trace.bound_slope[row.clone()];
            let ds_da = &mut trace.ds_da[row.clone()];
            let dt_da = &mut trace.dt_da[row];
            for (j, i) in transformed(k, d).enumerate() {
                let (s, slope) = self.log_scale_and_slope(o[j]);
                let es = s.exp();
                scale[j] = es;
                bound_slope[j] = slope;
                ds_da[j] = d_o[j] * slope;
                dt_da[j] = d_o[nb + j];
                z[i] = z[i] * es + o[nb + j];
            }
        }
    }

    /// `w ← J_ψ(x)⁻¹ w`, where `trace` is from [`Self::forward_traced`] at `x`:
    /// maps a velocity in `y` back to `x` without forming or inverting `J_ψ`.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn pullback<T: Real>(&self, trace: &FlowTrace<'_, T>, w: &mut [T], scratch: &mut [T]) {
        let d = w.len();
        let mut rest = scratch;
        let a = take(&mut rest, d);
        let da = take(&mut rest, d);
        let o = take(&mut rest, 2 * d);
        let d_o = take(&mut rest, 2 * d);
        for (k, net) in self.layers.iter().enumerate().rev() {
            let row = k * d..(k + 1) * d;
            let z = &trace.inputs[row.clone()];
            let na = gather(z, k, a);
            gather(w, k, da);
            let nb = d - na;
            let scale = &trace.scale[row.clone()];
            if na == 1 {
                let (ds_da, dt_da) = (&trace.ds_da[row.clone()], &trace.dt_da[row]);
                for j in 0..nb {
                    d_o[j] = ds_da[j] * da[0];
                    d_o[nb + j] = dt_da[j] * da[0];
                }
            } else {
                let bound_slope = &trace.bound_slope[row];
                net.eval_jvp(
                    &a[..na],
                    &da[..na],
                    &mut o[..2 * nb],
                    &mut d_o[..2 * nb],
                    rest,
                );
                for j in 0..nb {
                    d_o[j] = d_o[j] * bound_slope[j];
                }
            }
            for (j, i) in transformed(k, d).enumerate() {
                let es = scale[j];
                w[i] = (w[i] - z[i] * es * d_o[j] - d_o[nb + j]) / es;
            }
        }
    }

    /// The bounded log-scale `s = s_max · tanh(raw / s_max)`.
    #[inline(always)]
    fn log_scale<T: Real>(&self, raw: T) -> T {
        self.log_scale_and_slope(raw).0
    }

    /// `s` and its slope `ds/draw = s_max · (1 − tanh²(raw / s_max)) / s_max`,
    /// with both factors applied as stored `f32` constants, exactly as the
    /// chain rule through [`Self::log_scale`] has them.
    #[inline(always)]
    fn log_scale_and_slope<T: Real>(&self, raw: T) -> (T, T) {
        let m = self.max_log_scale;
        let t = raw.scale(1.0 / m).tanh();
        let slope = (T::from_f32(1.0) - t * t).scale(1.0 / m).scale(m);
        (t.scale(m), slope)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::mlp_param_count;
    use crate::{Activation, Dual};

    /// Random conditioners for a 3-D flow of 4 layers: they alternate
    /// between one and two conditioning coordinates, so both pullback paths run.
    fn params(rng: &mut crate::TestRng) -> std::vec::Vec<std::vec::Vec<f32>> {
        (0..4)
            .map(|k| {
                let (na, nb) = split_sizes(k, 3);
                (0..mlp_param_count(na, 10, 2 * nb))
                    .map(|_| 0.6 * rng.next_f32())
                    .collect()
            })
            .collect()
    }

    fn flow(p: &[std::vec::Vec<f32>]) -> CouplingFlow<'_> {
        let mut layers = heapless::Vec::new();
        for (k, w) in p.iter().enumerate() {
            let (na, nb) = split_sizes(k, 3);
            let view = MlpView::from_slice(w, na, 10, 2 * nb, Activation::Tanh).unwrap();
            layers.push(view).unwrap();
        }
        CouplingFlow {
            layers,
            max_log_scale: 1.5,
        }
    }

    #[test]
    fn traced_forward_is_the_forward_and_pullback_inverts_the_jacobian() {
        let p = params(&mut crate::TestRng::new(3));
        let f = flow(&p);
        assert_eq!(split_sizes(0, 3).0, 2);
        assert_eq!(split_sizes(1, 3).0, 1);
        let mut s32 = std::vec![0.0f32; 200];
        let mut s64 = std::vec![0.0f64; 200];
        let mut sd = std::vec![Dual::<f64, 3>::constant(0.0); 200];
        for x in [[0.3f64, -0.7, 1.1], [-1.5, 0.2, 0.05], [2.0, 2.0, -2.0]] {
            let xf = x.map(|v| v as f32);
            let (mut y0, mut y1) = ([0.0f32; 3], [0.0f32; 3]);
            {
                let mut rest = &mut s32[..];
                let mut trace = FlowTrace::new(&mut rest, 4, 3);
                f.forward_traced(&xf, &mut y1, &mut trace, rest);
            }
            f.forward(&xf, &mut y0, &mut s32);
            assert_eq!(y0.map(f32::to_bits), y1.map(f32::to_bits));
            // J_ψ by forward mode in f64; then J_ψ · pullback(w) must give w back.
            let xd: [Dual<f64, 3>; 3] = core::array::from_fn(|k| Dual::variable(x[k], k));
            let mut yd = [Dual::<f64, 3>::constant(0.0); 3];
            f.forward(&xd, &mut yd, &mut sd);
            let mut u = [0.4f64, -1.3, 0.9];
            let w = u;
            let mut rest = &mut s64[..];
            let mut tr = FlowTrace::new(&mut rest, 4, 3);
            let mut y = [0.0f64; 3];
            f.forward_traced(&x, &mut y, &mut tr, rest);
            f.pullback(&tr, &mut u, rest);
            for i in 0..3 {
                let back: f64 = (0..3).map(|k| yd[i].d[k] * u[k]).sum();
                assert!((back - w[i]).abs() < 1e-12, "row {i}: {back} vs {}", w[i]);
            }
        }
    }
}
