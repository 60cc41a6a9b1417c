//! The weight blob: a fixed prefix, a postcard header, and an aligned `f32`
//! payload read in place. The byte layout is specified in `docs/blob-format.md`.

use crate::field::MAX_DIM;
pub use crate::flow::Coupling;
use crate::flow::{split_sizes, MAX_CONDITIONER_OUTPUTS, MAX_LAYERS};
use crate::gmr::{gmr_param_count, MAX_COMPONENTS};
use crate::mlp::mlp_param_count;
use crate::quadrature::MAX_NODES;
use crate::{Activation, BlobError, JacobianForm};
use serde::{Deserialize, Serialize};

/// The four magic bytes at offset 0.
pub const MAGIC: [u8; 4] = *b"NCDS";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u16 = 6;
/// Size of the fixed prefix before the header.
pub const PREFIX_LEN: usize = 16;
/// The payload offset is a multiple of this.
pub const PAYLOAD_ALIGN: usize = 16;
/// The widest hidden layer (field or flow) a blob may have.
pub const MAX_HIDDEN: usize = 512;
/// The CRC-32 used for header and payload (IEEE 802.3, as zlib's `crc32`).
pub const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// What the model computes; decides which proofs hold (see the docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ModelKind {
    /// The paper's NCDS: learned `x0`, `ẋ0`. No convergence guarantee.
    Ncds,
    /// `x0` = target, `ẋ0` = 0: global exponential convergence at rate ε.
    Anchored,
    /// The anchored field in the coordinates of a learned diffeomorphism `ψ`:
    /// global convergence to the target (`‖ψ(x) − ψ(x*)‖` strictly decreasing).
    Metric,
    /// The SEDS baseline: Gaussian mixture regression with stable linear
    /// components ([`crate::gmr`]); `‖x − x*‖` falls at rate ≥ ε. `hidden`
    /// holds the number of components; `field`, `activation` and
    /// `quadrature` are not used (written as `Linear`, `Tanh`, 1).
    Seds,
}

impl ModelKind {
    /// The name as `--kind` spells it.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Ncds => "ncds",
            ModelKind::Anchored => "anchored",
            ModelKind::Metric => "metric",
            ModelKind::Seds => "seds",
        }
    }
}

/// Where the Jacobian `J` of the field comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum FieldKind {
    /// The Jacobian network `D → H → H → D²(+skew)`.
    Network,
    /// Constant `J` (and skew part): `g = −(JᵀJ + εI)(y − c)`, linear.
    Linear,
}

/// The coupling flow's shape (kind `Metric` only).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlowSpec {
    /// Number of coupling layers.
    pub layers: u8,
    /// Hidden width of each conditioner.
    pub hidden: u16,
    /// Bound on each log-scale (affine couplings; written but not used by
    /// spline couplings).
    pub max_log_scale: f32,
    /// Each layer's scalar bijection.
    pub coupling: Coupling,
}

/// The latent option of kind `Metric`: `ψ(x) = (z, n)` with `z` the first
/// `dim` coordinates. The contractive field drives `z` and `n` decays,
/// `ṅ = −decay (n − n*)`; velocities are pulled back through `J_ψ⁻¹`, so
/// on the manifold `n = n*` they are the decoder Jacobian's `J_μ(z) ż`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatentSpec {
    /// Latent dimension `d` (`1 ≤ d < D`): the field's dimension.
    pub dim: u16,
    /// Decay rate `k` of the off-manifold coordinates (1/s, `> 0`).
    pub decay: f32,
}

/// The pose option: a 6-D model of a position `p ∈ R³` and an orientation
/// `q` (unit quaternion), whose state is `(p, λ u)` with
/// `u = σ⁻¹(Log(q*⁻¹ ⊗ q))`, `σ` the ball squash of radius `radius`
/// ([`crate::so3::BallSquash`]) and `λ = rot_scale`; [`crate::pose`]
/// converts poses to states and model velocities to twists.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseSpec {
    /// The target orientation `q*`, `(w, x, y, z)`, unit norm.
    pub target: [f32; 4],
    /// Radius `ρ` of the ball the rotation vectors are squashed into
    /// (rad, `0 < ρ < π`).
    pub radius: f32,
    /// `λ`: state units per unit of `u`, so that rotation and position
    /// coordinates span similar ranges (`> 0`).
    pub rot_scale: f32,
}

/// Largest deviation of [`PoseSpec::target`]'s squared norm from 1 (a
/// norm within ≈ 10⁻⁴ of 1).
pub const POSE_TARGET_NORM2_TOLERANCE: f32 = 2e-4;

/// Information about how the blob was made; not used for inference. It holds
/// nothing that varies between runs (no wall time), so a seed fixes the blob.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct TrainMeta {
    /// Training seed.
    pub seed: u64,
    /// Epochs trained.
    pub epochs: u32,
    /// Final training loss (model coordinates).
    pub loss: f32,
    /// Data source, e.g. `lasa:Sshape`.
    pub source: heapless::String<64>,
    /// What `train` measured of the model's rollouts at the end (`None`
    /// for a blob not made by `train`).
    pub fit: Option<FitCheck>,
    /// Latent models: the final manifold term, the mean of `‖n(x) − n*‖²`
    /// over the training demos' samples (model coordinates).
    pub manifold_loss: Option<f32>,
}

/// How closely a trained model's rollouts follow its training
/// demonstrations: explicit Euler rollouts from each training demo's start
/// at the demo's own mean step, in `f64`, scored by the per-point DTWD
/// against the demo at its training resolution (physical units).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct FitCheck {
    /// Mean over the training demos.
    pub dtwd_mean: f32,
    /// The worst demo's.
    pub dtwd_max: f32,
    /// The bound `dtwd_mean` was held to (physical units): a model above it
    /// after every retry is kept, and says so here.
    pub tolerance: f32,
    /// Full trainings run to get this model (1 when the first one fit).
    pub trainings: u8,
}

/// The blob header (postcard-encoded after the prefix).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Model kind.
    pub kind: ModelKind,
    /// State dimension `D`.
    pub dim: u16,
    /// Hidden width `H` of the Jacobian network (0 for a linear field);
    /// for kind `Seds`, the number of mixture components.
    pub hidden: u16,
    /// Hidden activation of the Jacobian network.
    pub activation: Activation,
    /// Source of `J`.
    pub field: FieldKind,
    /// Contraction floor ε (1/s, model coordinates).
    pub eps: f32,
    /// Skew-symmetric part enabled.
    pub skew: bool,
    /// Unconstrained ablation (raw output used as `Ĵ`).
    pub unconstrained: bool,
    /// Gauss–Legendre nodes.
    pub quadrature: u8,
    /// Coupling flow (kind `Metric`).
    pub flow: Option<FlowSpec>,
    /// The latent option (kind `Metric` only).
    pub latent: Option<LatentSpec>,
    /// The pose option (`dim` = 6).
    pub pose: Option<PoseSpec>,
    /// Isotropic normalization: `x_model = (x − shift) / scale`.
    pub scale: f32,
    /// Normalization shift; equal to the target `x*` (physical units).
    pub shift: heapless::Vec<f32, MAX_DIM>,
    /// Lower state bounds (physical units); states outside are rejected.
    pub bounds_lo: heapless::Vec<f32, MAX_DIM>,
    /// Upper state bounds.
    pub bounds_hi: heapless::Vec<f32, MAX_DIM>,
    /// Physical unit of a state coordinate, e.g. `mm`.
    pub unit: heapless::String<8>,
    /// Payload length in bytes.
    pub payload_len: u32,
    /// CRC-32 of the payload.
    pub payload_crc: u32,
    /// Training metadata.
    pub meta: TrainMeta,
    /// Speed limit (physical units per second, e.g. mm/s): where `‖f(x)‖`
    /// exceeds it, the velocity is scaled down to it along `f(x)`'s
    /// direction. A positive rescaling of the field keeps every `V` it
    /// decreases decreasing (docs/method.md, "Speed limit"); `None`: none.
    pub speed_limit: Option<f32>,
}

impl Header {
    /// The Jacobian form (ε, skew, unconstrained).
    pub fn form(&self) -> JacobianForm {
        JacobianForm {
            eps: self.eps,
            skew: self.skew,
            unconstrained: self.unconstrained,
        }
    }

    /// The dimension the field acts in: the latent `d`, else `D`.
    pub fn field_dim(&self) -> usize {
        self.latent.map_or(self.dim as usize, |l| l.dim as usize)
    }

    /// The widest hidden layer of any network in the model (field or flow).
    pub fn max_hidden(&self) -> usize {
        if self.kind == ModelKind::Seds {
            return 0;
        }
        let flow = self.flow.map_or(0, |f| f.hidden as usize);
        (self.hidden as usize).max(flow)
    }

    /// Number of `f32` weights the header's dims imply, per section:
    /// `(field, kind extras, flow)`.
    pub fn section_lens(&self) -> (usize, usize, usize) {
        let d = self.dim as usize;
        let df = self.field_dim();
        let outs = self.form().outputs(df);
        if self.kind == ModelKind::Seds {
            return (gmr_param_count(d, self.hidden as usize, &self.form()), 0, 0);
        }
        let field = match self.field {
            FieldKind::Network => mlp_param_count(df, self.hidden as usize, outs),
            FieldKind::Linear => outs,
        };
        let extras = match self.kind {
            ModelKind::Ncds => 2 * d,
            _ => 0,
        };
        let flow = match self.flow {
            Some(f) => (0..f.layers as usize)
                .map(|k| {
                    let (na, nb) = split_sizes(k, d);
                    mlp_param_count(na, f.hidden as usize, f.coupling.raw_per_coordinate() * nb)
                })
                .sum(),
            None => 0,
        };
        (field, extras, flow)
    }

    /// Payload bytes implied by the dims.
    pub fn expected_payload_len(&self) -> usize {
        let (a, b, c) = self.section_lens();
        4 * (a + b + c)
    }

    /// Checks every field for values no model can have, and against the
    /// format's maxima ([`MAX_DIM`], [`MAX_HIDDEN`], [`MAX_LAYERS`],
    /// [`MAX_NODES`]).
    pub fn validate(&self) -> Result<(), BlobError> {
        let d = self.dim as usize;
        let hmax = MAX_HIDDEN;
        let bad = |field| Err(BlobError::InvalidField { field });
        if d < 2 {
            return bad("dim");
        }
        if d > MAX_DIM {
            return Err(BlobError::TooLarge {
                field: "dim",
                value: d,
                max: MAX_DIM,
            });
        }
        // `hidden` is the Jacobian network's width, or the seds kind's
        // number of Gaussians.
        let seds = self.kind == ModelKind::Seds;
        if (seds || self.field == FieldKind::Network) && self.hidden == 0 {
            return bad("hidden");
        }
        let hidden_max = if seds { MAX_COMPONENTS } else { hmax };
        if self.hidden as usize > hidden_max {
            return Err(BlobError::TooLarge {
                field: "hidden",
                value: self.hidden as usize,
                max: hidden_max,
            });
        }
        if seds {
            // The stability constraint lives in the form of each A_k, and
            // is strict only with ε > 0.
            if self.unconstrained {
                return bad("unconstrained");
            }
            if self.eps == 0.0 {
                return bad("eps");
            }
        }
        let q = self.quadrature as usize;
        if q == 0 {
            return bad("quadrature");
        }
        if q > MAX_NODES {
            return Err(BlobError::TooLarge {
                field: "quadrature",
                value: q,
                max: MAX_NODES,
            });
        }
        // ε > 0 makes Ĵ = −(JᵀJ + εI) negative definite, which every
        // kind's guarantee rests on; an unconstrained field does not read it.
        if !self.eps.is_finite() || self.eps < 0.0 || (self.eps == 0.0 && !self.unconstrained) {
            return bad("eps");
        }
        if !self.scale.is_finite() || self.scale <= 0.0 {
            return bad("scale");
        }
        if self.speed_limit.is_some_and(|v| !v.is_finite() || v <= 0.0) {
            return bad("speed_limit");
        }
        for (name, v) in [
            ("shift", &self.shift),
            ("bounds_lo", &self.bounds_lo),
            ("bounds_hi", &self.bounds_hi),
        ] {
            if v.len() != d || v.iter().any(|x| !x.is_finite()) {
                return bad(name);
            }
        }
        if self
            .bounds_lo
            .iter()
            .zip(&self.bounds_hi)
            .any(|(l, h)| l >= h)
        {
            return bad("bounds_hi");
        }
        match (self.kind, self.flow) {
            (ModelKind::Metric, None) => return bad("flow"),
            (ModelKind::Metric, Some(f)) => {
                if f.layers == 0 {
                    return bad("flow.layers");
                }
                if f.layers as usize > MAX_LAYERS {
                    return Err(BlobError::TooLarge {
                        field: "flow.layers",
                        value: f.layers as usize,
                        max: MAX_LAYERS,
                    });
                }
                if f.hidden == 0 {
                    return bad("flow.hidden");
                }
                if f.hidden as usize > hmax {
                    return Err(BlobError::TooLarge {
                        field: "flow.hidden",
                        value: f.hidden as usize,
                        max: hmax,
                    });
                }
                if !f.max_log_scale.is_finite() || f.max_log_scale <= 0.0 {
                    return bad("flow.max_log_scale");
                }
                if let Coupling::Spline { bins, bound } = f.coupling {
                    if !(2..=crate::spline::MAX_BINS).contains(&(bins as usize)) {
                        return bad("flow.coupling.bins");
                    }
                    if !bound.is_finite() || bound <= 0.0 {
                        return bad("flow.coupling.bound");
                    }
                }
                let outputs = f.coupling.max_outputs(d);
                if outputs > MAX_CONDITIONER_OUTPUTS {
                    return Err(BlobError::TooLarge {
                        field: "flow.coupling.bins",
                        value: outputs,
                        max: MAX_CONDITIONER_OUTPUTS,
                    });
                }
            }
            (_, Some(_)) => return bad("flow"),
            (_, None) => {}
        }
        if self.kind == ModelKind::Ncds && self.field == FieldKind::Linear {
            return bad("field");
        }
        if let Some(l) = self.latent {
            if self.kind != ModelKind::Metric {
                return bad("latent");
            }
            if l.dim == 0 || l.dim as usize >= d {
                return bad("latent.dim");
            }
            if !l.decay.is_finite() || l.decay <= 0.0 {
                return bad("latent.decay");
            }
        }
        if let Some(p) = self.pose {
            if d != crate::pose::POSE_DIM {
                return bad("pose");
            }
            let n2: f32 = p.target.iter().map(|c| c * c).sum();
            if !n2.is_finite() || (n2 - 1.0).abs() > POSE_TARGET_NORM2_TOLERANCE {
                return bad("pose.target");
            }
            if !p.radius.is_finite() || p.radius <= 0.0 || p.radius >= core::f32::consts::PI {
                return bad("pose.radius");
            }
            if !p.rot_scale.is_finite() || p.rot_scale <= 0.0 {
                return bad("pose.rot_scale");
            }
        }
        Ok(())
    }
}

/// A parsed blob: the header and the payload as `f32`s, borrowed in place.
#[derive(Clone, Debug)]
pub struct Blob<'a> {
    /// The decoded header.
    pub header: Header,
    /// The weights, in place.
    pub weights: &'a [f32],
}

/// Reads the 16-byte prefix: `(header_len, header_crc, payload_offset)`.
fn read_prefix(bytes: &[u8]) -> Result<(usize, u32, usize), BlobError> {
    if bytes.len() < PREFIX_LEN {
        return Err(BlobError::Truncated {
            part: "prefix",
            needed: PREFIX_LEN,
            found: bytes.len(),
        });
    }
    let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if magic != MAGIC {
        return Err(BlobError::BadMagic(magic));
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != FORMAT_VERSION {
        return Err(BlobError::UnsupportedVersion(version));
    }
    let header_len = u16::from_le_bytes([bytes[6], bytes[7]]) as usize;
    let header_crc = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    let payload_offset = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
    Ok((header_len, header_crc, payload_offset))
}

impl<'a> Blob<'a> {
    /// Validates a blob of any dimension and widths up to the format's
    /// maxima, without copying the weights. Every defect is its own
    /// [`BlobError`]; nothing here panics.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, BlobError> {
        let (header, header_end, payload_offset) = read_header(bytes)?;
        header.validate()?;
        if payload_offset < header_end || payload_offset % PAYLOAD_ALIGN != 0 {
            return Err(BlobError::Misaligned {
                offset: payload_offset,
            });
        }
        let expected = header.expected_payload_len();
        if header.payload_len as usize != expected {
            return Err(BlobError::PayloadLength {
                expected,
                found: header.payload_len as usize,
            });
        }
        // Saturating: on a 32-bit target an offset near `u32::MAX` would
        // wrap past the end of memory to a small, wrong `end`.
        let end = payload_offset.saturating_add(expected);
        let payload = bytes.get(payload_offset..end).ok_or(BlobError::Truncated {
            part: "payload",
            needed: end,
            found: bytes.len(),
        })?;
        let computed = CRC32.checksum(payload);
        if computed != header.payload_crc {
            return Err(BlobError::PayloadCrc {
                stored: header.payload_crc,
                computed,
            });
        }
        let weights: &[f32] =
            bytemuck::try_cast_slice(payload).map_err(|_| BlobError::Misaligned {
                offset: payload.as_ptr() as usize % 4,
            })?;
        if let Some(index) = weights.iter().position(|w| !w.is_finite()) {
            return Err(BlobError::NonFiniteWeight { index });
        }
        Ok(Self { header, weights })
    }

    /// Reads only the header (for inspection tools), checking prefix and CRC.
    pub fn parse_header(bytes: &[u8]) -> Result<Header, BlobError> {
        Ok(read_header(bytes)?.0)
    }
}

/// Reads prefix and header, checking the header CRC: `(header, header_end, payload_offset)`.
fn read_header(bytes: &[u8]) -> Result<(Header, usize, usize), BlobError> {
    let (header_len, header_crc, payload_offset) = read_prefix(bytes)?;
    let header_end = PREFIX_LEN + header_len;
    let header_bytes = bytes
        .get(PREFIX_LEN..header_end)
        .ok_or(BlobError::Truncated {
            part: "header",
            needed: header_end,
            found: bytes.len(),
        })?;
    let computed = CRC32.checksum(header_bytes);
    if computed != header_crc {
        return Err(BlobError::HeaderCrc {
            stored: header_crc,
            computed,
        });
    }
    let header = postcard::from_bytes(header_bytes).map_err(|_| BlobError::HeaderDecode)?;
    Ok((header, header_end, payload_offset))
}

/// Encodes a blob (header fields `payload_len` and `payload_crc` are filled in
/// here). Returns the bytes as `u32` words so the buffer itself is aligned.
#[cfg(feature = "std")]
pub fn encode(mut header: Header, weights: &[f32]) -> Result<std::vec::Vec<u8>, postcard::Error> {
    let payload: &[u8] = bytemuck::cast_slice(weights);
    header.payload_len = payload.len() as u32;
    header.payload_crc = CRC32.checksum(payload);
    let hbytes = postcard::to_stdvec(&header)?;
    let header_end = PREFIX_LEN + hbytes.len();
    let payload_offset = header_end.div_ceil(PAYLOAD_ALIGN) * PAYLOAD_ALIGN;
    let mut out = std::vec::Vec::with_capacity(payload_offset + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(hbytes.len() as u16).to_le_bytes());
    out.extend_from_slice(&CRC32.checksum(&hbytes).to_le_bytes());
    out.extend_from_slice(&(payload_offset as u32).to_le_bytes());
    out.extend_from_slice(&hbytes);
    out.resize(payload_offset, 0);
    for w in weights {
        out.extend_from_slice(&w.to_le_bytes());
    }
    Ok(out)
}

/// Copies blob bytes into a 4-byte-aligned buffer (as flash would hold them)
/// and returns it; view it with [`AlignedBytes::as_bytes`].
#[cfg(feature = "std")]
#[derive(Clone, Debug)]
pub struct AlignedBytes {
    words: std::vec::Vec<u32>,
    len: usize,
}

#[cfg(feature = "std")]
impl AlignedBytes {
    /// Copies `bytes` into aligned storage.
    pub fn new(bytes: &[u8]) -> Self {
        let mut words = std::vec![0u32; bytes.len().div_ceil(4)];
        bytemuck::cast_slice_mut::<u32, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        Self {
            words,
            len: bytes.len(),
        }
    }
    /// The bytes, starting on a 4-byte boundary.
    pub fn as_bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u32, u8>(&self.words)[..self.len]
    }
}
