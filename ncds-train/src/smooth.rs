//! Smoothing demonstrations in time before training (`train --smooth S`):
//! sensor noise on densely sampled demos (1 kHz encoders, motion capture)
//! dominates the finite differences training fits, and downsampling alone
//! does not remove it.
//!
//! Each coordinate at each sample is replaced by a local linear fit over
//! the demo's samples with Gaussian weights in time (standard deviation
//! `σ` seconds, samples within 4σ). A linear fit, not a weighted mean, so
//! a motion that is linear over the window, the demo's first and last
//! samples included, passes unchanged: smoothing does not pull a demo's
//! ends inwards, and so keeps its start and its end on the target.
//!
//! Pose demos are smoothed in their model states `(p, u)`, which the
//! reader has made of them: `u = λ σ⁻¹(Log(q*⁻¹ q))` is a smooth chart of
//! the orientations around the target `q*` (`ncds_embedded::pose`), any
//! `u` is the state of a rotation, and those states are what training
//! fits. So an orientation is not averaged as four quaternion components
//! (whose sign is arbitrary and whose mean leaves the unit sphere) but as
//! a point of the chart.

use crate::data::{Dataset, Demo};

/// Samples farther than this many σ from the one being smoothed get no
/// weight (their Gaussian weight is below 3.4e-4).
const WINDOW_SIGMAS: f64 = 4.0;

/// `ds` with every demo smoothed over `sigma_s` seconds (0: unchanged).
pub fn smooth(ds: &Dataset, sigma_s: f64) -> Dataset {
    Dataset {
        source: ds.source.clone(),
        unit: ds.unit.clone(),
        demos: ds.demos.iter().map(|d| smooth_demo(d, sigma_s)).collect(),
        pose: ds.pose,
    }
}

/// One demo smoothed over `sigma_s` seconds.
fn smooth_demo(d: &Demo, sigma_s: f64) -> Demo {
    if sigma_s <= 0.0 {
        return d.clone();
    }
    let (n, dim) = (d.t.len(), d.x.first().map_or(0, Vec::len));
    let reach = WINDOW_SIGMAS * sigma_s;
    let mut lo = 0;
    let mut x = Vec::with_capacity(n);
    for i in 0..n {
        let ti = d.t[i];
        while d.t[lo] < ti - reach {
            lo += 1;
        }
        // Weighted sums of 1, τ, τ² and of x, τx over the window.
        let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
        let mut t0 = vec![0.0; dim];
        let mut t1 = vec![0.0; dim];
        for j in lo..n {
            let tau = d.t[j] - ti;
            if tau > reach {
                break;
            }
            let w = (-0.5 * (tau / sigma_s).powi(2)).exp();
            s0 += w;
            s1 += w * tau;
            s2 += w * tau * tau;
            for k in 0..dim {
                t0[k] += w * d.x[j][k];
                t1[k] += w * tau * d.x[j][k];
            }
        }
        let det = s0 * s2 - s1 * s1;
        // One sample in the window (σ below the sampling step): nothing to fit.
        if det <= 1e-12 * s0 * s2 {
            x.push(d.x[i].clone());
            continue;
        }
        x.push((0..dim).map(|k| (s2 * t0[k] - s1 * t1[k]) / det).collect());
    }
    Demo { t: d.t.clone(), x }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn set(demos: Vec<Demo>) -> Dataset {
        Dataset {
            source: "csv:test.csv".into(),
            unit: String::new(),
            demos,
            pose: None,
        }
    }

    /// `n + 1` samples 1 ms apart of `f(t)` plus Gaussian noise `sigma`.
    fn sampled(n: usize, sigma: f64, f: impl Fn(f64) -> [f64; 2]) -> Demo {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let t: Vec<f64> = (0..=n).map(|i| i as f64 * 1e-3).collect();
        let x = t
            .iter()
            .map(|&t| {
                let p = f(t);
                (0..2)
                    .map(|k| p[k] + sigma * crate::data::tests::gauss(&mut r))
                    .collect()
            })
            .collect();
        Demo { t, x }
    }

    #[test]
    fn a_linear_motion_passes_unchanged_ends_included() {
        let line = sampled(2000, 0.0, |t| [3.0 - 1.5 * t, 2.0 * t + 1.0]);
        let out = smooth(&set(vec![line.clone()]), 0.02);
        for (a, b) in line.x.iter().zip(&out.demos[0].x) {
            for k in 0..2 {
                assert!((a[k] - b[k]).abs() < 1e-9, "{a:?} {b:?}");
            }
        }
        assert_eq!(out.demos[0].t, line.t);
    }

    #[test]
    fn noise_falls_and_the_curve_stays() {
        let curve = |t: f64| [10.0 * (2.0 * t).cos(), 10.0 * (2.0 * t).sin()];
        let noisy = sampled(3000, 0.2, curve);
        let out = smooth(&set(vec![noisy.clone()]), 0.02);
        let rms = |d: &Demo| {
            let s: f64 =
                d.t.iter()
                    .zip(&d.x)
                    .map(|(&t, x)| {
                        let p = curve(t);
                        (x[0] - p[0]).powi(2) + (x[1] - p[1]).powi(2)
                    })
                    .sum();
            (s / d.t.len() as f64).sqrt()
        };
        let (before, after) = (rms(&noisy), rms(&out.demos[0]));
        // 0.2 per coordinate; a local linear fit over ≈ 2√π σ / dt = 71
        // samples cuts the noise about 6× inside, less at the ends, and
        // its bias on a circle of radius 10 at 2 rad/s is ≈ 0.04.
        assert!((before - 0.283).abs() < 0.01, "{before}");
        assert!(after < before / 3.0, "{before} -> {after}");
        // The ends stay within the noise of the true ends.
        for i in [0, 3000] {
            let p = curve(noisy.t[i]);
            let e = ((out.demos[0].x[i][0] - p[0]).powi(2) + (out.demos[0].x[i][1] - p[1]).powi(2))
                .sqrt();
            assert!(e < 0.15, "sample {i}: {e}");
        }
    }

    #[test]
    fn a_sigma_of_zero_or_below_the_step_changes_nothing() {
        let noisy = sampled(200, 0.2, |t| [t, -t]);
        for sigma in [0.0, 1e-5] {
            let out = smooth(&set(vec![noisy.clone()]), sigma);
            assert_eq!(out.demos[0].x, noisy.x, "σ = {sigma}");
        }
    }
}
