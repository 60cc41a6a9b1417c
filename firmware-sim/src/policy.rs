//! The model behind the loop: anything that maps a state slice to a
//! velocity slice, checks a state against its bounds and names itself.

use ncds_embedded::{Model, VelocityField};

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
    /// Writes `f(x)` into `v` (both `dim` long).
    fn velocity(&self, x: &[f32], v: &mut [f32]);
    /// The model id (blob payload CRC-32).
    fn model_id(&self) -> u32;
    /// Lower and upper state bounds.
    fn bounds(&self) -> (&[f32], &[f32]);
    /// Unit of the state (e.g. `mm`).
    fn unit(&self) -> &str;
}

impl<const D: usize, const H: usize> Policy for Model<'_, D, H> {
    fn dim(&self) -> usize {
        D
    }

    fn check(&self, x: &[f32]) -> Check {
        let Ok(a) = <[f32; D]>::try_from(x) else {
            return Check::OutOfBounds;
        };
        if a.iter().any(|c| !c.is_finite()) {
            Check::NonFinite
        } else if self.accepts(&a) {
            Check::Accepted
        } else {
            Check::OutOfBounds
        }
    }

    fn velocity(&self, x: &[f32], v: &mut [f32]) {
        if let Ok(a) = <[f32; D]>::try_from(x) {
            v[..D].copy_from_slice(&VelocityField::velocity(self, &a));
        }
    }

    fn model_id(&self) -> u32 {
        self.header().payload_crc
    }

    fn bounds(&self) -> (&[f32], &[f32]) {
        let h = self.header();
        (&h.bounds_lo, &h.bounds_hi)
    }

    fn unit(&self) -> &str {
        &self.header().unit
    }
}

/// Calls `$body` with `$model` bound to a [`Model`] of the blob's dimension
/// (one of the dimensions this firmware is built for); evaluates to
/// `Err(BlobError)` if the blob is invalid or `Ok(None)` for an unsupported
/// dimension.
#[macro_export]
macro_rules! with_model {
    ($bytes:expr, |$model:ident| $body:expr) => {{
        match ncds_embedded::blob::Blob::parse_header($bytes) {
            Err(e) => Err(e),
            Ok(h) => match h.dim {
                2 => ncds_embedded::Model::<2>::from_blob($bytes).map(|$model| Some($body)),
                3 => ncds_embedded::Model::<3>::from_blob($bytes).map(|$model| Some($body)),
                4 => ncds_embedded::Model::<4>::from_blob($bytes).map(|$model| Some($body)),
                6 => ncds_embedded::Model::<6>::from_blob($bytes).map(|$model| Some($body)),
                7 => ncds_embedded::Model::<7>::from_blob($bytes).map(|$model| Some($body)),
                8 => ncds_embedded::Model::<8>::from_blob($bytes).map(|$model| Some($body)),
                _ => Ok(None),
            },
        }
    }};
}
