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
