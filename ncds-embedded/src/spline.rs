//! Monotone rational-quadratic splines (Durkan et al. 2019, "Neural Spline
//! Flows"): the scalar bijection of a spline coupling, generic over the
//! scalar like the rest of the model.
//!
//! On `[−B, B]` the spline has `K` bins whose widths and heights are a
//! softmax of raw outputs (each at least [`MIN_BIN`] of the interval) and
//! positive knot derivatives; outside it is the identity (linear tails of
//! slope 1, so the derivative is continuous at `±B`). All raw outputs zero
//! give the identity. [`Spline::inverse`] solves the bin's quadratic
//! `aξ² + bξ + c = 0` (`c ≤ 0`) by the root form without cancellation for
//! the sign of `b`: `ξ = 2c / (−b − √(b² − 4ac))` for `b ≥ 0`,
//! `ξ = (−b + √(b² − 4ac)) / 2a` for `b < 0` (a bin that is flat, then
//! steep). So in `f32` the round trip is as exact as the forward's own
//! rounding allows: within a few ulps of `y` divided by the slope.

use crate::Real;

/// The most bins a spline may have.
pub const MAX_BINS: usize = 32;
/// Smallest share of the interval a bin's width or height may take.
pub const MIN_BIN: f32 = 1e-3;
/// Smallest knot derivative.
pub const MIN_DERIVATIVE: f32 = 1e-3;

/// Raw outputs per transformed coordinate: `K` widths, `K` heights, `K − 1`
/// interior knot derivatives.
pub const fn raw_len(bins: usize) -> usize {
    3 * bins - 1
}

/// Knots a spline of [`MAX_BINS`] bins has.
pub const MAX_KNOTS: usize = MAX_BINS + 1;

/// Runs `$body` with `$n` (a `const usize`) the knot capacity of the
/// smallest of 4, 8, 16 or [`MAX_BINS`] bins that holds `$bins` (5, 9, 17
/// or [`MAX_KNOTS`]), for a [`Spline`] of that many knots. A spline's three
/// knot arrays are set up and moved whole whatever its bins, so a model of
/// few bins costs less in the smaller capacity (measured on the M4F image,
/// `scripts/mcu-image`: a tenth of a 4-bin model's `f(x)`). The results do not
/// depend on the capacity.
#[macro_export]
macro_rules! with_spline_knots {
    ($bins:expr, |$n:ident| $body:expr) => {{
        let bins: usize = $bins;
        if bins <= 4 {
            const $n: usize = 5;
            $body
        } else if bins <= 8 {
            const $n: usize = 9;
            $body
        } else if bins <= 16 {
            const $n: usize = 17;
            $body
        } else {
            const $n: usize = $crate::spline::MAX_KNOTS;
            $body
        }
    }};
}

/// The knots of one spline, computed from its raw outputs; room for
/// `N − 1` bins (a caller that knows it needs fewer, such as the trainer's
/// wide dual numbers, picks a smaller `N`).
#[derive(Clone, Copy, Debug)]
pub struct Spline<T, const N: usize = MAX_KNOTS> {
    xs: [T; N],
    ys: [T; N],
    ds: [T; N],
    bins: usize,
    bound: f32,
}

/// `out[i] = lo + (hi − lo) · cumsum(MIN_BIN + (1 − K·MIN_BIN) softmax(raw))`.
fn knots_from<T: Real>(raw: &[T], lo: f32, hi: f32, out: &mut [T]) {
    let k = raw.len();
    let m = raw
        .iter()
        .map(|r| r.value())
        .fold(f32::NEG_INFINITY, f32::max);
    let m = T::from_f32(if m.is_finite() { m } else { 0.0 });
    let mut total = T::zero();
    for (o, r) in out[1..=k].iter_mut().zip(raw) {
        *o = (*r - m).exp();
        total += *o;
    }
    let share = 1.0 - k as f32 * MIN_BIN;
    out[0] = T::from_f32(lo);
    let mut acc = T::from_f32(lo);
    for i in 1..=k {
        let w = (out[i] / total).scale(share) + T::from_f32(MIN_BIN);
        acc += w.scale(hi - lo);
        out[i] = acc;
    }
    // The last knot is the interval's end exactly, whatever the rounding.
    out[k] = T::from_f32(hi);
}

impl<T: Real, const N: usize> Spline<T, N> {
    /// The spline with `bins` bins on `[−bound, bound]` from `raw`
    /// ([`raw_len`] long). `None` for 1 bin or fewer, more than
    /// [`MAX_BINS`] or `N − 1`, a raw length that does not match, or a
    /// bound that is not positive and finite.
    pub fn new(raw: &[T], bins: usize, bound: f32) -> Option<Self> {
        if !(2..=MAX_BINS.min(N.saturating_sub(1))).contains(&bins)
            || raw.len() != raw_len(bins)
            || !(bound.is_finite() && bound > 0.0)
        {
            return None;
        }
        let mut s = Self {
            xs: [T::zero(); N],
            ys: [T::zero(); N],
            ds: [T::from_f32(1.0); N],
            bins,
            bound,
        };
        knots_from(&raw[..bins], -bound, bound, &mut s.xs);
        knots_from(&raw[bins..2 * bins], -bound, bound, &mut s.ys);
        // Interior derivatives: 1 at raw 0 (softplus(0) = ln 2), ≥ MIN_DERIVATIVE.
        let inv_ln2 = core::f32::consts::LOG2_E;
        for (d, r) in s.ds[1..bins].iter_mut().zip(&raw[2 * bins..]) {
            *d = r.softplus().scale((1.0 - MIN_DERIVATIVE) * inv_ln2) + T::from_f32(MIN_DERIVATIVE);
        }
        Some(s)
    }

    /// The bin holding `v` among `knots` (by primal value).
    fn bin(&self, knots: &[T], v: f32) -> usize {
        let mut k = 0;
        while k + 1 < self.bins && v >= knots[k + 1].value() {
            k += 1;
        }
        k
    }

    /// Whether `v` lies in a tail (identity there).
    fn in_tail(&self, v: f32) -> bool {
        !(v > -self.bound && v < self.bound)
    }

    /// `(g(x), g'(x))`.
    pub fn forward(&self, x: T) -> (T, T) {
        if self.in_tail(x.value()) {
            return (x, T::from_f32(1.0));
        }
        let k = self.bin(&self.xs, x.value());
        let (x0, x1, y0, y1) = (self.xs[k], self.xs[k + 1], self.ys[k], self.ys[k + 1]);
        let (d0, d1) = (self.ds[k], self.ds[k + 1]);
        let (w, h) = (x1 - x0, y1 - y0);
        let s = h / w;
        let xi = (x - x0) / w;
        let om = T::from_f32(1.0) - xi;
        let t = xi * om;
        let den = s + (d1 + d0 - s.scale(2.0)) * t;
        let y = y0 + h * (s * xi * xi + d0 * t) / den;
        let dy = s * s * (d1 * xi * xi + s.scale(2.0) * t + d0 * om * om) / (den * den);
        (y, dy)
    }

    /// `g⁻¹(y)`.
    pub fn inverse(&self, y: T) -> T {
        if self.in_tail(y.value()) {
            return y;
        }
        let k = self.bin(&self.ys, y.value());
        let (x0, x1, y0, y1) = (self.xs[k], self.xs[k + 1], self.ys[k], self.ys[k + 1]);
        let (d0, d1) = (self.ds[k], self.ds[k + 1]);
        let (w, h) = (x1 - x0, y1 - y0);
        let s = h / w;
        let dy = y - y0;
        let sum = d1 + d0 - s.scale(2.0);
        let a = h * (s - d0) + dy * sum;
        let b = h * d0 - dy * sum;
        let c = -(s * dy);
        let mut disc = b * b - a * c.scale(4.0);
        if disc.value() < 0.0 {
            disc = T::zero();
        }
        let r = disc.sqrt();
        let xi = if b.value() >= 0.0 {
            // −b − r ≤ −b ≤ 0; it is 0 only where b = disc = 0 (y = y0
            // with d0 → 0): then ξ = 0.
            let den = -b - r;
            if den.value() < 0.0 {
                c.scale(2.0) / den
            } else {
                T::zero()
            }
        } else if a.value() > 0.0 {
            (r - b) / a.scale(2.0)
        } else {
            c.scale(2.0) / (-b - r)
        };
        x0 + xi * w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Dual;

    fn raw(bins: usize, seed: u32, spread: f32) -> std::vec::Vec<f32> {
        let mut r = crate::TestRng::new(seed);
        (0..raw_len(bins)).map(|_| spread * r.next_f32()).collect()
    }

    #[test]
    fn zero_outputs_are_the_identity() {
        let s = Spline::<_>::new(&[0.0f64; raw_len(8)], 8, 3.0).unwrap();
        for i in 0..=60 {
            let x = -4.0 + i as f64 * (8.0 / 60.0);
            let (y, d) = s.forward(x);
            // Exact but for the f32 constants (MIN_DERIVATIVE, 1/ln 2).
            assert!(
                (y - x).abs() < 1e-8 && (d - 1.0).abs() < 1e-8,
                "{x}: {y} {d}"
            );
        }
    }

    #[test]
    fn monotone_continuous_and_its_derivative_matches_differences() {
        for seed in 0..20u32 {
            let bins = 2 + seed as usize % 9;
            let r: std::vec::Vec<f64> = raw(bins, seed, 3.0).iter().map(|&v| v as f64).collect();
            let s = Spline::<_>::new(&r, bins, 2.5).unwrap();
            let mut last = f64::NEG_INFINITY;
            for i in 0..=2000 {
                let x = -3.0 + i as f64 * (6.0 / 2000.0);
                let (y, d) = s.forward(x);
                assert!(y > last, "seed {seed}: not increasing at {x}");
                assert!(d > 0.0);
                last = y;
                let h = 1e-6;
                let fd = (s.forward(x + h).0 - s.forward(x - h).0) / (2.0 * h);
                // Away from the knots (where the derivative is continuous
                // but the second is not), the difference is smooth.
                assert!(
                    (fd - d).abs() <= 1e-4 * (1.0 + d),
                    "seed {seed} x {x}: {d} vs {fd}"
                );
            }
            // Knots: both sides agree.
            for k in 0..=bins {
                let xk = s.xs[k];
                let (a, b) = (s.forward(xk - 1e-12).0, s.forward(xk + 1e-12).0);
                assert!((a - b).abs() < 1e-9, "seed {seed} knot {k}");
            }
        }
    }

    #[test]
    fn inverse_round_trips_in_f32_including_the_tails() {
        // The forward's f32 result is off by about an ulp of y; the inverse
        // may add no more than a few: |x − g⁻¹(g(x))| ≤ 8 ε B (1 + 1/g'(x)).
        let mut worst = 0.0f32;
        for seed in 0..50u32 {
            let bins = 2 + seed as usize % 15;
            let s = Spline::<_>::new(&raw(bins, seed, 4.0), bins, 2.0f32).unwrap();
            for i in 0..=4000 {
                let x = -3.0f32 + i as f32 * (6.0 / 4000.0);
                let (y, d) = s.forward(x);
                let back = s.inverse(y);
                assert!(back.is_finite());
                let bound = 8.0 * f32::EPSILON * 2.0 * (1.0 + 1.0 / d);
                worst = worst.max((back - x).abs() / bound);
            }
        }
        assert!(worst <= 1.0, "worst round-trip error {worst} of the bound");
    }

    #[test]
    fn dual_numbers_give_the_exact_jacobian_in_x_and_in_the_raw_outputs() {
        let bins = 6;
        let r: std::vec::Vec<f64> = raw(bins, 3, 2.0).iter().map(|&v| v as f64).collect();
        for &x0 in &[-1.7f64, -0.3, 0.4, 1.9] {
            // In x: the dual derivative equals forward's own derivative.
            let rd: std::vec::Vec<Dual<f64, 1>> = r.iter().map(|&v| Dual::constant(v)).collect();
            let s = Spline::<_>::new(&rd, bins, 2.5).unwrap();
            let (y, d) = s.forward(Dual::variable(x0, 0));
            assert!((y.d[0] - d.v).abs() < 1e-10, "{} vs {}", y.d[0], d.v);
            // In every raw output, forward and inverse: against differences.
            for j in 0..r.len() {
                let mut rd: std::vec::Vec<Dual<f64, 1>> =
                    r.iter().map(|&v| Dual::constant(v)).collect();
                rd[j] = Dual::variable(r[j], 0);
                let s = Spline::<_>::new(&rd, bins, 2.5).unwrap();
                let got = s.forward(Dual::constant(x0)).0.d[0];
                let got_inv = s.inverse(Dual::constant(x0)).d[0];
                let h = 1e-6;
                let at = |dj: f64| {
                    let mut q = r.clone();
                    q[j] += dj;
                    let s = Spline::<_>::new(&q, bins, 2.5).unwrap();
                    (s.forward(x0).0, s.inverse(x0))
                };
                let (up, dn) = (at(h), at(-h));
                let fd = (up.0 - dn.0) / (2.0 * h);
                let fd_inv = (up.1 - dn.1) / (2.0 * h);
                assert!((got - fd).abs() < 1e-6, "x {x0} raw {j}: {got} vs {fd}");
                assert!(
                    (got_inv - fd_inv).abs() < 1e-6,
                    "x {x0} raw {j}: {got_inv} vs {fd_inv}"
                );
            }
        }
    }

    #[test]
    fn every_knot_capacity_holds_its_bins_and_gives_the_full_capacitys_bits() {
        for bins in 2..=MAX_BINS {
            let r = raw(bins, bins as u32, 3.0);
            let full = Spline::<f32>::new(&r, bins, 2.0).unwrap();
            let knots = crate::with_spline_knots!(bins, |N| {
                let small =
                    Spline::<f32, N>::new(&r, bins, 2.0).expect("the capacity holds its bins");
                for i in 0..=400 {
                    let x = -2.5f32 + i as f32 * (5.0 / 400.0);
                    let (a, b) = (full.forward(x), small.forward(x));
                    assert_eq!(
                        (a.0.to_bits(), a.1.to_bits()),
                        (b.0.to_bits(), b.1.to_bits()),
                        "{bins} bins, x {x}"
                    );
                    assert_eq!(
                        full.inverse(x).to_bits(),
                        small.inverse(x).to_bits(),
                        "{bins} bins, y {x}"
                    );
                }
                N
            });
            // The smallest of 5, 9, 17 and 33 knots that holds the bins.
            let want = [5, 9, 17, MAX_KNOTS]
                .into_iter()
                .find(|&n| n > bins)
                .unwrap();
            assert_eq!(knots, want, "{bins} bins");
        }
    }

    #[test]
    fn bad_settings_are_refused() {
        assert!(Spline::<_>::new(&[0.0f32; 2], 1, 1.0).is_none());
        assert!(Spline::<_>::new(&[0.0f32; raw_len(4)], 4, 0.0).is_none());
        assert!(Spline::<_>::new(&[0.0f32; raw_len(4) - 1], 4, 1.0).is_none());
        assert!(Spline::<f32>::new(&[0.0f32; raw_len(MAX_BINS + 1)], MAX_BINS + 1, 1.0).is_none());
        assert!(Spline::<f32, 5>::new(&[0.0f32; raw_len(5)], 5, 1.0).is_none());
        assert!(Spline::<f32, 5>::new(&[0.0f32; raw_len(4)], 4, 1.0).is_some());
    }

    #[test]
    fn huge_raw_outputs_keep_every_bin_and_stay_invertible() {
        // Softmax saturation: one bin takes nearly all, the others keep MIN_BIN.
        let mut r = [0.0f32; raw_len(5)];
        r[2] = 80.0;
        r[5 + 1] = -80.0;
        r[10] = 50.0;
        let s = Spline::<_>::new(&r, 5, 1.0).unwrap();
        for i in 0..=1000 {
            let x = -1.2f32 + i as f32 * (2.4 / 1000.0);
            let (y, d) = s.forward(x);
            assert!(y.is_finite() && d > 0.0);
            assert!((s.inverse(y) - x).abs() <= 1e-5, "{x}");
        }
    }
}
