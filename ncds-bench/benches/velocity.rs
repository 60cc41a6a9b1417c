//! Criterion benchmark of one `f(x)` on the deployed no_std f32 path (as the
//! tools run it: AVX2 when the CPU has it, scratch sized to the model), 2-D,
//! H = 100 and 500 (the paper's width), Q = 8 and 16, for the `metric`
//! kind (flow of 8 affine couplings × 32) and the flow-free `anchored` kind; plus the exact
//! Jacobian at H = 100, Q = 8. Weights are random (timing does not depend on
//! their values): `cargo bench -p ncds-bench --bench velocity`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use ncds_embedded::blob::{AlignedBytes, ModelKind};
use ncds_embedded::{JacobianDual, Model};
use ncds_train::deployed::velocity_dispatched;
use ncds_train::net::Net;
use ncds_train::spec::ModelSpec;
use rand::SeedableRng;

fn blob(kind: ModelKind, hidden: usize, quadrature: usize) -> &'static [u8] {
    let mut spec = ModelSpec::defaults_above_2d(kind, 2);
    spec.hidden = hidden;
    spec.quadrature = quadrature;
    let mut h = spec.header();
    h.scale = 50.0;
    h.shift = [0.0, 0.0].into_iter().collect();
    h.bounds_lo = [-200.0, -200.0].into_iter().collect();
    h.bounds_hi = [200.0, 200.0].into_iter().collect();
    let net = Net::new(h.clone());
    let params = net.init(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
    let w: Vec<f32> = params.iter().map(|&x| x as f32).collect();
    let bytes = ncds_embedded::blob::encode(h, &w).expect("encodes");
    Box::leak(Box::new(AlignedBytes::new(&bytes))).as_bytes()
}

fn velocity(c: &mut Criterion) {
    let mut g = c.benchmark_group("f(x) 2-D f32");
    for kind in [ModelKind::Metric, ModelKind::Anchored] {
        for (hidden, q) in [(100, 8), (100, 16), (500, 8), (500, 16)] {
            let x = [12.5f32, -30.0];
            let id = BenchmarkId::new(kind.name(), format!("H{hidden}-Q{q}"));
            let m = Model::from_blob(blob(kind, hidden, q)).expect("valid blob");
            let mut v = [0.0f32; 2];
            let mut scratch = vec![0.0f32; m.scratch_len::<f32>()];
            g.bench_with_input(id, &x, |b, x| {
                b.iter(|| velocity_dispatched(&m, black_box(x), &mut v, &mut scratch))
            });
        }
    }
    g.finish();
    let m = Model::from_blob(blob(ModelKind::Metric, 100, 8)).expect("valid blob");
    let mut j = [0.0f32; 4];
    let mut scratch = vec![JacobianDual::constant(0.0); m.jacobian_scratch_len()];
    c.bench_function("jacobian 2-D f32 metric H100-Q8", |b| {
        b.iter(|| m.jacobian(black_box(&[12.5f32, -30.0]), &mut j, &mut scratch))
    });
}

criterion_group!(benches, velocity);
criterion_main!(benches);
