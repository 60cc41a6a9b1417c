//! Every latent model with `k ≥ ε` is a direct default-kind model of the
//! same flow (docs/method.md, "Latent: theorem…", *Relation to the direct
//! kind*): [`as_direct`] builds it from random latent ones, the LASA-8D
//! default structure among them, and the two fields must agree.

use crate::common;

use ncds_train::deployed::load_bytes;
use ncds_train::latent_direct::{as_direct, trained_from_blob};
use ndarray::Array2;

#[test]
fn every_latent_model_is_a_direct_model_of_the_same_flow() {
    // (D, d, k, skew, spline couplings, direct width, seed); the first row
    // is LASA-8D's default structure (H = 64, Q = 8, 8 affine couplings ×
    // 32, ε = 1, k = 2), the second has the 7-DoF latent default's splines.
    let cases = [
        (8usize, 2usize, 2.0f32, false, false, 64usize, 0u64),
        (7, 2, 2.0, true, true, 24, 1),
        (5, 3, 0.9, true, false, 12, 2),
        (6, 1, 4.0, false, false, 16, 3),
    ];
    for (dim, d, decay, skew, splines, hidden, seed) in cases {
        let mut spec = common::latent_spec(dim, d, decay);
        if splines {
            spec = common::with_splines(spec, 8, 3.0);
        }
        spec.skew = skew;
        if dim == 8 {
            spec.hidden = 64;
            spec.eps = 1.0;
            spec.flow_layers = 8;
            spec.flow_hidden = 32;
        }
        let latent = common::random_model(&spec, seed);
        let direct = as_direct(&latent, hidden).expect("k ≥ ε and a wide enough network");
        // What a blob holds is what the trainer held, rounded to f32.
        let latent_blob = latent.to_blob();
        let back = trained_from_blob(&latent_blob, "latent").unwrap();
        assert_eq!(back.params.len(), latent.params.len());
        assert!(back.params.iter().zip(&latent.params).all(|(a, b)| a == b));
        assert!(direct.net.header.latent.is_none());
        assert_eq!(
            direct.net.field.net.outputs,
            spec.header().form().outputs(dim)
        );

        // f64, the trainer's own forward pass, model coordinates.
        let pts = common::points(dim, 64, seed + 10);
        let y = Array2::from_shape_fn((pts.len(), dim), |(r, k)| pts[r][k] / 40.0);
        let fl = latent.net.velocity(&latent.params, y.view());
        let fd = direct.net.velocity(&direct.params, y.view());
        let top = fl.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = (&fl - &fd).iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(top > 1e-2, "D {dim}: a vacuous field ({top})");
        assert!(err <= 1e-12 * top, "D {dim} d {d}: f64 {err} of {top}");

        // f32, the deployed blobs.
        let ml = load_bytes(&latent_blob, "latent").unwrap();
        let md = load_bytes(&direct.to_blob(), "direct").unwrap();
        assert!(md.header().latent.is_none());
        for x in &pts {
            let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let (vl, vd) = (ml.velocity(&xf), md.velocity(&xf));
            let top = vl.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for (a, b) in vl.iter().zip(&vd) {
                assert!(
                    (a - b).abs() <= 1e-5 * top.max(1.0),
                    "D {dim} d {d} at {x:?}: {vl:?} against {vd:?}"
                );
            }
        }
    }
}

#[test]
fn below_eps_or_narrower_there_is_no_such_direct_model() {
    let spec = common::latent_spec(4, 2, 0.2);
    let latent = common::random_model(&spec, 0);
    assert!(spec.eps > 0.2);
    let e = as_direct(&latent, 64).unwrap_err().to_string();
    assert!(e.contains("below ε"), "{e}");
    let spec = common::latent_spec(4, 2, 2.0);
    let latent = common::random_model(&spec, 0);
    let e = as_direct(&latent, spec.hidden - 1).unwrap_err().to_string();
    assert!(e.contains("cannot hold"), "{e}");
    let direct = as_direct(&latent, spec.hidden).unwrap();
    let e = as_direct(&direct, spec.hidden).unwrap_err().to_string();
    assert!(e.contains("not a latent model"), "{e}");
    let e = trained_from_blob(b"NCDS", "m.ncds").unwrap_err();
    assert!(format!("{e:#}").contains("m.ncds"), "{e:#}");
}
