//! What training fits: velocity pairs, rollout windows and their noisy
//! copies, in model coordinates.

use super::config::{Augment, Loss, DEFAULT_AUGMENT_SIGMA_OF_SCALE};
use crate::data::Dataset;
use ndarray::Array2;
use rand::{Rng, SeedableRng};

/// A physical state in model coordinates: `(x − shift) / scale`.
pub(crate) fn model_coords(x: &[f64], scale: f64, shift: &[f64]) -> Vec<f64> {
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
    pub(super) fn select(&self, idx: &[usize]) -> Self {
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

/// The pairs `(x, v)` followed by `a.copies` noisy copies (model units:
/// the offset's deviation is `a.sigma / scale`, or the default share of
/// the scale), drawn from a generator of their own seeded by `seed`.
pub(super) fn augmented(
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
            pose: None,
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
            pose: None,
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
