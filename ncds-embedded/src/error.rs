//! Everything that can be wrong with a weight blob, one variant per defect.

use core::fmt;

/// Why a weight blob was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BlobError {
    /// The blob ends before the named part is complete.
    Truncated {
        /// The part that is cut short.
        part: &'static str,
        /// Bytes that part needs the blob to have.
        needed: usize,
        /// Bytes the blob has.
        found: usize,
    },
    /// The first four bytes are not `NCDS`.
    BadMagic([u8; 4]),
    /// A format version this build does not read.
    UnsupportedVersion(u16),
    /// The header bytes do not match their CRC-32.
    HeaderCrc {
        /// CRC stored in the prefix.
        stored: u32,
        /// CRC computed over the header bytes.
        computed: u32,
    },
    /// The header bytes are not a valid postcard `Header`.
    HeaderDecode,
    /// A size exceeds the format's maximum or this build's scratch capacity.
    TooLarge {
        /// The header field.
        field: &'static str,
        /// Its value.
        value: usize,
        /// The largest supported value.
        max: usize,
    },
    /// A header field has a value no model can have.
    InvalidField {
        /// The header field.
        field: &'static str,
    },
    /// The payload length in the header differs from what the dims imply.
    PayloadLength {
        /// Bytes implied by the header's dims.
        expected: usize,
        /// Bytes the header claims.
        found: usize,
    },
    /// The payload bytes do not match their CRC-32.
    PayloadCrc {
        /// CRC in the header.
        stored: u32,
        /// CRC computed over the payload.
        computed: u32,
    },
    /// The payload is not 4-byte aligned in memory, so it cannot be read in place.
    Misaligned {
        /// Address modulo 4 (or the offset that is not a multiple of 16).
        offset: usize,
    },
    /// A weight is NaN or infinite.
    NonFiniteWeight {
        /// Index of the first bad `f32` in the payload.
        index: usize,
    },
}

impl BlobError {
    /// A stable one-byte code for the defect, reported in the CAN status
    /// frame (`detail` while in `fault`); see `docs/can-protocol.md`. Code 6
    /// is reserved (unused).
    pub fn code(&self) -> u8 {
        match self {
            BlobError::Truncated { .. } => 1,
            BlobError::BadMagic(_) => 2,
            BlobError::UnsupportedVersion(_) => 3,
            BlobError::HeaderCrc { .. } => 4,
            BlobError::HeaderDecode => 5,
            BlobError::TooLarge { .. } => 7,
            BlobError::InvalidField { .. } => 8,
            BlobError::PayloadLength { .. } => 9,
            BlobError::PayloadCrc { .. } => 10,
            BlobError::Misaligned { .. } => 11,
            BlobError::NonFiniteWeight { .. } => 12,
        }
    }
}

impl fmt::Display for BlobError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BlobError::Truncated {
                part,
                needed,
                found,
            } => {
                write!(
                    f,
                    "blob truncated: {part} needs {needed} bytes, blob has {found}"
                )
            }
            BlobError::BadMagic(m) => {
                write!(f, "not an NCDS blob: magic {m:02x?}, expected \"NCDS\"")
            }
            BlobError::UnsupportedVersion(v) => {
                write!(
                    f,
                    "unsupported blob format version {v} (this build reads {})",
                    crate::blob::FORMAT_VERSION
                )
            }
            BlobError::HeaderCrc { stored, computed } => {
                write!(
                    f,
                    "header CRC mismatch: stored {stored:#010x}, computed {computed:#010x}"
                )
            }
            BlobError::HeaderDecode => write!(f, "header is not a valid postcard-encoded header"),
            BlobError::TooLarge { field, value, max } => {
                write!(
                    f,
                    "header field `{field}` = {value} exceeds this build's maximum {max}"
                )
            }
            BlobError::InvalidField { field } => {
                write!(f, "header field `{field}` has an invalid value")
            }
            BlobError::PayloadLength { expected, found } => {
                write!(f, "payload length {found} bytes does not match the {expected} the header's dims imply")
            }
            BlobError::PayloadCrc { stored, computed } => {
                write!(
                    f,
                    "payload CRC mismatch: stored {stored:#010x}, computed {computed:#010x}"
                )
            }
            BlobError::Misaligned { offset } => {
                write!(f, "payload misaligned ({offset}): weights must start on a 4-byte boundary to be read in place")
            }
            BlobError::NonFiniteWeight { index } => {
                write!(f, "weight {index} of the payload is NaN or infinite")
            }
        }
    }
}

impl core::error::Error for BlobError {}

/// Why an evaluation was refused: the caller's slices do not fit the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EvalError {
    /// A state, velocity or Jacobian slice has the wrong length.
    Dimension {
        /// The length the model needs.
        expected: usize,
        /// The length passed.
        found: usize,
    },
    /// The scratch slice is shorter than the model needs.
    Scratch {
        /// Scalars the model needs (node by node).
        needed: usize,
        /// Scalars passed.
        found: usize,
    },
}

impl fmt::Display for EvalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            EvalError::Dimension { expected, found } => {
                write!(
                    f,
                    "slice of length {found} where the model needs {expected}"
                )
            }
            EvalError::Scratch { needed, found } => {
                write!(
                    f,
                    "scratch of {found} scalars where the model needs {needed}"
                )
            }
        }
    }
}

impl core::error::Error for EvalError {}
