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

impl CouplingFlow<'_> {
    /// `y = ψ(x)`; `trace[k]` receives the input of layer `k` (for [`Self::pullback`]).
    pub fn forward<T: Real, const D: usize, const HMAX: usize>(
        &self,
        x: &[T; D],
        trace: &mut [[T; D]; MAX_LAYERS],
    ) -> [T; D] {
        let mut z = *x;
        for (k, net) in self.layers.iter().enumerate() {
            trace[k] = z;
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

    /// `J_ψ(x)⁻¹ w`, where `trace` is from [`Self::forward`] at `x`: maps a
    /// velocity in `y` back to `x` without forming or inverting `J_ψ`.
    pub fn pullback<T: Real, const D: usize, const HMAX: usize>(
        &self,
        trace: &[[T; D]; MAX_LAYERS],
        w: &[T; D],
    ) -> [T; D] {
        let mut w = *w;
        let inv = T::from_f32(1.0 / self.max_log_scale);
        let one = T::from_f32(1.0);
        for (k, net) in self.layers.iter().enumerate().rev() {
            let z = &trace[k];
            let (a, na, b_idx, nb) = split(z, k);
            let (da, _, _, _) = split(&w, k);
            let mut o = [T::zero(); 2 * MAX_DIM];
            let mut d_o = [T::zero(); 2 * MAX_DIM];
            net.eval_jvp::<T, HMAX>(&a[..na], &da[..na], &mut o[..2 * nb], &mut d_o[..2 * nb]);
            for j in 0..nb {
                let s = self.log_scale(o[j]);
                let r = s * inv;
                let ds = d_o[j] * (one - r * r);
                let i = b_idx[j];
                let es = s.exp();
                w[i] = (w[i] - z[i] * es * ds - d_o[nb + j]) / es;
            }
        }
        w
    }

    #[inline(always)]
    fn log_scale<T: Real>(&self, raw: T) -> T {
        let m = self.max_log_scale;
        raw.scale(1.0 / m).tanh().scale(m)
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
