//! Rotations for pose models: `Exp`/`Log` between rotation vectors
//! (`so(3)`, axis × angle), unit quaternions and rotation matrices, the
//! right Jacobian of `Exp` and its inverse, and a smooth injective squash of
//! `R³` into a ball inside the `π`-ball where `Exp` is injective.
//!
//! Conventions: a unit quaternion `q = (w, v)` and `−q` are one rotation;
//! [`canonical`] picks `w ≥ 0` (angle in `[0, π]`), and [`log`] works on it.
//! `Exp(r)` rotates by `‖r‖` about `r/‖r‖`. The right Jacobian `J_r(r)`
//! maps a rate of the rotation vector to the body-frame angular velocity
//! of `q = q₀ ⊗ Exp(r)`: `ω = J_r(r) ṙ`, with `q̇ = ½ q ⊗ (0, ω)`.
//!
//! Accuracy is the requirement, from the identity (the target) to near
//! `π`: no formula here subtracts nearly equal numbers. The angle comes
//! from `atan2`, never `acos`; `1 − cos θ` is `2 sin²(θ/2)`; the remaining
//! cancelling coefficients switch to their Taylor series below
//! [`SERIES_BELOW`]. Generic over `f32` and `f64` through `nalgebra`.

use nalgebra::{Matrix3, Quaternion, RealField, Rotation3, UnitQuaternion, Vector3};

/// Below this angle (rad) the cancelling coefficients of
/// [`right_jacobian`], [`right_jacobian_inv`] and [`BallSquash::jacobian`]
/// use their Taylor series (five terms: truncation below 1e-18 at 0.1 rad);
/// above it the closed forms lose at most `ε/θ²` relative, ≈ 1e-5 in
/// `f32` at 0.1 rad, on a term of size `θ²`.
pub const SERIES_BELOW: f64 = 0.1;

fn c<T: RealField + Copy>(x: f64) -> T {
    nalgebra::convert(x)
}

/// The transcendental functions this module uses, from `libm` on every
/// target: nalgebra's own methods call the platform's (glibc) on the host
/// and `libm` on the MCU, whose last bits differ, and the host tools must
/// answer what the MCU answers bit for bit. Arithmetic and `sqrt` are
/// IEEE-exact everywhere, so nalgebra's norms and products need no
/// replacing.
pub trait Libm: Copy {
    /// `sin`.
    fn lsin(self) -> Self;
    /// `cos`.
    fn lcos(self) -> Self;
    /// `atan2(self, x)`.
    fn latan2(self, x: Self) -> Self;
    /// `tanh`.
    fn ltanh(self) -> Self;
    /// `atanh`.
    fn latanh(self) -> Self;
}

impl Libm for f32 {
    fn lsin(self) -> Self {
        libm::sinf(self)
    }
    fn lcos(self) -> Self {
        libm::cosf(self)
    }
    fn latan2(self, x: Self) -> Self {
        libm::atan2f(self, x)
    }
    fn ltanh(self) -> Self {
        libm::tanhf(self)
    }
    fn latanh(self) -> Self {
        libm::atanhf(self)
    }
}

impl Libm for f64 {
    fn lsin(self) -> Self {
        libm::sin(self)
    }
    fn lcos(self) -> Self {
        libm::cos(self)
    }
    fn latan2(self, x: Self) -> Self {
        libm::atan2(self, x)
    }
    fn ltanh(self) -> Self {
        libm::tanh(self)
    }
    fn latanh(self) -> Self {
        libm::atanh(self)
    }
}

/// The skew matrix `[r]×` with `[r]× v = r × v`.
pub fn hat<T: RealField + Copy + Libm>(r: &Vector3<T>) -> Matrix3<T> {
    Matrix3::new(
        T::zero(),
        -r.z,
        r.y,
        r.z,
        T::zero(),
        -r.x,
        -r.y,
        r.x,
        T::zero(),
    )
}

/// `q` or `−q`, whichever has `w ≥ 0`: the representative whose angle is
/// in `[0, π]`, which [`log`] needs.
pub fn canonical<T: RealField + Copy + Libm>(q: &UnitQuaternion<T>) -> UnitQuaternion<T> {
    if q.w < T::zero() {
        UnitQuaternion::new_unchecked(-q.into_inner())
    } else {
        *q
    }
}

/// `sin(x)/x`, exact at 0.
fn sinc<T: RealField + Copy + Libm>(x: T) -> T {
    if x.abs() < c(1e-4) {
        // 1 − x²/6: the next term, x⁴/120, is below f64 rounding here.
        T::one() - x * x / c(6.0)
    } else {
        x.lsin() / x
    }
}

/// `Exp(r)` as a unit quaternion: `(cos(θ/2), sin(θ/2) r/θ)`, `θ = ‖r‖`.
pub fn exp<T: RealField + Copy + Libm>(r: &Vector3<T>) -> UnitQuaternion<T> {
    let half = r.norm() / c(2.0);
    let k = sinc(half) / c(2.0);
    UnitQuaternion::new_unchecked(Quaternion::new(half.lcos(), k * r.x, k * r.y, k * r.z))
}

/// `Log(q)`: the rotation vector of angle in `[0, π]` (of `q`'s canonical
/// sign), `θ = 2 atan2(‖v‖, w)`.
pub fn log<T: RealField + Copy + Libm>(q: &UnitQuaternion<T>) -> Vector3<T> {
    let q = canonical(q);
    let v = q.imag();
    let s = v.norm();
    let w = q.w;
    // θ/s = 2 atan(s/w)/s; for s ≪ w its series 2/w (1 − (s/w)²/3).
    let factor = if s < c::<T>(1e-4) * w {
        let t = s / w;
        c::<T>(2.0) / w * (T::one() - t * t / c(3.0))
    } else {
        c::<T>(2.0) * s.latan2(w) / s
    };
    v * factor
}

/// `Exp(r)` as a rotation matrix.
pub fn exp_matrix<T: RealField + Copy + Libm>(r: &Vector3<T>) -> Rotation3<T> {
    exp(r).to_rotation_matrix()
}

/// `Log(R)`: through the quaternion of `R` (nalgebra's branch on the
/// largest diagonal term, accurate near `π` too).
pub fn log_matrix<T: RealField + Copy + Libm>(rot: &Rotation3<T>) -> Vector3<T> {
    log(&UnitQuaternion::from_rotation_matrix(rot))
}

/// The angle between two rotations, `‖Log(a⁻¹ b)‖` (rad, in `[0, π]`).
pub fn geodesic<T: RealField + Copy + Libm>(a: &UnitQuaternion<T>, b: &UnitQuaternion<T>) -> T {
    log(&(a.inverse() * b)).norm()
}

/// The right Jacobian of `Exp`: `Exp(r + δ) ≈ Exp(r) ⊗ Exp(J_r(r) δ)`,
/// `J_r = I − (1 − cos θ)/θ² [r]× + (θ − sin θ)/θ³ [r]×²`.
pub fn right_jacobian<T: RealField + Copy + Libm>(r: &Vector3<T>) -> Matrix3<T> {
    let th = r.norm();
    let half = sinc(th / c(2.0));
    // (1 − cos θ)/θ² = ½ sinc²(θ/2): no cancellation at any θ.
    let a = half * half / c(2.0);
    let b = if th < c(SERIES_BELOW) {
        let t2 = th * th;
        c::<T>(1.0 / 6.0) - t2 / c(120.0) + t2 * t2 / c(5040.0) - t2 * t2 * t2 / c(362880.0)
            + t2 * t2 * t2 * t2 / c(39916800.0)
    } else {
        (th - th.lsin()) / (th * th * th)
    };
    let k = hat(r);
    Matrix3::identity() - k * a + k * k * b
}

/// The inverse of [`right_jacobian`], `I + ½ [r]× + (1/θ² − cot(θ/2)/(2θ)) [r]×²`
/// (finite on the whole closed `π`-ball).
pub fn right_jacobian_inv<T: RealField + Copy + Libm>(r: &Vector3<T>) -> Matrix3<T> {
    let th = r.norm();
    let g = if th < c(SERIES_BELOW) {
        let t2 = th * th;
        c::<T>(1.0 / 12.0)
            + t2 / c(720.0)
            + t2 * t2 / c(30240.0)
            + t2 * t2 * t2 / c(1209600.0)
            + t2 * t2 * t2 * t2 / c(47900160.0)
    } else {
        let half = th / c(2.0);
        T::one() / (th * th) - half.lcos() / (half.lsin() * c(2.0) * th)
    };
    let k = hat(r);
    Matrix3::<T>::identity() + k * c::<T>(0.5) + k * k * g
}

/// A smooth injective map of `R³` onto the open ball of radius `ρ`,
/// `σ(u) = ρ tanh(‖u‖) u/‖u‖`, with its exact inverse and Jacobian. A pose
/// model's rotation coordinates live in `u`; `r = σ(u)` stays strictly
/// inside the `π`-ball with a margin `π − ρ`, so `Exp` is injective on
/// everything a model can reach, and `f32`'s `tanh`, which rounds to 1
/// from `‖u‖ ≈ 9`, saturates at `ρ`, not at `π`. Unlike the paper's
/// `π·b(tanh(·))`, `b(x) = (‖x‖∞/‖x‖₂) x`, it is smooth everywhere,
/// including the identity and where two coordinates tie.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallSquash<T> {
    /// The ball's radius `ρ < π`.
    pub radius: T,
}

/// `tanh(t)/t`, exact at 0.
fn tanh_over<T: RealField + Copy + Libm>(t: T) -> T {
    if t < c(1e-3) {
        let t2 = t * t;
        T::one() - t2 / c(3.0) + t2 * t2 * c(2.0 / 15.0)
    } else {
        t.ltanh() / t
    }
}

impl<T: RealField + Copy + Libm> BallSquash<T> {
    /// `σ(u)`.
    pub fn squash(&self, u: &Vector3<T>) -> Vector3<T> {
        u * (self.radius * tanh_over(u.norm()))
    }

    /// `σ⁻¹(r) = atanh(‖r‖/ρ) r/‖r‖` for `‖r‖ < ρ`. A rotation vector at or
    /// beyond the ball (a rotation farther than `ρ` from the target, up to
    /// `π`) is first moved radially to `max_share · ρ`, so the inverse is
    /// finite and never NaN there.
    pub fn unsquash(&self, r: &Vector3<T>, max_share: T) -> Vector3<T> {
        let s = r.norm() / self.radius;
        let (s, r) = if s > max_share {
            (max_share, r * (max_share / s))
        } else {
            (s, *r)
        };
        // atanh(s)/s: series 1 + s²/3 + s⁴/5 for small s.
        let g = if s < c(1e-3) {
            let s2 = s * s;
            T::one() + s2 / c(3.0) + s2 * s2 / c(5.0)
        } else {
            s.latanh() / s
        };
        r * (g / self.radius)
    }

    /// `∂σ/∂u = ρ (f(t) I + f'(t)/t · u uᵀ)`, `f(t) = tanh(t)/t`, `t = ‖u‖`.
    pub fn jacobian(&self, u: &Vector3<T>) -> Matrix3<T> {
        let t = u.norm();
        let f = tanh_over(t);
        // f'(t)/t = (t sech²t − tanh t)/t³; its series from tanh's.
        let fp_over_t = if t < c(SERIES_BELOW) {
            let t2 = t * t;
            c::<T>(-2.0 / 3.0) + t2 * c(8.0 / 15.0) - t2 * t2 * c(34.0 / 105.0)
                + t2 * t2 * t2 * c(496.0 / 2835.0)
                - t2 * t2 * t2 * t2 * c(13820.0 / 155925.0)
        } else {
            let th = t.ltanh();
            (t * (T::one() - th * th) - th) / (t * t * t)
        };
        (Matrix3::identity() * f + u * u.transpose() * fp_over_t) * self.radius
    }
}
