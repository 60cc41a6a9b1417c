//! The stated stack bound of the host path (docs/performance.md): one `f(x)`
//! and one Jacobian, as the tools run them, on threads given exactly the
//! stated stack. Exceeding it overflows the guard page and aborts the test
//! binary, so the bound is checked, not assumed. (The MCU's own figure is
//! measured by stack painting: docs/mcu.md.)

use crate::common;
use common::*;
use ncds_embedded::blob::ModelKind;
use ncds_train::deployed::{self, Deployed};

/// Stated bounds in bytes for optimized builds, whatever the model's size:
/// the working memory is the caller's scratch (heap here), so the stack
/// holds only the call frames.
const F_STACK: usize = 16 << 10;
const JACOBIAN_STACK: usize = 16 << 10;

fn on_stack(bytes: usize, m: &'static Deployed, jacobian: bool) {
    // Unoptimized code keeps every temporary in its own slot: the bound is
    // for release builds (what `.ci/run` tests and what ships).
    let bytes = if cfg!(debug_assertions) {
        16 * bytes
    } else {
        bytes
    };
    let x: Vec<f32> = (0..m.dim()).map(|k| 5.0 + k as f32).collect();
    std::thread::Builder::new()
        .stack_size(bytes)
        .spawn(move || {
            let out = if jacobian {
                m.jacobian(&x)
            } else {
                m.velocity(&x)
            };
            assert!(out.iter().all(|v| v.is_finite()));
        })
        .unwrap()
        .join()
        .unwrap();
}

#[test]
fn f_and_jacobian_fit_the_stated_stack() {
    for dim in [2, 8, 64] {
        for hidden in [100, 500] {
            for kind in [ModelKind::Metric, ModelKind::Ncds] {
                let s = ncds_train::spec::ModelSpec {
                    hidden,
                    flow_layers: 8,
                    flow_hidden: 32,
                    quadrature: 8,
                    ..spec(kind, dim)
                };
                let blob = random_model(&s, 1).to_blob();
                let m: &'static Deployed =
                    Box::leak(Box::new(deployed::load_bytes(&blob, "fixture").unwrap()));
                on_stack(F_STACK, m, false);
                on_stack(JACOBIAN_STACK, m, true);
            }
        }
    }
}
