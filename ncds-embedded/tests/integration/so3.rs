//! `Exp`/`Log` on SO(3) from the identity to near `π`, in `f32` and `f64`:
//! round trips within stated bounds, no NaN, the quaternion sign, the right
//! Jacobian against finite differences of `Exp`, and the ball squash.

use nalgebra::{RealField, Rotation3, UnitQuaternion, Vector3};
use ncds_embedded::so3::{
    canonical, exp, exp_matrix, geodesic, log, log_matrix, right_jacobian, right_jacobian_inv,
    BallSquash,
};
use std::f64::consts::PI;

/// Deterministic unit axes (a fixed LCG; no dependency).
fn axes(n: usize) -> Vec<Vector3<f64>> {
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    (0..n)
        .map(|_| loop {
            let v = Vector3::new(next(), next(), next());
            if v.norm() > 0.1 && v.norm() <= 1.0 {
                break v.normalize();
            }
        })
        .collect()
}

/// Angles from 1e-7 to π − 1e-4, log-spaced, plus a few near π.
fn angles() -> Vec<f64> {
    let mut a: Vec<f64> = (0..=56)
        .map(|k| 1e-7 * (PI / 1e-7).powf(k as f64 / 56.0))
        .filter(|&t| t <= PI - 1e-4)
        .collect();
    a.extend([PI - 1e-2, PI - 1e-3, PI - 1e-4, 0.0999, 0.1, 0.1001]);
    a
}

fn cast<T: RealField + Copy + ncds_embedded::so3::Libm>(v: &Vector3<f64>) -> Vector3<T> {
    v.map(nalgebra::convert)
}

/// The worst `‖Log(Exp(r)) − r‖ / max(θ, 1e-30)` (relative) and the worst
/// entry of `Exp(Log(R)) − R`, over the angles and axes, in `T`; panics on NaN.
fn round_trip_errors<T: RealField + Copy + ncds_embedded::so3::Libm>() -> (f64, f64, f64) {
    let (mut rel, mut abs, mut mat) = (0.0f64, 0.0f64, 0.0f64);
    for th in angles() {
        for axis in axes(24) {
            let r64 = axis * th;
            let r: Vector3<T> = cast(&r64);
            let q = exp(&r);
            let back = log(&q);
            let back_m = log_matrix(&exp_matrix(&r));
            for b in [back, back_m] {
                let b: Vector3<f64> = b.map(|x| nalgebra::try_convert(x).unwrap());
                assert!(b.iter().all(|x| x.is_finite()), "NaN at θ = {th}");
                let e = (b - cast::<f64>(&r.map(|x| nalgebra::try_convert(x).unwrap()))).norm();
                rel = rel.max(e / th);
                abs = abs.max(e);
            }
            let rot: Rotation3<T> = exp_matrix(&r);
            let again = exp_matrix(&log_matrix(&rot));
            let d = (again.matrix() - rot.matrix()).abs().max();
            mat = mat.max(nalgebra::try_convert(d).unwrap());
        }
    }
    (rel, abs, mat)
}

#[test]
fn log_exp_round_trips_within_the_stated_bounds_from_the_identity_to_near_pi() {
    let (rel, abs, mat) = round_trip_errors::<f64>();
    eprintln!(
        "f64: |Log(Exp(r)) - r| <= {rel:.2e} θ (abs {abs:.2e}); |Exp(Log(R)) - R| <= {mat:.2e}"
    );
    // f64: about 2 ε relative at every angle.
    assert!(rel <= 6e-16 && mat <= 1e-15, "f64: {rel:e} {mat:e}");
    let (rel, abs, mat) = round_trip_errors::<f32>();
    eprintln!(
        "f32: |Log(Exp(r)) - r| <= {rel:.2e} θ (abs {abs:.2e}); |Exp(Log(R)) - R| <= {mat:.2e}"
    );
    // f32 relative error ~ a few ε (1.2e-7) at every angle.
    assert!(rel <= 5e-7 && mat <= 5e-7, "f32: {rel:e} {mat:e}");
}

#[test]
fn the_identity_pi_and_the_quaternion_sign_are_exact_and_never_nan() {
    assert_eq!(log(&UnitQuaternion::<f32>::identity()), Vector3::zeros());
    assert_eq!(exp(&Vector3::<f32>::zeros()), UnitQuaternion::identity());
    assert_eq!(
        right_jacobian(&Vector3::<f64>::zeros()),
        nalgebra::Matrix3::identity()
    );
    for axis in axes(12) {
        // Exactly π, either sign of the quaternion: angle π, no NaN.
        let q = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
            0.0f32,
            axis.x as f32,
            axis.y as f32,
            axis.z as f32,
        ));
        for q in [q, UnitQuaternion::new_unchecked(-q.into_inner())] {
            let r = log(&q);
            assert!((r.norm() - std::f32::consts::PI).abs() <= 1e-6, "{r:?}");
        }
        // q and −q have one Log (the canonical sign has w ≥ 0).
        let r = axis * 2.0;
        let q = exp(&r);
        let minus = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!(canonical(&minus).w >= 0.0);
        assert!((log(&minus) - log(&q)).norm() <= 1e-15);
        // Beyond π the rotation vector wraps to the short way round.
        let long = axis * (PI + 0.5);
        assert!((log(&exp(&long)).norm() - (PI - 0.5)).abs() <= 1e-14);
        assert!((geodesic(&exp(&(axis * 0.3)), &exp(&(axis * 1.0))) - 0.7).abs() <= 1e-15);
    }
}

/// `Exp(r)⁻¹ Exp(r + h δ)` is `Exp(h J_r(r) δ)` to first order: central
/// differences of `Log` of it against `J_r δ`, and `J_r⁻¹ J_r = I`.
#[test]
fn right_jacobian_matches_finite_differences_of_exp_and_its_inverse_inverts_it() {
    let h = 1e-6;
    for th in angles()
        .into_iter()
        .filter(|t| (1e-6..=PI - 1e-2).contains(t))
    {
        for (axis, dir) in axes(6).into_iter().zip(axes(7).into_iter().skip(1)) {
            let r = axis * th;
            let q = exp(&r);
            let fd = (log(&(q.inverse() * exp(&(r + dir * h))))
                - log(&(q.inverse() * exp(&(r - dir * h)))))
                / (2.0 * h);
            let jd = right_jacobian(&r) * dir;
            assert!(
                (fd - jd).norm() <= 2e-9,
                "θ = {th}: fd {fd:?} vs J_r δ {jd:?}"
            );
        }
    }
    for th in angles() {
        for axis in axes(6) {
            let r = axis * th;
            let e = (right_jacobian_inv(&r) * right_jacobian(&r) - nalgebra::Matrix3::identity())
                .abs()
                .max();
            assert!(e <= 1e-12, "f64 θ = {th}: {e:e}");
            let r32: Vector3<f32> = cast(&r);
            let e32 = (right_jacobian_inv(&r32) * right_jacobian(&r32)
                - nalgebra::Matrix3::identity())
            .abs()
            .max();
            assert!(e32 <= 2e-5, "f32 θ = {th}: {e32:e}");
        }
    }
}

#[test]
fn the_ball_squash_is_smooth_injective_inside_the_ball_and_inverts() {
    let ball = BallSquash { radius: 0.95 * PI };
    for axis in axes(10) {
        let mut last = -1.0;
        for k in 0..200 {
            let t = 1e-8 * (1e9f64).powf(k as f64 / 199.0);
            let u = axis * t;
            let r = ball.squash(&u);
            assert!(
                r.norm() < ball.radius && r.norm() > last,
                "|u| = {t}: monotone, inside"
            );
            last = r.norm();
            if t <= 8.0 {
                let back = ball.unsquash(&r, 1.0 - 1e-12);
                assert!(
                    (back - u).norm() <= 1e-9 * t.max(1.0) * t.exp2(),
                    "|u| = {t}: {back:?}"
                );
            }
            // Jacobian against central differences.
            let h = 1e-6 * t.max(1e-3);
            for dir in axes(3) {
                let fd = (ball.squash(&(u + dir * h)) - ball.squash(&(u - dir * h))) / (2.0 * h);
                let j = ball.jacobian(&u) * dir;
                assert!((fd - j).norm() <= 1e-7, "|u| = {t}: {fd:?} vs {j:?}");
            }
        }
    }
    // At the identity the squash is ρ·u to first order.
    assert_eq!(
        ball.jacobian(&Vector3::zeros()),
        nalgebra::Matrix3::identity() * ball.radius
    );
    // f32's tanh saturates: the image is then exactly on radius ρ < π, never past it.
    let b32 = BallSquash {
        radius: 0.95 * std::f32::consts::PI,
    };
    let far = b32.squash(&Vector3::new(30.0f32, -4.0, 2.0));
    assert!(far.norm() <= b32.radius * (1.0 + 1e-6) && far.norm() < std::f32::consts::PI);
    // A rotation beyond the ball (up to 180°) unsquashes to a finite point.
    for th in [0.95 * PI, 0.99 * PI, PI] {
        let u = ball.unsquash(&(axes(1)[0] * th), 1.0 - 1e-6);
        assert!(
            u.iter().all(|x| x.is_finite()) && u.norm() > 7.0,
            "θ = {th}: {u:?}"
        );
        let u32 = b32.unsquash(&cast::<f32>(&(axes(1)[0] * th)), 1.0 - 1e-6);
        assert!(u32.iter().all(|x| x.is_finite()), "f32 θ = {th}: {u32:?}");
    }
}
