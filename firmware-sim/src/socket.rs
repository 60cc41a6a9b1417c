//! A SocketCAN socket as the control loop's driver.
//!
//! SocketCAN reports a full transmit queue as `ENOBUFS`, not as
//! `EAGAIN`, even on a non-blocking socket: a frame sent while the
//! interface's queue (10 frames by default on a CAN interface) is full
//! fails at once. An MCU's driver reports a full mailbox as `WouldBlock`,
//! and the loop offers such a frame again until its period ends. [`Driver`]
//! gives the socket the same meaning, so a burst (a STATUS burst beside
//! several answers) that overfills the queue for a moment waits for the bus
//! to drain instead of losing frames.

use embedded_can::nb::Can;

/// A socket whose `ENOBUFS` is `WouldBlock` (see the module's text).
pub struct Driver<S>(pub S);

/// Whether `e` is SocketCAN's "transmit queue full".
pub fn is_queue_full(e: &socketcan::Error) -> bool {
    matches!(e, socketcan::Error::Io(io) if io.raw_os_error() == Some(libc::ENOBUFS))
}

impl<S: Can<Error = socketcan::Error>> Can for Driver<S> {
    type Frame = S::Frame;
    type Error = socketcan::Error;

    fn transmit(&mut self, frame: &S::Frame) -> nb::Result<Option<S::Frame>, socketcan::Error> {
        match self.0.transmit(frame) {
            Err(nb::Error::Other(e)) if is_queue_full(&e) => Err(nb::Error::WouldBlock),
            other => other,
        }
    }

    fn receive(&mut self) -> nb::Result<S::Frame, socketcan::Error> {
        self.0.receive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io;

    /// A socket stand-in that fails every send with one errno.
    struct Failing(i32);

    impl Can for Failing {
        type Frame = socketcan::CanFrame;
        type Error = socketcan::Error;
        fn transmit(&mut self, _: &Self::Frame) -> nb::Result<Option<Self::Frame>, Self::Error> {
            Err(nb::Error::Other(
                io::Error::from_raw_os_error(self.0).into(),
            ))
        }
        fn receive(&mut self) -> nb::Result<Self::Frame, Self::Error> {
            Err(nb::Error::WouldBlock)
        }
    }

    fn frame() -> socketcan::CanFrame {
        use embedded_can::Frame;
        socketcan::CanFrame::new(embedded_can::StandardId::new(0x123).unwrap(), &[1, 2]).unwrap()
    }

    #[test]
    fn a_full_queue_is_would_block_and_other_errors_stay_errors() {
        let mut full = Driver(Failing(libc::ENOBUFS));
        assert!(matches!(
            full.transmit(&frame()),
            Err(nb::Error::WouldBlock)
        ));
        for errno in [libc::ENETDOWN, libc::EIO, libc::EINVAL] {
            let mut down = Driver(Failing(errno));
            match down.transmit(&frame()) {
                Err(nb::Error::Other(e)) => {
                    assert!(!is_queue_full(&e));
                    assert!(
                        matches!(&e, socketcan::Error::Io(io) if io.raw_os_error() == Some(errno))
                    );
                }
                other => panic!("errno {errno}: {other:?}"),
            }
        }
    }
}
