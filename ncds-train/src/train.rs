//! Training: Adam on the velocity loss, both cores, deterministic.

use crate::data::Dataset;
use crate::net::Net;
use crate::spec::ModelSpec;
use ncds_embedded::blob::{Header, TrainMeta};
use ndarray::Array2;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use std::time::Instant;

/// Default epochs of the `ncds` and `anchored` kinds.
pub const DEFAULT_EPOCHS: usize = 300;
/// Default epochs of the `metric` kind (the default kind): with the 64-wide
/// couplings it fits better at 200 epochs than at 300 on the 10-shape table
/// (docs/results.md), in about two thirds of the time.
pub const DEFAULT_METRIC_EPOCHS: usize = 200;

/// The default number of epochs for `kind`.
pub fn default_epochs(kind: ncds_embedded::blob::ModelKind) -> usize {
    match kind {
        ncds_embedded::blob::ModelKind::Metric => DEFAULT_METRIC_EPOCHS,
        _ => DEFAULT_EPOCHS,
    }
}
/// Default downsampling factor.
pub const DEFAULT_DOWNSAMPLE: usize = 4;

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
    /// Restart candidates (1 = no search): see [`train`].
    pub restarts: usize,
    /// Epochs each restart candidate trains before the best one is kept.
    pub restart_epochs: usize,
    /// What ranks restart candidates.
    pub restart_by: RestartScore,
    /// Euler steps per rollout window of the step loss (1 = the one-step
    /// loss): see [`Net::window_loss_and_grad`](crate::net::Net::window_loss_and_grad).
    pub horizon: usize,
    /// Noisy copies of the training pairs with a corrective velocity (see
    /// [`Augment`]); `None` trains on the demonstrations alone. Not used
    /// with rollout windows (`horizon` above 1).
    pub augment: Option<Augment>,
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
    /// The defaults for `kind` (the epoch count and the corrective noise
    /// depend on it).
    pub fn for_kind(kind: ncds_embedded::blob::ModelKind) -> Self {
        Self {
            epochs: default_epochs(kind),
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
pub fn default_augment(kind: ncds_embedded::blob::ModelKind) -> Option<Augment> {
    match kind {
        ncds_embedded::blob::ModelKind::Metric => Some(DEFAULT_AUGMENT),
        _ => None,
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
        }
    }
}

/// A trained model: header (normalization, bounds, metadata) and `f64` parameters.
#[derive(Clone, Debug)]
pub struct Trained {
    /// The network structure.
    pub net: Net,
    /// Best parameters seen.
    pub params: Vec<f64>,
    /// Wall time of training (s); not stored in the blob.
    pub seconds: f64,
}

/// A physical state in model coordinates: `(x − shift) / scale`.
fn model_coords(x: &[f64], scale: f64, shift: &[f64]) -> Vec<f64> {
    x.iter().zip(shift).map(|(a, b)| (a - b) / scale).collect()
}

/// Training pairs in model coordinates: states and velocity targets, plus
/// the target itself (each demo's last sample) with zero velocity. With
/// [`Loss::Step`] the targets are forward differences `(x_{t+1} − x_t)/Δt`
/// (the step loss `‖x_{t+1} − x_t − Δt f(x_t)‖²` divided by `Δt²`); with
/// [`Loss::Velocity`] central differences.
pub fn training_pairs(
    ds: &Dataset,
    scale: f64,
    shift: &[f64],
    loss: Loss,
) -> (Array2<f64>, Array2<f64>) {
    let d = ds.dim();
    let mut xs = Vec::new();
    let mut vs = Vec::new();
    for demo in &ds.demos {
        let n = demo.x.len();
        for i in 0..n {
            let x = model_coords(&demo.x[i], scale, shift);
            let (a, b) = match loss {
                _ if i + 1 == n => (i, i),
                Loss::Step => (i, i + 1),
                Loss::Velocity => (i.saturating_sub(1), i + 1),
            };
            let v: Vec<f64> = if a == b {
                vec![0.0; d]
            } else {
                let dt = demo.t[b] - demo.t[a];
                (0..d)
                    .map(|k| (demo.x[b][k] - demo.x[a][k]) / scale / dt)
                    .collect()
            };
            xs.extend(x);
            vs.extend(v);
        }
    }
    let n = xs.len() / d;
    (
        Array2::from_shape_vec((n, d), xs).expect("shape"),
        Array2::from_shape_vec((n, d), vs).expect("shape"),
    )
}

/// Rollout windows in model coordinates, one per sample (the rows of
/// [`training_pairs`]): the start `x0`, the next `L` samples `targets[k]`
/// and the time steps `h` (`N × L`) between them. Past a demo's end the
/// window rests on its last sample (the target) at the demo's mean step.
pub struct Windows {
    /// Window starts, `N × D`.
    pub x0: Array2<f64>,
    /// The samples `k + 1` steps after each start, `L` arrays of `N × D`.
    pub targets: Vec<Array2<f64>>,
    /// Time steps, `N × L`.
    pub h: Array2<f64>,
}

impl Windows {
    /// The windows of the rows `idx`.
    fn select(&self, idx: &[usize]) -> Self {
        let ax = ndarray::Axis(0);
        Self {
            x0: self.x0.select(ax, idx),
            targets: self.targets.iter().map(|t| t.select(ax, idx)).collect(),
            h: self.h.select(ax, idx),
        }
    }
}

/// The [`Windows`] of `horizon` steps for `ds`.
pub fn training_windows(ds: &Dataset, scale: f64, shift: &[f64], horizon: usize) -> Windows {
    let d = ds.dim();
    let horizon = horizon.max(1);
    let norm = |x: &[f64]| model_coords(x, scale, shift);
    let (mut x0, mut h) = (Vec::new(), Vec::new());
    let mut targets = vec![Vec::new(); horizon];
    for demo in &ds.demos {
        let n = demo.x.len();
        let mean_dt = if n > 1 { demo.mean_step() } else { 1.0 };
        for i in 0..n {
            x0.extend(norm(&demo.x[i]));
            for (k, target) in targets.iter_mut().enumerate() {
                let j = i + k + 1;
                if j < n {
                    target.extend(norm(&demo.x[j]));
                    h.push(demo.t[j] - demo.t[j - 1]);
                } else {
                    target.extend(norm(&demo.x[n - 1]));
                    h.push(mean_dt);
                }
            }
        }
    }
    let n = x0.len() / d;
    let arr = |v: Vec<f64>| Array2::from_shape_vec((n, d), v).expect("shape");
    Windows {
        x0: arr(x0),
        targets: targets.into_iter().map(arr).collect(),
        h: Array2::from_shape_vec((n, horizon), h).expect("shape"),
    }
}

/// The header for a dataset: isotropic normalization (shift = target, scale =
/// largest coordinate deviation from it), bounds = bounding box with its full
/// extent added on every side.
pub fn dataset_header(spec: &ModelSpec, ds: &Dataset) -> Header {
    let mut h = spec.header();
    let target = ds.target();
    let mut scale = 0.0f64;
    for demo in &ds.demos {
        for x in &demo.x {
            for k in 0..x.len() {
                scale = scale.max((x[k] - target[k]).abs());
            }
        }
    }
    let (lo, hi) = ds.margin_box(1.0);
    h.scale = scale.max(1e-9) as f32;
    h.shift = target.iter().map(|&v| v as f32).collect();
    h.bounds_lo = lo.iter().map(|&v| v as f32).collect();
    h.bounds_hi = hi.iter().map(|&v| v as f32).collect();
    h.unit = heapless::String::try_from(ds.unit.as_str()).unwrap_or_default();
    h.meta.source =
        heapless::String::try_from(&ds.source[..ds.source.len().min(64)]).unwrap_or_default();
    h
}

fn add_into(a: &mut [f64], b: &[f64]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}

/// One optimization run: parameters, Adam moments, step count, shuffling
/// generator and the best parameters seen. Candidates of a restart search
/// are runs that differ only in their generator.
struct Run {
    p: Vec<f64>,
    m1: Vec<f64>,
    m2: Vec<f64>,
    step: usize,
    rng: rand_chacha::ChaCha8Rng,
    order: Vec<usize>,
    best: (f64, Vec<f64>),
    last_loss: f64,
}

/// The fixed inputs of every epoch.
struct Problem<'a> {
    net: &'a Net,
    x: &'a Array2<f64>,
    v: &'a Array2<f64>,
    windows: Option<&'a Windows>,
    demos: &'a [RolloutDemo],
    /// Rows drawn per epoch: all of them, or with rollout windows of `L`
    /// steps one in `L` (a fresh random draw each epoch), so that an epoch
    /// costs the same number of velocity evaluations either way.
    per_epoch: usize,
    batch: usize,
    total_steps: usize,
    cfg: &'a TrainConfig,
}

impl<'a> Problem<'a> {
    /// Rows per epoch, minibatch size and schedule length for `x` (and
    /// `windows`, if any) under `cfg`.
    fn new(
        net: &'a Net,
        x: &'a Array2<f64>,
        v: &'a Array2<f64>,
        rows_per_epoch: usize,
        windows: Option<&'a Windows>,
        demos: &'a [RolloutDemo],
        cfg: &'a TrainConfig,
    ) -> Self {
        // With windows, a minibatch of `batch / L` windows costs what a
        // one-step minibatch of `batch` rows costs.
        let steps = windows.map_or(1, |w| w.targets.len());
        let per_epoch = rows_per_epoch.min(x.nrows()).div_ceil(steps);
        let batch = (cfg.batch / steps).min(per_epoch).max(2);
        Self {
            net,
            x,
            v,
            windows,
            demos,
            per_epoch,
            batch,
            total_steps: (cfg.epochs * per_epoch.div_ceil(batch)).max(1),
            cfg,
        }
    }

    /// The loss of `p` on the rows `idx` (all rows if `None`), its gradient
    /// scaled by `weight` added into `grad`.
    fn loss_and_grad(
        &self,
        p: &[f64],
        idx: Option<&[usize]>,
        weight: f64,
        grad: &mut [f64],
    ) -> f64 {
        let ax = ndarray::Axis(0);
        match (self.windows, idx) {
            (None, None) => self
                .net
                .loss_and_grad(p, self.x.view(), self.v.view(), weight, grad),
            (None, Some(idx)) => {
                let (xb, vb) = (self.x.select(ax, idx), self.v.select(ax, idx));
                self.net
                    .loss_and_grad(p, xb.view(), vb.view(), weight, grad)
            }
            (Some(w), idx) => {
                let sel;
                let w = match idx {
                    Some(idx) => {
                        sel = w.select(idx);
                        &sel
                    }
                    None => w,
                };
                self.net
                    .window_loss_and_grad(p, w.x0.view(), &w.targets, w.h.view(), weight, grad)
            }
        }
    }

    /// What a restart search ranks `run` by (lower is better).
    fn rank(&self, run: &Run) -> f64 {
        match self.cfg.restart_by {
            RestartScore::Loss => run.score(),
            RestartScore::Rollout => self.rollout_score(&run.p),
        }
    }

    /// The score of `p` for [`RestartScore::Rollout`]: the mean over demos
    /// of the per-point DTWD of a rollout from the demo's start against the
    /// demo (non-finite ranks last).
    fn rollout_score(&self, p: &[f64]) -> f64 {
        let d = self.net.dim();
        let total: f64 = self
            .demos
            .iter()
            .map(|demo| {
                let mut x = Array2::from_shape_vec((1, d), demo.x[0].clone()).expect("shape");
                let mut traj = vec![demo.x[0].clone()];
                for _ in 1..demo.x.len() {
                    let u = self.net.velocity(p, x.view());
                    x = x + u * demo.dt;
                    traj.push(x.row(0).to_vec());
                }
                crate::eval::dtwd(&traj, &demo.x).1
            })
            .sum();
        let score = total / self.demos.len().max(1) as f64;
        if score.is_finite() {
            score
        } else {
            f64::INFINITY
        }
    }
}

/// A training demo in model coordinates with its mean step, for
/// [`RestartScore::Rollout`].
struct RolloutDemo {
    x: Vec<Vec<f64>>,
    dt: f64,
}

/// Everything [`Problem`] borrows.
struct Setup {
    net: Net,
    x: Array2<f64>,
    v: Array2<f64>,
    /// Rows an epoch draws: the demonstration samples (augmented copies
    /// are drawn from, not added to, an epoch).
    rows_per_epoch: usize,
    windows: Option<Windows>,
    demos: Vec<RolloutDemo>,
}

impl Setup {
    fn problem<'a>(&'a self, cfg: &'a TrainConfig) -> Problem<'a> {
        Problem::new(
            &self.net,
            &self.x,
            &self.v,
            self.rows_per_epoch,
            self.windows.as_ref(),
            &self.demos,
            cfg,
        )
    }
}

/// The network for `spec` on `ds`, its training pairs in model coordinates
/// and, for a horizon above one, its rollout windows.
fn setup(spec: &ModelSpec, ds: &Dataset, cfg: &TrainConfig) -> Setup {
    let header = dataset_header(spec, ds);
    let shift: Vec<f64> = header.shift.iter().map(|&v| v as f64).collect();
    let scale = header.scale as f64;
    let (x, v) = training_pairs(ds, scale, &shift, cfg.loss);
    let rows_per_epoch = x.nrows();
    // Windows follow the demonstrations: the noise is for the one-step pairs.
    let (x, v) = match cfg.augment {
        Some(a) if a.copies > 0 && cfg.horizon <= 1 => augmented(&x, &v, a, scale, cfg.seed),
        _ => (x, v),
    };
    let windows = (cfg.horizon > 1).then(|| training_windows(ds, scale, &shift, cfg.horizon));
    let demos = ds
        .demos
        .iter()
        .map(|demo| RolloutDemo {
            x: demo
                .x
                .iter()
                .map(|p| model_coords(p, scale, &shift))
                .collect(),
            dt: demo.mean_step(),
        })
        .collect();
    Setup {
        net: Net::new(header),
        x,
        v,
        rows_per_epoch,
        windows,
        demos,
    }
}

/// The pairs `(x, v)` followed by `a.copies` noisy copies (model units:
/// the offset's deviation is `a.sigma / scale`, or the default share of
/// the scale), drawn from a generator of their own seeded by `seed`.
fn augmented(
    x: &Array2<f64>,
    v: &Array2<f64>,
    a: Augment,
    scale: f64,
    seed: u64,
) -> (Array2<f64>, Array2<f64>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x6e6f_6973_6520_6175);
    let sd = a
        .sigma
        .map_or(DEFAULT_AUGMENT_SIGMA_OF_SCALE, |s| s / scale);
    let half_width = sd * 3f64.sqrt();
    let mut xs = x.clone();
    let mut vs = v.clone();
    for _ in 0..a.copies {
        let delta = Array2::from_shape_fn(x.dim(), |_| rng.gen_range(-half_width..=half_width));
        xs.append(ndarray::Axis(0), (x + &delta).view())
            .expect("shape");
        vs.append(ndarray::Axis(0), (v - &(&delta * a.gain)).view())
            .expect("shape");
    }
    (xs, vs)
}

impl Run {
    /// The loss and parameters to keep: the best epoch's, or the final
    /// parameters if their exact loss is at least as low.
    fn into_kept(self, pb: &Problem) -> (f64, Vec<f64>) {
        let np = self.p.len();
        let last = pb.loss_and_grad(&self.p, None, 1.0, &mut vec![0.0; np]);
        if last.is_finite() && last <= self.best.0 {
            (last, self.p)
        } else {
            self.best
        }
    }

    fn new(net: &Net, n: usize, mut rng: rand_chacha::ChaCha8Rng) -> Self {
        let p = net.init(&mut rng);
        let np = p.len();
        Self {
            m1: vec![0.0; np],
            m2: vec![0.0; np],
            best: (f64::INFINITY, p.clone()),
            p,
            step: 0,
            rng,
            order: (0..n).collect(),
            last_loss: f64::INFINITY,
        }
    }

    /// One pass over the data in a fresh random order.
    fn epoch(&mut self, pb: &Problem) {
        let (b1, b2, adam_eps) = (0.9, 0.999, 1e-8);
        let cfg = pb.cfg;
        let n = pb.per_epoch;
        let np = self.p.len();
        self.order.shuffle(&mut self.rng);
        let mut epoch_loss = 0.0;
        let epoch_params = self.p.clone();
        for chunk in self.order[..n].chunks(pb.batch) {
            let half = chunk.len() / 2;
            let (ia, ib) = chunk.split_at(half.max(1));
            let frac_a = ia.len() as f64 / chunk.len() as f64;
            let p = &self.p;
            let part = |idx: &[usize], w: f64| {
                let mut g = vec![0.0; np];
                if idx.is_empty() {
                    return (0.0, g);
                }
                let l = pb.loss_and_grad(p, Some(idx), w, &mut g);
                (l * w, g)
            };
            let ((la, mut ga), (lb, gb)) =
                rayon::join(|| part(ia, frac_a), || part(ib, 1.0 - frac_a));
            add_into(&mut ga, &gb);
            epoch_loss += (la + lb) * chunk.len() as f64 / n as f64;
            let norm = ga.iter().map(|g| g * g).sum::<f64>().sqrt();
            let clip = if norm > cfg.clip {
                cfg.clip / norm
            } else {
                1.0
            };
            self.step += 1;
            let progress = self.step as f64 / pb.total_steps as f64;
            let lr = cfg.lr * (0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos()));
            let (c1, c2) = (1.0 - b1f(b1, self.step), 1.0 - b1f(b2, self.step));
            for k in 0..np {
                let g = ga[k] * clip;
                self.m1[k] = b1 * self.m1[k] + (1.0 - b1) * g;
                self.m2[k] = b2 * self.m2[k] + (1.0 - b2) * g * g;
                self.p[k] -= lr * (self.m1[k] / c1) / ((self.m2[k] / c2).sqrt() + adam_eps);
            }
        }
        // The epoch loss is measured along the way, so it belongs to the
        // parameters at the epoch's start (approximately); keep those.
        if epoch_loss.is_finite() && epoch_loss < self.best.0 {
            self.best = (epoch_loss, epoch_params);
        }
        self.last_loss = epoch_loss;
    }

    /// The last epoch's loss, for [`RestartScore::Loss`] (non-finite ranks
    /// last).
    fn score(&self) -> f64 {
        if self.last_loss.is_finite() {
            self.last_loss
        } else {
            f64::INFINITY
        }
    }
}

/// The generator of restart candidate `k`: candidate 0 is the seed's own
/// stream, so one candidate trains exactly as without a search.
fn candidate_rng(seed: u64, k: usize) -> rand_chacha::ChaCha8Rng {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    if k > 0 {
        rng.set_stream(k as u64);
    }
    rng
}

/// Trains `spec` on `ds` (already preprocessed).
///
/// With `cfg.restarts = K > 1`, K candidates (different initializations and
/// orders) first train `cfg.restart_epochs` epochs each on the same schedule;
/// the one with the lowest loss continues to `cfg.epochs`. Those warm-up
/// epochs count toward the winner's budget, so the search costs
/// `(K − 1) · restart_epochs` extra epochs.
pub fn train(spec: &ModelSpec, ds: &Dataset, cfg: &TrainConfig) -> Trained {
    let start = Instant::now();
    let su = setup(spec, ds, cfg);
    let n = su.x.nrows();
    let pb = su.problem(cfg);
    let restarts = cfg.restarts.max(1);
    let warm = if restarts > 1 {
        cfg.restart_epochs.min(cfg.epochs)
    } else {
        0
    };
    let bar = if cfg.progress {
        let b = indicatif::ProgressBar::new((cfg.epochs + (restarts - 1) * warm) as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} epochs  loss {msg}  eta {eta}",
            )
            .expect("template"),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut run = (0..restarts)
        .map(|k| {
            let mut r = Run::new(&su.net, n, candidate_rng(cfg.seed, k));
            for _ in 0..warm {
                r.epoch(&pb);
                bar.set_message(format!("{:.3e} (candidate {})", r.last_loss, k + 1));
                bar.inc(1);
            }
            let score = if restarts > 1 { pb.rank(&r) } else { 0.0 };
            (score, r)
        })
        .reduce(|a, b| if b.0 < a.0 { b } else { a })
        .expect("at least one candidate")
        .1;
    for _ in warm..cfg.epochs {
        run.epoch(&pb);
        bar.set_message(format!("{:.3e}", run.last_loss));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let best = run.into_kept(&pb);
    let Setup { mut net, .. } = su;
    net.header.meta = TrainMeta {
        seed: cfg.seed,
        epochs: cfg.epochs as u32,
        loss: best.0 as f32,
        source: net.header.meta.source.clone(),
    };
    Trained {
        net,
        params: best.1,
        seconds: start.elapsed().as_secs_f64(),
    }
}

fn b1f(b: f64, step: usize) -> f64 {
    b.powi(step as i32)
}

impl Trained {
    /// The blob bytes: header plus the parameters rounded to `f32`.
    pub fn to_blob(&self) -> Vec<u8> {
        let w: Vec<f32> = self.params.iter().map(|&x| x as f32).collect();
        ncds_embedded::blob::encode(self.net.header.clone(), &w).expect("header encodes")
    }
}

/// Writes `bytes` to `path` atomically (temp file in the same folder, then rename).
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    use anyhow::Context;
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    let name = path
        .file_name()
        .context("output path has no file name")?
        .to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let mut f =
        std::fs::File::create(&tmp).with_context(|| format!("{}: cannot create", tmp.display()))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .with_context(|| format!("{}: write failed", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("{}: cannot rename into place", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod pair_tests {
    use super::*;
    use crate::data::Demo;

    #[test]
    fn central_differences_are_exact_on_quadratics_and_the_target_is_at_rest() {
        let t: Vec<f64> = (0..6)
            .map(|i| 0.1 * i as f64 + 0.01 * (i * i) as f64)
            .collect();
        let x: Vec<Vec<f64>> = t.iter().map(|&s| vec![3.0 * s * s - s, 2.0 * s]).collect();
        let ds = Dataset {
            source: "q".into(),
            unit: "mm".into(),
            demos: vec![Demo { t: t.clone(), x }],
        };
        let (_, v) = training_pairs(&ds, 1.0, &[0.0, 0.0], Loss::Velocity);
        for i in 1..5 {
            // Central difference of a quadratic on a non-uniform grid is exact
            // at the interval's midpoint time.
            let mid = 0.5 * (t[i - 1] + t[i + 1]);
            assert!((v[[i, 0]] - (6.0 * mid - 1.0)).abs() < 1e-12);
            assert!((v[[i, 1]] - 2.0).abs() < 1e-12);
        }
        assert_eq!((v[[5, 0]], v[[5, 1]]), (0.0, 0.0));
        let (_, s) = training_pairs(&ds, 1.0, &[0.0, 0.0], Loss::Step);
        assert!((s[[0, 1]] - 2.0).abs() < 1e-12 && (s[[0, 0]] - (3.0 * t[1] - 1.0)).abs() < 1e-12);
    }
}

#[cfg(test)]
mod window_tests {
    use super::*;
    use crate::data::Demo;

    #[test]
    fn windows_follow_the_demo_and_rest_on_its_last_sample() {
        let t = vec![0.0, 0.1, 0.3, 0.4];
        let x: Vec<Vec<f64>> = (0..4).map(|i| vec![i as f64, 2.0 * i as f64]).collect();
        let ds = Dataset {
            source: "w".into(),
            unit: "mm".into(),
            demos: vec![Demo { t, x }],
        };
        let (shift, scale) = ([1.0, 1.0], 2.0);
        let w = training_windows(&ds, scale, &shift, 3);
        let (px, pv) = training_pairs(&ds, scale, &shift, Loss::Step);
        assert_eq!(w.x0, px, "one window per training pair, same rows");
        assert_eq!(w.targets.len(), 3);
        // First step: the forward-difference target of the one-step loss.
        for r in 0..4 {
            for k in 0..2 {
                let v = (w.targets[0][[r, k]] - w.x0[[r, k]]) / w.h[[r, 0]];
                assert!(
                    (v - pv[[r, k]]).abs() < 1e-12,
                    "row {r}: {v} vs {}",
                    pv[[r, k]]
                );
            }
        }
        // Row 1 (t = 0.1): steps 0.2 and 0.1 to samples 2 and 3, then rest
        // on sample 3 at the mean step 0.4 / 3.
        let row1: Vec<f64> = (0..3).map(|k| w.h[[1, k]]).collect();
        assert!((row1[0] - 0.2).abs() < 1e-12 && (row1[1] - 0.1).abs() < 1e-12);
        assert!((row1[2] - 0.4 / 3.0).abs() < 1e-12);
        let last = [(3.0 - 1.0) / 2.0, (6.0 - 1.0) / 2.0];
        assert_eq!([w.targets[2][[1, 0]], w.targets[2][[1, 1]]], last);
        assert_eq!([w.targets[0][[3, 0]], w.targets[0][[3, 1]]], last);
    }
}

#[cfg(test)]
mod restart_tests {
    use super::*;
    use crate::data::Demo;
    use ncds_embedded::blob::ModelKind;

    /// Two short spirals into the origin.
    fn spirals() -> Dataset {
        let demo = |phase: f64| {
            let t: Vec<f64> = (0..40).map(|i| 0.05 * i as f64).collect();
            let x = t
                .iter()
                .map(|&s| {
                    let (r, a) = (10.0 * (1.0 - s / 1.95), phase + 2.0 * s);
                    vec![r * a.cos(), r * a.sin()]
                })
                .collect();
            Demo { t, x }
        };
        Dataset {
            source: "spirals".into(),
            unit: "mm".into(),
            demos: vec![demo(0.0), demo(0.7)],
        }
    }

    fn small_spec() -> ModelSpec {
        let mut spec = ModelSpec::defaults(ModelKind::Metric, 2);
        spec.hidden = 8;
        spec.flow_layers = 2;
        spec.flow_hidden = 8;
        spec
    }

    /// Candidate `k` alone, `epochs` epochs on `cfg`'s schedule: its
    /// last-epoch loss and the parameters `train` would keep from it.
    fn candidate_alone(k: usize, epochs: usize, cfg: &TrainConfig) -> (f64, Vec<f64>) {
        let su = setup(&small_spec(), &spirals(), cfg);
        let pb = su.problem(cfg);
        let mut run = Run::new(&su.net, su.x.nrows(), candidate_rng(cfg.seed, k));
        for _ in 0..epochs {
            run.epoch(&pb);
        }
        let score = pb.rank(&run);
        (score, run.into_kept(&pb).1)
    }

    #[test]
    fn noisy_copies_move_each_pair_and_correct_its_velocity_at_the_gain() {
        let plain_cfg = TrainConfig {
            progress: false,
            augment: None,
            ..Default::default()
        };
        let a = Augment {
            copies: 2,
            sigma: Some(0.5),
            gain: 3.0,
        };
        let cfg = TrainConfig {
            augment: Some(a),
            ..plain_cfg.clone()
        };
        let plain = setup(&small_spec(), &spirals(), &plain_cfg);
        let su = setup(&small_spec(), &spirals(), &cfg);
        let n = plain.x.nrows();
        assert_eq!(su.x.nrows(), 3 * n);
        // An epoch draws as many rows as before: the same cost.
        assert_eq!(
            su.problem(&cfg).per_epoch,
            plain.problem(&plain_cfg).per_epoch
        );
        let rows =
            |m: &Array2<f64>, c: usize| m.slice(ndarray::s![c * n..(c + 1) * n, ..]).to_owned();
        assert_eq!(rows(&su.x, 0), plain.x);
        assert_eq!(rows(&su.v, 0), plain.v);
        let scale = su.net.header.scale as f64;
        let sd = a.sigma.unwrap() / scale;
        let half_width = sd * 3f64.sqrt();
        let mut sq = 0.0;
        for c in 1..=2 {
            let delta = rows(&su.x, c) - &plain.x;
            let dv = rows(&su.v, c) - &plain.v;
            for (d, w) in delta.iter().zip(dv.iter()) {
                assert!(d.abs() <= half_width && d.abs() > 0.0, "offset {d}");
                assert!(
                    (w + a.gain * d).abs() < 1e-12,
                    "velocity change {w} for offset {d}"
                );
                sq += d * d;
            }
        }
        assert_ne!(
            rows(&su.x, 1),
            rows(&su.x, 2),
            "copies draw their own offsets"
        );
        let got_sd = (sq / (4 * n) as f64).sqrt();
        assert!(
            (got_sd / sd - 1.0).abs() < 0.15,
            "deviation {got_sd} vs {sd}"
        );
        // Seeded: the same copies again, other ones for another seed.
        assert_eq!(setup(&small_spec(), &spirals(), &cfg).x, su.x);
        let other = TrainConfig {
            seed: 1,
            ..cfg.clone()
        };
        assert_ne!(setup(&small_spec(), &spirals(), &other).x, su.x);
    }

    #[test]
    fn corrective_noise_teaches_the_field_to_return_to_the_demos() {
        let plain_cfg = TrainConfig {
            epochs: 400,
            batch: 16,
            progress: false,
            augment: None,
            ..Default::default()
        };
        let gain = 4.0;
        let mut spec = small_spec();
        spec.hidden = 32;
        spec.flow_hidden = 32;
        // One spiral: the offsets of a second, nearby demo would blur the
        // corrections where the two come within a few σ of each other.
        let mut one = spirals();
        one.demos.truncate(1);
        let cfg = TrainConfig {
            augment: Some(Augment {
                copies: 4,
                sigma: Some(1.0),
                gain,
            }),
            ..plain_cfg.clone()
        };
        // The mean rate (f(x + r n) − f(x − r n)) · n / 2r along the demo's
        // normal n (r = 0.3 mm), over its interior samples: negative when
        // the field pulls a state that left the demo sideways back to it.
        let return_rate = |cfg: &TrainConfig| {
            let got = train(&spec, &one, cfg);
            let h = &got.net.header;
            let scale = h.scale as f64;
            let shift: Vec<f64> = h.shift.iter().map(|&v| v as f64).collect();
            let r = 0.3 / scale;
            let (mut total, mut count) = (0.0, 0);
            for demo in &one.demos {
                for w in demo.x.windows(3) {
                    let (a, b) = (
                        model_coords(&w[0], scale, &shift),
                        model_coords(&w[2], scale, &shift),
                    );
                    let t = [b[0] - a[0], b[1] - a[1]];
                    let len = (t[0] * t[0] + t[1] * t[1]).sqrt();
                    let n = [-t[1] / len, t[0] / len];
                    let x = model_coords(&w[1], scale, &shift);
                    let at = |sign: f64| {
                        let p = ndarray::arr2(&[[x[0] + sign * r * n[0], x[1] + sign * r * n[1]]]);
                        got.net.velocity(&got.params, p.view())
                    };
                    let df = at(1.0) - at(-1.0);
                    total += (df[[0, 0]] * n[0] + df[[0, 1]] * n[1]) / (2.0 * r);
                    count += 1;
                }
            }
            total / count as f64
        };
        let (plain, corrected) = (return_rate(&plain_cfg), return_rate(&cfg));
        assert!(
            corrected < -0.5 * gain && corrected < plain - 1.0,
            "return rate {plain:.2} 1/s without, {corrected:.2} 1/s with corrective noise (gain {gain})"
        );
    }

    #[test]
    fn the_search_keeps_the_lowest_loss_candidate_and_one_candidate_is_no_search() {
        let base = TrainConfig {
            epochs: 6,
            batch: 16,
            progress: false,
            ..Default::default()
        };
        let ds = spirals();
        let plain = train(&small_spec(), &ds, &base);
        // Candidate 0 is the seed's own stream: with the search switched
        // off, or given no warm-up epochs to tell candidates apart, the
        // result is the plain run's, bit for bit.
        let no_warm = TrainConfig {
            restarts: 3,
            restart_epochs: 0,
            ..base.clone()
        };
        assert_eq!(train(&small_spec(), &ds, &no_warm).params, plain.params);
        // Three candidates, warmed 3 epochs each: the kept one is the
        // argmin of their losses, and continues from where it was.
        let searched = TrainConfig {
            restarts: 3,
            restart_epochs: 3,
            ..base.clone()
        };
        let losses: Vec<f64> = (0..3).map(|k| candidate_alone(k, 3, &searched).0).collect();
        assert!(
            losses.windows(2).all(|w| w[0] != w[1]),
            "candidates must differ: {losses:?}"
        );
        let winner = (0..3)
            .min_by(|&a, &b| losses[a].total_cmp(&losses[b]))
            .unwrap();
        let got = train(&small_spec(), &ds, &searched);
        // The winner trained alone for all 6 epochs on its own stream.
        let expect = candidate_alone(winner, searched.epochs, &searched).1;
        assert_eq!(got.params, expect, "winner {winner} of {losses:?}");
        if winner != 0 {
            assert_ne!(got.params, plain.params);
        }
    }

    #[test]
    fn windows_train_at_the_cost_of_one_step_epochs_and_lower_their_loss() {
        let cfg = TrainConfig {
            epochs: 40,
            batch: 16,
            progress: false,
            horizon: 3,
            ..Default::default()
        };
        let su = setup(&small_spec(), &spirals(), &cfg);
        let pb = su.problem(&cfg);
        // One window in three per epoch, a third of the minibatch: the same
        // number of velocity evaluations per epoch and per step.
        assert_eq!(pb.per_epoch, su.x.nrows().div_ceil(3));
        assert_eq!(pb.batch, 5);
        let p0 = su.net.init(&mut candidate_rng(cfg.seed, 0));
        let np = p0.len();
        let before = pb.loss_and_grad(&p0, None, 1.0, &mut vec![0.0; np]);
        let got = train(&small_spec(), &spirals(), &cfg);
        let after = pb.loss_and_grad(&got.params, None, 1.0, &mut vec![0.0; np]);
        assert!(after < 0.5 * before, "window loss {before} -> {after}");
    }

    #[test]
    fn the_rollout_ranked_search_keeps_the_candidate_whose_rollouts_fit_best() {
        let cfg = TrainConfig {
            epochs: 6,
            batch: 16,
            progress: false,
            restarts: 3,
            restart_epochs: 3,
            restart_by: RestartScore::Rollout,
            ..Default::default()
        };
        let scores: Vec<f64> = (0..3).map(|k| candidate_alone(k, 3, &cfg).0).collect();
        let losses: Vec<f64> = (0..3)
            .map(|k| {
                let by_loss = TrainConfig {
                    restart_by: RestartScore::Loss,
                    ..cfg.clone()
                };
                candidate_alone(k, 3, &by_loss).0
            })
            .collect();
        assert!(
            scores.iter().all(|s| s.is_finite() && *s > 0.0),
            "{scores:?}"
        );
        assert_ne!(scores, losses, "the two rankings must use different scores");
        let winner = (0..3)
            .min_by(|&a, &b| scores[a].total_cmp(&scores[b]))
            .unwrap();
        let got = train(&small_spec(), &spirals(), &cfg);
        assert_eq!(
            got.params,
            candidate_alone(winner, 6, &cfg).1,
            "winner {winner} of {scores:?}"
        );
    }
}
