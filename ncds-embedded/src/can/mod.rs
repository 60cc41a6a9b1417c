//! The CAN protocol between a host (the robot) and the controller, as
//! specified in `docs/can-protocol.md`: frame ids, the vector codec with its
//! reassembly and sequence-gap accounting, the status and command frames, and
//! the DBC generated from these definitions.
//!
//! Everything here is `no_std` and allocation-free; it works on raw frame
//! bytes so it is independent of any CAN driver.

pub mod command;
pub mod dbc;
pub mod ids;
pub mod obstacle;
pub mod status;
pub mod vector;

pub use command::Command;
pub use ids::{classify, Message, ID_BLOCK};
pub use status::{ControllerState, Counters, FaultCode, StatusReport};
pub use vector::{Assembler, Bus, Layout, SeqTracker};

/// Why a received frame of the controller's id block was rejected. Every
/// variant is counted in the status frame's `bad_frames` counter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// Data length differs from the one the protocol fixes for this message.
    BadLength {
        /// The message the frame's id belongs to.
        message: Message,
        /// Length received.
        found: usize,
        /// Length required.
        expected: usize,
    },
    /// Part index outside `0..parts`.
    BadPart {
        /// Part index received.
        part: u8,
        /// Number of parts of the vector.
        parts: u8,
    },
    /// An id of the controller's block that no message uses.
    ReservedId {
        /// Offset of the id from the base id.
        offset: u16,
    },
    /// A remote or extended-id frame where a standard data frame is required.
    NotStandardData,
    /// A command byte that names no command.
    UnknownCommand {
        /// The byte received.
        code: u8,
    },
    /// A frame the controller only sends (VELOCITY, STATUS) seen on the bus.
    WrongDirection {
        /// The message the id belongs to.
        message: Message,
    },
    /// An obstacle id above [`obstacle::MAX_OBSTACLE_ID`].
    ObstacleId {
        /// The id received.
        id: u8,
    },
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            FrameError::BadLength {
                message,
                found,
                expected,
            } => write!(
                f,
                "{} frame has {found} data bytes, the protocol requires {expected}",
                message.name()
            ),
            FrameError::BadPart { part, parts } => {
                write!(f, "part index {part} out of range 0..{parts}")
            }
            FrameError::ReservedId { offset } => {
                write!(f, "id base+{offset} is reserved in the controller's block")
            }
            FrameError::NotStandardData => {
                write!(f, "remote or extended-id frame in the controller's block")
            }
            FrameError::UnknownCommand { code } => write!(f, "unknown command code {code}"),
            FrameError::ObstacleId { id } => write!(
                f,
                "obstacle id {id} outside 0..={}",
                obstacle::MAX_OBSTACLE_ID
            ),
            FrameError::WrongDirection { message } => write!(
                f,
                "{} is sent by the controller, never to it",
                message.name()
            ),
        }
    }
}

impl core::error::Error for FrameError {}
