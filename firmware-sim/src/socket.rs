//! A SocketCAN socket as the control loop's driver.
//!
//! Two things a SocketCAN socket does differently from an MCU's CAN
//! peripheral, which [`Driver`] smooths over so that the loop sees what it
//! would see on an MCU:
//!
//! - **A full transmit queue is `ENOBUFS`**, not `EAGAIN`, even on a
//!   non-blocking socket: a frame sent while the interface's queue (10
//!   frames by default on a CAN interface) is full fails at once. An MCU's
//!   driver reports a full mailbox as `WouldBlock`, and the loop offers such
//!   a frame again (every [`firmware_sim::runner::TX_RETRY_NS`]) until its
//!   period ends; the driver gives `ENOBUFS` that
//!   meaning, so a burst that overfills the queue for a moment waits for the
//!   bus to drain instead of losing frames.
//! - **An interface that goes away unbinds the socket for good.** When a
//!   USB adapter is unplugged (or the interface deleted), the socket gets
//!   one `ENODEV` and then fails every send with `ENXIO` and receives
//!   nothing, even once an interface of that name is back. The driver then
//!   opens the socket again by name, every [`REOPEN_EVERY`], until that
//!   succeeds; meanwhile sends fail (the loop counts them in `tx_dropped`)
//!   and nothing is received (the input times out, the controller holds).

use std::io;
use std::time::{Duration, Instant};

use embedded_can::nb::Can;
use ncds_embedded::can::ID_BLOCK;
use socketcan::{CanFdSocket, CanFilter, CanSocket, Socket, SocketOptions};

/// How often a driver whose interface went away tries to open it again.
pub const REOPEN_EVERY: Duration = Duration::from_millis(100);

/// A socket the controller can open on an interface by name, set up as
/// the loop needs it: non-blocking, the controller's id block, every CAN
/// error class.
pub trait Open: Sized {
    /// Opens and sets up the socket for the block at `base` on `iface`.
    fn open_on(iface: &str, base: u16) -> io::Result<Self>;
}

/// Acceptance filters for the controller's id block (standard ids only, data
/// and remote frames), as an MCU's CAN peripheral would be configured: other
/// nodes' traffic never reaches the loop.
fn block_filters(base: u16) -> Vec<CanFilter> {
    const EFF_FLAG: u32 = 0x8000_0000;
    (0..ID_BLOCK)
        .map(|k| CanFilter::new((base + k) as u32, 0x7FF | EFF_FLAG))
        .collect()
}

/// The set-up both socket kinds share. The socket also takes every class
/// of CAN error frame (bus-off, error-passive, missing acknowledgement, …),
/// which the loop counts as `rx_errors`.
fn set_up<S: Socket + SocketOptions>(sock: S, base: u16) -> io::Result<S> {
    sock.set_nonblocking(true)?;
    sock.set_filters(&block_filters(base))?;
    sock.set_error_filter_accept_all()?;
    Ok(sock)
}

impl Open for CanSocket {
    fn open_on(iface: &str, base: u16) -> io::Result<Self> {
        set_up(CanSocket::open(iface)?, base)
    }
}

impl Open for CanFdSocket {
    fn open_on(iface: &str, base: u16) -> io::Result<Self> {
        set_up(CanFdSocket::open(iface)?, base)
    }
}

/// The loop's driver on a SocketCAN socket (see the module's text).
pub struct Driver<S> {
    sock: S,
    iface: String,
    base: u16,
    /// Set while the interface is gone: when to try opening it next.
    reopen_at: Option<Instant>,
    /// The wait between two tries ([`REOPEN_EVERY`]).
    reopen_every: Duration,
}

/// Whether `e` is SocketCAN's "transmit queue full".
pub fn is_queue_full(e: &socketcan::Error) -> bool {
    errno(e) == Some(libc::ENOBUFS)
}

/// Whether `e` says the socket lost its interface: `ENODEV` (reported once
/// when the interface goes) or `ENXIO` (every send after).
pub fn is_interface_gone(e: &socketcan::Error) -> bool {
    matches!(errno(e), Some(libc::ENODEV | libc::ENXIO))
}

fn errno(e: &socketcan::Error) -> Option<i32> {
    match e {
        socketcan::Error::Io(io) => io.raw_os_error(),
        _ => None,
    }
}

impl<S: Open> Driver<S> {
    /// Opens the socket on `iface` for the block at `base`.
    pub fn open(iface: &str, base: u16) -> io::Result<Self> {
        Ok(Self::new(
            S::open_on(iface, base)?,
            iface,
            base,
            REOPEN_EVERY,
        ))
    }

    fn new(sock: S, iface: &str, base: u16, reopen_every: Duration) -> Self {
        Driver {
            sock,
            iface: iface.to_string(),
            base,
            reopen_at: None,
            reopen_every,
        }
    }

    /// Whether the socket is usable, opening it again if its interface went
    /// away and the time for the next try has come.
    fn usable(&mut self) -> bool {
        let Some(at) = self.reopen_at else {
            return true;
        };
        let now = Instant::now();
        if now < at {
            return false;
        }
        match S::open_on(&self.iface, self.base) {
            Ok(sock) => {
                self.sock = sock;
                self.reopen_at = None;
                eprintln!("firmware-sim: {} is back: socket opened again", self.iface);
                true
            }
            Err(_) => {
                self.reopen_at = Some(now + self.reopen_every);
                false
            }
        }
    }

    /// Notes an error of the socket: if it lost its interface, the driver
    /// starts opening it again.
    fn note(&mut self, e: &socketcan::Error) {
        if is_interface_gone(e) && self.reopen_at.is_none() {
            eprintln!(
                "firmware-sim: {} is gone ({e}): opening it again every {} ms",
                self.iface,
                self.reopen_every.as_millis()
            );
            self.reopen_at = Some(Instant::now() + self.reopen_every);
        }
    }
}

fn gone_error() -> socketcan::Error {
    io::Error::from_raw_os_error(libc::ENXIO).into()
}

impl<S: Can<Error = socketcan::Error> + Open> Can for Driver<S> {
    type Frame = S::Frame;
    type Error = socketcan::Error;

    fn transmit(&mut self, frame: &S::Frame) -> nb::Result<Option<S::Frame>, socketcan::Error> {
        if !self.usable() {
            return Err(nb::Error::Other(gone_error()));
        }
        match self.sock.transmit(frame) {
            Err(nb::Error::Other(e)) if is_queue_full(&e) => Err(nb::Error::WouldBlock),
            Err(nb::Error::Other(e)) => {
                self.note(&e);
                Err(nb::Error::Other(e))
            }
            other => other,
        }
    }

    fn receive(&mut self) -> nb::Result<S::Frame, socketcan::Error> {
        if !self.usable() {
            return Err(nb::Error::WouldBlock);
        }
        match self.sock.receive() {
            Err(nb::Error::Other(e)) => {
                self.note(&e);
                Err(nb::Error::Other(e))
            }
            other => other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    thread_local! {
        /// The fake interface: whether it exists, and the errno each new
        /// send of the socket open on it returns (0: sent).
        static IFACE: RefCell<(bool, i32)> = const { RefCell::new((true, 0)) };
        /// Sockets opened so far.
        static OPENED: RefCell<usize> = const { RefCell::new(0) };
    }

    fn set_iface(exists: bool, send_errno: i32) {
        IFACE.with(|i| *i.borrow_mut() = (exists, send_errno));
    }

    /// A socket on the fake interface; one opened before the interface
    /// went away stays unbound (`ENXIO`), as a SocketCAN socket does.
    struct Fake {
        /// Set once the interface went away under it: for good.
        unbound: bool,
    }

    impl Open for Fake {
        fn open_on(_: &str, _: u16) -> io::Result<Self> {
            if !IFACE.with(|i| i.borrow().0) {
                return Err(io::Error::from_raw_os_error(libc::ENODEV));
            }
            OPENED.with(|o| *o.borrow_mut() += 1);
            Ok(Fake { unbound: false })
        }
    }

    impl Can for Fake {
        type Frame = socketcan::CanFrame;
        type Error = socketcan::Error;
        fn transmit(&mut self, _: &Self::Frame) -> nb::Result<Option<Self::Frame>, Self::Error> {
            let (exists, errno) = IFACE.with(|i| *i.borrow());
            self.unbound |= !exists;
            let errno = if self.unbound { libc::ENXIO } else { errno };
            if errno == 0 {
                Ok(None)
            } else {
                Err(nb::Error::Other(io::Error::from_raw_os_error(errno).into()))
            }
        }
        fn receive(&mut self) -> nb::Result<Self::Frame, Self::Error> {
            Err(nb::Error::WouldBlock)
        }
    }

    fn frame() -> socketcan::CanFrame {
        use embedded_can::Frame;
        socketcan::CanFrame::new(embedded_can::StandardId::new(0x123).unwrap(), &[1, 2]).unwrap()
    }

    fn driver() -> Driver<Fake> {
        set_iface(true, 0);
        Driver::new(
            Fake::open_on("can0", 0x120).unwrap(),
            "can0",
            0x120,
            Duration::ZERO,
        )
    }

    fn errno_of(r: nb::Result<Option<socketcan::CanFrame>, socketcan::Error>) -> Option<i32> {
        match r {
            Err(nb::Error::Other(e)) => errno(&e),
            _ => None,
        }
    }

    #[test]
    fn a_full_queue_is_would_block_and_other_errors_stay_errors() {
        let mut d = driver();
        set_iface(true, libc::ENOBUFS);
        assert!(matches!(d.transmit(&frame()), Err(nb::Error::WouldBlock)));
        for e in [libc::ENETDOWN, libc::EIO, libc::EINVAL] {
            set_iface(true, e);
            assert_eq!(errno_of(d.transmit(&frame())), Some(e));
            assert!(d.reopen_at.is_none(), "errno {e} does not reopen");
        }
        set_iface(true, 0);
        assert!(d.transmit(&frame()).is_ok());
    }

    #[test]
    fn a_socket_whose_interface_went_away_is_opened_again_once_it_is_back() {
        let mut d = driver();
        assert!(d.transmit(&frame()).is_ok());
        // Unplugged: the socket fails with ENXIO and reopening fails too.
        set_iface(false, 0);
        assert_eq!(errno_of(d.transmit(&frame())), Some(libc::ENXIO));
        assert!(d.reopen_at.is_some());
        assert_eq!(errno_of(d.transmit(&frame())), Some(libc::ENXIO));
        assert!(matches!(d.receive(), Err(nb::Error::WouldBlock)));
        // Plugged back in: the old socket would stay unbound, so only a
        // socket opened again sends.
        set_iface(true, 0);
        let before = OPENED.with(|o| *o.borrow());
        assert!(d.transmit(&frame()).is_ok());
        assert_eq!(OPENED.with(|o| *o.borrow()), before + 1, "opened again");
        assert!(d.reopen_at.is_none());
        assert!(d.transmit(&frame()).is_ok());
    }

    #[test]
    fn tries_to_reopen_wait_their_interval() {
        set_iface(true, 0);
        let mut d = Driver::new(
            Fake::open_on("can0", 0x120).unwrap(),
            "can0",
            0x120,
            Duration::from_secs(3600),
        );
        set_iface(false, 0);
        assert!(d.transmit(&frame()).is_err());
        set_iface(true, 0);
        let before = OPENED.with(|o| *o.borrow());
        // The interface is back, but the next try is an hour away: no open.
        assert_eq!(errno_of(d.transmit(&frame())), Some(libc::ENXIO));
        assert_eq!(OPENED.with(|o| *o.borrow()), before);
    }
}
