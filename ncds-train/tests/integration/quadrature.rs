//! The quadrature study measures what it claims: zero error where the
//! integrand is constant, and an error that falls with Q on a network field.

use crate::common;

use ncds_embedded::blob::{FieldKind, ModelKind};
use ncds_train::data::{Dataset, Demo};
use ncds_train::quadrature::study;

fn dataset() -> Dataset {
    let demos = (0..3)
        .map(|k| {
            let t: Vec<f64> = (0..200).map(|i| i as f64 * 0.02).collect();
            let x = t
                .iter()
                .map(|&s| {
                    let a = 1.0 - s / 3.98;
                    vec![
                        10.0 + a * (240.0 + 40.0 * k as f64),
                        -20.0 + a * 160.0 * (s * 2.0).sin(),
                    ]
                })
                .collect();
            Demo { t, x }
        })
        .collect();
    Dataset {
        source: "synthetic".into(),
        unit: "mm".into(),
        demos,
        pose: None,
    }
}

#[test]
fn constant_integrand_is_exact_for_every_q() {
    let mut spec = common::spec(ModelKind::Anchored, 2);
    spec.field = FieldKind::Linear;
    let bytes = common::random_model(&spec, 4).to_blob();
    for r in study(&bytes, &dataset()).unwrap() {
        assert!(r.err_rel < 1e-6, "Q {}: relative error {}", r.q, r.err_rel);
    }
}

#[test]
fn network_field_error_falls_with_q() {
    let mut spec = common::spec(ModelKind::Ncds, 2);
    spec.hidden = 24;
    let bytes = common::random_model(&spec, 9).to_blob();
    let rows = study(&bytes, &dataset()).unwrap();
    let at = |q: u8| rows.iter().find(|r| r.q == q).unwrap().err_rel;
    assert!(at(4) > 1e-4, "Q = 4 should be visibly inexact: {}", at(4));
    assert!(at(16) < at(4) / 10.0, "Q 4 -> 16: {} -> {}", at(4), at(16));
    assert!(at(32) < 1e-5, "Q = 32 f32 vs f64 at Q = 32: {}", at(32));
}
