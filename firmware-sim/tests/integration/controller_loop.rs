//! The control loop on the in-memory loopback bus: answers, reassembly,
//! counters, hold/timeout, commands and a faulted image, without SocketCAN.

use embedded_can::{ExtendedId, Frame, StandardId};
use firmware_sim::clock::ManualClock;
use firmware_sim::loopback::{LoopFrame, Loopback};
use firmware_sim::{run, Check, Config, Controller, Exit, ModelPolicy, Policy};
use ncds_embedded::can::status::FaultCode;
use ncds_embedded::can::{Bus, Command, ControllerState, Counters, Layout, Message, StatusReport};

const BASE: u16 = 0x240;
const MS: u64 = 1_000_000;

use crate::common::{expected_velocity, Linear};

fn std_frame(id: u16, data: &[u8]) -> LoopFrame {
    LoopFrame::new(StandardId::new(id).unwrap(), data).unwrap()
}

/// The host side of the loopback: sends states and commands, collects answers.
struct Rig<P: Policy = Linear> {
    bus: Loopback,
    clock: ManualClock,
    ctl: Controller<P>,
    layout: Layout,
    report: StatusReport,
}

impl Rig {
    fn new(dim: usize, bus: Bus) -> Self {
        Rig::with(Linear::new(dim), bus)
    }
}

impl<P: Policy> Rig<P> {
    /// The controller of `policy` on `bus`, 20 ms input timeout.
    fn with(policy: P, bus: Bus) -> Self {
        let cfg = Config {
            timeout_ns: 20 * MS,
            ..Config::new(BASE, bus)
        };
        let dim = policy.dim();
        Rig {
            bus: Loopback::default(),
            clock: ManualClock::default(),
            ctl: Controller::new(cfg, Ok(policy), None),
            layout: Layout::new(dim, bus).unwrap(),
            report: StatusReport::booting(),
        }
    }

    fn state_frames(&self, seq: u8, x: &[f32]) -> Vec<LoopFrame> {
        (0..self.layout.parts())
            .map(|p| {
                let mut buf = [0u8; 64];
                std_frame(
                    Message::State.id(BASE),
                    self.layout.encode(seq, p, x, &mut buf).unwrap(),
                )
            })
            .collect()
    }

    fn push(&mut self, frames: impl IntoIterator<Item = LoopFrame>) {
        for f in frames {
            self.bus.to_controller.push_back(f).unwrap();
        }
    }

    /// Runs the loop for `periods` loop periods; returns how it exited.
    fn step(&mut self, periods: usize) -> Exit {
        let mut n = 0;
        run(&mut self.bus, &mut self.clock, &mut self.ctl, || {
            n += 1;
            n > periods
        })
    }

    /// Sends state `seq` at `x`, runs one period and checks that exactly
    /// that state was answered, bit for bit.
    fn answered_in_one_period(&mut self, seq: u8, x: &[f32]) {
        let f = self.state_frames(seq, x);
        self.push(f);
        self.step(1);
        let answers = self.answers();
        assert_eq!(answers.len(), 1, "state {seq}: {answers:?}");
        assert_eq!(answers[0].0, seq);
        assert_eq!(bits(&answers[0].1), bits(&expected_velocity(x)));
    }

    /// The VELOCITY frames sent since the last call, as sent; status pages
    /// are folded into `self.report`.
    fn velocity_frames(&mut self) -> Vec<LoopFrame> {
        let mut out = Vec::new();
        while let Some(f) = self.bus.sent.pop_front() {
            let id = match f.id() {
                embedded_can::Id::Standard(s) => s.as_raw(),
                _ => panic!("controller sent an extended id"),
            };
            if id == Message::Status.id(BASE) {
                self.report.decode_page(f.data()).unwrap();
            } else if id == Message::Velocity.id(BASE) {
                out.push(f);
            } else {
                panic!("unexpected id {id:#x}");
            }
        }
        out
    }

    /// Velocity answers sent since the last call, `(seq, vector)`, read in
    /// the host's layout `self.layout`; status pages are folded into
    /// `self.report`.
    fn answers(&mut self) -> Vec<(u8, Vec<f32>)> {
        let frames = self.velocity_frames();
        assemble(&self.layout, &frames)
    }
}

/// VELOCITY `frames` read as a host on `layout` reads them: `(seq, vector)`
/// per `layout.parts()` frames; panics if a vector is left incomplete.
fn assemble(layout: &Layout, frames: &[LoopFrame]) -> Vec<(u8, Vec<f32>)> {
    let mut out: Vec<(u8, Vec<f32>)> = Vec::new();
    let mut parts_seen = 0;
    let mut v = vec![f32::NAN; layout.dim()];
    for f in frames {
        let (seq, part) = layout.decode_header(Message::Velocity, f.data()).unwrap();
        layout.decode_components(part as usize, f.data(), &mut v);
        parts_seen += 1;
        if parts_seen == layout.parts() {
            out.push((seq, v.clone()));
            parts_seen = 0;
        }
    }
    assert_eq!(parts_seen, 0, "a velocity vector was sent incomplete");
    out
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|c| c.to_bits()).collect()
}

#[test]
fn answers_every_complete_state_bit_exactly_in_any_part_order() {
    for (dim, bus) in [
        (2, Bus::Classic),
        (3, Bus::Classic),
        (8, Bus::Classic),
        (2, Bus::Fd),
        (44, Bus::Fd),
    ] {
        let mut rig = Rig::new(dim, bus);
        let mut sent = Vec::new();
        let mut answers = Vec::new();
        for seq in 0..=255u8 {
            let x: Vec<f32> = (0..dim)
                .map(|k| (seq as f32 * 0.37 - 40.0) + k as f32 * 0.5)
                .collect();
            let mut frames = rig.state_frames(seq, &x);
            if seq % 3 == 1 {
                frames.reverse();
            }
            rig.push(frames);
            sent.push((seq, x));
            rig.step(1);
            answers.extend(rig.answers());
        }
        assert_eq!(answers.len(), 256, "dim {dim} {bus:?}");
        for ((seq, v), (sseq, x)) in answers.iter().zip(&sent) {
            assert_eq!(seq, sseq);
            assert_eq!(bits(v), bits(&expected_velocity(x)));
        }
        assert_eq!(
            rig.report.counters,
            Counters::default(),
            "dim {dim} {bus:?}"
        );
        assert_eq!(rig.report.state, ControllerState::Running);
        assert_eq!(rig.report.model_id, 0x1234_5678);
    }
}

#[test]
fn dropped_parts_and_vectors_are_counted_exactly() {
    let mut rig = Rig::new(3, Bus::Classic);
    let x = [1.0f32, 2.0, 3.0];
    let mut expect_answers = Vec::new();
    // seq 0..40: drop part 1 of every 5th, the whole vector of every 7th.
    let (mut incomplete, mut gaps) = (0u16, 0u16);
    let mut last_complete: Option<u8> = None;
    for seq in 0..40u8 {
        let frames = rig.state_frames(seq, &x);
        if seq % 7 == 3 {
            continue;
        }
        if seq % 5 == 2 {
            rig.push([frames[0], frames[2]]);
            rig.step(1);
            incomplete += 1;
            continue;
        }
        rig.push(frames);
        rig.step(1);
        if let Some(p) = last_complete {
            gaps += (seq - p - 1) as u16;
        }
        last_complete = Some(seq);
        expect_answers.push(seq);
    }
    rig.step(2);
    let got: Vec<u8> = rig.answers().into_iter().map(|(s, _)| s).collect();
    assert_eq!(got, expect_answers);
    assert_eq!(rig.report.counters.incomplete_vectors, incomplete);
    assert_eq!(rig.report.counters.sequence_gaps, gaps);
    assert!(incomplete > 0 && gaps > incomplete);
}

#[test]
fn malformed_frames_are_counted_and_ignored_and_foreign_ids_are_not() {
    let mut rig = Rig::new(2, Bus::Classic);
    let good = rig.state_frames(5, &[1.0, -1.0]);
    let state = Message::State.id(BASE);
    rig.push([
        std_frame(state, &good[0].data()[..5]),         // bad length
        std_frame(state, &[5, 2, 0, 0, 0, 0]),          // bad part index
        std_frame(BASE + 6, &[0; 8]),                   // reserved id in the block
        std_frame(Message::Velocity.id(BASE), &[0; 6]), // controller-only message
        LoopFrame::new_remote(StandardId::new(state).unwrap(), 6).unwrap(), // remote
        std_frame(Message::Command.id(BASE), &[42]),    // unknown command
        std_frame(Message::Command.id(BASE), &[]),      // empty command
        std_frame(BASE - 1, &[1, 2, 3]),                // another node: ignored
        std_frame(BASE + 8, &[1, 2, 3]),                // another node: ignored
        LoopFrame::new(
            ExtendedId::new(BASE as u32 + 1).unwrap(),
            &[5, 0, 0, 0, 0, 0],
        )
        .unwrap(),
    ]);
    rig.push(good);
    rig.step(1);
    let answers = rig.answers();
    assert_eq!(answers.len(), 1);
    assert_eq!(answers[0].0, 5);
    assert_eq!(
        rig.report.counters,
        Counters {
            bad_frames: 7,
            ..Counters::default()
        }
    );
}

#[test]
fn non_finite_and_out_of_bounds_states_are_rejected_and_counted() {
    let mut rig = Rig::new(2, Bus::Classic);
    let states: [(u8, [f32; 2]); 6] = [
        (0, [f32::NAN, 0.0]),
        (1, [0.0, f32::INFINITY]),
        (2, [f32::NEG_INFINITY, 1.0]),
        (3, [100.5, 0.0]),
        (4, [0.0, -1e9]),
        (5, [3.0, 4.0]),
    ];
    for (seq, x) in states {
        let f = rig.state_frames(seq, &x);
        rig.push(f);
    }
    rig.step(1);
    let answers = rig.answers();
    assert_eq!(answers.len(), 1);
    assert_eq!(answers[0].0, 5);
    let c = rig.report.counters;
    assert_eq!(
        (c.non_finite_input, c.out_of_bounds_input, c.sequence_gaps),
        (3, 2, 0)
    );
    assert_eq!(rig.report.state, ControllerState::Running);
}

/// The stand-in model with its velocity times `1e37`: infinite where
/// `|f(x)|` passes 34, NaN at `x1 = 7`.
struct Overflowing(Linear);

impl Policy for Overflowing {
    fn dim(&self) -> usize {
        self.0.dim()
    }
    fn check(&self, x: &[f32]) -> Check {
        self.0.check(x)
    }
    fn velocity(&mut self, x: &[f32], v: &mut [f32]) {
        self.0.velocity(x, v);
        v.iter_mut().for_each(|c| *c *= 1e37);
        if x[0] == 7.0 {
            v[1] = f32::NAN;
        }
    }
    fn model_id(&self) -> u32 {
        self.0.model_id()
    }
    fn bounds(&self) -> (&[f32], &[f32]) {
        self.0.bounds()
    }
    fn unit(&self) -> &str {
        self.0.unit()
    }
}

#[test]
fn a_non_finite_velocity_is_answered_as_zeros_and_counted_up_to_255() {
    let mut rig = Rig::with(Overflowing(Linear::new(2)), Bus::Classic);
    let states: [(u8, [f32; 2]); 4] = [
        (0, [1.0, 0.0]),
        (1, [90.0, 0.0]),
        (2, [7.0, 1.0]),
        (3, [0.0, -60.0]),
    ];
    for (seq, x) in states {
        let f = rig.state_frames(seq, &x);
        rig.push(f);
        rig.step(1);
    }
    let answers = rig.answers();
    let seqs: Vec<u8> = answers.iter().map(|a| a.0).collect();
    assert_eq!(seqs, [0, 1, 2, 3], "every state answered");
    let finite = expected_velocity(&[1.0, 0.0])
        .iter()
        .map(|c| c * 1e37)
        .collect::<Vec<_>>();
    assert_eq!(bits(&answers[0].1), bits(&finite));
    for a in &answers[1..] {
        assert_eq!(bits(&a.1), [0, 0], "state {}: {:?}", a.0, a.1);
    }
    // Finite states on, one a period, past the next STATUS burst: the
    // controller keeps running.
    for k in 4..110usize {
        let f = rig.state_frames(k as u8, &[1.0, 0.0]);
        rig.push(f);
        rig.step(1);
        let a = rig.answers();
        assert_eq!((a.len(), bits(&a[0].1)), (1, bits(&finite)));
    }
    assert_eq!(rig.report.counters.non_finite_output, 3);
    assert_eq!(rig.report.state, ControllerState::Running);
    for k in 110..410usize {
        let f = rig.state_frames(k as u8, &[90.0, 0.0]);
        rig.push(f);
        rig.step(1);
        let a = rig.answers();
        assert_eq!((a.len(), bits(&a[0].1)), (1, vec![0, 0]));
    }
    rig.step(100);
    rig.answers();
    let c = rig.report.counters;
    assert_eq!(c.non_finite_output, 255, "saturates");
    assert_eq!((c.tx_dropped, c.sequence_gaps), (0, 0));
}

/// A blob the core validates (finite weights, every field in range) whose
/// arithmetic overflows: the example model with its weights times 1e30.
/// The controller answers its states with zeros and counts them.
#[test]
fn a_valid_blob_whose_velocity_overflows_is_answered_with_zeros() {
    use ncds_embedded::blob::{encode, AlignedBytes, Blob};
    let example = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../ncds-embedded/tests/data/example.ncds"
    ))
    .unwrap();
    let a = AlignedBytes::new(&example);
    let blob = Blob::parse(a.as_bytes()).unwrap();
    let weights: Vec<f32> = blob.weights.iter().map(|w| w * 1e30).collect();
    let image = encode(blob.header.clone(), &weights).unwrap();
    let image: &'static AlignedBytes = Box::leak(Box::new(AlignedBytes::new(&image)));
    let mut policy =
        ModelPolicy::on_heap(ncds_embedded::Model::from_blob(image.as_bytes()).unwrap()).unwrap();
    let (lo, hi) = policy.bounds();
    let x: Vec<f32> = lo.iter().zip(hi).map(|(l, h)| l + 0.3 * (h - l)).collect();
    assert_eq!(policy.check(&x), Check::Accepted);
    let mut v = vec![0.0; 2];
    policy.velocity(&x, &mut v);
    assert!(
        v.iter().any(|c| !c.is_finite()),
        "the model overflows: {v:?}"
    );
    let mut rig = Rig::with(policy, Bus::Classic);
    let f = rig.state_frames(9, &x);
    rig.push(f);
    rig.step(1);
    let answers = rig.answers();
    assert_eq!(answers.len(), 1);
    assert_eq!((answers[0].0, bits(&answers[0].1)), (9, vec![0, 0]));
    rig.step(100);
    rig.answers();
    assert_eq!(rig.report.counters.non_finite_output, 1);
}

#[test]
fn silence_holds_with_zero_velocity_then_fresh_states_resume() {
    let mut rig = Rig::new(2, Bus::Classic);
    // Before the first state there is nothing to hold: no timeout.
    rig.step(100);
    assert!(rig.answers().is_empty());
    assert_eq!(rig.report.state, ControllerState::Running);
    let f = rig.state_frames(9, &[1.0, 2.0]);
    rig.push(f);
    rig.step(5);
    assert_eq!(rig.answers().len(), 1);
    rig.step(30); // > 20 ms timeout
    let zero = rig.answers();
    assert_eq!(zero.len(), 1, "one zero-velocity vector at the timeout");
    assert_eq!(zero[0].0, 9);
    assert_eq!(bits(&zero[0].1), bits(&[0.0, 0.0]));
    assert_eq!(rig.report.state, ControllerState::Holding);
    assert_eq!(rig.report.detail, FaultCode::HOLD_STALE);
    assert_eq!(rig.report.counters.stale_input, 1);
    rig.step(100);
    assert!(rig.answers().is_empty(), "holding sends nothing more");
    assert_eq!(rig.report.counters.stale_input, 1);
    let f = rig.state_frames(10, &[1.0, 2.0]);
    rig.push(f);
    rig.step(1);
    let back = rig.answers();
    assert_eq!(bits(&back[0].1), bits(&expected_velocity(&[1.0, 2.0])));
    assert_eq!(rig.report.state, ControllerState::Running);
}

/// All orders of `n` parts.
fn permutations(n: usize) -> Vec<Vec<usize>> {
    if n == 1 {
        return vec![vec![0]];
    }
    let mut out = Vec::new();
    for p in permutations(n - 1) {
        for at in 0..n {
            let mut q = p.clone();
            q.insert(at, n - 1);
            out.push(q);
        }
    }
    out
}

/// The loop period, counted from the answer to a state, in which the
/// input timeout fires (the controller sends its zero hold).
fn timeout_period(dim: usize, bus: Bus) -> usize {
    let mut rig = Rig::new(dim, bus);
    let f = rig.state_frames(1, &vec![1.0; dim]);
    rig.push(f);
    rig.step(1);
    rig.answers();
    for k in 1..1000 {
        rig.step(1);
        if !rig.answers().is_empty() {
            return k;
        }
    }
    panic!("no timeout");
}

#[test]
fn a_state_whose_first_part_arrives_as_the_timeout_fires_is_answered_in_every_part_order() {
    for (dim, bus) in [(3, Bus::Classic), (8, Bus::Classic), (44, Bus::Fd)] {
        let fire = timeout_period(dim, bus);
        let x: Vec<f32> = (0..dim).map(|k| 3.0 - k as f32 * 0.25).collect();
        let want = bits(&expected_velocity(&x));
        let parts = Layout::new(dim, bus).unwrap().parts();
        // Orders of up to 4 parts in full; of 8, the identity, the reverse
        // and a stride.
        let orders = if parts <= 4 {
            permutations(parts)
        } else {
            let id: Vec<usize> = (0..parts).collect();
            let rev: Vec<usize> = id.iter().rev().copied().collect();
            let stride: Vec<usize> = (0..parts).map(|i| (i * 3) % parts).collect();
            vec![id, rev, stride]
        };
        // The first part one period before, in and one after the period
        // where the timeout fires; the rest one period apart, or after a
        // pause of 3 timeouts inside the state.
        for order in &orders {
            for first_at in [fire - 1, fire, fire + 1] {
                for pause in [1, 60] {
                    let what = format!(
                        "D {dim} {bus:?} order {order:?} first at {first_at} pause {pause}"
                    );
                    let mut rig = Rig::new(dim, bus);
                    let f = rig.state_frames(1, &vec![1.0; dim]);
                    rig.push(f);
                    rig.step(1);
                    rig.answers();
                    rig.step(first_at - 1);
                    let frames = rig.state_frames(2, &x);
                    rig.push([frames[order[0]]]);
                    rig.step(1);
                    for (i, &p) in order[1..].iter().enumerate() {
                        rig.step(if i == 0 { pause } else { 1 });
                        rig.push([frames[p]]);
                    }
                    rig.step(1);
                    let got = rig.answers();
                    let answered: Vec<_> = got.iter().filter(|(s, _)| *s == 2).collect();
                    assert_eq!(answered.len(), 1, "{what}: {got:?}");
                    assert_eq!(bits(&answered[0].1), want, "{what}");
                    let c = rig.report.counters;
                    assert_eq!(c.incomplete_vectors, 0, "{what}");
                    assert_eq!(c.sequence_gaps, 0, "{what}");
                    // The timeout fired iff the zero hold went out; it must
                    // have when the first part came in or after its period,
                    // or the state paused inside longer than the timeout.
                    let holds = got.iter().filter(|(s, _)| *s == 1).count() as u16;
                    assert_eq!(c.stale_input, holds, "{what}");
                    if first_at >= fire || pause > 20 {
                        assert_eq!(holds, 1, "{what}");
                    }
                    assert_eq!(rig.report.state, ControllerState::Running, "{what}");
                }
            }
        }
    }
}

#[test]
fn a_state_left_incomplete_past_the_expiry_is_dropped_and_counted_once() {
    use firmware_sim::controller::PARTIAL_EXPIRY_TIMEOUTS;
    let mut rig = Rig::new(3, Bus::Classic);
    let x = [1.0f32, 2.0, 3.0];
    let frames = rig.state_frames(5, &x);
    rig.push([frames[0]]);
    // The rig's timeout is 20 ms; the expiry 20 timeouts later.
    let expiry_ms = (20 * PARTIAL_EXPIRY_TIMEOUTS) as usize;
    rig.step(expiry_ms - 2);
    rig.answers();
    assert_eq!(
        rig.report.counters.incomplete_vectors, 0,
        "kept until the expiry"
    );
    rig.step(4);
    rig.answers();
    assert_eq!(rig.report.counters.incomplete_vectors, 1);
    // The late parts of the same seq do not join the dropped first part.
    rig.push([frames[1], frames[2]]);
    rig.step(1);
    assert!(rig.answers().is_empty());
    // The next complete state is answered; the late parts, pending when it
    // starts, are one more incomplete vector.
    let f = rig.state_frames(6, &x);
    rig.push(f);
    rig.step(1);
    let got = rig.answers();
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].0, 6);
    assert_eq!(rig.report.counters.incomplete_vectors, 2);
}

#[test]
fn hold_resume_reload_and_stop_commands() {
    let mut rig = Rig::new(2, Bus::Classic);
    let cmd = |c: Command| std_frame(Message::Command.id(BASE), &c.encode());
    rig.push([cmd(Command::Hold)]);
    let f = rig.state_frames(1, &[5.0, 5.0]);
    rig.push(f);
    rig.step(1);
    let a = rig.answers();
    assert_eq!(
        bits(&a[0].1),
        bits(&[0.0, 0.0]),
        "commanded hold answers zero"
    );
    assert_eq!(
        (rig.report.state, rig.report.detail),
        (ControllerState::Holding, FaultCode::HOLD_COMMANDED)
    );
    rig.step(50); // a commanded hold does not time out
    assert_eq!(rig.report.counters.stale_input, 0);
    rig.push([cmd(Command::Resume)]);
    let f = rig.state_frames(2, &[5.0, 5.0]);
    rig.push(f);
    rig.step(1);
    let a = rig.answers();
    assert_eq!(bits(&a[0].1), bits(&expected_velocity(&[5.0, 5.0])));
    assert_eq!(rig.report.state, ControllerState::Running);
    rig.push([cmd(Command::Reload)]);
    assert_eq!(rig.step(10), Exit::Reload);
    rig.push([cmd(Command::Stop)]);
    assert_eq!(rig.step(10), Exit::Stop);
    rig.answers();
    assert_eq!(rig.report.counters, Counters::default());
}

/// A controller whose model has `new_dim` components, driven by a host still
/// on the `old_dim` layout (a model of another dimension flashed and
/// reloaded under it): four states `x = (1, 2, …)`, then 300 periods of
/// silence, so a status burst reports the counters (and, if a state was
/// answered, the input timeout sends its zero answer). Returns the rig,
/// whose `layout` is the host's, and the VELOCITY frames the controller
/// sent.
fn old_layout_under_new_model(old_dim: usize, new_dim: usize, bus: Bus) -> (Rig, Vec<LoopFrame>) {
    let mut rig = Rig::new(new_dim, bus);
    rig.layout = Layout::new(old_dim, bus).unwrap();
    let x: Vec<f32> = (1..=old_dim).map(|i| i as f32).collect();
    for seq in 0..4u8 {
        let f = rig.state_frames(seq, &x);
        rig.push(f);
        rig.step(1);
    }
    rig.step(300);
    let sent = rig.velocity_frames();
    (rig, sent)
}

/// The cases of docs/can-protocol.md, *Changing the model*: what an
/// old-layout host's frames become under a model of another dimension.
#[test]
fn old_layout_frames_under_a_model_of_another_dimension_are_as_the_protocol_doc_says() {
    // CAN FD, frame lengths differ (2-D: 12 B, 5-D: 24 B): every old frame is bad.
    let (rig, sent) = old_layout_under_new_model(2, 5, Bus::Fd);
    assert!(sent.is_empty());
    assert_eq!(rig.report.counters.bad_frames, 4);
    assert_eq!(rig.report.counters.incomplete_vectors, 0);

    // Classic CAN, a larger new model: old states are incomplete vectors
    // (the fourth is still pending when the burst is sent).
    let (rig, sent) = old_layout_under_new_model(2, 5, Bus::Classic);
    assert!(sent.is_empty());
    assert_eq!(rig.report.counters.incomplete_vectors, 3);
    assert_eq!(rig.report.counters.bad_frames, 0);

    // Classic CAN, a smaller new model: the first parts of an old state are
    // a whole new state and are answered, in fewer parts than the old
    // assembler waits for; the old state's remaining parts are bad frames.
    // (Four answers, then the timeout's zero answer.)
    let (rig, sent) = old_layout_under_new_model(5, 2, Bus::Classic);
    let new_layout = Layout::new(2, Bus::Classic).unwrap();
    assert_eq!(sent.len(), 5 * new_layout.parts());
    assert!(new_layout.parts() < rig.layout.parts());
    let answers = assemble(&new_layout, &sent);
    assert_eq!(bits(&answers[0].1), bits(&expected_velocity(&[1.0, 2.0])));
    let extra = (rig.layout.parts() - new_layout.parts()) as u16;
    assert_eq!(rig.report.counters.bad_frames, 4 * extra);
    assert_eq!(rig.report.counters.incomplete_vectors, 0);

    // CAN FD between dimensions of one frame length (6 and 7 in 32 B): the
    // old host reads every answer as a whole vector of its own dimension,
    // and no counter moves.
    for (old_dim, new_dim) in [(7, 6), (6, 7)] {
        let (rig, sent) = old_layout_under_new_model(old_dim, new_dim, Bus::Fd);
        assert_eq!(sent.len(), 5, "{old_dim}-D host, {new_dim}-D model");
        let mut answers = assemble(&rig.layout, &sent);
        assert_eq!(
            answers.pop(),
            Some((3, vec![0.0; old_dim])),
            "the timeout's zero answer"
        );
        assert_eq!(answers.len(), 4);
        // The model sees the old state cut or zero-padded to its dimension;
        // the host sees the answer zero-padded or cut to its own.
        let mut x = vec![0.0f32; new_dim];
        for (i, c) in x.iter_mut().enumerate().take(old_dim) {
            *c = (i + 1) as f32;
        }
        let mut want = expected_velocity(&x);
        want.resize(old_dim, 0.0);
        for (seq, (got_seq, v)) in answers.iter().enumerate() {
            assert_eq!(*got_seq as usize, seq);
            assert_eq!(bits(v), bits(&want), "{old_dim}-D host, {new_dim}-D model");
        }
        let c = rig.report.counters;
        assert_eq!(
            (
                c.bad_frames,
                c.incomplete_vectors,
                c.non_finite_input,
                c.out_of_bounds_input
            ),
            (0, 0, 0, 0),
            "{old_dim}-D host, {new_dim}-D model: {c:?}"
        );
    }
}

#[test]
fn a_refused_image_reports_fault_and_answers_nothing() {
    let cfg = Config::new(BASE, Bus::Classic);
    let mut ctl: Controller<Linear> = Controller::new(cfg, Err(10), None);
    let mut bus = Loopback::default();
    let mut clock = ManualClock::default();
    let layout = Layout::new(2, Bus::Classic).unwrap();
    for p in 0..2 {
        let mut buf = [0u8; 64];
        let data = layout.encode(0, p, &[1.0, 1.0], &mut buf).unwrap();
        bus.to_controller
            .push_back(std_frame(Message::State.id(BASE), data))
            .unwrap();
    }
    bus.to_controller
        .push_back(std_frame(
            Message::Command.id(BASE),
            &Command::Stop.encode(),
        ))
        .unwrap();
    assert_eq!(run(&mut bus, &mut clock, &mut ctl, || false), Exit::Stop);
    let mut report = StatusReport::booting();
    while let Some(f) = bus.sent.pop_front() {
        let embedded_can::Id::Standard(id) = f.id() else {
            panic!()
        };
        assert_eq!(
            id.as_raw(),
            Message::Status.id(BASE),
            "fault sends only STATUS"
        );
        report.decode_page(f.data()).unwrap();
    }
    assert_eq!(
        (report.state, report.detail, report.model_id),
        (ControllerState::Fault, 10, 0)
    );
}

#[test]
fn overrunning_periods_are_deadline_misses() {
    let cfg = Config::new(BASE, Bus::Classic);
    let mut ctl = Controller::new(cfg, Ok(Linear::new(2)), None);
    let mut bus = Loopback::default();
    let layout = Layout::new(2, Bus::Classic).unwrap();
    for seq in 0..3u8 {
        for p in 0..2 {
            let mut buf = [0u8; 64];
            let data = layout.encode(seq, p, &[1.0, 1.0], &mut buf).unwrap();
            bus.to_controller
                .push_back(std_frame(Message::State.id(BASE), data))
                .unwrap();
        }
    }
    let mut n = 0;
    // Every reading costs 0.4 ms: a state's compute takes more than a 1 ms
    // period once reads pile up.
    let mut clock = ManualClock {
        now: 0,
        per_read_ns: 400_000,
    };
    run(&mut bus, &mut clock, &mut ctl, || {
        n += 1;
        n > 3
    });
    let misses = ctl.report().counters.deadline_misses;
    assert!(misses >= 1, "misses {misses}");
    // The three states arrived in one period: all within its answer budget.
    assert!(ctl.stats().count == 3 && ctl.stats().max_ns >= 400_000);
    assert_eq!(ctl.report().counters.overload_dropped, 0);
}

#[test]
fn a_burst_faster_than_the_loop_answers_the_newest_states_in_order_and_counts_the_rest() {
    use firmware_sim::controller::ANSWERS_PER_PERIOD;
    for (dim, bus) in [
        (3, Bus::Classic),
        (2, Bus::Fd),
        (16, Bus::Classic),
        (64, Bus::Fd),
    ] {
        let mut rig = Rig::new(dim, bus);
        let x = |seq: u8| -> Vec<f32> {
            (0..dim)
                .map(|k| seq as f32 * 0.1 + k as f32 * 0.01)
                .collect()
        };
        // Bursts of 1..=12 states per loop period, 40 periods: each period
        // answers the newest ANSWERS_PER_PERIOD of its burst, in order.
        let (mut seq, mut dropped, mut want, mut got) = (0u8, 0u16, Vec::new(), Vec::new());
        for period in 0..40usize {
            let burst = 1 + period % 12;
            let first = seq;
            for _ in 0..burst {
                let f = rig.state_frames(seq, &x(seq));
                rig.push(f);
                seq = seq.wrapping_add(1);
            }
            let kept = burst.min(ANSWERS_PER_PERIOD);
            dropped += (burst - kept) as u16;
            want.extend((burst - kept..burst).map(|k| first.wrapping_add(k as u8)));
            rig.step(1);
            got.extend(rig.answers());
        }
        let seqs: Vec<u8> = got.iter().map(|(s, _)| *s).collect();
        assert_eq!(
            seqs, want,
            "D {dim} {bus:?}: the newest states of each period, in order"
        );
        for (s, v) in &got {
            assert_eq!(bits(v), bits(&expected_velocity(&x(*s))));
        }
        let c = rig.report.counters;
        assert_eq!(c.overload_dropped, dropped, "D {dim} {bus:?}");
        assert_eq!(
            (c.incomplete_vectors, c.sequence_gaps, c.bad_frames),
            (0, 0, 0)
        );
        assert_eq!(rig.ctl.stats().count as usize, want.len());
        assert_eq!(rig.report.state, ControllerState::Running);
    }
}

#[test]
fn the_loop_receives_at_most_its_frame_budget_per_period() {
    use firmware_sim::runner::FRAMES_PER_PERIOD;
    let mut rig = Rig::new(2, Bus::Fd);
    // More one-frame states than one period's budget: the first period
    // answers the newest states within the budget, the next the rest's.
    let n = FRAMES_PER_PERIOD + 10;
    for k in 0..n {
        let seq = (k % 256) as u8;
        let f = rig.state_frames(seq, &[k as f32 * 0.01, 1.0]);
        rig.push(f);
    }
    use firmware_sim::controller::ANSWERS_PER_PERIOD;
    rig.step(1);
    let first: Vec<u8> = rig.answers().iter().map(|(s, _)| *s).collect();
    let last_of = |end: usize| -> Vec<u8> {
        (end - ANSWERS_PER_PERIOD..end)
            .map(|k| (k % 256) as u8)
            .collect()
    };
    assert_eq!(first, last_of(FRAMES_PER_PERIOD));
    rig.step(1);
    let second: Vec<u8> = rig.answers().iter().map(|(s, _)| *s).collect();
    assert_eq!(second, last_of(n));
    assert_eq!(
        rig.report.counters.overload_dropped,
        (n - 2 * ANSWERS_PER_PERIOD) as u16
    );
}

#[test]
fn a_bus_that_refuses_every_send_is_survived_counted_and_left_when_it_returns() {
    use firmware_sim::loopback::TxMode;
    let mut rig = Rig::new(2, Bus::Classic);
    let x = [1.0f32, 2.0];
    rig.answered_in_one_period(0, &x);
    // The interface goes down (SocketCAN: every send fails with ENETDOWN)
    // for 250 periods, while a state arrives and the input times out: its
    // answer, the hold answer and every STATUS burst are refused.
    rig.bus.tx = TxMode::Fail;
    let f = rig.state_frames(1, &x);
    rig.push(f);
    rig.step(250);
    assert!(rig.bus.sent.is_empty());
    let refused = rig.bus.tx_refused;
    // An answer, a hold answer, the burst of the change to holding and
    // two heartbeats of 6 pages at the least.
    assert!(refused >= 2 + 3 * 6, "{refused} sends refused");
    let c = rig.ctl.report().counters;
    assert_eq!(
        c.tx_dropped as usize, refused,
        "one count per refused frame"
    );
    assert_eq!(rig.ctl.report().state, ControllerState::Holding);
    // Back up: the next state is answered, and STATUS tells the host what
    // it missed; nothing refused is sent late.
    rig.bus.tx = TxMode::Accept;
    rig.answered_in_one_period(2, &x);
    assert_eq!(rig.report.state, ControllerState::Running);
    assert_eq!(
        rig.report.counters,
        Counters {
            tx_dropped: refused as u16,
            stale_input: 1,
            sequence_gaps: 0,
            ..Counters::default()
        }
    );
}

#[test]
fn a_busy_driver_is_offered_a_frame_again_every_retry_interval_not_in_a_spin() {
    use firmware_sim::loopback::TxMode;
    use firmware_sim::runner::TX_RETRY_NS;
    let mut rig = Rig::new(2, Bus::Classic);
    // Each clock reading takes 10 ns: a loop that polls the driver between
    // readings would offer each frame 100 000 times a period.
    rig.clock.per_read_ns = 10;
    let x = [-3.0f32, 0.5];
    rig.answered_in_one_period(0, &x);
    rig.bus.tx = TxMode::Busy;
    let f = rig.state_frames(1, &x);
    rig.push(f);
    let (start, offers) = (rig.clock.now, rig.bus.tx_refused);
    rig.step(1);
    let (elapsed, offers) = (rig.clock.now - start, rig.bus.tx_refused - offers);
    let dropped = rig.ctl.report().counters.tx_dropped as u64;
    assert!(dropped >= 1, "the answer was dropped at the period's end");
    // Each dropped frame was offered about once per retry interval over the
    // time it waited, plus once at its deadline.
    let bound = dropped * (elapsed / TX_RETRY_NS + 2);
    assert!(
        (dropped as usize..=bound as usize).contains(&offers),
        "{offers} offers of {dropped} frames over {elapsed} ns"
    );
    rig.bus.tx = TxMode::Accept;
    rig.answered_in_one_period(2, &x);
}

#[test]
fn a_bus_that_takes_nothing_holds_each_period_until_its_end_and_no_longer() {
    use firmware_sim::loopback::TxMode;
    let mut rig = Rig::new(2, Bus::Classic);
    // Each clock reading takes 1 µs, so the loop that offers a frame to a
    // busy driver again and again sees its period end.
    rig.clock.per_read_ns = 1_000;
    let x = [-3.0f32, 0.5];
    rig.answered_in_one_period(0, &x);
    // No node acknowledges: the driver's mailboxes stay full.
    rig.bus.tx = TxMode::Busy;
    for seq in 1..=40u8 {
        let f = rig.state_frames(seq, &x);
        rig.push(f);
        let start = rig.clock.now;
        rig.step(1);
        // The period's answer is offered until the period ends (1 ms), the
        // overrun period is realigned to a full idle one (1 ms), and the
        // step's stop offers its last STATUS for 10 ms: then the loop goes
        // on, stalled by no frame and replaying no period.
        let elapsed = rig.clock.now - start;
        assert!(
            (11 * MS..12 * MS + MS / 10).contains(&elapsed),
            "period {seq} took {elapsed} ns"
        );
    }
    assert!(rig.bus.sent.is_empty());
    let c = rig.ctl.report().counters;
    assert!(c.tx_dropped >= 40, "every period's answer dropped: {c:?}");
    assert!(
        c.deadline_misses >= 40,
        "each wait overran its period: {c:?}"
    );
    assert_eq!(c.stale_input, 0, "the states kept arriving");
    // The bus comes back: the next state is answered bit-exactly.
    rig.bus.tx = TxMode::Accept;
    rig.answered_in_one_period(41, &x);
}

#[test]
fn receive_errors_are_counted_and_do_not_stop_the_loop() {
    use firmware_sim::runner::FRAMES_PER_PERIOD;
    let mut rig = Rig::new(2, Bus::Classic);
    let x = [4.0f32, -4.0];
    // More errors than one period's receive budget, then a state: the
    // errors take the first period's budget, the state is answered in the
    // second.
    let errors = FRAMES_PER_PERIOD + 44;
    rig.bus.rx_errors = errors;
    let f = rig.state_frames(7, &x);
    rig.push(f);
    rig.step(1);
    assert!(rig.answers().is_empty());
    rig.step(1);
    let answers = rig.answers();
    assert_eq!(answers.len(), 1);
    assert_eq!(bits(&answers[0].1), bits(&expected_velocity(&x)));
    rig.step(110); // a heartbeat
    rig.answers();
    assert_eq!(
        rig.report.counters,
        Counters {
            rx_errors: errors as u16,
            stale_input: 1,
            ..Counters::default()
        }
    );
}
