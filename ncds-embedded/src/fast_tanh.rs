//! A branch-free rational `tanh` for `f32`.
//!
//! `tanh` dominates a naive NCDS evaluation (1 600 calls per `f(x)` at
//! H = 100, Q = 8), and `libm::tanhf` is slow. This is a [13/6] odd rational
//! approximation on `[-7.9053, 7.9053]` (the coefficients of Eigen's
//! `generic_fast_tanh_float`), clamped outside, where `tanh` rounds to ±1 in f32.
//!
//! **Error bound** (tested in `tests`): absolute error ≤ 2e-6 on all of `f32`,
//! checked against `f64` `tanh` on a dense grid; the result is always in
//! `[-1, 1]`, and exactly odd.

// The coefficients are kept as published, beyond f32 precision.
#![allow(clippy::excessive_precision)]

const CLAMP: f32 = 7.905_311;
const A1: f32 = 4.893_524_6e-3;
const A3: f32 = 6.372_619_3e-4;
const A5: f32 = 1.485_722_4e-5;
const A7: f32 = 5.122_297e-8;
const A9: f32 = -8.604_671_5e-11;
const A11: f32 = 2.000_188e-13;
const A13: f32 = -2.760_768_5e-16;
const B0: f32 = 4.893_525_2e-3;
const B2: f32 = 2.268_434_6e-3;
const B4: f32 = 1.185_347_1e-4;
const B6: f32 = 1.198_258_4e-6;

/// Fast `tanh(x)` for `f32`; see the module docs for the error bound. NaN in, NaN out.
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = A13;
    p = p * x2 + A11;
    p = p * x2 + A9;
    p = p * x2 + A7;
    p = p * x2 + A5;
    p = p * x2 + A3;
    p = p * x2 + A1;
    p *= x;
    let mut q = B6;
    q = q * x2 + B4;
    q = q * x2 + B2;
    q = q * x2 + B0;
    (p / q).clamp(-1.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::tanh_f32;

    #[test]
    fn error_bound_holds_on_a_dense_grid() {
        let mut worst = 0.0f64;
        let n = 2_000_000;
        for k in 0..=n {
            let x = -12.0 + 24.0 * k as f64 / n as f64;
            let got = tanh_f32(x as f32) as f64;
            let want = libm::tanh((x as f32) as f64);
            worst = worst.max((got - want).abs());
            assert!((-1.0..=1.0).contains(&got));
        }
        assert!(worst <= 2e-6, "max abs error {worst}");
    }

    #[test]
    fn is_odd_and_saturates() {
        for &x in &[0.1f32, 0.5, 1.0, 3.0, 7.0, 9.0, 1e30] {
            assert_eq!(tanh_f32(-x), -tanh_f32(x));
        }
        assert_eq!(tanh_f32(f32::INFINITY), 1.0);
        assert_eq!(tanh_f32(0.0), 0.0);
        assert!(tanh_f32(f32::NAN).is_nan());
    }
}
