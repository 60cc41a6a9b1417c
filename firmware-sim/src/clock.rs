//! Time for the loop: a monotonic clock and a way to wait for a deadline.

/// A monotonic nanosecond clock that can wait. On Linux it is
/// `std::time::Instant` and `sleep`; on an MCU a cycle counter and `wfi`.
pub trait Clock {
    /// Nanoseconds since an arbitrary fixed origin; never decreases.
    fn now_ns(&mut self) -> u64;
    /// Returns at or after `deadline_ns` (immediately if it has passed).
    fn wait_until(&mut self, deadline_ns: u64);
}

/// A clock that only moves when told to: for tests and lock-step replay.
#[derive(Clone, Copy, Debug, Default)]
pub struct ManualClock {
    /// The current time.
    pub now: u64,
    /// Nanoseconds each reading adds after it is taken (0: time stands
    /// still between waits). A loop that polls the clock while it waits
    /// for a busy driver then sees time pass.
    pub per_read_ns: u64,
}

impl Clock for ManualClock {
    fn now_ns(&mut self) -> u64 {
        let now = self.now;
        self.now += self.per_read_ns;
        now
    }
    fn wait_until(&mut self, deadline_ns: u64) {
        self.now = self.now.max(deadline_ns);
    }
}
