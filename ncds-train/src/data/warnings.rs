//! The warnings a set of demonstrations gets when it is read: demos that
//! do not end at one point, a `t` that does not look like seconds,
//! coordinates too far from 0 for `f32`, and jumps between samples.

use super::{dist, Dataset, Demo};

/// The demo whose last sample lies farthest from the common target
/// ([`Dataset::target`], the mean of the demos' last samples): its index
/// in `ds.demos` and that distance. [`preprocess`](super::preprocess) translates every demo by
/// its own such offset, so that each ends on the target.
pub fn farthest_end(ds: &Dataset) -> Option<(usize, f64)> {
    let target = ds.target();
    ds.demos
        .iter()
        .enumerate()
        .filter_map(|(i, d)| Some((i, dist(d.x.last()?, &target))))
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// The longest a demonstration lasts, in seconds, before the set's `t` is
/// taken to be in another unit: robot demonstrations last seconds to a
/// minute (LASA's under 10 s), a set in milliseconds thousands.
pub const MAX_PLAUSIBLE_DEMO_S: f64 = 120.0;

/// The shortest the longest demonstration may last, in seconds, before the
/// set's `t` is taken to be in another unit: 50 periods of the firmware's
/// 1 kHz loop. A set whose demos are over within microseconds trains
/// velocities of millions of units per second.
pub const MIN_PLAUSIBLE_DEMO_S: f64 = 0.05;

/// What both duration warnings say about `t`.
const SECONDS: &str = "`t` is read in seconds (a model's rates, ε, the decay k and the speed limit, are per second, and the firmware steps 1 ms)";

/// The warnings a set gets when it is read: demos that do not end at one
/// point ([`end_spread_warning`]), a `t` that does not look like seconds
/// ([`duration_warning`]), coordinates too far from 0 for `f32`
/// ([`precision_warning`]) and jumps between samples ([`jump_warning`]).
pub fn load_warnings(ds: &Dataset) -> Vec<String> {
    [
        end_spread_warning(ds),
        duration_warning(ds),
        precision_warning(ds),
        jump_warning(ds),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// A warning for a set whose longest demo lasts more than
/// [`MAX_PLAUSIBLE_DEMO_S`] or less than [`MIN_PLAUSIBLE_DEMO_S`]: `t` is
/// read in seconds, and the rates a model has (ε, the latent decay k, the
/// speed limit) and the steps its rollouts and the firmware's 1 kHz loop
/// take are per second, so a set in milliseconds trains a model whose
/// guaranteed convergence is 1 000× too fast for its demos, and a set
/// whose demos are over within a few firmware periods one the loop cannot
/// follow.
pub fn duration_warning(ds: &Dataset) -> Option<String> {
    let (i, longest) = ds
        .demos
        .iter()
        .map(Demo::duration)
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    if longest < MIN_PLAUSIBLE_DEMO_S {
        return Some(format!(
            "warning: {}: the longest demo ({} of {}) lasts {longest:e} s, less than {MIN_PLAUSIBLE_DEMO_S} s: {SECONDS}; if `t` is in another unit, convert it to seconds",
            ds.source,
            i + 1,
            ds.demos.len(),
        ));
    }
    if longest <= MAX_PLAUSIBLE_DEMO_S {
        return None;
    }
    Some(format!(
        "warning: {}: demo {} of {} lasts {longest} s, longer than {MAX_PLAUSIBLE_DEMO_S} s: {SECONDS}; if `t` is in milliseconds, divide it by 1000",
        ds.source,
        i + 1,
        ds.demos.len(),
    ))
}

/// The coarsest `f32` step, as a share of the data's scale, at which the
/// set's coordinates are taken to be resolved: a tenth of the tolerance
/// within which a rollout reaches the target ([`crate::ood::REACH_SHARE`]).
pub const MIN_F32_RESOLUTION_SHARE: f64 = 0.1 * crate::ood::REACH_SHARE;

/// A warning for a set whose coordinates lie so far from 0, for their
/// spread, that `f32` (the blob's shift, the CAN frames' states, the
/// firmware's and `eval`'s arithmetic) steps there by more than
/// [`MIN_F32_RESOLUTION_SHARE`] of the data's scale: the deployed model
/// then cannot resolve states near its target (coordinates near 1e7 with
/// a spread of 46 step by 1, and rollouts stall short of the target).
pub fn precision_warning(ds: &Dataset) -> Option<String> {
    let (lo, hi) = ds.bbox();
    let far = lo.iter().chain(&hi).fold(0.0f64, |m, v| m.max(v.abs()));
    let scale = crate::ood::data_scale(ds);
    let f = far as f32;
    let step = (f.next_up() - f) as f64;
    if scale <= 0.0 || !step.is_finite() || step <= MIN_F32_RESOLUTION_SHARE * scale {
        return None;
    }
    let l = crate::units::Lengths::new(&ds.unit, scale);
    Some(format!(
        "warning: {}: coordinates reach {far:.3e} with a scale of {}: in f32, which the blob, the CAN frames and the firmware use, a step there is {step}, {:.2} % of the scale (a rollout reaches the target within {:.0} %); subtract a fixed offset from the data, and from the robot's states on the bus",
        ds.source,
        l.len(scale, 3),
        100.0 * step / scale,
        100.0 * crate::ood::REACH_SHARE,
    ))
}

/// A step between two samples of a demo counts as a jump when it is this
/// many times the demo's median step...
pub const JUMP_MEDIAN_STEPS: f64 = 20.0;

/// ...and at least this share of the data's scale.
pub const JUMP_SCALE_SHARE: f64 = 0.05;

/// A warning for the largest jump between consecutive samples of any demo,
/// when it exceeds both [`JUMP_MEDIAN_STEPS`] of that demo's median step
/// and [`JUMP_SCALE_SHARE`] of the data's scale: a joint angle wrapped
/// at ±π, a sensor dropout, two recordings joined in one demo. Training
/// would fit the jump as a velocity of its size over one sampling step.
/// The text names the demo, the samples (by their `t`) and the jump.
pub fn jump_warning(ds: &Dataset) -> Option<String> {
    let scale = crate::ood::data_scale(ds);
    let mut worst: Option<(usize, usize, f64)> = None;
    for (i, d) in ds.demos.iter().enumerate() {
        let mut steps: Vec<f64> = d.x.windows(2).map(|w| dist(&w[0], &w[1])).collect();
        if steps.is_empty() {
            continue;
        }
        let (k, big) = steps
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .expect("non-empty");
        steps.sort_by(f64::total_cmp);
        let median = steps[steps.len() / 2];
        if big > JUMP_MEDIAN_STEPS * median
            && big > JUMP_SCALE_SHARE * scale
            && worst.is_none_or(|(_, _, w)| big > w)
        {
            worst = Some((i, k, big));
        }
    }
    let (i, k, big) = worst?;
    let d = &ds.demos[i];
    let l = crate::units::Lengths::new(&ds.unit, scale);
    Some(format!(
        "warning: {}: demo {} of {} jumps by {} between t = {} and t = {} s, {:.0} % of the data's scale: a wrapped angle, a dropout or two recordings joined? Training fits it as a velocity",
        ds.source,
        i + 1,
        ds.demos.len(),
        l.len(big, 3),
        d.t[k],
        d.t[k + 1],
        100.0 * big / scale,
    ))
}

/// A warning for demonstrations that do not end at one point: `Some` when
/// a demo of `ds` (as loaded, before [`preprocess`](super::preprocess)) ends farther from the
/// common target than [`crate::ood::REACH_SHARE`] of the data's scale, the
/// tolerance within which a rollout counts as having reached the target.
/// The text names the demo by its place in the source and says how far
/// [`preprocess`](super::preprocess) moves it.
pub fn end_spread_warning(ds: &Dataset) -> Option<String> {
    let (i, off) = farthest_end(ds)?;
    let scale = crate::ood::data_scale(ds);
    if off <= crate::ood::REACH_SHARE * scale {
        return None;
    }
    Some(format!(
        "warning: {}: the demos do not end at one point: training and evaluation translate each to end on the mean of their last samples, and demo {} of {} (in the source's order) moves by {}, {:.1} % of the data's scale (a rollout reaches the target within {:.0} %)",
        ds.source,
        i + 1,
        ds.demos.len(),
        crate::units::Lengths::new(&ds.unit, scale).len(off, 4),
        100.0 * off / scale,
        100.0 * crate::ood::REACH_SHARE,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::tests::demos;

    /// `w` contains every one of `parts`.
    fn assert_says(w: &str, parts: &[&str]) {
        for part in parts {
            assert!(w.contains(part), "{part}: {w}");
        }
    }

    #[test]
    fn demos_that_end_apart_are_named_with_how_far_they_move() {
        // Ends at (0, 0), (3, 0), (0, 0): the mean is (1, 0); demo 2 ends 2
        // from it, the others 1.
        let ds = demos([[0.0, 0.0], [3.0, 0.0], [0.0, 0.0]]);
        let (i, off) = farthest_end(&ds).unwrap();
        assert_eq!(i, 1);
        assert!((off - 2.0).abs() < 1e-12, "{off}");
        let w = end_spread_warning(&ds).expect("ends 2 apart on a scale of 12");
        assert_says(
            &w,
            &[
                "csv:ends.csv",
                "do not end at one point",
                "demo 2 of 3 ",
                "by 2.0000,",
            ],
        );
        // Within the reach tolerance (1 % of the scale), or ending together:
        // nothing to say.
        let close = demos([[0.0, 0.0], [0.05, 0.0], [0.0, 0.0]]);
        assert!(farthest_end(&close).unwrap().1 > 0.0);
        assert_eq!(end_spread_warning(&close), None);
        assert_eq!(end_spread_warning(&demos([[0.0; 2]; 3])), None);
    }

    #[test]
    fn a_set_whose_demos_last_too_long_or_too_short_for_seconds_is_warned_of() {
        let mut ds = demos([[0.0; 2]; 3]);
        assert_eq!(duration_warning(&ds), None, "1 s demos");
        assert!(load_warnings(&ds).is_empty());
        // The same demos with `t` in milliseconds: 1 000 "s".
        for d in &mut ds.demos {
            for t in &mut d.t {
                *t *= 1000.0;
            }
        }
        ds.demos[2].t.iter_mut().for_each(|t| *t *= 1.5);
        let w = duration_warning(&ds).expect("1 500 s");
        assert_says(
            &w,
            &[
                "csv:ends.csv",
                "demo 3 of 3 lasts 1500 s",
                "in seconds",
                "divide it by 1000",
            ],
        );
        assert_eq!(load_warnings(&ds), vec![w]);
        // Over within microseconds: the longest demo is named.
        for d in &mut ds.demos {
            for t in &mut d.t {
                *t *= 1e-9;
            }
        }
        let w = duration_warning(&ds).expect("1.5 µs");
        assert_says(
            &w,
            &[
                "csv:ends.csv",
                "the longest demo (3 of 3) lasts 1.5e-6 s",
                "less than 0.05 s",
                "convert it to seconds",
            ],
        );
        // From 50 ms on nothing is said.
        for d in &mut ds.demos {
            for t in &mut d.t {
                *t *= 1.01 * MIN_PLAUSIBLE_DEMO_S / 1.5e-6;
            }
        }
        assert_eq!(duration_warning(&ds), None, "{:?}", ds.demos[2].t.last());
    }

    #[test]
    fn coordinates_too_far_from_zero_for_f32_are_warned_of() {
        // A scale of 10, coordinates up to 10.
        let mut ds = demos([[0.0; 2]; 3]);
        assert_eq!(precision_warning(&ds), None);
        // Moved by 1e5: f32 steps by 0.0078 there, 0.08 % of the scale.
        let shift = |ds: &mut Dataset, by: f64| {
            for d in &mut ds.demos {
                for x in &mut d.x {
                    x.iter_mut().for_each(|c| *c += by);
                }
            }
        };
        shift(&mut ds, 1e5);
        assert_eq!(precision_warning(&ds), None);
        // By 1e7: a step of 1, 10 % of it.
        shift(&mut ds, 1e7 - 1e5);
        let w = precision_warning(&ds).expect("a step of 1 on a scale of 10");
        assert_says(
            &w,
            &[
                "csv:ends.csv",
                "reach 1.000e7",
                "a step there is 1,",
                "subtract a fixed offset",
            ],
        );
        assert_eq!(load_warnings(&ds), vec![w]);
    }

    /// Three demos of 201 samples, 10 ms apart, along `x1` from 10 to 0
    /// with progress `p(s)` (`s` from 0 to 1).
    fn dense(p: impl Fn(f64) -> f64) -> Dataset {
        let demo = |k: f64| Demo {
            t: (0..=200).map(|j| 0.01 * j as f64).collect(),
            x: (0..=200)
                .map(|j| {
                    vec![
                        10.0 * (1.0 - p(j as f64 / 200.0)),
                        k * (1.0 - p(j as f64 / 200.0)),
                    ]
                })
                .collect(),
        };
        Dataset {
            source: "csv:jumps.csv".into(),
            unit: String::new(),
            demos: vec![demo(0.0), demo(1.0), demo(2.0)],
            pose: None,
        }
    }

    #[test]
    fn a_jump_between_samples_is_named_by_demo_and_time() {
        let mut ds = dense(|s| s);
        assert_eq!(jump_warning(&ds), None, "steady straight demos");
        // A wrapped angle: demo 2 jumps by 6 against its motion between
        // its samples at t = 0.5 and 0.51 s (5.95 in all), and stays moved.
        for x in &mut ds.demos[1].x[51..] {
            x[0] += 6.0;
        }
        let w = jump_warning(&ds).expect("a jump of 6 on a scale of 10");
        assert_says(
            &w,
            &[
                "csv:jumps.csv",
                "demo 2 of 3 jumps by 5.950",
                "t = 0.5 and t = 0.51 s",
            ],
        );
        assert!(load_warnings(&ds).contains(&w));
        // Uneven speed alone is no jump: a smoothstep, from rest to 1.5×
        // the mean speed and back.
        assert_eq!(jump_warning(&dense(|s| s * s * (3.0 - 2.0 * s))), None);
        // Nor are sparse samples: 11 per demo, each a tenth of the way.
        assert_eq!(jump_warning(&demos([[0.0; 2]; 3])), None);
    }
}
