//! Training: Adam on the velocity loss, both cores, deterministic (same
//! seed and data, same blob, byte for byte).
//!
//! - [`config`](TrainConfig): the settings and their defaults per kind;
//! - `pairs`: the velocity pairs, rollout windows and noisy copies fitted;
//! - `objective`: the loss and gradient of one run on them;
//! - `optimizer` and `candidate`: Adam and one optimization run;
//! - `restart`: the search over initializations;
//! - `export`: the header a dataset implies and the blob.

mod candidate;
mod config;
mod export;
mod objective;
mod optimizer;
mod pairs;
mod reference;
mod restart;
#[cfg(test)]
mod tests;

pub use config::{
    default_augment, default_epochs, Augment, Loss, ManifoldTerm, RestartScore, SpeedLimit,
    TrainConfig, DEFAULT_AUGMENT, DEFAULT_AUGMENT_SIGMA_OF_SCALE, DEFAULT_DOWNSAMPLE,
    DEFAULT_EPOCHS, DEFAULT_FIT_EPS_FACTOR, DEFAULT_FIT_REFERENCE, DEFAULT_FIT_REFERENCE_RETRIES,
    DEFAULT_FIT_RETRIES, DEFAULT_FIT_TOLERANCE, DEFAULT_MANIFOLD_WEIGHT, DEFAULT_METRIC_EPOCHS,
    DEFAULT_METRIC_EPOCHS_ABOVE_2D, DEFAULT_SPEED_LIMIT,
};
pub use export::dataset_header;
pub use objective::{rollout_fit, ManifoldTerms};
pub use optimizer::{clip_factor, cosine_lr, Adam};
pub(crate) use pairs::model_coords;
pub use pairs::{training_pairs, training_windows, Windows};
pub use reference::{reference_fit, KernelField, REFERENCE_BANDWIDTH};

use crate::data::Dataset;
use crate::net::Net;
use crate::spec::ModelSpec;
use ncds_embedded::blob::{FitCheck, TrainMeta};
use objective::TrainingSet;
use std::time::Instant;

/// A trained model: header (normalization, bounds, metadata) and `f64` parameters.
#[derive(Clone, Debug)]
pub struct Trained {
    /// The network structure.
    pub net: Net,
    /// Best parameters seen.
    pub params: Vec<f64>,
    /// Wall time of training (s); not stored in the blob.
    pub seconds: f64,
    /// A latent model's manifold term in data space, to first order
    /// ([`ManifoldTerm::Data`]); the blob keeps the flow-coordinate one.
    pub manifold_data: Option<f64>,
}

/// Trains `spec` on `ds` (already preprocessed).
///
/// With `cfg.restarts = K > 1`, K candidates (different initializations and
/// orders) first train `cfg.restart_epochs` epochs each on the same schedule;
/// the one with the lowest loss continues to `cfg.epochs`. Those warm-up
/// epochs count toward the winner's budget, so the search costs
/// `(K − 1) · restart_epochs` extra epochs.
///
/// At the end the fit check rolls the model out from every training demo's
/// start ([`FitCheck`]). If the mean per-point DTWD exceeds
/// `cfg.fit_tolerance` of the data's scale, the whole training (search
/// included) runs again on the next generator streams with ε multiplied by
/// `cfg.fit_eps_factor`, up to `cfg.fit_retries` times, and the model with
/// the lowest mean is kept (its header carries the ε it was trained with).
/// The one-step loss cannot see a model whose rollouts cut across a loop of
/// the demonstrations, the rollouts can; and a floor ε too high for demos
/// that linger far from the target is the usual cause (docs/method.md).
///
/// With the reference test on ([`TrainConfig::fit_reference_for`]; never
/// with `cfg.fit_retries = 0`, which only measures), a
/// model within that bound whose mean is above `cfg.fit_reference` times
/// the [`reference_fit`] of the same demos trains again at the same ε on
/// the next streams, up to `cfg.fit_reference_retries` times: its ε is not
/// what keeps it from the demos, its initialization is. The header's
/// tolerance is the bound in force, the lower of the two.
pub fn train(spec: &ModelSpec, ds: &Dataset, cfg: &TrainConfig) -> Trained {
    let start = Instant::now();
    let streams = cfg.restarts.max(1);
    let warm = restart::warm_up_epochs(cfg);
    let per_training = cfg.epochs + (streams - 1) * warm;
    let bar = progress_bar(cfg, per_training);
    let mut kept: Option<Kept> = None;
    let mut trainings = 0;
    // Retries so far that relaxed ε, and that kept it.
    let (mut relaxed, mut same_eps) = (0, 0);
    let mut reference_bound = None;
    loop {
        if trainings > 0 {
            bar.inc_length(per_training as u64);
        }
        // Each retry starts from fresh generator streams, the contraction
        // floor relaxed by `fit_eps_factor` once per failed tolerance.
        let mut spec_r = spec.clone();
        spec_r.eps = (spec.eps as f64 * cfg.fit_eps_factor.powi(relaxed as i32)) as f32;
        let ts = TrainingSet::new(&spec_r, ds, cfg);
        let ob = ts.objective(cfg);
        // With no retries the check only measures: no reference either.
        if trainings == 0 && cfg.fit_retries > 0 {
            reference_bound = cfg
                .fit_reference_for(spec.kind, ts.net.dim())
                .map(|r| r * ob.reference_dtwd().0)
                .filter(|b| b.is_finite());
        }
        let mut run = restart::search(&ts, &ob, &bar, trainings * streams);
        for _ in warm..cfg.epochs {
            run.epoch(&ob);
            bar.set_message(format!("{:.3e}", run.last_loss));
            bar.inc(1);
        }
        let (loss, params) = run.into_kept(&ob);
        let manifold = ts.net.header.latent.map(|_| ob.manifold_terms(&params));
        let (mean, max) = ob.rollout_dtwd(&params);
        trainings += 1;
        let within_tolerance = mean <= cfg.fit_tolerance;
        let within_reference = reference_bound.is_none_or(|b| mean <= b);
        if kept.as_ref().is_none_or(|k| mean < k.mean) {
            let TrainingSet { net, .. } = ts;
            kept = Some(Kept {
                net,
                loss,
                manifold,
                mean,
                max,
                params,
            });
        }
        if !within_tolerance && relaxed < cfg.fit_retries {
            relaxed += 1;
        } else if within_tolerance && !within_reference && same_eps < cfg.fit_reference_retries {
            same_eps += 1;
        } else {
            break;
        }
    }
    bar.finish_and_clear();
    let Kept {
        mut net,
        loss,
        manifold,
        mean,
        max,
        params,
    } = kept.expect("at least one training");
    let scale = net.header.scale as f64;
    net.header.speed_limit = cfg.speed_limit.resolve(ds, net.header.latent.is_some());
    net.header.meta = TrainMeta {
        seed: cfg.seed,
        epochs: cfg.epochs as u32,
        loss: loss as f32,
        source: net.header.meta.source.clone(),
        manifold_loss: manifold.map(|m| m.flow as f32),
        fit: Some(FitCheck {
            dtwd_mean: (mean * scale) as f32,
            dtwd_max: (max * scale) as f32,
            tolerance: (reference_bound.map_or(cfg.fit_tolerance, |b| b.min(cfg.fit_tolerance))
                * scale) as f32,
            trainings: trainings.min(u8::MAX as usize) as u8,
        }),
    };
    Trained {
        net,
        params,
        seconds: start.elapsed().as_secs_f64(),
        manifold_data: manifold.map(|m| m.data),
    }
}

/// The best training so far: its network (header with its ε), loss,
/// manifold term (latent models),
/// rollout fit `(mean, max)` in model units and parameters.
struct Kept {
    net: Net,
    loss: f64,
    /// The manifold term of a latent model, in both forms.
    manifold: Option<ManifoldTerms>,
    mean: f64,
    max: f64,
    params: Vec<f64>,
}

/// A bar over `epochs` epochs, or a hidden one without `cfg.progress`.
fn progress_bar(cfg: &TrainConfig, epochs: usize) -> indicatif::ProgressBar {
    if !cfg.progress {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(epochs as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} epochs  loss {msg}  eta {eta}",
        )
        .expect("template"),
    );
    bar
}
