//! Shared fixtures: small random (untrained) models of every kind.
#![allow(dead_code)]

use ncds_embedded::blob::{Coupling, FieldKind, ModelKind};
use ncds_embedded::Activation;
use ncds_train::net::Net;
use ncds_train::spec::ModelSpec;
use ncds_train::train::Trained;
use rand::{Rng, SeedableRng};

/// A small spec of `kind` in dimension `dim`.
pub fn spec(kind: ModelKind, dim: usize) -> ModelSpec {
    ModelSpec {
        kind,
        dim,
        hidden: 12,
        activation: Activation::Tanh,
        field: FieldKind::Network,
        eps: 0.5,
        skew: false,
        unconstrained: false,
        quadrature: 8,
        flow_layers: 4,
        flow_hidden: 8,
        max_log_scale: 1.0,
        coupling: Coupling::Affine,
        latent: None,
    }
}

/// `spec` with spline couplings of `bins` bins on `[−bound, bound]`.
pub fn with_splines(spec: ModelSpec, bins: u8, bound: f32) -> ModelSpec {
    ModelSpec {
        coupling: Coupling::Spline { bins, bound },
        ..spec
    }
}

/// A small default-kind spec in dimension `dim` with the latent option:
/// the field on `latent` coordinates, the rest decaying at `decay`.
pub fn latent_spec(dim: usize, latent: usize, decay: f32) -> ModelSpec {
    ModelSpec {
        latent: Some(ncds_embedded::blob::LatentSpec {
            dim: latent as u16,
            decay,
        }),
        ..spec(ModelKind::Metric, dim)
    }
}

/// A model with random parameters (flow perturbed away from the identity),
/// normalization scale 50 around the target `(10, -20, …)`.
pub fn random_model(spec: &ModelSpec, seed: u64) -> Trained {
    let mut h = spec.header();
    h.scale = 50.0;
    h.shift = (0..spec.dim)
        .map(|k| if k == 0 { 10.0 } else { -20.0 })
        .collect();
    h.bounds_lo = (0..spec.dim).map(|_| -200.0).collect();
    h.bounds_hi = (0..spec.dim).map(|_| 200.0).collect();
    let net = Net::new(h);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut p = net.init(&mut rng);
    for x in p.iter_mut() {
        *x += rng.gen_range(-0.2..0.2);
        // Round to f32 so the f64 and f32 paths see the same weights.
        *x = *x as f32 as f64;
    }
    Trained {
        net,
        params: p,
        seconds: 0.0,
    }
}

/// Random physical points in `[-100, 100]^D`.
pub fn points(dim: usize, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| (0..dim).map(|_| rng.gen_range(-100.0..100.0)).collect())
        .collect()
}
