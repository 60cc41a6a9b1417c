//! The deployed f32 `no_std` path against the trainer's f64 path on the same
//! weights, and the deployed Jacobian against finite differences.

use crate::common;
use common::*;
use ncds_embedded::blob::{FieldKind, ModelKind};
use ncds_embedded::Activation;
use ncds_train::deployed;
use ndarray::Array2;

fn trainer_velocity(t: &ncds_train::train::Trained, x: &[f64]) -> Vec<f64> {
    let h = &t.net.header;
    let s = h.scale as f64;
    let z: Vec<f64> = x
        .iter()
        .zip(h.shift.iter())
        .map(|(a, b)| (a - *b as f64) / s)
        .collect();
    let zm = Array2::from_shape_vec((1, z.len()), z).unwrap();
    t.net
        .velocity(&t.params, zm.view())
        .row(0)
        .iter()
        .map(|v| v * s)
        .collect()
}

fn all_specs() -> Vec<ncds_train::spec::ModelSpec> {
    let mut v = Vec::new();
    for d in [2, 3, 4, 5, 7, 8] {
        for kind in [ModelKind::Ncds, ModelKind::Anchored, ModelKind::Metric] {
            v.push(spec(kind, d));
        }
    }
    v.push(ncds_train::spec::ModelSpec {
        skew: true,
        ..spec(ModelKind::Metric, 2)
    });
    v.push(ncds_train::spec::ModelSpec {
        activation: Activation::Softplus,
        ..spec(ModelKind::Anchored, 2)
    });
    v.push(ncds_train::spec::ModelSpec {
        activation: Activation::Sigmoid,
        unconstrained: true,
        ..spec(ModelKind::Ncds, 2)
    });
    v.push(ncds_train::spec::ModelSpec {
        field: FieldKind::Linear,
        ..spec(ModelKind::Metric, 2)
    });
    // The latent option: the field on d of D coordinates.
    for (dim, d) in [(2, 1), (3, 1), (4, 2), (7, 2), (8, 2), (8, 5)] {
        v.push(latent_spec(dim, d, 2.0));
    }
    v.push(ncds_train::spec::ModelSpec {
        skew: true,
        ..latent_spec(5, 3, 0.7)
    });
    v.push(ncds_train::spec::ModelSpec {
        field: FieldKind::Linear,
        ..latent_spec(4, 2, 3.0)
    });
    // Spline couplings: bounds inside the sampled range put points in the
    // identity tails too.
    v.push(with_splines(spec(ModelKind::Metric, 2), 8, 1.0));
    v.push(with_splines(spec(ModelKind::Metric, 3), 5, 0.5));
    v.push(with_splines(spec(ModelKind::Metric, 7), 8, 3.0));
    v.push(with_splines(
        ncds_train::spec::ModelSpec {
            skew: true,
            ..spec(ModelKind::Metric, 4)
        },
        16,
        2.0,
    ));
    v.push(with_splines(latent_spec(7, 2, 2.0), 8, 1.0));
    v
}

#[test]
fn f32_path_matches_f64_trainer_within_1e_4_of_max_norm() {
    for s in all_specs() {
        let t = random_model(&s, 5);
        let m = deployed::load_bytes(&t.to_blob(), "fixture").unwrap();
        let pts = points(s.dim, 200, 9);
        let mut max_norm = 0.0f64;
        let mut max_err = 0.0f64;
        for x in &pts {
            let want = trainer_velocity(&t, x);
            let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let got = m.velocity(&xf);
            max_norm = max_norm.max(want.iter().map(|v| v * v).sum::<f64>().sqrt());
            let err = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (*a as f64 - b).powi(2))
                .sum::<f64>()
                .sqrt();
            max_err = max_err.max(err);
        }
        assert!(
            max_norm > 1.0,
            "{:?} D={}: degenerate fixture",
            s.kind,
            s.dim
        );
        assert!(
            max_err <= 1e-4 * max_norm,
            "{:?} D={} skew={}: err {max_err} vs max|f| {max_norm}",
            s.kind,
            s.dim,
            s.skew
        );
    }
}

#[test]
fn deployed_jacobian_matches_finite_differences() {
    for s in all_specs() {
        let t = random_model(&s, 6);
        let m = deployed::load_bytes(&t.to_blob(), "fixture").unwrap();
        let d = s.dim;
        for x in points(d, 10, 4) {
            let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let j = m.jacobian(&xf);
            let h = 1e-4;
            let mut scale = 0.0f64;
            let mut worst = 0.0f64;
            for k in 0..d {
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[k] += h;
                xm[k] -= h;
                let (fp, fm) = (m.velocity_f64(&xp), m.velocity_f64(&xm));
                for i in 0..d {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    scale = scale.max(fd.abs());
                    worst = worst.max((fd - j[i * d + k] as f64).abs());
                }
            }
            // f32 dual numbers against an f64 central difference.
            assert!(
                worst <= 1e-3 * scale.max(1e-3),
                "{:?} D={d}: |J − FD| {worst} vs scale {scale}",
                s.kind
            );
        }
    }
}

#[test]
fn anchored_and_metric_stop_exactly_on_target() {
    for kind in [ModelKind::Anchored, ModelKind::Metric] {
        let t = random_model(&spec(kind, 2), 1);
        let m = deployed::load_bytes(&t.to_blob(), "fixture").unwrap();
        let target: Vec<f32> = t.net.header.shift.iter().copied().collect();
        assert!(m.velocity(&target).iter().all(|v| *v == 0.0), "{kind:?}");
    }
    for (dim, d) in [(3, 1), (7, 2)] {
        let t = random_model(&latent_spec(dim, d, 2.0), 1);
        let m = deployed::load_bytes(&t.to_blob(), "fixture").unwrap();
        let target: Vec<f32> = t.net.header.shift.iter().copied().collect();
        assert!(
            m.velocity(&target).iter().all(|v| *v == 0.0),
            "latent {d} of {dim}"
        );
    }
}

/// `f(x)` through the core compiled here, without any dispatch (what the
/// firmware runs), on scratch of exactly the size the model asks for.
fn portable_velocity(blob: &[u8], x: &[f32]) -> Vec<f32> {
    use ncds_embedded::blob::AlignedBytes;
    use ncds_embedded::Model;
    let aligned = AlignedBytes::new(blob);
    let m = Model::from_blob(aligned.as_bytes()).unwrap();
    let mut v = vec![0.0f32; x.len()];
    let mut scratch = vec![0.0f32; m.scratch_len::<f32>()];
    m.velocity(x, &mut v, &mut scratch).unwrap();
    v
}

#[test]
fn dispatched_path_equals_the_portable_core_bit_for_bit() {
    // The tools run `f` compiled for AVX2 when the CPU has it, on a scratch
    // sized to the model; the firmware runs the portable build. Every bit
    // must agree, at quadrature sizes that use every node grouping.
    for base in all_specs() {
        for q in [4, 8, 13] {
            let s = ncds_train::spec::ModelSpec {
                quadrature: q,
                ..base.clone()
            };
            let blob = random_model(&s, 11).to_blob();
            let m = deployed::load_bytes(&blob, "fixture").unwrap();
            for p in points(s.dim, 40, 4) {
                let x: Vec<f32> = p.iter().map(|&v| v as f32).collect();
                let fast: Vec<u32> = m.velocity(&x).iter().map(|v| v.to_bits()).collect();
                let portable: Vec<u32> = portable_velocity(&blob, &x)
                    .iter()
                    .map(|v| v.to_bits())
                    .collect();
                assert_eq!(fast, portable, "{:?} D {} Q {q} at {x:?}", s.kind, s.dim);
            }
        }
    }
}

/// `ψ⁻¹(ψ(x)) = x` through the deployed core (f32 and f64), and the
/// decoder of a latent model: a point it decodes to is on the manifold
/// (decodes to itself), one pushed off it along n is not.
#[test]
fn the_flow_inverts_and_the_decoder_projects_onto_the_manifold() {
    use ncds_embedded::blob::AlignedBytes;
    use ncds_embedded::Model;
    for s in all_specs()
        .into_iter()
        .filter(|s| s.kind == ModelKind::Metric)
    {
        let t = random_model(&s, 3);
        let blob = t.to_blob();
        let aligned = AlignedBytes::new(&blob);
        let core = Model::from_blob(aligned.as_bytes()).unwrap();
        let d = s.dim;
        let mut s32 = vec![0.0f32; core.scratch_len::<f32>()];
        let mut s64 = vec![0.0f64; core.scratch_len::<f64>()];
        for x in points(d, 50, 6) {
            let z: Vec<f64> = x.iter().map(|v| v / 50.0).collect();
            let (mut y, mut back) = (vec![0.0; d], vec![0.0; d]);
            core.to_latent(&z, &mut y, &mut s64).unwrap();
            core.from_latent(&y, &mut back, &mut s64).unwrap();
            let z32: Vec<f32> = z.iter().map(|&v| v as f32).collect();
            let (mut y32, mut back32) = (vec![0.0f32; d], vec![0.0f32; d]);
            core.to_latent(&z32, &mut y32, &mut s32).unwrap();
            core.from_latent(&y32, &mut back32, &mut s32).unwrap();
            for k in 0..d {
                assert!(
                    (back[k] - z[k]).abs() <= 1e-12 * (1.0 + z[k].abs()),
                    "{s:?} f64 {x:?}"
                );
                assert!(
                    (back32[k] - z32[k]).abs() <= 2e-5 * (1.0 + z32[k].abs()),
                    "{s:?} f32 {x:?}"
                );
            }
        }
        let m = deployed::load_bytes(&blob, "fixture").unwrap();
        let Some(l) = s.latent else {
            assert!(m.manifold_point(&[0.0; 8][..d]).is_none());
            continue;
        };
        for x in points(d, 20, 8) {
            let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let mu = m.manifold_point(&xf).unwrap();
            let again = m.manifold_point(&mu).unwrap();
            let y = m.latent(&mu);
            let star = m.latent_target();
            for k in 0..d {
                assert!(
                    (again[k] - mu[k]).abs() <= 1e-3 * (1.0 + mu[k].abs()),
                    "{s:?}"
                );
            }
            for k in l.dim as usize..d {
                assert!((y[k] - star[k]).abs() <= 1e-5, "{s:?}: n of μ(z) is n*");
            }
        }
    }
}

/// `eval`'s f32 line: the deployed f32 field against the core's own f64
/// path on the same points.
#[test]
fn eval_measures_the_deployed_f32_field_against_its_f64_path() {
    use ncds_train::eval::{f32_parity, Parity};
    for s in [
        spec(ModelKind::Metric, 2),
        with_splines(spec(ModelKind::Metric, 2), 8, 1.0),
        latent_spec(7, 2, 2.0),
    ] {
        let t = random_model(&s, 5);
        let m = deployed::load_bytes(&t.to_blob(), "fixture").unwrap();
        let pts = points(s.dim, 200, 9);
        let p = f32_parity(&m, &pts);
        assert_eq!(p.points, 200);
        // The two precisions differ, by no more than the trainer parity above.
        assert!(
            p.err_max > 0.0 && p.relative() <= 1e-4,
            "D={}: {p:?}",
            s.dim
        );
        // `norm_max` is the fastest f64 velocity at the (f32) points.
        let fastest = pts
            .iter()
            .map(|x| {
                let x: Vec<f64> = x.iter().map(|&c| c as f32 as f64).collect();
                m.velocity_f64(&x).iter().map(|c| c * c).sum::<f64>().sqrt()
            })
            .fold(0.0, f64::max);
        assert_eq!(p.norm_max, fastest);
    }
    let still = Parity {
        points: 1,
        err_max: 0.0,
        norm_max: 0.0,
    };
    assert_eq!(still.relative(), 0.0);
}
