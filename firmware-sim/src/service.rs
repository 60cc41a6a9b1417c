//! What `firmware-sim` tells a service manager (systemd's `sd_notify`
//! protocol, through the `sd-notify` crate): `READY=1` once the flash image
//! is judged and the loop starts, `RELOADING=1` at a reload command,
//! `STOPPING=1` at the end, a `STATUS=` line with the controller's state, and
//! with `WatchdogSec=` a `WATCHDOG=1` from the loop's wait at a quarter of
//! the watchdog's interval. So a unit with `WatchdogSec=` restarts a loop
//! that stops reaching its wait, as the MCU image's watchdog resets one.
//! Without `NOTIFY_SOCKET` in the environment every call does nothing.

use std::time::{Duration, Instant};

use sd_notify::NotifyState;

/// The service manager, if one listens, and the watchdog's feed.
#[derive(Debug)]
pub struct ServiceManager {
    /// Whether `NOTIFY_SOCKET` was set at start.
    listening: bool,
    /// A quarter of `WATCHDOG_USEC`, if the manager runs a watchdog.
    feed_every: Option<Duration>,
    /// When `WATCHDOG=1` was last sent (or the loop started).
    last_feed: Instant,
    /// The first failure to reach the socket, said once on stderr.
    warned: bool,
}

impl ServiceManager {
    /// The manager the environment names (`NOTIFY_SOCKET`, `WATCHDOG_USEC`,
    /// `WATCHDOG_PID`); read once, at start.
    pub fn from_env() -> Self {
        let listening = std::env::var_os("NOTIFY_SOCKET").is_some();
        let feed_every = sd_notify::watchdog_enabled()
            .filter(|_| listening)
            .map(|timeout| timeout / 4);
        ServiceManager {
            listening,
            feed_every,
            last_feed: Instant::now(),
            warned: false,
        }
    }

    /// The watchdog's timeout, if the manager runs one.
    pub fn watchdog_timeout(&self) -> Option<Duration> {
        self.feed_every.map(|d| d * 4)
    }

    /// The image is judged and the loop starts; `status` says in what state.
    pub fn ready(&mut self, status: &str) {
        self.send(&[NotifyState::Ready, NotifyState::Status(status)]);
        self.last_feed = Instant::now();
    }

    /// A reload command: the image is read and judged again.
    pub fn reloading(&mut self) {
        if !self.listening {
            return;
        }
        // systemd ≥ 253 takes RELOADING=1 only with the time it began.
        match NotifyState::monotonic_usec_now() {
            Ok(now) => self.send(&[NotifyState::Reloading, now]),
            Err(_) => self.send(&[NotifyState::Reloading]),
        }
    }

    /// The controller stops (a stop command or a signal).
    pub fn stopping(&mut self, status: &str) {
        self.send(&[NotifyState::Stopping, NotifyState::Status(status)]);
    }

    /// The loop reached its wait at `now`: feeds the watchdog when a
    /// quarter of its timeout has passed since the last feed.
    pub fn loop_waits(&mut self, now: Instant) {
        let Some(every) = self.feed_every else {
            return;
        };
        if now.saturating_duration_since(self.last_feed) >= every {
            self.send(&[NotifyState::Watchdog]);
            self.last_feed = now;
        }
    }

    fn send(&mut self, states: &[NotifyState]) {
        if !self.listening {
            return;
        }
        if let Err(e) = sd_notify::notify(states) {
            if !self.warned {
                eprintln!("firmware-sim: service manager: cannot notify NOTIFY_SOCKET: {e}");
                self.warned = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::net::UnixDatagram;

    /// The datagrams waiting on `sock`, each as text.
    fn received(sock: &UnixDatagram) -> Vec<String> {
        let mut out = Vec::new();
        let mut buf = [0u8; 512];
        while let Ok(n) = sock.recv(&mut buf) {
            out.push(String::from_utf8(buf[..n].to_vec()).unwrap());
        }
        out
    }

    // The one test of this binary that sets NOTIFY_SOCKET and WATCHDOG_*:
    // nothing else reads them.
    #[test]
    fn the_manager_hears_ready_a_feed_per_quarter_timeout_reloading_and_stopping() {
        let dir = std::env::temp_dir().join(format!("ncds-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let sock = UnixDatagram::bind(&path).unwrap();
        sock.set_nonblocking(true).unwrap();
        std::env::set_var("NOTIFY_SOCKET", &path);
        std::env::set_var("WATCHDOG_USEC", "400000");
        std::env::set_var("WATCHDOG_PID", std::process::id().to_string());
        let mut m = ServiceManager::from_env();
        assert_eq!(m.watchdog_timeout(), Some(Duration::from_millis(400)));

        m.ready("serving");
        let t0 = m.last_feed;
        for ms in [1, 50, 99, 100, 101, 150, 199, 200, 450] {
            m.loop_waits(t0 + Duration::from_millis(ms));
        }
        m.reloading();
        m.stopping("stop commanded");
        std::env::remove_var("NOTIFY_SOCKET");
        std::env::remove_var("WATCHDOG_USEC");
        std::env::remove_var("WATCHDOG_PID");

        let got = received(&sock);
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(got[0], "READY=1\nSTATUS=serving\n");
        // Feeds at 100, 200 and 450 ms: a quarter of 400 ms after the last.
        assert_eq!(&got[1..4], ["WATCHDOG=1\n"; 3]);
        assert!(
            got[4].starts_with("RELOADING=1\nMONOTONIC_USEC="),
            "{:?}",
            got[4]
        );
        assert_eq!(got[5], "STOPPING=1\nSTATUS=stop commanded\n");
        assert_eq!(got.len(), 6, "{got:?}");
        assert!(!m.warned);
    }
}
