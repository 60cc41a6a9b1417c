//! Native cost of one control step of the firmware loop (frames of a state
//! in → reassembly, bounds check, f(x), answer frames out) on the loopback
//! bus, for a trained blob: `cargo run --release -p firmware-sim --example
//! loop_bench -- MODEL`. Prints median / p99 / max in µs.

mod common;

use std::time::Instant;

use common::{middle, state_frames};
use firmware_sim::clock::ManualClock;
use firmware_sim::loopback::Loopback;
use firmware_sim::{run, Config, Controller, ModelPolicy, Policy};
use ncds_embedded::blob::AlignedBytes;
use ncds_embedded::can::{Bus, Layout};
use ncds_embedded::Model;

fn bench<P: Policy>(policy: P, bus: Bus) -> Vec<f64> {
    let cfg = Config::new(0x100, bus);
    let dim = policy.dim();
    let mid = middle(&policy);
    let mut ctl = Controller::new(cfg, Ok(policy), None);
    let layout = Layout::new(dim, bus).expect("dimension");
    let mut can = Loopback::default();
    let mut clock = ManualClock::default();
    let mut times = Vec::new();
    for n in 0..20_000u32 {
        let x: Vec<f32> = mid
            .iter()
            .enumerate()
            .map(|(k, c)| c + ((n as f32 * 0.37 + k as f32) % 7.0))
            .collect();
        for frame in state_frames(&layout, 0x100, n as u8, &x) {
            can.to_controller.push_back(frame).expect("room");
        }
        let t = Instant::now();
        let mut periods = 0;
        run(&mut can, &mut clock, &mut ctl, || {
            periods += 1;
            periods > 1
        });
        times.push(t.elapsed().as_secs_f64() * 1e6);
        can.sent.clear();
    }
    times.sort_by(|a, b| a.total_cmp(b));
    times
}

fn main() {
    let path = std::env::args().nth(1).expect("usage: loop_bench MODEL");
    let raw = std::fs::read(&path).expect("read model");
    let bytes = AlignedBytes::new(&raw);
    for bus in [Bus::Classic, Bus::Fd] {
        let model = Model::from_blob(bytes.as_bytes()).expect("valid blob");
        let t = bench(ModelPolicy::on_heap(model).expect("scratch"), bus);
        let q = |f: f64| t[((t.len() - 1) as f64 * f) as usize];
        println!(
            "{bus:?}: control step (frames in, f(x), frames out, one loop period) median {:.1} us, p99 {:.1} us, max {:.1} us",
            q(0.5),
            q(0.99),
            t[t.len() - 1]
        );
    }
}
