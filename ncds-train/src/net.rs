//! The trainable model: kind, parameters in blob order, loss and gradient.

use crate::field::{Field, FieldCache};
use crate::flow::{Flow, ForwardTape, PullTape};
use ncds_embedded::blob::{Header, ModelKind};
use ndarray::{Array1, Array2, ArrayView2, Axis};
use rand::Rng;

/// A model's structure (from its header) and where its parameters live.
#[derive(Clone, Debug)]
pub struct Net {
    /// The header the blob will carry.
    pub header: Header,
    /// The field.
    pub field: Field,
    /// The flow (metric kind).
    pub flow: Option<Flow>,
    /// Parameter ranges: field, kind extras (`x0`, `ẋ0`), flow.
    pub field_range: std::ops::Range<usize>,
    /// `x0` and `ẋ0` for kind `ncds`.
    pub extras_range: std::ops::Range<usize>,
    /// Total parameter count.
    pub len: usize,
}

impl Net {
    /// The model a header describes.
    pub fn new(header: Header) -> Self {
        let (nf, ne, nflow) = header.section_lens();
        let field = Field::new(&header);
        let flow = header
            .flow
            .as_ref()
            .map(|s| Flow::new(s, header.dim as usize, nf + ne));
        Self {
            field,
            flow,
            field_range: 0..nf,
            extras_range: nf..nf + ne,
            len: nf + ne + nflow,
            header,
        }
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.header.dim as usize
    }

    /// Initial parameters: Glorot-uniform hidden layers, a small output
    /// layer, identity flow (zero conditioner outputs), `x0 = 0`, `ẋ0 = 0`.
    pub fn init(&self, rng: &mut impl Rng) -> Vec<f64> {
        let mut p = vec![0.0; self.len];
        let mut glorot = |p: &mut [f64], fan_in: usize, fan_out: usize, gain: f64| {
            let a = gain * (6.0 / (fan_in + fan_out) as f64).sqrt();
            for x in p.iter_mut() {
                *x = if a > 0.0 { rng.gen_range(-a..a) } else { 0.0 };
            }
        };
        let mut init_mlp = |p: &mut [f64], s: &crate::nn::MlpShape, out_gain: f64| {
            let (i, h, o) = (s.inputs, s.hidden, s.outputs);
            let [w1, _, w2, _, w3, _] = s.blocks_mut(p);
            glorot(w1, i, h, 1.0);
            glorot(w2, h, h, 1.0);
            glorot(w3, h, o, out_gain);
        };
        match self.header.field {
            ncds_embedded::blob::FieldKind::Network => {
                let shape = self.field.net;
                init_mlp(&mut p[self.field_range.clone()], &shape, 0.5)
            }
            ncds_embedded::blob::FieldKind::Linear => {
                let d = self.dim();
                for r in 0..d {
                    p[self.field_range.start + r * d + r] = 1.0;
                }
            }
        }
        if let Some(flow) = &self.flow {
            for l in &flow.layers {
                init_mlp(&mut p[l.range.clone()], &l.net, 0.0);
            }
        }
        p
    }

    fn anchor_and_offset(&self, p: &[f64]) -> (Array1<f64>, Array1<f64>) {
        let d = self.dim();
        match self.header.kind {
            ModelKind::Ncds => {
                let e = &p[self.extras_range.clone()];
                (Array1::from(e[..d].to_vec()), Array1::from(e[d..].to_vec()))
            }
            _ => (Array1::zeros(d), Array1::zeros(d)),
        }
    }

    /// Velocities `f(x)` (model coordinates) for the rows of `x`.
    pub fn velocity(&self, p: &[f64], x: ArrayView2<f64>) -> Array2<f64> {
        let fp = &p[self.field_range.clone()];
        let (c, off) = self.anchor_and_offset(p);
        match &self.flow {
            None => self.field.forward(fp, c.view(), x).0 + &off,
            Some(flow) => {
                let d = self.dim();
                let (ystar, _) = flow.forward(p, Array2::zeros((1, d)).view());
                let (y, tape) = flow.forward(p, x);
                let (g, _) = self.latent_field(fp, ystar.row(0), y.view());
                flow.pullback(p, &tape, g.view()).0
            }
        }
    }

    /// The field in the flow's coordinates, anchored at `c = ψ(x*)`: the
    /// contractive field on all of `y`, or with the latent option on its
    /// first `d` coordinates, the rest decaying as `−k (y_n − c_n)`.
    fn latent_field(
        &self,
        fp: &[f64],
        c: ndarray::ArrayView1<f64>,
        y: ArrayView2<f64>,
    ) -> (Array2<f64>, FieldCache) {
        let Some(l) = self.header.latent else {
            return self.field.forward(fp, c, y);
        };
        let df = l.dim as usize;
        let k = l.decay as f64;
        let (gz, cache) = self.field.forward(
            fp,
            c.slice(ndarray::s![..df]),
            y.slice(ndarray::s![.., ..df]),
        );
        let mut g = Array2::zeros(y.dim());
        g.slice_mut(ndarray::s![.., ..df]).assign(&gz);
        let n = &y.slice(ndarray::s![.., df..]) - &c.slice(ndarray::s![df..]);
        g.slice_mut(ndarray::s![.., df..]).assign(&(n * -k));
        (g, cache)
    }

    /// Reverse pass of [`Self::latent_field`]: adds the field's parameter
    /// gradient into `grad`, returns `(ȳ, c̄)`.
    fn latent_field_backward(
        &self,
        fp: &[f64],
        cache: &FieldCache,
        gbar: ArrayView2<f64>,
        grad: &mut [f64],
    ) -> (Array2<f64>, Array1<f64>) {
        let Some(l) = self.header.latent else {
            return self.field.backward(fp, cache, gbar, grad);
        };
        let df = l.dim as usize;
        let k = l.decay as f64;
        let (yz, cz) = self
            .field
            .backward(fp, cache, gbar.slice(ndarray::s![.., ..df]), grad);
        let gn = gbar.slice(ndarray::s![.., df..]);
        let mut ybar = Array2::zeros(gbar.dim());
        ybar.slice_mut(ndarray::s![.., ..df]).assign(&yz);
        ybar.slice_mut(ndarray::s![.., df..]).assign(&(&gn * -k));
        let mut cbar = Array1::zeros(gbar.ncols());
        cbar.slice_mut(ndarray::s![..df]).assign(&cz);
        cbar.slice_mut(ndarray::s![df..])
            .assign(&(gn.sum_axis(Axis(0)) * k));
        (ybar, cbar)
    }

    /// The manifold term of a latent model, `(1/N) Σ ‖n(x_r) − n*‖²` over
    /// the rows of `x` (`n` the last `D − d` coordinates of `ψ`), and its
    /// gradient added into `grad` scaled by `weight`; 0 for other models.
    pub fn manifold_loss_and_grad(
        &self,
        p: &[f64],
        x: ArrayView2<f64>,
        weight: f64,
        grad: &mut [f64],
    ) -> f64 {
        let Some(m) = self.off_manifold(p, x) else {
            return 0.0;
        };
        let loss = m.offset.mapv(|e| e * e).sum() / m.rows;
        let ybar = m.offset * (2.0 * weight / m.rows);
        m.flow.backward_forward_only(p, &m.fwd, ybar.view(), grad);
        let sbar = -ybar.sum_axis(Axis(0)).insert_axis(Axis(0));
        m.flow.backward_forward_only(p, &m.star, sbar.view(), grad);
        loss
    }

    /// The manifold term measured in data space: `(1/N) Σ ‖J_ψ(x_r)⁻¹ (0,
    /// n(x_r) − n*)‖²`, the squared length in model coordinates of the
    /// step that takes `x_r` to the manifold to first order (`ψ⁻¹(z, n*) −
    /// x = −J_ψ⁻¹ (0, n − n*) + O(‖n − n*‖²)`), equal to the squared
    /// data-space velocity the decay adds at `x_r`, over `k²`. Unlike the
    /// flow-coordinate term it cannot be lowered by the flow shrinking the
    /// `n` directions. Gradient added into `grad` scaled by `weight`; 0 for
    /// other models.
    pub fn manifold_data_loss_and_grad(
        &self,
        p: &[f64],
        x: ArrayView2<f64>,
        weight: f64,
        grad: &mut [f64],
    ) -> f64 {
        let Some(m) = self.off_manifold(p, x) else {
            return 0.0;
        };
        let (flow, df) = (m.flow, m.latent);
        let (u, pull) = flow.pullback(p, &m.fwd, m.offset.view());
        let loss = u.mapv(|e| e * e).sum() / m.rows;
        let ubar = u * (2.0 * weight / m.rows);
        let mut cbar = Array1::<f64>::zeros(self.dim());
        flow.backward(
            p,
            &m.fwd,
            &pull,
            ubar.view(),
            |gbar| {
                // g = (0, y_n − c_n): ȳ = (0, ḡ_n), c̄ = −Σ (0, ḡ_n).
                let mut ybar = gbar.to_owned();
                ybar.slice_mut(ndarray::s![.., ..df]).fill(0.0);
                cbar -= &ybar.sum_axis(Axis(0));
                ybar
            },
            grad,
        );
        let cbar = cbar.insert_axis(Axis(0));
        flow.backward_forward_only(p, &m.star, cbar.view(), grad);
        loss
    }

    /// The rows of `x` in the flow's coordinates relative to the target,
    /// with their first `d` coordinates zeroed: `(0, n(x) − n*)`, and the
    /// tapes to differentiate them; `None` for other models and for no
    /// rows.
    fn off_manifold(&self, p: &[f64], x: ArrayView2<f64>) -> Option<OffManifold<'_>> {
        let (l, flow) = (self.header.latent?, self.flow.as_ref()?);
        if x.nrows() == 0 {
            return None;
        }
        let df = l.dim as usize;
        let (ystar, star) = flow.forward(p, Array2::zeros((1, self.dim())).view());
        let (y, fwd) = flow.forward(p, x);
        let mut offset = &y - &ystar.row(0);
        offset.slice_mut(ndarray::s![.., ..df]).fill(0.0);
        Some(OffManifold {
            flow,
            latent: df,
            rows: x.nrows() as f64,
            offset,
            star,
            fwd,
        })
    }

    /// Velocities `f(x)` for the rows of `x`, keeping what
    /// [`Self::velocity_backward`] needs.
    pub fn velocity_traced(&self, p: &[f64], x: ArrayView2<f64>) -> (Array2<f64>, VelocityTape) {
        let fp = &p[self.field_range.clone()];
        let (c, off) = self.anchor_and_offset(p);
        match &self.flow {
            None => {
                let (g, cache) = self.field.forward(fp, c.view(), x);
                (g + &off, VelocityTape::Field { cache })
            }
            Some(flow) => {
                let d = self.dim();
                let zero = Array2::zeros((1, d));
                let (ystar, star) = flow.forward(p, zero.view());
                let (y, fwd) = flow.forward(p, x);
                let (g, fcache) = self.latent_field(fp, ystar.row(0), y.view());
                let (u, pull) = flow.pullback(p, &fwd, g.view());
                (
                    u,
                    VelocityTape::Flow {
                        star,
                        fwd,
                        fcache,
                        pull,
                    },
                )
            }
        }
    }

    /// Reverse pass through `f` at the batch `tape` was taken at: adds the
    /// parameter gradient of `Σ ūᵀ f(x)` into `grad` and returns `x̄`.
    pub fn velocity_backward(
        &self,
        p: &[f64],
        tape: &VelocityTape,
        ubar: ArrayView2<f64>,
        grad: &mut [f64],
    ) -> Array2<f64> {
        let fr = self.field_range.clone();
        let d = self.dim();
        match (tape, &self.flow) {
            (VelocityTape::Field { cache }, None) => {
                let (xbar, cbar) = self
                    .field
                    .backward(&p[fr.clone()], cache, ubar, &mut grad[fr]);
                if self.header.kind == ModelKind::Ncds {
                    let e = self.extras_range.start;
                    let obar = ubar.sum_axis(Axis(0));
                    for k in 0..d {
                        grad[e + k] += cbar[k];
                        grad[e + d + k] += obar[k];
                    }
                }
                xbar
            }
            (
                VelocityTape::Flow {
                    star,
                    fwd,
                    fcache,
                    pull,
                },
                Some(flow),
            ) => {
                let mut field_grad = vec![0.0; fr.len()];
                let mut cbar_total = Array1::<f64>::zeros(d);
                let fp = &p[fr.clone()];
                let xbar = flow.backward(
                    p,
                    fwd,
                    pull,
                    ubar,
                    |gbar| {
                        let (ybar, cbar) =
                            self.latent_field_backward(fp, fcache, gbar, &mut field_grad);
                        cbar_total += &cbar;
                        ybar
                    },
                    grad,
                );
                for (g, f) in grad[fr].iter_mut().zip(&field_grad) {
                    *g += f;
                }
                let cbar2 = cbar_total.insert_axis(Axis(0));
                flow.backward_forward_only(p, star, cbar2.view(), grad);
                xbar
            }
            _ => unreachable!("a tape is only taken by the same model"),
        }
    }

    /// Mean squared velocity error `(1/N) Σ ‖f(x_n) − v_n‖²` and its
    /// gradient (added into `grad`, scaled by `weight`).
    pub fn loss_and_grad(
        &self,
        p: &[f64],
        x: ArrayView2<f64>,
        v: ArrayView2<f64>,
        weight: f64,
        grad: &mut [f64],
    ) -> f64 {
        let n = x.nrows() as f64;
        let (u, tape) = self.velocity_traced(p, x);
        let r = u - &v;
        let loss = r.mapv(|e| e * e).sum() / n;
        let ubar = r * (2.0 * weight / n);
        self.velocity_backward(p, &tape, ubar.view(), grad);
        loss
    }

    /// The rollout-window loss and its gradient (added into `grad`, scaled by
    /// `weight`): from each row of `x0`, `L` explicit Euler steps
    /// `x̂_{k+1} = x̂_k + h_k f(x̂_k)` (`h` is `N × L`), each compared with the
    /// demo's sample `targets[k]` as the mean velocity error since the
    /// window's start, `(x̂_{k+1} − x_{k+1}) / (h_0 + … + h_k)`; the loss is
    /// the mean of its squared norm over rows and steps. With `L = 1` it is
    /// the one-step loss. Back-propagated through the whole window.
    pub fn window_loss_and_grad(
        &self,
        p: &[f64],
        x0: ArrayView2<f64>,
        targets: &[Array2<f64>],
        h: ArrayView2<f64>,
        weight: f64,
        grad: &mut [f64],
    ) -> f64 {
        let (n, steps) = (x0.nrows(), targets.len());
        let scale = 1.0 / (n * steps) as f64;
        let mut x = x0.to_owned();
        let mut tau = Array1::<f64>::zeros(n);
        let mut tapes = Vec::with_capacity(steps);
        let mut residuals = Vec::with_capacity(steps);
        let mut loss = 0.0;
        for (k, target) in targets.iter().enumerate() {
            let (u, tape) = self.velocity_traced(p, x.view());
            let hk = h.column(k);
            tau += &hk;
            let step = &u * &hk.insert_axis(Axis(1));
            x += &step;
            let r = (&x - target) / &tau.view().insert_axis(Axis(1));
            loss += r.mapv(|e| e * e).sum() * scale;
            tapes.push(tape);
            residuals.push(r);
        }
        let mut xbar = Array2::<f64>::zeros(x.dim());
        for k in (0..steps).rev() {
            let inv_tau = tau.mapv(|t| 1.0 / t);
            xbar +=
                &(&residuals[k] * &inv_tau.view().insert_axis(Axis(1)) * (2.0 * weight * scale));
            let ubar = &xbar * &h.column(k).insert_axis(Axis(1));
            let xf = self.velocity_backward(p, &tapes[k], ubar.view(), grad);
            xbar += &xf;
            tau -= &h.column(k);
        }
        loss
    }
}

/// A batch's offsets from the manifold in the flow's coordinates
/// ([`Net::off_manifold`]).
struct OffManifold<'a> {
    flow: &'a Flow,
    /// The latent size `d`.
    latent: usize,
    /// The batch's row count.
    rows: f64,
    /// `(0, n(x) − n*)` per row.
    offset: Array2<f64>,
    /// The flow's tape at `x*`.
    star: ForwardTape,
    /// The flow's tape at the rows.
    fwd: ForwardTape,
}

/// What [`Net::velocity_backward`] needs of a batch.
pub enum VelocityTape {
    /// `ncds` and `anchored`: the field's cache.
    Field {
        /// Field cache.
        cache: FieldCache,
    },
    /// `metric`: both flow passes (at `x*` and at `x`), the field and the pullback.
    Flow {
        /// Flow at `x*`.
        star: ForwardTape,
        /// Flow at `x`.
        fwd: ForwardTape,
        /// Field at `ψ(x)`.
        fcache: FieldCache,
        /// Pullback.
        pull: PullTape,
    },
}
