//! The SEDS baseline (Khansari-Zadeh & Billard 2011, "Learning Stable
//! Nonlinear Dynamical Systems With Gaussian Mixture Models"): Gaussian
//! mixture regression `f(y) = Σ_k h_k(y) A_k y` whose components satisfy
//! SEDS's stability constraints `A_k + A_kᵀ ≺ 0`, fitted to the
//! demonstrations' velocities (the paper's MSE objective).
//!
//! The constraints are kept by the parameterization instead of by a
//! constrained solver: each `A_k` is `−(J_kᵀJ_k + εI) + (S_k − S_kᵀ)`, and
//! every matrix whose symmetric part is `≼ −εI` has this form, so the
//! unconstrained problem over `(J_k, S_k)` is the constrained problem over
//! `A_k` with margin ε. The mixture (weights, means, covariances through
//! the precision's Cholesky factor) is optimized jointly with the `A_k`,
//! as in SEDS, from an EM fit of the states (`init`). Optimizer: full-
//! batch Adam with a cosine schedule; the iterate with the lowest loss is
//! kept. The result deploys as kind `seds` ([`ncds_embedded::gmr`]).

mod init;
mod mixture;
#[cfg(test)]
mod tests;

pub use init::stable_raw;
pub use mixture::Mixture;

use crate::data::Dataset;
use crate::spec::ModelSpec;
use crate::train::{dataset_header, training_pairs, Loss};
use ncds_embedded::blob::{FieldKind, FitCheck, Header, ModelKind, TrainMeta};
use ncds_embedded::Activation;
use std::time::Instant;

/// Default number of Gaussians (of 4, 6, 8 and 10, the best rollout fit
/// on Angle, Sshape, GShape and CShape; docs/method.md).
pub const DEFAULT_COMPONENTS: usize = 8;
/// Default stability margin ε (1/s in model coordinates): every `A_k` has
/// its symmetric part `≼ −εI`. SEDS itself asks only for `≺ 0`; of 0.01,
/// 0.02, 0.05 and 0.1 a small margin fits best, and 0.02 still bounds the
/// rate away from 0.
pub const DEFAULT_EPS: f32 = 0.02;
/// Default optimizer iterations (full batch).
pub const DEFAULT_ITERATIONS: usize = 2000;
/// Default peak learning rate.
pub const DEFAULT_LR: f64 = 1e-2;
/// Gradient-norm clip.
const CLIP: f64 = 10.0;

/// The settings of a SEDS fit.
#[derive(Clone, Debug)]
pub struct SedsConfig {
    /// Number of Gaussians `K`.
    pub components: usize,
    /// Stability margin ε (1/s, model coordinates).
    pub eps: f32,
    /// Optimizer iterations.
    pub iterations: usize,
    /// Peak learning rate (cosine-decayed to 1 % of it).
    pub lr: f64,
    /// Seed of the k-means++ start.
    pub seed: u64,
    /// The fit check's bound, a share of the data's scale (reported only:
    /// SEDS has no retries).
    pub fit_tolerance: f64,
}

impl Default for SedsConfig {
    fn default() -> Self {
        Self {
            components: DEFAULT_COMPONENTS,
            eps: DEFAULT_EPS,
            iterations: DEFAULT_ITERATIONS,
            lr: DEFAULT_LR,
            seed: 0,
            fit_tolerance: crate::train::DEFAULT_FIT_TOLERANCE,
        }
    }
}

/// The model structure of a SEDS fit in dimension `dim`.
pub fn spec(dim: usize, cfg: &SedsConfig) -> ModelSpec {
    ModelSpec {
        latent: None,
        kind: ModelKind::Seds,
        dim,
        hidden: cfg.components,
        activation: Activation::Tanh,
        field: FieldKind::Linear,
        eps: cfg.eps,
        skew: true,
        unconstrained: false,
        quadrature: 1,
        flow_layers: 0,
        flow_hidden: 0,
        max_log_scale: 0.0,
        coupling: ncds_embedded::blob::Coupling::Affine,
    }
}

/// A fitted SEDS model: its header and `f64` parameters.
#[derive(Clone, Debug)]
pub struct Trained {
    /// The blob header (normalization, bounds, metadata).
    pub header: Header,
    /// The parameters, in the blob's layout.
    pub params: Vec<f64>,
    /// Wall time of the fit (s).
    pub seconds: f64,
}

impl Trained {
    /// The mixture's structure.
    pub fn mixture(&self) -> Mixture {
        Mixture {
            dim: self.header.dim as usize,
            components: self.header.hidden as usize,
            form: self.header.form(),
        }
    }

    /// The blob bytes: header plus the parameters rounded to `f32`.
    pub fn to_blob(&self) -> Vec<u8> {
        let w: Vec<f32> = self.params.iter().map(|&x| x as f32).collect();
        ncds_embedded::blob::encode(self.header.clone(), &w).expect("header encodes")
    }
}

/// Fits SEDS to `ds` (already preprocessed): velocity pairs as `train
/// --loss velocity` makes them (central differences, the target with zero
/// velocity), in the normalization every kind uses.
pub fn train(ds: &Dataset, cfg: &SedsConfig) -> Trained {
    let start = Instant::now();
    let mut header = dataset_header(&spec(ds.dim(), cfg), ds);
    let scale = header.scale as f64;
    let shift: Vec<f64> = header.shift.iter().map(|&v| v as f64).collect();
    let (ys, vs) = training_pairs(ds, scale, &shift, Loss::Velocity);
    let mix = Mixture {
        dim: ds.dim(),
        components: cfg.components,
        form: header.form(),
    };
    let mut p = init::initial(&mix, ys.view(), vs.view(), cfg.seed);
    let mut adam = crate::train::Adam::new(p.len());
    let mut grad = vec![0.0; p.len()];
    let mut best = (f64::INFINITY, p.clone());
    for it in 0..cfg.iterations {
        grad.fill(0.0);
        let loss = mix.loss_and_grad(&p, ys.view(), vs.view(), &mut grad);
        if loss < best.0 {
            best = (loss, p.clone());
        }
        let lr = crate::train::cosine_lr(cfg.lr, it as f64 / cfg.iterations.max(1) as f64);
        adam.update(&mut p, &grad, crate::train::clip_factor(&grad, CLIP), lr);
    }
    grad.fill(0.0);
    let last = mix.loss_and_grad(&p, ys.view(), vs.view(), &mut grad);
    if last < best.0 {
        best = (last, p);
    }
    let (loss, params) = best;
    let (mean, max) = rollout_dtwd(&mix, &params, ds, scale, &shift);
    header.meta = TrainMeta {
        manifold_loss: None,
        seed: cfg.seed,
        epochs: cfg.iterations as u32,
        loss: loss as f32,
        source: header.meta.source.clone(),
        fit: Some(FitCheck {
            dtwd_mean: (mean * scale) as f32,
            dtwd_max: (max * scale) as f32,
            tolerance: (cfg.fit_tolerance * scale) as f32,
            trainings: 1,
        }),
    };
    Trained {
        header,
        params,
        seconds: start.elapsed().as_secs_f64(),
    }
}

/// The fit check of `train` for a mixture: per-point DTWD between each
/// demo and an explicit Euler rollout from its start at its mean step, in
/// model units, `(mean, max)` over the demos (infinite if one diverges).
pub fn rollout_dtwd(
    mix: &Mixture,
    p: &[f64],
    ds: &Dataset,
    scale: f64,
    shift: &[f64],
) -> (f64, f64) {
    let a = mix.matrices(p);
    let demos: Vec<(Vec<Vec<f64>>, f64)> = ds
        .demos
        .iter()
        .map(|demo| {
            let xs = demo
                .x
                .iter()
                .map(|x| crate::train::model_coords(x, scale, shift))
                .collect();
            (xs, demo.mean_step())
        })
        .collect();
    crate::train::rollout_fit(demos.iter().map(|(xs, dt)| (&xs[..], *dt)), |y| {
        mix.velocity(p, &a, y)
    })
}
