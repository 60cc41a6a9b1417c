//! `ncds-train inspect`: what a blob holds and what its kind guarantees.

use crate::deployed;
use anyhow::{Context, Result};
use ncds_embedded::blob::{Blob, Coupling, FieldKind, Header, ModelKind, FORMAT_VERSION};
use std::fmt::Write as _;
use std::path::PathBuf;

/// The arguments of `inspect`.
#[derive(clap::Args)]
pub struct InspectArgs {
    /// The weight blob (`train -o`).
    model: PathBuf,
}

/// Validates the whole blob (payload CRC, weights) and prints its report.
pub fn run(a: InspectArgs) -> Result<()> {
    let name = a.model.display().to_string();
    let bytes = std::fs::read(&a.model).with_context(|| format!("{name}: cannot read"))?;
    let header = Blob::parse_header(&bytes).with_context(|| name.clone())?;
    let loaded = deployed::load_bytes(&bytes, &name)?;
    let m = loaded.model();
    let scratch = (m.scratch_len_lanes(8), m.scratch_len_lanes(1));
    print!("{}", report(&name, bytes.len(), &header, scratch)?);
    Ok(())
}

/// The report of a blob of `len` bytes named `name`; `scratch` is its f32
/// working memory with 8 and with 1 quadrature lanes.
pub fn report(
    name: &str,
    len: usize,
    h: &Header,
    scratch: (usize, usize),
) -> Result<String, std::fmt::Error> {
    let mut s = String::new();
    writeln!(s, "file            {name} ({len} bytes)")?;
    writeln!(s, "format          NCDS v{FORMAT_VERSION}")?;
    writeln!(s, "kind            {}", h.kind.name())?;
    writeln!(s, "dim             {}", h.dim)?;
    if h.kind == ModelKind::Seds {
        writeln!(
            s,
            "mixture         {} Gaussians, A_k = -(J^T J + eps I) + (S - S^T)",
            h.hidden
        )?;
        writeln!(s, "stability       eps {} 1/s", h.eps)?;
    } else {
        writeln!(
            s,
            "field           {:?}, hidden {}, activation {}",
            h.field,
            h.hidden,
            h.activation.name()
        )?;
        writeln!(
            s,
            "jacobian form   eps {} 1/s, skew {}, unconstrained {}",
            h.eps, h.skew, h.unconstrained
        )?;
        writeln!(s, "quadrature      Gauss-Legendre, {} nodes", h.quadrature)?;
    }
    match h.flow {
        Some(f) => match f.coupling {
            Coupling::Affine => writeln!(
                s,
                "flow            {} affine couplings, hidden {}, |log-scale| <= {}",
                f.layers, f.hidden, f.max_log_scale
            )?,
            Coupling::Spline { bins, bound } => writeln!(
                s,
                "flow            {} spline couplings, hidden {}, {bins} rational-quadratic bins on [-{bound}, {bound}]",
                f.layers, f.hidden
            )?,
        },
        None => writeln!(s, "flow            none")?,
    }
    if let Some(l) = h.latent {
        writeln!(
            s,
            "latent          d = {} of D = {}: field on psi_1..{}, the other {} decay at k = {} 1/s",
            l.dim,
            h.dim,
            l.dim,
            h.dim - l.dim,
            l.decay
        )?;
        if let Some(m) = h.meta.manifold_loss {
            writeln!(
                s,
                "manifold term   mean |n - n*|^2 on the demos {m:.4e} (model units)"
            )?;
        }
    }
    if let Some(p) = h.pose {
        let target =
            crate::pose_data::pose_of(&p, &h.shift.iter().map(|&v| v as f64).collect::<Vec<_>>());
        writeln!(
            s,
            "pose            state (x, y, z, lambda u), u = squash^-1(Log(q*^-1 q)); q* = {:?} (w, x, y, z), ball radius {} rad, lambda {}",
            p.target, p.radius, p.rot_scale
        )?;
        writeln!(
            s,
            "target pose     x, y, z = [{:.4}, {:.4}, {:.4}], qw, qx, qy, qz = [{:.6}, {:.6}, {:.6}, {:.6}]",
            target[0], target[1], target[2], target[3], target[4], target[5], target[6]
        )?;
    }
    writeln!(
        s,
        "normalization   x_model = (x - {:?}) / {}",
        h.shift.as_slice(),
        h.scale
    )?;
    writeln!(s, "target          {:?} {}", h.shift.as_slice(), h.unit)?;
    writeln!(
        s,
        "bounds          {:?} .. {:?}",
        h.bounds_lo.as_slice(),
        h.bounds_hi.as_slice()
    )?;
    match h.speed_limit {
        Some(l) => writeln!(
            s,
            "speed limit     {l}{}{}/s (f(x) scaled down to it where faster)",
            if h.unit.is_empty() { "" } else { " " },
            h.unit
        )?,
        None => writeln!(s, "speed limit     none")?,
    }
    let (a, b, c) = h.section_lens();
    writeln!(
        s,
        "weights         {} f32 (field {a}, extras {b}, flow {c}), {} bytes",
        a + b + c,
        h.payload_len
    )?;
    writeln!(s, "payload crc32   {:#010x}", h.payload_crc)?;
    writeln!(
        s,
        "scratch         {} f32 with 8 lanes, {} with 1 (f32 working memory of one f(x))",
        scratch.0, scratch.1
    )?;
    writeln!(
        s,
        "training        source {}, seed {}, epochs {}, loss {:.4e}",
        h.meta.source, h.meta.seed, h.meta.epochs, h.meta.loss
    )?;
    match &h.meta.fit {
        Some(fit) => writeln!(s, "fit check       {}", super::train::fit_summary(fit, h))?,
        None => writeln!(s, "fit check       not measured")?,
    }
    writeln!(s, "guarantee       {}", guarantee(h))?;
    Ok(s)
}

/// What the blob's kind guarantees, in one line.
fn guarantee(h: &Header) -> &'static str {
    match (h.kind, h.field, h.unconstrained) {
        (_, _, true) => "none (unconstrained ablation)",
        (ModelKind::Ncds, _, _) => "none (the paper's model: f(target) != 0 in general)",
        (ModelKind::Anchored, FieldKind::Linear, _) => {
            "contraction (identity metric) and convergence to the target"
        }
        (ModelKind::Anchored, _, _) => "global exponential convergence to the target at rate eps",
        (ModelKind::Metric, FieldKind::Linear, _) => {
            "contraction in the metric J_psi^T J_psi, convergence to the target"
        }
        (ModelKind::Metric, _, _) if h.latent.is_some() => {
            "global exponential convergence to the target: |psi(x) - psi(x*)| falls at rate >= min(eps, k); off the manifold n returns to n* at rate k"
        }
        (ModelKind::Metric, _, _) => {
            "global convergence to the target: |psi(x) - psi(x*)| strictly decreasing"
        }
        (ModelKind::Seds, _, _) => {
            "global exponential convergence to the target: |x - x*| falls at rate >= eps (every A_k + A_k^T <= -2 eps I)"
        }
    }
}
