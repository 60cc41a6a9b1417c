//! Time for the loop: a monotonic clock and a way to wait for a deadline.

/// A monotonic nanosecond clock that can wait. On Linux it is
/// `std::time::Instant` and `sleep`; on the Cortex-M4F image SysTick,
/// asleep in `wfi` on a one-shot timer until just before the deadline
/// (`firmware-mcu/src/systick_clock.rs`).
pub trait Clock {
    /// Nanoseconds since an arbitrary fixed origin; never decreases.
    fn now_ns(&mut self) -> u64;
    /// Returns at or after `deadline_ns` (immediately if it has passed).
    fn wait_until(&mut self, deadline_ns: u64);
}

/// `std::time::Instant` and `thread::sleep`: the loop's time on Linux.
#[cfg(feature = "std")]
#[derive(Clone, Copy, Debug)]
pub struct SleepClock {
    start: std::time::Instant,
}

#[cfg(feature = "std")]
impl SleepClock {
    /// A clock whose origin is `start`.
    pub fn starting_at(start: std::time::Instant) -> Self {
        SleepClock { start }
    }
}

#[cfg(feature = "std")]
impl Clock for SleepClock {
    fn now_ns(&mut self) -> u64 {
        self.start.elapsed().as_nanos() as u64
    }
    fn wait_until(&mut self, deadline_ns: u64) {
        let now = self.now_ns();
        if deadline_ns > now {
            std::thread::sleep(std::time::Duration::from_nanos(deadline_ns - now));
        }
    }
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

/// A clock read through a shared reference, for a loop whose bus needs the
/// same time (a trace played at its own pace, [`crate::trace_bus`]): the
/// loop takes `&T` as its [`Clock`] while the bus keeps another `&T`.
pub trait SharedClock {
    /// Nanoseconds since an arbitrary fixed origin; never decreases.
    fn now_ns(&self) -> u64;
    /// Returns at or after `deadline_ns` (immediately if it has passed).
    fn wait_until(&self, deadline_ns: u64);
    /// Takes `ns` just spent out of the clock's time from now on: for work
    /// the loop would not wait for on the part it models (the trace bus's
    /// file I/O on an emulated board, where a CAN driver only touches a
    /// mailbox). Does nothing by default.
    fn hide_ns(&self, _ns: u64) {}
}

impl<T: SharedClock> Clock for &T {
    fn now_ns(&mut self) -> u64 {
        SharedClock::now_ns(*self)
    }
    fn wait_until(&mut self, deadline_ns: u64) {
        SharedClock::wait_until(*self, deadline_ns)
    }
}

/// [`ManualClock`] behind a shared reference: a loop and a trace bus on
/// one manual time.
impl SharedClock for core::cell::Cell<ManualClock> {
    fn now_ns(&self) -> u64 {
        let mut clock = self.get();
        let now = clock.now_ns();
        self.set(clock);
        now
    }
    fn wait_until(&self, deadline_ns: u64) {
        let mut clock = self.get();
        clock.wait_until(deadline_ns);
        self.set(clock);
    }
}
