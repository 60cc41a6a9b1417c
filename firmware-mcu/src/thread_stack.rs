//! The thread stack and its guard. `main` and everything it calls run on
//! the process stack (PSP), which `memory.x` puts at the bottom of RAM;
//! the MPU maps the 1 MiB below RAM as no access, so a stack that
//! overflows faults on its first access there, whatever its frames' size
//! (the largest are about 42 KB: the controller and its buffers by value),
//! instead of writing over static data. The fault's handler runs on the
//! main stack (MSP, above static data), so it can still report: the
//! `MemoryManagement` handler says the stack is exhausted and resets the
//! core.

use core::arch::asm;

use cortex_m::peripheral::{MPU, SCB};

extern "C" {
    static _thread_stack_bottom: u32;
    static _thread_stack_top: u32;
}

/// The guard: the 1 MiB below RAM (MPU regions are a power of two in size
/// and aligned to it).
pub const GUARD_BASE: u32 = 0x1FF0_0000;
/// Size of the guard in bytes.
pub const GUARD_SIZE: u32 = 1 << 20;

/// MPU_RASR: region enabled, SIZE = log2(size) − 1, AP = 0b000 (no access
/// at any privilege), XN.
const GUARD_RASR: u32 = (1 << 28) | ((GUARD_SIZE.trailing_zeros() - 1) << 1) | 1;
/// MPU_CTRL: enabled, the default memory map for privileged code
/// (PRIVDEFENA) everywhere but the guard.
const MPU_CTRL_ENABLE_PRIVDEFENA: u32 = 0b101;

/// SHCSR: the MemManage fault enabled.
const SHCSR_MEMFAULTENA: u32 = 1 << 16;
/// The largest frame an exception entry pushes: 8 words, and 18 more with
/// the FPU's context.
const MAX_EXCEPTION_FRAME: u32 = 26 * 4;
/// MemManage fault status bits of CFSR.
const MSTKERR: u32 = 1 << 4;
const DACCVIOL: u32 = 1 << 1;
const MMARVALID: u32 = 1 << 7;

/// The thread stack's bounds, `(bottom, top)`.
pub fn bounds() -> (usize, usize) {
    // The linker symbols only give addresses; nothing is read through them.
    (
        core::ptr::addr_of!(_thread_stack_bottom) as usize,
        core::ptr::addr_of!(_thread_stack_top) as usize,
    )
}

/// Maps the guard, enables the MemManage fault, and calls `run` on the
/// thread stack (PSP). Called once, first thing in `main`, whose own frame
/// stays on the main stack.
pub fn enter(run: extern "C" fn() -> !) -> ! {
    // SAFETY: boot, single core: nothing else touches the MPU or SHCSR
    // (the peripherals the image takes later are SysTick's). Region 0 is
    // the no-access guard below RAM; everything else keeps the default map,
    // so no access the image makes changes meaning. MEMFAULTENA sends the
    // guard's faults to MemManage rather than HardFault.
    unsafe {
        let (mpu, scb) = (&*MPU::PTR, &*SCB::PTR);
        mpu.rnr.write(0);
        mpu.rbar.write(GUARD_BASE);
        mpu.rasr.write(GUARD_RASR);
        mpu.ctrl.write(MPU_CTRL_ENABLE_PRIVDEFENA);
        scb.shcsr.modify(|r| r | SHCSR_MEMFAULTENA);
    }
    cortex_m::asm::dsb();
    cortex_m::asm::isb();
    let (_, top) = bounds();
    // CONTROL with SPSEL set: thread mode on PSP.
    let control = cortex_m::register::control::read().bits() | 0b10;
    // SAFETY: PSP is set to the top of the thread stack, reserved for it by
    // memory.x and unused so far; CONTROL.SPSEL switches thread mode onto
    // it (the ISB makes later instructions use it) and `run` never returns.
    unsafe {
        asm!(
            "msr psp, {top}",
            "msr control, {control}",
            "isb",
            "blx {run}",
            "udf #0",
            top = in(reg) top,
            control = in(reg) control,
            run = in(reg) run,
            options(noreturn),
        )
    }
}

/// What a MemManage fault says of the thread stack, for its handler.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// The thread stack ran into the guard; the faulting address if the
    /// fault recorded one.
    Overflow { address: Option<u32> },
    /// Some other MemManage fault (CFSR's low byte).
    Other { mmfsr: u8 },
}

/// Classifies a MemManage fault from the fault status (CFSR), the fault
/// address (MMFAR) and the thread stack pointer at the fault.
pub fn classify(cfsr: u32, mmfar: u32, psp: u32) -> Fault {
    let in_guard = |a: u32| (GUARD_BASE..GUARD_BASE + GUARD_SIZE).contains(&a);
    let address = (cfsr & MMARVALID != 0).then_some(mmfar);
    // The exception frame the fault's entry pushed below PSP reaches into
    // the guard.
    let stacking_into_guard = cfsr & MSTKERR != 0
        && psp >= GUARD_BASE
        && psp.saturating_sub(MAX_EXCEPTION_FRAME) < GUARD_BASE + GUARD_SIZE;
    let access_into_guard = cfsr & DACCVIOL != 0 && address.is_some_and(in_guard);
    if stacking_into_guard || access_into_guard {
        Fault::Overflow { address }
    } else {
        Fault::Other { mmfsr: cfsr as u8 }
    }
}
