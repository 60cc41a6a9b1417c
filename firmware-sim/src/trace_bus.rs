//! A CAN bus played from a candump trace at the trace's own pace: `receive`
//! hands out the trace's next frame once the clock has reached its
//! timestamp (the first frame is due when the bus is made), `transmit`
//! writes each frame as a candump line stamped with the time it was sent,
//! on the trace's time axis, so that input and output share one clock.
//! The time spent reading and writing the trace is taken out of the
//! clock's ([`SharedClock::hide_ns`]): the loop runs as on a driver whose
//! receive and transmit only touch a mailbox.
//!
//! With it the fixed-rate loop ([`crate::runner::run`]) runs against a
//! recorded host on a board without a CAN controller: the MCU image under
//! QEMU, whose instruction-counted clock then decides whether each period's
//! work ends in time. Unlike the lock-step [`crate::replay`], frames that
//! arrive while the loop computes wait for the next period, and a period
//! that overruns is counted as a deadline miss.

use core::cell::Cell;
use core::fmt::Write;

use embedded_can::{ExtendedId, Frame, Id, StandardId};

use crate::clock::SharedClock;
use crate::loopback::{LoopError, LoopFrame};
use crate::replay::FD_FLAGS_BRS;
use crate::trace::TraceFrame;

/// The bus: the trace's frames in, the controller's frames out to `W`.
pub struct TraceBus<'c, C, I, W> {
    clock: &'c C,
    frames: I,
    next: Option<TraceFrame>,
    /// Clock time at which the first frame is due, and its timestamp (µs).
    origin_ns: u64,
    first_us: Option<u64>,
    ended: &'c Cell<Option<u64>>,
    out: W,
    iface: &'c str,
    write_failed: bool,
    io_ns: u64,
}

impl<'c, C: SharedClock, I: Iterator<Item = TraceFrame>, W: Write> TraceBus<'c, C, I, W> {
    /// A bus playing `frames` from now on, writing what it is given to `out`
    /// with interface name `iface`. Once the last frame has been handed out,
    /// `ended` holds the clock time at which the bus found the trace
    /// exhausted (the loop's stop condition reads it).
    pub fn new(
        clock: &'c C,
        mut frames: I,
        out: W,
        iface: &'c str,
        ended: &'c Cell<Option<u64>>,
    ) -> Self {
        let next = frames.next();
        TraceBus {
            clock,
            first_us: next.map(|f| f.ts_us),
            next,
            frames,
            origin_ns: clock.now_ns(),
            ended,
            out,
            iface,
            write_failed: false,
            io_ns: 0,
        }
    }

    /// Makes the trace's first frame due now, as for a host that starts
    /// sending once the controller is past `booting` (docs/can-protocol.md,
    /// *Boot and a bad image*): a controller that validates its image
    /// after announcing its boot calls this when it is done. Frames it sent
    /// before keep their stamps, at the trace's first timestamp or after.
    pub fn start_trace_now(&mut self) {
        self.origin_ns = self.clock.now_ns();
    }

    /// Whether a line could not be written.
    pub fn write_failed(&self) -> bool {
        self.write_failed
    }

    /// Nanoseconds spent inside `receive` and `transmit` (reading and
    /// writing the trace: what this bus costs beyond a CAN driver's
    /// mailbox access), each taken out of the clock's time
    /// ([`SharedClock::hide_ns`]).
    pub fn io_ns(&self) -> u64 {
        self.io_ns
    }

    fn spent_since(&mut self, start: u64) {
        let ns = self.clock.now_ns().saturating_sub(start);
        self.io_ns += ns;
        self.clock.hide_ns(ns);
    }

    /// The output, e.g. to flush it.
    pub fn out(&mut self) -> &mut W {
        &mut self.out
    }

    /// The trace time (µs) of clock time `ns`.
    fn trace_us(&self, ns: u64) -> u64 {
        self.first_us
            .unwrap_or(0)
            .saturating_add(ns.saturating_sub(self.origin_ns) / 1000)
    }

    /// The clock time at which a frame stamped `ts_us` is due.
    fn due_ns(&self, ts_us: u64) -> u64 {
        let since_first = ts_us.saturating_sub(self.first_us.unwrap_or(ts_us));
        self.origin_ns
            .saturating_add(since_first.saturating_mul(1000))
    }

    fn poll(&mut self, now: u64) -> nb::Result<LoopFrame, LoopError> {
        loop {
            let Some(f) = self.next.or_else(|| self.frames.next()) else {
                if self.ended.get().is_none() {
                    self.ended.set(Some(now));
                }
                return Err(nb::Error::WouldBlock);
            };
            if now < self.due_ns(f.ts_us) {
                self.next = Some(f);
                return Err(nb::Error::WouldBlock);
            }
            self.next = None;
            if let Some(frame) = to_frame(&f) {
                return Ok(frame);
            }
        }
    }
}

/// The driver's frame for a trace line (`None` only for an id the parser
/// would not have accepted).
fn to_frame(f: &TraceFrame) -> Option<LoopFrame> {
    let id: Id = if f.extended {
        ExtendedId::new(f.id)?.into()
    } else {
        StandardId::new(u16::try_from(f.id).ok()?)?.into()
    };
    if f.remote {
        LoopFrame::new_remote(id, 0)
    } else {
        LoopFrame::new(id, f.data())
    }
}

impl<C: SharedClock, I: Iterator<Item = TraceFrame>, W: Write> embedded_can::nb::Can
    for TraceBus<'_, C, I, W>
{
    type Frame = LoopFrame;
    type Error = LoopError;

    fn transmit(&mut self, frame: &LoopFrame) -> nb::Result<Option<LoopFrame>, LoopError> {
        let start = self.clock.now_ns();
        let (id, extended) = match frame.id() {
            Id::Standard(s) => (s.as_raw() as u32, false),
            Id::Extended(e) => (e.as_raw(), true),
        };
        let fd = (frame.data().len() > 8).then_some(FD_FLAGS_BRS);
        match TraceFrame::new(self.trace_us(start), id, extended, fd, frame.data()) {
            Some(line) => self.write_failed |= line.write_line(&mut self.out, self.iface).is_err(),
            None => self.write_failed = true,
        }
        self.spent_since(start);
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<LoopFrame, LoopError> {
        let start = self.clock.now_ns();
        let got = self.poll(start);
        self.spent_since(start);
        got
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use embedded_can::nb::Can;
    use heapless::String;

    /// A manual clock standing at `ns`.
    fn at(ns: u64) -> ManualClock {
        ManualClock {
            now: ns,
            per_read_ns: 0,
        }
    }

    fn frame(ts_us: u64, id: u32, data: &[u8]) -> TraceFrame {
        TraceFrame::new(ts_us, id, false, None, data).unwrap()
    }

    #[test]
    fn frames_arrive_at_their_time_and_answers_are_stamped_on_the_trace_axis() {
        let clock = Cell::new(at(5_000_000));
        let ended = Cell::new(None);
        let trace = [frame(2_000_000, 0x101, &[1]), frame(2_001_500, 0x101, &[2])];
        let mut out = String::<256>::new();
        let mut bus = TraceBus::new(&clock, trace.into_iter(), &mut out, "can0", &ended);
        assert_eq!(bus.receive().unwrap().data(), &[1]);
        assert!(matches!(bus.receive(), Err(nb::Error::WouldBlock)));
        clock.set(at(6_499_999));
        assert!(matches!(bus.receive(), Err(nb::Error::WouldBlock)));
        clock.set(at(6_500_000));
        assert_eq!(bus.receive().unwrap().data(), &[2]);
        assert_eq!(ended.get(), None);
        assert!(matches!(bus.receive(), Err(nb::Error::WouldBlock)));
        assert_eq!(ended.get(), Some(6_500_000));
        clock.set(at(7_750_000));
        let answer = LoopFrame::new(StandardId::new(0x102).unwrap(), &[9; 12]).unwrap();
        bus.transmit(&answer).unwrap();
        assert!(!bus.write_failed());
        assert_eq!(bus.io_ns(), 0);
        assert_eq!(
            bus.out().as_str(),
            "(2.002750) can0 102##1090909090909090909090909\n"
        );
    }

    #[test]
    fn a_trace_started_late_is_due_from_then_on() {
        let clock = Cell::new(at(1_000_000));
        let ended = Cell::new(None);
        let trace = [frame(3_000_000, 0x101, &[1]), frame(3_000_400, 0x101, &[2])];
        let mut out = String::<256>::new();
        let mut bus = TraceBus::new(&clock, trace.into_iter(), &mut out, "can0", &ended);
        let status = LoopFrame::new(StandardId::new(0x103).unwrap(), &[0]).unwrap();
        bus.transmit(&status).unwrap();
        // Validation takes 2 ms: the first frame, due at once, waits for it.
        clock.set(at(3_000_000));
        bus.start_trace_now();
        assert_eq!(bus.receive().unwrap().data(), &[1]);
        clock.set(at(3_399_999));
        assert!(matches!(bus.receive(), Err(nb::Error::WouldBlock)));
        clock.set(at(3_400_000));
        assert_eq!(bus.receive().unwrap().data(), &[2]);
        bus.transmit(&status).unwrap();
        assert_eq!(
            bus.out().as_str(),
            "(3.000000) can0 103#00\n(3.000400) can0 103#00\n"
        );
    }

    /// A clock whose readings cost 3 ns and which keeps what it is told to
    /// hide.
    #[derive(Default)]
    struct Hiding {
        raw: Cell<u64>,
        hidden: Cell<u64>,
    }

    impl SharedClock for Hiding {
        fn now_ns(&self) -> u64 {
            self.raw.set(self.raw.get() + 3);
            self.raw.get() - self.hidden.get()
        }
        fn wait_until(&self, _deadline_ns: u64) {}
        fn hide_ns(&self, ns: u64) {
            self.hidden.set(self.hidden.get() + ns);
        }
    }

    #[test]
    fn the_time_spent_in_the_bus_is_hidden_from_the_clock() {
        let clock = Hiding::default();
        let ended = Cell::new(None);
        let trace = [frame(0, 0x101, &[1]), frame(0, 0x101, &[2])];
        let mut out = String::<256>::new();
        let mut bus = TraceBus::new(&clock, trace.into_iter(), &mut out, "can0", &ended);
        for _ in 0..3 {
            let _ = bus.receive();
        }
        let answer = LoopFrame::new(StandardId::new(0x102).unwrap(), &[1]).unwrap();
        bus.transmit(&answer).unwrap();
        // Four calls, each reading the clock at entry and exit: 3 ns each.
        assert_eq!(bus.io_ns(), 12);
        assert_eq!(clock.hidden.get(), 12);
        assert_eq!(bus.out().as_str(), "(0.000000) can0 102#01\n");
    }

    #[test]
    fn timestamps_at_the_ends_of_the_range_neither_wrap_nor_panic() {
        let clock = Cell::new(at(u64::MAX - 10_000));
        let ended = Cell::new(None);
        let trace = [frame(u64::MAX, 0x101, &[1]), frame(0, 0x101, &[2])];
        let mut out = String::<256>::new();
        let mut bus = TraceBus::new(&clock, trace.into_iter(), &mut out, "can0", &ended);
        assert_eq!(bus.receive().unwrap().data(), &[1]);
        // A timestamp before the first one is due at once.
        assert_eq!(bus.receive().unwrap().data(), &[2]);
        clock.set(at(u64::MAX));
        let answer = LoopFrame::new(StandardId::new(0x102).unwrap(), &[]).unwrap();
        bus.transmit(&answer).unwrap();
        assert_eq!(bus.out().as_str(), "(18446744073709.551615) can0 102#\n");
    }
}
