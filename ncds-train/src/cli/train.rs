//! `ncds-train train`: fit a model to demonstrations and write its blob.

use super::demo_args::TrainingData;
use crate::data;
use crate::deployed;
use crate::seds;
use crate::spec::{self, ModelSpec};
use crate::train::{self, Augment, Loss, RestartScore, TrainConfig};
use crate::units::Lengths;
use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use ncds_embedded::blob::{Coupling, FieldKind, LatentSpec, ModelKind};
use ncds_embedded::Activation;
use std::path::PathBuf;

/// `--kind` / `--kinds` values.
#[derive(Clone, Copy, ValueEnum)]
pub(super) enum KindArg {
    /// The default: the anchored field in the coordinates of a learned
    /// coupling flow ψ; converges to the target from every start.
    Metric,
    /// The paper's model, learned `x0` and `ẋ0`: no convergence guarantee.
    Ncds,
    /// The field pinned to the target: converges at rate ε, without a flow.
    Anchored,
    /// The SEDS baseline (Gaussian mixture regression, stable components).
    Seds,
}

impl From<KindArg> for ModelKind {
    fn from(k: KindArg) -> Self {
        match k {
            KindArg::Metric => ModelKind::Metric,
            KindArg::Ncds => ModelKind::Ncds,
            KindArg::Anchored => ModelKind::Anchored,
            KindArg::Seds => ModelKind::Seds,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum ActivationArg {
    Tanh,
    Softplus,
    Sigmoid,
}

#[derive(Clone, Copy, ValueEnum)]
enum FieldArg {
    Network,
    Linear,
}

/// `--coupling` values: the flow's scalar bijection.
#[derive(Clone, Copy, ValueEnum)]
enum CouplingArg {
    /// `b ↦ b e^s + t`.
    Affine,
    /// Monotone rational-quadratic splines (Durkan et al. 2019).
    Spline,
}

/// `--preset` values: named structures for a deployment target.
#[derive(Clone, Copy, ValueEnum)]
pub(super) enum PresetArg {
    /// A 1 kHz control loop on a 168 MHz Cortex-M4F: the default kind with
    /// H = 32, Q = 4 and 8 couplings × 16, spline couplings of 4 bins for
    /// 2-D data and affine ones above, 5 couplings for pose models and 6
    /// for latent models above 2-D (docs/mcu.md).
    #[value(name = "m4f-1khz")]
    M4f1khz,
}

/// The arguments of `train`.
#[derive(clap::Args)]
pub struct TrainArgs {
    #[command(flatten)]
    data: TrainingData,
    /// Output blob.
    #[arg(short = 'o', long = "output")]
    output: PathBuf,
    /// Seed of the initialization, the minibatch order and the corrective
    /// noise: the same seed and flags give the same blob, byte for byte.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Hidden width of the Jacobian network [default: 32 for metric on
    /// 2-D data, 64 above, 100 for ncds and anchored].
    #[arg(long, value_parser = super::count::<1>)]
    hidden: Option<usize>,
    /// A named structure for a deployment target: `m4f-1khz`, the default
    /// kind sized for a 1 kHz loop on a 168 MHz Cortex-M4F (H = 32, Q = 4,
    /// 8 couplings × 16, 5 for pose models and 6 for latent models above 2-D; spline couplings of 4 bins for
    /// 2-D data, affine above; docs/mcu.md). Replaces --hidden, --quadrature, --flow-layers,
    /// --flow-hidden, --coupling and --spline-bins.
    #[arg(long, value_enum, conflicts_with_all = ["hidden", "quadrature", "flow_layers", "flow_hidden", "coupling", "spline_bins"])]
    preset: Option<PresetArg>,
    /// Gauss–Legendre nodes [default: 4 for metric on 2-D data, 8
    /// otherwise].
    #[arg(long, value_parser = super::count::<1>)]
    quadrature: Option<usize>,
    /// Passes over the data [default: 120 for metric on 2-D data, 480
    /// above, 300 for ncds and anchored, 2000 full-batch iterations for
    /// seds].
    #[arg(long, value_parser = super::count::<1>)]
    epochs: Option<usize>,
    /// Gaussians of the seds kind [default: 8].
    #[arg(long)]
    components: Option<usize>,
    /// Model kind; each states its guarantee (docs/method.md).
    #[arg(long, value_enum, default_value = "metric")]
    kind: KindArg,
    /// Add the skew-symmetric part to Ĵ.
    #[arg(long, overrides_with = "no_skew")]
    skew: bool,
    /// No skew-symmetric part (the default).
    #[arg(long)]
    no_skew: bool,
    /// Use the network output as Ĵ (ablation; no guarantee).
    #[arg(long)]
    unconstrained: bool,
    /// Hidden activation of the Jacobian network.
    #[arg(long, value_enum, default_value = "tanh")]
    activation: ActivationArg,
    /// Field of the metric kind: network (default) or linear (contracting in the metric J_ψᵀJ_ψ).
    #[arg(long, value_enum, default_value = "network")]
    field: FieldArg,
    /// Contraction floor ε, 1/s in model coordinates.
    #[arg(long)]
    eps: Option<f32>,
    /// Coupling layers of the metric kind's flow [default: 8].
    #[arg(long, value_parser = super::count::<1>)]
    flow_layers: Option<usize>,
    /// Width of each coupling conditioner [default: 16 on 2-D data, 32
    /// above].
    #[arg(long, value_parser = super::count::<1>)]
    flow_hidden: Option<usize>,
    /// Bound on each coupling log-scale (affine couplings).
    #[arg(long, default_value_t = spec::DEFAULT_MAX_LOG_SCALE)]
    max_log_scale: f32,
    /// The coupling layers' bijection: affine, or monotone
    /// rational-quadratic splines (docs/method.md) [default: spline on 2-D
    /// data and for --latent models up to 7-D, affine above].
    #[arg(long, value_enum)]
    coupling: Option<CouplingArg>,
    /// Bins of each spline, 2 to 32 [default: 4 on 2-D data, 8 above].
    #[arg(long)]
    spline_bins: Option<u8>,
    /// Half-width of the interval each spline reshapes, in model
    /// coordinates (the data span [-1, 1]); the identity outside.
    #[arg(long, default_value_t = spec::DEFAULT_SPLINE_BOUND)]
    spline_bound: f32,
    /// Minibatch size (training pairs per gradient step, at least 2).
    #[arg(long, default_value_t = 128, value_parser = super::count::<2>)]
    batch: usize,
    /// Peak learning rate [default: 5e-3; 1e-2 for seds].
    #[arg(long)]
    lr: Option<f64>,
    /// Restart candidates: each trains --restart-epochs epochs from its own
    /// initialization, the lowest-loss one continues (1 = no search).
    #[arg(long, default_value_t = TrainConfig::default().restarts, value_parser = super::count::<1>)]
    restarts: usize,
    /// Epochs per restart candidate before the best is kept.
    #[arg(long, default_value_t = TrainConfig::default().restart_epochs, value_parser = super::count::<1>)]
    restart_epochs: usize,
    /// What ranks restart candidates: their training loss, or the DTWD
    /// of their rollouts from the training demos' starts.
    #[arg(long, value_enum, default_value_t = TrainConfig::default().restart_by)]
    restart_by: RestartScore,
    /// Rollout windows for the step loss: from each sample, N explicit
    /// Euler steps at the demo's own time step, compared with the next N
    /// samples and back-propagated through (1 = the one-step loss).
    #[arg(long, default_value_t = TrainConfig::default().horizon)]
    horizon: usize,
    /// Corrective noise: this many noisy copies of every training pair,
    /// each moved by a uniform offset of deviation --augment-sigma
    /// with a velocity that returns at --augment-gain (1/s).
    /// 0 = the demonstrations alone [default: 1 for metric, 0 for ncds
    /// and anchored].
    #[arg(long)]
    augment_copies: Option<usize>,
    /// Deviation of the corrective-noise offset in data units (mm for
    /// LASA) [default: 6 % of the data's normalization scale].
    #[arg(long)]
    augment_sigma: Option<f64>,
    /// Return rate of the corrective noise, 1/s.
    #[arg(long, default_value_t = train::DEFAULT_AUGMENT.gain)]
    augment_gain: f64,
    /// Fit check: a model whose rollouts from the training demos' starts
    /// stay farther from the demos than this share of the data's scale
    /// (mean per-point DTWD) is trained again from another initialization
    /// with ε relaxed by --fit-eps-factor.
    #[arg(long, default_value_t = train::DEFAULT_FIT_TOLERANCE)]
    fit_tolerance: f64,
    /// Retries the fit check may start at a relaxed ε (0 = measure and
    /// report only: no retraining at all, the reference test off).
    #[arg(long, default_value_t = train::DEFAULT_FIT_RETRIES)]
    fit_retries: usize,
    /// Each fit-check retry multiplies ε by this (1 = retry at the same ε).
    #[arg(long, default_value_t = train::DEFAULT_FIT_EPS_FACTOR)]
    fit_eps_factor: f64,
    /// Fit check's reference test: a model whose rollout fit is more than R
    /// times that of a kernel regression of the demos' own velocities is
    /// trained again at the same ε from another initialization, up to
    /// --fit-reference-retries times, the best kept [default: 1 for the
    /// metric kind on 2-D data, off otherwise; 0 = off].
    #[arg(long, value_name = "R")]
    fit_reference: Option<f64>,
    /// Retrainings the reference test may start.
    #[arg(long, default_value_t = train::DEFAULT_FIT_REFERENCE_RETRIES)]
    fit_reference_retries: usize,
    /// The latent option of the metric kind: the contractive field acts on
    /// the first d coordinates of the flow ψ, the other D − d decay to the
    /// target's at --decay (1 ≤ d < D).
    #[arg(long, value_name = "d")]
    latent: Option<usize>,
    /// Decay rate k of a latent model's off-manifold coordinates, 1/s.
    #[arg(long, default_value_t = spec::DEFAULT_LATENT_DECAY)]
    decay: f32,
    /// Weight of a latent model's manifold term (mean ‖n − n*‖² over the
    /// demonstrations) beside the velocity loss.
    #[arg(long, default_value_t = train::DEFAULT_MANIFOLD_WEIGHT)]
    manifold_weight: f64,
    /// Where a latent model's manifold term measures the demonstrations'
    /// distance from the manifold: `flow`, ‖n − n*‖² in the flow's
    /// coordinates, or `data`, ‖J_ψ⁻¹ (0, n − n*)‖², the data-space step
    /// onto the manifold to first order.
    #[arg(long, value_enum, default_value_t = train::ManifoldTerm::default())]
    manifold_term: train::ManifoldTerm,
    /// Speed limit of the deployed velocity: `Kx` (K times the fastest
    /// demonstrated speed), a speed in the data's units per second, or
    /// `none`. Where ‖f(x)‖ exceeds it, f(x) is scaled down to it along its
    /// direction (convergence is kept; docs/method.md "Speed limit")
    /// [default: 2x on 2-D data and for direct models above 8-D, none
    /// otherwise; none for the paper's ncds kind; the seds kind has none].
    #[arg(long)]
    speed_limit: Option<train::SpeedLimit>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl TrainArgs {
    /// Refuses combinations of flags that have no meaning.
    fn check(&self) -> Result<()> {
        if self.horizon == 0 || (self.horizon > 1 && self.data.loss != Loss::Step) {
            bail!("--horizon must be at least 1, and above 1 only with --loss step");
        }
        if self.augment_copies.is_some_and(|c| c > 0) && self.horizon > 1 {
            bail!("--augment-copies needs --horizon 1 (windows follow the demonstrations)");
        }
        if self
            .augment_sigma
            .is_some_and(|s| !(s.is_finite() && s > 0.0))
        {
            bail!("--augment-sigma must be positive");
        }
        if !(self.augment_gain.is_finite() && self.augment_gain >= 0.0) {
            bail!("--augment-gain must be non-negative");
        }
        if !(self.fit_tolerance.is_finite() && self.fit_tolerance >= 0.0) {
            bail!("--fit-tolerance must be a non-negative share of the data's scale");
        }
        if self.eps.is_some_and(|e| !(e.is_finite() && e > 0.0)) {
            bail!("--eps must be positive: the floor ε of Ĵ = −(JᵀJ + εI) is the rate every kind's guarantee rests on");
        }
        if !(self.fit_eps_factor > 0.0 && self.fit_eps_factor <= 1.0) {
            bail!("--fit-eps-factor must be in (0, 1]");
        }
        check_fit_reference(self.fit_reference)?;
        if self.lr.is_some_and(|lr| !(lr.is_finite() && lr > 0.0)) {
            bail!("--lr must be positive");
        }
        let seds = matches!(self.kind, KindArg::Seds);
        if !seds && self.components.is_some() {
            bail!("--components is the seds kind's; the network kinds take --hidden");
        }
        if seds {
            // The network kinds' structure and schedule flags would be
            // ignored: refuse them rather than train something else.
            let network_only = [
                (self.hidden.is_some(), "--hidden (seds takes --components)"),
                (self.unconstrained, "--unconstrained"),
                (matches!(self.field, FieldArg::Linear), "--field"),
                (self.restarts != 1, "--restarts"),
                (self.horizon != 1, "--horizon"),
                (self.augment_copies.is_some(), "--augment-copies"),
                (self.flow_layers.is_some(), "--flow-layers"),
                (self.flow_hidden.is_some(), "--flow-hidden"),
                (self.quadrature.is_some(), "--quadrature"),
                (self.coupling.is_some(), "--coupling"),
                (self.speed_limit.is_some(), "--speed-limit"),
            ];
            if let Some((_, flag)) = network_only.iter().find(|(given, _)| *given) {
                bail!("{flag} does not apply to --kind seds");
            }
        }
        if seds
            && !(1..=ncds_embedded::gmr::MAX_COMPONENTS)
                .contains(&self.components.unwrap_or(seds::DEFAULT_COMPONENTS))
        {
            bail!(
                "--components must be 1 to {}",
                ncds_embedded::gmr::MAX_COMPONENTS
            );
        }
        if self.preset.is_some() && !matches!(self.kind, KindArg::Metric) {
            bail!("--preset m4f-1khz sizes the default kind (--kind metric)");
        }
        if self.latent.is_some() && !matches!(self.kind, KindArg::Metric) {
            bail!("--latent is an option of --kind metric");
        }
        if !(self.decay.is_finite() && self.decay > 0.0) {
            bail!("--decay must be positive");
        }
        if !(self.manifold_weight.is_finite() && self.manifold_weight >= 0.0) {
            bail!("--manifold-weight must be non-negative");
        }
        if self.coupling.is_some() && !matches!(self.kind, KindArg::Metric | KindArg::Seds) {
            bail!("--coupling is the flow's, an option of --kind metric");
        }
        if self
            .spline_bins
            .is_some_and(|k| !(2..=ncds_embedded::spline::MAX_BINS).contains(&(k as usize)))
        {
            bail!(
                "--spline-bins must be 2 to {}",
                ncds_embedded::spline::MAX_BINS
            );
        }
        if !(self.spline_bound.is_finite() && self.spline_bound > 0.0) {
            bail!("--spline-bound must be positive");
        }
        if matches!(self.field, FieldArg::Linear) && matches!(self.kind, KindArg::Ncds) {
            bail!("--field linear needs --kind metric or anchored");
        }
        Ok(())
    }

    fn kind(&self) -> ModelKind {
        self.kind.into()
    }

    /// The model's structure for data of dimension `dim` (`pose`: pose
    /// demonstrations).
    fn spec(&self, dim: usize, pose: bool) -> ModelSpec {
        let kind = self.kind();
        let spec = self.spec_flags(dim, kind, pose);
        match self.preset {
            Some(PresetArg::M4f1khz) => spec.m4f_1khz(pose),
            None => spec,
        }
    }

    /// The structure the individual flags give, each flag not given at
    /// its default for `kind` in dimension `dim` (a latent model's own
    /// defaults, [`ModelSpec::latent_defaults`]).
    fn spec_flags(&self, dim: usize, kind: ModelKind, pose: bool) -> ModelSpec {
        let defaults = if self.latent.is_some() {
            ModelSpec::latent_defaults(kind, dim, pose)
        } else {
            ModelSpec::defaults(kind, dim)
        };
        let spline = match self.coupling {
            None => matches!(defaults.coupling, Coupling::Spline { .. }),
            Some(c) => matches!(c, CouplingArg::Spline),
        };
        let default_bins = match defaults.coupling {
            Coupling::Spline { bins, .. } => bins,
            Coupling::Affine => spec::DEFAULT_SPLINE_BINS,
        };
        let coupling = if spline {
            Coupling::Spline {
                bins: self.spline_bins.unwrap_or(default_bins),
                bound: self.spline_bound,
            }
        } else {
            Coupling::Affine
        };
        ModelSpec {
            kind,
            dim,
            hidden: self.hidden.unwrap_or(defaults.hidden),
            activation: match self.activation {
                ActivationArg::Tanh => Activation::Tanh,
                ActivationArg::Softplus => Activation::Softplus,
                ActivationArg::Sigmoid => Activation::Sigmoid,
            },
            field: match self.field {
                FieldArg::Network => FieldKind::Network,
                FieldArg::Linear => FieldKind::Linear,
            },
            eps: self.eps.unwrap_or(defaults.eps),
            skew: self.skew,
            unconstrained: self.unconstrained,
            quadrature: self.quadrature.unwrap_or(defaults.quadrature),
            flow_layers: self.flow_layers.unwrap_or(defaults.flow_layers),
            flow_hidden: self.flow_hidden.unwrap_or(defaults.flow_hidden),
            max_log_scale: self.max_log_scale,
            coupling,
            latent: self.latent.map(|d| LatentSpec {
                dim: d.min(u16::MAX as usize) as u16,
                decay: self.decay,
            }),
        }
    }

    /// The optimizer's settings for data of dimension `dim`.
    fn config(&self, dim: usize) -> TrainConfig {
        let kind = self.kind();
        // With --horizon above 1 the trainer uses no noise (windows
        // follow the demonstrations), so the kind's default is harmless.
        let copies = self
            .augment_copies
            .unwrap_or_else(|| train::default_augment(kind).map_or(0, |a| a.copies));
        TrainConfig {
            seed: self.seed,
            epochs: self.epochs.unwrap_or(train::default_epochs(kind, dim)),
            batch: self.batch,
            lr: self.lr.unwrap_or(5e-3),
            downsample: self.data.downsample,
            progress: !self.quiet,
            loss: self.data.loss,
            restarts: self.restarts,
            restart_epochs: self.restart_epochs,
            restart_by: self.restart_by,
            horizon: self.horizon,
            fit_tolerance: self.fit_tolerance,
            fit_retries: self.fit_retries,
            fit_eps_factor: self.fit_eps_factor,
            fit_reference: self.fit_reference,
            fit_reference_retries: self.fit_reference_retries,
            manifold_weight: self.manifold_weight,
            manifold_term: self.manifold_term,
            // The paper's kind deploys its field as the paper does.
            speed_limit: self.speed_limit.unwrap_or(if kind == ModelKind::Ncds {
                train::SpeedLimit::Off
            } else {
                train::DEFAULT_SPEED_LIMIT
            }),
            augment: (copies > 0).then_some(Augment {
                copies,
                sigma: self.augment_sigma,
                gain: self.augment_gain,
            }),
            ..Default::default()
        }
    }

    /// The settings of a seds fit.
    fn seds_config(&self) -> seds::SedsConfig {
        seds::SedsConfig {
            components: self.components.unwrap_or(seds::DEFAULT_COMPONENTS),
            eps: self.eps.unwrap_or(seds::DEFAULT_EPS),
            iterations: self.epochs.unwrap_or(seds::DEFAULT_ITERATIONS),
            lr: self.lr.unwrap_or(seds::DEFAULT_LR),
            seed: self.seed,
            fit_tolerance: self.fit_tolerance,
        }
    }
}

/// Trains, checks that the deployed model loads, and writes the blob.
pub fn run(a: TrainArgs) -> Result<()> {
    a.check()?;
    ncds_output::check_writable(&a.output)?;
    let raw = a.data.raw()?;
    data::check_trainable(&raw)?;
    if let Some(w) = data::noise_warning(&raw, a.data.downsample, a.data.smooth > 0.0) {
        eprintln!("{w}");
    }
    let ds = super::demo_args::preprocessed(&raw, a.data.downsample);
    if matches!(a.kind, KindArg::Seds) {
        return run_seds(&a, &ds);
    }
    let spec = a.spec(ds.dim(), ds.pose.is_some());
    if spec.coupling == Coupling::Affine
        && (a.spline_bins.is_some() || a.spline_bound != spec::DEFAULT_SPLINE_BOUND)
    {
        bail!(
            "--spline-bins and --spline-bound shape spline couplings; this {}-D model has affine ones (add --coupling spline)",
            ds.dim()
        );
    }
    if let Some(d) = a.latent {
        if d == 0 || d >= ds.dim() {
            bail!(
                "--latent {d}: the latent dimension must be 1 to D - 1 = {} for {}-dimensional data",
                ds.dim() - 1,
                ds.dim()
            );
        }
    }
    spec.header().validate().context("invalid model settings")?;
    let trained = train::train(&spec, &ds, &a.config(ds.dim()));
    let blob = trained.to_blob();
    deployed::load_bytes(&blob, "trained model")?;
    ncds_output::write_atomic(&a.output, &blob)?;
    eprintln!(
        "trained {} on {} ({}) in {:.1} s, loss {:.3e}; wrote {} ({} bytes)",
        spec.kind.name(),
        ds.source,
        set_size(&ds),
        trained.seconds,
        trained.net.header.meta.loss,
        a.output.display(),
        blob.len()
    );
    if let (Some(l), Some(m), Some(md)) = (
        spec.latent,
        trained.net.header.meta.manifold_loss,
        trained.manifold_data,
    ) {
        eprintln!(
            "latent d = {} of D = {}: manifold term (mean on the demos, model units) {m:.3e} in the flow's coordinates (‖n − n*‖²), {md:.3e} in data space (‖J_ψ⁻¹ (0, n − n*)‖²)",
            l.dim,
            spec.dim
        );
    }
    report_fit(
        &trained.net.header,
        "more --epochs or a larger --fit-retries may help",
    );
    Ok(())
}

/// "7 demos, 1750 samples" ("1 demo" for one) of the set a model trained on.
fn set_size(ds: &data::Dataset) -> String {
    let n = ds.demos.len();
    format!(
        "{n} demo{}, {} samples",
        if n == 1 { "" } else { "s" },
        ds.demos.iter().map(|d| d.x.len()).sum::<usize>()
    )
}

/// Fits the seds kind, checks that the deployed model loads, and writes the blob.
fn run_seds(a: &TrainArgs, ds: &data::Dataset) -> Result<()> {
    let cfg = a.seds_config();
    seds::spec(ds.dim(), &cfg)
        .header()
        .validate()
        .context("invalid model settings")?;
    let trained = seds::train(ds, &cfg);
    let blob = trained.to_blob();
    deployed::load_bytes(&blob, "trained model")?;
    ncds_output::write_atomic(&a.output, &blob)?;
    eprintln!(
        "fitted seds ({} Gaussians) on {} ({}) in {:.1} s, loss {:.3e}; wrote {} ({} bytes)",
        cfg.components,
        ds.source,
        set_size(ds),
        trained.seconds,
        trained.header.meta.loss,
        a.output.display(),
        blob.len()
    );
    report_fit(
        &trained.header,
        "SEDS's quadratic Lyapunov function cannot follow demos that move away from the target; more --components may help elsewhere",
    );
    Ok(())
}

/// Refuses a `--fit-reference` that is negative or not finite (`train`
/// and `suite` take the same flag).
pub fn check_fit_reference(r: Option<f64>) -> Result<()> {
    if r.is_some_and(|r| !(r.is_finite() && r >= 0.0)) {
        bail!("--fit-reference must be a non-negative ratio (0 = off)");
    }
    Ok(())
}

/// Prints the fit check of a trained model's header, with a warning (and
/// `hint`) when it stayed above its bound.
fn report_fit(h: &ncds_embedded::blob::Header, hint: &str) {
    if let Some(fit) = h.meta.fit {
        let l = header_lengths(h);
        eprintln!("fit check: {}", fit_summary(&fit, h));
        if fit.dtwd_mean > fit.tolerance {
            eprintln!(
                "warning: after {} the rollouts from the demo starts stay {} per point from the demos, above the fit check's bound of {} (the lower of --fit-tolerance and, where on, --fit-reference times a kernel regression's rollouts): the model converges but follows the demonstrations less closely than the bound asks (see `ncds-train plot`; {hint})",
                trainings(fit.trainings),
                l.len(fit.dtwd_mean, 3),
                l.len(fit.tolerance, 3)
            );
        }
    }
}

/// The fit check in one line, as `train` and `inspect` print it for the
/// model whose header is `h`.
pub fn fit_summary(fit: &ncds_embedded::blob::FitCheck, h: &ncds_embedded::blob::Header) -> String {
    let l = header_lengths(h);
    format!(
        "rollouts from the training demos' starts, DTWD per point mean {}, worst {} (bound {}); {}",
        l.len(fit.dtwd_mean, 3),
        l.len(fit.dtwd_max, 3),
        l.len(fit.tolerance, 3),
        trainings(fit.trainings)
    )
}

/// "1 training", "3 trainings".
fn trainings(n: u8) -> String {
    format!("{n} training{}", if n == 1 { "" } else { "s" })
}

/// Lengths in the unit and at the scale of the data a model was trained on.
fn header_lengths(h: &ncds_embedded::blob::Header) -> Lengths {
    Lengths::new(&h.unit, h.scale as f64)
}
