//! Forward-mode dual numbers: the exact Jacobian of the deployed field.
//!
//! Evaluating the same generic model code on `Dual<f32, D>` seeded with the
//! unit vectors gives `∂f/∂x` of exactly the function the firmware runs
//! (same quadrature, same fast `tanh` primal; the derivative of `tanh` is taken
//! as `1 - tanh²` of that primal, within the approximation's 2e-6), not a
//! finite-difference guess.

use crate::Real;
use core::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// A value with `N` directional derivatives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<T, const N: usize> {
    /// The primal value.
    pub v: T,
    /// The derivatives along the `N` seed directions.
    pub d: [T; N],
}

impl<T: Real, const N: usize> Dual<T, N> {
    /// A constant (all derivatives zero).
    pub fn constant(v: T) -> Self {
        Self {
            v,
            d: [T::zero(); N],
        }
    }
    /// The `k`-th seed variable: value `v`, derivative 1 along direction `k`.
    /// Returns a constant if `k >= N`.
    pub fn variable(v: T, k: usize) -> Self {
        let mut s = Self::constant(v);
        if let Some(slot) = s.d.get_mut(k) {
            *slot = T::from_f32(1.0);
        }
        s
    }
    #[inline(always)]
    fn chain(self, v: T, dv: T) -> Self {
        let mut d = self.d;
        for x in d.iter_mut() {
            *x = *x * dv;
        }
        Self { v, d }
    }
}

impl<T: Real, const N: usize> Add for Dual<T, N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: Self) -> Self {
        self.v += o.v;
        for (a, b) in self.d.iter_mut().zip(o.d.iter()) {
            *a += *b;
        }
        self
    }
}
impl<T: Real, const N: usize> AddAssign for Dual<T, N> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}
impl<T: Real, const N: usize> Sub for Dual<T, N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        self + (-o)
    }
}
impl<T: Real, const N: usize> Neg for Dual<T, N> {
    type Output = Self;
    #[inline(always)]
    fn neg(mut self) -> Self {
        self.v = -self.v;
        for a in self.d.iter_mut() {
            *a = -*a;
        }
        self
    }
}
impl<T: Real, const N: usize> Mul for Dual<T, N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut d = self.d;
        for (k, x) in d.iter_mut().enumerate() {
            *x = *x * o.v + self.v * o.d[k];
        }
        Self { v: self.v * o.v, d }
    }
}
impl<T: Real, const N: usize> Div for Dual<T, N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let q = self.v / o.v;
        let mut d = self.d;
        for (k, x) in d.iter_mut().enumerate() {
            *x = (*x - q * o.d[k]) / o.v;
        }
        Self { v: q, d }
    }
}

impl<T: Real, const N: usize> Real for Dual<T, N> {
    const BATCH_NODES: bool = false;
    fn from_f32(v: f32) -> Self {
        Self::constant(T::from_f32(v))
    }
    #[inline(always)]
    fn scale(mut self, w: f32) -> Self {
        self.v = self.v.scale(w);
        for a in self.d.iter_mut() {
            *a = a.scale(w);
        }
        self
    }
    fn value(self) -> f32 {
        self.v.value()
    }
    fn tanh(self) -> Self {
        let t = self.v.tanh();
        self.chain(t, T::from_f32(1.0) - t * t)
    }
    fn exp(self) -> Self {
        let e = self.v.exp();
        self.chain(e, e)
    }
    fn sigmoid(self) -> Self {
        let s = self.v.sigmoid();
        self.chain(s, s * (T::from_f32(1.0) - s))
    }
    fn softplus(self) -> Self {
        self.chain(self.v.softplus(), self.v.sigmoid())
    }
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain(r, T::from_f32(0.5) / r)
    }
    fn sin(self) -> Self {
        self.chain(self.v.sin(), self.v.cos())
    }
    fn cos(self) -> Self {
        self.chain(self.v.cos(), -self.v.sin())
    }
    fn atan2(self, x: Self) -> Self {
        // d atan2(y, x) = (x dy − y dx) / (x² + y²)
        let r2 = x.v * x.v + self.v * self.v;
        let mut d = self.d;
        for (a, b) in d.iter_mut().zip(x.d.iter()) {
            *a = (x.v * *a - self.v * *b) / r2;
        }
        Self {
            v: self.v.atan2(x.v),
            d,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_finite_differences() {
        let f = |x: Dual<f64, 1>| {
            (x * x).tanh() / (x.exp() + x.sigmoid()) - x.softplus()
                + (x * x + x.exp()).sqrt()
                + x.sin() * (x * x).cos()
                + (x - Dual::constant(0.4)).atan2(x * x + Dual::constant(-0.5))
        };
        for &x0 in &[-1.3f64, 0.2, 0.9, 2.5] {
            let got = f(Dual::variable(x0, 0)).d[0];
            let h = 1e-6;
            let fd = (f(Dual::constant(x0 + h)).v - f(Dual::constant(x0 - h)).v) / (2.0 * h);
            assert!((got - fd).abs() < 1e-7, "{got} vs {fd}");
        }
    }
}
