//! What the image measures about itself: stack high-water mark (painted
//! stack) and instruction counts from SysTick under `qemu -icount shift=0`.

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use firmware_sim::clock::ManualClock;
use firmware_sim::controller::RxFrame;
use firmware_sim::{Config, Controller, Policy};
use ncds_embedded::can::vector::MAX_FRAME_LEN;
use ncds_embedded::can::{Layout, Message};
use ncds_embedded::field::MAX_DIM;
use ncds_embedded::obstacle::{Obstacle, ObstacleSet, MAX_OBSTACLES};
use semihosting::println;

const PAINT: u32 = 0xA5A5_A5A5;

extern "C" {
    static __sheap: u32;
    static _stack_start: u32;
}

/// A painted stack region.
pub struct Stack {
    bottom: usize,
    top: usize,
}

impl Stack {
    /// Paints the thread stack from its bottom to the current stack
    /// pointer (minus a margin for this frame).
    pub fn paint() -> Self {
        let (bottom, top) = crate::thread_stack::bounds();
        let sp = cortex_m::register::psp::read() as usize;
        Self::paint_below(bottom, top, sp - 256)
    }

    /// The handler stack: the main stack (MSP) of the fault and NMI
    /// handlers, from the end of static data to the top of RAM.
    pub fn handler_stack() -> Self {
        // The linker symbols only give addresses; nothing is read through them.
        Stack {
            bottom: core::ptr::addr_of!(__sheap) as usize,
            top: core::ptr::addr_of!(_stack_start) as usize,
        }
    }

    /// Paints the handler stack below the main stack pointer; called on the
    /// thread stack, while no handler runs.
    pub fn paint_handler_stack() -> Self {
        let Stack { bottom, top } = Self::handler_stack();
        let sp = cortex_m::register::msp::read() as usize;
        Self::paint_below(bottom, top, sp - 64)
    }

    fn paint_below(bottom: usize, top: usize, end: usize) -> Self {
        let mut p = bottom;
        while p + 4 <= end {
            // SAFETY: bottom..end is the unused part of a stack below its
            // live frames; word-aligned (memory.x's 1 KiB units,
            // cortex-m-rt's aligned __sheap).
            unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
            p += 4;
        }
        Stack { bottom, top }
    }

    /// Bytes of stack ever used: from the top down to the lowest word that
    /// lost its paint.
    pub fn high_water(&self) -> usize {
        let mut p = self.bottom;
        // SAFETY: reading words of the region painted by `paint`.
        while p < self.top && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
            p += 4;
        }
        self.top - p
    }

    /// Size of the region.
    pub fn size(&self) -> usize {
        self.top - self.bottom
    }
}

/// Runs `f` with the stack below the current stack pointer freshly painted
/// and returns its result and the bytes of stack it used (including its own
/// call frame).
pub fn stack_used_by<R>(stack: &Stack, f: impl FnOnce() -> R) -> (R, usize) {
    let sp = cortex_m::register::psp::read() as usize;
    let mut p = stack.bottom;
    while p + 4 <= sp - 64 {
        // SAFETY: unused stack below the live frames, word-aligned.
        unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
    let r = f();
    let mut p = stack.bottom;
    // SAFETY: reading the words just painted.
    while p < sp && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
        p += 4;
    }
    (r, sp - p)
}

/// SysTick on the core clock as a free-running 24-bit down-counter.
pub struct Ticks {
    _syst: SYST,
}

impl Ticks {
    /// Starts SysTick.
    pub fn start() -> Self {
        let mut syst = cortex_m::Peripherals::take().expect("first take").SYST;
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(0x00FF_FFFF);
        syst.clear_current();
        syst.enable_counter();
        Ticks { _syst: syst }
    }

    fn now(&self) -> u32 {
        SYST::get_current()
    }

    fn since(&self, start: u32) -> u32 {
        start.wrapping_sub(self.now()) & 0x00FF_FFFF
    }

    /// Instructions per tick, from a loop of exactly 2 instructions per
    /// iteration (`subs`, `bne`).
    pub fn calibrate(&mut self) -> f32 {
        let n: u32 = 500_000;
        let t0 = self.now();
        // SAFETY: a register-only countdown loop.
        unsafe {
            core::arch::asm!("1:", "subs {0}, {0}, #1", "bne 1b", inout(reg) n => _, options(nomem, nostack));
        }
        let ticks = self.since(t0).max(1);
        (2 * n) as f32 / ticks as f32
    }
}

fn lcg(state: &mut u32) -> f32 {
    *state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
    (*state >> 8) as f32 / (1u32 << 24) as f32
}

fn report(what: &str, samples: &mut [u32], ipt: f32) {
    samples.sort_unstable();
    let q = |f: f32| samples[((samples.len() - 1) as f32 * f) as usize] as f32 * ipt;
    println!(
        "firmware: {what}: {:.0} instructions median ({:.0} min, {:.0} max, {} samples)",
        q(0.5),
        q(0.0),
        q(1.0),
        samples.len()
    );
}

/// Bytes of the frames of one state in [`control_step`]: any layout's.
const STATE_FRAMES_BYTES: usize = 512;

/// Measures `f(x)` and a whole control step (frames in → answer frames
/// queued) at states spread over the model's bounds. Never inlined: its
/// frame (states sized for the largest dimension, a second controller) would
/// otherwise join `main`'s and count against the whole run's stack.
#[inline(never)]
pub fn control_step<P: Policy>(
    mut policy: P,
    cfg: Config,
    ticks: &mut Ticks,
    ipt: f32,
    stack: &Stack,
) {
    const N: usize = 32;
    let (d, d_out) = (policy.dim(), policy.out_dim());
    let (lo, hi) = policy.bounds();
    let mut seed = 12345u32;
    let mut states = [[0.0f32; MAX_DIM]; N];
    for s in states.iter_mut() {
        for k in 0..d {
            let u = 0.25 + 0.5 * lcg(&mut seed);
            s[k] = lo[k] + u * (hi[k] - lo[k]);
        }
        policy.to_valid_state(&mut s[..d]);
    }
    let mut f_ticks = [0u32; N];
    let mut v = [0.0f32; MAX_DIM];
    for (i, x) in states.iter().enumerate() {
        let t0 = ticks.now();
        policy.velocity(&x[..d], &mut v[..d_out]);
        f_ticks[i] = ticks.since(t0);
        core::hint::black_box(&v);
    }
    report("f(x)", &mut f_ticks, ipt);
    let (_, f_stack) = stack_used_by(stack, || {
        policy.velocity(&states[0][..d], &mut v[..d_out]);
        core::hint::black_box(&v);
    });
    println!("firmware: f(x) stack: {f_stack} bytes");

    let mut ctl = Controller::new(cfg, Ok(policy), None);
    while ctl.pop_out().is_some() {}
    let Some(layout) = Layout::new(d, cfg.bus) else {
        return;
    };
    let mut clock = ManualClock::default();
    let id = Message::State.id(cfg.base) as u32;
    let mut step_ticks = [0u32; N];
    // Every part of a state, encoded before the clock starts: classic CAN
    // carries one coordinate per frame (64 × 8 bytes at the largest D), FD
    // up to 15 (5 × 64 bytes), so 512 bytes hold any layout.
    let (parts, len) = (layout.parts(), layout.frame_len());
    if parts * len > STATE_FRAMES_BYTES {
        println!("firmware: control step not measured: {parts} frames of {len} bytes per state");
        return;
    }
    for (i, x) in states.iter().enumerate() {
        let mut frames = [0u8; STATE_FRAMES_BYTES];
        for (p, frame) in frames.chunks_exact_mut(len).enumerate().take(parts) {
            let mut buf = [0u8; MAX_FRAME_LEN];
            if let Some(data) = layout.encode(i as u8, p, &x[..d], &mut buf) {
                frame[..data.len()].copy_from_slice(data);
            }
        }
        let t0 = ticks.now();
        for f in frames.chunks_exact(len).take(parts) {
            let rx = RxFrame {
                id,
                extended: false,
                remote: false,
                data: f,
            };
            ctl.on_frame(&mut clock, rx);
        }
        let mut sent = 0;
        while ctl.answer_next(&mut clock) {
            while let Some(out) = ctl.pop_out() {
                core::hint::black_box(out.data());
                sent += 1;
            }
        }
        while let Some(out) = ctl.pop_out() {
            core::hint::black_box(out.data());
            sent += 1;
        }
        step_ticks[i] = ticks.since(t0);
        core::hint::black_box(sent);
    }
    report(
        "control step (frames in, f(x), answer frames out)",
        &mut step_ticks,
        ipt,
    );
    obstacles(&states, ctl.obstacles().dim(), &lo_hi(&ctl), ticks, ipt);
}

/// The state bounds of the controller's policy.
fn lo_hi<P: Policy>(ctl: &Controller<P>) -> ([f32; MAX_DIM], [f32; MAX_DIM]) {
    let (mut lo, mut hi) = ([0.0f32; MAX_DIM], [0.0f32; MAX_DIM]);
    if let Some(p) = ctl.policy() {
        let (l, h) = p.bounds();
        lo[..l.len()].copy_from_slice(l);
        hi[..h.len()].copy_from_slice(h);
    }
    (lo, hi)
}

/// Instructions the obstacle modulation adds to an answer, for 1, 2 and
/// [`MAX_OBSTACLES`] obstacles within the cutoff of every measured state
/// (the full cost), and for 8 beyond it (the `Γ` evaluations alone).
#[inline(never)]
fn obstacles(
    states: &[[f32; MAX_DIM]],
    dim: Option<usize>,
    bounds: &([f32; MAX_DIM], [f32; MAX_DIM]),
    ticks: &mut Ticks,
    ipt: f32,
) {
    let Some(od) = dim else {
        println!("firmware: obstacles not measured: the model takes no obstacles over CAN");
        return;
    };
    let (lo, hi) = bounds;
    // Obstacles around the middle of the bounds, sized so that every state
    // is within the cutoff (Γ < 10) but outside them (Γ > 1).
    let mut centre = [0.0f32; MAX_DIM];
    let mut span = 0.0f32;
    for k in 0..od {
        centre[k] = 0.5 * (lo[k] + hi[k]);
        span = span.max(hi[k] - lo[k]);
    }
    let v = [0.0f32; MAX_DIM];
    for (count, near) in [
        (1usize, true),
        (2, true),
        (MAX_OBSTACLES, true),
        (MAX_OBSTACLES, false),
    ] {
        let mut set = ObstacleSet::new();
        for i in 0..count {
            let mut c = centre;
            // Spread along the first axis; tiny against the span.
            c[0] += 0.002 * span * i as f32;
            let r = if near { 0.05 * span } else { 1e-6 * span };
            let axes = [r; ncds_embedded::obstacle::MAX_OBSTACLE_DIM];
            if let Ok(o) = Obstacle::new(&c[..od], &axes[..od], 0.0, &v[..od], 0.0) {
                let _ = set.push(o);
            }
        }
        let mut samples = [0u32; 32];
        let mut n = 0;
        let (mut out, mut f) = ([0.0f32; MAX_DIM], [0.0f32; MAX_DIM]);
        for x in states.iter() {
            // A nominal velocity towards the centre: the expensive branch.
            for k in 0..od {
                f[k] = centre[k] - x[k];
            }
            let g = set.min_gamma(&x[..od]);
            if near && !(g > 1.0 && g < ncds_embedded::obstacle::GAMMA_CUTOFF) {
                continue;
            }
            let t0 = ticks.now();
            let _ = set.modulate(&x[..od], &f[..od], &mut out[..od]);
            samples[n] = ticks.since(t0);
            core::hint::black_box(&out);
            n += 1;
        }
        if n == 0 {
            println!("firmware: obstacles not measured: no state within their cutoff");
            return;
        }
        let what: &str = match (count, near) {
            (1, _) => "obstacle modulation, 1 obstacle near",
            (2, _) => "obstacle modulation, 2 obstacles near",
            (_, true) => "obstacle modulation, 8 obstacles near",
            _ => "obstacle modulation, 8 obstacles beyond the cutoff",
        };
        report(what, &mut samples[..n], ipt);
    }
}
