//! The model behind the loop: anything that maps a state slice to a
//! velocity slice, checks a state against its bounds and names itself.

use ncds_embedded::scratch::align_start;
use ncds_embedded::{BlobError, Model};

/// What the bounds check says of a state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Check {
    /// Finite and inside the bounds.
    Accepted,
    /// Some component is NaN or infinite.
    NonFinite,
    /// Finite, but outside the model's state bounds.
    OutOfBounds,
}

/// A velocity policy over runtime-sized slices.
pub trait Policy {
    /// State dimension.
    fn dim(&self) -> usize;
    /// Checks a state of `dim` components.
    fn check(&self, x: &[f32]) -> Check;
    /// Writes `f(x)` into `v` (both `dim` long; otherwise `v` is left as it is).
    fn velocity(&mut self, x: &[f32], v: &mut [f32]);
    /// The model id (blob payload CRC-32).
    fn model_id(&self) -> u32;
    /// Lower and upper state bounds.
    fn bounds(&self) -> (&[f32], &[f32]);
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
        Ok(Self {
            model,
            scratch,
            lanes,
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

impl<S: AsMut<[f32]>> Policy for ModelPolicy<'_, S> {
    fn dim(&self) -> usize {
        self.model.dim()
    }

    fn check(&self, x: &[f32]) -> Check {
        if x.len() != self.dim() {
            Check::OutOfBounds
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
        let _ = self
            .model
            .velocity(x, v, align_start(self.scratch.as_mut()));
    }

    fn model_id(&self) -> u32 {
        self.model.header().payload_crc
    }

    fn bounds(&self) -> (&[f32], &[f32]) {
        self.model.bounds()
    }

    fn unit(&self) -> &str {
        &self.model.header().unit
    }
}
