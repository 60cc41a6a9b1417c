//! The CPU a 1 kHz loop takes on a bus whose transmit queue stays full (a
//! congested bus, or one where no node acknowledges): `firmware_sim::run`
//! on real time (`firmware_sim::clock::SleepClock`, as the binary waits)
//! with a state arriving every period and every send refused
//! (`WouldBlock`), as SocketCAN refuses sends into a full queue. Prints the loop thread's CPU time against the wall
//! time, and how often the driver was offered a frame.
//!
//! ```text
//! cargo run --release -p firmware-sim --example busy_bus_cpu -- MODEL [SECONDS]
//! ```

mod common;

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use common::{middle, state_frames, thread_cpu};
use firmware_sim::clock::SleepClock;
use firmware_sim::loopback::{LoopError, LoopFrame};
use firmware_sim::{run, Config, Controller, ModelPolicy};
use ncds_embedded::blob::AlignedBytes;
use ncds_embedded::can::{Bus, Layout};
use ncds_embedded::Model;

/// A bus that hands the loop one state's frames every millisecond and
/// refuses every send.
struct FullQueue {
    state: Vec<LoopFrame>,
    start: Instant,
    states_given: u64,
    pending: VecDeque<LoopFrame>,
    offers: u64,
}

impl embedded_can::nb::Can for FullQueue {
    type Frame = LoopFrame;
    type Error = LoopError;

    fn transmit(&mut self, _: &LoopFrame) -> nb::Result<Option<LoopFrame>, LoopError> {
        self.offers += 1;
        Err(nb::Error::WouldBlock)
    }

    fn receive(&mut self) -> nb::Result<LoopFrame, LoopError> {
        let due = self.start.elapsed().as_millis() as u64;
        while self.states_given < due {
            self.pending.extend(self.state.iter().copied());
            self.states_given += 1;
        }
        self.pending.pop_front().ok_or(nb::Error::WouldBlock)
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().expect("usage: busy_bus_cpu MODEL [SECONDS]");
    let seconds: f64 = args.next().map_or(3.0, |s| s.parse().expect("SECONDS"));
    let raw = std::fs::read(&path).expect("read model");
    let bytes = AlignedBytes::new(&raw);
    let model = Model::from_blob(bytes.as_bytes()).expect("valid blob");
    let policy = ModelPolicy::on_heap(model).expect("scratch");
    let mid = middle(&policy);
    let bus = Bus::Classic;
    let layout = Layout::new(mid.len(), bus).expect("dimension");
    let state = state_frames(&layout, 0x100, 0, &mid).collect();
    let cfg = Config {
        // The host's states never stop: no hold from the input timeout.
        timeout_ns: 1_000_000_000,
        ..Config::new(0x100, bus)
    };
    let mut ctl = Controller::new(cfg, Ok(policy), None);
    let mut can = FullQueue {
        state,
        start: Instant::now(),
        states_given: 0,
        pending: VecDeque::new(),
        offers: 0,
    };
    let mut clock = SleepClock::starting_at(Instant::now());
    let (wall, cpu) = (Instant::now(), thread_cpu());
    let end = Duration::from_secs_f64(seconds);
    run(&mut can, &mut clock, &mut ctl, || wall.elapsed() >= end);
    let (wall, cpu) = (wall.elapsed(), thread_cpu() - cpu);
    let c = ctl.report().counters;
    println!(
        "{:.2} s: loop thread CPU {:.3} s ({:.1} %), {} offers to the driver, {} frames dropped, {} deadline misses",
        wall.as_secs_f64(),
        cpu.as_secs_f64(),
        100.0 * cpu.as_secs_f64() / wall.as_secs_f64(),
        can.offers,
        c.tx_dropped,
        c.deadline_misses
    );
}
