//! How long a state waits for its answer in `firmware-sim`'s fixed-rate
//! loop, at each `--rate-hz`: `firmware_sim::run` on real time
//! (`firmware_sim::clock::SleepClock`, as the binary waits, on a thread
//! scheduled by `firmware_sim::realtime` as the binary's loop thread is)
//! with a host that sends a state every 1.0005 ms, so its phase against the loop's periods sweeps through all
//! values. The latency is from a state's arrival to its answer's last
//! frame; the loop thread's CPU share beside it. Rates in turn, `--rounds`
//! times, so the host's load falls on each alike.
//!
//! ```text
//! cargo run --release -p firmware-sim --example answer_latency -- MODEL [--seconds S] [--rounds R] [--rates 1000,10000]
//! ```

mod common;

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use common::{flag, middle, state_frames, thread_cpu};
use embedded_can::{Frame, StandardId};
use firmware_sim::clock::SleepClock;
use firmware_sim::loopback::{LoopError, LoopFrame};
use firmware_sim::realtime::schedule_loop_thread;
use firmware_sim::{run, Config, Controller, ModelPolicy};
use ncds_embedded::blob::AlignedBytes;
use ncds_embedded::can::{Bus, Layout, Message};
use ncds_embedded::Model;

/// The host's state period: 1 ms and a drift of 0.5 µs: its phase sweeps the loop's
/// millisecond every 2 000 states.
const HOST_PERIOD_NS: u64 = 1_000_500;
const BASE: u16 = 0x100;

/// The host: a state due every [`HOST_PERIOD_NS`], its frames handed to
/// the loop once due; the answers' last frames timed as they are sent.
struct Host {
    layout: Layout,
    x: Vec<f32>,
    start: Instant,
    sent_states: u64,
    pending: VecDeque<LoopFrame>,
    /// Arrival time (ns since `start`) of each state, by sequence number.
    arrived: [u64; 256],
    latencies_ns: Vec<u64>,
}

impl Host {
    fn now_ns(&self) -> u64 {
        self.start.elapsed().as_nanos() as u64
    }
}

impl embedded_can::nb::Can for Host {
    type Frame = LoopFrame;
    type Error = LoopError;

    fn transmit(&mut self, frame: &LoopFrame) -> nb::Result<Option<LoopFrame>, LoopError> {
        let velocity = StandardId::new(Message::Velocity.id(BASE)).expect("id");
        if frame.id() == velocity.into() {
            let (seq, part) = self
                .layout
                .decode_header(Message::Velocity, frame.data())
                .expect("a VELOCITY part");
            if part as usize == self.layout.parts() - 1 {
                let latency = self.now_ns().saturating_sub(self.arrived[seq as usize]);
                self.latencies_ns.push(latency);
            }
        }
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<LoopFrame, LoopError> {
        let now = self.now_ns();
        while (self.sent_states + 1) * HOST_PERIOD_NS <= now {
            self.sent_states += 1;
            let seq = (self.sent_states % 256) as u8;
            self.arrived[seq as usize] = self.sent_states * HOST_PERIOD_NS;
            self.pending
                .extend(state_frames(&self.layout, BASE, seq, &self.x));
        }
        self.pending.pop_front().ok_or(nb::Error::WouldBlock)
    }
}

/// One run at `rate_hz` for `seconds`: the latencies (ns) and the CPU share.
fn measure(blob: &[u8], rate_hz: u32, seconds: f64) -> (Vec<u64>, f64) {
    let model = Model::from_blob(blob).expect("valid blob");
    let policy = ModelPolicy::on_heap(model).expect("scratch");
    let x = middle(&policy);
    let bus = Bus::Classic;
    let cfg = Config {
        period_ns: 1_000_000_000 / rate_hz as u64,
        ..Config::new(BASE, bus)
    };
    let mut ctl = Controller::new(cfg, Ok(policy), None);
    let start = Instant::now();
    let mut host = Host {
        layout: Layout::new(x.len(), bus).expect("dimension"),
        x,
        start,
        sent_states: 0,
        pending: VecDeque::new(),
        arrived: [0; 256],
        latencies_ns: Vec::new(),
    };
    let mut clock = SleepClock::starting_at(start);
    let cpu = thread_cpu();
    let end = Duration::from_secs_f64(seconds);
    run(&mut host, &mut clock, &mut ctl, || start.elapsed() >= end);
    let share = (thread_cpu() - cpu).as_secs_f64() / start.elapsed().as_secs_f64();
    (host.latencies_ns, share)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .expect("usage: answer_latency MODEL [--seconds S] [--rounds R] [--rates A,B]");
    let seconds: f64 = flag(&args, "--seconds").map_or(3.0, |s| s.parse().expect("--seconds"));
    let rounds: usize = flag(&args, "--rounds").map_or(3, |s| s.parse().expect("--rounds"));
    let rates: Vec<u32> = flag(&args, "--rates")
        .unwrap_or("1000,10000")
        .split(',')
        .map(|r| r.parse().expect("--rates"))
        .collect();
    let raw = std::fs::read(path).expect("read model");
    let bytes = AlignedBytes::new(&raw);
    let blob = bytes.as_bytes();
    // On a thread of its own, scheduled as the binary's loop thread is.
    std::thread::scope(|scope| {
        scope.spawn(|| report(blob, &rates, rounds, seconds));
    });
}

/// Measures each rate `rounds` times and prints the table.
fn report(blob: &[u8], rates: &[u32], rounds: usize, seconds: f64) {
    let s = schedule_loop_thread(None).expect("timer slack");
    let mut all: Vec<(Vec<u64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); rates.len()];
    for _ in 0..rounds {
        for (k, &rate) in rates.iter().enumerate() {
            let (lat, cpu) = measure(blob, rate, seconds);
            all[k].0.extend(lat);
            all[k].1.push(cpu);
        }
    }
    println!("{s}; a state every {HOST_PERIOD_NS} ns, {rounds} rounds of {seconds} s per rate");
    println!("| --rate-hz | answers | p50 (us) | p90 | p99 | max | loop thread CPU |");
    println!("|---|---|---|---|---|---|---|");
    for (k, rate) in rates.iter().enumerate() {
        let (lat, cpu) = &mut all[k];
        lat.sort_unstable();
        let q = |f: f64| lat[((lat.len() - 1) as f64 * f).round() as usize] as f64 / 1e3;
        let (lo, hi) = cpu
            .iter()
            .fold((f64::MAX, 0.0f64), |(a, b), &c| (a.min(c), b.max(c)));
        println!(
            "| {rate} | {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.1}–{:.1} % |",
            lat.len(),
            q(0.5),
            q(0.9),
            q(0.99),
            q(1.0),
            100.0 * lo,
            100.0 * hi
        );
    }
}
