//! The coupling flow `ψ` for training: forward, the velocity pullback
//! `J_ψ⁻¹ w`, and the reverse pass through both (batched, `f64`).
//!
//! Same maps as `ncds_embedded::flow`, affine or spline couplings; the
//! pullback needs each conditioner's JVP, so its reverse pass is a
//! forward-over-reverse through the conditioners (and, for splines, a
//! Hessian-vector product of each spline, [`crate::spline_coupling`]).

use crate::nn::{gather_cols, scatter_add_cols, Cache, MlpShape, TangentCache};
use crate::spline_coupling::{self as sc, SplineShape};
use ncds_embedded::blob::{Coupling, FlowSpec};
use ncds_embedded::flow::in_conditioning_set;
use ncds_embedded::Activation;
use ndarray::{Array2, ArrayView2};
use std::ops::Range;

/// One coupling layer's shape and index sets.
#[derive(Clone, Debug)]
pub struct Layer {
    /// Conditioner shape.
    pub net: MlpShape,
    /// Conditioning coordinates `A`.
    pub a: Vec<usize>,
    /// Transformed coordinates `B`.
    pub b: Vec<usize>,
    /// Parameter range in the flat parameter vector.
    pub range: Range<usize>,
}

/// The flow.
#[derive(Clone, Debug)]
pub struct Flow {
    /// Layers in application order.
    pub layers: Vec<Layer>,
    /// Log-scale bound.
    pub max_log_scale: f64,
    /// The spline of spline couplings (`None`: affine).
    pub spline: Option<SplineShape>,
}

/// Per-layer forward quantities.
pub struct LayerState {
    z_in: Array2<f64>,
    /// Affine: the bounded log-scales, `N × |B|` (spline: empty).
    s: Array2<f64>,
    /// The slope `∂b'/∂b` (`e^s`, or `g'(b)`), `N × |B|`.
    es: Array2<f64>,
    /// Spline: the conditioner's raw outputs, `N × P|B|` (affine: empty).
    raw: Array2<f64>,
    cache: Cache,
}

/// What the reverse pass through the forward map needs.
pub struct ForwardTape {
    layers: Vec<LayerState>,
}

/// Per-layer pullback quantities.
pub struct PullState {
    /// Tangent at the layer's output side (input of the pullback step).
    w_out: Array2<f64>,
    /// Conditioner tangent outputs `(ds_raw, dt)`.
    d_o: Array2<f64>,
    /// The conditioner's tangent at the forward pass's input.
    tangent: TangentCache,
    /// Spline: the step's result at the transformed coordinates, `N × |B|`.
    u: Array2<f64>,
}

/// What the reverse pass through the pullback needs (layers in pullback order).
pub struct PullTape {
    steps: Vec<PullState>,
}

impl Flow {
    /// The flow of `spec` for dimension `d`, parameters starting at `offset`.
    pub fn new(spec: &FlowSpec, d: usize, offset: usize) -> Self {
        let mut at = offset;
        let per = spec.coupling.raw_per_coordinate();
        let layers = (0..spec.layers as usize)
            .map(|k| {
                let a: Vec<usize> = (0..d).filter(|&i| in_conditioning_set(k, i, d)).collect();
                let b: Vec<usize> = (0..d).filter(|&i| !in_conditioning_set(k, i, d)).collect();
                let net = MlpShape {
                    inputs: a.len(),
                    hidden: spec.hidden as usize,
                    outputs: per * b.len(),
                    activation: Activation::Tanh,
                };
                let range = at..at + net.param_count();
                at = range.end;
                Layer { net, a, b, range }
            })
            .collect();
        let spline = match spec.coupling {
            Coupling::Affine => None,
            Coupling::Spline { bins, bound } => Some(SplineShape {
                bins: bins as usize,
                bound,
            }),
        };
        Self {
            layers,
            max_log_scale: spec.max_log_scale as f64,
            spline,
        }
    }

    /// `y = ψ(x)` row-wise.
    pub fn forward(&self, p: &[f64], x: ArrayView2<f64>) -> (Array2<f64>, ForwardTape) {
        let m = self.max_log_scale;
        let mut z = x.to_owned();
        let mut states = Vec::with_capacity(self.layers.len());
        for l in &self.layers {
            let a = gather_cols(z.view(), &l.a);
            let (o, cache) = l.net.forward(&p[l.range.clone()], a.view());
            let nb = l.b.len();
            let z_in = z.clone();
            if let Some(shape) = self.spline {
                let pr = shape.raw_len();
                let mut es = Array2::zeros((z.nrows(), nb));
                for r in 0..z.nrows() {
                    for (j, &i) in l.b.iter().enumerate() {
                        let raw = row_part(&o, r, j * pr..(j + 1) * pr);
                        let (y, gb) = sc::forward(shape, raw, z_in[[r, i]]);
                        z[[r, i]] = y;
                        es[[r, j]] = gb;
                    }
                }
                states.push(LayerState {
                    z_in,
                    s: Array2::zeros((0, 0)),
                    es,
                    raw: o,
                    cache,
                });
                continue;
            }
            let s = Array2::from_shape_fn((z.nrows(), nb), |(r, j)| m * (o[[r, j]] / m).tanh());
            let es = s.mapv(f64::exp);
            for r in 0..z.nrows() {
                for (j, &i) in l.b.iter().enumerate() {
                    z[[r, i]] = z_in[[r, i]] * es[[r, j]] + o[[r, nb + j]];
                }
            }
            states.push(LayerState {
                z_in,
                s,
                es,
                raw: Array2::zeros((0, 0)),
                cache,
            });
        }
        (z, ForwardTape { layers: states })
    }

    /// `u = J_ψ(x)⁻¹ w` row-wise, using the forward tape at `x`.
    pub fn pullback(
        &self,
        p: &[f64],
        tape: &ForwardTape,
        w: ArrayView2<f64>,
    ) -> (Array2<f64>, PullTape) {
        let m = self.max_log_scale;
        let mut w = w.to_owned();
        let mut steps = Vec::with_capacity(self.layers.len());
        for (l, st) in self.layers.iter().zip(&tape.layers).rev() {
            // The conditioner's input is the forward pass's, so its cache
            // serves: only the tangent is new.
            let da = gather_cols(w.view(), &l.a);
            let (d_o, tangent) = l.net.tangent(&p[l.range.clone()], &st.cache, da.view());
            let w_out = w.clone();
            let nb = l.b.len();
            if let Some(shape) = self.spline {
                // g'(b) u + ∂g/∂θ · δθ = w.
                let pr = shape.raw_len();
                let mut u = Array2::zeros((w.nrows(), nb));
                for r in 0..w.nrows() {
                    for (j, &i) in l.b.iter().enumerate() {
                        let cols = j * pr..(j + 1) * pr;
                        let raw = row_part(&st.raw, r, cols.clone());
                        let d_raw = row_part(&d_o, r, cols);
                        let phi = sc::jvp(shape, raw, d_raw, st.z_in[[r, i]]);
                        u[[r, j]] = (w_out[[r, i]] - phi) / st.es[[r, j]];
                        w[[r, i]] = u[[r, j]];
                    }
                }
                steps.push(PullState {
                    w_out,
                    d_o,
                    tangent,
                    u,
                });
                continue;
            }
            for r in 0..w.nrows() {
                for (j, &i) in l.b.iter().enumerate() {
                    let rr = st.s[[r, j]] / m;
                    let ds = d_o[[r, j]] * (1.0 - rr * rr);
                    let es = st.es[[r, j]];
                    w[[r, i]] = (w_out[[r, i]] - st.z_in[[r, i]] * es * ds - d_o[[r, nb + j]]) / es;
                }
            }
            steps.push(PullState {
                w_out,
                d_o,
                tangent,
                u: Array2::zeros((0, 0)),
            });
        }
        (w, PullTape { steps })
    }

    /// Reverse pass through pullback and forward map together.
    ///
    /// `ubar` is the adjoint of the pullback's output, `ybar_extra` any
    /// adjoint of `ψ(x)` from elsewhere, and `wbar_from` turns the adjoint of
    /// the pullback's input `w = g(ψ(x))` into an extra adjoint of `ψ(x)`
    /// (the field's reverse pass). Adds parameter gradients and returns `x̄`.
    pub fn backward(
        &self,
        p: &[f64],
        fwd: &ForwardTape,
        pull: &PullTape,
        ubar: ArrayView2<f64>,
        mut wbar_to_ybar: impl FnMut(ArrayView2<f64>) -> Array2<f64>,
        grad: &mut [f64],
    ) -> Array2<f64> {
        let m = self.max_log_scale;
        let k_layers = self.layers.len();
        let n = ubar.nrows();
        // Per-layer partial adjoints from the pullback: b̄, s̄, and the
        // conditioner's tangent-output adjoint.
        let mut bbar: Vec<Array2<f64>> = Vec::with_capacity(k_layers);
        let mut sbar: Vec<Array2<f64>> = Vec::with_capacity(k_layers);
        let mut dobar: Vec<Array2<f64>> = Vec::with_capacity(k_layers);
        // Spline layers: ∂g/∂θ per row and raw output, for the forward map's adjoint.
        let mut gtheta: Vec<Option<Array2<f64>>> = Vec::with_capacity(k_layers);
        // Pullback steps were taken for layers K−1 … 0; reverse them: 0 … K−1.
        let mut wbar = ubar.to_owned();
        for (idx, step) in pull.steps.iter().enumerate().rev() {
            let layer_index = k_layers - 1 - idx;
            let l = &self.layers[layer_index];
            let st = &fwd.layers[layer_index];
            let nb = l.b.len();
            let mut wbar_in = wbar.clone();
            let (bb, sb, dob) = if let Some(shape) = self.spline {
                // u = (w − ∂g/∂θ · δθ) / g'(b): ū/g' to w, −ū ∂g/∂θ / g' to
                // δθ, and −ū ∇(Dg · (u, δθ)) / g' to (b, θ).
                let pr = shape.raw_len();
                let mut bb = Array2::zeros((n, nb));
                let mut thb = Array2::zeros((n, pr * nb));
                let mut dob = Array2::zeros((n, pr * nb));
                let mut gth = Array2::zeros((n, pr * nb));
                let (mut grad, mut hv) = (vec![0.0; 1 + pr], vec![0.0; 1 + pr]);
                for r in 0..n {
                    for (j, &i) in l.b.iter().enumerate() {
                        let q = wbar[[r, i]];
                        let gb = st.es[[r, j]];
                        let cols = j * pr..(j + 1) * pr;
                        let raw = row_part(&st.raw, r, cols.clone());
                        let d_raw = row_part(&step.d_o, r, cols);
                        sc::second_order(
                            shape,
                            raw,
                            d_raw,
                            st.z_in[[r, i]],
                            step.u[[r, j]],
                            &mut grad,
                            &mut hv,
                        );
                        wbar_in[[r, i]] = q / gb;
                        bb[[r, j]] = -q * hv[0] / gb;
                        for m in 0..pr {
                            thb[[r, j * pr + m]] = -q * hv[1 + m] / gb;
                            dob[[r, j * pr + m]] = -q * grad[1 + m] / gb;
                            gth[[r, j * pr + m]] = grad[1 + m];
                        }
                    }
                }
                gtheta.push(Some(gth));
                (bb, thb, dob)
            } else {
                let mut bb = Array2::zeros((n, nb));
                let mut sb = Array2::zeros((n, nb));
                let mut dob = Array2::zeros((n, 2 * nb));
                for r in 0..n {
                    for (j, &i) in l.b.iter().enumerate() {
                        let q = wbar[[r, i]];
                        let rr = st.s[[r, j]] / m;
                        let g = 1.0 - rr * rr;
                        let dsr = step.d_o[[r, j]];
                        let ds = dsr * g;
                        let dt = step.d_o[[r, nb + j]];
                        let es = st.es[[r, j]];
                        let b = st.z_in[[r, i]];
                        let wb = step.w_out[[r, i]];
                        wbar_in[[r, i]] = q / es;
                        bb[[r, j]] = -ds * q;
                        let dsbar = -b * q;
                        dob[[r, j]] = dsbar * g;
                        dob[[r, nb + j]] = -q / es;
                        sb[[r, j]] = dsbar * (-2.0 * rr * dsr) / m - (wb - dt) / es * q;
                    }
                }
                gtheta.push(None);
                (bb, sb, dob)
            };
            // δa feeds the conditioner's JVP: add J_condᵀ · d_ō.
            let dabar = l
                .net
                .backward(&p[l.range.clone()], &st.cache, dob.view(), None);
            scatter_add_cols(&mut wbar_in, &l.a, dabar.view());
            wbar = wbar_in;
            bbar.push(bb);
            sbar.push(sb);
            dobar.push(dob);
        }
        // bbar etc. are now indexed by layer (0 … K−1). `wbar` is ḡ.
        let mut zbar = wbar_to_ybar(wbar.view());
        for (k, l) in self.layers.iter().enumerate().rev() {
            let step = &pull.steps[k_layers - 1 - k];
            let extra = Some((&bbar[k], &sbar[k]));
            let (mut zbar_in, obar) = match &gtheta[k] {
                Some(gth) => spline_layer_adjoint(l, &fwd.layers[k], &zbar, gth, extra),
                None => self.layer_adjoint(l, &fwd.layers[k], &zbar, extra),
            };
            let (abar, _) = l.net.backward_tangent(
                &p[l.range.clone()],
                &fwd.layers[k].cache,
                &step.tangent,
                obar.view(),
                dobar[k].view(),
                &mut grad[l.range.clone()],
            );
            scatter_add_cols(&mut zbar_in, &l.a, abar.view());
            zbar = zbar_in;
        }
        zbar
    }

    /// Reverse pass through the forward map alone (for `ψ(x*)`).
    pub fn backward_forward_only(
        &self,
        p: &[f64],
        fwd: &ForwardTape,
        ybar: ArrayView2<f64>,
        grad: &mut [f64],
    ) -> Array2<f64> {
        let mut zbar = ybar.to_owned();
        for (k, l) in self.layers.iter().enumerate().rev() {
            let st = &fwd.layers[k];
            let (mut zbar_in, obar) = match self.spline {
                Some(shape) => {
                    let gth = spline_gradients(shape, l, st);
                    spline_layer_adjoint(l, st, &zbar, &gth, None)
                }
                None => self.layer_adjoint(l, st, &zbar, None),
            };
            let abar = l.net.backward(
                &p[l.range.clone()],
                &st.cache,
                obar.view(),
                Some(&mut grad[l.range.clone()]),
            );
            scatter_add_cols(&mut zbar_in, &l.a, abar.view());
            zbar = zbar_in;
        }
        zbar
    }

    /// Adjoint through one layer's map `b' = b ⊙ e^s + t`: from `z̄` at its
    /// output, returns `z̄` at its input (without the conditioner's share,
    /// which the caller adds) and the adjoint of the conditioner's raw
    /// outputs `(s_raw, t)`. `extra` holds partial adjoints of `b` and `s`
    /// from elsewhere (the pullback), added in.
    fn layer_adjoint(
        &self,
        l: &Layer,
        st: &LayerState,
        zbar: &Array2<f64>,
        extra: Option<(&Array2<f64>, &Array2<f64>)>,
    ) -> (Array2<f64>, Array2<f64>) {
        let m = self.max_log_scale;
        let n = zbar.nrows();
        let nb = l.b.len();
        let mut obar = Array2::zeros((n, 2 * nb));
        let mut zbar_in = zbar.clone();
        for r in 0..n {
            for (j, &i) in l.b.iter().enumerate() {
                let q = zbar[[r, i]];
                let es = st.es[[r, j]];
                let rr = st.s[[r, j]] / m;
                let (b_extra, s_extra) =
                    extra.map_or((0.0, 0.0), |(bb, sb)| (bb[[r, j]], sb[[r, j]]));
                zbar_in[[r, i]] = q * es + b_extra;
                obar[[r, j]] = (q * st.z_in[[r, i]] * es + s_extra) * (1.0 - rr * rr);
                obar[[r, nb + j]] = q;
            }
        }
        (zbar_in, obar)
    }
}

/// Columns `cols` of row `r` of a row-major matrix, borrowed (a spline's
/// raw outputs or their tangents, without a copy per coordinate).
fn row_part(a: &Array2<f64>, r: usize, cols: Range<usize>) -> &[f64] {
    let width = a.ncols();
    let all = a.as_slice().expect("row-major network outputs");
    &all[r * width + cols.start..r * width + cols.end]
}

/// `∂g/∂θ` of a spline layer's map at every row and raw output, `N × P|B|`.
fn spline_gradients(shape: SplineShape, l: &Layer, st: &LayerState) -> Array2<f64> {
    let pr = shape.raw_len();
    let n = st.z_in.nrows();
    let mut gth = Array2::zeros((n, pr * l.b.len()));
    for r in 0..n {
        for (j, &i) in l.b.iter().enumerate() {
            let cols = j * pr..(j + 1) * pr;
            let grad = sc::gradient(shape, row_part(&st.raw, r, cols), st.z_in[[r, i]]);
            for m in 0..pr {
                gth[[r, j * pr + m]] = grad[1 + m];
            }
        }
    }
    gth
}

/// Adjoint through one spline layer's map `b' = g(b; θ)`, as
/// [`Flow::layer_adjoint`] for affine layers: `gtheta` is `∂g/∂θ`
/// ([`spline_gradients`]), `extra` partial adjoints of `b` and `θ` from the
/// pullback.
fn spline_layer_adjoint(
    l: &Layer,
    st: &LayerState,
    zbar: &Array2<f64>,
    gtheta: &Array2<f64>,
    extra: Option<(&Array2<f64>, &Array2<f64>)>,
) -> (Array2<f64>, Array2<f64>) {
    let n = zbar.nrows();
    let nb = l.b.len();
    let pr = gtheta.ncols() / nb.max(1);
    let mut obar = Array2::zeros((n, pr * nb));
    let mut zbar_in = zbar.clone();
    for r in 0..n {
        for (j, &i) in l.b.iter().enumerate() {
            let q = zbar[[r, i]];
            let b_extra = extra.map_or(0.0, |(bb, _)| bb[[r, j]]);
            zbar_in[[r, i]] = q * st.es[[r, j]] + b_extra;
            for m in 0..pr {
                let c = j * pr + m;
                let t_extra = extra.map_or(0.0, |(_, tb)| tb[[r, c]]);
                obar[[r, c]] = q * gtheta[[r, c]] + t_extra;
            }
        }
    }
    (zbar_in, obar)
}
