//! The exact directional derivative of the latent map (used for V̇) agrees
//! with central finite differences, and V̇ = 2(ψ−ψ*)ᵀJ_ψ f obeys the
//! theorem's V̇ ≤ −2εV on random metric models.

use crate::common;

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

/// The latent option: `V = ‖z − z*‖² + ‖n − n*‖² = ‖ψ(x) − ψ(x*)‖²` falls at
/// `V̇ ≤ −2 min(ε, k) V` (docs/method.md), with the decay k below ε (the
/// bound is k's) and above it (ε's), measured exactly as for the default kind.
#[test]
fn latent_models_obey_the_min_eps_k_rate() {
    for (dim, d, decay, seed) in [
        (3, 1, 0.2f32, 0),
        (7, 2, 2.0, 1),
        (8, 5, 0.3, 2),
        (5, 2, 6.0, 3),
    ] {
        let spec = common::latent_spec(dim, d, decay);
        let t = common::random_model(&spec, seed);
        let m = load_bytes(&t.to_blob(), "latent").unwrap();
        let rate = lyapunov_rate_max(&m, &common::points(dim, 200, seed + 50));
        let bound = ncds_train::eval::rate_bound(m.header());
        assert_eq!(bound, -2.0 * spec.eps.min(decay) as f64);
        assert!(
            rate <= 0.99 * bound,
            "D {dim} d {d} k {decay}: {rate} vs {bound}"
        );
        // Not vacuous: the rate is attained within a factor, so a wrong k
        // (or the field acting on n) would show.
        assert!(
            rate >= 20.0 * bound,
            "D {dim} d {d} k {decay}: {rate} vs {bound}"
        );
    }
}
