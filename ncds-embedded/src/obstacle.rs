//! Obstacle avoidance by modulation (Huber, Billard & Slotine 2019; Huber
//! et al. 2022), in data space, for every model kind.
//!
//! One obstacle is an ellipsoid (a sphere; rotated by a yaw in 2-D, by a
//! unit quaternion in 3-D) with a safety margin added to every semi-axis,
//! and optionally a velocity. Its distance function is Huber's `Γ` (`EllipseWithAxes` in
//! `dynamic_obstacle_avoidance`): outside, `Γ = 1 + d/ℓ` with `d` the
//! distance from `x` to the margin's surface along the ray from the centre
//! and `ℓ` the obstacle's reference length, the geometric mean of its
//! semi-axes with margin (Huber's `distance_scaling` = `1/ℓ`; a sphere's
//! `Γ` is then `‖x − c‖/R`); inside, `Γ = ‖A⁻¹Rᵀ(x − c)‖ ≤ 1`, the
//! ellipsoid norm. So `Γ = 1` on the margin's surface and grows linearly
//! with distance in units of the obstacle's size, whatever the data's
//! unit. The reference point is the centre.
//!
//! The nominal velocity `f` is modulated as `G(x) = E D E⁻¹` with `E = [r,
//! e₁, …, e_{D−1}]` (`r = x − c`, `eᵢ` an orthonormal basis of the tangent
//! space of `Γ`'s level set), `D = diag(1 − h, 1 + h, …, 1 + h)` and `h =
//! 1/Γ` (Huber's eigenvalues at reactivity ρ = 1). All tangent eigenvalues
//! being equal, `G v = (1 + h) v − 2h c_r r` with `c_r = (v·n)/(r·n)` (`n`
//! the normal): the decomposition needs no basis, costs `O(D)` and holds in
//! any dimension. A moving obstacle modulates the velocity relative to it:
//! `ẋ = G (f − ẋ_obs) + ẋ_obs`.
//!
//! Stated rules where the papers leave a choice:
//! - **Cutoff**: `h` falls to 0 at `Γ = GAMMA_CUTOFF` (`h = (1/Γ − 1/Γc) /
//!   (1 − 1/Γc)`, continuous): beyond it an obstacle does not modulate, and
//!   when every obstacle is beyond it `f` is returned after the `Γ`
//!   evaluations alone. With `Γc = ∞` this is Huber's formula exactly.
//! - **Several obstacles** (Huber et al. 2019): weights `w_k ∝ 1/(Γ_k − 1)`
//!   summing to 1; the modulated velocities are combined with magnitude `Σ
//!   w_k ‖m_k‖` and direction the weighted mean in the direction space
//!   around `f̂` (each direction as its angle from `f̂` times the unit
//!   vector of its component orthogonal to `f̂`), and the obstacles'
//!   velocity as `Σ w_k h_k ẋ_obs,k`. Near an obstacle's surface its weight
//!   tends to 1, so the surface stays impenetrable.
//! - **Inside** (`Γ ≤ 1`, within the margin): the deepest obstacle alone
//!   decides; the velocity keeps `f`'s tangential part and gets a radial
//!   part of speed `‖f − ẋ_obs‖` out of the obstacle (at the centre itself,
//!   along the obstacle's first axis). Never NaN; a state inside moves out.
//! - **Saddles**: where `f` points straight at the obstacle's centre the
//!   tangential part is zero and the surface point is an equilibrium of the
//!   modulated field. The modulated field is not contracting there; that is
//!   measured (`ncds-train eval --obstacles`), not prevented.

use crate::Real;

/// Obstacles a set holds at most (the firmware's table).
pub const MAX_OBSTACLES: usize = 8;

/// Largest obstacle dimension: a robot's position or joint space, and what
/// one `OBSTACLE_SET` message carries (`3D + 2 ≤ 64` components). Bounding
/// it keeps the firmware's table at 2 KB.
pub const MAX_OBSTACLE_DIM: usize = 20;

const MAX_DIM: usize = MAX_OBSTACLE_DIM;

/// `Γ` from which an obstacle no longer modulates (9 reference lengths
/// from its surface).
pub const GAMMA_CUTOFF: f32 = 10.0;

/// Why an obstacle description is refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObstacleError {
    /// Centre, semi-axes and velocity are not all `dim` long, or `dim` is
    /// 0 or more than [`MAX_OBSTACLE_DIM`].
    Dimension,
    /// A value is NaN or infinite.
    NonFinite,
    /// A semi-axis is not positive.
    Axis,
    /// The margin is negative.
    Margin,
    /// A yaw on an obstacle that is not 2-D.
    Yaw,
    /// A quaternion on an obstacle that is not 3-D, or one whose norm is
    /// more than 0.01 from 1.
    Rotation,
    /// The set already holds [`MAX_OBSTACLES`].
    Full,
    /// No obstacle with that id.
    Unknown,
    /// The obstacle's dimension is not the model's.
    ModelDimension,
}

impl core::fmt::Display for ObstacleError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Dimension => "centre, semi-axes and velocity must have the same length, 1 to 20",
            Self::NonFinite => "a value is NaN or infinite",
            Self::Axis => "a semi-axis is not positive",
            Self::Margin => "the margin is negative",
            Self::Yaw => "a yaw is only defined for 2-D obstacles",
            Self::Rotation => "a rotation quaternion is only defined for 3-D obstacles, and must have a norm within 0.01 of 1",
            Self::Full => "the obstacle table is full",
            Self::Unknown => "no obstacle with that id",
            Self::ModelDimension => "the obstacle's dimension is not the model's",
        })
    }
}

/// One ellipsoidal obstacle, stored in `f32` (the firmware's table).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    dim: usize,
    center: [f32; MAX_DIM],
    /// Semi-axes with the margin added.
    axes: [f32; MAX_DIM],
    velocity: [f32; MAX_DIM],
    margin: f32,
    /// `1/ℓ`, the inverse reference length.
    inv_length: f32,
    /// The rotation `R` (columns: the obstacle's axes in the data frame),
    /// used for 2-D (its upper-left 2 × 2) and 3-D obstacles; the identity
    /// otherwise.
    rot: [[f32; 3]; 3],
    /// Dimensions `rot` acts on: 2 or 3, 0 for none (axis-aligned).
    rotated_dims: usize,
}

/// How an obstacle's axes are turned in the data frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rotation {
    /// Axis-aligned.
    None,
    /// 2-D: by this angle (radians, counter-clockwise).
    Yaw(f32),
    /// 3-D: by this unit quaternion `(w, x, y, z)` (normalized if its norm
    /// is within 0.01 of 1).
    Quaternion([f32; 4]),
}

const IDENTITY: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

impl Rotation {
    /// The rotation matrix, row-major, for an obstacle of dimension `dim`.
    fn matrix(self, dim: usize) -> Result<[[f32; 3]; 3], ObstacleError> {
        match self {
            Rotation::None => Ok(IDENTITY),
            Rotation::Yaw(a) if !a.is_finite() => Err(ObstacleError::NonFinite),
            Rotation::Yaw(0.0) => Ok(IDENTITY),
            Rotation::Yaw(_) if dim != 2 => Err(ObstacleError::Yaw),
            Rotation::Yaw(a) => {
                let (c, s) = (libm::cosf(a), libm::sinf(a));
                Ok([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            }
            Rotation::Quaternion(q) if !finite(&q) => Err(ObstacleError::NonFinite),
            Rotation::Quaternion(_) if dim != 3 => Err(ObstacleError::Rotation),
            Rotation::Quaternion(q) => {
                let n = libm::sqrtf(q.iter().map(|c| c * c).sum::<f32>());
                if (n - 1.0).abs() > 0.01 {
                    return Err(ObstacleError::Rotation);
                }
                let [w, x, y, z] = q.map(|c| c / n);
                Ok([
                    [
                        1.0 - 2.0 * (y * y + z * z),
                        2.0 * (x * y - w * z),
                        2.0 * (x * z + w * y),
                    ],
                    [
                        2.0 * (x * y + w * z),
                        1.0 - 2.0 * (x * x + z * z),
                        2.0 * (y * z - w * x),
                    ],
                    [
                        2.0 * (x * z - w * y),
                        2.0 * (y * z + w * x),
                        1.0 - 2.0 * (x * x + y * y),
                    ],
                ])
            }
        }
    }
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Obstacle {
    /// An obstacle with centre `center`, semi-axes `semi_axes`, `margin`
    /// added to every semi-axis, velocity `velocity` (units of the data per
    /// second) and, in 2-D, rotated by `yaw` radians.
    pub fn new(
        center: &[f32],
        semi_axes: &[f32],
        margin: f32,
        velocity: &[f32],
        yaw: f32,
    ) -> Result<Self, ObstacleError> {
        Self::rotated(center, semi_axes, margin, velocity, Rotation::Yaw(yaw))
    }

    /// [`Obstacle::new`] with its axes turned by `rotation` (a yaw in 2-D,
    /// a quaternion in 3-D).
    pub fn rotated(
        center: &[f32],
        semi_axes: &[f32],
        margin: f32,
        velocity: &[f32],
        rotation: Rotation,
    ) -> Result<Self, ObstacleError> {
        let dim = center.len();
        if dim == 0 || dim > MAX_DIM || semi_axes.len() != dim || velocity.len() != dim {
            return Err(ObstacleError::Dimension);
        }
        if !(finite(center) && finite(semi_axes) && finite(velocity) && margin.is_finite()) {
            return Err(ObstacleError::NonFinite);
        }
        if semi_axes.iter().any(|&a| a <= 0.0) {
            return Err(ObstacleError::Axis);
        }
        if margin < 0.0 {
            return Err(ObstacleError::Margin);
        }
        let rot = rotation.matrix(dim)?;
        let mut o = Self {
            dim,
            center: [0.0; MAX_DIM],
            axes: [0.0; MAX_DIM],
            velocity: [0.0; MAX_DIM],
            margin,
            inv_length: 0.0,
            rot,
            rotated_dims: if dim <= 3 && rot != IDENTITY { dim } else { 0 },
        };
        o.center[..dim].copy_from_slice(center);
        o.velocity[..dim].copy_from_slice(velocity);
        let mut log_sum = 0.0f32;
        for (a, &s) in o.axes[..dim].iter_mut().zip(semi_axes) {
            *a = s + margin;
            log_sum += libm::logf(*a);
        }
        o.inv_length = libm::expf(-log_sum / dim as f32);
        if o.axes[..dim].iter().any(|a| !a.is_finite())
            || !(o.inv_length.is_finite() && o.inv_length > 0.0)
        {
            return Err(ObstacleError::NonFinite);
        }
        Ok(o)
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Centre.
    pub fn center(&self) -> &[f32] {
        &self.center[..self.dim]
    }

    /// Semi-axes without the margin.
    pub fn semi_axes(&self) -> impl Iterator<Item = f32> + '_ {
        self.axes[..self.dim].iter().map(move |a| a - self.margin)
    }

    /// Semi-axes with the margin: `Γ = 1` on this ellipsoid.
    pub fn axes_with_margin(&self) -> &[f32] {
        &self.axes[..self.dim]
    }

    /// The reference length `ℓ` (`Γ − 1` counts distance in it).
    pub fn reference_length(&self) -> f32 {
        1.0 / self.inv_length
    }

    /// Margin.
    pub fn margin(&self) -> f32 {
        self.margin
    }

    /// Velocity.
    pub fn velocity(&self) -> &[f32] {
        &self.velocity[..self.dim]
    }

    /// Yaw (radians, 2-D; 0 otherwise).
    pub fn yaw(&self) -> f32 {
        if self.dim == 2 {
            libm::atan2f(self.rot[1][0], self.rot[0][0])
        } else {
            0.0
        }
    }

    /// The rotation matrix (row-major; columns: the obstacle's axes in the
    /// data frame). The identity above 3-D.
    pub fn rotation(&self) -> [[f32; 3]; 3] {
        self.rot
    }

    /// `v ← Rᵀ v`: a data-frame direction in the obstacle's frame.
    fn rotate_to_local<T: Real>(&self, v: &mut [T]) {
        self.rotate(v, true);
    }

    /// `v ← R v` (or `Rᵀ v` with `transpose`) on the rotated dimensions.
    fn rotate<T: Real>(&self, v: &mut [T], transpose: bool) {
        let n = self.rotated_dims;
        if n == 0 {
            return;
        }
        let mut out = [T::zero(); 3];
        for (k, o) in out.iter_mut().enumerate().take(n) {
            for j in 0..n {
                let r = if transpose {
                    self.rot[j][k]
                } else {
                    self.rot[k][j]
                };
                *o += v[j].scale(r);
            }
        }
        v[..n].copy_from_slice(&out[..n]);
    }

    /// Moves the centre to `center` and sets the velocity (a tracked
    /// obstacle's update).
    pub fn set_motion(&mut self, center: &[f32], velocity: &[f32]) -> Result<(), ObstacleError> {
        if center.len() != self.dim || velocity.len() != self.dim {
            return Err(ObstacleError::Dimension);
        }
        if !(finite(center) && finite(velocity)) {
            return Err(ObstacleError::NonFinite);
        }
        self.center[..self.dim].copy_from_slice(center);
        self.velocity[..self.dim].copy_from_slice(velocity);
        Ok(())
    }

    /// Advances the centre by `velocity · dt` (a simulated moving obstacle).
    pub fn advance(&mut self, dt: f32) {
        for k in 0..self.dim {
            self.center[k] += self.velocity[k] * dt;
        }
    }

    /// `y = Rᵀ (x − c)`, the state in the obstacle's frame.
    fn local<T: Real>(&self, x: &[T], y: &mut [T]) {
        for k in 0..self.dim {
            y[k] = x[k] - T::from_f32(self.center[k]);
        }
        self.rotate_to_local(y);
    }

    /// `Γ(x)` with the margin: 1 on the margin's surface.
    pub fn gamma<T: Real>(&self, x: &[T]) -> T {
        let mut y = [T::zero(); MAX_DIM];
        self.local(x, &mut y);
        self.gamma_local(&y)
    }

    fn gamma_local<T: Real>(&self, y: &[T]) -> T {
        let mut p2 = T::zero();
        let mut r2 = T::zero();
        for k in 0..self.dim {
            let u = y[k].scale(1.0 / self.axes[k]);
            p2 += u * u;
            r2 += y[k] * y[k];
        }
        let p = p2.sqrt();
        if p.value() <= 1.0 {
            return p;
        }
        // d = ‖y‖ − ‖y‖/p: the distance past the surface along the ray.
        let one = T::from_f32(1.0);
        one + (r2.sqrt() * (one - one / p)).scale(self.inv_length)
    }

    /// The ellipsoid norm of the obstacle itself, without the margin (below
    /// 1 inside it): the check that a path never entered it.
    pub fn gamma_without_margin(&self, x: &[f32]) -> f32 {
        let mut y = [0.0f32; MAX_DIM];
        self.local(x, &mut y);
        let mut s = 0.0f32;
        for k in 0..self.dim {
            let u = y[k] / (self.axes[k] - self.margin);
            s += u * u;
        }
        libm::sqrtf(s)
    }

    /// The outward normal direction `∇Γ` (not normalized) at local `y`,
    /// in the global frame.
    fn normal<T: Real>(&self, y: &[T], n: &mut [T]) {
        for k in 0..self.dim {
            n[k] = y[k].scale(1.0 / (self.axes[k] * self.axes[k]));
        }
        self.rotate_to_global(n);
    }

    /// `v ← R v`: a local direction in the data frame.
    fn rotate_to_global<T: Real>(&self, v: &mut [T]) {
        self.rotate(v, false);
    }
}

/// The modulation strength `h` at `Γ > 1`: `1/Γ` faded to 0 at
/// [`GAMMA_CUTOFF`].
fn strength<T: Real>(gamma: T, cutoff: f32) -> T {
    if gamma.value() >= cutoff {
        return T::zero();
    }
    let ic = 1.0 / cutoff;
    (T::from_f32(1.0) / gamma - T::from_f32(ic)).scale(1.0 / (1.0 - ic))
}

fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let mut s = T::zero();
    for (&x, &y) in a.iter().zip(b) {
        s += x * y;
    }
    s
}

/// The obstacles a controller or a rollout avoids: at most
/// [`MAX_OBSTACLES`], all of one dimension, each with an id.
#[derive(Clone, Debug)]
pub struct ObstacleSet {
    items: heapless::Vec<(u8, Obstacle), MAX_OBSTACLES>,
    cutoff: f32,
}

impl Default for ObstacleSet {
    fn default() -> Self {
        Self::new()
    }
}

/// One obstacle's part of a modulation: its `Γ` and weight.
#[derive(Clone, Copy)]
struct Part<T> {
    gamma: T,
    weight: T,
}

impl ObstacleSet {
    /// An empty set.
    pub const fn new() -> Self {
        Self {
            items: heapless::Vec::new(),
            cutoff: GAMMA_CUTOFF,
        }
    }

    /// The same set with the cutoff at `cutoff` (> 1; `f32::INFINITY`:
    /// Huber's `h = 1/Γ` everywhere, as the reference comparison uses).
    pub fn with_cutoff(mut self, cutoff: f32) -> Self {
        self.cutoff = if cutoff > 1.0 { cutoff } else { GAMMA_CUTOFF };
        self
    }

    /// The `Γ` from which an obstacle no longer modulates.
    pub fn cutoff(&self) -> f32 {
        self.cutoff
    }

    /// Number of obstacles.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The obstacles with their ids, in the order added.
    pub fn iter(&self) -> impl Iterator<Item = (u8, &Obstacle)> {
        self.items.iter().map(|(id, o)| (*id, o))
    }

    /// The obstacle with id `id`.
    pub fn get(&self, id: u8) -> Option<&Obstacle> {
        self.items.iter().find(|(i, _)| *i == id).map(|(_, o)| o)
    }

    /// Adds `o` under `id`, or replaces the obstacle that has it.
    pub fn insert(&mut self, id: u8, o: Obstacle) -> Result<(), ObstacleError> {
        if let Some(first) = self.items.first() {
            if first.1.dim != o.dim {
                return Err(ObstacleError::Dimension);
            }
        }
        if let Some(slot) = self.items.iter_mut().find(|(i, _)| *i == id) {
            slot.1 = o;
            return Ok(());
        }
        self.items.push((id, o)).map_err(|_| ObstacleError::Full)
    }

    /// Adds `o` under the next free id; returns it.
    pub fn push(&mut self, o: Obstacle) -> Result<u8, ObstacleError> {
        let id = (0..=u8::MAX)
            .find(|id| self.get(*id).is_none())
            .ok_or(ObstacleError::Full)?;
        self.insert(id, o)?;
        Ok(id)
    }

    /// Moves obstacle `id` ([`Obstacle::set_motion`]).
    pub fn set_motion(
        &mut self,
        id: u8,
        center: &[f32],
        velocity: &[f32],
    ) -> Result<(), ObstacleError> {
        match self.items.iter_mut().find(|(i, _)| *i == id) {
            Some((_, o)) => o.set_motion(center, velocity),
            None => Err(ObstacleError::Unknown),
        }
    }

    /// Removes obstacle `id`.
    pub fn remove(&mut self, id: u8) -> Result<(), ObstacleError> {
        match self.items.iter().position(|(i, _)| *i == id) {
            Some(k) => {
                self.items.remove(k);
                Ok(())
            }
            None => Err(ObstacleError::Unknown),
        }
    }

    /// Removes every obstacle.
    pub fn clear(&mut self) {
        self.items.clear();
    }

    /// Advances every obstacle by its velocity for `dt` seconds.
    pub fn advance(&mut self, dt: f32) {
        for (_, o) in self.items.iter_mut() {
            o.advance(dt);
        }
    }

    /// Smallest `Γ` (with margin) over the obstacles at `x`; `+∞` when
    /// empty, NaN where a `Γ` is NaN (a NaN state is not "far from every
    /// obstacle").
    pub fn min_gamma(&self, x: &[f32]) -> f32 {
        self.items
            .iter()
            .map(|(_, o)| o.gamma(x))
            .fold(f32::INFINITY, min_or_nan)
    }

    /// Smallest `Γ` without the margin: below 1 means inside an obstacle;
    /// NaN as for [`Self::min_gamma`].
    pub fn min_gamma_without_margin(&self, x: &[f32]) -> f32 {
        self.items
            .iter()
            .map(|(_, o)| o.gamma_without_margin(x))
            .fold(f32::INFINITY, min_or_nan)
    }

    /// `out = ẋ`, the modulated velocity at `x` for the nominal velocity
    /// `f` (see the module's rules). `x`, `f` and `out` are the obstacles'
    /// dimension long (checked: [`ObstacleError::Dimension`]); an empty set
    /// returns `f`. Not inlined on the MCU: one copy in flash for every
    /// caller (inlined, the image carried it unrolled per caller).
    #[cfg_attr(not(target_arch = "x86_64"), inline(never))]
    pub fn modulate<T: Real>(&self, x: &[T], f: &[T], out: &mut [T]) -> Result<(), ObstacleError> {
        let Some(first) = self.items.first() else {
            if f.len() != out.len() {
                return Err(ObstacleError::Dimension);
            }
            out.copy_from_slice(f);
            return Ok(());
        };
        let d = first.1.dim;
        if x.len() != d || f.len() != d || out.len() != d {
            return Err(ObstacleError::Dimension);
        }
        let one = T::from_f32(1.0);
        let mut parts = [Part {
            gamma: T::zero(),
            weight: T::zero(),
        }; MAX_OBSTACLES];
        let mut y = [T::zero(); MAX_DIM];
        let (mut deepest, mut near) = (0usize, false);
        for (k, (_, o)) in self.items.iter().enumerate() {
            o.local(x, &mut y);
            parts[k].gamma = o.gamma_local(&y[..d]);
            if parts[k].gamma.value() < parts[deepest].gamma.value() {
                deepest = k;
            }
            near |= parts[k].gamma.value() < self.cutoff;
        }
        if !near {
            out.copy_from_slice(f);
            return Ok(());
        }
        let n_obs = self.items.len();
        if parts[deepest].gamma.value() <= 1.0 {
            self.push_out(&self.items[deepest].1, x, f, out);
            return Ok(());
        }
        // Weights ∝ 1/(Γ − 1), normalized.
        let mut total = T::zero();
        for p in parts[..n_obs].iter_mut() {
            p.weight = one / (p.gamma - one);
            total += p.weight;
        }
        for p in parts[..n_obs].iter_mut() {
            p.weight = p.weight / total;
        }
        // The obstacles' weighted velocity, faded like the modulation.
        let mut v_obs = [T::zero(); MAX_DIM];
        for (p, (_, o)) in parts.iter().zip(self.items.iter()) {
            let wh = p.weight * strength(p.gamma, self.cutoff);
            for k in 0..d {
                v_obs[k] += wh.scale(o.velocity[k]);
            }
        }
        let mut rel = [T::zero(); MAX_DIM];
        for k in 0..d {
            rel[k] = f[k] - v_obs[k];
        }
        let rel = &rel[..d];
        let rel_sq = dot(rel, rel);
        if rel_sq.value() == 0.0 {
            out.copy_from_slice(&v_obs[..d]);
            return Ok(());
        }
        let mut m = [T::zero(); MAX_DIM];
        if n_obs == 1 {
            // `y` still holds obstacle 0's local coordinates from the Γ loop.
            self.modulate_one(
                &self.items[0].1,
                parts[0].gamma,
                x,
                &y[..d],
                rel,
                &mut m[..d],
            );
            for k in 0..d {
                out[k] = m[k] + v_obs[k];
            }
            return Ok(());
        }
        // Direction space around f̂: κ = Σ w_k θ_k u_k, magnitude Σ w_k ‖m_k‖.
        let rel_norm = rel_sq.sqrt();
        let mut kappa = [T::zero(); MAX_DIM];
        let mut magnitude = T::zero();
        for (p, (_, o)) in parts.iter().zip(self.items.iter()) {
            if p.gamma.value() >= self.cutoff {
                magnitude += p.weight * rel_norm;
                continue;
            }
            o.local(x, &mut y);
            self.modulate_one(o, p.gamma, x, &y[..d], rel, &mut m[..d]);
            let m_norm = dot(&m[..d], &m[..d]).sqrt();
            magnitude += p.weight * m_norm;
            if m_norm.value() == 0.0 {
                continue;
            }
            let par = dot(&m[..d], rel) / rel_norm;
            let mut perp_sq = T::zero();
            for k in 0..d {
                let q = m[k] - par * rel[k] / rel_norm;
                m[k] = q;
                perp_sq += q * q;
            }
            if perp_sq.value() == 0.0 {
                continue;
            }
            let perp = perp_sq.sqrt();
            let theta = perp.atan2(par);
            let s = p.weight * theta / perp;
            for k in 0..d {
                kappa[k] += s * m[k];
            }
        }
        let angle_sq = dot(&kappa[..d], &kappa[..d]);
        if angle_sq.value() == 0.0 {
            for k in 0..d {
                out[k] = magnitude * rel[k] / rel_norm + v_obs[k];
            }
            return Ok(());
        }
        let angle = angle_sq.sqrt();
        let (c, s) = (angle.cos(), angle.sin() / angle);
        for k in 0..d {
            out[k] = magnitude * (c * rel[k] / rel_norm + s * kappa[k]) + v_obs[k];
        }
        Ok(())
    }

    /// `out = G(x) v` for one obstacle at `Γ = gamma > 1`, `y` the local
    /// coordinates of `x` ([`Obstacle::local`]).
    fn modulate_one<T: Real>(
        &self,
        o: &Obstacle,
        gamma: T,
        x: &[T],
        y: &[T],
        v: &[T],
        out: &mut [T],
    ) {
        let d = o.dim;
        let mut n = [T::zero(); MAX_DIM];
        o.normal(y, &mut n);
        let mut r = [T::zero(); MAX_DIM];
        for k in 0..d {
            r[k] = x[k] - T::from_f32(o.center[k]);
        }
        let h = strength(gamma, self.cutoff);
        // r·n = Σ y_k²/a_k² = ‖A⁻¹y‖² > 1: never zero outside.
        let c_r = dot(v, &n[..d]) / dot(&r[..d], &n[..d]);
        let lambda_e = T::from_f32(1.0) + h;
        let two_h = h + h;
        for k in 0..d {
            out[k] = lambda_e * v[k] - two_h * c_r * r[k];
        }
    }

    /// Inside `o` (`Γ ≤ 1`): `f`'s tangential part plus `‖f − ẋ_obs‖`
    /// outward along `r`, plus `ẋ_obs`.
    fn push_out<T: Real>(&self, o: &Obstacle, x: &[T], f: &[T], out: &mut [T]) {
        let d = o.dim;
        let mut r = [T::zero(); MAX_DIM];
        for k in 0..d {
            r[k] = x[k] - T::from_f32(o.center[k]);
        }
        let mut rel = [T::zero(); MAX_DIM];
        for k in 0..d {
            rel[k] = f[k] - T::from_f32(o.velocity[k]);
        }
        let r_sq = dot(&r[..d], &r[..d]);
        if r_sq.value() == 0.0 {
            // At the centre: out along the first axis.
            let mut e = [T::zero(); MAX_DIM];
            e[0] = T::from_f32(1.0);
            o.rotate_to_global(&mut e[..d]);
            r = e;
        }
        let r_norm = dot(&r[..d], &r[..d]).sqrt();
        let mut y = r;
        // Local frame for the normal: rotate r back (y = Rᵀ r).
        o.rotate_to_local(&mut y[..d]);
        let mut n = [T::zero(); MAX_DIM];
        o.normal(&y[..d], &mut n);
        let c_r = dot(&rel[..d], &n[..d]) / dot(&r[..d], &n[..d]);
        let speed_sq = dot(&rel[..d], &rel[..d]);
        let speed = if speed_sq.value() > 0.0 {
            speed_sq.sqrt()
        } else {
            T::zero()
        };
        for k in 0..d {
            out[k] = rel[k] - c_r * r[k] + speed * r[k] / r_norm + T::from_f32(o.velocity[k]);
        }
    }
}

/// The smaller of `a` and `b`, NaN if either is (`f32::min` returns the
/// other one).
fn min_or_nan(a: f32, b: f32) -> f32 {
    if a.is_nan() || b.is_nan() {
        f32::NAN
    } else {
        a.min(b)
    }
}

#[cfg(test)]
mod tests;
