//! `no_std`, heap-free inference for Neural Contractive Dynamical Systems.
//!
//! A model is read in place from a weight blob ([`blob`], specified in
//! `docs/blob-format.md`); [`Model::velocity`] evaluates `ẋ = f(x)` with
//! fixed work, [`Model::jacobian`] its exact Jacobian. The same generic code
//! runs on `f32` (target), `f64` (reference) and [`Dual`] numbers
//! (Jacobian). Dimensions and widths are runtime data of the blob: one build
//! serves every blob up to the format's maxima, with working memory the
//! caller owns ([`scratch`]).
//!
//! Inlining: on x86-64 the whole `f(x)` is inlined into its caller, so that
//! the host tools' runtime dispatch (`ncds-train`, `multiversion`) compiles
//! it for AVX2 in one piece. Elsewhere (the MCU) the large pieces are left
//! to the compiler, so `f(x)` exists once in flash instead of once per caller
//! (measured: 402 KB of `.text` with everything inlined).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]
// Index loops mirror the math (row r, column c, node i) more clearly than zipped iterators.
#![allow(clippy::needless_range_loop)]

#[cfg(target_endian = "big")]
compile_error!(
    "the weight blob is little-endian and read in place: big-endian targets are not supported"
);

pub mod activation;
pub mod blob;
pub mod can;
pub mod dual;
pub mod error;
pub mod fast_tanh;
pub mod field;
pub mod flow;
pub mod gmr;
pub mod mlp;
pub mod model;
pub mod obstacle;
pub mod pose;
pub mod quadrature;
pub mod real;
pub mod scratch;
pub mod so3;
pub mod spline;

pub use activation::Activation;
pub use dual::Dual;
pub use error::{BlobError, EvalError};
pub use field::{ContractiveField, JacobianForm, JacobianSource};
pub use mlp::MlpView;
pub use model::{JacobianDual, Model};
pub use real::Real;

/// A small deterministic generator for the unit tests (a 32-bit LCG).
#[cfg(test)]
pub(crate) struct TestRng(u32);

#[cfg(test)]
impl TestRng {
    /// Starts from `seed`.
    pub(crate) fn new(seed: u32) -> Self {
        Self(seed)
    }

    /// The next value, uniform on `[-1, 1)` on a grid of `2^-23`.
    pub(crate) fn next_f32(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (self.0 >> 8) as f32 / (1 << 23) as f32 - 1.0
    }

    /// The next value, uniform on `[lo, hi)`.
    pub(crate) fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + 0.5 * (self.next_f32() + 1.0) * (hi - lo)
    }
}
