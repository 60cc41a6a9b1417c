//! One coordinate of a spline coupling layer for training: the map
//! `b' = g(b; θ)` and the derivatives the flow's forward, pullback and
//! reverse passes need, computed by the core's own [`Spline`] on dual
//! numbers (so the trainer differentiates exactly the map the firmware
//! runs, in `f64`).
//!
//! The pullback step of a spline layer solves `g'(b) u + ∂g/∂θ · δθ = w`
//! for `u`; its reverse pass needs the gradient of `Dg · (u, δθ)` in
//! `(b, θ)`, a Hessian-vector product: one inner dual direction `(u, δθ)`
//! under outer dual directions over `(b, θ)`, taken all at once up to 8 bins.

use ncds_embedded::spline::{raw_len, Spline};

use ncds_embedded::Dual;

/// The spline's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplineShape {
    /// Bins `K`.
    pub bins: usize,
    /// Half-width of the reshaped interval.
    pub bound: f32,
}

impl SplineShape {
    /// Raw conditioner outputs per coordinate.
    pub fn raw_len(&self) -> usize {
        raw_len(self.bins)
    }
}

/// Runs `$body` with `N` (knots) and `R` (raw outputs) of the core's
/// smallest spline capacity that holds `$shape`'s bins
/// ([`ncds_embedded::with_spline_knots`]: 4, 8, 16 or 32 bins), and `C`,
/// the dual directions per pass of [`second_order`] and [`gradient`]. The
/// wide dual numbers make the knot arrays the cost. Up to 8 bins `C` is
/// `1 + R`, every direction in one pass: each pass repeats the primal and
/// inner parts, and the directions do not interact, so the results are the
/// same to the bit whatever `C` is. Above, `C` is 16 (`1 + R` is a multiple
/// of it) and keeps the dual numbers within a thread's stack.
macro_rules! with_capacity {
    ($shape:expr, |$n:ident, $r:ident, $c:ident| $body:expr) => {
        ncds_embedded::with_spline_knots!($shape.bins, |$n| {
            const $r: usize = raw_len($n - 1);
            const $c: usize = if $r < 24 { $r + 1 } else { 16 };
            $body
        })
    };
}

fn spline<T: ncds_embedded::Real, const N: usize>(shape: SplineShape, raw: &[T]) -> Spline<T, N> {
    Spline::new(raw, shape.bins, shape.bound).expect("spline settings validated by the header")
}

/// `(g(b), g'(b))`.
pub fn forward(shape: SplineShape, raw: &[f64], b: f64) -> (f64, f64) {
    with_capacity!(shape, |N, _R, _C| spline::<f64, N>(shape, raw).forward(b))
}

/// `g⁻¹(y)`.
pub fn inverse(shape: SplineShape, raw: &[f64], y: f64) -> f64 {
    with_capacity!(shape, |N, _R, _C| spline::<f64, N>(shape, raw).inverse(y))
}

/// `∂g/∂θ · δθ` at `b`.
pub fn jvp(shape: SplineShape, raw: &[f64], d_raw: &[f64], b: f64) -> f64 {
    with_capacity!(shape, |N, R, _C| {
        let mut lifted = [Dual::<f64, 1>::constant(0.0); R];
        for (l, (&v, &d)) in lifted.iter_mut().zip(raw.iter().zip(d_raw)) {
            *l = Dual { v, d: [d] };
        }
        spline::<_, N>(shape, &lifted[..raw.len()])
            .forward(Dual::constant(b))
            .0
            .d[0]
    })
}

/// First and second order at `(b, θ)` along the direction `v = (u, δθ)`:
/// `grad = [∂g/∂b, ∂g/∂θ_1 …]` and `hv = [∂(Dg·v)/∂b, ∂(Dg·v)/∂θ_1 …]`,
/// each `1 + P` long, written into the caller's slices (this runs once per
/// sample, layer and coordinate of every batch).
pub fn second_order(
    shape: SplineShape,
    raw: &[f64],
    d_raw: &[f64],
    b: f64,
    u: f64,
    grad: &mut [f64],
    hv: &mut [f64],
) {
    with_capacity!(shape, |N, R, C| second_order_in::<N, R, C>(
        shape, raw, d_raw, b, u, grad, hv
    ));
}

/// [`second_order`] in passes of `C` outer directions, on splines with room
/// for `N` knots and `R` raw outputs.
fn second_order_in<const N: usize, const R: usize, const C: usize>(
    shape: SplineShape,
    raw: &[f64],
    d_raw: &[f64],
    b: f64,
    u: f64,
    grad: &mut [f64],
    hv: &mut [f64],
) {
    type Inner = Dual<f64, 1>;
    let n = 1 + raw.len();
    assert!(grad.len() == n && hv.len() == n, "1 + P outputs");
    let lift = |v: f64, dv: f64, var: usize, c0: usize| -> Dual<Inner, C> {
        let mut o = Dual::constant(Inner { v, d: [dv] });
        if (c0..c0 + C).contains(&var) {
            o.d[var - c0] = Inner::constant(1.0);
        }
        o
    };
    let mut lifted = [Dual::<Inner, C>::constant(Inner::constant(0.0)); R];
    for c0 in (0..n).step_by(C) {
        for (m, (&v, &d)) in raw.iter().zip(d_raw).enumerate() {
            lifted[m] = lift(v, d, 1 + m, c0);
        }
        let y = spline::<_, N>(shape, &lifted[..raw.len()])
            .forward(lift(b, u, 0, c0))
            .0;
        for s in 0..C.min(n - c0) {
            grad[c0 + s] = y.d[s].v;
            hv[c0 + s] = y.d[s].d[0];
        }
    }
}

/// `[∂g/∂b, ∂g/∂θ_1 …]` (first order only).
pub fn gradient(shape: SplineShape, raw: &[f64], b: f64) -> Vec<f64> {
    let n = 1 + raw.len();
    let mut grad = vec![0.0; n];
    with_capacity!(shape, |N, R, C| {
        type D = Dual<f64, C>;
        let mut lifted = [D::constant(0.0); R];
        for c0 in (0..n).step_by(C) {
            for (m, &v) in raw.iter().enumerate() {
                lifted[m] = D::variable(v, (1 + m).wrapping_sub(c0));
            }
            let y = spline::<_, N>(shape, &lifted[..raw.len()])
                .forward(D::variable(b, 0usize.wrapping_sub(c0)))
                .0;
            let m = C.min(n - c0);
            grad[c0..c0 + m].copy_from_slice(&y.d[..m]);
        }
    });
    grad
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn case(seed: u64) -> (SplineShape, Vec<f64>, Vec<f64>) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        // Every capacity of `with_capacity!`, at its edges: one pass up to
        // 8 bins, several above.
        const BINS: [usize; 10] = [2, 3, 4, 5, 8, 9, 16, 17, 31, 32];
        let shape = SplineShape {
            bins: BINS[seed as usize % BINS.len()],
            bound: 2.0,
        };
        let raw = (0..shape.raw_len())
            .map(|_| rng.gen_range(-2.0..2.0))
            .collect();
        let d_raw = (0..shape.raw_len())
            .map(|_| rng.gen_range(-1.0..1.0))
            .collect();
        (shape, raw, d_raw)
    }

    /// `Dg · (u, δθ)` by the plain first-order pass.
    fn directional(shape: SplineShape, raw: &[f64], d_raw: &[f64], b: f64, u: f64) -> f64 {
        let (_, gb) = forward(shape, raw, b);
        gb * u + jvp(shape, raw, d_raw, b)
    }

    #[test]
    fn the_passes_width_does_not_change_a_bit() {
        for seed in 0..10u64 {
            let (shape, raw, d_raw) = case(seed);
            let n = 1 + raw.len();
            for &b in &[-2.5, -0.2, 1.7] {
                let (mut grad, mut hv) = (vec![0.0; n], vec![0.0; n]);
                second_order(shape, &raw, &d_raw, b, 0.7, &mut grad, &mut hv);
                let (mut grad3, mut hv3) = (vec![0.0; n], vec![0.0; n]);
                second_order_in::<{ ncds_embedded::spline::MAX_KNOTS }, 95, 3>(
                    shape, &raw, &d_raw, b, 0.7, &mut grad3, &mut hv3,
                );
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&grad), bits(&grad3), "bins {}", shape.bins);
                assert_eq!(bits(&hv), bits(&hv3), "bins {}", shape.bins);
            }
        }
    }

    #[test]
    fn gradients_and_hessian_products_match_central_differences() {
        for seed in 0..20u64 {
            let (shape, raw, d_raw) = case(seed);
            for &b in &[-2.5, -1.3, -0.2, 0.45, 1.7] {
                let u = 0.7;
                let n = 1 + raw.len();
                let (mut grad, mut hv) = (vec![0.0; n], vec![0.0; n]);
                second_order(shape, &raw, &d_raw, b, u, &mut grad, &mut hv);
                assert_eq!(grad, gradient(shape, &raw, b), "first-order paths agree");
                let h = 1e-6;
                for q in 0..grad.len() {
                    let at = |dq: f64| {
                        let (mut r, mut bb) = (raw.clone(), b);
                        if q == 0 {
                            bb += dq;
                        } else {
                            r[q - 1] += dq;
                        }
                        (
                            forward(shape, &r, bb).0,
                            directional(shape, &r, &d_raw, bb, u),
                        )
                    };
                    let (up, dn) = (at(h), at(-h));
                    let fd_g = (up.0 - dn.0) / (2.0 * h);
                    let fd_hv = (up.1 - dn.1) / (2.0 * h);
                    assert!(
                        (grad[q] - fd_g).abs() < 1e-6,
                        "seed {seed} b {b} q {q}: {} vs {fd_g}",
                        grad[q]
                    );
                    assert!(
                        (hv[q] - fd_hv).abs() < 1e-5 * (1.0 + fd_hv.abs()),
                        "seed {seed} b {b} q {q}: {} vs {fd_hv}",
                        hv[q]
                    );
                }
            }
        }
    }
}
