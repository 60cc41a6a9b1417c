//! Pose demonstrations (`demo,t,x,y,z,qw,qx,qy,qz`): position and unit
//! quaternion per sample, turned into the 6-D states a pose model learns
//! (`ncds_embedded::pose`), and pose rollouts that integrate the
//! orientation on SO(3).

use crate::data::Dataset;
use crate::deployed::Deployed;
use crate::eval::max_or_nan;
use anyhow::{bail, Result};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use ncds_embedded::blob::PoseSpec;
use ncds_embedded::obstacle::ObstacleSet;
use ncds_embedded::pose::{self, PoseMap, MAX_SHARE};
use ncds_embedded::so3;

/// The pose columns after `demo,t` (demonstrations), `start,t` (rollouts)
/// or alone (points): a contract, the DBC's `STATE` signal names too.
pub use ncds_embedded::pose::POSE_COMPONENTS as POSE_COLUMNS;

/// The columns of a pose model's `query` answer: a contract, the DBC's
/// `VELOCITY` signal names too.
pub use ncds_embedded::pose::TWIST_COMPONENTS as TWIST_COLUMNS;

/// Radius `ρ` of the ball a pose model's rotation vectors live in (rad):
/// 8° short of `π`, so `Exp` is injective with a margin and rotations up
/// to `MAX_SHARE · ρ` ≈ 171.7° from the target have a state.
pub const POSE_RADIUS: f32 = 3.0;

/// `Ok` for a quaternion `(w, x, y, z)` a pose may have: finite, of norm
/// within `ncds_embedded::pose::QUATERNION_NORM_TOLERANCE` of 1.
pub fn check_quaternion(q: &[f64]) -> Result<UnitQuaternion<f64>> {
    match pose::unit_quaternion(&[q[0], q[1], q[2], q[3]]) {
        Ok(u) => Ok(u),
        Err(e) => bail!("{e}"),
    }
}

/// `q` with the sign that makes its dot product with `reference` ≥ 0.
fn aligned(q: &UnitQuaternion<f64>, reference: &UnitQuaternion<f64>) -> Quaternion<f64> {
    if q.coords.dot(&reference.coords) < 0.0 {
        -q.into_inner()
    } else {
        q.into_inner()
    }
}

/// The pose dataset of demonstrations whose samples are
/// `(x, y, z, qw, qx, qy, qz)`: the target orientation `q*` is the
/// normalized mean of the demos' final quaternions, `λ` makes the rotation
/// coordinates span what the positions span (the largest `‖u‖` maps to the
/// largest position deviation from the target), and every sample becomes
/// the state `(p, λ σ⁻¹(Log(q*⁻¹ q)))`. A sample farther than the ball
/// allows from `q*` is an error naming the demo and sample.
pub fn pose_dataset(raw: Dataset) -> Result<Dataset> {
    let finals: Vec<UnitQuaternion<f64>> = raw
        .demos
        .iter()
        .map(|d| quaternion_of(d.x.last().expect("non-empty demo")))
        .collect();
    let sum = finals
        .iter()
        .fold(Quaternion::new(0.0, 0.0, 0.0, 0.0), |s, q| {
            s + aligned(q, &finals[0])
        });
    if sum.norm() < 1e-9 {
        bail!("the demonstrations' final orientations cancel out: no common target orientation");
    }
    let target = so3::canonical(&UnitQuaternion::new_normalize(sum));
    // The mean final position (the first three of the mean final sample).
    let p_target = raw.target();
    let radius = POSE_RADIUS as f64;
    let squash = so3::BallSquash { radius };
    let (mut pos_scale, mut u_max) = (0.0f64, 0.0f64);
    for (i, d) in raw.demos.iter().enumerate() {
        for (j, x) in d.x.iter().enumerate() {
            let r = so3::log(&(target.inverse() * quaternion_of(x)));
            if r.norm() >= MAX_SHARE * radius {
                bail!(
                    "demo number {} in the file, sample {}: {:.1}° from the target orientation, beyond the {:.1}° a pose model covers",
                    i + 1,
                    j + 1,
                    r.norm().to_degrees(),
                    (MAX_SHARE * radius).to_degrees()
                );
            }
            u_max = u_max.max(squash.unsquash(&r, MAX_SHARE).norm());
            for k in 0..3 {
                pos_scale = pos_scale.max((x[k] - p_target[k]).abs());
            }
        }
    }
    // λ follows the positions' unit down to what f32 holds (the blob stores
    // it); with no rotation or no translation to match, λ = 1.
    let ratio = pos_scale / u_max;
    let rot_scale = if u_max > 1e-9 && (ratio as f32).is_normal() {
        ratio
    } else {
        1.0
    };
    let spec = PoseSpec {
        target: [
            target.w as f32,
            target.i as f32,
            target.j as f32,
            target.k as f32,
        ],
        radius: POSE_RADIUS,
        rot_scale: rot_scale as f32,
    };
    // The states through the f32 spec the blob stores, so a model's state
    // of a demo sample is the one it was trained on.
    let map = PoseMap::<f64>::new(&spec);
    let demos = raw
        .demos
        .into_iter()
        .map(|mut d| {
            for x in d.x.iter_mut() {
                *x = map.state(&[x[0], x[1], x[2]], &quaternion_of(x)).to_vec();
            }
            d
        })
        .collect();
    Ok(Dataset {
        demos,
        pose: Some(spec),
        ..raw
    })
}

/// `ds`'s states re-expressed with another pose spec (a model's, when it
/// is evaluated on demonstrations whose own target or scale differ).
pub fn with_spec(mut ds: Dataset, spec: PoseSpec) -> Dataset {
    let old = ds.pose.expect("a pose dataset");
    if old != spec {
        for d in ds.demos.iter_mut() {
            for x in d.x.iter_mut() {
                *x = state_of(&spec, &pose_of(&old, x)).expect("a unit quaternion");
            }
        }
        ds.pose = Some(spec);
    }
    ds
}

/// The pose `(x, y, z, qw, qx, qy, qz)` of a pose model's state.
pub fn pose_of(spec: &PoseSpec, x: &[f64]) -> [f64; 7] {
    let (p, q) = PoseMap::<f64>::new(spec).pose(&[x[0], x[1], x[2], x[3], x[4], x[5]]);
    let q = so3::canonical(&q);
    [p[0], p[1], p[2], q.w, q.i, q.j, q.k]
}

/// The state of the pose `(x, y, z, qw, qx, qy, qz)`.
pub fn state_of(spec: &PoseSpec, pose: &[f64]) -> Result<Vec<f64>> {
    let q = check_quaternion(&pose[3..7])?;
    Ok(PoseMap::<f64>::new(spec)
        .state(&[pose[0], pose[1], pose[2]], &q)
        .to_vec())
}

/// A pose rollout from `start` (`x, y, z, qw, qx, qy, qz`): each step asks
/// the model for its twist at the `f32` pose and integrates position by
/// Euler, `p ← p + Δt v`, and orientation on SO(3), `q ← q ⊗ Exp(Δt ω)`
/// (body-frame `ω`), in `f64`. Returns `steps + 1` poses; from the first
/// that is not finite (a model whose arithmetic overflows) on, every pose
/// is NaN. An error is a start that is not a pose or a model that refuses
/// one.
pub fn rollout_pose(m: &Deployed, start: &[f64], dt: f64, steps: usize) -> Result<Vec<[f64; 7]>> {
    rollout_pose_avoiding(m, &ObstacleSet::new(), start, dt, steps)
}

/// [`rollout_pose`] with obstacles in position space: the twist's linear
/// part is modulated ([`ncds_embedded::obstacle`]), the angular part is
/// the model's; the obstacles move by their velocity every step.
pub fn rollout_pose_avoiding(
    m: &Deployed,
    obstacles: &ObstacleSet,
    start: &[f64],
    dt: f64,
    steps: usize,
) -> Result<Vec<[f64; 7]>> {
    let mut obs = obstacles.clone();
    let mut p = [start[0], start[1], start[2]];
    let mut q = check_quaternion(&start[3..7])?;
    let mut out = Vec::with_capacity(steps + 1);
    let row = |p: &[f64; 3], q: &UnitQuaternion<f64>| {
        let q = so3::canonical(q);
        [p[0], p[1], p[2], q.w, q.i, q.j, q.k]
    };
    out.push(row(&p, &q));
    for _ in 0..steps {
        let pose = row(&p, &q).map(|v| v as f32);
        let mut tw = m.twist(&pose)?;
        let lin = crate::avoid::modulate(&obs, &pose[..3], &tw[..3]);
        tw[..3].copy_from_slice(&lin);
        for k in 0..3 {
            p[k] += dt * tw[k] as f64;
        }
        let w = Vector3::new(tw[3] as f64, tw[4] as f64, tw[5] as f64);
        q = UnitQuaternion::new_normalize((q * so3::exp(&(w * dt))).into_inner());
        obs.advance(dt as f32);
        let next = row(&p, &q);
        if next.iter().any(|v| !v.is_finite()) {
            out.resize(steps + 1, [f64::NAN; 7]);
            break;
        }
        out.push(next);
    }
    Ok(out)
}

/// What `eval` measures of a pose model, on poses: every rollout
/// integrates the orientation on SO(3) ([`rollout_pose`]).
#[derive(Clone, Debug, serde::Serialize)]
pub struct PoseReport {
    /// Per-point DTWD of the positions (rollout from each demo's start at
    /// the demo's mean step against the demo), mean over demos (position
    /// units).
    pub position_dtwd_point_mean: f64,
    /// Geodesic angle between the rollout's and the demo's orientation at
    /// matched samples (point k against point k), mean over samples and
    /// demos (degrees).
    pub rotation_error_deg_mean: f64,
    /// Its largest value over samples and demos (degrees).
    pub rotation_error_deg_max: f64,
    /// Largest distance of the position to the target's after 3× the
    /// longest demo duration (20 ms steps), from the demo starts and
    /// [`RANDOM_POSES`] random poses.
    pub final_position_max: f64,
    /// Largest angle to the target orientation from the same starts
    /// (degrees).
    pub final_angle_deg_max: f64,
    /// Random poses: positions uniform in the 50 % margin box,
    /// orientations up to this far from the target (degrees).
    pub random_max_angle_deg: f64,
}

/// The random poses `eval` starts from.
pub const RANDOM_POSES: usize = 20;
/// How far from the target orientation those starts are drawn (degrees).
pub const RANDOM_MAX_ANGLE_DEG: f64 = 150.0;

/// Random starting poses around the data: positions uniform in the 50 %
/// margin box of the demos' positions, orientations `q* ⊗ Exp(θ a)` with
/// `a` uniform on the sphere and `θ` uniform up to
/// [`RANDOM_MAX_ANGLE_DEG`], `q*` the model's target orientation.
pub fn random_poses(ds: &Dataset, target: &[f64; 7], seed: u64) -> Vec<[f64; 7]> {
    use rand::{Rng, SeedableRng};
    // A pose state's first three coordinates are the position.
    let (lo, hi) = ds.margin_box(0.5);
    let q_target =
        UnitQuaternion::new_normalize(Quaternion::new(target[3], target[4], target[5], target[6]));
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..RANDOM_POSES)
        .map(|_| {
            let mut s = [0.0; 7];
            for k in 0..3 {
                s[k] = r.gen_range(lo[k]..=hi[k]);
            }
            let axis = loop {
                let v = Vector3::new(
                    r.gen_range(-1.0..1.0),
                    r.gen_range(-1.0..1.0),
                    r.gen_range(-1.0..1.0),
                );
                let n: f64 = v.norm();
                if n > 1e-3 && n <= 1.0 {
                    break v / n;
                }
            };
            let angle = r.gen_range(0.0..=RANDOM_MAX_ANGLE_DEG.to_radians());
            let q = so3::canonical(&(q_target * so3::exp(&(axis * angle))));
            s[3..].copy_from_slice(&[q.w, q.i, q.j, q.k]);
            s
        })
        .collect()
}

fn quaternion_of(p: &[f64]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_normalize(Quaternion::new(p[3], p[4], p[5], p[6]))
}

/// [`rollout_pose_avoiding`] (NaN poses from where it leaves the finite
/// numbers), or NaN poses where it fails: the metrics then show NaN or
/// infinity, and no obstacle reads as kept clear.
pub fn rollout_avoiding_or_nan(
    m: &Deployed,
    obstacles: &ObstacleSet,
    start: &[f64],
    dt: f64,
    steps: usize,
) -> Vec<[f64; 7]> {
    rollout_pose_avoiding(m, obstacles, start, dt, steps)
        .unwrap_or_else(|_| vec![[f64::NAN; 7]; steps + 1])
}

/// [`PoseReport`] of a pose model on its pose dataset.
pub fn evaluate_pose(m: &Deployed, ds: &Dataset) -> PoseReport {
    use crate::trajectory_metrics::dtwd;
    use rayon::prelude::*;
    let spec = ds.pose.expect("a pose dataset");
    let target = pose_of(&spec, &ds.target());
    let q_target = quaternion_of(&target);
    let per_demo: Vec<(f64, f64, f64)> = ds
        .demos
        .par_iter()
        .map(|d| {
            let demo: Vec<[f64; 7]> = d.x.iter().map(|x| pose_of(&spec, x)).collect();
            let traj = rollout_avoiding_or_nan(
                m,
                &ObstacleSet::new(),
                &demo[0],
                d.mean_step(),
                d.x.len() - 1,
            );
            let pos = |v: &[[f64; 7]]| v.iter().map(|p| p[..3].to_vec()).collect::<Vec<_>>();
            let (_, per_point) = dtwd(&pos(&traj), &pos(&demo));
            let angles: Vec<f64> = traj
                .iter()
                .zip(&demo)
                .map(|(a, b)| so3::geodesic(&quaternion_of(a), &quaternion_of(b)).to_degrees())
                .collect();
            let mean = angles.iter().sum::<f64>() / angles.len() as f64;
            (
                per_point,
                mean,
                angles.iter().copied().fold(0.0, max_or_nan),
            )
        })
        .collect();
    let n = per_demo.len() as f64;
    let mut starts: Vec<[f64; 7]> = ds.demos.iter().map(|d| pose_of(&spec, &d.x[0])).collect();
    starts.extend(random_poses(ds, &target, 7));
    let dt = 0.02;
    let steps = (3.0 * ds.longest_duration() / dt).ceil() as usize;
    let ends: Vec<(f64, f64)> = starts
        .par_iter()
        .map(|s| {
            let end = *rollout_avoiding_or_nan(m, &ObstacleSet::new(), s, dt, steps)
                .last()
                .expect("non-empty");
            let dp = crate::data::dist(&end[..3], &target[..3]);
            let da = so3::geodesic(&quaternion_of(&end), &q_target).to_degrees();
            (dp, da)
        })
        .collect();
    let finite_max = |v: &mut dyn Iterator<Item = f64>| {
        v.map(|d| if d.is_nan() { f64::INFINITY } else { d })
            .fold(0.0, f64::max)
    };
    PoseReport {
        position_dtwd_point_mean: per_demo.iter().map(|r| r.0).sum::<f64>() / n,
        rotation_error_deg_mean: per_demo.iter().map(|r| r.1).sum::<f64>() / n,
        rotation_error_deg_max: per_demo.iter().map(|r| r.2).fold(0.0, max_or_nan),
        final_position_max: finite_max(&mut ends.iter().map(|e| e.0)),
        final_angle_deg_max: finite_max(&mut ends.iter().map(|e| e.1)),
        random_max_angle_deg: RANDOM_MAX_ANGLE_DEG,
    }
}
