//! A loaded model: the velocity field `ẋ = f(x)` and its exact Jacobian.

use crate::blob::{Blob, FieldKind, Header, ModelKind};
use crate::field::{ContractiveField, JacobianSource};
use crate::flow::{split_sizes, CouplingFlow, FlowTrace};
use crate::mlp::{mlp_param_count, MlpView};
use crate::quadrature::{GaussLegendre, MAX_NODES};
use crate::{Activation, BlobError, Dual, Real};

/// A velocity field over `R^D` in physical units: the small trait the
/// firmware loop is written against, so later model kinds plug in.
pub trait VelocityField<const D: usize> {
    /// `ẋ = f(x)` in physical units (e.g. mm/s for mm).
    fn velocity(&self, x: &[f32; D]) -> [f32; D];
    /// `∂f/∂x` at `x`, row-major (`j[i][k] = ∂f_i/∂x_k`).
    fn jacobian(&self, x: &[f32; D]) -> [[f32; D]; D];
    /// Whether `x` is finite and inside the model's state bounds.
    fn accepts(&self, x: &[f32; D]) -> bool;
}

/// A model read in place from a blob. `HMAX` is the scratch capacity for
/// hidden widths (checked at load). Stack per `f(x)` call, in scalars `T`:
/// about `16·HMAX + 18·D² + 5·MAX_LAYERS·D` (the 8-lane hidden scratch
/// dominates; `f64` and dual numbers go node by node, `6·HMAX` there). Measured and
/// tested bounds: `docs/performance.md` (host), `docs/mcu.md` (Cortex-M4F).
#[derive(Clone, Debug)]
pub struct Model<'a, const D: usize, const HMAX: usize = 512> {
    header: Header,
    field: ContractiveField<'a>,
    flow: Option<CouplingFlow<'a>>,
    anchor: [f32; D],
    offset: [f32; D],
    shift: [f32; D],
    lo: [f32; D],
    hi: [f32; D],
}

fn take<'a>(w: &mut &'a [f32], n: usize) -> &'a [f32] {
    let (a, b) = w.split_at(n);
    *w = b;
    a
}

impl<'a, const D: usize, const HMAX: usize> Model<'a, D, HMAX> {
    /// Validates `bytes` (see [`Blob::parse`]) and builds the model around the
    /// weights in place. Fails with the blob's defect, never panics.
    pub fn from_blob(bytes: &'a [u8]) -> Result<Self, BlobError> {
        let blob = Blob::parse(bytes, D, HMAX)?;
        let h = &blob.header;
        let (n_field, n_extra, _) = h.section_lens();
        let mut w = blob.weights;
        let form = h.form();
        let raw = take(&mut w, n_field);
        let source = match h.field {
            FieldKind::Network => JacobianSource::Network(
                MlpView::from_slice(raw, D, h.hidden as usize, form.outputs(D), h.activation)
                    .ok_or(BlobError::InvalidField { field: "hidden" })?,
            ),
            FieldKind::Linear => JacobianSource::Constant(raw),
        };
        let extras = take(&mut w, n_extra);
        let rule = GaussLegendre::new(h.quadrature as usize).ok_or(BlobError::InvalidField {
            field: "quadrature",
        })?;
        let mut nodes = [0.0f32; MAX_NODES];
        let mut weights = [0.0f32; MAX_NODES];
        for i in 0..rule.len {
            nodes[i] = rule.nodes[i] as f32;
            weights[i] = rule.weights[i] as f32;
        }
        let field = ContractiveField {
            source,
            form,
            nodes,
            weights,
            nodes_len: rule.len,
        };
        let flow = match h.flow {
            Some(spec) => {
                let mut layers = heapless::Vec::new();
                for k in 0..spec.layers as usize {
                    let (na, nb) = split_sizes(k, D);
                    let n = mlp_param_count(na, spec.hidden as usize, 2 * nb);
                    let view = MlpView::from_slice(
                        take(&mut w, n),
                        na,
                        spec.hidden as usize,
                        2 * nb,
                        Activation::Tanh,
                    )
                    .ok_or(BlobError::InvalidField { field: "flow" })?;
                    layers.push(view).map_err(|_| BlobError::InvalidField {
                        field: "flow.layers",
                    })?;
                }
                Some(CouplingFlow {
                    layers,
                    max_log_scale: spec.max_log_scale,
                })
            }
            None => None,
        };
        let mut anchor = [0.0f32; D];
        let mut offset = [0.0f32; D];
        if h.kind == ModelKind::Ncds {
            anchor.copy_from_slice(&extras[..D]);
            offset.copy_from_slice(&extras[D..2 * D]);
        }
        if let Some(flow) = &flow {
            // Target in y: ψ(x*) with x* = 0 in model coordinates.
            anchor = flow.forward::<f32, D, HMAX>(&[0.0; D]);
        }
        let arr = |v: &heapless::Vec<f32, { crate::field::MAX_DIM }>| {
            let mut a = [0.0f32; D];
            a.copy_from_slice(v);
            a
        };
        Ok(Self {
            shift: arr(&h.shift),
            lo: arr(&h.bounds_lo),
            hi: arr(&h.bounds_hi),
            header: blob.header,
            field,
            flow,
            anchor,
            offset,
        })
    }

    /// The blob header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The target `x*` (physical units).
    pub fn target(&self) -> [f32; D] {
        self.shift
    }

    /// `f` in model coordinates, for any scalar (f32, f64, dual numbers).
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn velocity_model<T: Real>(&self, x: &[T; D]) -> [T; D] {
        let mut c = [T::zero(); D];
        for k in 0..D {
            c[k] = T::from_f32(self.anchor[k]);
        }
        match &self.flow {
            None => {
                let mut v = self.field.eval::<T, D, HMAX>(&c, x);
                for k in 0..D {
                    v[k] += T::from_f32(self.offset[k]);
                }
                v
            }
            Some(flow) => {
                let mut trace = FlowTrace::new();
                let y = flow.forward_traced::<T, D, HMAX>(x, &mut trace);
                let g = self.field.eval::<T, D, HMAX>(&c, &y);
                flow.pullback::<T, D, HMAX>(&trace, &g)
            }
        }
    }

    /// `ψ(x)` for a metric model (model coordinates), or `x` itself otherwise.
    pub fn to_latent<T: Real>(&self, x: &[T; D]) -> [T; D] {
        match &self.flow {
            Some(flow) => flow.forward::<T, D, HMAX>(x),
            None => *x,
        }
    }

    /// The anchor `c` of the field in latent coordinates (`ψ(x*)` for metric models).
    pub fn anchor(&self) -> [f32; D] {
        self.anchor
    }

    /// Physical → model coordinates.
    #[inline(always)]
    pub fn normalize<T: Real>(&self, x: &[T; D]) -> [T; D] {
        let inv = 1.0 / self.header.scale;
        let mut z = [T::zero(); D];
        for k in 0..D {
            z[k] = (x[k] - T::from_f32(self.shift[k])).scale(inv);
        }
        z
    }

    /// `f` in physical units for any scalar. Inlined all the way down, so a
    /// caller compiled for wider SIMD (see `ncds-train`'s dispatch) gets it.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn velocity_generic<T: Real>(&self, x: &[T; D]) -> [T; D] {
        let z = self.normalize(x);
        let mut v = self.velocity_model(&z);
        for vk in v.iter_mut() {
            *vk = vk.scale(self.header.scale);
        }
        v
    }
}

impl<const D: usize, const HMAX: usize> VelocityField<D> for Model<'_, D, HMAX> {
    fn velocity(&self, x: &[f32; D]) -> [f32; D] {
        self.velocity_generic(x)
    }

    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    fn jacobian(&self, x: &[f32; D]) -> [[f32; D]; D] {
        let mut xd = [Dual::<f32, D>::constant(0.0); D];
        for k in 0..D {
            xd[k] = Dual::variable(x[k], k);
        }
        let v = self.velocity_generic(&xd);
        let mut j = [[0.0f32; D]; D];
        for i in 0..D {
            j[i] = v[i].d;
        }
        j
    }

    fn accepts(&self, x: &[f32; D]) -> bool {
        (0..D).all(|k| x[k].is_finite() && x[k] >= self.lo[k] && x[k] <= self.hi[k])
    }
}
