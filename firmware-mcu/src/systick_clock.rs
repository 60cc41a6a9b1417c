//! The loop's clock on the core: SysTick's 24-bit down-counter on the core
//! clock, extended to 64 bits by the readings themselves (the loop reads it
//! every period, far more often than the counter wraps), less the time
//! the trace bus hid ([`SharedClock::hide_ns`]). It waits asleep
//! ([`WakeTimer`]), spinning only for the last microseconds.

use core::cell::Cell;

use cortex_m::peripheral::SYST;
use firmware_sim::clock::SharedClock;

use crate::wake_timer::WakeTimer;
use crate::watchdog;

/// Nanoseconds per SysTick tick: the board's 25 MHz core clock (in QEMU's
/// virtual time, which `-icount` ties to instructions executed).
pub const NS_PER_TICK: u64 = 40;

/// How long before a deadline a wait stops sleeping and spins: more than
/// arming and leaving the timer take at 16 ns per instruction, so a wait
/// ends on time, to the tick.
const SPIN_NS: u64 = 2_000;
/// The longest single sleep: half a SysTick wrap, so that the clock is
/// read at least once per wrap.
const MAX_SLEEP_TICKS: u64 = 1 << 23;

/// SysTick counted since the clock was made. Needs SysTick running from
/// the core clock with the full 24-bit reload ([`crate::measure::Ticks`]).
pub struct SysTickClock {
    last: Cell<u32>,
    ticks: Cell<u64>,
    hidden_ns: Cell<u64>,
    wake: WakeTimer,
    slept_ns: Cell<u64>,
    /// Waits left before the clock stops returning from them (a stalled
    /// loop, for the watchdog test); `None`: never.
    hang_after: Cell<Option<u32>>,
}

impl SysTickClock {
    /// A clock reading 0 now, waiting with `wake`.
    pub fn new(wake: WakeTimer) -> Self {
        SysTickClock {
            last: Cell::new(SYST::get_current()),
            ticks: Cell::new(0),
            hidden_ns: Cell::new(0),
            wake,
            slept_ns: Cell::new(0),
            hang_after: Cell::new(None),
        }
    }

    /// Lets `waits` more waits return, then never returns from the next,
    /// without feeding the watchdog: the loop stalls as on a stuck
    /// computation or driver.
    pub fn hang_after(&self, waits: u32) {
        self.hang_after.set(Some(waits));
    }

    /// Nanoseconds spent asleep in [`SharedClock::wait_until`] so far.
    pub fn slept_ns(&self) -> u64 {
        self.slept_ns.get()
    }
}

impl SharedClock for SysTickClock {
    /// Correct as long as it is read at least once per counter wrap
    /// (2^24 ticks, 0.67 s at 25 MHz).
    fn now_ns(&self) -> u64 {
        let now = SYST::get_current();
        let elapsed = self.last.get().wrapping_sub(now) & 0x00FF_FFFF;
        self.last.set(now);
        self.ticks.set(self.ticks.get() + elapsed as u64);
        (self.ticks.get() * NS_PER_TICK).saturating_sub(self.hidden_ns.get())
    }

    /// Sleeps until [`SPIN_NS`] before the deadline, then spins on the
    /// counter: on the part the core idles in `wfi` for the rest of each
    /// period; under `-icount` (`sleep=off`) the idle time passes at once.
    ///
    /// Each wait feeds the watchdog: the loop came back to its wait.
    fn wait_until(&self, deadline_ns: u64) {
        match self.hang_after.get() {
            // Waits for an event that never comes: no timer is armed.
            Some(0) => loop {
                cortex_m::asm::wfi();
            },
            Some(n) => self.hang_after.set(Some(n - 1)),
            None => {}
        }
        watchdog::feed();
        loop {
            let now = self.now_ns();
            if now >= deadline_ns {
                return;
            }
            let left = deadline_ns - now;
            if left <= SPIN_NS {
                while self.now_ns() < deadline_ns {}
                return;
            }
            let ticks = ((left - SPIN_NS) / NS_PER_TICK).clamp(1, MAX_SLEEP_TICKS);
            let before = self.now_ns();
            self.wake.sleep(ticks as u32);
            self.slept_ns
                .set(self.slept_ns.get() + self.now_ns().saturating_sub(before));
        }
    }

    fn hide_ns(&self, ns: u64) {
        self.hidden_ns.set(self.hidden_ns.get() + ns);
    }
}
