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

/// The loopback's error: what [`TxMode::Fail`] and [`Loopback::rx_errors`]
/// inject, and what `transmit` returns once [`Loopback::sent`] is full.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoopError;

impl embedded_can::Error for LoopError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Overrun
    }
}

/// Frames the bus buffers in each direction.
pub const LOOP_DEPTH: usize = 512;

/// What the loopback's `transmit` does with the frames it is given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TxMode {
    /// Takes them into [`Loopback::sent`].
    #[default]
    Accept,
    /// Refuses them for now (`WouldBlock`), as a driver does whose
    /// mailboxes stay full on a bus where no node acknowledges.
    Busy,
    /// Refuses them with an error, as SocketCAN does on an interface that
    /// is down.
    Fail,
}

/// Two queues: host → controller (`to_controller`) and back (`sent`),
/// with the faults a driver reports injected on demand.
#[derive(Default)]
pub struct Loopback {
    /// Frames waiting for the controller.
    pub to_controller: Deque<LoopFrame, LOOP_DEPTH>,
    /// Frames the controller sent.
    pub sent: Deque<LoopFrame, LOOP_DEPTH>,
    /// What `transmit` does.
    pub tx: TxMode,
    /// Errors `receive` reports before it hands out the next frame (one per
    /// call), as a driver reports CAN error frames.
    pub rx_errors: usize,
    /// `transmit` calls refused, busy or failed (the loop offers a busy
    /// frame again until its period ends, so that counts each offer).
    pub tx_refused: usize,
}

impl embedded_can::nb::Can for Loopback {
    type Frame = LoopFrame;
    type Error = LoopError;

    fn transmit(&mut self, frame: &LoopFrame) -> nb::Result<Option<LoopFrame>, LoopError> {
        let refused = match self.tx {
            TxMode::Accept => match self.sent.push_back(*frame) {
                Ok(()) => return Ok(None),
                Err(_) => nb::Error::Other(LoopError),
            },
            TxMode::Busy => nb::Error::WouldBlock,
            TxMode::Fail => nb::Error::Other(LoopError),
        };
        self.tx_refused += 1;
        Err(refused)
    }

    fn receive(&mut self) -> nb::Result<LoopFrame, LoopError> {
        if self.rx_errors > 0 {
            self.rx_errors -= 1;
            return Err(nb::Error::Other(LoopError));
        }
        self.to_controller.pop_front().ok_or(nb::Error::WouldBlock)
    }
}
