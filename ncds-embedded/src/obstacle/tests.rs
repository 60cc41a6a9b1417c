use super::*;
use crate::obstacle::MAX_DIM;
use crate::{Dual, TestRng};

fn ellipse(center: [f32; 2], axes: [f32; 2], margin: f32, yaw: f32) -> Obstacle {
    Obstacle::new(&center, &axes, margin, &[0.0, 0.0], yaw).unwrap()
}

fn set(obs: &[Obstacle]) -> ObstacleSet {
    let mut s = ObstacleSet::new();
    for o in obs {
        s.push(*o).unwrap();
    }
    s
}

fn modulated(s: &ObstacleSet, x: &[f64], f: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; x.len()];
    s.modulate(x, f, &mut out).unwrap();
    out
}

fn dot64(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `tests/obstacles/huber_reference.py`: Huber's
/// `obs_avoidance_interpolation_moving` on these ellipses (centre,
/// semi-axes, margin, yaw) with the tail effect, `(obstacles, x, f, ẋ)`.
const HUBER_OBSTACLES: [([f32; 2], [f32; 2], f32, f32); 2] = [
    ([1.0, -0.5], [2.0, 1.0], 0.25, 0.6),
    ([-3.0, 2.0], [0.8, 0.8], 0.0, 0.0),
];
#[allow(clippy::type_complexity)]
const HUBER: [(&[usize], [f64; 2], [f64; 2], [f64; 2]); 6] = [
    (
        &[0],
        [4.0, 1.0],
        [-1.0, -0.2],
        [-0.4665364368169472, 0.24474265042650023],
    ),
    (
        &[0],
        [-1.5, -2.0],
        [0.7, 0.9],
        [-0.03481101390437178, 0.8014547070155665],
    ),
    (
        &[0],
        [1.0, 1.4],
        [0.1, -1.0],
        [0.17759369082821136, -0.1599269841018457],
    ),
    (
        &[0, 1],
        [-1.0, 0.8],
        [1.0, 0.1],
        [0.9567774445561171, 0.5297360550194443],
    ),
    (
        &[0, 1],
        [-2.2, 3.3],
        [0.5, -1.0],
        [0.7902304538232804, -1.010012839767167],
    ),
    (
        &[0, 1],
        [1.6, 1.2],
        [0.0, -1.0],
        [0.7190832286896577, 0.06267412635514213],
    ),
];

#[test]
fn matches_hubers_reference_implementation_without_the_cutoff() {
    for (idx, x, f, want) in HUBER {
        let obs: std::vec::Vec<Obstacle> = idx
            .iter()
            .map(|&i| {
                let (c, a, m, yaw) = HUBER_OBSTACLES[i];
                ellipse(c, a, m, yaw)
            })
            .collect();
        let s = set(&obs).with_cutoff(f32::INFINITY);
        let got = modulated(&s, &x, &f);
        for k in 0..2 {
            // Centres and yaws are stored in f32: 1e-6 relative.
            assert!(
                (got[k] - want[k]).abs() < 1e-6,
                "{idx:?} at {x:?}: {got:?} vs Huber {want:?}"
            );
        }
    }
}

/// A random obstacle in `d` dimensions (a yaw in 2-D) and a random point
/// outside it with `Γ` in (1, 12).
fn random_case(rng: &mut TestRng, d: usize) -> (Obstacle, std::vec::Vec<f64>) {
    let c: std::vec::Vec<f32> = (0..d).map(|_| rng.uniform(-3.0, 3.0)).collect();
    let a: std::vec::Vec<f32> = (0..d).map(|_| rng.uniform(0.3, 2.0)).collect();
    let rotation = match d {
        2 => Rotation::Yaw(rng.uniform(-3.0, 3.0)),
        3 => {
            let q = [0; 4].map(|_| rng.uniform(-1.0, 1.0));
            let n = q.iter().map(|c| c * c).sum::<f32>().sqrt();
            Rotation::Quaternion(q.map(|c| c / n))
        }
        _ => Rotation::None,
    };
    let o = Obstacle::rotated(&c, &a, rng.uniform(0.0, 0.4), &vec![0.0; d], rotation).unwrap();
    loop {
        let x: std::vec::Vec<f64> = (0..d).map(|_| rng.uniform(-12.0, 12.0) as f64).collect();
        let g: f64 = o.gamma(&x[..]);
        if g > 1.01 && g < 12.0 {
            return (o, x);
        }
    }
}

#[test]
fn the_reference_direction_is_scaled_by_one_minus_h_and_the_tangent_space_by_one_plus_h() {
    let mut rng = TestRng::new(5);
    for d in [2, 3, 5] {
        for _ in 0..50 {
            let (o, x) = random_case(&mut rng, d);
            let s = set(&[o]);
            let gamma: f64 = o.gamma(&x[..]);
            let h = strength(gamma, GAMMA_CUTOFF);
            let r: std::vec::Vec<f64> = (0..d).map(|k| x[k] - o.center()[k] as f64).collect();
            let gr = modulated(&s, &x, &r);
            for k in 0..d {
                assert!(
                    (gr[k] - (1.0 - h) * r[k]).abs() < 1e-9 * (1.0 + r[k].abs()),
                    "G r ≠ (1−h) r"
                );
            }
            // A tangent vector: a random vector minus its normal part.
            let mut y = [0.0f64; MAX_DIM];
            o.local(&x, &mut y);
            let mut n = vec![0.0f64; d];
            o.normal(&y[..d], &mut n);
            let v: std::vec::Vec<f64> = (0..d).map(|_| rng.uniform(-1.0, 1.0) as f64).collect();
            let t: std::vec::Vec<f64> = (0..d)
                .map(|k| v[k] - dot64(&v, &n) / dot64(&n, &n) * n[k])
                .collect();
            let gt = modulated(&s, &x, &t);
            for k in 0..d {
                assert!((gt[k] - (1.0 + h) * t[k]).abs() < 1e-9, "G t ≠ (1+h) t");
            }
        }
    }
}

#[test]
fn the_surface_is_impenetrable_with_several_obstacles() {
    // Just outside obstacle 0's margin, with a second obstacle near: the
    // velocity's normal part shrinks with Γ − 1, whatever f.
    let a = ellipse([0.0, 0.0], [2.0, 1.0], 0.2, 0.4);
    let b = ellipse([3.5, 0.5], [1.0, 1.0], 0.0, 0.0);
    let s = set(&[a, b]);
    let mut rng = TestRng::new(9);
    for _ in 0..200 {
        let phi = rng.uniform(0.0, std::f32::consts::TAU) as f64;
        let eps = 1e-5f64;
        // A point at Γ = 1 + eps in a's frame.
        let (c, sn) = (0.4f64.cos(), 0.4f64.sin());
        let (u, v) = (2.2 * phi.cos() * (1.0 + eps), 1.2 * phi.sin() * (1.0 + eps));
        let x = [c * u - sn * v, sn * u + c * v];
        let f = [rng.uniform(-2.0, 2.0) as f64, rng.uniform(-2.0, 2.0) as f64];
        let out = modulated(&s, &x, &f);
        let mut y = [0.0f64; MAX_DIM];
        a.local(&x, &mut y);
        let mut n = [0.0f64; 2];
        a.normal(&y[..2], &mut n);
        let nn = dot64(&n, &n).sqrt();
        let normal_speed = dot64(&out, &n) / nn;
        assert!(
            normal_speed.abs() < 1e-3 * (1.0 + dot64(&f, &f).sqrt()),
            "normal speed {normal_speed} at {x:?}"
        );
        assert!(out.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn beyond_the_cutoff_f_is_returned_unchanged_and_the_fade_is_continuous() {
    let o = ellipse([1.0, 2.0], [1.0, 0.5], 0.1, 0.3);
    let s = set(&[o]);
    let f = [0.3f32, -1.7];
    // Along a ray: Γ crosses the cutoff.
    let dir = [0.6f32, 0.8];
    let point = |t: f32| [1.0 + t * dir[0], 2.0 + t * dir[1]];
    let mut out = [0.0f32; 2];
    let far = point(40.0);
    assert!(o.gamma(&far[..]) > GAMMA_CUTOFF);
    s.modulate(&far, &f, &mut out).unwrap();
    assert_eq!(out, f, "no modulation beyond the cutoff");
    // Find the crossing and compare both sides.
    let (mut lo, mut hi) = (0.5f64, 40.0f64);
    let at = |t: f64| {
        let x = [1.0 + t * 0.6, 2.0 + t * 0.8];
        (o.gamma(&x[..]), x)
    };
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if at(mid).0 < GAMMA_CUTOFF as f64 {
            lo = mid
        } else {
            hi = mid
        }
    }
    let fd = [0.3f64, -1.7];
    let (inside, outside) = (
        modulated(&s, &at(lo - 1e-6).1, &fd),
        modulated(&s, &at(hi + 1e-6).1, &fd),
    );
    for k in 0..2 {
        assert!(
            (inside[k] - outside[k]).abs() < 1e-5,
            "jump at the cutoff: {inside:?} vs {outside:?}"
        );
    }
}

#[test]
fn a_state_inside_is_pushed_out_never_nan() {
    let o = ellipse([0.0, 0.0], [2.0, 1.0], 0.5, 0.7);
    let s = set(&[o, ellipse([5.0, 5.0], [1.0, 1.0], 0.0, 0.0)]);
    let mut rng = TestRng::new(3);
    for i in 0..300 {
        let x = [rng.uniform(-2.5, 2.5), rng.uniform(-2.5, 2.5)];
        if o.gamma(&x[..]) > 1.0 {
            continue;
        }
        let f = if i % 3 == 0 {
            [0.0, 0.0]
        } else {
            [rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)]
        };
        let mut out = [0.0f32; 2];
        s.modulate(&x, &f, &mut out).unwrap();
        assert!(out.iter().all(|v| v.is_finite()), "NaN inside at {x:?}");
        let speed = (f[0] * f[0] + f[1] * f[1]).sqrt();
        // dΓ/dt along the output: positive unless f is zero.
        let radial = out[0] * x[0] + out[1] * x[1];
        if speed > 0.0 {
            assert!(radial > 0.0, "not pushed out at {x:?}: {out:?}");
        } else {
            assert_eq!(out, [0.0, 0.0]);
        }
    }
    // The centre itself.
    let mut out = [0.0f32; 2];
    s.modulate(&[0.0, 0.0], &[1.0, 0.0], &mut out).unwrap();
    assert!(out.iter().all(|v| v.is_finite()) && (out[0] * out[0] + out[1] * out[1]) > 0.5);
    // Duals at the centre: finite primal.
    let xd = [Dual::<f32, 2>::variable(0.0, 0), Dual::variable(0.0, 1)];
    let fd = [Dual::constant(1.0), Dual::constant(0.0)];
    let mut od = [Dual::constant(0.0); 2];
    s.modulate(&xd, &fd, &mut od).unwrap();
    assert!(od.iter().all(|v| v.v.is_finite()));
}

#[test]
fn a_moving_obstacle_modulates_the_velocity_relative_to_it() {
    let o = Obstacle::new(&[0.0, 0.0], &[1.0, 1.0], 0.0, &[0.5, -0.25], 0.0).unwrap();
    let s = set(&[o]);
    let mut rng = TestRng::new(2);
    for _ in 0..100 {
        let x = [rng.uniform(-4.0, 4.0) as f64, rng.uniform(-4.0, 4.0) as f64];
        if o.gamma(&x[..]) <= 1.01 {
            continue;
        }
        // Moving with the obstacle: nothing to avoid.
        let out = modulated(&s, &x, &[0.5, -0.25]);
        let gamma: f64 = o.gamma(&x[..]);
        let h = strength(gamma, GAMMA_CUTOFF);
        let v_obs = [0.5 * h, -0.25 * h];
        // ẋ = G (f − h v) + h v with f = v: G applied to (1 − h) v.
        let rel = [(1.0 - h) * 0.5, (1.0 - h) * -0.25];
        let static_set =
            set(&[Obstacle::new(&[0.0, 0.0], &[1.0, 1.0], 0.0, &[0.0, 0.0], 0.0).unwrap()]);
        let g = modulated(&static_set, &x, &rel);
        for k in 0..2 {
            assert!((out[k] - (g[k] + v_obs[k])).abs() < 1e-12);
        }
    }
}

fn linear_field<T: Real>(x: &[T]) -> std::vec::Vec<T> {
    // f(x) = −A x with a non-symmetric A: points at the target through the obstacles.
    let (a, b) = (x[0], x[1 % x.len()]);
    x.iter()
        .enumerate()
        .map(|(k, &v)| -(v.scale(1.0 + 0.1 * k as f32)) + (a - b).scale(0.3))
        .collect()
}

#[test]
fn the_dual_jacobian_matches_finite_differences() {
    let mut rng = TestRng::new(11);
    for d in [2, 3] {
        for _ in 0..40 {
            let (o, x) = random_case(&mut rng, d);
            let o2 = random_case(&mut rng, d).0;
            let s = set(&[o, o2]);
            if o2.gamma(&x[..]) <= 1.01 {
                continue;
            }
            let xd: std::vec::Vec<Dual<f64, 3>> = (0..d).map(|k| Dual::variable(x[k], k)).collect();
            let fd = linear_field(&xd);
            let mut od = vec![Dual::constant(0.0); d];
            s.modulate(&xd, &fd, &mut od).unwrap();
            for k in 0..d {
                let h = 1e-6;
                let mut xp = x.clone();
                let mut xm = x.clone();
                xp[k] += h;
                xm[k] -= h;
                let (op, om) = (
                    modulated(&s, &xp, &linear_field(&xp)),
                    modulated(&s, &xm, &linear_field(&xm)),
                );
                for i in 0..d {
                    let num = (op[i] - om[i]) / (2.0 * h);
                    let tol = 1e-5 * (1.0 + num.abs());
                    assert!(
                        (od[i].d[k] - num).abs() < tol,
                        "∂ẋ{i}/∂x{k}: dual {} vs fd {num} at {x:?}",
                        od[i].d[k]
                    );
                }
            }
        }
    }
}

#[test]
fn f32_matches_f64() {
    let mut rng = TestRng::new(17);
    for d in [2, 3, 7] {
        for _ in 0..50 {
            let (o, x) = random_case(&mut rng, d);
            let o2 = random_case(&mut rng, d).0;
            let s = set(&[o, o2]);
            let f = linear_field(&x);
            let want = modulated(&s, &x, &f);
            let xf: std::vec::Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let ff: std::vec::Vec<f32> = f.iter().map(|&v| v as f32).collect();
            let mut got = vec![0.0f32; d];
            s.modulate(&xf, &ff, &mut got).unwrap();
            let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for k in 0..d {
                assert!(
                    (got[k] as f64 - want[k]).abs() < 1e-4 * scale,
                    "{got:?} vs {want:?}"
                );
            }
        }
    }
}

#[test]
fn descriptions_and_the_table_refuse_bad_input() {
    use ObstacleError::*;
    let z = [0.0f32; 2];
    assert_eq!(
        Obstacle::new(&[0.0], &[1.0, 1.0], 0.0, &z, 0.0),
        Err(Dimension)
    );
    assert_eq!(Obstacle::new(&[], &[], 0.0, &[], 0.0), Err(Dimension));
    assert_eq!(
        Obstacle::new(&[f32::NAN, 0.0], &[1.0, 1.0], 0.0, &z, 0.0),
        Err(NonFinite)
    );
    assert_eq!(Obstacle::new(&z, &[1.0, 0.0], 0.0, &z, 0.0), Err(Axis));
    assert_eq!(Obstacle::new(&z, &[1.0, 1.0], -0.1, &z, 0.0), Err(Margin));
    assert_eq!(
        Obstacle::new(&[0.0; 3], &[1.0; 3], 0.0, &[0.0; 3], 0.5),
        Err(Yaw)
    );
    let o = ellipse([0.0, 0.0], [1.0, 1.0], 0.0, 0.0);
    let mut s = ObstacleSet::new();
    for id in 0..MAX_OBSTACLES as u8 {
        s.insert(id * 3, o).unwrap();
    }
    assert_eq!(s.insert(200, o), Err(Full));
    s.insert(3, ellipse([1.0, 1.0], [1.0, 1.0], 0.0, 0.0))
        .unwrap(); // replaces
    assert_eq!(s.len(), MAX_OBSTACLES);
    assert_eq!(s.get(3).unwrap().center(), &[1.0, 1.0]);
    assert_eq!(s.remove(4), Err(Unknown));
    s.remove(3).unwrap();
    assert_eq!(s.push(o), Ok(1));
    let three = Obstacle::new(&[0.0; 3], &[1.0; 3], 0.0, &[0.0; 3], 0.0).unwrap();
    assert_eq!(s.insert(100, three), Err(Dimension));
    assert_eq!(s.set_motion(100, &z, &z), Err(Unknown));
    assert_eq!(s.set_motion(0, &[f32::INFINITY, 0.0], &z), Err(NonFinite));
    let mut out = [0.0f32; 3];
    assert_eq!(s.modulate(&[0.0; 3], &[0.0; 3], &mut out), Err(Dimension));
}

#[test]
fn a_rotated_ellipsoid_has_gamma_one_on_its_turned_surface() {
    // Semi-axes (3, 1, 0.5) turned by 90° about z: the long axis along y.
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let o = Obstacle::rotated(
        &[1.0, 2.0, 3.0],
        &[3.0, 1.0, 0.5],
        0.0,
        &[0.0; 3],
        Rotation::Quaternion([h, 0.0, 0.0, h]),
    )
    .unwrap();
    let r = o.rotation();
    assert!(
        (r[1][0] - 1.0).abs() < 1e-6 && r[0][0].abs() < 1e-6,
        "{r:?}"
    );
    for (p, want) in [
        ([1.0f64, 5.0, 3.0], 1.0),
        ([2.0, 2.0, 3.0], 1.0),
        ([1.0, 2.0, 3.5], 1.0),
        ([4.0, 2.0, 3.0], 3.0),
    ] {
        let g: f64 = o.gamma(&p[..]);
        // The last point is 3 short axes out along x: 1 + 2/ℓ with ℓ = (3·1·0.5)^(1/3).
        let want = if want == 3.0 {
            1.0 + 2.0 / 1.5f64.cbrt()
        } else {
            want
        };
        assert!((g - want).abs() < 1e-5, "{p:?}: Γ {g}, want {want}");
    }
    use ObstacleError as E;
    let z = [0.0f32; 3];
    for (q, want) in [
        ([0.5, 0.0, 0.0, 0.0], E::Rotation),
        ([f32::NAN, 0.0, 0.0, 1.0], E::NonFinite),
    ] {
        assert_eq!(
            Obstacle::rotated(&z, &[1.0; 3], 0.0, &z, Rotation::Quaternion(q)),
            Err(want),
            "{q:?}"
        );
    }
    assert_eq!(
        Obstacle::rotated(
            &[0.0; 2],
            &[1.0; 2],
            0.0,
            &[0.0; 2],
            Rotation::Quaternion([1.0, 0.0, 0.0, 0.0])
        ),
        Err(E::Rotation)
    );
    assert_eq!(
        Obstacle::rotated(&z, &[1.0; 3], 0.0, &z, Rotation::Yaw(0.3)),
        Err(E::Yaw)
    );
}

#[test]
fn the_smallest_gamma_at_a_nan_state_is_nan() {
    let s = set(&[
        ellipse([0.0, 0.0], [1.0, 1.0], 0.1, 0.0),
        ellipse([5.0, 0.0], [1.0, 2.0], 0.0, 0.3),
    ]);
    assert!(s.min_gamma(&[2.5, 0.0]) > 1.0);
    assert!(s.min_gamma_without_margin(&[0.5, 0.0]) < 1.0);
    for x in [[f32::NAN, 0.0], [0.0, f32::NAN]] {
        assert!(s.min_gamma(&x).is_nan(), "{x:?}: {}", s.min_gamma(&x));
        assert!(s.min_gamma_without_margin(&x).is_nan(), "{x:?}");
    }
    assert_eq!(
        ObstacleSet::new().min_gamma(&[f32::NAN, 0.0]),
        f32::INFINITY
    );
}
