//! Evaluation of a deployed model on demonstrations: fit (DTWD, RMSE,
//! discrete Fréchet; see [`crate::trajectory_metrics`]), distance to the
//! target, and measured contraction and convergence of the deployed field.

use crate::data::{dist, Dataset};
use crate::deployed::{rollout, Deployed};
use ncds_embedded::blob::ModelKind;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;

pub use crate::trajectory_metrics::{discrete_frechet, dtwd, rmse_matched};

/// The larger of `a` and `b`, or NaN if either is NaN. `f64::max` returns
/// the other operand for a NaN, so a maximum folded with it would report a
/// model whose arithmetic overflows at some points by its finite points
/// alone: contractive, parity 0, `V` decreasing. The reports take their
/// maxima of what a model computes with this one.
pub fn max_or_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// The smaller of `a` and `b`, or NaN if either is NaN (see [`max_or_nan`]).
pub fn min_or_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.min(b)
    }
}

/// Largest eigenvalue of the symmetric part of a row-major `d × d` matrix.
pub fn max_sym_eig(j: &[f32], d: usize) -> f64 {
    let m = nalgebra::DMatrix::from_fn(d, d, |r, c| {
        0.5 * (j[r * d + c] as f64 + j[c * d + r] as f64)
    });
    if m.iter().any(|v| !v.is_finite()) {
        return f64::NAN;
    }
    m.symmetric_eigenvalues()
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, max_or_nan)
}

/// The median (`NaN` of nothing).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Mean and standard deviation.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt(),
    )
}

/// Contraction measured on the deployed field.
#[derive(Clone, Debug, Serialize)]
pub struct Contraction {
    /// Points evaluated.
    pub points: usize,
    /// Largest eigenvalue of sym(∂f/∂x) over them (1/s); NaN if the
    /// Jacobian is not finite at one of them.
    pub max_eig: f64,
    /// Fraction of points where it is ≥ 0 or NaN (not contracting in the
    /// identity metric).
    pub frac_nonneg: f64,
    /// Points where the Jacobian is not finite (their eigenvalue is NaN;
    /// [`Self::frac_nonneg`] counts them).
    pub non_finite: usize,
}

/// The deployed f32 field against its f64 path (the same generic core code,
/// the same weights and quadrature) at a set of points.
#[derive(Clone, Debug, Serialize)]
pub struct Parity {
    /// Points evaluated.
    pub points: usize,
    /// Largest `‖f_f32(x) − f_f64(x)‖` over them (physical units/s); NaN
    /// if either path is not finite at one of them.
    pub err_max: f64,
    /// Largest `‖f_f64(x)‖` over them (physical units/s).
    pub norm_max: f64,
}

impl Parity {
    /// `err_max` relative to `norm_max` (0 for a field that is 0 there).
    pub fn relative(&self) -> f64 {
        if self.norm_max > 0.0 {
            self.err_max / self.norm_max
        } else {
            0.0
        }
    }
}

/// Measures how far the deployed f32 `f` is from its f64 path at `pts`:
/// the precision the firmware computes with, against the reference.
pub fn f32_parity(m: &Deployed, pts: &[Vec<f64>]) -> Parity {
    let (err_max, norm_max) = pts
        .par_iter()
        .map(|x| {
            let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            // The f64 path at the f32 point, so only arithmetic differs.
            let x64: Vec<f64> = xf.iter().map(|&v| v as f64).collect();
            let reference = m.velocity_f64(&x64);
            let got = m.velocity(&xf);
            (
                dist(
                    &got.iter().map(|&v| v as f64).collect::<Vec<_>>(),
                    &reference,
                ),
                norm(&reference),
            )
        })
        .reduce(
            || (0.0, 0.0),
            |a, b| (max_or_nan(a.0, b.0), max_or_nan(a.1, b.1)),
        );
    Parity {
        points: pts.len(),
        err_max,
        norm_max,
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|c| c * c).sum::<f64>().sqrt()
}

/// Grid (D = 2, `n × n`) or `n²` uniform samples (D ≥ 3) over the box.
pub fn sample_box(lo: &[f64], hi: &[f64], n: usize, seed: u64) -> Vec<Vec<f64>> {
    let d = lo.len();
    if d == 2 {
        let mut pts = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                let a = i as f64 / (n - 1) as f64;
                let b = j as f64 / (n - 1) as f64;
                pts.push(vec![
                    lo[0] + a * (hi[0] - lo[0]),
                    lo[1] + b * (hi[1] - lo[1]),
                ]);
            }
        }
        pts
    } else {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n * n)
            .map(|_| (0..d).map(|k| r.gen_range(lo[k]..=hi[k])).collect())
            .collect()
    }
}

/// Measures contraction of `m` at `pts`.
pub fn contraction(m: &Deployed, pts: &[Vec<f64>]) -> Contraction {
    let d = m.dim();
    let eigs: Vec<f64> = pts
        .par_iter()
        .map(|x| {
            let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            max_sym_eig(&m.jacobian(&xf), d)
        })
        .collect();
    Contraction {
        points: pts.len(),
        max_eig: eigs.iter().copied().fold(f64::NEG_INFINITY, max_or_nan),
        // A NaN eigenvalue counts as not contractive.
        frac_nonneg: eigs.iter().filter(|&&e| e.is_nan() || e >= 0.0).count() as f64
            / eigs.len().max(1) as f64,
        non_finite: eigs.iter().filter(|e| e.is_nan()).count(),
    }
}

/// The evaluation report of one model on one dataset.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Model kind.
    pub kind: String,
    /// Data source.
    pub source: String,
    /// DTWD (paper's sum), mean over demos (mm).
    pub dtwd_mean: f64,
    /// Its standard deviation.
    pub dtwd_std: f64,
    /// Per-point DTWD, mean over demos (mm).
    pub dtwd_point_mean: f64,
    /// Its standard deviation.
    pub dtwd_point_std: f64,
    /// Points per trajectory for DTWD (the demo's own sample count).
    pub dtwd_points: usize,
    /// RMSE between the demo and the rollout from its start at the demo's
    /// mean step, point k against point k (matched time), mean over demos (mm).
    pub rmse_mean: f64,
    /// Discrete Fréchet distance between the demo and that rollout, mean
    /// over demos (mm).
    pub frechet_mean: f64,
    /// Distance to target at the end of each demo's duration, mean (mm).
    pub final_dist_mean: f64,
    /// Largest distance to target after 3× the longest duration, from the
    /// demo starts, 20 random starts in the margin box and its corners (mm).
    pub dist_after_3t_max: f64,
    /// The same at 1 ms steps, the firmware's default 1 kHz loop (mm). The
    /// convergence theorem is about continuous time; an Euler step is
    /// stable only where the field is not much stiffer than `1/Δt`.
    pub dist_after_3t_max_1ms: f64,
    /// Share of those starts (20 ms steps) that end within 1 % of the
    /// data's scale from the target ([`crate::ood::REACH_SHARE`]).
    pub reach_frac: f64,
    /// The 48 out-of-distribution starts ([`crate::ood`]).
    pub ood: crate::ood::OodReport,
    /// `‖f(x*)‖` (mm/s).
    pub f_at_target: f64,
    /// Contraction over the margin box (50 %).
    pub contraction_box: Contraction,
    /// For metric and seds models: largest `V̇/V` on the margin-box grid and
    /// the demo samples (see [`lyapunov_rate_max`]) of the field without
    /// its speed limit; the theorem says ≤ −2ε (the limit scales `V̇` by
    /// `limit/‖f‖` where it acts).
    pub v_rate_max: Option<f64>,
    /// The blob's speed limit (physical units per second), if any.
    pub speed_limit: Option<f64>,
    /// Largest `‖f(x)‖` on the margin-box grid without the limit.
    pub speed_max_free: f64,
    /// Share of the margin-box grid where the limit acts (`‖f‖` above it).
    pub speed_limited_frac: f64,
    /// The theorem's bound on `v_rate_max`: `−2ε`, or `−2 min(ε, k)` for a
    /// latent model ([`rate_bound`]).
    pub v_rate_bound: f64,
    /// Contraction on the demonstrations' samples.
    pub contraction_demos: Contraction,
    /// The deployed f32 field against its f64 path on the margin-box grid
    /// and the demo samples.
    pub f32_parity: Parity,
    /// For metric and seds models: largest step increase of `V = ‖ψ(x) − ψ(x*)‖²`
    /// along 2 ms Euler rollouts from the same starts over one longest demo
    /// duration (see [`lyapunov_max_increase`]; ≤ 0: V decreased everywhere).
    pub v_max_increase: Option<f64>,
    /// The paper's contraction figure: mean distance between rollouts from
    /// pairs of starts 1 mm apart, `(t, mean distance)` at t = 0, T/4, T/2,
    /// T, 3T (T: longest demo duration).
    pub nearby_mean_dist: Vec<(f64, f64)>,
    /// Whether that mean distance decreased at every 20 ms step.
    pub nearby_monotone: bool,
    /// How far apart each nearby pair starts ([`nearby_delta`], data units).
    pub nearby_delta: f64,
    /// For a pose model, the same questions on poses (the rows above are
    /// of its 6-D states).
    pub pose: Option<crate::pose_data::PoseReport>,
}

/// The start separation of [`nearby_rollouts`] in `eval`: 1 mm for data in
/// millimetres (LASA, the paper's figure), else 1 % of the data's scale
/// ([`crate::ood::data_scale`]), so that joint-space data in radians gets
/// pairs 0.01 rad apart rather than 1 rad.
pub fn nearby_delta(ds: &Dataset) -> f64 {
    if ds.unit == "mm" {
        1.0
    } else {
        0.01 * crate::ood::data_scale(ds)
    }
}

/// Rollouts from 20 seeded random starts in the 50 % margin box, each with a
/// partner `delta` away in a seeded random direction (20 ms Euler steps over
/// 3 T): the mean partner distance at 0, T/4, T/2, T, 3T, and whether it
/// fell at every step (contraction *seen*; a contracting field must show it,
/// a converging one may not).
pub fn nearby_rollouts(m: &Deployed, ds: &Dataset, delta: f64) -> (Vec<(f64, f64)>, bool) {
    let (lo, hi) = ds.margin_box(0.5);
    let d = lo.len();
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let dt = 0.02;
    let t_long = ds.longest_duration();
    let steps = (3.0 * t_long / dt).ceil() as usize;
    let mut mean = vec![0.0; steps + 1];
    let pairs = 20;
    let mut starts = Vec::with_capacity(pairs);
    for _ in 0..pairs {
        let a: Vec<f64> = (0..d).map(|k| r.gen_range(lo[k]..=hi[k])).collect();
        let dir: Vec<f64> = (0..d).map(|_| r.gen_range(-1.0..1.0)).collect();
        let n = dir.iter().map(|c| c * c).sum::<f64>().sqrt().max(1e-12);
        let b: Vec<f64> = a.iter().zip(&dir).map(|(x, u)| x + delta * u / n).collect();
        starts.push((a, b));
    }
    // Rollouts in parallel, summed in the draw order (the same bits as a
    // sequential loop).
    let gaps: Vec<Vec<f64>> = starts
        .par_iter()
        .map(|(a, b)| {
            let (ta, tb) = (rollout(m, a, dt, steps), rollout(m, b, dt, steps));
            ta.iter().zip(&tb).map(|(p, q)| dist(p, q)).collect()
        })
        .collect();
    for g in &gaps {
        for (k, d) in g.iter().enumerate() {
            mean[k] += d / pairs as f64;
        }
    }
    let monotone = mean.windows(2).all(|w| w[1] <= w[0]);
    let at = |t: f64| {
        let k = ((t / dt).round() as usize).min(steps);
        (k as f64 * dt, mean[k])
    };
    let marks = [0.0, 0.25 * t_long, 0.5 * t_long, t_long, 3.0 * t_long];
    (marks.iter().map(|&t| at(t)).collect(), monotone)
}

/// Starts for the convergence check: 20 seeded random points in the 50 %
/// margin box plus its corners (D = 2) or its 2^min(D,4) corners.
pub fn random_starts(ds: &Dataset, seed: u64) -> Vec<Vec<f64>> {
    let (lo, hi) = ds.margin_box(0.5);
    let d = lo.len();
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut pts: Vec<Vec<f64>> = (0..20)
        .map(|_| (0..d).map(|k| r.gen_range(lo[k]..=hi[k])).collect())
        .collect();
    for c in 0..(1usize << d.min(4)) {
        pts.push(
            (0..d)
                .map(|k| {
                    if k < 4 && c >> k & 1 == 1 {
                        hi[k]
                    } else if k < 4 {
                        lo[k]
                    } else {
                        0.5 * (lo[k] + hi[k])
                    }
                })
                .collect(),
        );
    }
    pts
}

/// Evaluates a deployed model against (preprocessed) demonstrations.
pub fn evaluate(m: &Deployed, ds: &Dataset) -> Report {
    let target = ds.target();
    // Every rollout below is independent of the others: they run in
    // parallel and are combined in their sequential order.
    let per_demo: Vec<(f64, f64, f64, f64, f64)> = ds
        .demos
        .par_iter()
        .map(|demo| {
            let traj = rollout(m, &demo.x[0], demo.mean_step(), demo.x.len() - 1);
            let (s, p) = dtwd(&traj, &demo.x);
            let end = dist(traj.last().expect("non-empty"), &target);
            (
                s,
                p,
                end,
                rmse_matched(&traj, &demo.x),
                discrete_frechet(&traj, &demo.x),
            )
        })
        .collect();
    let sums: Vec<f64> = per_demo.iter().map(|r| r.0).collect();
    let means: Vec<f64> = per_demo.iter().map(|r| r.1).collect();
    let finals: Vec<f64> = per_demo.iter().map(|r| r.2).collect();
    let rmse: Vec<f64> = per_demo.iter().map(|r| r.3).collect();
    let frechet: Vec<f64> = per_demo.iter().map(|r| r.4).collect();
    let horizon = 3.0 * ds.longest_duration();
    let dt = 0.02;
    let mut starts: Vec<Vec<f64>> = ds.demos.iter().map(|d| d.x[0].clone()).collect();
    starts.extend(random_starts(ds, 7));
    let ends_at = |dt: f64| -> Vec<f64> {
        let steps = (horizon / dt).ceil() as usize;
        starts
            .par_iter()
            .map(|s| dist(rollout(m, s, dt, steps).last().expect("non-empty"), &target))
            .map(|d| if d.is_nan() { f64::INFINITY } else { d })
            .collect()
    };
    let ends = ends_at(dt);
    let worst = ends.iter().copied().fold(0.0, max_or_nan);
    let worst_1ms = ends_at(0.001).into_iter().fold(0.0, max_or_nan);
    let tol = crate::ood::REACH_SHARE * crate::ood::data_scale(ds);
    let reach_frac = ends.iter().filter(|&&d| d <= tol).count() as f64 / ends.len() as f64;
    let ood = crate::ood::evaluate_ood(m, ds);
    // The kinds whose theorem is about V = ‖ψ(x) − ψ(x*)‖² (ψ = identity
    // for seds).
    let has_v = m.header().flow.is_some() || m.header().kind == ModelKind::Seds;
    let v_inc = has_v.then(|| {
        lyapunov_max_increase(m, &starts, 0.002, (ds.longest_duration() / 0.002) as usize)
    });
    let tf: Vec<f32> = target.iter().map(|&v| v as f32).collect();
    let f_t = m
        .velocity(&tf)
        .iter()
        .map(|v| (*v as f64).powi(2))
        .sum::<f64>()
        .sqrt();
    let (lo, hi) = ds.margin_box(0.5);
    let grid = sample_box(&lo, &hi, 50, 3);
    let demo_pts: Vec<Vec<f64>> = ds
        .demos
        .iter()
        .flat_map(|d| d.x.iter().step_by(10).cloned())
        .collect();
    // The field before the speed limit, evaluated once on the grid: its
    // speeds give the limit's share, its velocities the grid's `V̇/V`.
    let free = m.without_speed_limit();
    let free_grid: Vec<(Vec<f32>, Vec<f32>)> = grid
        .par_iter()
        .map(|x| {
            let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let v = free.velocity(&xf);
            (xf, v)
        })
        .collect();
    let free_speeds: Vec<f64> = free_grid
        .iter()
        .map(|(_, v)| v.iter().map(|c| (*c as f64).powi(2)).sum::<f64>().sqrt())
        .collect();
    let (dm, dsd) = mean_std(&sums);
    let (pm, psd) = mean_std(&means);
    let delta = nearby_delta(ds);
    let nearby = nearby_rollouts(m, ds, delta);
    Report {
        kind: m.header().kind.name().to_string(),
        source: ds.source.clone(),
        dtwd_mean: dm,
        dtwd_std: dsd,
        dtwd_point_mean: pm,
        dtwd_point_std: psd,
        dtwd_points: ds.demos[0].x.len(),
        rmse_mean: mean_std(&rmse).0,
        frechet_mean: mean_std(&frechet).0,
        final_dist_mean: mean_std(&finals).0,
        dist_after_3t_max: worst,
        dist_after_3t_max_1ms: worst_1ms,
        reach_frac,
        ood,
        f_at_target: f_t,
        v_rate_max: has_v.then(|| {
            let on_grid = free_grid
                .par_iter()
                .filter_map(|(x, v)| lyapunov_rate(&free, x, v))
                .reduce(|| f64::NEG_INFINITY, max_or_nan);
            max_or_nan(on_grid, lyapunov_rate_max(&free, &demo_pts))
        }),
        speed_limit: m.header().speed_limit.map(f64::from),
        speed_max_free: free_speeds.iter().copied().fold(0.0, max_or_nan),
        speed_limited_frac: m.header().speed_limit.map_or(0.0, |l| {
            free_speeds
                .iter()
                .filter(|&&v| v.is_nan() || v > l as f64)
                .count() as f64
                / free_speeds.len() as f64
        }),
        v_rate_bound: rate_bound(m.header()),
        contraction_box: contraction(m, &grid),
        contraction_demos: contraction(m, &demo_pts),
        f32_parity: f32_parity(m, &[grid.as_slice(), demo_pts.as_slice()].concat()),
        v_max_increase: v_inc,
        nearby_mean_dist: nearby.0,
        nearby_monotone: nearby.1,
        nearby_delta: delta,
        pose: ds.pose.map(|_| crate::pose_data::evaluate_pose(m, ds)),
    }
}

/// The theorem's bound on `V̇/V` (docs/method.md): `−2ε`, and for a latent
/// model, whose off-manifold coordinates decay at `k`, `−2 min(ε, k)`.
pub fn rate_bound(h: &ncds_embedded::blob::Header) -> f64 {
    let rate = h.latent.map_or(h.eps, |l| h.eps.min(l.decay));
    -2.0 * rate as f64
}

/// `V(x) = ‖ψ(x) − ψ(x*)‖²` (model coordinates) of the deployed model.
pub fn lyapunov(m: &Deployed, x: &[f64]) -> f64 {
    let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
    let y = m.latent(&xf);
    y.iter()
        .zip(&m.latent_target())
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum()
}

/// Largest step-to-step increase of `V` along Euler rollouts with step `dt`
/// from `starts`, counting only steps where `V > 1e-8` (below that, f32
/// rounding of `ψ` dominates). The theorem is for continuous time; a fine
/// step shows it, a coarse one may not.
pub fn lyapunov_max_increase(m: &Deployed, starts: &[Vec<f64>], dt: f64, steps: usize) -> f64 {
    // The maximum does not depend on the order (a NaN anywhere makes it
    // NaN), so a parallel reduction gives the sequential loop's value. A
    // NaN `V` is kept: it is no step below 1e-8.
    starts
        .par_iter()
        .map(|s| {
            let traj = rollout(m, s, dt, steps);
            let vs: Vec<f64> = traj.iter().map(|x| lyapunov(m, x)).collect();
            vs.windows(2)
                .filter(|w| w[0].is_nan() || w[0] > 1e-8)
                .fold(f64::NEG_INFINITY, |a, w| max_or_nan(a, w[1] - w[0]))
        })
        .reduce(|| f64::NEG_INFINITY, max_or_nan)
}

/// Largest `V̇/V` over `pts` (where `V > 1e-6`), with `V̇ = 2 (ψ(x) − ψ(x*))ᵀ
/// J_ψ(x) f(x)` computed exactly: `J_ψ f` by forward-mode dual numbers
/// through the deployed f32 latent map, not by finite differences. The
/// theorem (docs/method.md) gives `V̇ ≤ −2ε V`.
pub fn lyapunov_rate_max(m: &Deployed, pts: &[Vec<f64>]) -> f64 {
    pts.par_iter()
        .filter_map(|x| {
            let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            lyapunov_rate(m, &xf, &m.velocity(&xf))
        })
        .reduce(|| f64::NEG_INFINITY, max_or_nan)
}

/// `V̇/V` at `x` along the velocity `v` (the model's own, or a modulated
/// one), `None` where `V ≤ 1e-6`: `V̇ = 2 (ψ(x) − ψ(x*))ᵀ J_ψ(x) v` by
/// forward-mode dual numbers through the deployed f32 latent map.
pub fn lyapunov_rate(m: &Deployed, x: &[f32], v: &[f32]) -> Option<f64> {
    let (y, ydot) = m.latent_jvp(x, v);
    let e: Vec<f64> = y
        .iter()
        .zip(&m.latent_target())
        .map(|(a, b)| (*a - *b) as f64)
        .collect();
    let vv = e.iter().map(|c| c * c).sum::<f64>();
    if vv <= 1e-6 {
        return None;
    }
    let vdot = 2.0 * e.iter().zip(&ydot).map(|(a, b)| a * *b as f64).sum::<f64>();
    Some(vdot / vv)
}
