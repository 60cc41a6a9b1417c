//! The contraction measurement against fields with known eigenvalues.

use crate::common;
use common::*;
use ncds_embedded::blob::{FieldKind, ModelKind};
use ncds_train::{deployed, eval};

#[test]
fn measured_eigenvalue_of_a_linear_field_is_exact() {
    // Anchored linear field: f = −(LᵀL + εI)(x − x*) (+ skew, which leaves sym(J) unchanged).
    for skew in [false, true] {
        let s = ncds_train::spec::ModelSpec {
            field: FieldKind::Linear,
            skew,
            ..spec(ModelKind::Anchored, 2)
        };
        let mut t = random_model(&s, 2);
        let l = [1.5, 0.5, -0.25, 2.0];
        t.params[..4].copy_from_slice(&l);
        if skew {
            t.params[4] = 3.0;
        }
        let m = deployed::load_bytes(&t.to_blob(), "fixture").unwrap();
        // LᵀL with L row-major [[1.5, 0.5], [-0.25, 2.0]].
        let a = [1.5f64 * 1.5 + 0.0625, 1.5 * 0.5 - 0.25 * 2.0, 0.25 + 4.0];
        let (tr, det) = (a[0] + a[2], a[0] * a[2] - a[1] * a[1]);
        let lmin = 0.5 * (tr - (tr * tr - 4.0 * det).sqrt());
        let want = -(lmin + s.eps as f64);
        let c = eval::contraction(
            &m,
            &eval::sample_box(&[-100.0, -100.0], &[100.0, 100.0], 7, 0),
        );
        assert!(
            (c.max_eig - want).abs() < 1e-5,
            "skew={skew}: {} vs {want}",
            c.max_eig
        );
        assert_eq!(c.frac_nonneg, 0.0);
    }
}

#[test]
fn expanding_field_is_reported_as_not_contracting() {
    // Unconstrained linear ablation is not representable (linear needs the
    // constraint), so use an unconstrained network: J = raw output; flip the
    // output bias to +2I and zero the output weights: f = 2 (x − x*).
    let s = ncds_train::spec::ModelSpec {
        unconstrained: true,
        ..spec(ModelKind::Anchored, 2)
    };
    let mut t = random_model(&s, 3);
    let n = t.params.len();
    let (h, d) = (s.hidden, 2);
    let b3 = n - d * d;
    let w3 = b3 - h * d * d;
    for p in &mut t.params[w3..b3] {
        *p = 0.0;
    }
    t.params[b3..].copy_from_slice(&[2.0, 0.0, 0.0, 2.0]);
    let m = deployed::load_bytes(&t.to_blob(), "fixture").unwrap();
    let c = eval::contraction(
        &m,
        &eval::sample_box(&[-100.0, -100.0], &[100.0, 100.0], 5, 0),
    );
    assert!((c.max_eig - 2.0).abs() < 1e-5, "{}", c.max_eig);
    assert_eq!(c.frac_nonneg, 1.0);
}

/// The core's test data: the example model and its demos.
const CORE_DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../ncds-embedded/tests/data");

/// The core's example blob and the same blob with its weights times 1e30
/// (valid: finite weights; its f32 arithmetic overflows).
fn example_and_overflowing_blob() -> (Vec<u8>, Vec<u8>) {
    let example = std::fs::read(format!("{CORE_DATA}/example.ncds")).unwrap();
    let image = scaled_weights(&example, 1e30);
    (example, image)
}

/// The overflowing example model, its data set (`spirals.csv`) and the
/// example blob itself.
fn overflowing_example() -> (deployed::Deployed, ncds_train::data::Dataset, Vec<u8>) {
    let (example, image) = example_and_overflowing_blob();
    let m = deployed::load_bytes(&image, "example × 1e30").unwrap();
    let ds = ncds_train::data::load_csv(std::path::Path::new(&format!("{CORE_DATA}/spirals.csv")))
        .unwrap();
    (m, ds, example)
}

/// `rollout` writes an overflowing model's NaN states as they are and
/// says on stderr how many rollouts leave the finite numbers and where the
/// first one does; the example itself rolls out without the warning.
#[test]
fn rollout_warns_of_the_rollouts_of_an_overflowing_model_that_leave_the_finite_numbers() {
    let dir = std::env::temp_dir().join(format!("ncds-contraction-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (example, image) = example_and_overflowing_blob();
    let starts = dir.join("starts.csv");
    std::fs::write(&starts, "x1,x2\n45,5\n-30,20\n").unwrap();
    for (name, blob, overflows) in [("example", &example, false), ("overflow", &image, true)] {
        let model = dir.join(format!("{name}.ncds"));
        std::fs::write(&model, blob).unwrap();
        let out = dir.join(format!("{name}-rollout.csv"));
        let stderr = run_ok_stderr(&mut rollout_cmd(&model, &starts, &["--steps", "50"], &out));
        let csv = std::fs::read_to_string(&out).unwrap();
        assert_eq!(csv.lines().count(), 1 + 2 * 51, "{name}");
        assert_eq!(csv.contains("NaN"), overflows, "{name}");
        if overflows {
            assert!(
                stderr.contains(
                    "2 of 2 rollouts leave the finite numbers (the first: start 0 at t = 0.02 s)"
                ),
                "{stderr}"
            );
        } else {
            assert!(!stderr.contains("warning"), "{stderr}");
        }
    }
}

/// The same model modulated by an obstacle on the first demo: the shares
/// of `eval --obstacles` count its non-finite points as failing and name
/// how many, with and without the obstacle; the example itself has none.
#[test]
fn an_overflowing_model_around_an_obstacle_is_measured_as_nan_not_as_contractive() {
    use ncds_embedded::obstacle::{Obstacle, ObstacleSet};
    use ncds_train::avoid;
    let (m, ds, example) = overflowing_example();
    let scale = ncds_train::ood::data_scale(&ds);
    let x = &ds.demos[0].x;
    let c = &x[(x.len() - 1) * 2 / 5];
    let r = (0.1 * scale) as f32;
    let mut obs = ObstacleSet::new();
    obs.push(
        Obstacle::new(
            &[c[0] as f32, c[1] as f32],
            &[r, r],
            (0.01 * scale) as f32,
            &[0.0, 0.0],
            0.0,
        )
        .unwrap(),
    )
    .unwrap();
    let o = avoid::evaluate(&m, &ds, &obs);
    // Its rollouts turn NaN: none reaches the target, each reads as
    // entering, and the NaN surface field has no saddle to list.
    assert_eq!(o.reached, 0, "{o:?}");
    assert_eq!(o.entered, o.starts, "{o:?}");
    assert!(o.min_gamma.is_nan(), "{}", o.min_gamma);
    assert!(
        o.saddles_searched && o.saddles.is_empty(),
        "{:?}",
        o.saddles
    );
    assert!(o.modulated_points > 0, "{o:?}");
    assert!(o.modulated_max_eig.is_nan(), "{}", o.modulated_max_eig);
    // Each share names its non-finite points: they are among those counted.
    for (field, n, share) in [
        ("modulated", o.modulated_non_finite, o.modulated_frac_nonneg),
        (
            "without obstacles",
            o.nominal_non_finite,
            o.nominal_frac_nonneg,
        ),
    ] {
        assert!(
            n > 0 && n as f64 <= share * o.modulated_points as f64 + 0.5 && share > 0.5,
            "{field}: {n} non-finite, {share} of {} points >= 0",
            o.modulated_points
        );
    }
    let m1 = deployed::load_bytes(&example, "example").unwrap();
    let o1 = avoid::evaluate(&m1, &ds, &obs);
    assert!(
        o1.modulated_points > 0 && o1.modulated_max_eig.is_finite(),
        "{o1:?}"
    );
    assert_eq!((o1.modulated_non_finite, o1.nominal_non_finite), (0, 0));
}

/// A valid blob whose arithmetic overflows (the core's example model with
/// its weights times 1e30: NaN and ±∞ at most points) must not read as
/// contractive or convergent: every maximum and share `eval` reports of it
/// is NaN or a failure, never the maximum of its finite points alone.
#[test]
fn a_model_whose_arithmetic_overflows_is_measured_as_nan_not_as_contractive() {
    let (m, ds, example) = overflowing_example();
    let x: Vec<f32> = ds.demos[0].x[0].iter().map(|&v| v as f32).collect();
    assert!(
        m.velocity(&x).iter().any(|v| !v.is_finite()),
        "the model overflows at the first demo's start"
    );
    let r = eval::evaluate(&m, &ds);
    let fails = |what: &str, v: f64, bound: f64| {
        assert!(
            v.is_nan() || v > bound,
            "{what} = {v} reads as within {bound}"
        );
    };
    fails("contraction max eig (box)", r.contraction_box.max_eig, 0.0);
    fails(
        "contraction max eig (demos)",
        r.contraction_demos.max_eig,
        0.0,
    );
    fails("f32 parity", r.f32_parity.err_max, 1e-3);
    fails("dV/dt / V", r.v_rate_max.unwrap(), r.v_rate_bound);
    fails("V step increase", r.v_max_increase.unwrap(), 0.0);
    fails("Fréchet distance", r.frechet_mean, 1e3);
    fails("distance after 3 durations", r.dist_after_3t_max, 1.0);
    assert_eq!(r.reach_frac, 0.0);
    assert!(
        r.contraction_box.frac_nonneg > 0.5,
        "{:?}",
        r.contraction_box.frac_nonneg
    );
    // The share names its non-finite points: they are among those counted.
    let c = &r.contraction_box;
    assert!(
        c.non_finite > 0 && c.non_finite as f64 <= c.frac_nonneg * c.points as f64 + 0.5,
        "{c:?}"
    );
    // The same weights at a finite scale measure as they always did.
    let m1 = deployed::load_bytes(&example, "example").unwrap();
    let r1 = eval::evaluate(&m1, &ds);
    let rate = r1.v_rate_max.unwrap();
    assert!(
        rate <= 0.99 * r1.v_rate_bound,
        "dV/dt / V = {rate}, bound {}",
        r1.v_rate_bound
    );
    assert!(
        r1.contraction_box.max_eig.is_finite() && r1.f32_parity.err_max.is_finite(),
        "{r1:?}"
    );
    assert_eq!(
        (
            r1.contraction_box.non_finite,
            r1.contraction_demos.non_finite
        ),
        (0, 0)
    );
}
