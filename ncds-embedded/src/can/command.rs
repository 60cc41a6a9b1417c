//! The COMMAND frame (host → controller, lowest id of the block): one byte.

use super::{FrameError, Message};

/// Data length of a COMMAND frame.
pub const COMMAND_LEN: usize = 1;

/// What the host asks the controller to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// Answer every state with zero velocity until `Resume`.
    Hold = 1,
    /// Leave a commanded hold.
    Resume = 2,
    /// Re-read and re-validate the flash image.
    Reload = 3,
    /// Send a last status and stop the controller.
    Stop = 4,
}

impl Command {
    /// All commands, in code order.
    pub const ALL: [Command; 4] = [
        Command::Hold,
        Command::Resume,
        Command::Reload,
        Command::Stop,
    ];

    /// The command's name in the DBC's value table.
    pub fn name(self) -> &'static str {
        match self {
            Command::Hold => "hold",
            Command::Resume => "resume",
            Command::Reload => "reload",
            Command::Stop => "stop",
        }
    }

    /// The frame's data.
    pub fn encode(self) -> [u8; COMMAND_LEN] {
        [self as u8]
    }

    /// Parses a COMMAND frame's data.
    pub fn decode(data: &[u8]) -> Result<Command, FrameError> {
        if data.len() != COMMAND_LEN {
            return Err(FrameError::BadLength {
                message: Message::Command,
                found: data.len(),
                expected: COMMAND_LEN,
            });
        }
        Command::ALL
            .iter()
            .copied()
            .find(|c| *c as u8 == data[0])
            .ok_or(FrameError::UnknownCommand { code: data[0] })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_round_trip_and_bad_ones_are_errors() {
        for c in Command::ALL {
            assert_eq!(Command::decode(&c.encode()), Ok(c));
        }
        assert_eq!(
            Command::decode(&[9]),
            Err(FrameError::UnknownCommand { code: 9 })
        );
        assert!(matches!(
            Command::decode(&[1, 0]),
            Err(FrameError::BadLength { .. })
        ));
        assert!(matches!(
            Command::decode(&[]),
            Err(FrameError::BadLength { .. })
        ));
    }
}
