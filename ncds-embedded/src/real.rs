//! The scalar abstraction the model math is written against.
//!
//! One definition of the model is instantiated with `f32` on the target, `f64`
//! for reference evaluation, and [`crate::Dual`] for the exact Jacobian.

use core::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// A real scalar: the operations the NCDS math needs, and nothing else.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
{
    /// Lifts a stored `f32` weight or constant into this scalar.
    fn from_f32(v: f32) -> Self;
    /// Multiplies by a stored `f32` weight.
    fn scale(self, w: f32) -> Self;
    /// The primal value, for checks and output.
    fn value(self) -> f32;
    /// Hyperbolic tangent.
    fn tanh(self) -> Self;
    /// Exponential.
    fn exp(self) -> Self;
    /// Logistic sigmoid `1 / (1 + e^-x)`.
    fn sigmoid(self) -> Self;
    /// Softplus `ln(1 + e^x)`, computed without overflow.
    fn softplus(self) -> Self;
    /// Square root (of a non-negative value).
    fn sqrt(self) -> Self;
    /// Sine (obstacle modulation's direction averaging).
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
    /// `atan2(self, x)`: the angle of the point `(x, self)`, in `[−π, π]`.
    fn atan2(self, x: Self) -> Self;
    /// Whether the field evaluates quadrature nodes in batches of this
    /// scalar (`[Self; 8]` per hidden unit). Only `f32`, the deployed path,
    /// does: dual numbers would need too much stack, and the `f64`
    /// reference path stays node by node to keep its code small.
    const BATCH_NODES: bool = true;
    /// Zero.
    fn zero() -> Self {
        Self::from_f32(0.0)
    }
}

impl Real for f32 {
    #[inline(always)]
    fn from_f32(v: f32) -> Self {
        v
    }
    #[inline(always)]
    fn scale(self, w: f32) -> Self {
        self * w
    }
    #[inline(always)]
    fn value(self) -> f32 {
        self
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        crate::fast_tanh::tanh_f32(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        libm::expf(self)
    }
    #[inline(always)]
    fn sigmoid(self) -> Self {
        // 0.5 * (1 + tanh(x/2)) is exact algebra and reuses the fast tanh.
        0.5 * (1.0 + crate::fast_tanh::tanh_f32(0.5 * self))
    }
    #[inline(always)]
    fn softplus(self) -> Self {
        // max(x, 0) + ln(1 + e^-|x|)
        let m = if self > 0.0 { self } else { 0.0 };
        m + libm::log1pf(libm::expf(-libm::fabsf(self)))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        libm::sqrtf(self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        libm::sinf(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        libm::cosf(self)
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        libm::atan2f(self, x)
    }
}

impl Real for f64 {
    // The f64 path is the reference, not the deployed one: node by node
    // keeps its code (and the host tools' compile time) small.
    const BATCH_NODES: bool = false;
    #[inline(always)]
    fn from_f32(v: f32) -> Self {
        v as f64
    }
    #[inline(always)]
    fn scale(self, w: f32) -> Self {
        self * w as f64
    }
    #[inline(always)]
    fn value(self) -> f32 {
        self as f32
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        libm::tanh(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        libm::exp(self)
    }
    #[inline(always)]
    fn sigmoid(self) -> Self {
        0.5 * (1.0 + libm::tanh(0.5 * self))
    }
    #[inline(always)]
    fn softplus(self) -> Self {
        let m = if self > 0.0 { self } else { 0.0 };
        m + libm::log1p(libm::exp(-libm::fabs(self)))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        libm::sqrt(self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        libm::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        libm::cos(self)
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        libm::atan2(self, x)
    }
}
