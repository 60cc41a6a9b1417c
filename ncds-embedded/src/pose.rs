//! Pose models: a position `p ∈ R³` and an orientation `q` (unit
//! quaternion), learned as a 6-D model of the state `x = (p, λ u)`.
//!
//! `u = σ⁻¹(r)`, `r = Log(q*⁻¹ ⊗ q)`: `r` is the rotation from the target
//! orientation `q*` to `q` in `q*`'s frame (angle in `[0, π]`), and `σ`
//! squashes `R³` smoothly onto the open ball of radius `ρ < π`
//! ([`BallSquash`]), so every state a model reaches is a rotation inside
//! the ball, where `Exp` is injective. `λ` scales `u` to the position's
//! units. The model's velocity `ẋ = (ṗ, λ u̇)` is answered as a twist:
//! linear velocity `v = ṗ` and the body-frame angular velocity
//! `ω = J_r(r) J_σ(u) u̇` of `q = q* ⊗ Exp(r)`, so `q̇ = ½ q ⊗ (0, ω)` and a
//! step integrates as `q ← q ⊗ Exp(ω Δt)`.
//!
//! A rotation farther than `MAX_SHARE · ρ` from the target (a start near
//! 180° when `ρ` is close to `π`) has no state; it is moved radially to
//! that share first ([`BallSquash::unsquash`]), so it gets the twist of
//! the nearest rotation inside, never a NaN. The convergence guarantee of
//! the model's kind holds for the states, so for the rotations inside the
//! ball.

use crate::blob::PoseSpec;
use crate::so3::{self, BallSquash, Libm};
use crate::{EvalError, Model, Real};
use core::fmt;
use nalgebra::{Quaternion, RealField, UnitQuaternion, Vector3};

/// The state dimension of a pose model.
pub const POSE_DIM: usize = 6;

/// The components of a pose, in the order every interface uses (the CSV
/// columns of the tools, the `STATE` signals of the DBC): position, then
/// the unit quaternion `(w, x, y, z)`.
pub const POSE_COMPONENTS: [&str; 7] = ["x", "y", "z", "qw", "qx", "qy", "qz"];

/// Components of a pose: [`POSE_COMPONENTS`]`.len()`.
pub const POSE_LEN: usize = POSE_COMPONENTS.len();

/// The components of a twist: linear velocity, then the body-frame
/// angular velocity (rad/s).
pub const TWIST_COMPONENTS: [&str; POSE_DIM] = ["vx", "vy", "vz", "wx", "wy", "wz"];

/// Bounds of a pose from a pose model's state bounds `lo`, `hi`: the
/// position's, and `[−1, 1]` for each quaternion component.
pub fn pose_bounds(lo: &[f32], hi: &[f32]) -> ([f32; POSE_LEN], [f32; POSE_LEN]) {
    let mut plo = [-1.0f32; POSE_LEN];
    let mut phi = [1.0f32; POSE_LEN];
    plo[..3].copy_from_slice(&lo[..3]);
    phi[..3].copy_from_slice(&hi[..3]);
    (plo, phi)
}

/// The largest share of the squash radius a rotation is mapped to: the
/// state of a rotation farther out is that of the rotation moved radially
/// to it (`atanh(0.999)` ≈ 3.8 in `u`).
pub const MAX_SHARE: f64 = 0.999;

/// An input quaternion whose norm is within this of 1 is normalized;
/// farther, it is refused ([`PoseError::Quaternion`]).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-2;

/// Why a pose could not be answered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PoseError {
    /// The model has no pose option.
    NotPose,
    /// A quaternion is non-finite, or its norm is not within
    /// [`QUATERNION_NORM_TOLERANCE`] of 1 (zero included).
    Quaternion {
        /// Its norm (NaN when a component is not finite).
        norm: f32,
    },
    /// The model's evaluation failed.
    Eval(EvalError),
}

impl fmt::Display for PoseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            PoseError::NotPose => write!(f, "the model is not a pose model"),
            PoseError::Quaternion { norm } => write!(
                f,
                "quaternion of norm {norm} is not a rotation (must be finite and within {QUATERNION_NORM_TOLERANCE} of unit norm)"
            ),
            PoseError::Eval(e) => write!(f, "{e}"),
        }
    }
}

impl From<EvalError> for PoseError {
    fn from(e: EvalError) -> Self {
        PoseError::Eval(e)
    }
}

fn c<T: RealField + Copy>(x: f64) -> T {
    nalgebra::convert(x)
}

/// `(w, x, y, z)` as a unit quaternion: normalized when its norm is within
/// [`QUATERNION_NORM_TOLERANCE`] of 1, an error otherwise.
pub fn unit_quaternion<T: RealField + Copy + Real + Libm>(
    q: &[T; 4],
) -> Result<UnitQuaternion<T>, PoseError> {
    let raw = Quaternion::new(q[0], q[1], q[2], q[3]);
    let norm = raw.norm();
    if !q.iter().all(|v| v.is_finite()) || (norm - T::one()).abs() > c(QUATERNION_NORM_TOLERANCE) {
        let norm = if q.iter().all(|v| v.is_finite()) {
            norm.value()
        } else {
            f32::NAN
        };
        return Err(PoseError::Quaternion { norm });
    }
    Ok(UnitQuaternion::new_normalize(raw))
}

/// The map between poses and a pose model's states, from its
/// [`PoseSpec`].
#[derive(Clone, Copy, Debug)]
pub struct PoseMap<T: RealField + Copy> {
    /// `q*`.
    pub target: UnitQuaternion<T>,
    /// `σ`.
    pub squash: BallSquash<T>,
    /// `λ`.
    pub rot_scale: T,
}

impl<T: RealField + Copy + Real + Libm> PoseMap<T> {
    /// The map a blob's pose option describes.
    pub fn new(spec: &PoseSpec) -> Self {
        let [w, x, y, z] = spec.target.map(|v| c::<T>(v as f64));
        Self {
            target: UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)),
            squash: BallSquash {
                radius: c(spec.radius as f64),
            },
            rot_scale: c(spec.rot_scale as f64),
        }
    }

    /// `r = Log(q*⁻¹ ⊗ q)`, angle in `[0, π]`.
    pub fn rotation_vector(&self, q: &UnitQuaternion<T>) -> Vector3<T> {
        so3::log(&(self.target.inverse() * q))
    }

    /// The state `(p, λ σ⁻¹(r))` of the pose `(p, q)`; a rotation beyond
    /// [`MAX_SHARE`] of the ball is moved radially onto it first.
    pub fn state(&self, p: &[T; 3], q: &UnitQuaternion<T>) -> [T; POSE_DIM] {
        let u = self.squash.unsquash(&self.rotation_vector(q), c(MAX_SHARE)) * self.rot_scale;
        [p[0], p[1], p[2], u.x, u.y, u.z]
    }

    /// `u` of a state.
    fn u(&self, x: &[T; POSE_DIM]) -> Vector3<T> {
        Vector3::new(x[3], x[4], x[5]) / self.rot_scale
    }

    /// The pose `(p, q* ⊗ Exp(σ(u)))` of a state.
    pub fn pose(&self, x: &[T; POSE_DIM]) -> ([T; 3], UnitQuaternion<T>) {
        let r = self.squash.squash(&self.u(x));
        ([x[0], x[1], x[2]], self.target * so3::exp(&r))
    }

    /// The twist `(v, ω)` of the state velocity `ẋ` at `x`: `v = ṗ` and
    /// the body-frame angular velocity `ω = J_r(r) J_σ(u) u̇`.
    pub fn twist(&self, x: &[T; POSE_DIM], xdot: &[T; POSE_DIM]) -> ([T; 3], [T; 3]) {
        let u = self.u(x);
        let udot = Vector3::new(xdot[3], xdot[4], xdot[5]) / self.rot_scale;
        let r = self.squash.squash(&u);
        let w = so3::right_jacobian(&r) * (self.squash.jacobian(&u) * udot);
        ([xdot[0], xdot[1], xdot[2]], [w.x, w.y, w.z])
    }
}

impl Model<'_> {
    /// The twist `(v, ω)` the pose model asks for at the pose `(p, q)`
    /// (`q` as `(w, x, y, z)`; see [`crate::pose`] for the frames): `v` in
    /// the position's units per second, `ω` in rad/s in the body frame.
    /// `scratch` as for [`Model::velocity`].
    pub fn pose_twist<T: RealField + Copy + Real + Libm>(
        &self,
        p: &[T; 3],
        q: &[T; 4],
        scratch: &mut [T],
    ) -> Result<([T; 3], [T; 3]), PoseError> {
        let map = PoseMap::<T>::new(self.header().pose.as_ref().ok_or(PoseError::NotPose)?);
        let x = map.state(p, &unit_quaternion(q)?);
        let mut xdot = [c::<T>(0.0); POSE_DIM];
        self.velocity(&x, &mut xdot, scratch)?;
        Ok(map.twist(&x, &xdot))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestRng;

    fn spec() -> PoseSpec {
        let q = UnitQuaternion::from_euler_angles(0.3f64, -0.7, 1.1);
        PoseSpec {
            target: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            radius: 3.0,
            rot_scale: 40.0,
        }
    }

    /// Uniform on [0, 1).
    fn uniform(rng: &mut TestRng) -> f64 {
        (rng.next_f32() as f64 + 1.0) / 2.0
    }

    fn random_rotation(rng: &mut TestRng, max_angle: f64) -> UnitQuaternion<f64> {
        let axis = Vector3::new(rng.next_f32(), rng.next_f32(), rng.next_f32())
            .cast::<f64>()
            .normalize();
        let angle = max_angle * uniform(rng);
        UnitQuaternion::from_scaled_axis(axis * angle)
    }

    #[test]
    fn states_and_poses_round_trip_inside_the_ball() {
        let map = PoseMap::<f64>::new(&spec());
        let mut rng = TestRng::new(3);
        for _ in 0..500 {
            let q = map.target * random_rotation(&mut rng, 2.9);
            let p = [uniform(&mut rng) * 100.0, -5.0, 7.5];
            let x = map.state(&p, &q);
            let (p2, q2) = map.pose(&x);
            assert_eq!(p, p2);
            assert!(so3::geodesic(&q, &q2) < 1e-9, "{q} {q2}");
        }
        // f32: the angle from the target is kept to a few ulps of π.
        let map32 = PoseMap::<f32>::new(&spec());
        for _ in 0..500 {
            let q = map.target * random_rotation(&mut rng, 2.9);
            let q32 = UnitQuaternion::new_normalize(q.into_inner().cast::<f32>());
            let (_, back) = map32.pose(&map32.state(&[0.0; 3], &q32));
            assert!(so3::geodesic(&q32, &back) < 2e-5);
        }
    }

    #[test]
    fn the_twist_is_the_rate_of_the_pose() {
        // ω against central differences of q(t) = pose(x + t ẋ):
        // Log(q(0)⁻¹ q(±h)) ≈ ±h ω (body frame).
        let map = PoseMap::<f64>::new(&spec());
        let mut rng = TestRng::new(5);
        let mut worst: f64 = 0.0;
        for _ in 0..300 {
            let q = map.target * random_rotation(&mut rng, 2.8);
            let x = map.state(&[1.0, 2.0, 3.0], &q);
            let xdot: [f64; 6] = core::array::from_fn(|_| 20.0 * rng.next_f32() as f64);
            let (v, w) = map.twist(&x, &xdot);
            assert_eq!(v, [xdot[0], xdot[1], xdot[2]]);
            let h = 1e-6;
            let at = |t: f64| map.pose(&core::array::from_fn(|k| x[k] + t * xdot[k])).1;
            let (q0, qp, qm) = (at(0.0), at(h), at(-h));
            let fd = (so3::log(&(q0.inverse() * qp)) - so3::log(&(q0.inverse() * qm))) / (2.0 * h);
            let err = (fd - Vector3::from(w)).norm() / (1.0 + fd.norm());
            worst = worst.max(err);
        }
        assert!(worst < 1e-6, "worst relative error {worst}");
    }

    #[test]
    fn the_target_far_rotations_and_bad_quaternions_give_no_nan() {
        let s = spec();
        let map = PoseMap::<f32>::new(&s);
        // The target itself: u = 0, and a finite twist there.
        let x = map.state(&[0.0; 3], &map.target);
        assert!(x[3..].iter().all(|v| v.abs() < 1e-3), "{x:?}");
        let (_, w) = map.twist(&x, &[0.0, 0.0, 0.0, 1.0, -2.0, 0.5]);
        assert!(w.iter().all(|v| v.is_finite()));
        // Up to and beyond the ball: 3.0 rad, π − 1e-4, π, and both signs.
        for angle in [
            2.99f32,
            3.0,
            3.1,
            core::f32::consts::PI - 1e-4,
            core::f32::consts::PI,
        ] {
            for axis in [Vector3::x(), Vector3::new(0.6, -0.8, 0.0), Vector3::z()] {
                let q = map.target * UnitQuaternion::from_scaled_axis(axis * angle);
                for q in [q, UnitQuaternion::new_unchecked(-q.into_inner())] {
                    let x = map.state(&[0.0; 3], &q);
                    let (_, w) = map.twist(&x, &[0.0, 0.0, 0.0, -1.0, 1.0, 2.0]);
                    assert!(x.iter().chain(&w).all(|v| v.is_finite()), "{angle} {x:?}");
                    // Beyond the ball the state is that of the rotation
                    // moved radially to MAX_SHARE · ρ, about the same axis.
                    let r = map.rotation_vector(&map.pose(&x).1);
                    assert!(r.norm() <= s.radius * 1.0001, "{angle}: {}", r.norm());
                    let r_in = map.rotation_vector(&q);
                    assert!(r.normalize().dot(&r_in.normalize()) > 0.9999);
                }
            }
        }
        for bad in [
            [0.0f32; 4],
            [f32::NAN, 0.0, 0.0, 1.0],
            [f32::INFINITY, 0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0, 0.0],
            [0.9, 0.0, 0.0, 0.0],
        ] {
            assert!(
                matches!(unit_quaternion(&bad), Err(PoseError::Quaternion { .. })),
                "{bad:?}"
            );
        }
        // Slightly off unit norm (a quaternion sent as f32 over CAN):
        // normalized.
        let q = unit_quaternion(&[1.004f32, 0.0, 0.0, 0.0]).unwrap();
        assert!((q.norm() - 1.0).abs() < 1e-6);
    }
}
