//! A deployed model with obstacles: the modulated field
//! ([`ncds_embedded::obstacle`], the code the firmware runs), its exact
//! Jacobian, rollouts that move the obstacles with their velocities, and
//! what `eval --obstacles` measures of it.

use crate::data::{dist, Dataset};
use crate::deployed::Deployed;
use crate::eval::{max_or_nan, max_sym_eig, min_or_nan, random_starts, sample_box};
use crate::ood::{data_scale, REACH_SHARE};
use ncds_embedded::model::JACOBIAN_COLUMNS;
use ncds_embedded::obstacle::ObstacleSet;
use ncds_embedded::JacobianDual;
use rayon::prelude::*;
use serde::Serialize;

/// `f` modulated at `x` by `obs` (`f` itself for an empty set).
pub fn modulate(obs: &ObstacleSet, x: &[f32], f: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0f32; f.len()];
    obs.modulate(x, f, &mut out)
        .expect("obstacles checked against the model's dimension when read");
    out
}

/// `ẋ` at `x`: `f(x)` modulated by `obs`.
pub fn velocity(m: &Deployed, obs: &ObstacleSet, x: &[f32]) -> Vec<f32> {
    modulate(obs, x, &m.velocity(x))
}

/// The exact Jacobian of the modulated field at `x`, row-major: dual
/// numbers through `f` and the modulation together.
pub fn jacobian(m: &Deployed, obs: &ObstacleSet, x: &[f32]) -> Vec<f32> {
    let d = x.len();
    let mut j = vec![0.0f32; d * d];
    for first in (0..d).step_by(JACOBIAN_COLUMNS) {
        let xd: Vec<JacobianDual> = (0..d)
            .map(|k| match k.checked_sub(first) {
                Some(c) if c < JACOBIAN_COLUMNS => JacobianDual::variable(x[k], c),
                _ => JacobianDual::constant(x[k]),
            })
            .collect();
        let f = m.velocity_dual(&xd);
        let mut out = vec![JacobianDual::constant(0.0); d];
        obs.modulate(&xd, &f, &mut out)
            .expect("obstacles checked against the model's dimension when read");
        for i in 0..d {
            for c in 0..JACOBIAN_COLUMNS.min(d - first) {
                j[i * d + first + c] = out[i].d[c];
            }
        }
    }
    j
}

/// A rollout with obstacles and what it met.
#[derive(Clone, Debug)]
pub struct AvoidingRollout {
    /// `steps + 1` states.
    pub states: Vec<Vec<f64>>,
    /// Smallest `Γ` (with margin) over the states after the start.
    pub min_gamma: f64,
    /// Smallest ellipsoid norm of the obstacles without margin over the
    /// states after the start: below 1, a state inside an obstacle.
    pub min_gamma_without_margin: f64,
}

/// Explicit Euler as [`crate::deployed::rollout`], with `ẋ` modulated by
/// the obstacles, which move by their velocity every step (`obs` is their
/// state at the start).
pub fn rollout(
    m: &Deployed,
    obs: &ObstacleSet,
    x0: &[f64],
    dt: f64,
    steps: usize,
) -> AvoidingRollout {
    let mut obs = obs.clone();
    let mut x = x0.to_vec();
    let mut states = Vec::with_capacity(steps + 1);
    states.push(x.clone());
    let (mut min_gamma, mut min_raw) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..steps {
        let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let v = velocity(m, &obs, &xf);
        for (xk, vk) in x.iter_mut().zip(&v) {
            *xk += dt * *vk as f64;
        }
        obs.advance(dt as f32);
        let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        min_gamma = min_or_nan(min_gamma, obs.min_gamma(&xf) as f64);
        min_raw = min_or_nan(min_raw, obs.min_gamma_without_margin(&xf) as f64);
        states.push(x.clone());
    }
    AvoidingRollout {
        states,
        min_gamma,
        min_gamma_without_margin: min_raw,
    }
}

/// Random starts drawn as `eval` draws them, outside every obstacle's
/// margin: `n` of them.
pub fn random_starts_outside(ds: &Dataset, obs: &ObstacleSet, n: usize) -> Vec<Vec<f64>> {
    let mut out = Vec::with_capacity(n);
    for seed in 0.. {
        for s in random_starts(ds, 1000 + seed).into_iter().take(20) {
            let sf: Vec<f32> = s.iter().map(|&v| v as f32).collect();
            if obs.min_gamma(&sf) > 1.0 {
                out.push(s);
                if out.len() == n {
                    return out;
                }
            }
        }
        if seed > 1000 {
            break; // the box is all obstacle: fewer starts
        }
    }
    out
}

/// The random starts `eval --obstacles` rolls out from.
pub const RANDOM_STARTS: usize = 20;

/// One start that did not reach the target.
#[derive(Clone, Debug, Serialize)]
pub struct Stall {
    /// `demo K` or `random K`.
    pub start: String,
    /// Where the rollout ended.
    pub end: Vec<f64>,
    /// Its distance to the target.
    pub distance: f64,
    /// `Γ` (with margin) of the nearest obstacle there: near 1, on a
    /// surface (a saddle of the modulated field).
    pub gamma: f64,
}

/// An equilibrium of the modulated field on an obstacle's surface: where
/// the velocity relative to the obstacle points straight at its centre,
/// the tangential part vanishes and the radial part is zeroed (Huber's
/// saddle). Found on the surfaces of 2-D obstacles.
#[derive(Clone, Debug, Serialize)]
pub struct Saddle {
    /// Index of the obstacle (file order).
    pub obstacle: usize,
    /// The surface point.
    pub at: Vec<f64>,
    /// Largest real part of the eigenvalues of the modulated field's
    /// Jacobian just outside it (`Γ = 1 + 1e-3`), 1/s: positive, an
    /// unstable direction (not contracting there).
    pub max_eig: f64,
    /// A start on the saddle's stable manifold: the modulated field
    /// integrated backwards for 1 s from `1e-3 ℓ` outside the saddle.
    pub start: Vec<f64>,
    /// The rollout from that start: its distance to the target after 3×
    /// the longest demo duration (a stall if more than 1 % of the data's
    /// scale).
    pub start_distance: f64,
    /// Seconds that rollout spent within 1 % of the data's scale of the
    /// saddle.
    pub dwell_s: f64,
}

/// Surface points scanned per 2-D obstacle for saddles.
const SADDLE_SCAN: usize = 720;

/// Largest real part of the eigenvalues of a 2×2 matrix (row-major).
fn max_real_eig_2x2(j: &[f32]) -> f64 {
    let (a, b, c, d) = (j[0] as f64, j[1] as f64, j[2] as f64, j[3] as f64);
    let (tr, det) = (a + d, a * d - b * c);
    let disc = tr * tr / 4.0 - det;
    if disc >= 0.0 {
        tr / 2.0 + disc.sqrt()
    } else {
        tr / 2.0
    }
}

/// The saddles on the surfaces of `obs` (2-D models; empty otherwise), each
/// with a rollout started next to it.
pub fn saddles(m: &Deployed, ds: &Dataset, obs: &ObstacleSet) -> Vec<Saddle> {
    if m.dim() != 2 {
        return Vec::new();
    }
    let dt = 0.02;
    let steps = (3.0 * ds.longest_duration() / dt).ceil() as usize;
    let target = ds.target();
    let near = REACH_SHARE * data_scale(ds);
    let mut out = Vec::new();
    for (k, (_, o)) in obs.iter().enumerate() {
        let a = o.axes_with_margin();
        let (c, yaw) = (o.center(), o.yaw() as f64);
        let v = o.velocity();
        let point = |t: f64| -> [f64; 2] {
            let (u, w) = (a[0] as f64 * t.cos(), a[1] as f64 * t.sin());
            [
                c[0] as f64 + u * yaw.cos() - w * yaw.sin(),
                c[1] as f64 + u * yaw.sin() + w * yaw.cos(),
            ]
        };
        // cross(f − v, r) and (f − v)·r at the surface point of angle t.
        let probe = |t: f64| -> (f64, f64) {
            let x = point(t);
            let f = m.velocity(&[x[0] as f32, x[1] as f32]);
            let rel = [f[0] as f64 - v[0] as f64, f[1] as f64 - v[1] as f64];
            let r = [x[0] - c[0] as f64, x[1] - c[1] as f64];
            (rel[0] * r[1] - rel[1] * r[0], rel[0] * r[0] + rel[1] * r[1])
        };
        let ts: Vec<f64> = (0..=SADDLE_SCAN)
            .map(|i| i as f64 / SADDLE_SCAN as f64 * std::f64::consts::TAU)
            .collect();
        let vals: Vec<(f64, f64)> = ts.iter().map(|&t| probe(t)).collect();
        for i in 0..SADDLE_SCAN {
            let (c0, c1) = (vals[i].0, vals[i + 1].0);
            // A sign change of a finite field; a non-finite one has no
            // equilibrium to find (the contraction line reports it).
            if !(c0.is_finite() && c1.is_finite()) || (c0.signum() == c1.signum() && c0 != 0.0) {
                continue;
            }
            let (mut lo, mut hi) = (ts[i], ts[i + 1]);
            for _ in 0..50 {
                let mid = 0.5 * (lo + hi);
                if probe(mid).0.signum() == c0.signum() {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            let t = 0.5 * (lo + hi);
            if probe(t).1 >= 0.0 {
                continue; // f points out of the obstacle here: no equilibrium
            }
            let s = point(t);
            let r = [s[0] - c[0] as f64, s[1] - c[1] as f64];
            let rn = (r[0] * r[0] + r[1] * r[1]).sqrt();
            // Just outside the surface, and a start 2 margins out.
            let out_by = |d: f64| [s[0] + d * r[0] / rn, s[1] + d * r[1] / rn];
            let mut just_out = out_by(1e-3 * o.reference_length() as f64);
            for _ in 0..20 {
                let xf = [just_out[0] as f32, just_out[1] as f32];
                if o.gamma(&xf[..]) > 1.0 {
                    break;
                }
                just_out = out_by(2.0 * (just_out[0] - s[0]).hypot(just_out[1] - s[1]));
            }
            let j = jacobian(m, obs, &[just_out[0] as f32, just_out[1] as f32]);
            // Backwards along the flow into the saddle: its stable manifold.
            let mut start = just_out.to_vec();
            for _ in 0..(1.0 / dt) as usize {
                let xf = [start[0] as f32, start[1] as f32];
                let v = velocity(m, obs, &xf);
                let next = [start[0] - dt * v[0] as f64, start[1] - dt * v[1] as f64];
                if obs.min_gamma(&[next[0] as f32, next[1] as f32]) <= 1.0 {
                    break;
                }
                start = next.to_vec();
            }
            let run = rollout(m, obs, &start, dt, steps);
            let dwell = run.states.iter().filter(|x| dist(x, &s) < near).count() as f64 * dt;
            out.push(Saddle {
                obstacle: k,
                at: s.to_vec(),
                max_eig: max_real_eig_2x2(&j),
                start,
                start_distance: dist(run.states.last().expect("a rollout has its start"), &target),
                dwell_s: dwell,
            });
        }
    }
    out
}

/// What `eval --obstacles` measures.
#[derive(Clone, Debug, Serialize)]
pub struct ObstacleReport {
    /// Obstacles.
    pub obstacles: usize,
    /// The distance to the target that counts as reached: 1 % of the
    /// data's scale.
    pub reach_tolerance: f64,
    /// Rollouts (demo starts and random starts outside the obstacles).
    pub starts: usize,
    /// Of them, those ending within 1 % of the data's scale of the target
    /// after 3× the longest demo duration.
    pub reached: usize,
    /// The others, with where they ended.
    pub stalled: Vec<Stall>,
    /// Rollouts with a state inside an obstacle (without margin).
    pub entered: usize,
    /// Rollouts with a state inside a margin (`Γ < 1`).
    pub entered_margin: usize,
    /// Smallest `Γ` (with margin) over every state of every rollout.
    pub min_gamma: f64,
    /// Smallest ellipsoid norm without margin over the same states.
    pub min_gamma_without_margin: f64,
    /// Per-point DTWD of the rollouts from the demo starts against the
    /// demos (the detour's cost; the model without obstacles is in the
    /// main report).
    pub dtwd_point_mean: f64,
    /// Grid points of the 50 % margin box outside every margin where the
    /// contraction of the modulated field is measured.
    pub grid_points: usize,
    /// Of them, those within the modulated region (`Γ` below the cutoff).
    pub modulated_points: usize,
    /// Share of the modulated points where the largest eigenvalue of
    /// `sym(J)` of the modulated field is ≥ 0 (not contracting there).
    pub modulated_frac_nonneg: f64,
    /// The same share for the model without obstacles at those points.
    pub nominal_frac_nonneg: f64,
    /// Of the modulated points, those where the modulated field's
    /// Jacobian is not finite (a NaN eigenvalue: counted among those ≥ 0).
    pub modulated_non_finite: usize,
    /// The same count for the model without obstacles.
    pub nominal_non_finite: usize,
    /// Largest eigenvalue of `sym(J)` over the modulated points (1/s), and
    /// where.
    pub modulated_max_eig: f64,
    /// The point of [`Self::modulated_max_eig`].
    pub modulated_max_eig_at: Vec<f64>,
    /// Kinds with the Lyapunov function `V = ‖ψ(x) − ψ(x*)‖²` (metric,
    /// latent, seds): the share of the modulated points where the
    /// modulated field makes `V` grow (`V̇ > 0`: the convergence proof does
    /// not cover the modulated field there).
    pub v_increasing_frac: Option<f64>,
    /// Largest `V̇/V` of the modulated field over those points (1/s); the
    /// model alone keeps it ≤ −2ε.
    pub v_rate_max: Option<f64>,
    /// Whether the surfaces were searched for saddles (2-D models).
    pub saddles_searched: bool,
    /// The saddles on the obstacles' surfaces ([`saddles`]).
    pub saddles: Vec<Saddle>,
}

/// Rolls out from the demo starts and [`RANDOM_STARTS`] random starts
/// with the obstacles and measures the modulated field's contraction.
pub fn evaluate(m: &Deployed, ds: &Dataset, obs: &ObstacleSet) -> ObstacleReport {
    let dt = 0.02;
    let steps = (3.0 * ds.longest_duration() / dt).ceil() as usize;
    let target = ds.target();
    let tol = REACH_SHARE * data_scale(ds);
    let mut starts: Vec<(String, Vec<f64>)> = ds
        .demos
        .iter()
        .enumerate()
        .map(|(i, d)| (format!("demo {i}"), d.x[0].clone()))
        .collect();
    for (i, s) in random_starts_outside(ds, obs, RANDOM_STARTS)
        .into_iter()
        .enumerate()
    {
        starts.push((format!("random {i}"), s));
    }
    let runs: Vec<AvoidingRollout> = starts
        .par_iter()
        .map(|(_, s)| rollout(m, obs, s, dt, steps))
        .collect();
    let mut stalled = Vec::new();
    for ((name, _), r) in starts.iter().zip(&runs) {
        let end = r.states.last().expect("a rollout has its start");
        let distance = dist(end, &target);
        // A NaN end is not on the target.
        if distance.is_nan() || distance > tol {
            let ef: Vec<f32> = end.iter().map(|&v| v as f32).collect();
            stalled.push(Stall {
                start: name.clone(),
                end: end.clone(),
                distance,
                gamma: obs.min_gamma(&ef) as f64,
            });
        }
    }
    // DTWD of the detours: each demo's start at its mean step.
    let dtwd: Vec<f64> = ds
        .demos
        .par_iter()
        .map(|d| {
            let r = rollout(m, obs, &d.x[0], d.mean_step(), d.x.len() - 1);
            crate::trajectory_metrics::dtwd(&r.states, &d.x).1
        })
        .collect();
    let (lo, hi) = ds.margin_box(0.5);
    // The grid in f32 (as the model takes it) and each point's Γ.
    let grid: Vec<(Vec<f32>, f32)> = sample_box(&lo, &hi, 40, 7)
        .into_iter()
        .map(|p| {
            let pf: Vec<f32> = p.iter().map(|&v| v as f32).collect();
            let g = obs.min_gamma(&pf);
            (pf, g)
        })
        .filter(|(_, g)| *g > 1.0)
        .collect();
    let near: Vec<Vec<f32>> = grid
        .iter()
        .filter(|(_, g)| *g < obs.cutoff())
        .map(|(p, _)| p.clone())
        .collect();
    let d = m.dim();
    let eigs: Vec<(f64, f64)> = near
        .par_iter()
        .map(|p| {
            (
                max_sym_eig(&jacobian(m, obs, p), d),
                max_sym_eig(&m.jacobian(p), d),
            )
        })
        .collect();
    let share = |f: &dyn Fn(&(f64, f64)) -> bool| {
        eigs.iter().filter(|e| f(e)).count() as f64 / eigs.len().max(1) as f64
    };
    let (imax, max_eig) =
        eigs.iter()
            .enumerate()
            .map(|(i, e)| (i, e.0))
            .fold((0, f64::NEG_INFINITY), |a, b| {
                // The first NaN eigenvalue, if any, is the largest.
                if !a.1.is_nan() && (b.1.is_nan() || b.1 > a.1) {
                    b
                } else {
                    a
                }
            });
    let has_v =
        m.header().flow.is_some() || m.header().kind == ncds_embedded::blob::ModelKind::Seds;
    let rates: Vec<f64> = if has_v {
        near.par_iter()
            .filter_map(|p| crate::eval::lyapunov_rate(m, p, &velocity(m, obs, p)))
            .collect()
    } else {
        Vec::new()
    };
    ObstacleReport {
        saddles_searched: m.dim() == 2,
        saddles: saddles(m, ds, obs),
        v_increasing_frac: has_v.then(|| {
            rates.iter().filter(|&&r| r.is_nan() || r > 0.0).count() as f64
                / rates.len().max(1) as f64
        }),
        v_rate_max: has_v.then(|| rates.iter().copied().fold(f64::NEG_INFINITY, max_or_nan)),
        obstacles: obs.len(),
        reach_tolerance: tol,
        starts: starts.len(),
        reached: starts.len() - stalled.len(),
        stalled,
        entered: runs
            .iter()
            .filter(|r| r.min_gamma_without_margin.is_nan() || r.min_gamma_without_margin < 1.0)
            .count(),
        entered_margin: runs
            .iter()
            .filter(|r| r.min_gamma.is_nan() || r.min_gamma < 1.0)
            .count(),
        min_gamma: runs
            .iter()
            .map(|r| r.min_gamma)
            .fold(f64::INFINITY, min_or_nan),
        min_gamma_without_margin: runs
            .iter()
            .map(|r| r.min_gamma_without_margin)
            .fold(f64::INFINITY, min_or_nan),
        dtwd_point_mean: dtwd.iter().sum::<f64>() / dtwd.len().max(1) as f64,
        grid_points: grid.len(),
        modulated_points: near.len(),
        modulated_frac_nonneg: share(&|e| e.0.is_nan() || e.0 >= 0.0),
        nominal_frac_nonneg: share(&|e| e.1.is_nan() || e.1 >= 0.0),
        modulated_non_finite: eigs.iter().filter(|e| e.0.is_nan()).count(),
        nominal_non_finite: eigs.iter().filter(|e| e.1.is_nan()).count(),
        modulated_max_eig: max_eig,
        modulated_max_eig_at: near
            .get(imax)
            .map(|p| p.iter().map(|&v| v as f64).collect())
            .unwrap_or_default(),
    }
}

/// What `eval --obstacles` measures of a pose model: the obstacles are in
/// its position. Rollouts integrate on SO(3) with the twist's linear part
/// modulated ([`crate::pose_data::rollout_pose_avoiding`]) from the demo
/// starts and [`RANDOM_STARTS`] random poses (positions outside the
/// obstacles, orientations up to 150° from the target); *reached* is
/// within 1 % of the positions' scale and 1° of the target orientation.
/// The field's contraction and saddles are not measured for poses (the
/// report's grid and saddle fields are empty).
pub fn evaluate_pose(m: &Deployed, ds: &Dataset, obs: &ObstacleSet) -> ObstacleReport {
    use crate::pose_data::{pose_of, random_poses, rollout_avoiding_or_nan};
    let spec = ds.pose.expect("a pose dataset");
    let target = pose_of(&spec, &ds.target());
    let scale = ds
        .demos
        .iter()
        .flat_map(|d| d.x.iter())
        .map(|x| dist(&x[..3], &target[..3]))
        .fold(0.0, f64::max);
    let tol = REACH_SHARE * scale;
    let dt = 0.02;
    let steps = (3.0 * ds.longest_duration() / dt).ceil() as usize;
    let outside = |p: &[f64]| obs.min_gamma(&[p[0] as f32, p[1] as f32, p[2] as f32]) > 1.0;
    let mut starts: Vec<(String, [f64; 7])> = ds
        .demos
        .iter()
        .enumerate()
        .map(|(i, d)| (format!("demo {i}"), pose_of(&spec, &d.x[0])))
        .collect();
    let mut random = Vec::new();
    for seed in 7.. {
        random.extend(
            random_poses(ds, &target, seed)
                .into_iter()
                .filter(|p| outside(p)),
        );
        if random.len() >= RANDOM_STARTS || seed > 1000 {
            break;
        }
    }
    for (i, p) in random.into_iter().take(RANDOM_STARTS).enumerate() {
        starts.push((format!("random {i}"), p));
    }
    let q_target = nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
        target[3], target[4], target[5], target[6],
    ));
    // As `eval` without obstacles: NaN poses neither reach the target nor
    // read as clear of the obstacles.
    let avoiding = |s: &[f64], dt: f64, steps: usize| rollout_avoiding_or_nan(m, obs, s, dt, steps);
    let runs: Vec<(f64, f64, [f64; 7])> = starts
        .par_iter()
        .map(|(_, s)| {
            let traj = avoiding(s, dt, steps);
            let (mut g, mut raw) = (f64::INFINITY, f64::INFINITY);
            for p in &traj[1..] {
                let pf = [p[0] as f32, p[1] as f32, p[2] as f32];
                g = min_or_nan(g, obs.min_gamma(&pf) as f64);
                raw = min_or_nan(raw, obs.min_gamma_without_margin(&pf) as f64);
            }
            (g, raw, traj[traj.len() - 1])
        })
        .collect();
    let mut stalled = Vec::new();
    let (mut min_gamma, mut min_raw, mut entered, mut entered_margin) =
        (f64::INFINITY, f64::INFINITY, 0, 0);
    for ((name, _), (g, raw, end)) in starts.iter().zip(&runs) {
        min_gamma = min_or_nan(min_gamma, *g);
        min_raw = min_or_nan(min_raw, *raw);
        entered += (raw.is_nan() || *raw < 1.0) as usize;
        entered_margin += (g.is_nan() || *g < 1.0) as usize;
        let q_end = nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
            end[3], end[4], end[5], end[6],
        ));
        let distance = dist(&end[..3], &target[..3]);
        let angle = ncds_embedded::so3::geodesic(&q_end, &q_target).to_degrees();
        if distance.is_nan() || angle.is_nan() || distance > tol || angle > 1.0 {
            stalled.push(Stall {
                start: name.clone(),
                end: end.to_vec(),
                distance,
                gamma: obs.min_gamma(&[end[0] as f32, end[1] as f32, end[2] as f32]) as f64,
            });
        }
    }
    let dtwd: Vec<f64> = ds
        .demos
        .par_iter()
        .map(|d| {
            let demo: Vec<Vec<f64>> =
                d.x.iter()
                    .map(|x| pose_of(&spec, x)[..3].to_vec())
                    .collect();
            let traj = avoiding(&pose_of(&spec, &d.x[0]), d.mean_step(), d.x.len() - 1);
            let pos: Vec<Vec<f64>> = traj.iter().map(|p| p[..3].to_vec()).collect();
            crate::trajectory_metrics::dtwd(&pos, &demo).1
        })
        .collect();
    ObstacleReport {
        obstacles: obs.len(),
        reach_tolerance: tol,
        starts: starts.len(),
        reached: starts.len() - stalled.len(),
        stalled,
        entered,
        entered_margin,
        min_gamma,
        min_gamma_without_margin: min_raw,
        dtwd_point_mean: dtwd.iter().sum::<f64>() / dtwd.len().max(1) as f64,
        grid_points: 0,
        modulated_points: 0,
        modulated_frac_nonneg: 0.0,
        nominal_frac_nonneg: 0.0,
        modulated_non_finite: 0,
        nominal_non_finite: 0,
        modulated_max_eig: f64::NAN,
        modulated_max_eig_at: Vec::new(),
        v_increasing_frac: None,
        v_rate_max: None,
        saddles_searched: false,
        saddles: Vec::new(),
    }
}
