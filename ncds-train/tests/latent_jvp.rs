//! The exact directional derivative of the latent map (used for V̇) agrees
//! with central finite differences, and V̇ = 2(ψ−ψ*)ᵀJ_ψ f obeys the
//! theorem's V̇ ≤ −2εV on random metric models.

mod common;

use ncds_embedded::blob::ModelKind;
use ncds_train::deployed::load_bytes;
use ncds_train::eval::lyapunov_rate_max;

#[test]
fn latent_jvp_matches_finite_differences() {
    for dim in [2usize, 3] {
        let spec = common::spec(ModelKind::Metric, dim);
        let m = load_bytes(&common::random_model(&spec, 5).to_blob(), "metric").unwrap();
        for x in common::points(dim, 20, 8) {
            let xf: Vec<f32> = x.iter().map(|&c| c as f32).collect();
            let v: Vec<f32> = (0..dim)
                .map(|k| if k == 0 { 30.0 } else { -12.0 })
                .collect();
            let (y, jv) = m.latent_jvp(&xf, &v);
            assert_eq!(y, m.latent(&xf));
            let h = 1e-2f32;
            let step = |s: f32| -> Vec<f32> {
                let p: Vec<f32> = xf.iter().zip(&v).map(|(a, b)| a + s * h * b).collect();
                m.latent(&p)
            };
            let (yp, ym) = (step(1.0), step(-1.0));
            for k in 0..dim {
                let fd = (yp[k] - ym[k]) / (2.0 * h);
                let tol = 2e-3 * (1.0 + jv[k].abs());
                assert!(
                    (fd - jv[k]).abs() <= tol,
                    "dim {dim} x {x:?} k {k}: jvp {} fd {fd}",
                    jv[k]
                );
            }
        }
    }
}

#[test]
fn exact_lyapunov_rate_obeys_the_theorem() {
    for seed in 0..4 {
        let spec = common::spec(ModelKind::Metric, 2);
        let m = load_bytes(&common::random_model(&spec, seed).to_blob(), "metric").unwrap();
        let rate = lyapunov_rate_max(&m, &common::points(2, 200, seed + 50));
        let bound = -2.0 * spec.eps as f64;
        assert!(rate <= 0.99 * bound, "seed {seed}: {rate} vs {bound}");
    }
}
