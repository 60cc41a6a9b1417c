//! An in-memory CAN bus implementing `embedded_can::nb::Can`: the host side
//! pushes frames for the controller and reads what it sent. For host-side
//! tests of the loop without SocketCAN.

use embedded_can::{ErrorKind, Frame, Id};
use heapless::Deque;

/// A classic or FD data/remote frame with up to 64 data bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoopFrame {
    id: Id,
    remote: bool,
    len: u8,
    data: [u8; 64],
}

impl Frame for LoopFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 64 {
            return None;
        }
        let mut d = [0u8; 64];
        d[..data.len()].copy_from_slice(data);
        Some(LoopFrame {
            id: id.into(),
            remote: false,
            len: data.len() as u8,
            data: d,
        })
    }
    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        let mut f = Self::new(id, &[])?;
        f.remote = true;
        f.len = dlc.min(8) as u8;
        Some(f)
    }
    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }
    fn is_remote_frame(&self) -> bool {
        self.remote
    }
    fn id(&self) -> Id {
        self.id
    }
    fn dlc(&self) -> usize {
        self.len as usize
    }
    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..self.len as usize]
        }
    }
}

/// The loopback's error (never produced by `receive`/`transmit` except
/// `Overrun` when the controller's send queue is full).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoopError;

impl embedded_can::Error for LoopError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Overrun
    }
}

/// Frames the bus buffers in each direction.
pub const LOOP_DEPTH: usize = 512;

/// Two queues: host → controller (`to_controller`) and back (`sent`).
#[derive(Default)]
pub struct Loopback {
    /// Frames waiting for the controller.
    pub to_controller: Deque<LoopFrame, LOOP_DEPTH>,
    /// Frames the controller sent.
    pub sent: Deque<LoopFrame, LOOP_DEPTH>,
}

impl embedded_can::nb::Can for Loopback {
    type Frame = LoopFrame;
    type Error = LoopError;

    fn transmit(&mut self, frame: &LoopFrame) -> nb::Result<Option<LoopFrame>, LoopError> {
        self.sent
            .push_back(*frame)
            .map(|_| None)
            .map_err(|_| nb::Error::Other(LoopError))
    }

    fn receive(&mut self) -> nb::Result<LoopFrame, LoopError> {
        self.to_controller.pop_front().ok_or(nb::Error::WouldBlock)
    }
}
