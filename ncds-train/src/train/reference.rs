//! The fit check's reference: a kernel regression of the demonstrations'
//! own velocities (Nadaraya–Watson, Gaussian kernel), rolled out from the
//! demo starts as the model is. It has no stability constraint and takes
//! no training: how closely a field that only interpolates the demos
//! follows them from their starts, the yardstick that tells a model that
//! could fit closer from one that fits as closely as the data allow.

use super::objective::rollout_fit;
use crate::data::bbox;

/// Kernel width, as a share of the demos' largest coordinate extent.
pub const REFERENCE_BANDWIDTH: f64 = 0.08;

/// The kernel regression of the demos' finite-difference velocities.
pub struct KernelField {
    /// Every demo sample but each demo's last.
    x: Vec<Vec<f64>>,
    /// The velocity from each sample to the next.
    v: Vec<Vec<f64>>,
    /// `1 / (2 h²)`.
    inv_two_h2: f64,
}

impl KernelField {
    /// The field of `demos` (states, mean step) with a kernel of
    /// `bandwidth` times their largest coordinate extent; `None` without
    /// two samples or with no extent.
    pub fn new<'d>(
        demos: impl IntoIterator<Item = (&'d [Vec<f64>], f64)>,
        bandwidth: f64,
    ) -> Option<Self> {
        let demos: Vec<(&[Vec<f64>], f64)> = demos.into_iter().collect();
        let dim = demos
            .iter()
            .find_map(|(xs, _)| xs.first())
            .map_or(0, Vec::len);
        let (lo, hi) = bbox(dim, demos.iter().flat_map(|(xs, _)| xs.iter()));
        let (mut x, mut v) = (Vec::new(), Vec::new());
        for &(xs, dt) in demos.iter().filter(|(_, dt)| *dt > 0.0) {
            for w in xs.windows(2) {
                x.push(w[0].clone());
                v.push(w[1].iter().zip(&w[0]).map(|(b, a)| (b - a) / dt).collect());
            }
        }
        let extent = lo.iter().zip(&hi).map(|(l, h)| h - l).fold(0.0, f64::max);
        let h = bandwidth * extent;
        (!x.is_empty() && h > 0.0 && h.is_finite()).then(|| Self {
            x,
            v,
            inv_two_h2: 1.0 / (2.0 * h * h),
        })
    }

    /// The kernel-weighted mean of the sample velocities at `p`: weights
    /// relative to the nearest sample's, so they never all underflow.
    pub fn velocity(&self, p: &[f64]) -> Vec<f64> {
        let d2: Vec<f64> = self
            .x
            .iter()
            .map(|s| s.iter().zip(p).map(|(a, b)| (a - b) * (a - b)).sum())
            .collect();
        let nearest = d2.iter().copied().fold(f64::INFINITY, f64::min);
        let mut out = vec![0.0; p.len()];
        let mut total = 0.0;
        for (d, v) in d2.iter().zip(&self.v) {
            let w = (-(d - nearest) * self.inv_two_h2).exp();
            total += w;
            for (o, vk) in out.iter_mut().zip(v) {
                *o += w * vk;
            }
        }
        for o in &mut out {
            *o /= total;
        }
        out
    }
}

/// The reference's rollout fit on `demos` (as [`rollout_fit`] measures a
/// model's): `(mean, max)` per-point DTWD, infinite if a rollout diverges
/// or the demos give no field.
pub fn reference_fit<'d>(
    demos: impl IntoIterator<Item = (&'d [Vec<f64>], f64)> + Clone,
) -> (f64, f64) {
    match KernelField::new(demos.clone(), REFERENCE_BANDWIDTH) {
        Some(field) => rollout_fit(demos, |x| field.velocity(x)),
        None => (f64::INFINITY, f64::INFINITY),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` samples of `x(t) = start + t·vel`, step `dt`.
    fn line(start: [f64; 2], vel: [f64; 2], n: usize, dt: f64) -> Vec<Vec<f64>> {
        (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                vec![start[0] + t * vel[0], start[1] + t * vel[1]]
            })
            .collect()
    }

    #[test]
    fn demos_at_one_constant_velocity_are_followed_exactly() {
        let a = line([0.0, 0.0], [2.0, -1.0], 50, 0.02);
        let b = line([0.0, 0.5], [2.0, -1.0], 50, 0.02);
        let demos = [(&a[..], 0.02), (&b[..], 0.02)];
        let field = KernelField::new(demos, REFERENCE_BANDWIDTH).unwrap();
        for p in [[0.3, 0.1], [5.0, 5.0], [-40.0, 7.0]] {
            let v = field.velocity(&p);
            assert!(
                (v[0] - 2.0).abs() < 1e-12 && (v[1] + 1.0).abs() < 1e-12,
                "{v:?}"
            );
        }
        let (mean, max) = reference_fit(demos);
        assert!(mean < 1e-12 && max < 1e-12, "{mean} {max}");
    }

    #[test]
    fn the_velocity_is_the_kernel_weighted_mean_of_the_samples() {
        // Two one-step demos: samples (0, 0) with velocity (1, 0) and
        // (1, 0) with velocity (0, 3); extent 3 (the second ends at
        // (1, 3)), so h = 0.24.
        let a = [vec![0.0, 0.0], vec![1.0, 0.0]];
        let b = [vec![1.0, 0.0], vec![1.0, 3.0]];
        let field = KernelField::new([(&a[..], 1.0), (&b[..], 1.0)], 0.08).unwrap();
        // Midway the two weigh the same.
        let v = field.velocity(&[0.5, 0.0]);
        assert!(
            (v[0] - 0.5).abs() < 1e-12 && (v[1] - 1.5).abs() < 1e-12,
            "{v:?}"
        );
        // At 0.4 the weights are exp(-0.16/2h²) and exp(-0.36/2h²).
        let h2 = 2.0 * 0.24f64 * 0.24;
        let (wa, wb) = ((-0.16 / h2).exp(), (-0.36 / h2).exp());
        let v = field.velocity(&[0.4, 0.0]);
        assert!((v[0] - wa / (wa + wb)).abs() < 1e-12, "{v:?}");
        assert!((v[1] - 3.0 * wb / (wa + wb)).abs() < 1e-12, "{v:?}");
        // Far away from both the weights still sum to one (no underflow).
        let v = field.velocity(&[1e4, 1e4]);
        assert!(v.iter().all(|c| c.is_finite()), "{v:?}");
    }

    #[test]
    fn no_samples_or_no_extent_give_no_field() {
        let one = [vec![1.0, 2.0]];
        assert!(KernelField::new([(&one[..], 0.1)], 0.08).is_none());
        assert_eq!(reference_fit([(&one[..], 0.1)]).0, f64::INFINITY);
    }
}
