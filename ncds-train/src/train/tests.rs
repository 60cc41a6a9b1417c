//! The training loop as a whole: noisy copies, the restart search, windows.

use super::candidate::{candidate_rng, Candidate};
use super::objective::{Objective, TrainingSet};
use super::pairs::model_coords;
use super::*;
use crate::data::Demo;
use ncds_embedded::blob::ModelKind;
use ndarray::Array2;

/// Two short spirals into the origin.
fn spirals() -> Dataset {
    let demo = |phase: f64| {
        let t: Vec<f64> = (0..40).map(|i| 0.05 * i as f64).collect();
        let x = t
            .iter()
            .map(|&s| {
                let (r, a) = (10.0 * (1.0 - s / 1.95), phase + 2.0 * s);
                vec![r * a.cos(), r * a.sin()]
            })
            .collect();
        Demo { t, x }
    };
    Dataset {
        source: "spirals".into(),
        unit: "mm".into(),
        demos: vec![demo(0.0), demo(0.7)],
        pose: None,
    }
}

fn small_spec() -> ModelSpec {
    let mut spec = ModelSpec::defaults_above_2d(ModelKind::Metric, 2);
    spec.hidden = 8;
    spec.flow_layers = 2;
    spec.flow_hidden = 8;
    spec
}

/// Six epochs in minibatches of 16, one training (no fit-check retries):
/// the schedule the search and fit-check tests compare runs on.
fn short_run() -> TrainConfig {
    TrainConfig {
        epochs: 6,
        batch: 16,
        progress: false,
        fit_retries: 0,
        fit_reference: Some(0.0),
        ..Default::default()
    }
}

/// Candidate `k` alone, `epochs` epochs on `cfg`'s schedule: its
/// last-epoch loss and the parameters `train` would keep from it.
fn candidate_alone(k: usize, epochs: usize, cfg: &TrainConfig) -> (f64, Vec<f64>) {
    candidate_alone_with(&small_spec(), k, epochs, cfg)
}

/// Trainings `0..n` (streams `0..n`, 6 epochs each) alone: their
/// parameters, their rollout fits on `ob` and the index of the best.
fn best_of_trainings_alone(
    n: usize,
    ob: &Objective,
    cfg: &TrainConfig,
) -> (Vec<Vec<f64>>, Vec<f64>, usize) {
    let alone: Vec<Vec<f64>> = (0..n).map(|k| candidate_alone(k, 6, cfg).1).collect();
    let means: Vec<f64> = alone.iter().map(|p| ob.rollout_dtwd(p).0).collect();
    let best = (0..n)
        .min_by(|&a, &b| means[a].total_cmp(&means[b]))
        .expect("at least one training");
    (alone, means, best)
}

/// [`candidate_alone`] for another spec.
fn candidate_alone_with(
    spec: &ModelSpec,
    k: usize,
    epochs: usize,
    cfg: &TrainConfig,
) -> (f64, Vec<f64>) {
    let su = TrainingSet::new(spec, &spirals(), cfg);
    let pb = su.objective(cfg);
    let mut run = Candidate::new(&su.net, su.x.nrows(), candidate_rng(cfg.seed, k));
    for _ in 0..epochs {
        run.epoch(&pb);
    }
    let score = run.rank(&pb);
    (score, run.into_kept(&pb).1)
}

#[test]
fn noisy_copies_move_each_pair_and_correct_its_velocity_at_the_gain() {
    let plain_cfg = TrainConfig {
        progress: false,
        augment: None,
        ..Default::default()
    };
    let a = Augment {
        copies: 2,
        sigma: Some(0.5),
        gain: 3.0,
    };
    let cfg = TrainConfig {
        augment: Some(a),
        ..plain_cfg.clone()
    };
    let plain = TrainingSet::new(&small_spec(), &spirals(), &plain_cfg);
    let su = TrainingSet::new(&small_spec(), &spirals(), &cfg);
    let n = plain.x.nrows();
    assert_eq!(su.x.nrows(), 3 * n);
    // An epoch draws as many rows as before: the same cost.
    assert_eq!(
        su.objective(&cfg).per_epoch,
        plain.objective(&plain_cfg).per_epoch
    );
    let rows = |m: &Array2<f64>, c: usize| m.slice(ndarray::s![c * n..(c + 1) * n, ..]).to_owned();
    assert_eq!(rows(&su.x, 0), plain.x);
    assert_eq!(rows(&su.v, 0), plain.v);
    let scale = su.net.header.scale as f64;
    let sd = a.sigma.unwrap() / scale;
    let half_width = sd * 3f64.sqrt();
    let mut sq = 0.0;
    for c in 1..=2 {
        let delta = rows(&su.x, c) - &plain.x;
        let dv = rows(&su.v, c) - &plain.v;
        for (d, w) in delta.iter().zip(dv.iter()) {
            assert!(d.abs() <= half_width && d.abs() > 0.0, "offset {d}");
            assert!(
                (w + a.gain * d).abs() < 1e-12,
                "velocity change {w} for offset {d}"
            );
            sq += d * d;
        }
    }
    assert_ne!(
        rows(&su.x, 1),
        rows(&su.x, 2),
        "copies draw their own offsets"
    );
    let got_sd = (sq / (4 * n) as f64).sqrt();
    assert!(
        (got_sd / sd - 1.0).abs() < 0.15,
        "deviation {got_sd} vs {sd}"
    );
    // Seeded: the same copies again, other ones for another seed.
    assert_eq!(TrainingSet::new(&small_spec(), &spirals(), &cfg).x, su.x);
    let other = TrainConfig {
        seed: 1,
        ..cfg.clone()
    };
    assert_ne!(TrainingSet::new(&small_spec(), &spirals(), &other).x, su.x);
}

#[test]
fn corrective_noise_teaches_the_field_to_return_to_the_demos() {
    let plain_cfg = TrainConfig {
        epochs: 400,
        batch: 16,
        progress: false,
        augment: None,
        ..Default::default()
    };
    let gain = 4.0;
    let mut spec = small_spec();
    spec.hidden = 32;
    spec.flow_hidden = 32;
    // One spiral: the offsets of a second, nearby demo would blur the
    // corrections where the two come within a few σ of each other.
    let mut one = spirals();
    one.demos.truncate(1);
    let cfg = TrainConfig {
        augment: Some(Augment {
            copies: 4,
            sigma: Some(1.0),
            gain,
        }),
        ..plain_cfg.clone()
    };
    // The mean rate (f(x + r n) − f(x − r n)) · n / 2r along the demo's
    // normal n (r = 0.3 mm), over its interior samples: negative when
    // the field pulls a state that left the demo sideways back to it.
    let return_rate = |cfg: &TrainConfig| {
        let got = train(&spec, &one, cfg);
        let h = &got.net.header;
        let scale = h.scale as f64;
        let shift: Vec<f64> = h.shift.iter().map(|&v| v as f64).collect();
        let r = 0.3 / scale;
        let (mut total, mut count) = (0.0, 0);
        for demo in &one.demos {
            for w in demo.x.windows(3) {
                let (a, b) = (
                    model_coords(&w[0], scale, &shift),
                    model_coords(&w[2], scale, &shift),
                );
                let t = [b[0] - a[0], b[1] - a[1]];
                let len = (t[0] * t[0] + t[1] * t[1]).sqrt();
                let n = [-t[1] / len, t[0] / len];
                let x = model_coords(&w[1], scale, &shift);
                let at = |sign: f64| {
                    let p = ndarray::arr2(&[[x[0] + sign * r * n[0], x[1] + sign * r * n[1]]]);
                    got.net.velocity(&got.params, p.view())
                };
                let df = at(1.0) - at(-1.0);
                total += (df[[0, 0]] * n[0] + df[[0, 1]] * n[1]) / (2.0 * r);
                count += 1;
            }
        }
        total / count as f64
    };
    let (plain, corrected) = (return_rate(&plain_cfg), return_rate(&cfg));
    assert!(
        corrected < -0.5 * gain && corrected < plain - 1.0,
        "return rate {plain:.2} 1/s without, {corrected:.2} 1/s with corrective noise (gain {gain})"
    );
}

#[test]
fn the_search_keeps_the_lowest_loss_candidate_and_one_candidate_is_no_search() {
    let base = short_run();
    let ds = spirals();
    let plain = train(&small_spec(), &ds, &base);
    // Candidate 0 is the seed's own stream: with the search switched
    // off, or given no warm-up epochs to tell candidates apart, the
    // result is the plain run's, bit for bit.
    let no_warm = TrainConfig {
        restarts: 3,
        restart_epochs: 0,
        ..base.clone()
    };
    assert_eq!(train(&small_spec(), &ds, &no_warm).params, plain.params);
    // Three candidates, warmed 3 epochs each: the kept one is the
    // argmin of their losses, and continues from where it was.
    let searched = TrainConfig {
        restarts: 3,
        restart_epochs: 3,
        ..base.clone()
    };
    let losses: Vec<f64> = (0..3).map(|k| candidate_alone(k, 3, &searched).0).collect();
    assert!(
        losses.windows(2).all(|w| w[0] != w[1]),
        "candidates must differ: {losses:?}"
    );
    let winner = (0..3)
        .min_by(|&a, &b| losses[a].total_cmp(&losses[b]))
        .unwrap();
    let got = train(&small_spec(), &ds, &searched);
    // The winner trained alone for all 6 epochs on its own stream.
    let expect = candidate_alone(winner, searched.epochs, &searched).1;
    assert_eq!(got.params, expect, "winner {winner} of {losses:?}");
    if winner != 0 {
        assert_ne!(got.params, plain.params);
    }
}

#[test]
fn windows_train_at_the_cost_of_one_step_epochs_and_lower_their_loss() {
    let cfg = TrainConfig {
        epochs: 40,
        batch: 16,
        progress: false,
        horizon: 3,
        fit_retries: 0,
        ..Default::default()
    };
    let su = TrainingSet::new(&small_spec(), &spirals(), &cfg);
    let pb = su.objective(&cfg);
    // One window in three per epoch, a third of the minibatch: the same
    // number of velocity evaluations per epoch and per step.
    assert_eq!(pb.per_epoch, su.x.nrows().div_ceil(3));
    assert_eq!(pb.batch, 5);
    let p0 = su.net.init(&mut candidate_rng(cfg.seed, 0));
    let np = p0.len();
    let before = pb.loss_and_grad(&p0, None, 1.0, &mut vec![0.0; np]);
    let got = train(&small_spec(), &spirals(), &cfg);
    let after = pb.loss_and_grad(&got.params, None, 1.0, &mut vec![0.0; np]);
    assert!(after < 0.5 * before, "window loss {before} -> {after}");
}

#[test]
fn the_rollout_ranked_search_keeps_the_candidate_whose_rollouts_fit_best() {
    let cfg = TrainConfig {
        restarts: 3,
        restart_epochs: 3,
        restart_by: RestartScore::Rollout,
        ..short_run()
    };
    let scores: Vec<f64> = (0..3).map(|k| candidate_alone(k, 3, &cfg).0).collect();
    let losses: Vec<f64> = (0..3)
        .map(|k| {
            let by_loss = TrainConfig {
                restart_by: RestartScore::Loss,
                ..cfg.clone()
            };
            candidate_alone(k, 3, &by_loss).0
        })
        .collect();
    assert!(
        scores.iter().all(|s| s.is_finite() && *s > 0.0),
        "{scores:?}"
    );
    assert_ne!(scores, losses, "the two rankings must use different scores");
    let winner = (0..3)
        .min_by(|&a, &b| scores[a].total_cmp(&scores[b]))
        .unwrap();
    let got = train(&small_spec(), &spirals(), &cfg);
    assert_eq!(
        got.params,
        candidate_alone(winner, 6, &cfg).1,
        "winner {winner} of {scores:?}"
    );
}

#[test]
fn the_fit_check_stores_the_kept_models_rollout_fit_and_retrains_above_its_bound() {
    let base = short_run();
    let ds = spirals();
    let one = train(&small_spec(), &ds, &base);
    let fit = one.net.header.meta.fit.expect("train measures the fit");
    let scale = one.net.header.scale as f64;
    assert_eq!(fit.trainings, 1);
    assert_eq!(fit.tolerance, (base.fit_tolerance * scale) as f32);
    assert!(
        fit.dtwd_mean > 0.0 && fit.dtwd_max >= fit.dtwd_mean,
        "{fit:?}"
    );
    // The same figure, measured independently: the deployed f32 model's
    // Euler rollouts from the demo starts, scored by `eval` in physical units.
    let m = crate::deployed::load_bytes(&one.to_blob(), "fit").unwrap();
    let r = crate::eval::evaluate(&m, &ds);
    let rel = (r.dtwd_point_mean - fit.dtwd_mean as f64).abs() / r.dtwd_point_mean;
    assert!(
        rel < 0.02,
        "eval {} vs fit check {}",
        r.dtwd_point_mean,
        fit.dtwd_mean
    );

    // A bound nothing meets: every retry runs, each on its own streams, and
    // the model kept is the one whose rollouts fit best.
    let strict = TrainConfig {
        fit_tolerance: 0.0,
        fit_retries: 2,
        fit_eps_factor: 1.0,
        ..base.clone()
    };
    let got = train(&small_spec(), &ds, &strict);
    let got_fit = got.net.header.meta.fit.unwrap();
    assert_eq!(got_fit.trainings, 3);
    let su = TrainingSet::new(&small_spec(), &ds, &base);
    let ob = su.objective(&base);
    let (alone, means, best) = best_of_trainings_alone(3, &ob, &base);
    assert!(
        means.windows(2).all(|w| w[0] != w[1]),
        "trainings must differ: {means:?}"
    );
    assert_eq!(got.params, alone[best], "best {best} of {means:?}");
    assert_eq!(got_fit.dtwd_mean, (means[best] * scale) as f32);

    // A bound the first training just meets (the bound is a share of the
    // scale, the stored figure physical): no retry, the plain result.
    let loose = TrainConfig {
        fit_tolerance: 1.001 * fit.dtwd_mean as f64 / scale,
        fit_retries: 2,
        ..base.clone()
    };
    let kept = train(&small_spec(), &ds, &loose);
    assert_eq!(kept.params, one.params);
    assert_eq!(kept.net.header.meta.fit.unwrap().trainings, 1);
    // One it just misses: a retry.
    let tight = TrainConfig {
        fit_tolerance: 0.999 * fit.dtwd_mean as f64 / scale,
        ..loose
    };
    let retried = train(&small_spec(), &ds, &tight);
    assert!(retried.net.header.meta.fit.unwrap().trainings >= 2);

    // With a factor on ε, retry k trains at ε·factor^k: the kept model is
    // the best of the three, and its header carries its own ε.
    let relaxed = TrainConfig {
        fit_eps_factor: 0.5,
        ..strict.clone()
    };
    let got = train(&small_spec(), &ds, &relaxed);
    let eps: Vec<f32> = (0..3).map(|k| small_spec().eps * 0.5f32.powi(k)).collect();
    // Retry k is candidate k (stream k) trained alone at ε_k.
    let runs: Vec<(f64, Vec<f64>)> = (0..3)
        .map(|k| {
            let mut spec = small_spec();
            spec.eps = eps[k];
            let p = candidate_alone_with(&spec, k, base.epochs, &base).1;
            let ts = TrainingSet::new(&spec, &ds, &base);
            (ts.objective(&base).rollout_dtwd(&p).0, p)
        })
        .collect();
    let best = (0..3)
        .min_by(|&a, &b| runs[a].0.total_cmp(&runs[b].0))
        .unwrap();
    assert_eq!(got.net.header.eps, eps[best]);
    assert_eq!(got.params, runs[best].1);
    assert_eq!(runs[0].1, alone[0]);
    assert_ne!(
        runs[1].1, alone[1],
        "a different ε trains a different model"
    );
}

#[test]
fn the_reference_test_retrains_at_the_same_eps_and_keeps_the_best() {
    let base = short_run();
    let ds = spirals();
    let su = TrainingSet::new(&small_spec(), &ds, &base);
    let ob = su.objective(&base);
    let (reference, _) = ob.reference_dtwd();
    assert!(reference.is_finite() && reference > 0.0, "{reference}");
    let scale = su.net.header.scale as f64;

    // A bound nothing meets: every retraining runs at the same ε on its own
    // streams, the best is kept, and the header's bound is the reference's.
    let strict = TrainConfig {
        fit_reference: Some(1e-6),
        fit_reference_retries: 2,
        // Within the tolerance always: no retry relaxes ε.
        fit_tolerance: 1e6,
        fit_retries: 2,
        ..base.clone()
    };
    let got = train(&small_spec(), &ds, &strict);
    let fit = got.net.header.meta.fit.unwrap();
    assert_eq!(fit.trainings, 3);
    assert_eq!(got.net.header.eps, small_spec().eps);
    assert_eq!(fit.tolerance, (1e-6 * reference * scale) as f32);
    let (alone, means, best) = best_of_trainings_alone(3, &ob, &base);
    assert_eq!(got.params, alone[best], "best {best} of {means:?}");

    // A bound the first training meets: no retraining, the plain result,
    // and the header's bound the lower of the two.
    let plain = train(&small_spec(), &ds, &base);
    let loose = TrainConfig {
        fit_reference: Some(1e6),
        ..strict.clone()
    };
    let kept = train(&small_spec(), &ds, &loose);
    assert_eq!(kept.params, plain.params);
    let fit = kept.net.header.meta.fit.unwrap();
    assert_eq!(fit.trainings, 1);
    assert_eq!(fit.tolerance, ((1e6 * reference).min(1e6) * scale) as f32);

    // Without retries the check only measures: no reference test either.
    let measure_only = TrainConfig {
        fit_retries: 0,
        ..strict.clone()
    };
    let one = train(&small_spec(), &ds, &measure_only);
    let fit = one.net.header.meta.fit.unwrap();
    assert_eq!((fit.trainings, &one.params), (1, &plain.params));
    assert_eq!(fit.tolerance, (1e6 * scale) as f32);
}

#[test]
fn the_reference_test_is_on_by_default_for_the_default_kind_on_2d_data_only() {
    let cfg = TrainConfig::default();
    assert_eq!(
        cfg.fit_reference_for(ModelKind::Metric, 2),
        Some(DEFAULT_FIT_REFERENCE)
    );
    for dim in [3, 7, 44] {
        assert_eq!(
            cfg.fit_reference_for(ModelKind::Metric, dim),
            None,
            "{dim}-D"
        );
    }
    for kind in [ModelKind::Ncds, ModelKind::Anchored] {
        assert_eq!(cfg.fit_reference_for(kind, 2), None, "{kind:?}");
    }
    let off = TrainConfig {
        fit_reference: Some(0.0),
        ..cfg.clone()
    };
    assert_eq!(off.fit_reference_for(ModelKind::Metric, 2), None);
    let set = TrainConfig {
        fit_reference: Some(1.2),
        ..cfg
    };
    assert_eq!(set.fit_reference_for(ModelKind::Ncds, 7), Some(1.2));
}
