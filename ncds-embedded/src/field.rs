//! The contractive field `g(y) = ẏ0 + Σ_i w_i Ĵ(c + t_i (y − c)) (y − c)`.
//!
//! `Ĵ = −(JᵀJ + εI) + (S − Sᵀ)`, where `J` (row-major `D × D`) and the strictly
//! upper triangle of `S` are the Jacobian network's outputs (or constant
//! parameters for the linear field). The symmetric part of every `Ĵ`, and of
//! the positive-weight quadrature sum, is `≼ −εI` whatever the parameters.
//!
//! `D` is the length of the slices passed in: nothing here is compiled per
//! dimension. Working memory comes from the caller ([`ContractiveField::scratch_len`]).

use crate::quadrature::MAX_NODES;
use crate::scratch::{padded, take};
use crate::{MlpView, Real};

/// The largest model dimension `D` any blob may have.
pub const MAX_DIM: usize = 64;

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

    /// `out = Ĵ v` for raw outputs `raw` (length [`Self::outputs`]);
    /// `tmp` holds `J v` (both `v.len()` long).
    #[inline(always)]
    pub fn apply<T: Real>(&self, raw: &[T], v: &[T], out: &mut [T], tmp: &mut [T]) {
        let d = v.len();
        let jv = if self.unconstrained {
            &mut *out
        } else {
            &mut *tmp
        };
        for (r, o) in jv.iter_mut().enumerate() {
            let mut acc = T::zero();
            for c in 0..d {
                acc += raw[r * d + c] * v[c];
            }
            *o = acc;
        }
        if self.unconstrained {
            return;
        }
        let jv = &*tmp;
        for (c, o) in out.iter_mut().enumerate() {
            let mut acc = v[c].scale(-self.eps);
            for r in 0..d {
                acc = acc - raw[r * d + c] * jv[r];
            }
            *o = acc;
        }
        if self.skew {
            let mut k = d * d;
            for i in 0..d {
                for j in (i + 1)..d {
                    let s = raw[k];
                    out[i] += s * v[j];
                    out[j] = out[j] - s * v[i];
                    k += 1;
                }
            }
        }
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
    /// Scratch scalars [`Self::eval`] needs at dimension `d` with up to
    /// `lanes` quadrature nodes per network evaluation.
    pub const fn scratch_len(&self, d: usize, lanes: usize) -> usize {
        let n_out = self.form.outputs(d);
        // v, then a group's points, raw outputs, one node's outputs, Ĵ v and J v.
        let group = padded(d * lanes) + padded(n_out * lanes) + padded(n_out) + 2 * padded(d);
        match self.source {
            JacobianSource::Constant(_) => 2 * padded(d) + padded(n_out),
            JacobianSource::Network(net) => padded(d) + group + net.scratch_len(lanes),
        }
    }

    /// `g = Σ_i w_i Ĵ(c + t_i (y − c)) (y − c)`; fixed work: `Q` network
    /// calls, evaluated `lanes` nodes at a time (8, 4 or 1; the result does
    /// not depend on it). `c`, `y`, `g` are `D` long; `scratch` is at least
    /// [`Self::scratch_len`]`(D, lanes)`.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn eval<T: Real>(&self, c: &[T], y: &[T], g: &mut [T], lanes: usize, scratch: &mut [T]) {
        let d = c.len();
        let mut rest = scratch;
        let v = take(&mut rest, d);
        for k in 0..d {
            v[k] = y[k] - c[k];
        }
        match self.source {
            JacobianSource::Constant(k) => {
                let n_out = self.form.outputs(d);
                let raw = take(&mut rest, n_out);
                for (r, &w) in raw.iter_mut().zip(k) {
                    *r = T::from_f32(w);
                }
                let tmp = take(&mut rest, d);
                self.form.apply(raw, v, g, tmp);
            }
            JacobianSource::Network(net) => {
                g.fill(T::zero());
                // Nodes in groups of 8, then 4, then singly; a group is one
                // batched network evaluation (see `MlpView::eval_lanes`),
                // bit-identical to node-by-node evaluation.
                let q = self.nodes_len;
                let mut i = 0;
                if lanes >= 8 {
                    while i + 8 <= q {
                        self.add_nodes::<T, 8>(&net, i, c, v, g, rest);
                        i += 8;
                    }
                }
                if lanes >= 4 {
                    while i + 4 <= q {
                        self.add_nodes::<T, 4>(&net, i, c, v, g, rest);
                        i += 4;
                    }
                }
                while i < q {
                    self.add_nodes::<T, 1>(&net, i, c, v, g, rest);
                    i += 1;
                }
            }
        }
    }

    /// Adds `Σ_{i ∈ first..first+NB} w_i Ĵ(c + t_i v) v` to `g`, in node order.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    fn add_nodes<T: Real, const NB: usize>(
        &self,
        net: &MlpView<'_>,
        first: usize,
        c: &[T],
        v: &[T],
        g: &mut [T],
        scratch: &mut [T],
    ) {
        let d = c.len();
        let n_out = self.form.outputs(d);
        let mut rest = scratch;
        let p = take(&mut rest, d * NB).as_chunks_mut::<NB>().0;
        for k in 0..d {
            for l in 0..NB {
                p[k][l] = c[k] + v[k].scale(self.nodes[first + l]);
            }
        }
        let raw = take(&mut rest, n_out * NB).as_chunks_mut::<NB>().0;
        let node = take(&mut rest, n_out);
        let jv = take(&mut rest, d);
        let tmp = take(&mut rest, d);
        net.eval_lanes::<T, NB>(p, raw, rest);
        for l in 0..NB {
            for (o, r) in node.iter_mut().zip(raw.iter()) {
                *o = r[l];
            }
            self.form.apply(node, v, jv, tmp);
            let w = self.weights[first + l];
            for k in 0..d {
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
            let (mut jv, mut tmp) = ([0.0f64; 3], [0.0f64; 3]);
            form.apply(&raw, &v, &mut jv, &mut tmp);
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
                let mut scratch = std::vec![0.0f32; field.scratch_len(3, 8)];
                let mut got = [0.0f32; 3];
                field.eval(&c, &y, &mut got, 8, &mut scratch);
                // Four lanes and one lane give the same bits.
                for lanes in [4, 1] {
                    let mut other = [0.0f32; 3];
                    field.eval(
                        &c,
                        &y,
                        &mut other,
                        lanes,
                        &mut scratch[..field.scratch_len(3, lanes)],
                    );
                    assert_eq!(
                        other.map(f32::to_bits),
                        got.map(f32::to_bits),
                        "lanes {lanes}"
                    );
                }
                let v: [f32; 3] = core::array::from_fn(|k| y[k] - c[k]);
                let mut want = [0.0f32; 3];
                for i in 0..q {
                    let p: [f32; 3] = core::array::from_fn(|k| c[k] + v[k] * field.nodes[i]);
                    let mut raw = [0.0f32; 12];
                    net.eval(&p, &mut raw[..n_out], &mut scratch);
                    let (mut jv, mut tmp) = ([0.0f32; 3], [0.0f32; 3]);
                    form.apply(&raw[..n_out], &v, &mut jv, &mut tmp);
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
