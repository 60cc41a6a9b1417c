//! The fixed-rate loop (`runner::run`) on a trace played at its own pace
//! (`TraceBus`), against the lock-step replay of the same trace: what the
//! MCU image runs with `--realtime`, checked here on the host's clock model.

use std::cell::Cell;

use firmware_sim::clock::ManualClock;
use firmware_sim::replay::Replay;
use firmware_sim::trace::TraceFrame;
use firmware_sim::trace_bus::TraceBus;
use firmware_sim::{run, Check, Config, Controller, Exit, Policy};
use ncds_embedded::can::{Bus, Layout, Message, StatusReport};

const BASE: u16 = 0x180;
const MS: u64 = 1_000_000;

use crate::common::{expected_velocity, Linear};

/// Component `i` of the trace's state `k` (within the model's ±100).
fn component(k: usize, i: usize) -> f32 {
    20.0 - 0.1 * k as f32 + 0.25 * i as f32
}

/// A host's trace: `states` states 1 ms apart from t = 1 s, every 50th
/// one non-finite, every 70th out of bounds, and a frame of a wrong length
/// after state 100.
fn trace(dim: usize, bus: Bus, states: usize) -> Vec<TraceFrame> {
    let layout = Layout::new(dim, bus).unwrap();
    let id = Message::State.id(BASE) as u32;
    let fd = (bus == Bus::Fd).then_some(1);
    let mut out = Vec::new();
    for k in 0..states {
        let ts = 1_000_000 + 1000 * k as u64;
        let mut x: Vec<f32> = (0..dim).map(|i| component(k, i)).collect();
        if k % 50 == 49 {
            x[0] = f32::NAN;
        } else if k % 70 == 69 {
            x[dim - 1] = 150.0;
        }
        for p in 0..layout.parts() {
            let mut buf = [0u8; 64];
            let data = layout.encode(k as u8, p, &x, &mut buf).unwrap();
            out.push(TraceFrame::new(ts, id, false, fd, data).unwrap());
        }
        if k == 100 {
            out.push(TraceFrame::new(ts + 300, id, false, fd, &[0, 0, 1]).unwrap());
        }
    }
    out
}

fn config(bus: Bus) -> Config {
    Config::new(BASE, bus)
}

/// The VELOCITY lines of a candump log, and the last STATUS report in it.
fn answers(log: &str) -> (Vec<&str>, StatusReport) {
    let mut report = StatusReport::booting();
    let mut velocities = Vec::new();
    for line in log.lines() {
        let f = TraceFrame::parse(line).unwrap().unwrap();
        if f.id == Message::Status.id(BASE) as u32 {
            report.decode_page(f.data()).unwrap();
        } else {
            assert_eq!(f.id, Message::Velocity.id(BASE) as u32, "{line}");
            velocities.push(line);
        }
    }
    (velocities, report)
}

fn replayed(dim: usize, bus: Bus, frames: &[TraceFrame]) -> String {
    let mut replay = Replay::new(Controller::new(config(bus), Ok(Linear::new(dim)), None));
    let mut out = String::new();
    for f in frames {
        replay.feed(f, &mut out, "can0").unwrap();
    }
    replay.finish(&mut out, "can0").unwrap();
    out
}

/// Runs the fixed-rate loop on `frames` played in time; each clock
/// reading costs `per_read_ns`. Returns the log, the loop's deadline
/// misses and how it exited.
fn looped(
    dim: usize,
    bus: Bus,
    frames: &[TraceFrame],
    per_read_ns: u64,
) -> (String, StatusReport, Exit) {
    let clock = Cell::new(ManualClock {
        now: 7 * MS,
        per_read_ns,
    });
    let ended = Cell::new(None);
    let mut out = String::new();
    let mut ctl = Controller::new(config(bus), Ok(Linear::new(dim)), None);
    let exit = {
        let mut can = TraceBus::new(&clock, frames.iter().copied(), &mut out, "can0", &ended);
        let exit = run(&mut can, &mut &clock, &mut ctl, || {
            ended.get().is_some_and(|t| clock.get().now > t + 20 * MS)
        });
        assert!(!can.write_failed());
        exit
    };
    (out, *ctl.report(), exit)
}

#[test]
fn the_fixed_rate_loop_on_a_timed_trace_answers_as_the_lock_step_replay() {
    for (dim, bus) in [
        (2, Bus::Classic),
        (7, Bus::Classic),
        (7, Bus::Fd),
        (44, Bus::Fd),
    ] {
        let frames = trace(dim, bus, 300);
        let replay_log = replayed(dim, bus, &frames);
        let (loop_log, report, exit) = looped(dim, bus, &frames, 0);
        assert_eq!(exit, Exit::Shutdown);
        let (want, want_report) = answers(&replay_log);
        let (got, _) = answers(&loop_log);
        // With no compute time each state is answered in the period it
        // arrives in, which is its own millisecond: the same lines, the
        // same timestamps.
        assert_eq!(got, want, "D = {dim} {bus:?}");
        assert_eq!(
            got.len(),
            (300 - 6 - 4) * Layout::new(dim, bus).unwrap().parts()
        );
        assert_eq!(report.counters, want_report.counters, "D = {dim} {bus:?}");
        assert_eq!(report.counters.bad_frames, 1);
        assert_eq!(report.counters.non_finite_input, 6);
        assert_eq!(report.counters.out_of_bounds_input, 4);
        assert_eq!(report.counters.deadline_misses, 0);
    }
}

#[test]
fn a_loop_slower_than_the_trace_misses_deadlines_and_answers_the_newest_states() {
    let frames = trace(2, Bus::Classic, 240);
    // Every clock reading costs 0.2 ms: a period's work takes longer than
    // the period, so states pile up between two periods' receives.
    let (log, report, _) = looped(2, Bus::Classic, &frames, 200_000);
    let c = report.counters;
    assert!(c.deadline_misses > 0, "{c:?}");
    let (got, _) = answers(&log);
    let layout = Layout::new(2, Bus::Classic).unwrap();
    let mut seqs = Vec::new();
    for pair in got.chunks(layout.parts()) {
        let mut v = [f32::NAN; 2];
        let mut seq = 0;
        for line in pair {
            let f = TraceFrame::parse(line).unwrap().unwrap();
            let (s, part) = layout.decode_header(Message::Velocity, f.data()).unwrap();
            layout.decode_components(part as usize, f.data(), &mut v);
            seq = s;
        }
        seqs.push(seq as usize);
        let x = [component(seq as usize, 0), component(seq as usize, 1)];
        let want = expected_velocity(&x);
        assert_eq!(
            v.map(f32::to_bits),
            [want[0].to_bits(), want[1].to_bits()],
            "seq {seq}"
        );
    }
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "answers in order");
    // Every state is counted exactly once: answered, rejected or dropped.
    let rejected = (c.non_finite_input + c.out_of_bounds_input) as usize;
    assert_eq!(
        seqs.len() + rejected + c.overload_dropped as usize,
        240,
        "{c:?}"
    );
    assert!(c.overload_dropped > 0, "{c:?}");
}

/// [`Linear`] on a manual clock, but one state's answer takes
/// `slow_ns`: an overrun of the period it is computed in.
struct SlowOnce<'c> {
    inner: Linear,
    clock: &'c Cell<ManualClock>,
    slow_x0: f32,
    slow_ns: u64,
}

impl Policy for SlowOnce<'_> {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn check(&self, x: &[f32]) -> Check {
        self.inner.check(x)
    }
    fn velocity(&mut self, x: &[f32], v: &mut [f32]) {
        if x[0] == self.slow_x0 {
            let mut c = self.clock.get();
            c.now += self.slow_ns;
            self.clock.set(c);
        }
        self.inner.velocity(x, v);
    }
    fn model_id(&self) -> u32 {
        self.inner.model_id()
    }
    fn bounds(&self) -> (&[f32], &[f32]) {
        self.inner.bounds()
    }
    fn unit(&self) -> &str {
        self.inner.unit()
    }
}

#[test]
fn after_an_overrun_the_loop_is_back_on_its_period_grid() {
    let frames = trace(2, Bus::Classic, 40);
    let replay_log = replayed(2, Bus::Classic, &frames);
    let clock = Cell::new(ManualClock {
        now: 7 * MS,
        per_read_ns: 0,
    });
    let ended = Cell::new(None);
    let mut out = String::new();
    // State 10's answer takes 1.6 ms: its period and the next overrun.
    let policy = SlowOnce {
        inner: Linear::new(2),
        clock: &clock,
        slow_x0: component(10, 0),
        slow_ns: 1_600_000,
    };
    let mut ctl = Controller::new(config(Bus::Classic), Ok(policy), None);
    {
        let mut can = TraceBus::new(&clock, frames.iter().copied(), &mut out, "can0", &ended);
        run(&mut can, &mut &clock, &mut ctl, || {
            ended.get().is_some_and(|t| clock.get().now > t + 20 * MS)
        });
    }
    assert_eq!(ctl.report().counters.deadline_misses, 1);
    let (got, _) = answers(&out);
    let (want, _) = answers(&replay_log);
    // The replay answers each state in its own millisecond. The loop
    // answers state 10 at 10.0 + 1.6 ms, states 11 and 12 together in the
    // period that starts at 12 ms (the one at 11 ms was overrun), and from
    // there on each state in its own millisecond again, as the replay.
    let stamp = |line: &str| TraceFrame::parse(line).unwrap().unwrap().ts_us;
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        let (tg, tw) = (stamp(g), stamp(w));
        let k = (tw - 1_000_000) / 1000;
        match k {
            10 => assert_eq!(tg, tw + 1600, "{g}"),
            11 => assert_eq!(tg, tw + 1000, "{g}"),
            _ => assert_eq!(tg, tw, "state {k}: {g} against {w}"),
        }
        assert_eq!(g.split_once(' ').unwrap().1, w.split_once(' ').unwrap().1);
    }
}
