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
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn eval<T: Real, const D: usize, const HMAX: usize>(
        &self,
        c: &[T; D],
        y: &[T; D],
    ) -> [T; D] {
        let mut v = [T::zero(); D];
        for k in 0..D {
            v[k] = y[k] - c[k];
        }
        let mut g = [T::zero(); D];
        match self.source {
            JacobianSource::Constant(k) => {
                let n_out = self.form.outputs(D);
                let mut raw = [[[T::zero(); D]; D]; 2];
                let raw = raw.as_flattened_mut().as_flattened_mut();
                for (r, &w) in raw[..n_out].iter_mut().zip(k) {
                    *r = T::from_f32(w);
                }
                g = self.form.apply(&raw[..n_out], &v);
            }
            JacobianSource::Network(net) => {
                // Nodes in groups of 8, then 4, then singly; a group is one
                // batched network evaluation (see `MlpView::eval_lanes`),
                // bit-identical to node-by-node evaluation.
                let q = self.nodes_len;
                let mut i = 0;
                if T::BATCH_NODES {
                    while i + 8 <= q {
                        self.add_nodes::<T, D, HMAX, 8>(&net, i, c, &v, &mut g);
                        i += 8;
                    }
                    while i + 4 <= q {
                        self.add_nodes::<T, D, HMAX, 4>(&net, i, c, &v, &mut g);
                        i += 4;
                    }
                }
                while i < q {
                    self.add_nodes::<T, D, HMAX, 1>(&net, i, c, &v, &mut g);
                    i += 1;
                }
            }
        }
        g
    }

    /// Adds `Σ_{i ∈ first..first+NB} w_i Ĵ(c + t_i v) v` to `g`, in node order.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    fn add_nodes<T: Real, const D: usize, const HMAX: usize, const NB: usize>(
        &self,
        net: &MlpView<'_>,
        first: usize,
        c: &[T; D],
        v: &[T; D],
        g: &mut [T; D],
    ) {
        let n_out = self.form.outputs(D);
        let mut p = [[T::zero(); NB]; D];
        for k in 0..D {
            for l in 0..NB {
                p[k][l] = c[k] + v[k].scale(self.nodes[first + l]);
            }
        }
        // Output scratch sized by `D` (`2 D² ≥ D² + D(D−1)/2`), not `MAX_DIM`:
        // it is zero-filled on every call.
        let mut raw = [[[[T::zero(); NB]; D]; D]; 2];
        let raw = raw.as_flattened_mut().as_flattened_mut();
        net.eval_lanes::<T, HMAX, NB>(&p, &mut raw[..n_out]);
        for l in 0..NB {
            let mut node = [[[T::zero(); D]; D]; 2];
            let node = node.as_flattened_mut().as_flattened_mut();
            for (o, r) in node[..n_out].iter_mut().zip(&raw[..n_out]) {
                *o = r[l];
            }
            let jv = self.form.apply(&node[..n_out], v);
            let w = self.weights[first + l];
            for k in 0..D {
                g[k] += jv[k].scale(w);
            }
        }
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
        let mut rng = crate::TestRng::new(12345);
        let mut rnd = || rng.next_f32() as f64;
        for _ in 0..200 {
            let raw: [f64; 12] = core::array::from_fn(|_| 3.0 * rnd());
            let v: [f64; 3] = core::array::from_fn(|_| rnd());
            let jv = form.apply::<f64, 3>(&raw, &v);
            let q: f64 = (0..3).map(|k| v[k] * jv[k]).sum();
            let n2: f64 = v.iter().map(|x| x * x).sum();
            assert!(q <= -0.3 * n2 * (1.0 - 1e-6) + 1e-12, "{q} vs {n2}");
        }
    }
    #[test]
    fn batched_nodes_equal_node_by_node_bit_for_bit() {
        use crate::mlp::mlp_param_count;
        use crate::quadrature::GaussLegendre;
        let mut rng = crate::TestRng::new(99);
        let mut next = || rng.next_f32();
        for (skew, unconstrained) in [(false, false), (true, false), (false, true)] {
            let form = JacobianForm {
                eps: 0.5,
                skew,
                unconstrained,
            };
            let n_out = form.outputs(3);
            let params: std::vec::Vec<f32> = (0..mlp_param_count(3, 19, n_out))
                .map(|_| 0.5 * next())
                .collect();
            let net = MlpView::from_slice(&params, 3, 19, n_out, crate::Activation::Tanh).unwrap();
            // 1, 4, 8 and mixed group sizes (13 = 8 + 4 + 1, 7 = 4 + 1 + 1 + 1).
            for q in [1usize, 3, 4, 7, 8, 13, 16, 32] {
                let rule = GaussLegendre::new(q).unwrap();
                let mut field = ContractiveField {
                    source: JacobianSource::Network(net),
                    form,
                    nodes: [0.0; MAX_NODES],
                    weights: [0.0; MAX_NODES],
                    nodes_len: q,
                };
                for i in 0..q {
                    field.nodes[i] = rule.nodes[i] as f32;
                    field.weights[i] = rule.weights[i] as f32;
                }
                let c = [0.1f32, -0.2, 0.3];
                let y = [next(), next(), next()];
                let got = field.eval::<f32, 3, 32>(&c, &y);
                let v: [f32; 3] = core::array::from_fn(|k| y[k] - c[k]);
                let mut want = [0.0f32; 3];
                for i in 0..q {
                    let p: [f32; 3] = core::array::from_fn(|k| c[k] + v[k] * field.nodes[i]);
                    let mut raw = [0.0f32; MAX_NET_OUT];
                    net.eval::<f32, 32>(&p, &mut raw[..n_out]);
                    let jv = form.apply(&raw[..n_out], &v);
                    for k in 0..3 {
                        want[k] += jv[k] * field.weights[i];
                    }
                }
                for k in 0..3 {
                    assert_eq!(
                        got[k].to_bits(),
                        want[k].to_bits(),
                        "skew {skew} q {q} k {k}"
                    );
                }
            }
        }
    }
}
