//! Model specifications: what `--kind`, `--hidden`, … turn into a header.

use ncds_embedded::blob::{
    Coupling, FieldKind, FlowSpec, Header, LatentSpec, ModelKind, TrainMeta,
};
use ncds_embedded::Activation;

/// Default hidden width of the Jacobian network of the `ncds` and
/// `anchored` kinds (the paper's width).
pub const DEFAULT_HIDDEN: usize = 100;
/// Default hidden width of the default kind's Jacobian network above
/// 2-D: in the flow's coordinates a narrower field fits the ten tuning
/// shapes better in less time (docs/results.md). 2-D data take
/// [`M4F_1KHZ`]'s structure ([`ModelSpec::defaults`]).
pub const DEFAULT_METRIC_HIDDEN: usize = 64;

/// The default hidden width for `kind` above 2-D.
pub fn default_hidden(kind: ModelKind) -> usize {
    match kind {
        ModelKind::Metric => DEFAULT_METRIC_HIDDEN,
        _ => DEFAULT_HIDDEN,
    }
}
/// Default Gauss–Legendre nodes (above 2-D for the default kind).
pub const DEFAULT_QUADRATURE: usize = 8;
/// Default coupling layers (above 2-D).
pub const DEFAULT_FLOW_LAYERS: usize = 8;
/// Default conditioner width (above 2-D).
pub const DEFAULT_FLOW_HIDDEN: usize = 32;
/// Default log-scale bound.
pub const DEFAULT_MAX_LOG_SCALE: f32 = 1.0;
/// Default bins of a spline coupling (`--coupling spline`) above 2-D; 2-D
/// models take [`M4F_1KHZ_SPLINE_BINS`].
pub const DEFAULT_SPLINE_BINS: u8 = 8;
/// Default half-width of a spline coupling's interval (model coordinates,
/// where the data span `[−1, 1]`): room for rollouts around the data,
/// the identity beyond.
pub const DEFAULT_SPLINE_BOUND: f32 = 3.0;
/// The spline coupling above 2-D: [`DEFAULT_SPLINE_BINS`] bins on
/// ±[`DEFAULT_SPLINE_BOUND`] (`train --coupling spline`, and the latent
/// default up to [`LATENT_SPLINE_MAX_DIM`]).
pub const DEFAULT_SPLINE: Coupling = Coupling::Spline {
    bins: DEFAULT_SPLINE_BINS,
    bound: DEFAULT_SPLINE_BOUND,
};
/// Largest dimension whose latent models default to spline couplings
/// ([`ModelSpec::latent_defaults`]). Above it they stay affine: on LASA-8D
/// splines fit closer but make the field so stiff far from the data that
/// 20 ms Euler rollouts from 4 of `eval`'s 91 starts do not arrive, and on the
/// 44-D lift they fit farther from the demos at 28× the training time and
/// 14× the `f(x)` (docs/results.md, "Couplings").
pub const LATENT_SPLINE_MAX_DIM: usize = 7;
/// Default ε (1/s) for the kinds with a guarantee; `ncds` uses 1e-3 as the paper's setting.
pub const DEFAULT_EPS: f32 = 1.0;

/// Default decay rate k (1/s) of a latent model's off-manifold
/// coordinates: the return rate the default corrective noise teaches
/// within the manifold (`train::DEFAULT_AUGMENT`'s gain), so a push is
/// undone at the same pace in every direction; `min(ε, k)` = ε at the
/// default ε, so the guaranteed rate is the full model's.
pub const DEFAULT_LATENT_DECAY: f32 = 2.0;

/// The structure `--preset m4f-1khz` names: `(hidden, quadrature, flow
/// layers, flow hidden)`.
pub const M4F_1KHZ: (usize, usize, usize, usize) = (32, 4, 8, 16);

/// The coupling `--preset m4f-1khz` uses for data of dimension `dim`:
/// splines of [`M4F_1KHZ_SPLINE_BINS`] bins in 2-D (one spline per layer:
/// 88 k instructions per control step on Sshape, the ten shapes' mean
/// DTWD below the host default's), affine couplings above (a 7-DoF latent
/// model with splines takes 185 k, past the budget; docs/mcu.md).
pub fn m4f_1khz_coupling(dim: usize) -> Coupling {
    if dim == 2 {
        Coupling::Spline {
            bins: M4F_1KHZ_SPLINE_BINS,
            bound: DEFAULT_SPLINE_BOUND,
        }
    } else {
        Coupling::Affine
    }
}

/// Spline bins of `--preset m4f-1khz` in 2-D.
pub const M4F_1KHZ_SPLINE_BINS: u8 = 4;

/// Coupling layers of `--preset m4f-1khz` for pose models: their twist
/// (Log, the squash, `J_r`) and 7 + 6 CAN frames cost what 2 couplings
/// do, and 8 couplings take 126 k instructions per control step, 6 take
/// 108 k (at the ≈ 110 k a 1 kHz loop allows) and 5 take 99 k, at DTWD
/// within 7 % of the host default on both pose sets (docs/mcu.md).
pub const M4F_1KHZ_POSE_FLOW_LAYERS: usize = 5;

/// Coupling layers of `--preset m4f-1khz` for latent models above 2-D:
/// with 8, a 7-DoF latent model takes 108 k instructions per control step
/// and an 8-D one 110 k, at the ≈ 110 k a 1 kHz loop allows; 6 take 89 k
/// and 91 k, at DTWD within 10 % of the host's latent default on both
/// 7-DoF sets (docs/mcu.md).
pub const M4F_1KHZ_LATENT_FLOW_LAYERS: usize = 6;

/// Everything that fixes a model's structure.
#[derive(Clone, Debug)]
pub struct ModelSpec {
    /// Kind.
    pub kind: ModelKind,
    /// Dimension.
    pub dim: usize,
    /// Hidden width of the Jacobian network.
    pub hidden: usize,
    /// Activation of the Jacobian network.
    pub activation: Activation,
    /// Network or linear field.
    pub field: FieldKind,
    /// ε (1/s).
    pub eps: f32,
    /// Skew part.
    pub skew: bool,
    /// Unconstrained ablation.
    pub unconstrained: bool,
    /// Quadrature nodes.
    pub quadrature: usize,
    /// Coupling layers (metric kind).
    pub flow_layers: usize,
    /// Conditioner width.
    pub flow_hidden: usize,
    /// Log-scale bound.
    pub max_log_scale: f32,
    /// The coupling layers' scalar bijection.
    pub coupling: Coupling,
    /// The latent option (metric kind): field dimension and decay rate.
    pub latent: Option<LatentSpec>,
}

impl ModelSpec {
    /// The header for this spec; normalization and bounds are filled in by the caller.
    ///
    /// # Panics
    /// If `dim` exceeds [`ncds_embedded::field::MAX_DIM`]: the commands
    /// refuse such data first ([`crate::data::check_trainable`]).
    pub fn header(&self) -> Header {
        let d = self.dim;
        Header {
            kind: self.kind,
            dim: d as u16,
            hidden: if self.field == FieldKind::Network || self.kind == ModelKind::Seds {
                self.hidden as u16
            } else {
                0
            },
            activation: self.activation,
            field: self.field,
            eps: self.eps,
            skew: self.skew,
            unconstrained: self.unconstrained,
            quadrature: self.quadrature as u8,
            flow: (self.kind == ModelKind::Metric).then_some(FlowSpec {
                layers: self.flow_layers as u8,
                hidden: self.flow_hidden as u16,
                max_log_scale: self.max_log_scale,
                coupling: self.coupling,
            }),
            latent: self.latent.filter(|_| self.kind == ModelKind::Metric),
            pose: None,
            scale: 1.0,
            shift: (0..d).map(|_| 0.0).collect(),
            bounds_lo: (0..d).map(|_| -1e3).collect(),
            bounds_hi: (0..d).map(|_| 1e3).collect(),
            unit: heapless::String::new(),
            payload_len: 0,
            payload_crc: 0,
            meta: TrainMeta::default(),
            speed_limit: None,
        }
    }
}

impl ModelSpec {
    /// This spec with the structure of `train --preset m4f-1khz`
    /// ([`M4F_1KHZ`], [`m4f_1khz_coupling`]), for a pose model (`pose`)
    /// with [`M4F_1KHZ_POSE_FLOW_LAYERS`] couplings, else for a latent
    /// model above 2-D with [`M4F_1KHZ_LATENT_FLOW_LAYERS`].
    pub fn m4f_1khz(self, pose: bool) -> Self {
        let (hidden, quadrature, mut flow_layers, flow_hidden) = M4F_1KHZ;
        if pose {
            flow_layers = M4F_1KHZ_POSE_FLOW_LAYERS;
        } else if self.latent.is_some() && self.dim > 2 {
            flow_layers = M4F_1KHZ_LATENT_FLOW_LAYERS;
        }
        Self {
            hidden,
            quadrature,
            flow_layers,
            flow_hidden,
            coupling: m4f_1khz_coupling(self.dim),
            ..self
        }
    }

    /// The defaults `ncds-train train` uses for `kind` in dimension `dim`:
    /// for the default kind on 2-D data the structure of `--preset
    /// m4f-1khz` (H = 32, Q = 4, 8 spline couplings × 16 of 4 bins), which
    /// fits the 30 LASA motions closer than the structure above 2-D at
    /// less cost (docs/results.md); [`ModelSpec::defaults_above_2d`]
    /// otherwise.
    pub fn defaults(kind: ModelKind, dim: usize) -> Self {
        let spec = Self::defaults_above_2d(kind, dim);
        if kind == ModelKind::Metric && dim == 2 {
            spec.m4f_1khz(false)
        } else {
            spec
        }
    }

    /// The defaults of a latent model (`train --latent d`) of `kind` on
    /// `dim`-dimensional data (`pose`: pose demonstrations):
    /// [`Self::defaults`], with spline couplings of [`DEFAULT_SPLINE_BINS`]
    /// bins from 3-D up to [`LATENT_SPLINE_MAX_DIM`] but for poses. There
    /// they fit closer than affine ones (the 7-DoF Panda sets over six
    /// seeds: 10 % on the V, 8 % on the S; even on LASA-4D;
    /// docs/results.md, "Couplings"), and the latent model beats the direct
    /// default kind on both 7-DoF sets only with them.
    pub fn latent_defaults(kind: ModelKind, dim: usize, pose: bool) -> Self {
        let mut spec = Self::defaults(kind, dim);
        if !pose && (3..=LATENT_SPLINE_MAX_DIM).contains(&dim) {
            spec.coupling = DEFAULT_SPLINE;
        }
        spec
    }

    /// The defaults of `kind` above 2-D, in dimension `dim`: H = 64 (100
    /// for `ncds` and `anchored`), Q = 8, 8 affine couplings × 32.
    pub fn defaults_above_2d(kind: ModelKind, dim: usize) -> Self {
        Self {
            kind,
            dim,
            hidden: default_hidden(kind),
            activation: Activation::Tanh,
            field: FieldKind::Network,
            eps: if kind == ModelKind::Ncds {
                1e-3
            } else {
                DEFAULT_EPS
            },
            skew: false,
            unconstrained: false,
            quadrature: DEFAULT_QUADRATURE,
            flow_layers: DEFAULT_FLOW_LAYERS,
            flow_hidden: DEFAULT_FLOW_HIDDEN,
            max_log_scale: DEFAULT_MAX_LOG_SCALE,
            coupling: Coupling::Affine,
            latent: None,
        }
    }
}
