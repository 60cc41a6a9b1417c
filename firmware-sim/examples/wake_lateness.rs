//! How late a 1 kHz loop's thread wakes from its sleep on this host, as
//! `firmware-sim` schedules it (`firmware_sim::realtime`): the default timer slack, the 1 ns slack the
//! loop asks for, and `--rt-priority`'s SCHED_FIFO with locked memory.
//! The three run in turn on fresh threads, `--rounds` times, so the host's
//! load falls on all of them alike.
//!
//! ```text
//! cargo run --release -p firmware-sim --example wake_lateness -- [--periods N] [--rounds R] [--priority P]
//! ```

mod common;

use std::time::Instant;

use common::flag;
use firmware_sim::clock::{Clock, SleepClock};
use firmware_sim::realtime::schedule_loop_thread;
use nix::sys::mman::munlockall;

/// The loop's period, 1 ms.
const PERIOD_NS: u64 = 1_000_000;

#[derive(Clone, Copy, Debug)]
enum Mode {
    DefaultSlack,
    Slack1ns,
    Fifo(u8),
}

impl Mode {
    fn name(self) -> String {
        match self {
            Mode::DefaultSlack => "normal, default timer slack".into(),
            Mode::Slack1ns => "normal, timer slack 1 ns".into(),
            Mode::Fifo(p) => format!("SCHED_FIFO {p}, memory locked"),
        }
    }

    /// Schedules the calling thread as `firmware-sim` does; `Err` says why
    /// it cannot.
    fn apply(self) -> Result<(), String> {
        let rt_priority = match self {
            Mode::DefaultSlack => return Ok(()),
            Mode::Slack1ns => None,
            Mode::Fifo(p) => Some(p),
        };
        schedule_loop_thread(rt_priority)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
}

/// Wake-up lateness in ns of `periods` sleeps to a 1 ms grid on the clock
/// the binary's loop waits on ([`SleepClock`]).
fn lateness(mode: Mode, periods: usize) -> Result<Vec<u64>, String> {
    std::thread::spawn(move || {
        mode.apply()?;
        let mut clock = SleepClock::starting_at(Instant::now());
        let mut late = Vec::with_capacity(periods);
        for k in 1..=periods as u64 {
            let due = k * PERIOD_NS;
            clock.wait_until(due);
            late.push(clock.now_ns().saturating_sub(due));
        }
        if matches!(mode, Mode::Fifo(_)) {
            // mlockall is the process's: the next modes run without it.
            let _ = munlockall();
        }
        Ok(late)
    })
    .join()
    .expect("the measuring thread panicked")
}

fn quantile(sorted: &[u64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize] as f64 / 1e3
}

fn arg(args: &[String], name: &str, default: usize) -> usize {
    flag(args, name).map_or(default, |v| {
        v.parse()
            .unwrap_or_else(|_| panic!("{name}: `{v}` is not a count"))
    })
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let periods = arg(&args, "--periods", 5000);
    let rounds = arg(&args, "--rounds", 3);
    let priority = arg(&args, "--priority", 80) as u8;
    let modes = [Mode::DefaultSlack, Mode::Slack1ns, Mode::Fifo(priority)];
    let mut all: Vec<Vec<u64>> = vec![Vec::new(); modes.len()];
    let mut refused: Vec<Option<String>> = vec![None; modes.len()];
    for _ in 0..rounds {
        for (k, mode) in modes.iter().enumerate() {
            match lateness(*mode, periods) {
                Ok(late) => all[k].extend(late),
                Err(e) => refused[k] = Some(e),
            }
        }
    }
    println!(
        "wake-up lateness of a 1 kHz sleep, {rounds} rounds of {periods} periods per mode (us)"
    );
    println!("| scheduling | p50 | p90 | p99 | p99.9 | max |");
    println!("|---|---|---|---|---|---|");
    for (k, mode) in modes.iter().enumerate() {
        if let Some(e) = &refused[k] {
            println!("| {} | refused: {e} | | | | |", mode.name());
            continue;
        }
        let mut s = all[k].clone();
        s.sort_unstable();
        println!(
            "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            mode.name(),
            quantile(&s, 0.5),
            quantile(&s, 0.9),
            quantile(&s, 0.99),
            quantile(&s, 0.999),
            quantile(&s, 1.0)
        );
    }
}
