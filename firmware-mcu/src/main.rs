//! The NCDS controller on a Cortex-M4F (QEMU `mps2-an386`), from the same
//! control-loop code as `firmware-sim`. The weight blob is not linked in: a
//! flashing step writes it at [`MODEL_ADDR`]; the image validates it at
//! boot and, if it is missing or corrupt, reports why and holds in `fault`
//! (it never faults the CPU).
//!
//! The board has no CAN controller, so the loop is driven by a candump trace
//! read over semihosting (`args: TRACE OUT`), lock-step, exactly as
//! `firmware-sim --replay` does; the frames it sends go to OUT. With
//! `--realtime` it boots as a device on a bus (the booting STATUS burst,
//! then validation) and the fixed-rate loop of `firmware-sim`
//! (`runner::run`) runs instead, on SysTick time, with the trace played at
//! its own pace
//! (`firmware_sim::trace_bus`): frames arrive when the core's clock reaches
//! their timestamps, and a period whose work overruns is a deadline miss;
//! the core sleeps through the idle rest of each period ([`wake_timer`]),
//! and a watchdog resets it if the loop stalls ([`watchdog`]).
//! Otherwise it then measures, on the emulated core:
//! - instructions per `f(x)` and per control step (assemble a state from its
//!   frames, check, compute, encode the answer), from SysTick under
//!   `qemu -icount shift=0` (1 instruction = 1 ns of virtual time), with the
//!   ticks-to-instructions factor calibrated at boot on a loop of known length;
//! - the stack high-water mark (the stack is painted at boot).
//!
//! One image serves every blob: the dimension and widths are read from the
//! header, and the model's working memory is a static buffer of
//! [`SCRATCH_LEN`] scalars.
//!
//! Exit status (semihosting): 0 ran with a valid model, 3 ran in `fault`
//! (bad image), 2 bad arguments or I/O, 101 panic or HardFault; the
//! watchdog resets the core instead.
#![no_std]
#![no_main]

mod measure;
mod semi_io;
mod systick_clock;
mod thread_stack;
mod wake_timer;
mod watchdog;

use core::cell::Cell;
use core::sync::atomic::{AtomicBool, Ordering};

use cortex_m_rt::{entry, exception, ExceptionFrame};
use firmware_sim::clock::SharedClock;
use firmware_sim::controller::Request;
use firmware_sim::replay::Replay;
use firmware_sim::trace::TraceFrame;
use firmware_sim::trace_bus::TraceBus;
use firmware_sim::{Config, Controller, Exit, ModelPolicy, Policy};
use ncds_embedded::can::Bus;
use semihosting::{eprintln, println, process};

use crate::measure::{Stack, Ticks};
use crate::semi_io::{LineReader, LineWriter};
use crate::systick_clock::SysTickClock;
use crate::wake_timer::WakeTimer;

/// Where the flashing step writes the weight blob.
pub const MODEL_ADDR: usize = 0x0010_0000;
/// Size of the region reserved for it (to the end of SSRAM1).
pub const MODEL_REGION: usize = 0x0030_0000;
/// Scratch capacity in `f32`s (96 KiB of the 192 KiB RAM): the largest
/// model this image serves is the one whose evaluation fits it node by node
/// (`Model::scratch_len_lanes(1)`); with room for 4 or 8 lanes it batches
/// quadrature nodes (same bits, fewer instructions). A blob that does not
/// fit is refused at boot (`TooLarge { field: "scratch" }`), never run.
pub const SCRATCH_LEN: usize = 24 * 1024;
/// Interface name in output lines (as `firmware-sim --replay`).
pub const IFACE: &str = "can0";

/// The policy this image runs: the flashed model on the static scratch.
type Served = ModelPolicy<'static, &'static mut [f32]>;

/// The model's working memory: in `.bss`, not on the stack.
static mut SCRATCH: [f32; SCRATCH_LEN] = [0.0; SCRATCH_LEN];

/// The scratch buffer, taken once at boot.
fn scratch() -> &'static mut [f32] {
    // SAFETY: called once, from `main` before anything else could refer to
    // SCRATCH; the single reference lives for the rest of the program
    // (interrupt handlers never touch it).
    unsafe { &mut *core::ptr::addr_of_mut!(SCRATCH) }
}

/// The flash region holding the blob.
fn model_region() -> &'static [u8] {
    // SAFETY: MODEL_ADDR..MODEL_ADDR+MODEL_REGION is memory-mapped SSRAM1
    // outside the image (memory.x gives the image the first 1 MiB only), it
    // is never written by this program, and it lives for the whole run.
    unsafe { core::slice::from_raw_parts(MODEL_ADDR as *const u8, MODEL_REGION) }
}

struct Args {
    trace: heapless::String<200>,
    out: heapless::String<200>,
    base: u16,
    fd: bool,
    /// The fixed-rate loop on SysTick time instead of the lock-step replay.
    realtime: bool,
    /// Read unmapped memory at boot (tests the HardFault handler).
    fault_test: bool,
    /// Recurse without end at boot (tests the thread stack's guard).
    overflow_test: bool,
    /// Stall the fixed-rate loop after 100 periods (tests the watchdog).
    hang_test: bool,
    /// As `hang_test`, and the watchdog's handler stalls too (tests its
    /// reset output).
    lockup_test: bool,
}

fn parse_args() -> Option<Args> {
    let args = semihosting::experimental::env::args::<1024>().ok()?;
    let mut it = (&args).filter_map(|a| a.ok());
    let _prog = it.next()?;
    let mut a = Args {
        trace: heapless::String::new(),
        out: heapless::String::new(),
        base: 0x100,
        fd: false,
        realtime: false,
        fault_test: false,
        overflow_test: false,
        hang_test: false,
        lockup_test: false,
    };
    let mut positional = 0;
    while let Some(arg) = it.next() {
        match arg {
            "--fd" => a.fd = true,
            "--realtime" => a.realtime = true,
            "--fault-test" => a.fault_test = true,
            "--overflow-test" => a.overflow_test = true,
            "--hang-test" => a.hang_test = true,
            "--lockup-test" => a.lockup_test = true,
            "--base-id" => {
                let v = it.next()?;
                a.base = match v.strip_prefix("0x") {
                    Some(h) => u16::from_str_radix(h, 16).ok()?,
                    None => v.parse().ok()?,
                };
            }
            p if positional == 0 => {
                a.trace.push_str(p).ok()?;
                positional += 1;
            }
            p if positional == 1 => {
                a.out.push_str(p).ok()?;
                positional += 1;
            }
            _ => return None,
        }
    }
    (positional == 2).then_some(a)
}

#[entry]
fn main() -> ! {
    thread_stack::enter(run)
}

/// The image's work, on the thread stack.
extern "C" fn run() -> ! {
    let stack = Stack::paint();
    Stack::paint_handler_stack();
    let Some(args) = parse_args() else {
        eprintln!(
            "firmware: usage: TRACE OUT [--base-id ID] [--fd] [--realtime] [--fault-test] [--overflow-test] [--hang-test] [--lockup-test] (semihosting args)"
        );
        process::exit(2);
    };
    if args.fault_test {
        // Reading unmapped memory: the HardFault handler must exit non-zero.
        // SAFETY: deliberately invalid; only reached with --fault-test.
        let v = unsafe { core::ptr::read_volatile(0xF000_0000 as *const u32) };
        println!("firmware: read {v} from unmapped memory (no fault?)");
    }
    if args.overflow_test {
        let (bottom, top) = thread_stack::bounds();
        println!(
            "firmware: overflow test: recursing on the thread stack ({} bytes)",
            top - bottom
        );
        let depth = exhaust_stack(0);
        println!("firmware: recursed {depth} levels and returned (no guard?)");
    }
    let mut ticks = Ticks::start();
    let insn_per_tick = ticks.calibrate();
    let cfg = Config::new(args.base, if args.fd { Bus::Fd } else { Bus::Classic });
    let code = if args.realtime {
        let code = realtime(cfg, &args);
        report_stack(&stack);
        code
    } else {
        lockstep(cfg, &args, &stack, &mut ticks, insn_per_tick)
    };
    println!("firmware: SysTick calibration {insn_per_tick:.3} instructions per tick");
    process::exit(code);
}

/// Validates the flash, runs the trace lock-step through the controller
/// and, with a valid model, measures its control step. Exit code 0 with a
/// valid model, 3 in `fault`.
#[inline(never)] // its buffers on its own frame, not on main's
fn lockstep(cfg: Config, args: &Args, stack: &Stack, ticks: &mut Ticks, insn_per_tick: f32) -> i32 {
    let image = load_image();
    let code = if image.is_ok() { 0 } else { 3 };
    let policy = run_trace(cfg, image, args);
    report_stack(stack);
    if let Some(policy) = policy {
        measure::control_step(policy, cfg, ticks, insn_per_tick, stack);
    }
    code
}

/// Validates the flashed blob in place and says so: the policy, or the
/// defect's STATUS detail (the controller then holds in `fault`).
#[inline(always)] // the policy built in the caller's frame
fn load_image() -> Result<Served, u8> {
    match Served::load(model_region(), scratch()) {
        Ok(policy) => {
            println!(
                "firmware: flash image at {MODEL_ADDR:#010x}: valid, {}, scratch {} of {SCRATCH_LEN} f32 for {} lanes",
                firmware_sim::policy::BootSummary(policy.model()),
                policy.scratch_used(),
                policy.lanes(),
            );
            Ok(policy)
        }
        Err(e) => {
            eprintln!("firmware: flash image at {MODEL_ADDR:#010x}: {e}; refusing it, holding in fault (detail {})", e.code());
            Err(e.code())
        }
    }
}

fn report_stack(stack: &Stack) {
    println!(
        "firmware: stack high-water mark {} bytes of {} (painted; boot, validation and trace replay); \
         Controller {} B, model {} B",
        stack.high_water(),
        stack.size(),
        core::mem::size_of::<Controller<Served>>(),
        core::mem::size_of::<Served>()
    );
}

/// The trace's frames and the output file named by the arguments, or
/// exit 2.
fn open_files(args: &Args) -> (TraceLines<'_>, LineWriter) {
    let Some(reader) = LineReader::open(&args.trace) else {
        eprintln!("firmware: cannot open trace {}", args.trace.as_str());
        process::exit(2);
    };
    let Some(out) = LineWriter::create(&args.out) else {
        eprintln!("firmware: cannot create {}", args.out.as_str());
        process::exit(2);
    };
    let frames = TraceLines {
        reader,
        path: args.trace.as_str(),
        line_no: 0,
    };
    (frames, out)
}

/// The frames of a trace, read line by line; a line that is not a frame
/// ends the program (exit 2, naming the line).
struct TraceLines<'a> {
    reader: LineReader,
    path: &'a str,
    line_no: usize,
}

impl Iterator for TraceLines<'_> {
    type Item = TraceFrame;
    fn next(&mut self) -> Option<TraceFrame> {
        loop {
            let line = self.reader.next_line()?;
            self.line_no += 1;
            match TraceFrame::parse(line) {
                Ok(Some(f)) => return Some(f),
                Ok(None) => continue,
                Err(e) => {
                    eprintln!("firmware: {} line {}: {e}", self.path, self.line_no);
                    process::exit(2);
                }
            }
        }
    }
}

/// How long the loop runs on after the trace's last frame: past the
/// input timeout, so the host's silence ends in `holding` as it would.
const LINGER_NS: u64 = 100_000_000;

/// Boots as a device on a bus does: sends the booting STATUS burst,
/// validates the flash, then runs the fixed-rate loop on SysTick time
/// against the trace played at its own pace, its first frame due once
/// validation is done (a host waits for the controller to leave
/// `booting`), until a stop command or [`LINGER_NS`] after its last frame.
/// A reload re-sends the booting burst and restarts the loop on the same
/// model (the flash cannot change during a run). Exit code 0 with a valid
/// model, 3 in `fault`.
#[inline(never)] // its buffers on its own frame, not on main's
fn realtime(cfg: Config, args: &Args) -> i32 {
    let (frames, out) = open_files(args);
    let clock = SysTickClock::new(WakeTimer::new());
    let ended = Cell::new(None);
    let mut bus = TraceBus::new(&clock, frames, out, IFACE, &ended);
    firmware_sim::announce_boot(&mut bus, cfg.base, None);
    let image = load_image();
    let code = if image.is_ok() { 0 } else { 3 };
    bus.start_trace_now();
    if args.hang_test || args.lockup_test {
        clock.hang_after(100);
    }
    NMI_STALLS.store(args.lockup_test, Ordering::Relaxed);
    watchdog::start();
    run_loop(cfg, image, &mut bus, &clock, &ended);
    watchdog::stop();
    if bus.write_failed() || !bus.out().flush() {
        eprintln!("firmware: cannot write {}", args.out.as_str());
        process::exit(2);
    }
    code
}

/// The trace bus of the fixed-rate loop.
type LoopBus<'a> = TraceBus<'a, SysTickClock, TraceLines<'a>, LineWriter>;

/// The fixed-rate loop on `bus` from now on, restarted at each reload,
/// and its report.
#[inline(never)] // the controller on its own frame, not beside validation's
fn run_loop(
    cfg: Config,
    image: Result<Served, u8>,
    bus: &mut LoopBus<'_>,
    clock: &SysTickClock,
    ended: &Cell<Option<u64>>,
) {
    let start = clock.now_ns();
    // Time and sleep at the first period after the trace ran out: the idle
    // share of the part of the run in which the host was sending (the
    // clock has not waited before the loop).
    let mut streaming = None;
    let mut ctl = Controller::new(cfg, image, None);
    let mut answered = 0;
    loop {
        let exit = firmware_sim::run(bus, &mut &*clock, &mut ctl, || {
            let Some(t) = ended.get() else {
                return false;
            };
            if streaming.is_none() {
                streaming = Some((clock.now_ns() - start, clock.slept_ns()));
            }
            clock.now_ns() > t + LINGER_NS
        });
        answered += ctl.stats().count;
        if exit != Exit::Reload {
            break;
        }
        let report = *ctl.report();
        firmware_sim::announce_boot(bus, cfg.base, Some(&report));
        let image = ctl.into_policy().ok_or(report.detail);
        ctl = Controller::new(cfg, image, Some(&report));
    }
    let elapsed_us = (clock.now_ns() - start) / 1000;
    let (streamed_ns, asleep_ns) = streaming.unwrap_or((0, 0));
    let r = ctl.report();
    println!(
        "firmware: fixed-rate loop every {} us for {elapsed_us} us of core time: answered {answered} states; \
         compute max {} us; asleep {} us of the {} us to the trace's end; trace I/O {} us; counters {}",
        cfg.period_ns / 1000,
        r.compute_us_max,
        asleep_ns / 1000,
        streamed_ns / 1000,
        bus.io_ns() / 1000,
        r.counters
    );
}

/// Runs the trace through the controller; gives the policy back.
#[inline(never)] // its buffers on its own frame, not on the caller's
fn run_trace<P: Policy>(cfg: Config, image: Result<P, u8>, args: &Args) -> Option<P> {
    let (frames, mut out) = open_files(args);
    let mut replay = Replay::new(Controller::new(cfg, image, None));
    for frame in frames {
        match replay.feed(&frame, &mut out, IFACE) {
            Ok(Request::Stop) => break,
            Ok(_) => {}
            Err(_) => process::exit(2),
        }
    }
    if replay.finish(&mut out, IFACE).is_err() || !out.flush() {
        eprintln!("firmware: cannot write {}", args.out.as_str());
        process::exit(2);
    }
    println!(
        "firmware: answered {} states; counters {}",
        replay.ctl.stats().count,
        replay.ctl.report().counters
    );
    replay.ctl.into_policy()
}

/// Whether the watchdog's handler stalls instead of resetting
/// (`--lockup-test`).
static NMI_STALLS: AtomicBool = AtomicBool::new(false);

/// The watchdog's interrupt: the fixed-rate loop has not come back to its
/// wait for [`watchdog::TIMEOUT_MS`]. Says so and resets the core (under
/// `tests/mcu/run`, `-no-reboot` makes QEMU exit on the reset). With
/// `--lockup-test` it stalls instead, and the watchdog's own reset ends it.
// SAFETY: the handler touches no state the interrupted code holds: it
// prints over semihosting and resets.
#[exception]
unsafe fn NonMaskableInt() {
    eprintln!(
        "firmware: watchdog: the loop has not reached its wait for {} ms; resetting",
        watchdog::TIMEOUT_MS
    );
    report_handler_stack();
    while NMI_STALLS.load(Ordering::Relaxed) {
        cortex_m::asm::wfi();
    }
    cortex_m::peripheral::SCB::sys_reset();
}

/// The handler stack's high-water mark, said by a handler after its
/// message (so the message's printing counts).
fn report_handler_stack() {
    let s = Stack::handler_stack();
    eprintln!(
        "firmware: handler stack high-water mark {} bytes of {} (painted)",
        s.high_water(),
        s.size()
    );
}

/// One level of `--overflow-test`'s recursion: 1 KiB of frame each, and
/// work after the call, so it is neither a loop nor a tail call.
#[inline(never)]
#[allow(unconditional_recursion)]
fn exhaust_stack(depth: u32) -> u32 {
    let mut frame = [0u8; 1024];
    frame[depth as usize % 1024] = depth as u8;
    core::hint::black_box(&mut frame);
    exhaust_stack(depth + 1).wrapping_add(frame[(depth as usize * 7) % 1024] as u32)
}

/// A MemManage fault: the thread stack ran into its guard (or another
/// access the MPU refused). Runs on the main stack, says which, and resets
/// the core.
// SAFETY: the handler reads fault status registers, prints over
// semihosting and resets; it touches no state the interrupted code holds.
#[exception]
unsafe fn MemoryManagement() -> ! {
    let scb = &*cortex_m::peripheral::SCB::PTR;
    let (cfsr, mmfar) = (scb.cfsr.read(), scb.mmfar.read());
    let psp = cortex_m::register::psp::read();
    match thread_stack::classify(cfsr, mmfar, psp) {
        thread_stack::Fault::Overflow { address } => {
            let (bottom, top) = thread_stack::bounds();
            match address {
                Some(a) => eprintln!(
                    "firmware: stack overflow: the thread stack's {} bytes are exhausted (an access at {a:#010x}, below its bottom at {bottom:#010x}); resetting",
                    top - bottom
                ),
                None => eprintln!(
                    "firmware: stack overflow: the thread stack's {} bytes are exhausted (a fault's frame pushed below its bottom at {bottom:#010x}); resetting",
                    top - bottom
                ),
            }
        }
        thread_stack::Fault::Other { mmfsr } => eprintln!(
            "firmware: MemManage fault (MMFSR {mmfsr:#04x}, MMFAR {mmfar:#010x}); resetting"
        ),
    }
    report_handler_stack();
    cortex_m::peripheral::SCB::sys_reset();
}

#[exception]
unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
    eprintln!("firmware: HardFault at pc {:#010x}", ef.pc());
    process::exit(101)
}
