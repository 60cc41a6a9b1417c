//! The board's CMSDK APB watchdog (mps2-an386: at `0x4000_8000`, its
//! interrupt wired to NMI), armed while the fixed-rate loop runs: every
//! period's wait feeds it, so a loop that stops coming back to its wait (a
//! stuck computation or driver) raises NMI after [`TIMEOUT_MS`], and the
//! NMI handler reports it and resets the core. Should the handler not get
//! that far, the watchdog's second timeout resets the core itself (its
//! reset output is enabled).

use core::ptr::write_volatile;

const LOAD: *mut u32 = 0x4000_8000 as *mut u32;
const CONTROL: *mut u32 = 0x4000_8008 as *mut u32;
/// Any write clears the interrupt and reloads the counter.
const INTCLR: *mut u32 = 0x4000_800C as *mut u32;
const LOCK: *mut u32 = 0x4000_8C00 as *mut u32;
const UNLOCK_KEY: u32 = 0x1ACC_E551;
/// Counter and interrupt enabled: the first timeout raises NMI.
const CONTROL_INTEN: u32 = 1;
/// Reset output enabled: a second timeout with the interrupt still
/// raised resets the core.
const CONTROL_RESEN: u32 = 1 << 1;

/// How long the loop may go without reaching its wait: a stall, not a slow
/// period. The longest legitimate gap is a period's 4 answers plus a
/// stop's last STATUS (10 ms); for the costliest model in docs/mcu.md
/// (`LASA8D`, 956 k instructions per control step) at 16 ns per
/// instruction that is 4 × 15 ms, so a model 16 times its cost still
/// never trips it.
pub const TIMEOUT_MS: u32 = 1_000;
/// The watchdog's clock: the board's 25 MHz.
const TICKS_PER_MS: u32 = 25_000;

fn write(reg: *mut u32, value: u32) {
    // SAFETY: a register of the CMSDK watchdog block, which only this
    // module touches.
    unsafe { write_volatile(reg, value) }
}

/// Starts the countdown of [`TIMEOUT_MS`] (again, if it runs).
pub fn start() {
    write(LOCK, UNLOCK_KEY);
    write(LOAD, TIMEOUT_MS * TICKS_PER_MS);
    write(INTCLR, 1);
    write(CONTROL, CONTROL_INTEN | CONTROL_RESEN);
    write(LOCK, 0);
}

/// Restarts the countdown; does nothing to a stopped watchdog.
pub fn feed() {
    write(LOCK, UNLOCK_KEY);
    write(INTCLR, 1);
    write(LOCK, 0);
}

/// Stops the countdown.
pub fn stop() {
    write(LOCK, UNLOCK_KEY);
    write(CONTROL, 0);
    write(INTCLR, 1);
    write(LOCK, 0);
}
