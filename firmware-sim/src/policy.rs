//! The model behind the loop: anything that maps a state slice to a
//! velocity slice, checks a state against its bounds and names itself.

use ncds_embedded::pose::{self, PoseMap, POSE_DIM};
use ncds_embedded::scratch::align_start;
use ncds_embedded::{BlobError, Model};

/// Components of a pose state over CAN: `x, y, z, qw, qx, qy, qz`.
pub use ncds_embedded::pose::POSE_LEN as POSE_STATE_LEN;

/// What a boot line says of a valid model: `model id 0x…, kind K, dim D`
/// (and what a pose model takes and answers).
pub struct BootSummary<'a, 'm>(pub &'a Model<'m>);

impl core::fmt::Display for BootSummary<'_, '_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let h = self.0.header();
        write!(
            f,
            "model id {:#010x}, kind {}, dim {}",
            h.payload_crc,
            h.kind.name(),
            self.0.dim()
        )?;
        if h.pose.is_some() {
            f.write_str(" (pose: x, y, z, qw, qx, qy, qz in, twist out)")?;
        }
        Ok(())
    }
}

/// What the bounds check says of a state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Check {
    /// Finite and inside the bounds.
    Accepted,
    /// Some component is NaN or infinite.
    NonFinite,
    /// Finite, but outside the model's state bounds.
    OutOfBounds,
    /// A pose whose quaternion is not a rotation: a NaN/inf component
    /// (`non_finite`) or a norm more than 0.01 from 1 (zero included).
    /// Counted as non-finite or out-of-bounds input like the other
    /// rejections, and answered with a zero twist: the robot holds its
    /// pose instead of waiting for the input timeout.
    NotARotation {
        /// The quaternion has a NaN/inf component.
        non_finite: bool,
    },
}

/// A velocity policy over runtime-sized slices.
pub trait Policy {
    /// State dimension: components of a state over CAN.
    fn dim(&self) -> usize;
    /// Components of an answer (`dim` but for pose models, which read a
    /// 7-component pose and answer a 6-component twist).
    fn out_dim(&self) -> usize {
        self.dim()
    }
    /// Dimension of the obstacles the answers avoid: the first
    /// `obstacle_dim` components of a state and of its answer (all of
    /// them, but for pose models: the position and the linear velocity).
    fn obstacle_dim(&self) -> usize {
        self.dim()
    }
    /// Checks a state of `dim` components.
    fn check(&self, x: &[f32]) -> Check;
    /// Writes `f(x)` into `v` (`x` of `dim`, `v` of `out_dim` components;
    /// otherwise `v` is left as it is).
    fn velocity(&mut self, x: &[f32], v: &mut [f32]);
    /// The model id (blob payload CRC-32).
    fn model_id(&self) -> u32;
    /// Lower and upper state bounds (`dim` each).
    fn bounds(&self) -> (&[f32], &[f32]);
    /// Moves a state drawn inside [`Self::bounds`] onto one the policy
    /// answers: a pose's quaternion made unit. State models take any
    /// state inside their bounds, so the default leaves `x` as it is.
    fn to_valid_state(&self, _x: &mut [f32]) {}
    /// Unit of the state (e.g. `mm`).
    fn unit(&self) -> &str;
}

/// A model read from the flash image together with the scratch it is
/// evaluated in: a `Vec` on the host, a static buffer on an MCU, whose
/// length is that build's capacity. One build serves every blob that fits.
#[derive(Debug)]
pub struct ModelPolicy<'m, S> {
    model: Model<'m>,
    scratch: S,
    /// Node batch width the scratch allows (8, 4 or 1).
    lanes: usize,
    /// A pose model's map and the bounds of its pose states (the
    /// position's from the blob, `[−1, 1]` for each quaternion component).
    pose: Option<(PoseMap<f32>, [f32; POSE_STATE_LEN], [f32; POSE_STATE_LEN])>,
}

impl<'m, S: AsMut<[f32]>> ModelPolicy<'m, S> {
    /// Validates the blob and checks that `scratch` can evaluate it
    /// (`BlobError::TooLarge { field: "scratch", .. }` if not).
    pub fn load(bytes: &'m [u8], scratch: S) -> Result<Self, BlobError> {
        Self::new(Model::from_blob(bytes)?, scratch)
    }

    /// Pairs a loaded model with `scratch`, checking that it is large
    /// enough once its start is aligned ([`align_start`]: give it
    /// [`PAD`](ncds_embedded::scratch::PAD) scalars more than the model needs).
    pub fn new(model: Model<'m>, mut scratch: S) -> Result<Self, BlobError> {
        let available = align_start(scratch.as_mut()).len();
        model.check_capacity(available)?;
        let lanes = model.lanes_for::<f32>(available).unwrap_or(1);
        let pose = model.header().pose.map(|p| {
            let (lo, hi) = model.bounds();
            let (plo, phi) = pose::pose_bounds(lo, hi);
            (PoseMap::new(&p), plo, phi)
        });
        Ok(Self {
            model,
            scratch,
            lanes,
            pose,
        })
    }

    /// The model.
    pub fn model(&self) -> &Model<'m> {
        &self.model
    }

    /// Quadrature nodes per network evaluation with this scratch (8, 4 or 1).
    pub fn lanes(&self) -> usize {
        self.lanes
    }

    /// Scratch scalars one evaluation uses at [`Self::lanes`].
    pub fn scratch_used(&self) -> usize {
        self.model.scratch_len_lanes(self.lanes)
    }
}

#[cfg(feature = "std")]
impl<'m> ModelPolicy<'m, Vec<f32>> {
    /// The model on a heap scratch sized for its widest node batch (plus
    /// the [`PAD`](ncds_embedded::scratch::PAD) scalars alignment may skip).
    pub fn on_heap(model: Model<'m>) -> Result<Self, BlobError> {
        let scratch = vec![0.0f32; model.scratch_len::<f32>() + ncds_embedded::scratch::PAD];
        Self::new(model, scratch)
    }
}

impl<S: AsMut<[f32]>> ModelPolicy<'_, S> {
    /// A pose model's state of the pose `x` (`x, y, z, qw, qx, qy, qz`),
    /// or `None` if its quaternion is not a rotation.
    fn pose_state(&self, x: &[f32]) -> Option<[f32; POSE_DIM]> {
        let (map, _, _) = self.pose.as_ref()?;
        let q = pose::unit_quaternion(&[x[3], x[4], x[5], x[6]]).ok()?;
        Some(map.state(&[x[0], x[1], x[2]], &q))
    }
}

impl<S: AsMut<[f32]>> Policy for ModelPolicy<'_, S> {
    fn dim(&self) -> usize {
        match self.pose {
            Some(_) => POSE_STATE_LEN,
            None => self.model.dim(),
        }
    }

    fn out_dim(&self) -> usize {
        self.model.dim()
    }

    fn obstacle_dim(&self) -> usize {
        match self.pose {
            Some(_) => 3,
            None => self.model.dim(),
        }
    }

    fn check(&self, x: &[f32]) -> Check {
        if x.len() != self.dim() {
            Check::OutOfBounds
        } else if self.pose.is_some() {
            let (position, quaternion) = x.split_at(3);
            if position.iter().any(|c| !c.is_finite()) {
                Check::NonFinite
            } else if quaternion.iter().any(|c| !c.is_finite()) {
                Check::NotARotation { non_finite: true }
            } else {
                match self.pose_state(x) {
                    None => Check::NotARotation { non_finite: false },
                    Some(state) if self.model.accepts(&state) => Check::Accepted,
                    Some(_) => Check::OutOfBounds,
                }
            }
        } else if x.iter().any(|c| !c.is_finite()) {
            Check::NonFinite
        } else if self.model.accepts(x) {
            Check::Accepted
        } else {
            Check::OutOfBounds
        }
    }

    fn velocity(&mut self, x: &[f32], v: &mut [f32]) {
        // Sizes were checked at load and by `check`: an error leaves `v`.
        if self.pose.is_some() {
            if x.len() != POSE_STATE_LEN || v.len() != POSE_DIM {
                return;
            }
            let scratch = align_start(self.scratch.as_mut());
            if let Ok((lin, ang)) =
                self.model
                    .pose_twist(&[x[0], x[1], x[2]], &[x[3], x[4], x[5], x[6]], scratch)
            {
                v[..3].copy_from_slice(&lin);
                v[3..].copy_from_slice(&ang);
            }
            return;
        }
        let _ = self
            .model
            .velocity(x, v, align_start(self.scratch.as_mut()));
    }

    fn model_id(&self) -> u32 {
        self.model.header().payload_crc
    }

    fn bounds(&self) -> (&[f32], &[f32]) {
        match &self.pose {
            Some((_, lo, hi)) => (lo, hi),
            None => self.model.bounds(),
        }
    }

    fn to_valid_state(&self, x: &mut [f32]) {
        if self.pose.is_some() && x.len() == POSE_STATE_LEN {
            let n = ncds_embedded::Real::sqrt(x[3..].iter().map(|c| c * c).sum::<f32>()).max(1e-3);
            x[3..].iter_mut().for_each(|c| *c /= n);
        }
    }

    fn unit(&self) -> &str {
        &self.model.header().unit
    }
}
