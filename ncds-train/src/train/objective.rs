//! The objective of one training run: the loss of a parameter vector on
//! the training set (or a minibatch of it), its gradient, and the rollout
//! score a restart search can rank by.

use super::config::{ManifoldTerm, TrainConfig};
use super::export::dataset_header;
use super::pairs::{augmented, model_coords, training_pairs, training_windows, Windows};
use crate::data::Dataset;
use crate::net::Net;
use crate::spec::ModelSpec;
use ndarray::Array2;

/// A latent model's manifold term in both forms, on all the demo samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ManifoldTerms {
    /// In the flow's coordinates ([`ManifoldTerm::Flow`]).
    pub flow: f64,
    /// In data space, to first order ([`ManifoldTerm::Data`]).
    pub data: f64,
}

/// What every epoch of a training run works on: the network, the pairs
/// (or windows) and the schedule.
pub struct Objective<'a> {
    /// The network whose parameters are fitted.
    pub net: &'a Net,
    x: &'a Array2<f64>,
    v: &'a Array2<f64>,
    windows: Option<&'a Windows>,
    demos: &'a [RolloutDemo],
    /// Rows drawn per epoch: all of them, or with rollout windows of `L`
    /// steps one in `L` (a fresh random draw each epoch), so that an epoch
    /// costs the same number of velocity evaluations either way.
    pub per_epoch: usize,
    /// Rows per minibatch.
    pub batch: usize,
    /// The rows of `x` that are demonstration samples (the noisy copies
    /// follow them): the rows a latent model's manifold term is taken on.
    demo_rows: usize,
    /// Optimizer steps of the whole schedule.
    pub total_steps: usize,
    /// The settings.
    pub cfg: &'a TrainConfig,
}

impl<'a> Objective<'a> {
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
            demo_rows: rows_per_epoch,
            total_steps: (cfg.epochs * per_epoch.div_ceil(batch)).max(1),
            cfg,
        }
    }

    /// The loss of `p` on the rows `idx` (all rows if `None`), its gradient
    /// scaled by `weight` added into `grad`: the velocity loss plus, for a
    /// latent model, `manifold_weight` times the manifold term on the
    /// demonstration samples among the rows.
    pub fn loss_and_grad(
        &self,
        p: &[f64],
        idx: Option<&[usize]>,
        weight: f64,
        grad: &mut [f64],
    ) -> f64 {
        let velocity = self.velocity_loss_and_grad(p, idx, weight, grad);
        if self.net.header.latent.is_none() {
            return velocity;
        }
        let lambda = self.cfg.manifold_weight;
        let term = self.cfg.manifold_term;
        velocity + lambda * self.manifold_loss_and_grad(term, p, idx, lambda * weight, grad)
    }

    /// The manifold term of `p` in both forms on all the demo samples
    /// (both 0 for models without the latent option).
    pub fn manifold_terms(&self, p: &[f64]) -> ManifoldTerms {
        let term = |t| self.manifold_loss_and_grad(t, p, None, 0.0, &mut vec![0.0; p.len()]);
        ManifoldTerms {
            flow: term(ManifoldTerm::Flow),
            data: term(ManifoldTerm::Data),
        }
    }

    /// The manifold term `term` on the demonstration samples among `idx`.
    fn manifold_loss_and_grad(
        &self,
        term: ManifoldTerm,
        p: &[f64],
        idx: Option<&[usize]>,
        weight: f64,
        grad: &mut [f64],
    ) -> f64 {
        let ax = ndarray::Axis(0);
        let rows: Vec<usize> = match (self.windows, idx) {
            (Some(_), Some(idx)) => idx.to_vec(),
            (None, Some(idx)) => idx
                .iter()
                .copied()
                .filter(|&r| r < self.demo_rows)
                .collect(),
            (_, None) => (0..self.demo_rows).collect(),
        };
        let x = match self.windows {
            Some(w) => w.x0.select(ax, &rows),
            None => self.x.select(ax, &rows),
        };
        // Weighted by the share of the rows it is taken on, so that the
        // two halves of a minibatch add up to the whole's mean.
        let share = match idx {
            Some(idx) if !idx.is_empty() => rows.len() as f64 / idx.len() as f64,
            _ => 1.0,
        };
        let loss = match term {
            ManifoldTerm::Flow => {
                self.net
                    .manifold_loss_and_grad(p, x.view(), weight * share, grad)
            }
            ManifoldTerm::Data => {
                self.net
                    .manifold_data_loss_and_grad(p, x.view(), weight * share, grad)
            }
        };
        loss * share
    }

    /// The velocity loss of `p` on the rows `idx`, gradient as above.
    fn velocity_loss_and_grad(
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

    /// The score of `p` for [`RestartScore::Rollout`](super::RestartScore::Rollout):
    /// the mean of [`Self::rollout_dtwd`] (non-finite ranks last).
    pub fn rollout_score(&self, p: &[f64]) -> f64 {
        let score = self.rollout_dtwd(p).0;
        if score.is_finite() {
            score
        } else {
            f64::INFINITY
        }
    }

    /// The per-point DTWD between each training demo and an explicit Euler
    /// rollout of `p` from its start at its own mean step (model units):
    /// `(mean, max)` over the demos; infinite if a rollout diverges.
    pub fn rollout_dtwd(&self, p: &[f64]) -> (f64, f64) {
        let d = self.net.dim();
        rollout_fit(self.demos.iter().map(|m| (&m.x[..], m.dt)), |x| {
            let x = Array2::from_shape_vec((1, d), x.to_vec()).expect("shape");
            self.net.velocity(p, x.view()).row(0).to_vec()
        })
    }

    /// The fit check's reference on the training demos:
    /// [`reference_fit`](super::reference_fit), in model units.
    pub fn reference_dtwd(&self) -> (f64, f64) {
        super::reference_fit(self.demos.iter().map(|m| (&m.x[..], m.dt)))
    }
}

/// The fit check's measurement for any model: per-point DTWD between each
/// demo (states in model coordinates, mean step `dt`) and an explicit
/// Euler rollout of `velocity` from its start, one step per sample;
/// `(mean, max)` over the demos, infinite if a rollout diverges.
pub fn rollout_fit<'d>(
    demos: impl IntoIterator<Item = (&'d [Vec<f64>], f64)>,
    velocity: impl Fn(&[f64]) -> Vec<f64>,
) -> (f64, f64) {
    let per_demo: Vec<f64> = demos
        .into_iter()
        .map(|(xs, dt)| {
            let mut x = xs[0].clone();
            let mut traj = vec![x.clone()];
            for _ in 1..xs.len() {
                let u = velocity(&x);
                for (xk, uk) in x.iter_mut().zip(&u) {
                    *xk += uk * dt;
                }
                traj.push(x.clone());
            }
            crate::eval::dtwd(&traj, xs).1
        })
        .collect();
    if per_demo.iter().any(|v| !v.is_finite()) {
        return (f64::INFINITY, f64::INFINITY);
    }
    let mean = per_demo.iter().sum::<f64>() / per_demo.len().max(1) as f64;
    (mean, per_demo.iter().copied().fold(0.0, f64::max))
}

/// A training demo in model coordinates with its mean step, for
/// [`RestartScore::Rollout`](super::RestartScore::Rollout).
struct RolloutDemo {
    x: Vec<Vec<f64>>,
    dt: f64,
}

/// The training data of one run in model coordinates: the network and
/// everything an [`Objective`] borrows.
pub struct TrainingSet {
    /// The network, its header set from the data.
    pub net: Net,
    /// Training states, `N × D` (demonstration pairs, then noisy copies).
    pub x: Array2<f64>,
    /// Their velocity targets, `N × D`.
    pub v: Array2<f64>,
    /// Rows an epoch draws: the demonstration samples (augmented copies
    /// are drawn from, not added to, an epoch).
    rows_per_epoch: usize,
    windows: Option<Windows>,
    demos: Vec<RolloutDemo>,
}

impl TrainingSet {
    /// The objective of `cfg`'s schedule on this data.
    pub fn objective<'a>(&'a self, cfg: &'a TrainConfig) -> Objective<'a> {
        Objective::new(
            &self.net,
            &self.x,
            &self.v,
            self.rows_per_epoch,
            self.windows.as_ref(),
            &self.demos,
            cfg,
        )
    }

    /// The network for `spec` on `ds`, its training pairs in model
    /// coordinates and, for a horizon above one, its rollout windows.
    pub fn new(spec: &ModelSpec, ds: &Dataset, cfg: &TrainConfig) -> Self {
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
        Self {
            net: Net::new(header),
            x,
            v,
            rows_per_epoch,
            windows,
            demos,
        }
    }
}
