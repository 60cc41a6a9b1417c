//! Lock-step replay of a trace: the controller fed frame by frame from a
//! candump log, its clock set to each frame's timestamp (no wall clock), and
//! every frame it sends written as a log line stamped with the timestamp of
//! the frame that caused it. `firmware-sim --replay` and the MCU image both
//! run this, so their outputs are comparable byte for byte.

use core::fmt::{self, Write};

use crate::clock::ManualClock;
use crate::controller::{Controller, Request, RxFrame};
use crate::trace::TraceFrame;
use crate::Policy;

/// CAN FD flags written for frames longer than 8 bytes: bit-rate switch.
pub const FD_FLAGS_BRS: u8 = 0x1;

/// The replay state: a controller and its manual clock.
pub struct Replay<P> {
    /// The controller.
    pub ctl: Controller<P>,
    clock: ManualClock,
    last_ts_us: u64,
}

impl<P: Policy> Replay<P> {
    /// Wraps a booted controller.
    pub fn new(ctl: Controller<P>) -> Self {
        Replay {
            ctl,
            clock: ManualClock::default(),
            last_ts_us: 0,
        }
    }

    fn drain<W: Write>(&mut self, out: &mut W, iface: &str) -> fmt::Result {
        while let Some(f) = self.ctl.pop_out() {
            let fd = (f.data().len() > 8).then_some(FD_FLAGS_BRS);
            let line = TraceFrame::new(self.last_ts_us, f.id as u32, false, fd, f.data());
            if let Some(line) = line {
                line.write_line(out, iface)?;
            }
        }
        Ok(())
    }

    /// Feeds one frame (time-driven work first, then the frame) and writes
    /// what the controller sends.
    pub fn feed<W: Write>(
        &mut self,
        frame: &TraceFrame,
        out: &mut W,
        iface: &str,
    ) -> Result<Request, fmt::Error> {
        self.last_ts_us = self.last_ts_us.max(frame.ts_us);
        self.clock.now = self.last_ts_us * 1000;
        self.ctl.tick(self.clock.now);
        self.drain(out, iface)?;
        let rx = RxFrame {
            id: frame.id,
            extended: frame.extended,
            remote: frame.remote,
            data: frame.data(),
        };
        let request = self.ctl.on_frame(&mut self.clock, rx);
        // Lock-step: one frame is a loop period, so nothing is superseded.
        while self.ctl.answer_next(&mut self.clock) {
            self.drain(out, iface)?;
        }
        self.drain(out, iface)?;
        Ok(request)
    }

    /// Ends the replay with a last STATUS burst (as on stop).
    pub fn finish<W: Write>(&mut self, out: &mut W, iface: &str) -> fmt::Result {
        self.ctl.queue_status();
        self.drain(out, iface)
    }
}
