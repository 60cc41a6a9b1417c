//! The contractive field `g(y) = Σ_i w_i Ĵ(c + t_i (y − c)) (y − c)`, batched,
//! with its reverse pass (runtime `D`, `f64`).

use crate::nn::{Cache, MlpShape};
use ncds_embedded::blob::{FieldKind, Header};
use ncds_embedded::quadrature::GaussLegendre;
use ncds_embedded::JacobianForm;
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};

/// `Ĵ v` for one raw output row (runtime-`D` twin of the embedded `apply`).
pub fn jhat_apply(form: &JacobianForm, raw: &[f64], v: &[f64], out: &mut [f64]) {
    let d = v.len();
    let mut jv = vec![0.0; d];
    for r in 0..d {
        jv[r] = (0..d).map(|c| raw[r * d + c] * v[c]).sum();
    }
    if form.unconstrained {
        out.copy_from_slice(&jv);
        return;
    }
    let eps = form.eps as f64;
    for c in 0..d {
        out[c] = -eps * v[c] - (0..d).map(|r| raw[r * d + c] * jv[r]).sum::<f64>();
    }
    if form.skew {
        let mut k = d * d;
        for i in 0..d {
            for j in (i + 1)..d {
                out[i] += raw[k] * v[j];
                out[j] -= raw[k] * v[i];
                k += 1;
            }
        }
    }
}

/// Reverse of [`jhat_apply`]: given `r̄`, adds into `raw̄` and `v̄`.
pub fn jhat_apply_back(
    form: &JacobianForm,
    raw: &[f64],
    v: &[f64],
    rbar: &[f64],
    rawbar: &mut [f64],
    vbar: &mut [f64],
) {
    let d = v.len();
    let jv: Vec<f64> = (0..d)
        .map(|r| (0..d).map(|c| raw[r * d + c] * v[c]).sum())
        .collect();
    // ū = adjoint of jv.
    let mut ubar = vec![0.0; d];
    if form.unconstrained {
        ubar.copy_from_slice(rbar);
    } else {
        let eps = form.eps as f64;
        for c in 0..d {
            vbar[c] -= eps * rbar[c];
            for r in 0..d {
                // out_c −= raw[r,c] jv_r
                rawbar[r * d + c] -= jv[r] * rbar[c];
                ubar[r] -= raw[r * d + c] * rbar[c];
            }
        }
        if form.skew {
            let mut k = d * d;
            for i in 0..d {
                for j in (i + 1)..d {
                    rawbar[k] += rbar[i] * v[j] - rbar[j] * v[i];
                    vbar[j] += raw[k] * rbar[i];
                    vbar[i] -= raw[k] * rbar[j];
                    k += 1;
                }
            }
        }
    }
    for r in 0..d {
        for c in 0..d {
            rawbar[r * d + c] += ubar[r] * v[c];
            vbar[c] += raw[r * d + c] * ubar[r];
        }
    }
}

/// What the field's reverse pass needs.
pub struct FieldCache {
    v: Array2<f64>,
    raw: Array2<f64>,
    net: Option<Cache>,
}

/// The field of a model, for training.
#[derive(Clone, Debug)]
pub struct Field {
    /// Jacobian form.
    pub form: JacobianForm,
    /// Source of `J`.
    pub kind: FieldKind,
    /// Network shape (network fields).
    pub net: MlpShape,
    /// Quadrature.
    pub rule: GaussLegendre,
    /// Dimension.
    pub dim: usize,
}

impl Field {
    /// The field described by a header.
    pub fn new(h: &Header) -> Self {
        let d = h.field_dim();
        let form = h.form();
        Self {
            form,
            kind: h.field,
            net: MlpShape {
                inputs: d,
                hidden: h.hidden as usize,
                outputs: form.outputs(d),
                activation: h.activation,
            },
            rule: GaussLegendre::new(h.quadrature as usize).expect("quadrature validated"),
            dim: d,
        }
    }

    fn nodes(&self) -> usize {
        match self.kind {
            FieldKind::Network => self.rule.len,
            FieldKind::Linear => 1,
        }
    }

    /// `g(y)` for each row of `y`, anchored at `c`.
    pub fn forward(
        &self,
        p: &[f64],
        c: ArrayView1<f64>,
        y: ArrayView2<f64>,
    ) -> (Array2<f64>, FieldCache) {
        let (n, d, q) = (y.nrows(), self.dim, self.nodes());
        let v = &y - &c;
        let (raw, net) = match self.kind {
            FieldKind::Network => {
                let mut pts = Array2::zeros((n * q, d));
                for r in 0..n {
                    for i in 0..q {
                        let t = self.rule.nodes[i];
                        for k in 0..d {
                            pts[[r * q + i, k]] = c[k] + t * v[[r, k]];
                        }
                    }
                }
                let (raw, cache) = self.net.forward(p, pts.view());
                (raw, Some(cache))
            }
            FieldKind::Linear => (Array2::from_shape_fn((n, p.len()), |(_, j)| p[j]), None),
        };
        let mut g = Array2::zeros((n, d));
        let mut jv = vec![0.0; d];
        for r in 0..n {
            let vr = v.row(r).to_vec();
            for i in 0..q {
                let w = if q == 1 && self.kind == FieldKind::Linear {
                    1.0
                } else {
                    self.rule.weights[i]
                };
                jhat_apply(
                    &self.form,
                    raw.row(r * q + i).as_slice().expect("row"),
                    &vr,
                    &mut jv,
                );
                for k in 0..d {
                    g[[r, k]] += w * jv[k];
                }
            }
        }
        (g, FieldCache { v, raw, net })
    }

    /// Reverse pass: adds parameter gradients, returns `(ȳ, c̄)`.
    pub fn backward(
        &self,
        p: &[f64],
        cache: &FieldCache,
        gbar: ArrayView2<f64>,
        grad: &mut [f64],
    ) -> (Array2<f64>, Array1<f64>) {
        let (n, d, q) = (gbar.nrows(), self.dim, self.nodes());
        let mut rawbar = Array2::zeros(cache.raw.dim());
        let mut vbar = Array2::zeros((n, d));
        let linear = self.kind == FieldKind::Linear;
        for r in 0..n {
            let vr = cache.v.row(r).to_vec();
            let mut vb = vec![0.0; d];
            for i in 0..q {
                let w = if linear { 1.0 } else { self.rule.weights[i] };
                let rb: Vec<f64> = gbar.row(r).iter().map(|x| w * x).collect();
                let row = r * q + i;
                let mut rawb = rawbar.row_mut(row);
                jhat_apply_back(
                    &self.form,
                    cache.raw.row(row).as_slice().expect("row"),
                    &vr,
                    &rb,
                    rawb.as_slice_mut().expect("row"),
                    &mut vb,
                );
            }
            for k in 0..d {
                vbar[[r, k]] += vb[k];
            }
        }
        let mut cbar = Array1::zeros(d);
        match (&cache.net, self.kind) {
            (Some(net_cache), FieldKind::Network) => {
                let pbar = self.net.backward(p, net_cache, rawbar.view(), Some(grad));
                for r in 0..n {
                    for i in 0..q {
                        let t = self.rule.nodes[i];
                        for k in 0..d {
                            let pb = pbar[[r * q + i, k]];
                            vbar[[r, k]] += t * pb;
                            cbar[k] += pb;
                        }
                    }
                }
            }
            _ => {
                let s = rawbar.sum_axis(Axis(0));
                for (g, x) in grad.iter_mut().zip(s.iter()) {
                    *g += x;
                }
            }
        }
        // v = y − c
        cbar -= &vbar.sum_axis(Axis(0));
        (vbar, cbar)
    }
}
