//! The whole model's gradient against central finite differences, per kind.

use crate::net::Net;
use crate::spec::ModelSpec;
use ncds_embedded::blob::{Coupling, FieldKind, ModelKind};
use ncds_embedded::Activation;
use ndarray::Array2;
use rand::{Rng, SeedableRng};

fn spec(kind: ModelKind, dim: usize) -> ModelSpec {
    ModelSpec {
        kind,
        dim,
        hidden: 6,
        activation: Activation::Tanh,
        field: FieldKind::Network,
        eps: 0.2,
        skew: false,
        unconstrained: false,
        quadrature: 3,
        flow_layers: 3,
        flow_hidden: 5,
        max_log_scale: 1.5,
        coupling: Coupling::Affine,
        latent: None,
    }
}

/// `spec` with spline couplings of `bins` bins on `[−bound, bound]`.
fn with_splines(spec: ModelSpec, bins: u8, bound: f32) -> ModelSpec {
    ModelSpec {
        coupling: Coupling::Spline { bins, bound },
        ..spec
    }
}

/// The default kind with the latent option: field on `d` of `dim` coordinates.
fn latent(dim: usize, d: usize) -> ModelSpec {
    ModelSpec {
        latent: Some(ncds_embedded::blob::LatentSpec {
            dim: d as u16,
            decay: 1.7,
        }),
        ..spec(ModelKind::Metric, dim)
    }
}

/// Asserts that `grad` is the gradient of `loss` at `p` (central
/// differences, step 1e-6, relative error < 1e-5); returns the worst error.
fn assert_matches_central_differences(
    p: &[f64],
    grad: &[f64],
    loss: impl Fn(&[f64]) -> f64,
    label: &str,
) -> f64 {
    let h = 1e-6;
    let mut worst = 0.0f64;
    for k in 0..p.len() {
        let (mut pp, mut pm) = (p.to_vec(), p.to_vec());
        pp[k] += h;
        pm[k] -= h;
        let fd = (loss(&pp) - loss(&pm)) / (2.0 * h);
        let err = (fd - grad[k]).abs() / (1e-3 + fd.abs().max(grad[k].abs()));
        worst = worst.max(err);
        assert!(
            err < 1e-5,
            "{label} param {k}/{}: fd {fd} vs analytic {}",
            p.len(),
            grad[k]
        );
    }
    worst
}

fn check(spec: ModelSpec) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let net = Net::new(spec.header());
    let mut p = net.init(&mut rng);
    // Perturb everything (the identity-initialised flow would hide terms).
    for x in p.iter_mut() {
        *x += rng.gen_range(-0.3..0.3);
    }
    let d = spec.dim;
    let x = Array2::from_shape_fn((5, d), |_| rng.gen_range(-1.0..1.0));
    let v = Array2::from_shape_fn((5, d), |_| rng.gen_range(-1.0..1.0));
    let mut grad = vec![0.0; p.len()];
    let l0 = net.loss_and_grad(&p, x.view(), v.view(), 1.0, &mut grad);
    let loss = |p: &[f64]| {
        let u = net.velocity(p, x.view());
        (u - &v).mapv(|e| e * e).sum() / 5.0
    };
    assert!((loss(&p) - l0).abs() < 1e-12 * (1.0 + l0));
    let label = format!("{:?} skew {}", spec.kind, spec.skew);
    let worst = assert_matches_central_differences(&p, &grad, loss, &label);
    eprintln!("{:?} D={} worst relative error {worst:.2e}", spec.kind, d);
}

#[test]
fn ncds_gradient_matches_finite_differences() {
    check(spec(ModelKind::Ncds, 2));
    check(ModelSpec {
        activation: Activation::Softplus,
        ..spec(ModelKind::Ncds, 3)
    });
}

#[test]
fn anchored_gradient_matches_finite_differences() {
    check(spec(ModelKind::Anchored, 2));
    check(ModelSpec {
        skew: true,
        activation: Activation::Sigmoid,
        ..spec(ModelKind::Anchored, 3)
    });
    check(ModelSpec {
        unconstrained: true,
        ..spec(ModelKind::Anchored, 2)
    });
}

#[test]
fn metric_gradient_matches_finite_differences() {
    check(spec(ModelKind::Metric, 2));
    check(ModelSpec {
        skew: true,
        ..spec(ModelKind::Metric, 4)
    });
    check(ModelSpec {
        field: FieldKind::Linear,
        ..spec(ModelKind::Metric, 3)
    });
}

/// The rollout-window loss (three Euler steps, back-propagated through all
/// of them) against central finite differences, per kind.
fn check_window(spec: ModelSpec) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let net = Net::new(spec.header());
    let mut p = net.init(&mut rng);
    for x in p.iter_mut() {
        *x += rng.gen_range(-0.3..0.3);
    }
    let (d, n, steps) = (spec.dim, 4, 3);
    let x0 = Array2::from_shape_fn((n, d), |_| rng.gen_range(-1.0..1.0));
    let targets: Vec<Array2<f64>> = (0..steps)
        .map(|_| Array2::from_shape_fn((n, d), |_| rng.gen_range(-1.0..1.0)))
        .collect();
    let h = Array2::from_shape_fn((n, steps), |_| rng.gen_range(0.05..0.3));
    let loss = |p: &[f64]| {
        net.window_loss_and_grad(
            p,
            x0.view(),
            &targets,
            h.view(),
            1.0,
            &mut vec![0.0; p.len()],
        )
    };
    let mut grad = vec![0.0; p.len()];
    net.window_loss_and_grad(&p, x0.view(), &targets, h.view(), 1.0, &mut grad);
    assert_matches_central_differences(&p, &grad, loss, &format!("{:?} window", spec.kind));
    // One step of the window loss is the one-step loss against the
    // forward-difference velocity.
    let v = (&targets[0] - &x0) / &h.column(0).insert_axis(ndarray::Axis(1));
    let one = net.window_loss_and_grad(
        &p,
        x0.view(),
        &targets[..1],
        h.slice(ndarray::s![.., ..1]),
        1.0,
        &mut vec![0.0; p.len()],
    );
    let pair = net.loss_and_grad(&p, x0.view(), v.view(), 1.0, &mut vec![0.0; p.len()]);
    assert!((one - pair).abs() < 1e-10 * (1.0 + pair), "{one} vs {pair}");
}

#[test]
fn window_loss_gradient_matches_finite_differences() {
    check_window(spec(ModelKind::Metric, 2));
    check_window(spec(ModelKind::Ncds, 2));
    check_window(ModelSpec {
        skew: true,
        ..spec(ModelKind::Anchored, 3)
    });
}

#[test]
fn latent_gradient_matches_finite_differences() {
    check(latent(3, 1));
    check(latent(5, 2));
    check(ModelSpec {
        skew: true,
        ..latent(4, 3)
    });
    check(ModelSpec {
        field: FieldKind::Linear,
        ..latent(4, 2)
    });
    check_window(latent(4, 2));
}

/// Spline couplings: through the splines' knots and, with a bound inside
/// the rows' range, their identity tails.
#[test]
fn spline_coupling_gradient_matches_finite_differences() {
    check(with_splines(spec(ModelKind::Metric, 2), 4, 1.5));
    check(with_splines(spec(ModelKind::Metric, 3), 3, 0.6));
    check(with_splines(
        ModelSpec {
            skew: true,
            ..spec(ModelKind::Metric, 4)
        },
        5,
        2.0,
    ));
    check(with_splines(latent(5, 2), 4, 1.5));
    check_window(with_splines(spec(ModelKind::Metric, 2), 4, 1.5));
}

/// The manifold term `(1/N) Σ ‖n(x) − n*‖²` and its gradient (through
/// `ψ(x)` and `ψ(x*)`) against central finite differences; it vanishes for
/// models without the latent option.
#[test]
fn manifold_term_gradient_matches_finite_differences() {
    for (dim, d) in [(3, 1), (5, 2), (8, 6)] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let net = Net::new(latent(dim, d).header());
        let mut p = net.init(&mut rng);
        for x in p.iter_mut() {
            *x += rng.gen_range(-0.3..0.3);
        }
        let x = Array2::from_shape_fn((6, dim), |_| rng.gen_range(-1.0..1.0));
        let mut grad = vec![0.0; p.len()];
        let l0 = net.manifold_loss_and_grad(&p, x.view(), 1.0, &mut grad);
        assert!(
            l0 > 1e-3,
            "D {dim} d {d}: a perturbed flow leaves the rows off the manifold"
        );
        let loss =
            |p: &[f64]| net.manifold_loss_and_grad(p, x.view(), 0.0, &mut vec![0.0; p.len()]);
        assert_matches_central_differences(&p, &grad, loss, &format!("manifold D {dim} d {d}"));
        // By hand: the mean over rows of the squared last D − d coordinates of ψ(x) − ψ(0).
        let flow = net.flow.as_ref().unwrap();
        let (y, _) = flow.forward(&p, x.view());
        let (y0, _) = flow.forward(&p, Array2::zeros((1, dim)).view());
        let by_hand: f64 = (0..6)
            .map(|r| {
                (d..dim)
                    .map(|k| (y[[r, k]] - y0[[0, k]]).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
            / 6.0;
        assert!((l0 - by_hand).abs() < 1e-12, "{l0} vs {by_hand}");
    }
    let plain = Net::new(spec(ModelKind::Metric, 3).header());
    let p = plain.init(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
    let x = Array2::from_elem((2, 3), 0.5);
    assert_eq!(
        plain.manifold_loss_and_grad(&p, x.view(), 1.0, &mut vec![0.0; p.len()]),
        0.0
    );
}

/// The data-space manifold term `(1/N) Σ ‖J_ψ(x)⁻¹ (0, n(x) − n*)‖²` and
/// its gradient (through `ψ(x)`, `J_ψ(x)⁻¹` and `ψ(x*)`) against central
/// finite differences, affine and spline couplings; by hand, the step `u`
/// it measures solves `J_ψ(x) u = (0, n − n*)` (central differences of `ψ`);
/// it vanishes for models without the latent option.
#[test]
fn data_space_manifold_term_gradient_matches_finite_differences() {
    for (s, dim, d) in [
        (latent(3, 1), 3, 1),
        (latent(5, 2), 5, 2),
        (with_splines(latent(4, 2), 4, 1.5), 4, 2),
    ] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let net = Net::new(s.header());
        let mut p = net.init(&mut rng);
        for x in p.iter_mut() {
            *x += rng.gen_range(-0.3..0.3);
        }
        let x = Array2::from_shape_fn((5, dim), |_| rng.gen_range(-1.0..1.0));
        let mut grad = vec![0.0; p.len()];
        let l0 = net.manifold_data_loss_and_grad(&p, x.view(), 1.0, &mut grad);
        assert!(l0 > 1e-3, "D {dim} d {d}: the rows are off the manifold");
        let loss =
            |p: &[f64]| net.manifold_data_loss_and_grad(p, x.view(), 0.0, &mut vec![0.0; p.len()]);
        assert_matches_central_differences(
            &p,
            &grad,
            loss,
            &format!("data manifold D {dim} d {d}"),
        );
        // By hand: per row, solve J_ψ u = (0, n − n*) with J_ψ by central
        // differences of ψ, and average ‖u‖².
        let flow = net.flow.as_ref().unwrap();
        let psi = |x: &[f64]| {
            let a = Array2::from_shape_vec((1, dim), x.to_vec()).unwrap();
            flow.forward(&p, a.view()).0.row(0).to_vec()
        };
        let y0 = psi(&vec![0.0; dim]);
        let mut by_hand = 0.0;
        for r in 0..5 {
            let xr = x.row(r).to_vec();
            let y = psi(&xr);
            let mut jac = nalgebra::DMatrix::<f64>::zeros(dim, dim);
            for c in 0..dim {
                let h = 1e-6;
                let (mut a, mut b) = (xr.clone(), xr.clone());
                a[c] += h;
                b[c] -= h;
                let (ya, yb) = (psi(&a), psi(&b));
                for k in 0..dim {
                    jac[(k, c)] = (ya[k] - yb[k]) / (2.0 * h);
                }
            }
            let g = nalgebra::DVector::from_fn(dim, |k, _| if k < d { 0.0 } else { y[k] - y0[k] });
            by_hand += jac.lu().solve(&g).unwrap().norm_squared();
        }
        by_hand /= 5.0;
        assert!(
            (l0 - by_hand).abs() < 1e-6 * by_hand,
            "D {dim} d {d}: {l0} vs {by_hand}"
        );
    }
    let plain = Net::new(spec(ModelKind::Metric, 3).header());
    let p = plain.init(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
    let x = Array2::from_elem((2, 3), 0.5);
    assert_eq!(
        plain.manifold_data_loss_and_grad(&p, x.view(), 1.0, &mut vec![0.0; p.len()]),
        0.0
    );
}
