//! Writes the `blob_fields` seeds that no committed blob gives: headers at
//! the format's edges (64-D with 16 couplings, a 44-D latent spline model,
//! 64 SEDS components, a pose model with 32-bin splines), each followed by
//! mode 1 (`i8 / 16` weights) and a byte pattern. The other seeds are the
//! committed `corpus/blob` images as `header ‖ 0 ‖ payload`
//! (`ncds_fuzz::blob_from_fields` gives them back byte for byte).
//!
//! `cargo run --release -p ncds-fuzz --example blob_fields_seeds`

use ncds_embedded::blob::{Blob, Coupling, FlowSpec, Header, LatentSpec, ModelKind};
use std::path::Path;

/// The header of the committed blob seed `name`.
fn header_of(name: &str) -> Header {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus/blob")
        .join(format!("{name}.ncds"));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Blob::parse_header(&bytes).expect("a committed blob is valid")
}

/// `h` at dimension `d`: the target at the origin, bounds ±100.
fn at_dim(mut h: Header, d: usize) -> Header {
    h.dim = d as u16;
    for (v, x) in [
        (&mut h.shift, 0.0),
        (&mut h.bounds_lo, -100.0),
        (&mut h.bounds_hi, 100.0),
    ] {
        v.clear();
        v.extend(std::iter::repeat_n(x, d));
    }
    h
}

fn main() {
    let metric = header_of("metric");
    let flow = |layers, hidden, coupling| {
        Some(FlowSpec {
            layers,
            hidden,
            max_log_scale: 2.0,
            coupling,
        })
    };
    let seeds = [
        ("edge-metric-64d", {
            let mut h = at_dim(metric.clone(), 64);
            h.hidden = 4;
            h.quadrature = 2;
            h.flow = flow(16, 8, Coupling::Affine);
            h
        }),
        ("edge-latent-44d-spline", {
            let mut h = at_dim(metric.clone(), 44);
            h.hidden = 16;
            h.flow = flow(
                6,
                8,
                Coupling::Spline {
                    bins: 8,
                    bound: 3.0,
                },
            );
            h.latent = Some(LatentSpec { dim: 2, decay: 2.0 });
            h
        }),
        ("edge-seds-64", {
            let mut h = at_dim(header_of("seds"), 8);
            h.hidden = 64;
            h
        }),
        ("edge-pose-32-bins", {
            let mut h = header_of("pose");
            h.kind = ModelKind::Metric;
            h.hidden = 8;
            h.flow = flow(
                4,
                8,
                Coupling::Spline {
                    bins: 32,
                    bound: 3.0,
                },
            );
            h
        }),
    ];
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/blob_fields");
    for (name, h) in seeds {
        h.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut seed = postcard::to_stdvec(&h).expect("a header encodes");
        seed.push(1);
        seed.extend((0..=255u8).map(|b| b.wrapping_mul(37)));
        let path = dir.join(name);
        std::fs::write(&path, &seed).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let (_, valid, finite) = ncds_fuzz::blob_from_fields(&seed).expect("a header");
        println!(
            "{}: {} bytes, {} weights, valid {valid}, finite {finite}",
            path.display(),
            seed.len(),
            h.expected_payload_len() / 4
        );
    }
}
