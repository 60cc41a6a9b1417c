//! A diffeomorphism `ψ: R^D → R^D` as a stack of affine coupling layers.
//!
//! Layer `k` splits the state into a conditioning set `A_k` and the rest
//! `B_k` (see [`in_conditioning_set`]) and maps `b ↦ b ⊙ e^{s(a)} + t(a)`
//! with `s = s_max · tanh(s_raw / s_max)`: every layer is a smooth bijection of
//! `R^D` with a smooth inverse, and so is the stack. The log-scales are
//! bounded by `s_max`, which bounds the condition number of `J_ψ` by
//! `e^{2 K s_max}` up to the shear terms.

use crate::field::MAX_DIM;
use crate::{MlpView, Real};

/// The largest number of coupling layers.
pub const MAX_LAYERS: usize = 16;

/// Whether coordinate `i` of a `d`-dimensional state conditions layer `k`
/// (is in `A_k`). Alternates even/odd indices; for `d ≥ 4` also alternates
/// first/second half, so that every pair of coordinates interacts.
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
/// [`CouplingFlow::pullback`]: its input and, per transformed coordinate,
/// the scale `e^s`, the slope `1 − (s / s_max)²` of the log-scale bound, and
/// for a layer conditioned on a single coordinate `a` the derivatives
/// `∂s/∂a`, `∂t/∂a` (so the pullback needs no network call there).
#[derive(Clone, Copy, Debug)]
pub struct FlowTrace<T, const D: usize> {
    inputs: [[T; D]; MAX_LAYERS],
    scale: [[T; D]; MAX_LAYERS],
    bound_slope: [[T; D]; MAX_LAYERS],
    ds_da: [[T; D]; MAX_LAYERS],
    dt_da: [[T; D]; MAX_LAYERS],
}

impl<T: Real, const D: usize> FlowTrace<T, D> {
    /// An empty trace (stack: `5 · MAX_LAYERS · D` scalars).
    pub fn new() -> Self {
        let z = [[T::zero(); D]; MAX_LAYERS];
        Self {
            inputs: z,
            scale: z,
            bound_slope: z,
            ds_da: z,
            dt_da: z,
        }
    }
}

impl<T: Real, const D: usize> Default for FlowTrace<T, D> {
    fn default() -> Self {
        Self::new()
    }
}

impl CouplingFlow<'_> {
    /// `y = ψ(x)`.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn forward<T: Real, const D: usize, const HMAX: usize>(&self, x: &[T; D]) -> [T; D] {
        let mut z = *x;
        for (k, net) in self.layers.iter().enumerate() {
            let (a, na, b_idx, nb) = split(&z, k);
            let mut o = [T::zero(); 2 * MAX_DIM];
            net.eval::<T, HMAX>(&a[..na], &mut o[..2 * nb]);
            for j in 0..nb {
                let s = self.log_scale(o[j]);
                let i = b_idx[j];
                z[i] = z[i] * s.exp() + o[nb + j];
            }
        }
        z
    }

    /// `y = ψ(x)`, keeping in `trace` what [`Self::pullback`] needs at `x`.
    /// Same `y` as [`Self::forward`], bit for bit.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn forward_traced<T: Real, const D: usize, const HMAX: usize>(
        &self,
        x: &[T; D],
        trace: &mut FlowTrace<T, D>,
    ) -> [T; D] {
        let mut z = *x;
        let one = T::from_f32(1.0);
        for (k, net) in self.layers.iter().enumerate() {
            trace.inputs[k] = z;
            let (a, na, b_idx, nb) = split(&z, k);
            let mut o = [T::zero(); 2 * MAX_DIM];
            let mut d_o = [T::zero(); 2 * MAX_DIM];
            if na == 1 {
                // One conditioning coordinate: its tangent costs one more
                // lane now and spares the pullback a network evaluation.
                net.eval_jvp::<T, HMAX>(&a[..1], &[one], &mut o[..2 * nb], &mut d_o[..2 * nb]);
            } else {
                net.eval::<T, HMAX>(&a[..na], &mut o[..2 * nb]);
            }
            for j in 0..nb {
                let (s, slope) = self.log_scale_and_slope(o[j]);
                let es = s.exp();
                let i = b_idx[j];
                trace.scale[k][j] = es;
                trace.bound_slope[k][j] = slope;
                trace.ds_da[k][j] = d_o[j] * slope;
                trace.dt_da[k][j] = d_o[nb + j];
                z[i] = z[i] * es + o[nb + j];
            }
        }
        z
    }

    /// `J_ψ(x)⁻¹ w`, where `trace` is from [`Self::forward_traced`] at `x`:
    /// maps a velocity in `y` back to `x` without forming or inverting `J_ψ`.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn pullback<T: Real, const D: usize, const HMAX: usize>(
        &self,
        trace: &FlowTrace<T, D>,
        w: &[T; D],
    ) -> [T; D] {
        let mut w = *w;
        for (k, net) in self.layers.iter().enumerate().rev() {
            let z = &trace.inputs[k];
            let (a, na, b_idx, nb) = split(z, k);
            let (da, _, _, _) = split(&w, k);
            let mut d_o = [T::zero(); 2 * MAX_DIM];
            if na == 1 {
                for j in 0..nb {
                    d_o[j] = trace.ds_da[k][j] * da[0];
                    d_o[nb + j] = trace.dt_da[k][j] * da[0];
                }
            } else {
                let mut o = [T::zero(); 2 * MAX_DIM];
                net.eval_jvp::<T, HMAX>(&a[..na], &da[..na], &mut o[..2 * nb], &mut d_o[..2 * nb]);
                for j in 0..nb {
                    d_o[j] = d_o[j] * trace.bound_slope[k][j];
                }
            }
            for j in 0..nb {
                let i = b_idx[j];
                let es = trace.scale[k][j];
                w[i] = (w[i] - z[i] * es * d_o[j] - d_o[nb + j]) / es;
            }
        }
        w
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

/// `(z[A_k], |A_k|, indices of B_k, |B_k|)`.
#[inline(always)]
fn split<T: Real, const D: usize>(
    z: &[T; D],
    k: usize,
) -> ([T; MAX_DIM], usize, [usize; MAX_DIM], usize) {
    let mut a = [T::zero(); MAX_DIM];
    let mut b_idx = [0usize; MAX_DIM];
    let (mut na, mut nb) = (0, 0);
    for (i, &zi) in z.iter().enumerate() {
        if in_conditioning_set(k, i, D) {
            a[na] = zi;
            na += 1;
        } else {
            b_idx[nb] = i;
            nb += 1;
        }
    }
    (a, na, b_idx, nb)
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
        for x in [[0.3f64, -0.7, 1.1], [-1.5, 0.2, 0.05], [2.0, 2.0, -2.0]] {
            let xf = x.map(|v| v as f32);
            let mut trace = FlowTrace::new();
            let y1 = f.forward_traced::<f32, 3, 16>(&xf, &mut trace);
            let y0 = f.forward::<f32, 3, 16>(&xf);
            assert_eq!(y0.map(f32::to_bits), y1.map(f32::to_bits));
            // J_ψ by forward mode in f64; then J_ψ · pullback(w) must give w back.
            let xd: [Dual<f64, 3>; 3] = core::array::from_fn(|k| Dual::variable(x[k], k));
            let yd = f.forward::<Dual<f64, 3>, 3, 16>(&xd);
            let w = [0.4f64, -1.3, 0.9];
            let mut tr = FlowTrace::new();
            f.forward_traced::<f64, 3, 16>(&x, &mut tr);
            let u = f.pullback::<f64, 3, 16>(&tr, &w);
            for i in 0..3 {
                let back: f64 = (0..3).map(|k| yd[i].d[k] * u[k]).sum();
                assert!((back - w[i]).abs() < 1e-12, "row {i}: {back} vs {}", w[i]);
            }
        }
    }
}
