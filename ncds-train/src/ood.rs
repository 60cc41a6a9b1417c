//! Out-of-distribution starts, as the stable-DS benchmarks run them (SNDS):
//! 48 rollouts per motion, 12 from perturbed demo starts and 36 from a ring
//! and random points around the data, scored by how many reach the target,
//! how far the path leaves the data's 50 %-margin box before it returns,
//! and its length over the straight-line distance to the target.

use crate::data::{dist, Dataset};
use crate::deployed::{rollout, Deployed};
use crate::eval::median;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;

/// Perturbed demo starts.
pub const PERTURBED: usize = 12;
/// Starts on the ring around the data.
pub const RING: usize = 24;
/// Uniform random starts in the margin box.
pub const RANDOM: usize = 12;
/// A rollout *reaches* the target when it ends this share of the data's
/// scale (its largest coordinate distance from the target) from it.
pub const REACH_SHARE: f64 = 0.01;

/// The out-of-distribution report of one model on one motion.
#[derive(Clone, Debug, Serialize)]
pub struct OodReport {
    /// Rollouts (48).
    pub starts: usize,
    /// Share of them that end within [`REACH_SHARE`] of the scale from
    /// the target after three longest demo durations (20 ms Euler steps).
    pub reach_frac: f64,
    /// How far the paths leave the 50 %-margin box (0 inside), data units:
    /// median and worst over the rollouts.
    pub excursion_median: f64,
    /// The worst excursion.
    pub excursion_max: f64,
    /// Path length over the straight-line distance from the start to the
    /// target: median and worst (1 is a straight line).
    pub path_ratio_median: f64,
    /// The worst path ratio.
    pub path_ratio_max: f64,
}

/// The 48 starts for `ds`, seeded: demo starts moved by 10 % of the scale
/// in a random direction (cycling over the demos), a ring (circle in 2-D,
/// random directions beyond) of radius 1.2 × the scale around the target,
/// and uniform points of the 50 %-margin box.
pub fn ood_starts(ds: &Dataset, seed: u64) -> Vec<Vec<f64>> {
    let target = ds.target();
    let scale = data_scale(ds);
    let d = target.len();
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let unit = |r: &mut rand_chacha::ChaCha8Rng| unit_direction(r, d);
    let mut out = Vec::with_capacity(PERTURBED + RING + RANDOM);
    for k in 0..PERTURBED {
        let s = &ds.demos[k % ds.demos.len()].x[0];
        let u = unit(&mut r);
        out.push(s.iter().zip(&u).map(|(a, b)| a + 0.1 * scale * b).collect());
    }
    for k in 0..RING {
        let u = if d == 2 {
            let a = std::f64::consts::TAU * k as f64 / RING as f64;
            vec![a.cos(), a.sin()]
        } else {
            unit(&mut r)
        };
        out.push(
            target
                .iter()
                .zip(&u)
                .map(|(t, c)| t + 1.2 * scale * c)
                .collect(),
        );
    }
    let (lo, hi) = ds.margin_box(0.5);
    for _ in 0..RANDOM {
        out.push((0..d).map(|k| r.gen_range(lo[k]..=hi[k])).collect());
    }
    out
}

/// Up to this dimension [`unit_direction`] draws by rejection from the
/// cube, which accepts 1 draw in 63 at D = 8 (and 1 in 10²⁵ at D = 44).
const CUBE_REJECTION_MAX_DIM: usize = 8;

/// A uniformly distributed unit vector of `R^d`: up to
/// [`CUBE_REJECTION_MAX_DIM`] a point of the cube `[−1, 1]^d` inside the
/// unit ball, normalized (the draws the published results were made with);
/// above it a normalized standard Gaussian (Box–Muller), which is uniform
/// on the sphere in any dimension and costs `d` normals.
fn unit_direction(r: &mut rand_chacha::ChaCha8Rng, d: usize) -> Vec<f64> {
    loop {
        let v: Vec<f64> = if d <= CUBE_REJECTION_MAX_DIM {
            (0..d).map(|_| r.gen_range(-1.0..=1.0)).collect()
        } else {
            (0..d)
                .map(|_| {
                    let u1: f64 = 1.0 - r.gen_range(0.0..1.0);
                    let u2: f64 = r.gen_range(0.0..1.0);
                    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
                })
                .collect()
        };
        let n = v.iter().map(|c| c * c).sum::<f64>().sqrt();
        if n > 1e-3 && (n <= 1.0 || d > CUBE_REJECTION_MAX_DIM) {
            return v.into_iter().map(|c| c / n).collect();
        }
    }
}

/// The largest coordinate distance of a demo sample from the target.
pub fn data_scale(ds: &Dataset) -> f64 {
    let t = ds.target();
    ds.demos
        .iter()
        .flat_map(|d| d.x.iter())
        .flat_map(|x| x.iter().zip(&t).map(|(a, b)| (a - b).abs()))
        .fold(0.0, f64::max)
}

/// How far `path` gets from the box `[lo, hi]` (Euclidean distance to the
/// box, 0 inside), at its farthest point.
pub fn excursion(path: &[Vec<f64>], lo: &[f64], hi: &[f64]) -> f64 {
    path.iter()
        .map(|x| {
            x.iter()
                .zip(lo.iter().zip(hi))
                .map(|(c, (l, h))| (l - c).max(c - h).max(0.0).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
}

/// Length of `path` over the straight-line distance from its first point
/// to `target` (`∞` if the start is the target and the path moves).
pub fn path_ratio(path: &[Vec<f64>], target: &[f64]) -> f64 {
    let len: f64 = path.windows(2).map(|w| dist(&w[0], &w[1])).sum();
    let straight = dist(&path[0], target);
    if straight > 0.0 {
        len / straight
    } else if len == 0.0 {
        1.0
    } else {
        f64::INFINITY
    }
}

/// Rolls out from [`ood_starts`] for three longest demo durations at 20 ms
/// steps and scores the paths.
pub fn evaluate_ood(m: &Deployed, ds: &Dataset) -> OodReport {
    let target = ds.target();
    let tol = REACH_SHARE * data_scale(ds);
    let (lo, hi) = ds.margin_box(0.5);
    let dt = 0.02;
    let steps = (3.0 * ds.longest_duration() / dt).ceil() as usize;
    let starts = ood_starts(ds, 17);
    let scored: Vec<(bool, f64, f64)> = starts
        .par_iter()
        .map(|s| {
            let path = rollout(m, s, dt, steps);
            let end = dist(path.last().expect("non-empty"), &target);
            let finite = path.iter().all(|x| x.iter().all(|c| c.is_finite()));
            let exc = if finite {
                excursion(&path, &lo, &hi)
            } else {
                f64::INFINITY
            };
            let ratio = if finite {
                path_ratio(&path, &target)
            } else {
                f64::INFINITY
            };
            (end <= tol, exc, ratio)
        })
        .collect();
    let n = scored.len();
    OodReport {
        starts: n,
        reach_frac: scored.iter().filter(|s| s.0).count() as f64 / n as f64,
        excursion_median: median(scored.iter().map(|s| s.1).collect()),
        excursion_max: scored.iter().map(|s| s.1).fold(0.0, f64::max),
        path_ratio_median: median(scored.iter().map(|s| s.2).collect()),
        path_ratio_max: scored.iter().map(|s| s.2).fold(0.0, f64::max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Demo;

    #[test]
    fn excursion_and_path_ratio_have_their_known_values() {
        let (lo, hi) = (vec![0.0, 0.0], vec![10.0, 10.0]);
        let inside = vec![vec![1.0, 1.0], vec![9.0, 9.0]];
        assert_eq!(excursion(&inside, &lo, &hi), 0.0);
        // 3 right of the box and 4 above it at one point: 5 out.
        let out = vec![vec![5.0, 5.0], vec![13.0, 14.0], vec![5.0, 5.0]];
        assert!((excursion(&out, &lo, &hi) - 5.0).abs() < 1e-12);
        let straight: Vec<Vec<f64>> = (0..=10).map(|i| vec![i as f64, 0.0]).collect();
        assert!((path_ratio(&straight, &[10.0, 0.0]) - 1.0).abs() < 1e-12);
        // An L of legs 3 and 4 to a target 5 away: 7 / 5.
        let l = vec![vec![0.0, 0.0], vec![3.0, 0.0], vec![3.0, 4.0]];
        assert!((path_ratio(&l, &[3.0, 4.0]) - 1.4).abs() < 1e-12);
        assert_eq!(path_ratio(&[vec![1.0, 1.0]], &[1.0, 1.0]), 1.0);
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn the_starts_are_48_around_the_data_and_seeded() {
        let demo = |y: f64| Demo {
            t: vec![0.0, 1.0, 2.0],
            x: vec![vec![10.0, y], vec![5.0, y / 2.0], vec![0.0, 0.0]],
        };
        let ds = Dataset {
            source: "t".into(),
            unit: "mm".into(),
            demos: vec![demo(4.0), demo(-4.0)],
            pose: None,
        };
        let s = ood_starts(&ds, 1);
        assert_eq!(s.len(), PERTURBED + RING + RANDOM);
        assert_eq!(s, ood_starts(&ds, 1));
        assert_ne!(s, ood_starts(&ds, 2));
        let scale = data_scale(&ds);
        assert_eq!(scale, 10.0);
        for (k, p) in s[..PERTURBED].iter().enumerate() {
            let d = dist(p, &ds.demos[k % 2].x[0]);
            assert!((d - 0.1 * scale).abs() < 1e-9, "perturbed start {k}: {d}");
        }
        for p in &s[PERTURBED..PERTURBED + RING] {
            assert!((dist(p, &[0.0, 0.0]) - 1.2 * scale).abs() < 1e-9);
        }
        let (lo, hi) = ds.margin_box(0.5);
        for p in &s[PERTURBED + RING..] {
            assert!(p
                .iter()
                .zip(lo.iter().zip(&hi))
                .all(|(c, (l, h))| l <= c && c <= h));
        }
    }

    /// In 44 dimensions (where the cube rejects all but 1 draw in 10²⁵) the
    /// starts come as quickly, at the same distances; the directions are
    /// unit vectors whose mean is near 0 (uniform on the sphere).
    #[test]
    fn the_starts_are_drawn_in_any_dimension() {
        let d = 44;
        let demo = |s: f64| Demo {
            t: vec![0.0, 1.0],
            x: vec![
                (0..d).map(|k| s * (k as f64 + 1.0) / d as f64).collect(),
                vec![0.0; d],
            ],
        };
        let ds = Dataset {
            source: "t".into(),
            unit: String::new(),
            demos: vec![demo(10.0), demo(-10.0)],
            pose: None,
        };
        let s = ood_starts(&ds, 3);
        assert_eq!(s.len(), PERTURBED + RING + RANDOM);
        let scale = data_scale(&ds);
        for (k, p) in s[..PERTURBED].iter().enumerate() {
            let dd = dist(p, &ds.demos[k % 2].x[0]);
            assert!((dd - 0.1 * scale).abs() < 1e-9, "perturbed start {k}: {dd}");
        }
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut mean = vec![0.0; d];
        let n = 4000;
        for _ in 0..n {
            let u = unit_direction(&mut r, d);
            assert!((u.iter().map(|c| c * c).sum::<f64>() - 1.0).abs() < 1e-12);
            for (m, c) in mean.iter_mut().zip(&u) {
                *m += c / n as f64;
            }
        }
        // Each coordinate of a uniform unit vector has deviation 1/√d, so
        // the mean of 4 000 has 0.0024: 0.012 is five deviations.
        assert!(mean.iter().all(|m| m.abs() < 0.012), "{mean:?}");
    }
}
