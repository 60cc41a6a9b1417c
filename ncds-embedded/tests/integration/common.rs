//! Checks the integration tests share.

use ncds_embedded::{EvalError, JacobianDual, Model, Real};

/// `m.velocity(x, v, scratch)`, compiled once per scalar type.
///
/// [`Model::velocity`] is `inline(always)` on x86-64, so that the
/// trainer's SIMD-dispatched callers get the whole model inlined; a test
/// that called it directly would compile a copy of the model at every
/// call site (two minutes of LLVM time for a test file of a dozen calls).
#[inline(never)]
pub fn velocity<T: Real>(
    m: &Model,
    x: &[T],
    v: &mut [T],
    scratch: &mut [T],
) -> Result<(), EvalError> {
    m.velocity(x, v, scratch)
}

/// Asserts that `m`'s dual-number Jacobian at the 2-D state `x` matches
/// central differences (step 1e-3) of its f64 velocity, within 1e-3
/// relative. `s64` and `sj` are scratch for `f64` velocities and the
/// Jacobian.
pub fn assert_jacobian_matches_differences(
    m: &Model,
    x: [f32; 2],
    s64: &mut [f64],
    sj: &mut [JacobianDual],
) {
    let mut j = [0.0f32; 4];
    m.jacobian(&x, &mut j, sj).unwrap();
    for c in 0..2 {
        let h = 1e-3;
        let (mut up, mut down) = ([0.0f64; 2], [0.0f64; 2]);
        let mut xu = x.map(f64::from);
        xu[c] += h;
        velocity(m, &xu, &mut up, s64).unwrap();
        xu[c] -= 2.0 * h;
        velocity(m, &xu, &mut down, s64).unwrap();
        for r in 0..2 {
            let fd = (up[r] - down[r]) / (2.0 * h);
            let got = j[r * 2 + c] as f64;
            assert!(
                (fd - got).abs() <= 1e-3 * (1.0 + fd.abs()),
                "∂v{r}/∂x{c} at {x:?}: {got} vs {fd}"
            );
        }
    }
}
