//! Fixed-node Gauss–Legendre quadrature on `[0, 1]`.
//!
//! A Q-node rule integrates polynomials of degree `2Q - 1` exactly, has
//! positive weights (so every convergence proof that holds for the integral
//! holds for the sum), and costs the same on every call.

/// The largest supported number of nodes.
pub const MAX_NODES: usize = 32;

/// Nodes `t_i ∈ (0, 1)` and weights `w_i > 0` (summing to 1) of a rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussLegendre {
    /// Number of nodes in use.
    pub len: usize,
    /// Nodes on `[0, 1]`, ascending; entries past `len` are zero.
    pub nodes: [f64; MAX_NODES],
    /// Weights; entries past `len` are zero.
    pub weights: [f64; MAX_NODES],
}

impl GaussLegendre {
    /// The `q`-node rule on `[0, 1]`, computed by Newton's method on the
    /// Legendre polynomial (a fixed 100 iterations at most, converging to f64
    /// precision in < 10). Returns `None` unless `1 <= q <= MAX_NODES`.
    pub fn new(q: usize) -> Option<Self> {
        if !(1..=MAX_NODES).contains(&q) {
            return None;
        }
        let mut nodes = [0.0; MAX_NODES];
        let mut weights = [0.0; MAX_NODES];
        let n = q as f64;
        for i in 0..q {
            // Initial guess for the i-th root on [-1, 1] (descending).
            let mut x = libm::cos(core::f64::consts::PI * (i as f64 + 0.75) / (n + 0.5));
            let mut dp = 1.0;
            for _ in 0..100 {
                let (p, d) = legendre(q, x);
                dp = d;
                let dx = p / d;
                x -= dx;
                if libm::fabs(dx) < 1e-16 {
                    let (_, d) = legendre(q, x);
                    dp = d;
                    break;
                }
            }
            let w = 2.0 / ((1.0 - x * x) * dp * dp);
            // Map to [0, 1], ascending.
            nodes[q - 1 - i] = 0.5 * (x + 1.0);
            weights[q - 1 - i] = 0.5 * w;
        }
        Some(Self {
            len: q,
            nodes,
            weights,
        })
    }

    /// `∫₀¹ f(t) dt` by this rule.
    pub fn integrate(&self, f: impl Fn(f64) -> f64) -> f64 {
        (0..self.len)
            .map(|i| self.weights[i] * f(self.nodes[i]))
            .sum()
    }
}

/// `P_n(x)` and `P_n'(x)` by the three-term recurrence.
fn legendre(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    for k in 2..=n {
        let k = k as f64;
        let p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
        p0 = p1;
        p1 = p2;
    }
    if n == 0 {
        return (1.0, 0.0);
    }
    let d = n as f64 * (x * p1 - p0) / (x * x - 1.0);
    (p1, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_on_polynomials_of_degree_2q_minus_1() {
        for q in 1..=MAX_NODES {
            let rule = GaussLegendre::new(q).unwrap();
            for deg in 0..=(2 * q - 1) {
                let got = rule.integrate(|t| libm::pow(t, deg as f64) * (deg as f64 + 1.0));
                assert!((got - 1.0).abs() < 1e-12, "q={q} deg={deg}: {got}");
            }
            // Degree 2q is not exact: the rule is exactly as strong as claimed
            // (its error, (q!)^4/((2q)!)^2, drops below f64 resolution past q = 10).
            if q > 10 {
                continue;
            }
            let d = 2 * q;
            let got = rule.integrate(|t| libm::pow(t, d as f64) * (d as f64 + 1.0));
            assert!(
                (got - 1.0).abs() > 1e-14,
                "q={q} unexpectedly exact at degree {d}"
            );
        }
    }

    #[test]
    fn nodes_inside_and_weights_positive() {
        for q in 1..=MAX_NODES {
            let r = GaussLegendre::new(q).unwrap();
            let s: f64 = r.weights[..q].iter().sum();
            assert!((s - 1.0).abs() < 1e-13);
            for i in 0..q {
                assert!(r.nodes[i] > 0.0 && r.nodes[i] < 1.0 && r.weights[i] > 0.0);
                if i > 0 {
                    assert!(r.nodes[i] > r.nodes[i - 1]);
                }
            }
        }
        assert!(GaussLegendre::new(0).is_none());
        assert!(GaussLegendre::new(MAX_NODES + 1).is_none());
    }
}
