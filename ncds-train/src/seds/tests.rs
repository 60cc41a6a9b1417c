//! SEDS: gradient against finite differences, the deployed model against
//! the trainer's, the stability margin, and fits with a known answer.

use super::*;
use crate::data::Demo;
use ncds_embedded::JacobianForm;
use ndarray::Array2;
use rand::{Rng, SeedableRng};

fn form(eps: f32) -> JacobianForm {
    JacobianForm {
        eps,
        skew: true,
        unconstrained: false,
    }
}

fn random(n: usize, spread: f64, seed: u64) -> Vec<f64> {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| spread * r.gen_range(-1.0..1.0)).collect()
}

#[test]
fn gradient_matches_finite_differences() {
    for (d, k) in [(2, 3), (3, 2)] {
        let mix = Mixture {
            dim: d,
            components: k,
            form: form(0.3),
        };
        let mut p = random(mix.param_count(), 0.8, 1);
        // Precision factors away from 0 so the mixture is well conditioned.
        for c in 0..k {
            let comp = mix.component_mut(&mut p, c);
            for i in 0..d {
                comp[1 + d + mixture::tri(i, i)] += 2.0;
            }
        }
        let n = 40;
        let ys = Array2::from_shape_vec((n, d), random(n * d, 1.0, 2)).unwrap();
        let vs = Array2::from_shape_vec((n, d), random(n * d, 1.0, 3)).unwrap();
        let mut g = vec![0.0; p.len()];
        mix.loss_and_grad(&p, ys.view(), vs.view(), &mut g);
        let h = 1e-6;
        for i in 0..p.len() {
            let mut q = p.clone();
            q[i] += h;
            let mut scratch = vec![0.0; p.len()];
            let up = mix.loss_and_grad(&q, ys.view(), vs.view(), &mut scratch);
            q[i] -= 2.0 * h;
            let down = mix.loss_and_grad(&q, ys.view(), vs.view(), &mut scratch);
            let fd = (up - down) / (2.0 * h);
            assert!(
                (fd - g[i]).abs() <= 1e-6 * (1.0 + fd.abs()),
                "D {d} K {k} parameter {i}: analytic {} vs finite difference {fd}",
                g[i]
            );
        }
    }
}

#[test]
fn stable_raw_keeps_a_stable_matrix_and_its_skew_part() {
    // A stable A (symmetric part ≼ −(ε + floor)) comes back exactly.
    let a = nalgebra::DMatrix::from_row_slice(2, 2, &[-2.0, 1.5, -0.5, -3.0]);
    let raw = stable_raw(&a, 0.1f32 as f64);
    let mix = Mixture {
        dim: 2,
        components: 1,
        form: form(0.1),
    };
    let mut p = vec![0.0; mix.param_count()];
    let n = p.len();
    p[n - raw.len()..].copy_from_slice(&raw);
    let got = &mix.matrices(&p)[0];
    for r in 0..2 {
        for c in 0..2 {
            assert!((got[r * 2 + c] - a[(r, c)]).abs() < 1e-12, "{got:?} vs {a}");
        }
    }
    // An unstable one is moved into the stable set, skew part kept.
    let a = nalgebra::DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 0.0, -1.0]);
    let raw = stable_raw(&a, 0.1f32 as f64);
    p[n - raw.len()..].copy_from_slice(&raw);
    let got = &mix.matrices(&p)[0];
    assert!((got[1] - got[2] - (a[(0, 1)] - a[(1, 0)])).abs() < 1e-12);
    let sym = nalgebra::DMatrix::from_row_slice(2, 2, got);
    let sym = 0.5 * (&sym + sym.transpose());
    assert!(sym.symmetric_eigenvalues().max() <= -0.1 - 1e-3);
}

/// Demos of the linear system `ẏ = A y` from three starts (physical units:
/// mm around a target at (10, −5)).
fn linear_demos(a: [[f64; 2]; 2]) -> Dataset {
    let target = [10.0, -5.0];
    let demos = [[40.0, 30.0], [-30.0, 20.0], [25.0, -35.0]]
        .iter()
        .map(|s| {
            let mut y = [s[0] - target[0], s[1] - target[1]];
            let (mut t, mut x) = (vec![], vec![]);
            let dt = 0.01;
            for i in 0..600 {
                t.push(i as f64 * dt);
                x.push(vec![y[0] + target[0], y[1] + target[1]]);
                // Exact enough: small steps of the midpoint rule.
                let f = |y: [f64; 2]| {
                    [
                        a[0][0] * y[0] + a[0][1] * y[1],
                        a[1][0] * y[0] + a[1][1] * y[1],
                    ]
                };
                let k1 = f(y);
                let mid = [y[0] + 0.5 * dt * k1[0], y[1] + 0.5 * dt * k1[1]];
                let k2 = f(mid);
                y = [y[0] + dt * k2[0], y[1] + dt * k2[1]];
            }
            // The last sample is the target, as in LASA.
            x.push(target.to_vec());
            t.push(600.0 * dt);
            Demo { t, x }
        })
        .collect();
    Dataset {
        source: "linear".into(),
        unit: "mm".into(),
        demos,
        pose: None,
    }
}

#[test]
fn fits_a_stable_linear_system() {
    // A slow spiral (explicit Euler at the 40 ms training step follows it
    // to 0.1 %): every component can be the same stable linear system, so
    // the fit must reach it.
    let ds = crate::data::preprocess(&linear_demos([[-1.0, 0.5], [-0.5, -1.0]]), 4);
    let cfg = SedsConfig {
        components: 3,
        iterations: 600,
        ..SedsConfig::default()
    };
    let t = train(&ds, &cfg);
    let fit = t.header.meta.fit.expect("fit check");
    assert!(t.header.meta.loss < 1e-3, "loss {}", t.header.meta.loss);
    assert!(fit.dtwd_mean < 0.5, "rollout DTWD {} mm", fit.dtwd_mean);
}

#[test]
fn deployed_model_is_the_trained_one() {
    let ds = crate::data::preprocess(&linear_demos([[-0.5, 1.0], [-1.5, -0.8]]), 4);
    let cfg = SedsConfig {
        iterations: 50,
        ..SedsConfig::default()
    };
    let t = train(&ds, &cfg);
    let blob = t.to_blob();
    let m = crate::deployed::load_bytes(&blob, "seds").unwrap();
    assert_eq!(m.header().kind, ModelKind::Seds);
    let mix = t.mixture();
    // The f32 weights in f64 arithmetic: the deployed f64 path.
    let p32: Vec<f64> = t.params.iter().map(|&v| v as f32 as f64).collect();
    let a = mix.matrices(&p32);
    let scale = t.header.scale as f64;
    let shift: Vec<f64> = t.header.shift.iter().map(|&v| v as f64).collect();
    let mut worst: f64 = 0.0;
    let mut largest: f64 = 0.0;
    for x in random(400, 40.0, 9).chunks(2) {
        let x = [x[0] + 10.0, x[1] - 5.0];
        let y = crate::train::model_coords(&x, scale, &shift);
        let want: Vec<f64> = mix
            .velocity(&p32, &a, &y)
            .iter()
            .map(|v| v * scale)
            .collect();
        let got = m.velocity(&[x[0] as f32, x[1] as f32]);
        let got64 = m.velocity_f64(&x);
        for i in 0..2 {
            // The core's f64 path rounds its normalization constants to f32.
            assert!(
                (got64[i] - want[i]).abs() <= 1e-6 * (1.0 + want[i].abs()),
                "{got64:?} vs {want:?}"
            );
            worst = worst.max((got[i] as f64 - want[i]).abs());
            largest = largest.max(want[i].abs());
        }
    }
    assert!(worst <= 1e-4 * largest, "f32 vs f64: {worst} of {largest}");
}

#[test]
fn deployed_model_keeps_the_rate_bound() {
    // V = ‖y‖² falls at rate ≥ 2ε for any fitted mixture: measured exactly
    // on the deployed model with eval's own check.
    let ds = crate::data::preprocess(&linear_demos([[0.5, 2.0], [-2.0, -0.3]]), 4);
    let t = train(
        &ds,
        &SedsConfig {
            iterations: 200,
            ..SedsConfig::default()
        },
    );
    let m = crate::deployed::load_bytes(&t.to_blob(), "seds").unwrap();
    let (lo, hi) = ds.margin_box(0.5);
    let grid = crate::eval::sample_box(&lo, &hi, 30, 1);
    let rate = crate::eval::lyapunov_rate_max(&m, &grid);
    assert!(
        rate <= -2.0 * t.header.eps as f64 * (1.0 - 1e-3),
        "V̇/V = {rate} above −2ε"
    );
}
