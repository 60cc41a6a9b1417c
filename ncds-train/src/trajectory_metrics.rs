//! Distances between two trajectories (sequences of states): the NCDS
//! paper's DTWD, the RMSE at matched time and the discrete Fréchet
//! distance the newer stable-DS benchmarks report.

use crate::data::dist;

/// Dynamic-time-warping distance as the NCDS paper's code computes it: for
/// each point of one trajectory the distance to the nearest point of the
/// other, summed both ways. Returns `(sum, per_point)`, where `per_point`
/// divides each direction's sum by its own length.
pub fn dtwd(a: &[Vec<f64>], b: &[Vec<f64>]) -> (f64, f64) {
    let one_way = |p: &[Vec<f64>], q: &[Vec<f64>]| -> f64 {
        p.iter()
            .map(|x| q.iter().map(|y| dist(x, y)).fold(f64::INFINITY, f64::min))
            .sum()
    };
    let (ab, ba) = (one_way(a, b), one_way(b, a));
    (ab + ba, ab / a.len() as f64 + ba / b.len() as f64)
}

/// Root-mean-square distance of points at the same index (the same time
/// when both are sampled at the same instants), over the shorter length;
/// `NaN` if either is empty.
pub fn rmse_matched(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let n = a.len().min(b.len());
    if n == 0 {
        return f64::NAN;
    }
    let sq: f64 = a.iter().zip(b).map(|(x, y)| dist(x, y).powi(2)).sum();
    (sq / n as f64).sqrt()
}

/// The discrete Fréchet distance (Eiter & Mannila 1994): the smallest
/// leash with which two walkers, each stepping forward along its own
/// trajectory (or waiting), cover both from start to end. `O(len(a) ·
/// len(b))` time, `O(len(b))` memory; `NaN` if either is empty.
pub fn discrete_frechet(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::NAN;
    }
    // row[j] = coupling distance of a[..=i] and b[..=j].
    let mut row = vec![0.0f64; b.len()];
    for (i, x) in a.iter().enumerate() {
        let mut diag = 0.0; // the previous row's value at j − 1
        for (j, y) in b.iter().enumerate() {
            let d = dist(x, y);
            let up = row[j];
            let best = match (i, j) {
                (0, 0) => 0.0,
                (0, _) => row[j - 1],
                (_, 0) => up,
                _ => up.min(row[j - 1]).min(diag),
            };
            diag = up;
            row[j] = crate::eval::max_or_nan(best, d);
        }
    }
    row[b.len() - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, y: f64) -> Vec<Vec<f64>> {
        (0..n).map(|i| vec![i as f64, y]).collect()
    }

    #[test]
    fn parallel_lines_are_their_offset_apart_by_every_measure() {
        let (a, b) = (line(11, 0.0), line(11, 3.0));
        assert!((rmse_matched(&a, &b) - 3.0).abs() < 1e-12);
        assert!((discrete_frechet(&a, &b) - 3.0).abs() < 1e-12);
        let (sum, per_point) = dtwd(&a, &b);
        assert!((sum - 66.0).abs() < 1e-12 && (per_point - 6.0).abs() < 1e-12);
        for f in [rmse_matched, discrete_frechet] {
            assert_eq!(f(&a, &a), 0.0);
        }
    }

    #[test]
    fn frechet_follows_the_order_of_the_points_where_dtwd_does_not() {
        // The same points walked backwards: DTWD sees no difference, the
        // walkers must start 10 apart.
        let a = line(11, 0.0);
        let mut back = a.clone();
        back.reverse();
        assert_eq!(dtwd(&a, &back).0, 0.0);
        assert!((discrete_frechet(&a, &back) - 10.0).abs() < 1e-12);
        // A trajectory that waits (repeats points) is as close as ever.
        let slow: Vec<Vec<f64>> = a.iter().flat_map(|p| [p.clone(), p.clone()]).collect();
        assert_eq!(discrete_frechet(&a, &slow), 0.0);
        // But matched in time it lags.
        assert!(rmse_matched(&a, &slow) > 1.0);
    }

    #[test]
    fn frechet_is_the_bottleneck_of_a_detour() {
        // b leaves the line for one point at height 4: the leash must reach it.
        let a = line(5, 0.0);
        let mut b = line(5, 0.0);
        b[2][1] = 4.0;
        assert!((discrete_frechet(&a, &b) - 4.0).abs() < 1e-12);
        assert!((rmse_matched(&a, &b) - (16.0f64 / 5.0).sqrt()).abs() < 1e-12);
        assert!(discrete_frechet(&a, &[]).is_nan() && rmse_matched(&[], &b).is_nan());
    }

    #[test]
    fn frechet_matches_the_recursive_definition_on_random_curves() {
        // The textbook memoized recursion, on small random curves.
        fn reference(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
            let mut ca = vec![vec![-1.0; b.len()]; a.len()];
            fn c(i: usize, j: usize, a: &[Vec<f64>], b: &[Vec<f64>], m: &mut Vec<Vec<f64>>) -> f64 {
                if m[i][j] >= 0.0 {
                    return m[i][j];
                }
                let d = dist(&a[i], &b[j]);
                let v = match (i, j) {
                    (0, 0) => d,
                    (0, _) => c(0, j - 1, a, b, m).max(d),
                    (_, 0) => c(i - 1, 0, a, b, m).max(d),
                    _ => c(i - 1, j, a, b, m)
                        .min(c(i - 1, j - 1, a, b, m))
                        .min(c(i, j - 1, a, b, m))
                        .max(d),
                };
                m[i][j] = v;
                v
            }
            c(a.len() - 1, b.len() - 1, a, b, &mut ca)
        }
        let mut seed = 7u64;
        let mut r = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..50 {
            let (n, m) = (1 + (r() * 9.0) as usize, 1 + (r() * 9.0) as usize);
            let a: Vec<Vec<f64>> = (0..n).map(|_| vec![r(), r()]).collect();
            let b: Vec<Vec<f64>> = (0..m).map(|_| vec![r(), r()]).collect();
            assert!((discrete_frechet(&a, &b) - reference(&a, &b)).abs() < 1e-15);
        }
    }
}
