//! The fixed-rate loop: every period, drain the receive queue (at most
//! [`FRAMES_PER_PERIOD`] frames), answer the states completed meanwhile
//! (the newest [`ANSWERS_PER_PERIOD`](crate::controller::ANSWERS_PER_PERIOD)
//! of them), run the time-driven work, send, then wait for the next period.
//! Written against `embedded_can::nb::Can` and [`Clock`]; no heap, no std.
//!
//! Under overload (states arriving faster than `f(x)`), a period computes
//! at most that many states, the newest; the older ones are counted as
//! `overload_dropped`. No queue of the controller's grows: the states wait
//! in the driver's receive queue, which the budget drains every period.

use embedded_can::{nb::Can, Frame, Id};

use ncds_embedded::can::status::STATUS_PAGES;
use ncds_embedded::can::{ControllerState, Message, StatusReport};

use crate::controller::{Controller, Request, RxFrame};
use crate::{Clock, Policy};

/// Why [`run`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// COMMAND stop.
    Stop,
    /// COMMAND reload: re-read the image and call [`run`] again.
    Reload,
    /// The caller's stop condition (e.g. SIGTERM).
    Shutdown,
}

/// How long the loop waits before it offers a frame the driver refused
/// for now (`WouldBlock`: a full transmit queue, on a slow bus or one where
/// no node acknowledges) again. It waits on the clock, asleep, rather than
/// spin: on a real-time thread a spin would hold its core until the
/// period ends, every period the bus stays full. A classic frame takes
/// 50–135 µs on a 1 Mbit/s bus, so a slot that frees is taken within about
/// one frame's time.
pub const TX_RETRY_NS: u64 = 50_000;

/// Sends everything the controller queued. A frame the driver keeps
/// refusing is offered again every [`TX_RETRY_NS`] until `deadline_ns`,
/// then dropped and counted.
pub fn flush<C: Can, K: Clock, P: Policy>(
    can: &mut C,
    clock: &mut K,
    ctl: &mut Controller<P>,
    deadline_ns: u64,
) {
    while let Some(out) = ctl.pop_out() {
        let Some(id) = embedded_can::StandardId::new(out.id) else {
            ctl.count_tx_dropped();
            continue;
        };
        let Some(frame) = C::Frame::new(id, out.data()) else {
            ctl.count_tx_dropped();
            continue;
        };
        loop {
            match can.transmit(&frame) {
                Ok(_) => break,
                Err(nb::Error::WouldBlock) => {
                    let now = clock.now_ns();
                    if now >= deadline_ns {
                        ctl.count_tx_dropped();
                        break;
                    }
                    clock.wait_until((now + TX_RETRY_NS).min(deadline_ns));
                }
                Err(_) => {
                    ctl.count_tx_dropped();
                    break;
                }
            }
        }
    }
}

fn rx_frame<F: Frame>(f: &F) -> RxFrame<'_> {
    let (id, extended) = match f.id() {
        Id::Standard(s) => (s.as_raw() as u32, false),
        Id::Extended(e) => (e.as_raw(), true),
    };
    RxFrame {
        id,
        extended,
        remote: f.is_remote_frame(),
        data: f.data(),
    }
}

/// Frames received per loop period at most, so that the timeout, the
/// heartbeat and the answer run every period however fast frames arrive.
/// 256 frames are 64 states of 4 parts; a 1 Mbit/s classic bus carries
/// about 9 frames per millisecond, CAN FD at 8 Mbit/s about 25.
pub const FRAMES_PER_PERIOD: usize = 256;

/// Runs the loop until a stop or reload command, or until `should_stop`.
/// A final STATUS burst is sent before returning.
pub fn run<C: Can, K: Clock, P: Policy>(
    can: &mut C,
    clock: &mut K,
    ctl: &mut Controller<P>,
    mut should_stop: impl FnMut() -> bool,
) -> Exit {
    let period = ctl.config().period_ns.max(1);
    let mut next = clock.now_ns() + period;
    loop {
        if should_stop() {
            return finish(can, clock, ctl, next, Exit::Shutdown);
        }
        for _ in 0..FRAMES_PER_PERIOD {
            let request = match can.receive() {
                Ok(frame) => ctl.on_frame(clock, rx_frame(&frame)),
                Err(nb::Error::WouldBlock) => break,
                Err(nb::Error::Other(_)) => {
                    ctl.count_rx_error();
                    Request::Continue
                }
            };
            flush(can, clock, ctl, next);
            match request {
                Request::Continue => {}
                Request::Reload => return finish(can, clock, ctl, next, Exit::Reload),
                Request::Stop => return finish(can, clock, ctl, next, Exit::Stop),
            }
        }
        while ctl.answer_next(clock) {
            flush(can, clock, ctl, next);
        }
        let now = clock.now_ns();
        ctl.tick(now);
        flush(can, clock, ctl, next);
        let now = clock.now_ns();
        if now > next {
            ctl.count_deadline_miss();
            // Back onto the period grid: the periods the work overran are
            // skipped, not replayed, and the next one starts on time.
            next += (now - next).div_ceil(period) * period;
        }
        clock.wait_until(next);
        next += period;
    }
}

fn finish<C: Can, K: Clock, P: Policy>(
    can: &mut C,
    clock: &mut K,
    ctl: &mut Controller<P>,
    deadline: u64,
    exit: Exit,
) -> Exit {
    let until = deadline.max(clock.now_ns() + 10_000_000);
    // States that completed before the command are answered first.
    while ctl.answer_next(clock) {
        flush(can, clock, ctl, until);
    }
    ctl.queue_status();
    flush(can, clock, ctl, until);
    exit
}

/// Sends a STATUS burst in state `booting` (counters of `previous`, if a
/// reload) before the image is validated, best effort: a frame the driver
/// refuses is skipped.
pub fn announce_boot<C: Can>(can: &mut C, base: u16, previous: Option<&StatusReport>) {
    let mut report = previous.copied().unwrap_or(StatusReport::booting());
    report.state = ControllerState::Booting;
    report.detail = 0;
    report.model_id = 0;
    let Some(id) = embedded_can::StandardId::new(Message::Status.id(base)) else {
        return;
    };
    for page in 0..STATUS_PAGES {
        if let Some(frame) = C::Frame::new(id, &report.encode_page(page)) {
            let _ = can.transmit(&frame);
        }
    }
}
