//! Frame identifiers: every controller owns a block of [`ID_BLOCK`] standard
//! (11-bit) ids starting at its base id; the offsets fix the priority
//! (lowest id wins arbitration).

use super::FrameError;

/// Ids a controller owns, starting at its base id.
pub const ID_BLOCK: u16 = 8;
/// Largest standard (11-bit) id.
pub const MAX_STANDARD_ID: u16 = 0x7FF;
/// Largest base id (the block must fit in 11 bits).
pub const MAX_BASE_ID: u16 = MAX_STANDARD_ID + 1 - ID_BLOCK;

/// The protocol's messages, with their id offset from the base id.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Message {
    /// Host → controller: hold, resume, reload, stop. Highest priority.
    Command = 0,
    /// Host → controller: the robot's state vector.
    State = 1,
    /// Controller → host: the commanded velocity answering a state.
    Velocity = 2,
    /// Controller → host: state, counters and model id (heartbeat).
    Status = 3,
    /// Host → controller: add or replace an obstacle.
    ObstacleSet = 4,
    /// Host → controller: an obstacle's new centre and velocity.
    ObstacleMove = 5,
    /// Host → controller: remove one obstacle or all.
    ObstacleRemove = 6,
}

impl Message {
    /// All messages, in id order.
    pub const ALL: [Message; 7] = [
        Message::Command,
        Message::State,
        Message::Velocity,
        Message::Status,
        Message::ObstacleSet,
        Message::ObstacleMove,
        Message::ObstacleRemove,
    ];

    /// The message's name in the DBC.
    pub fn name(self) -> &'static str {
        match self {
            Message::Command => "COMMAND",
            Message::State => "STATE",
            Message::Velocity => "VELOCITY",
            Message::Status => "STATUS",
            Message::ObstacleSet => "OBSTACLE_SET",
            Message::ObstacleMove => "OBSTACLE_MOVE",
            Message::ObstacleRemove => "OBSTACLE_REMOVE",
        }
    }

    /// The message's id for a controller at `base`.
    pub fn id(self, base: u16) -> u16 {
        base + self as u16
    }
}

/// Whether `base` is a usable base id (its whole block is 11-bit).
pub fn valid_base(base: u16) -> bool {
    base <= MAX_BASE_ID
}

/// Which message a standard id is for a controller at `base`: `None` for ids
/// outside the block (other nodes' traffic, to be ignored silently),
/// `Some(Err)` for reserved ids inside it.
pub fn classify(base: u16, id: u16) -> Option<Result<Message, FrameError>> {
    let offset = id.checked_sub(base)?;
    if offset >= ID_BLOCK {
        return None;
    }
    Some(
        Message::ALL
            .iter()
            .copied()
            .find(|m| *m as u16 == offset)
            .ok_or(FrameError::ReservedId { offset }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classify_splits_block_from_foreign_ids() {
        assert_eq!(classify(0x100, 0x0FF), None);
        assert_eq!(classify(0x100, 0x108), None);
        assert_eq!(classify(0x100, 0x100), Some(Ok(Message::Command)));
        assert_eq!(classify(0x100, 0x103), Some(Ok(Message::Status)));
        assert_eq!(classify(0x100, 0x106), Some(Ok(Message::ObstacleRemove)));
        assert_eq!(
            classify(0x100, 0x107),
            Some(Err(FrameError::ReservedId { offset: 7 }))
        );
        assert!(valid_base(MAX_BASE_ID) && !valid_base(MAX_BASE_ID + 1));
    }
}
