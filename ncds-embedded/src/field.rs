//! The contractive field `g(y) = ẏ0 + Σ_i w_i Ĵ(c + t_i (y − c)) (y − c)`.
//!
//! `Ĵ = −(JᵀJ + εI) + (S − Sᵀ)`, where `J` (row-major `D × D`) and the strictly
//! upper triangle of `S` are the Jacobian network's outputs (or constant
//! parameters for the linear field). The symmetric part of every `Ĵ`, and of
//! the positive-weight quadrature sum, is `≼ −εI` whatever the parameters.

use crate::quadrature::MAX_NODES;
use crate::{MlpView, Real};

/// The largest model dimension `D`.
pub const MAX_DIM: usize = 16;
/// Size of the network-output scratch buffer: `D² + D(D−1)/2` at `MAX_DIM`.
pub const MAX_NET_OUT: usize = MAX_DIM * MAX_DIM + MAX_DIM * (MAX_DIM - 1) / 2;

/// How the raw `D × D` output becomes `Ĵ`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JacobianForm {
    /// Contraction floor `ε` (1/s in model coordinates).
    pub eps: f32,
    /// Add the skew-symmetric part `S − Sᵀ`.
    pub skew: bool,
    /// Use the raw output as `Ĵ` (the paper's ablation: no guarantee).
    pub unconstrained: bool,
}

impl JacobianForm {
    /// Number of raw outputs per point for dimension `d`.
    pub const fn outputs(&self, d: usize) -> usize {
        if self.skew && !self.unconstrained {
            d * d + d * (d - 1) / 2
        } else {
            d * d
        }
    }

    /// `Ĵ v` for raw outputs `raw` (length [`Self::outputs`]).
    #[inline(always)]
    pub fn apply<T: Real, const D: usize>(&self, raw: &[T], v: &[T; D]) -> [T; D] {
        let mut jv = [T::zero(); D];
        for (r, out) in jv.iter_mut().enumerate() {
            for c in 0..D {
                *out += raw[r * D + c] * v[c];
            }
        }
        if self.unconstrained {
            return jv;
        }
        let mut res = [T::zero(); D];
        for (c, out) in res.iter_mut().enumerate() {
            let mut acc = v[c].scale(-self.eps);
            for r in 0..D {
                acc = acc - raw[r * D + c] * jv[r];
            }
            *out = acc;
        }
        if self.skew {
            let mut k = D * D;
            for i in 0..D {
                for j in (i + 1)..D {
                    let s = raw[k];
                    res[i] += s * v[j];
                    res[j] = res[j] - s * v[i];
                    k += 1;
                }
            }
        }
        res
    }
}

/// Where `J` comes from.
#[derive(Clone, Copy, Debug)]
pub enum JacobianSource<'a> {
    /// The Jacobian network `J_θ(p)`.
    Network(MlpView<'a>),
    /// Constant raw outputs (the linear field `g = −K (y − c)`).
    Constant(&'a [f32]),
}

/// The field: source, form and quadrature, all borrowed or copied at load.
#[derive(Clone, Copy, Debug)]
pub struct ContractiveField<'a> {
    /// Where `J` comes from.
    pub source: JacobianSource<'a>,
    /// How `J` becomes `Ĵ`.
    pub form: JacobianForm,
    /// Quadrature nodes on `[0, 1]` (first `nodes_len` used).
    pub nodes: [f32; MAX_NODES],
    /// Quadrature weights.
    pub weights: [f32; MAX_NODES],
    /// Number of nodes.
    pub nodes_len: usize,
}

impl ContractiveField<'_> {
    /// `Σ_i w_i Ĵ(c + t_i (y − c)) (y − c)`; fixed work: `Q` network calls.
    #[inline]
    pub fn eval<T: Real, const D: usize, const HMAX: usize>(
        &self,
        c: &[T; D],
        y: &[T; D],
    ) -> [T; D] {
        let mut v = [T::zero(); D];
        for k in 0..D {
            v[k] = y[k] - c[k];
        }
        let mut raw = [T::zero(); MAX_NET_OUT];
        let n_out = self.form.outputs(D);
        let mut g = [T::zero(); D];
        match self.source {
            JacobianSource::Constant(k) => {
                for (r, &w) in raw[..n_out].iter_mut().zip(k) {
                    *r = T::from_f32(w);
                }
                g = self.form.apply(&raw[..n_out], &v);
            }
            JacobianSource::Network(net) => {
                for i in 0..self.nodes_len {
                    let t = self.nodes[i];
                    let mut p = [T::zero(); D];
                    for k in 0..D {
                        p[k] = c[k] + v[k].scale(t);
                    }
                    net.eval::<T, HMAX>(&p, &mut raw[..n_out]);
                    let jv = self.form.apply(&raw[..n_out], &v);
                    let w = self.weights[i];
                    for k in 0..D {
                        g[k] += jv[k].scale(w);
                    }
                }
            }
        }
        g
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetric_part_is_below_minus_eps() {
        // Random raw outputs; the quadratic form vᵀĴv must be ≤ −ε‖v‖² (skew adds 0).
        let form = JacobianForm {
            eps: 0.3,
            skew: true,
            unconstrained: false,
        };
        let mut seed = 12345u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f64 / (1u32 << 24) as f64 * 2.0 - 1.0
        };
        for _ in 0..200 {
            let raw: [f64; 12] = core::array::from_fn(|_| 3.0 * rnd());
            let v: [f64; 3] = core::array::from_fn(|_| rnd());
            let jv = form.apply::<f64, 3>(&raw, &v);
            let q: f64 = (0..3).map(|k| v[k] * jv[k]).sum();
            let n2: f64 = v.iter().map(|x| x * x).sum();
            assert!(q <= -0.3 * n2 * (1.0 - 1e-6) + 1e-12, "{q} vs {n2}");
        }
    }
}
