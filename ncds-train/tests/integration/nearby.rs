//! The nearby-rollouts measure sees contraction where it is proven and
//! reports its absence otherwise.

use crate::common;

use ncds_embedded::blob::{FieldKind, ModelKind};
use ncds_train::data::{Dataset, Demo};
use ncds_train::deployed::load_bytes;
use ncds_train::eval::nearby_rollouts;

fn dataset() -> Dataset {
    let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.02).collect();
    let x = t
        .iter()
        .map(|&s| {
            vec![
                10.0 + 80.0 * (1.0 - s / 1.98),
                -20.0 + 30.0 * (1.0 - s / 1.98),
            ]
        })
        .collect();
    Dataset {
        source: "synthetic".into(),
        unit: "mm".into(),
        demos: vec![Demo { t, x }],
        pose: None,
    }
}

#[test]
fn a_contracting_linear_field_shrinks_every_pair_monotonically() {
    let mut spec = common::spec(ModelKind::Anchored, 2);
    spec.field = FieldKind::Linear;
    let m = load_bytes(&common::random_model(&spec, 2).to_blob(), "linear").unwrap();
    let (marks, monotone) = nearby_rollouts(&m, &dataset(), 1.0);
    assert!(monotone, "{marks:?}");
    assert!(
        (marks[0].1 - 1.0).abs() < 1e-9 && marks[4].1 < 0.5,
        "{marks:?}"
    );
}

#[test]
fn an_unconstrained_field_is_not_reported_as_contracting() {
    let mut spec = common::spec(ModelKind::Ncds, 2);
    spec.unconstrained = true;
    spec.hidden = 24;
    // Several seeds: at least one random unconstrained field must expand somewhere.
    let seen = (0..6).any(|seed| {
        let m = load_bytes(&common::random_model(&spec, seed).to_blob(), "free").unwrap();
        !nearby_rollouts(&m, &dataset(), 1.0).1
    });
    assert!(seen);
}

/// `eval`'s pairs start 1 mm apart on millimetre data and 1 % of the
/// data's scale apart otherwise (0.8 here: the largest coordinate
/// distance from the target is 80), and `evaluate` reports the separation.
#[test]
fn the_pairs_start_1_mm_apart_or_one_percent_of_the_scale() {
    use ncds_train::eval::{evaluate, nearby_delta};
    let mm = dataset();
    assert_eq!(nearby_delta(&mm), 1.0);
    let rad = Dataset {
        unit: String::new(),
        ..dataset()
    };
    assert!((nearby_delta(&rad) - 0.8).abs() < 1e-12);
    let m = load_bytes(
        &common::random_model(&common::spec(ModelKind::Metric, 2), 1).to_blob(),
        "m",
    )
    .unwrap();
    let r = evaluate(&m, &rad);
    assert!((r.nearby_delta - 0.8).abs() < 1e-12);
    assert!(
        (r.nearby_mean_dist[0].1 - 0.8).abs() < 1e-9,
        "{:?}",
        r.nearby_mean_dist
    );
}
