//! Sleeping until a deadline instead of spinning: the board's CMSDK APB
//! timer 0 (mps2-an386: at `0x4000_0000`, interrupt 8) armed as a
//! one-shot, and `wfi`. The timer counts the APB clock, whose rate against
//! SysTick's is measured when the timer is made (QEMU's board: half of it).
//!
//! Interrupts stay masked (PRIMASK set): an enabled interrupt that becomes
//! pending wakes `wfi` even so (ARMv7-M: a wake-up event is any interrupt
//! that would preempt, PRIMASK ignored), and it is never taken, so the
//! image needs no handler; the timer is cleared by polling.

use core::ptr::{read_volatile, write_volatile};

use cortex_m::interrupt::InterruptNumber;
use cortex_m::peripheral::{NVIC, SYST};

const CTRL: *mut u32 = 0x4000_0000 as *mut u32;
const VALUE: *mut u32 = 0x4000_0004 as *mut u32;
const RELOAD: *mut u32 = 0x4000_0008 as *mut u32;
/// Reads the interrupt status, write 1 to clear it.
const INTCLEAR: *mut u32 = 0x4000_000C as *mut u32;
const CTRL_ENABLE: u32 = 1;
const CTRL_INTERRUPT: u32 = 1 << 3;

/// Timer 0's interrupt line.
#[derive(Clone, Copy)]
struct Timer0;

// SAFETY: one variant with a fixed number, the board's timer 0 line.
unsafe impl InterruptNumber for Timer0 {
    fn number(self) -> u16 {
        8
    }
}

fn write(reg: *mut u32, value: u32) {
    // SAFETY: a register of the CMSDK timer 0 block, which only this
    // module touches.
    unsafe { write_volatile(reg, value) }
}

fn expired() -> bool {
    // SAFETY: as in `write`; reading the status has no side effect.
    unsafe { read_volatile(INTCLEAR) & 1 == 1 }
}

/// Timer ticks of the rate measurement: 4 ms at 12.5 MHz, and a rate
/// good to 1 part in 50 000 (plus the few instructions around it).
const CALIBRATION_TICKS: u32 = 50_000;

/// The one-shot wake-up timer. Made once.
pub struct WakeTimer {
    /// Timer ticks per SysTick tick, in units of 2⁻¹⁶.
    per_systick_q16: u64,
}

impl WakeTimer {
    /// Masks interrupts (they are never taken: the image has no handlers),
    /// enables timer 0's line in the NVIC, so that it can wake `wfi`, and
    /// measures the timer's rate against SysTick, which must be running
    /// from the core clock with the full 24-bit reload
    /// ([`crate::measure::Ticks`]).
    pub fn new() -> Self {
        cortex_m::interrupt::disable();
        write(CTRL, 0);
        write(INTCLEAR, 1);
        NVIC::unpend(Timer0);
        // SAFETY: with PRIMASK set the interrupt is never taken, so no
        // critical section can be broken by unmasking it.
        unsafe { NVIC::unmask(Timer0) };
        let t0 = SYST::get_current();
        sleep_timer_ticks(CALIBRATION_TICKS);
        let systicks = (t0.wrapping_sub(SYST::get_current()) & 0x00FF_FFFF).max(1);
        WakeTimer {
            per_systick_q16: ((CALIBRATION_TICKS as u64) << 16) / systicks as u64,
        }
    }

    /// Sleeps for at most `systicks` (≥ 1) SysTick ticks, less the
    /// rounding of the timer's rate: returns once the timer has counted
    /// them down.
    pub fn sleep(&self, systicks: u32) {
        let ticks = (systicks as u64 * self.per_systick_q16) >> 16;
        sleep_timer_ticks(ticks.clamp(1, u32::MAX as u64) as u32);
    }
}

/// Arms the timer for `ticks` (≥ 1) of its own and waits in `wfi` until it
/// has counted them down.
fn sleep_timer_ticks(ticks: u32) {
    write(RELOAD, ticks);
    write(VALUE, ticks);
    write(CTRL, CTRL_ENABLE | CTRL_INTERRUPT);
    while !expired() {
        cortex_m::asm::wfi();
    }
    write(CTRL, 0);
    write(INTCLEAR, 1);
    NVIC::unpend(Timer0);
}
