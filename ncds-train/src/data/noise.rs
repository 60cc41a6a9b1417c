//! Sensor noise in densely sampled demonstrations: an estimate of each
//! demo's sample noise, and a warning when that noise dominates the
//! velocities training fits (finite differences of every `downsample`-th
//! sample), which `train --smooth` removes.

use super::{dist, Dataset, Demo};

/// Demos with fewer samples are not checked: between sparse samples the
/// second differences are the motion's own curvature, not noise, and
/// smoothing over ten of their steps would round the motion off.
pub const MIN_NOISE_SAMPLES: usize = 200;

/// The share of a demo's mean speed above which the noise of the
/// velocities training fits is warned of. On the spirals of
/// `scripts/make_noisy_demos.py` (1 kHz, the default downsampling of 4),
/// noise of 28 % of the speed trains as the noise-free set does and 55 %
/// trains 1.4× farther from it (docs/data.md).
pub const MAX_VELOCITY_NOISE_SHARE: f64 = 0.4;

/// The number of segments over which a demo's mean speed is measured:
/// few enough that the noise adds little to their lengths.
const SPEED_SEGMENTS: usize = 50;

/// The standard deviation of white noise on each coordinate of `d`'s
/// samples. With noise of `σ`, the second differences
/// `x[i+1] − 2x[i] + x[i−1]` have variance `6σ²` and covariance `−4σ²`
/// between neighbours; a smooth motion's (its acceleration × step²) are
/// nearly equal at neighbours and cancel in the difference, so
/// `σ² ≈ (var − cov) / 10`. The differences are taken over each sample's
/// own time step (`h̄ ((x[i+1] − x[i])/Δ[i] − (x[i] − x[i−1])/Δ[i−1])`,
/// `h̄` the mean step), so uneven sampling is not taken for noise.
pub fn noise_sigma(d: &Demo) -> Vec<f64> {
    let dim = d.x.first().map_or(0, Vec::len);
    let h = d.mean_step();
    let second: Vec<Vec<f64>> = (1..d.x.len().saturating_sub(1))
        .map(|i| {
            // The steps' ratios to the mean step first: no overflow at
            // any step or coordinate the reader takes.
            let before = h / (d.t[i] - d.t[i - 1]);
            let after = h / (d.t[i + 1] - d.t[i]);
            let (a, b, c) = (&d.x[i - 1], &d.x[i], &d.x[i + 1]);
            (0..dim)
                .map(|k| (c[k] - b[k]) * after - (b[k] - a[k]) * before)
                .collect()
        })
        .collect();
    if second.len() < 2 {
        return vec![0.0; dim];
    }
    (0..dim)
        .map(|k| {
            let var = second.iter().map(|s| s[k] * s[k]).sum::<f64>() / second.len() as f64;
            let cov = second.windows(2).map(|p| p[0][k] * p[1][k]).sum::<f64>()
                / (second.len() - 1) as f64;
            ((var - cov) / 10.0).max(0.0).sqrt()
        })
        .collect()
}

/// The noise of the finite-difference velocities training fits on `d`
/// (every `downsample`-th sample) as a share of the demo's mean speed:
/// `√2 ‖σ‖ / (downsample · s̄)`, with `σ` from [`noise_sigma`] and `s̄` the
/// motion's mean step (its length over `SPEED_SEGMENTS` segments, per
/// sample). `None` for a demo of fewer than [`MIN_NOISE_SAMPLES`] samples
/// or one that does not move.
pub fn velocity_noise_share(d: &Demo, downsample: usize) -> Option<f64> {
    noise_and_share(d, downsample).map(|(_, share)| share)
}

/// [`noise_sigma`] of `d` and its [`velocity_noise_share`].
fn noise_and_share(d: &Demo, downsample: usize) -> Option<(Vec<f64>, f64)> {
    let n = d.x.len();
    if n < MIN_NOISE_SAMPLES {
        return None;
    }
    let every = (n - 1) / SPEED_SEGMENTS;
    let coarse: Vec<&Vec<f64>> = d.x.iter().step_by(every).collect();
    let length: f64 = coarse.windows(2).map(|w| dist(w[0], w[1])).sum();
    let step = length / ((coarse.len() - 1) * every) as f64;
    if step <= 0.0 {
        return None;
    }
    let sigma = noise_sigma(d);
    let norm = sigma.iter().map(|s| s * s).sum::<f64>().sqrt();
    let share = std::f64::consts::SQRT_2 * norm / (downsample.max(1) as f64 * step);
    Some((sigma, share))
}

/// A warning for the noisiest demo of `ds` when its velocities as trained
/// (every `downsample`-th sample) are noisier than
/// [`MAX_VELOCITY_NOISE_SHARE`] of its mean speed: training then fits the
/// noise (docs/data.md: spirals with noise of 0.1 % of their scale train
/// 2.2× farther from the noise-free demos). The text names the demo, the
/// noise and a `--smooth` of about ten sampling steps; `smoothed` says the
/// set was smoothed already (a wider window is then the remedy).
pub fn noise_warning(ds: &Dataset, downsample: usize, smoothed: bool) -> Option<String> {
    let (i, (sigma, share)) = ds
        .demos
        .iter()
        .enumerate()
        .filter_map(|(i, d)| Some((i, noise_and_share(d, downsample)?)))
        .max_by(|(_, (_, a)), (_, (_, b))| a.total_cmp(b))?;
    if share <= MAX_VELOCITY_NOISE_SHARE {
        return None;
    }
    let d = &ds.demos[i];
    let rms = (sigma.iter().map(|s| s * s).sum::<f64>() / sigma.len() as f64).sqrt();
    let l = crate::units::Lengths::of(ds);
    let remedy = if smoothed {
        "smooth over a wider window (a larger --smooth)".to_string()
    } else {
        format!(
            "smooth it before training: --smooth {} (ten sampling steps, in seconds; docs/data.md)",
            two_digits(10.0 * d.mean_step())
        )
    };
    Some(format!(
        "warning: {}: demo {} of {} has sample noise of about {} per coordinate, which makes the velocities training fits (from samples {} s apart) {:.0} % noisy against its mean speed; {remedy}",
        ds.source,
        i + 1,
        ds.demos.len(),
        l.len(rms, 3),
        two_digits(downsample.max(1) as f64 * d.mean_step()),
        100.0 * share,
    ))
}

/// `v > 0` with two significant digits, in plain decimals ("0.010", "0.47").
fn two_digits(v: f64) -> String {
    let decimals = (1 - v.log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A demo of `n + 1` samples `step` seconds apart of a spiral into
    /// (5, 5) over its duration, with Gaussian noise `sigma` per coordinate.
    fn spiral(n: usize, step: f64, sigma: f64) -> Demo {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut gauss = move || crate::data::tests::gauss(&mut r);
        let t: Vec<f64> = (0..=n).map(|i| i as f64 * step).collect();
        let x = (0..=n)
            .map(|i| {
                let u = i as f64 / n as f64;
                let (rad, a) = (40.0 * (1.0 - u), 4.0 * u);
                vec![
                    5.0 + rad * a.cos() + sigma * gauss(),
                    5.0 + rad * a.sin() + sigma * gauss(),
                ]
            })
            .collect();
        Demo { t, x }
    }

    fn set(d: Demo) -> Dataset {
        Dataset {
            source: "csv:noisy.csv".into(),
            unit: String::new(),
            demos: vec![d],
            pose: None,
        }
    }

    #[test]
    fn the_noise_of_a_densely_sampled_motion_is_estimated_and_its_curvature_is_not() {
        for sigma in [0.05, 0.2, 1.0] {
            let est = noise_sigma(&spiral(3000, 1e-3, sigma));
            for e in est {
                assert!((e / sigma - 1.0).abs() < 0.1, "σ {sigma}: {e}");
            }
        }
        // Without noise: the motion's second differences cancel.
        for e in noise_sigma(&spiral(3000, 1e-3, 0.0)) {
            assert!(e < 1e-5, "{e}");
        }
    }

    #[test]
    fn noise_that_dominates_the_trained_velocities_is_warned_of_with_a_smoothing() {
        // 0.2 per coordinate at 1 kHz, about 320 % of the speed at every
        // 4th sample: warned, naming the demo and a --smooth of 10 steps.
        let noisy = set(spiral(3000, 1e-3, 0.2));
        let share = velocity_noise_share(&noisy.demos[0], 4).unwrap();
        assert!(share > 2.0, "{share}");
        let w = noise_warning(&noisy, 4, false).expect("noisy");
        for part in [
            "csv:noisy.csv",
            "demo 1 of 1",
            "about 0.20",
            "0.0040 s apart",
            "--smooth 0.010 ",
        ] {
            assert!(w.contains(part), "{part}: {w}");
        }
        assert!(noise_warning(&noisy, 4, true)
            .unwrap()
            .contains("a larger --smooth"));
        // Coarser downsampling divides the share.
        let coarse = velocity_noise_share(&noisy.demos[0], 40).unwrap();
        assert!((share / coarse - 10.0).abs() < 1e-9, "{share} {coarse}");
        // Noise-free, or noise well below the speed: quiet.
        assert_eq!(noise_warning(&set(spiral(3000, 1e-3, 0.0)), 4, false), None);
        assert_eq!(
            noise_warning(&set(spiral(3000, 1e-3, 0.005)), 4, false),
            None
        );
        // Smoothed over ten steps, the noisy demo is quiet.
        let smoothed = crate::smooth::smooth(&noisy, 0.01);
        assert_eq!(noise_warning(&smoothed, 4, true), None);
        // Sparse demos are not checked: their second differences are the
        // motion's curvature.
        let sparse = set(spiral(MIN_NOISE_SAMPLES - 2, 0.03, 0.2));
        assert_eq!(velocity_noise_share(&sparse.demos[0], 1), None);
        assert_eq!(noise_warning(&sparse, 1, false), None);
    }

    #[test]
    fn uneven_sampling_is_not_noise() {
        // The spiral at samples 0.5 to 1.5 ms apart (a logger's jitter),
        // each at its true time, with noise σ.
        let jittered = |sigma: f64| {
            let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(9);
            let mut t = vec![0.0f64];
            for _ in 0..3000 {
                t.push(t.last().unwrap() + 1e-3 * r.gen_range(0.5..1.5));
            }
            let end = *t.last().unwrap();
            let noise = spiral(3000, 1e-3, sigma).x;
            let clean = spiral(3000, 1e-3, 0.0).x;
            let x = t
                .iter()
                .zip(noise.iter().zip(&clean))
                .map(|(&t, (n, c))| {
                    let u = t / end;
                    let (rad, a) = (40.0 * (1.0 - u), 4.0 * u);
                    let p = [5.0 + rad * a.cos(), 5.0 + rad * a.sin()];
                    (0..2).map(|k| p[k] + n[k] - c[k]).collect()
                })
                .collect();
            Demo { t, x }
        };
        // No noise, every sample kept: nothing to speak of.
        let share = velocity_noise_share(&jittered(0.0), 1).unwrap();
        assert!(share < 0.01, "{share}");
        // Noise on the same samples is still found (over steps this
        // uneven its differences weigh it up to a fifth more).
        for e in noise_sigma(&jittered(0.2)) {
            assert!((e / 0.2 - 1.0).abs() < 0.2, "{e}");
        }
    }

    #[test]
    fn still_and_extreme_demos_give_no_share_or_a_finite_one() {
        let still = Demo {
            t: (0..300).map(|i| i as f64).collect(),
            x: vec![vec![1.0, 2.0]; 300],
        };
        assert_eq!(velocity_noise_share(&still, 4), None);
        // Samples alternating across f32's range, microseconds or years apart.
        for step in [1e-300, 1e6] {
            let wild = Demo {
                t: (0..300).map(|i| i as f64 * step).collect(),
                x: (0..300)
                    .map(|i| vec![if i % 2 == 0 { 3e38 } else { -3e38 }, 0.0])
                    .collect(),
            };
            let share = velocity_noise_share(&wild, 4).unwrap();
            assert!(
                share.is_finite() && share > MAX_VELOCITY_NOISE_SHARE,
                "{share}"
            );
            assert!(noise_warning(&set(wild), 4, false)
                .unwrap()
                .contains("--smooth "));
        }
    }
}
