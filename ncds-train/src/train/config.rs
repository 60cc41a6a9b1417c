//! Training settings and their defaults per model kind.

use ncds_embedded::blob::ModelKind;

/// Default epochs of the `ncds` and `anchored` kinds.
pub const DEFAULT_EPOCHS: usize = 300;
/// Default epochs of the `metric` kind (the default kind) on 2-D data:
/// with the 64-wide field and 32-wide couplings it fits the ten tuning
/// shapes better at 120 epochs than the wider model did at 200
/// (docs/results.md).
pub const DEFAULT_METRIC_EPOCHS: usize = 120;
/// Default epochs of the `metric` kind above 2-D: at 120 its models are
/// still far from fitted there (LASA-8D 5.1 mm per point at 120 epochs,
/// 3.2 at 480; docs/results.md, "Training length above 2-D").
pub const DEFAULT_METRIC_EPOCHS_ABOVE_2D: usize = 480;

/// The default number of epochs for `kind` on data of dimension `dim`.
pub fn default_epochs(kind: ModelKind, dim: usize) -> usize {
    match kind {
        ModelKind::Metric if dim <= 2 => DEFAULT_METRIC_EPOCHS,
        ModelKind::Metric => DEFAULT_METRIC_EPOCHS_ABOVE_2D,
        _ => DEFAULT_EPOCHS,
    }
}
/// Default bound of the fit check, a share of the data's normalization
/// scale (the largest coordinate distance of a sample from the target).
pub const DEFAULT_FIT_TOLERANCE: f64 = 0.10;
/// Default number of retries the fit check may start.
pub const DEFAULT_FIT_RETRIES: usize = 2;
/// Default factor on ε from one fit-check retry to the next.
pub const DEFAULT_FIT_EPS_FACTOR: f64 = 0.5;
/// Default bound of the fit check's reference test for the default kind on
/// 2-D data: retrain while the rollouts from the demo starts stay farther
/// from the demos than those of the kernel regression of the demos' own
/// velocities ([`reference_fit`](super::reference_fit)), which follows
/// them without a stability constraint. On the 30 LASA motions at seeds
/// 0–2 it retrains 10 of 90 jobs (BendedLine, Snake and Trapezoid at every
/// seed, Leaf_1 at one), each closer afterwards (docs/results.md).
pub const DEFAULT_FIT_REFERENCE: f64 = 1.0;
/// Default number of retrainings at the same ε the reference test may start.
pub const DEFAULT_FIT_REFERENCE_RETRIES: usize = 4;
/// Default downsampling factor.
pub const DEFAULT_DOWNSAMPLE: usize = 4;

/// Default weight of the manifold term of a latent model.
pub const DEFAULT_MANIFOLD_WEIGHT: f64 = 1.0;

/// Where a latent model's manifold term measures the demonstrations'
/// distance from the manifold `n = n*`
/// ([`Net::manifold_loss_and_grad`](crate::net::Net::manifold_loss_and_grad),
/// [`Net::manifold_data_loss_and_grad`](crate::net::Net::manifold_data_loss_and_grad)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ManifoldTerm {
    /// In the flow's coordinates: the mean of ‖n(x) − n*‖² over the demos.
    #[default]
    Flow,
    /// In data space, to first order: the mean of ‖J_ψ(x)⁻¹ (0, n(x) − n*)‖²
    /// over the demos.
    Data,
}

/// Training settings.
#[derive(Clone, Debug)]
pub struct TrainConfig {
    /// Seed: same seed, same data, same blob, byte for byte.
    pub seed: u64,
    /// Passes over the data.
    pub epochs: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Peak learning rate (cosine-decayed to 1 % of it).
    pub lr: f64,
    /// Gradient-norm clip.
    pub clip: f64,
    /// Keep every `downsample`-th sample.
    pub downsample: usize,
    /// Show a progress bar.
    pub progress: bool,
    /// Which loss.
    pub loss: Loss,
    /// Restart candidates (1 = no search): see [`train`](super::train()).
    pub restarts: usize,
    /// Epochs each restart candidate trains before the best one is kept.
    pub restart_epochs: usize,
    /// What ranks restart candidates.
    pub restart_by: RestartScore,
    /// Euler steps per rollout window of the step loss (1 = the one-step
    /// loss): see [`Net::window_loss_and_grad`](crate::net::Net::window_loss_and_grad).
    pub horizon: usize,
    /// The fit check's bound, as a share of the data's normalization scale:
    /// a trained model whose rollouts from the training demos' starts stay
    /// farther than this from the demos (mean per-point DTWD) is trained
    /// again from another initialization (see [`train`](super::train())).
    pub fit_tolerance: f64,
    /// Further full trainings at a relaxed ε the fit check may start (0 =
    /// measure only: no retraining at all, the reference test off).
    pub fit_retries: usize,
    /// Each retry's ε is the previous one's times this (1 = the same ε).
    pub fit_eps_factor: f64,
    /// The fit check's reference test: a model whose rollout fit is more
    /// than this many times the kernel reference's is trained again at the
    /// same ε from the next generator streams, up to
    /// `fit_reference_retries` times. `None`: [`DEFAULT_FIT_REFERENCE`] for
    /// the default kind on 2-D data, off otherwise (measured on the LASA
    /// motions only); `Some(0)`: off.
    pub fit_reference: Option<f64>,
    /// Retrainings the reference test may start.
    pub fit_reference_retries: usize,
    /// Noisy copies of the training pairs with a corrective velocity (see
    /// [`Augment`]); `None` trains on the demonstrations alone. Not used
    /// with rollout windows (`horizon` above 1).
    pub augment: Option<Augment>,
    /// Weight of a latent model's manifold term, the mean of
    /// `‖n(x) − n*‖²` over the demonstrations' samples, beside the velocity
    /// loss ([`Net::manifold_loss_and_grad`](crate::net::Net::manifold_loss_and_grad)).
    pub manifold_weight: f64,
    /// Which manifold term the weight multiplies.
    pub manifold_term: ManifoldTerm,
    /// The speed limit the blob carries (`Header::speed_limit`).
    pub speed_limit: SpeedLimit,
}

/// The speed limit of a trained model: where `‖f(x)‖` exceeds it, the
/// deployed velocity is `f(x)` scaled down to it (a positive rescaling:
/// the convergence theorem keeps its `V`, docs/method.md "Speed limit").
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SpeedLimit {
    /// The default: `DEFAULT_SPEED_LIMIT_FACTOR` times the fastest
    /// demonstrated speed on 2-D data and for direct (not latent) models
    /// above `UNLIMITED_UP_TO_DIM` dimensions, none otherwise
    /// (`limited_by_default`; measured in docs/results.md "Speed limit
    /// above 2-D": in 2-D the limit shortens far-start routes at no cost;
    /// from 4-D to 8-D some far starts then take longer than 3 durations;
    /// on the 20-D to 44-D lifts it brings every far start of the direct
    /// model to the target at 20 ms steps, where without it some diverge,
    /// and the latent models reach it from every start without it).
    Default,
    /// This many times the fastest speed of the training demonstrations
    /// (forward differences of the samples kept, physical units).
    OfDemos(f64),
    /// This limit, physical units per second.
    Fixed(f64),
    /// No limit: `f(x)` as the field gives it.
    Off,
}

/// The default speed limit ([`SpeedLimit::Default`]).
pub const DEFAULT_SPEED_LIMIT: SpeedLimit = SpeedLimit::Default;

/// The default limit's factor on the fastest demonstrated speed.
pub const DEFAULT_SPEED_LIMIT_FACTOR: f64 = 2.0;

/// From 3-D up to this dimension the default is no speed limit.
pub const UNLIMITED_UP_TO_DIM: usize = 8;

/// Whether [`SpeedLimit::Default`] limits a model of dimension `dim`
/// (`latent`: with the latent option).
pub fn limited_by_default(dim: usize, latent: bool) -> bool {
    dim == 2 || (dim > UNLIMITED_UP_TO_DIM && !latent)
}

impl SpeedLimit {
    /// The limit of a model (`latent`: with the latent option) of the
    /// demonstrations `ds` (physical units per second).
    pub fn resolve(self, ds: &crate::data::Dataset, latent: bool) -> Option<f32> {
        match self {
            SpeedLimit::Default if limited_by_default(ds.dim(), latent) => {
                SpeedLimit::OfDemos(DEFAULT_SPEED_LIMIT_FACTOR).resolve(ds, latent)
            }
            SpeedLimit::Default | SpeedLimit::Off => None,
            SpeedLimit::OfDemos(k) => Some((k * ds.max_speed()) as f32),
            SpeedLimit::Fixed(v) => Some(v as f32),
        }
        .filter(|v| v.is_finite() && *v > 0.0)
    }
}

impl std::str::FromStr for SpeedLimit {
    type Err = String;

    /// `none`, `Kx` (K times the fastest demonstrated speed) or a speed in
    /// the data's units per second.
    fn from_str(s: &str) -> Result<Self, String> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if s == "none" {
            return Ok(SpeedLimit::Off);
        }
        let (number, factor) = match s.strip_suffix('x') {
            Some(k) => (k, true),
            None => (s, false),
        };
        match number.parse::<f64>() {
            Ok(v) if positive(v) && factor => Ok(SpeedLimit::OfDemos(v)),
            Ok(v) if positive(v) => Ok(SpeedLimit::Fixed(v)),
            _ => Err(format!(
                "`{s}`: expected `none`, a factor on the fastest demonstrated speed such as `2x`, or a positive speed in the data's units per second"
            )),
        }
    }
}

/// Corrective noise: `copies` extra copies of every training pair `(x, v)`,
/// each `(x + δ, v − gain · δ)` with `δ` uniform of standard deviation
/// `sigma` (physical units; by default [`DEFAULT_AUGMENT_SIGMA_OF_SCALE`] of
/// the data's normalization scale) per coordinate. The field learns to return to
/// the demonstrations at rate `gain` (1/s) from up to ≈ `√3 · sigma` away.
/// An epoch still draws as many rows as there are demonstration samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Augment {
    /// Noisy copies per pair.
    pub copies: usize,
    /// Standard deviation of the offset, physical units (`None`: the
    /// default share of the data's scale).
    pub sigma: Option<f64>,
    /// Return rate toward the demonstration, 1/s.
    pub gain: f64,
}

/// The default deviation of the corrective-noise offset, as a share of the
/// data's normalization scale (the largest coordinate distance of a sample
/// from the target): 1.7–3 mm on the LASA shapes.
pub const DEFAULT_AUGMENT_SIGMA_OF_SCALE: f64 = 0.06;

/// What ranks the candidates of a restart search.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum RestartScore {
    /// The last warm-up epoch's training loss.
    #[default]
    Loss,
    /// The mean per-point DTWD between the training demos and explicit
    /// Euler rollouts from their starts at their own mean step (`f64`,
    /// model units): what the one-step loss cannot see.
    Rollout,
}

/// The training loss.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Loss {
    /// `‖x_{t+1} − (x_t + Δt f(x_t))‖² / Δt²`: the paper's one-step loss,
    /// i.e. the squared error against forward-difference velocities.
    #[default]
    Step,
    /// Velocity MSE against central-difference velocities
    /// `(x_{t+1} − x_{t−1}) / (t_{t+1} − t_{t−1})` (forward/backward at the ends).
    Velocity,
}

impl TrainConfig {
    /// The defaults for `kind` on data of dimension `dim` (the epoch count
    /// and the corrective noise depend on them).
    pub fn for_kind(kind: ModelKind, dim: usize) -> Self {
        Self {
            epochs: default_epochs(kind, dim),
            augment: default_augment(kind),
            ..Self::default()
        }
    }
}

/// The default corrective noise of the default kind: one noisy copy of
/// every pair, deviation [`DEFAULT_AUGMENT_SIGMA_OF_SCALE`] of the scale,
/// return rate 2 1/s.
pub const DEFAULT_AUGMENT: Augment = Augment {
    copies: 1,
    sigma: None,
    gain: 2.0,
};

/// The default corrective noise for `kind`: [`DEFAULT_AUGMENT`] for
/// `metric`; none for `ncds` (kept as the paper trains it) and `anchored`.
pub fn default_augment(kind: ModelKind) -> Option<Augment> {
    match kind {
        ModelKind::Metric => Some(DEFAULT_AUGMENT),
        _ => None,
    }
}

impl TrainConfig {
    /// The reference test's bound for a model of `kind` on data of
    /// dimension `dim`, if it is on.
    pub fn fit_reference_for(&self, kind: ModelKind, dim: usize) -> Option<f64> {
        match self.fit_reference {
            None => (kind == ModelKind::Metric && dim == 2).then_some(DEFAULT_FIT_REFERENCE),
            Some(r) if r > 0.0 => Some(r),
            Some(_) => None,
        }
    }
}

impl Default for TrainConfig {
    /// The defaults of the default kind (`metric`).
    fn default() -> Self {
        Self {
            seed: 0,
            epochs: DEFAULT_METRIC_EPOCHS,
            batch: 128,
            lr: 5e-3,
            clip: 1.0,
            downsample: DEFAULT_DOWNSAMPLE,
            progress: true,
            loss: Loss::Step,
            restarts: 1,
            restart_epochs: 20,
            restart_by: RestartScore::Loss,
            horizon: 1,
            augment: Some(DEFAULT_AUGMENT),
            fit_tolerance: DEFAULT_FIT_TOLERANCE,
            fit_retries: DEFAULT_FIT_RETRIES,
            fit_eps_factor: DEFAULT_FIT_EPS_FACTOR,
            fit_reference: None,
            fit_reference_retries: DEFAULT_FIT_REFERENCE_RETRIES,
            manifold_weight: DEFAULT_MANIFOLD_WEIGHT,
            manifold_term: ManifoldTerm::default(),
            speed_limit: DEFAULT_SPEED_LIMIT,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_speed_limit_acts_in_2d_and_on_direct_models_above_8d() {
        let limited = |latent| -> Vec<usize> {
            (1..=64)
                .filter(|&d| limited_by_default(d, latent))
                .collect()
        };
        assert_eq!(
            limited(false),
            [&[2][..], &(9..=64).collect::<Vec<_>>()].concat()
        );
        assert_eq!(limited(true), [2]);
    }

    #[test]
    fn the_default_kind_trains_four_times_longer_above_2d() {
        assert_eq!(default_epochs(ModelKind::Metric, 2), 120);
        for dim in [3, 6, 7, 8, 44] {
            assert_eq!(default_epochs(ModelKind::Metric, dim), 480, "D = {dim}");
            assert_eq!(TrainConfig::for_kind(ModelKind::Metric, dim).epochs, 480);
        }
        for kind in [ModelKind::Ncds, ModelKind::Anchored] {
            assert_eq!(default_epochs(kind, 2), 300);
            assert_eq!(default_epochs(kind, 8), 300);
        }
    }
}
