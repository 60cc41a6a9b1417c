//! One function per decoder of untrusted bytes, each taking any input
//! without panicking: the bodies of the libFuzzer targets in `fuzz/` and of
//! the smoke test `tests/smoke.rs`, which replays the committed corpora in
//! `corpus/<target>/` and mutations of them on the stable toolchain.
//!
//! | target | what it decodes |
//! |---|---|
//! | [`blob`] | a flash image: `Blob::parse`, `Model::from_blob`, then one `f(x)` |
//! | [`can_frames`] | a frame sequence into the controller: ids, commands, STATE reassembly, timeouts |
//! | [`can_frames_pose`] | the same into a pose model's controller: 7-component poses, bad quaternions answered with zeros |
//! | [`can_bus`] | a frame sequence into the fixed-rate loop over a driver that refuses sends (busy or failing) and reports receive errors |
//! | [`can_codec`] | one frame through every frame decoder (`classify`, `Command`, `Layout`, STATUS pages) |
//! | [`trace`] | a candump log, replayed lock-step on the example model |
//! | [`csv_points`] | an `x1..xD` / `start,t,x1..xD` CSV |
//! | [`csv_demos`] | a `demo,t,x1..xD` demonstrations CSV |
//! | [`csv_obstacles`] | an obstacles CSV (`x1..xD,r1..rD,margin`, velocities, a yaw or a quaternion), then the modulation inside and outside its obstacles |
//! | [`blob_fields`] | a blob header and weights, the CRCs and payload length made right: validation, then every evaluation of the model |

use embedded_can::{Frame, StandardId};
use firmware_sim::clock::ManualClock;
use firmware_sim::controller::{Config, Controller, RxFrame};
use firmware_sim::loopback::{LoopFrame, Loopback, TxMode};
use firmware_sim::replay::Replay;
use firmware_sim::trace::TraceFrame;
use firmware_sim::{run, Exit, ModelPolicy};
use ncds_embedded::blob::AlignedBytes;
use ncds_embedded::can::obstacle::{decode_remove, set_fields, ObstacleAssembler, ObstacleLayouts};
use ncds_embedded::can::{classify, Bus, Command, Layout, Message, StatusReport};
use ncds_embedded::Model;

/// The committed example model (D = 2) the CAN targets run.
pub const EXAMPLE_BLOB: &[u8] = include_bytes!("../../ncds-embedded/tests/data/example.ncds");

/// The committed pose model (R³ × SO(3)) the pose controller target runs.
pub const POSE_BLOB: &[u8] = include_bytes!("../corpus/blob/pose.ncds");

/// A fuzz target: takes any bytes, never panics.
pub type Target = fn(&[u8]);

/// The targets by name, for the smoke test and the corpus tools.
pub const TARGETS: &[(&str, Target)] = &[
    ("blob", blob),
    ("can_frames", can_frames),
    ("can_frames_pose", can_frames_pose),
    ("can_bus", can_bus),
    ("can_codec", can_codec),
    ("trace", trace),
    ("csv_points", csv_points),
    ("csv_demos", csv_demos),
    ("csv_obstacles", csv_obstacles),
    ("blob_fields", blob_fields),
];

/// A flash image from aligned memory; if it is valid, one velocity at a
/// state inside its bounds, and for a pose model the twists at the target
/// orientation, at 180° from it and at a quaternion taken from the input.
pub fn blob(data: &[u8]) {
    let a = AlignedBytes::new(data);
    let _ = ncds_embedded::blob::Blob::parse_header(a.as_bytes());
    let Ok(m) = Model::from_blob(a.as_bytes()) else {
        return;
    };
    let (lo, hi) = m.bounds();
    let x: Vec<f32> = lo.iter().zip(hi).map(|(l, h)| 0.5 * (l + h)).collect();
    let mut v = vec![0.0f32; m.dim()];
    let mut scratch = vec![0.0f32; m.scratch_len::<f32>()];
    m.velocity(&x, &mut v, &mut scratch)
        .expect("sizes from the model");
    if let Some(p) = m.header().pose {
        let from_input: [f32; 4] = core::array::from_fn(|n| {
            let b = data.get(n * 4..n * 4 + 4).unwrap_or(&[0; 4]);
            f32::from_le_bytes([b[0], b[1], b[2], b[3]])
        });
        for q in [p.target, half_turn(p.target), from_input] {
            let _ = m.pose_twist(&[x[0], x[1], x[2]], &q, &mut scratch);
        }
    }
}

/// `q ⊗ (0, 1, 0, 0)`: half a turn about `q`'s x axis, an orientation as
/// far from `q` as any.
fn half_turn(q: [f32; 4]) -> [f32; 4] {
    let [w, i, j, k] = q;
    [-i, w, k, -j]
}

/// The example model on a fresh heap scratch; its aligned bytes are made
/// once per process (a leak per input would be one to LeakSanitizer).
fn example_policy() -> ModelPolicy<'static, Vec<f32>> {
    static BYTES: Aligned = Aligned::new();
    policy_of(EXAMPLE_BLOB, &BYTES)
}

/// Aligned bytes of a committed blob, made once per process.
type Aligned = std::sync::OnceLock<AlignedBytes>;

static POSE_BYTES: Aligned = Aligned::new();

/// The committed `blob` on a fresh heap scratch, its aligned copy kept in
/// `cell`.
fn policy_of(blob: &[u8], cell: &'static Aligned) -> ModelPolicy<'static, Vec<f32>> {
    let a = cell.get_or_init(|| AlignedBytes::new(blob));
    let m = Model::from_blob(a.as_bytes()).expect("a committed blob is valid");
    ModelPolicy::on_heap(m).expect("heap scratch fits")
}

/// Frames for the controller, each `[kind, id_lo, id_hi, len, data…]`:
/// `kind` bit 0 extended id, bit 1 remote, bit 2 CAN FD bus (first frame
/// only), bit 3 end of a loop period after it (answer the waiting states),
/// bits 4–7 milliseconds to advance the clock and tick before it.
pub fn can_frames(data: &[u8]) {
    drive_controller(example_policy(), data);
}

/// [`can_frames`] on a pose model's controller: 7-component pose states
/// (the quaternion checked, a bad one answered with a zero twist) in,
/// 6-component twists out.
pub fn can_frames_pose(data: &[u8]) {
    drive_controller(policy_of(POSE_BLOB, &POSE_BYTES), data);
}

/// Runs the frames of `data` ([`can_frames`]'s format) into a controller
/// of `policy`.
fn drive_controller(policy: ModelPolicy<'static, Vec<f32>>, data: &[u8]) {
    let bus = if data.first().is_some_and(|k| k & 4 != 0) {
        Bus::Fd
    } else {
        Bus::Classic
    };
    let cfg = Config {
        timeout_ns: 5_000_000,
        ..Config::new(0x100, bus)
    };
    let mut ctl = Controller::new(cfg, Ok(policy), None);
    let mut clock = ManualClock::default();
    let mut rest = data;
    while rest.len() >= 4 {
        let (kind, id, len) = (rest[0], u16::from_le_bytes([rest[1], rest[2]]), rest[3]);
        let len = (len as usize).min(64).min(rest.len() - 4);
        let frame = &rest[4..4 + len];
        rest = &rest[4 + len..];
        clock.now += u64::from(kind >> 4) * 1_000_000;
        ctl.tick(clock.now);
        // Ids near the block, so most frames are the controller's.
        let id = 0x100
            + u32::from(id % 16)
            + if kind & 1 != 0 {
                u32::from(id) << 13
            } else {
                0
            };
        let _ = ctl.on_frame(
            &mut clock,
            RxFrame {
                id,
                extended: kind & 1 != 0,
                remote: kind & 2 != 0,
                data: frame,
            },
        );
        if kind & 8 != 0 {
            while ctl.answer_next(&mut clock) {
                while ctl.pop_out().is_some() {}
            }
        }
        while ctl.pop_out().is_some() {}
    }
    while ctl.answer_next(&mut clock) {
        while ctl.pop_out().is_some() {}
    }
}

/// Records for the fixed-rate loop (`firmware_sim::run`) on the loopback
/// bus, each `[mode, id, len, data…]`: a frame of up to 8 bytes to id
/// `0x100 + id % 8` (the controller's block), then `1 + (mode >> 4 & 3) +
/// 25 · (mode >> 6)` loop periods (up to 79: long enough for the input to
/// time out) with the driver as `mode` bits 0–1 say (accepting, busy,
/// failing every send) and `mode` bits 2–3 receive errors reported first.
/// Each clock reading takes 50 µs, so a busy driver's wait ends with its
/// period. A reload command boots a new controller with the old counters,
/// a stop ends the input.
pub fn can_bus(data: &[u8]) {
    drive_loop(data);
}

/// [`can_bus`]'s run: the controller's last report and the VELOCITY
/// frames the driver took.
pub fn drive_loop(data: &[u8]) -> (StatusReport, usize) {
    let cfg = Config {
        timeout_ns: 5_000_000,
        ..Config::new(0x100, Bus::Classic)
    };
    let mut ctl = Controller::new(cfg, Ok(example_policy()), None);
    let mut clock = ManualClock {
        now: 0,
        per_read_ns: 50_000,
    };
    let mut bus = Loopback::default();
    let mut velocities = 0;
    let mut rest = data;
    while rest.len() >= 3 {
        let (mode, id, len) = (rest[0], rest[1], rest[2]);
        let len = (len as usize).min(8).min(rest.len() - 3);
        let payload = &rest[3..3 + len];
        rest = &rest[3 + len..];
        bus.tx = match mode & 3 {
            1 => TxMode::Busy,
            2 => TxMode::Fail,
            _ => TxMode::Accept,
        };
        bus.rx_errors += usize::from(mode >> 2 & 3);
        let frame =
            StandardId::new(0x100 + u16::from(id % 8)).and_then(|i| LoopFrame::new(i, payload));
        if let Some(f) = frame {
            let _ = bus.to_controller.push_back(f);
        }
        let periods = 1 + usize::from(mode >> 4 & 3) + 25 * usize::from(mode >> 6);
        let mut n = 0;
        let exit = run(&mut bus, &mut clock, &mut ctl, || {
            n += 1;
            n > periods
        });
        let velocity = Message::Velocity.id(0x100);
        velocities += bus.sent.iter().filter(|f| is_id(f, velocity)).count();
        bus.sent.clear();
        match exit {
            Exit::Shutdown => {}
            Exit::Reload => {
                let previous = *ctl.report();
                ctl = Controller::new(cfg, Ok(example_policy()), Some(&previous));
            }
            Exit::Stop => break,
        }
    }
    (*ctl.report(), velocities)
}

fn is_id(f: &LoopFrame, id: u16) -> bool {
    f.id() == embedded_can::Id::Standard(StandardId::new(id).expect("a block id"))
}

/// One frame through each decoder of the protocol, for both buses and
/// every dimension the first byte names.
pub fn can_codec(data: &[u8]) {
    let Some((&head, frame)) = data.split_first() else {
        return;
    };
    let _ = classify(0x100, u16::from(head) << 3);
    let _ = Command::decode(frame);
    let _ = StatusReport::booting().decode_page(frame);
    let dim = usize::from(head % 64) + 1;
    for bus in [Bus::Classic, Bus::Fd] {
        let Some(layout) = Layout::new(dim, bus) else {
            continue;
        };
        for message in [Message::State, Message::Velocity] {
            if let Ok((_, part)) = layout.decode_header(message, frame) {
                let mut values = [0.0f32; 64];
                layout.decode_components(part as usize, frame, &mut values);
            }
        }
        if let Some(l) = ObstacleLayouts::new(dim, bus) {
            let mut a = ObstacleAssembler::new();
            for message in [Message::ObstacleSet, Message::ObstacleMove] {
                if let Ok(o) = a.push(&l, message, frame) {
                    if o.complete.is_some() {
                        let _ = set_fields(a.values(&l.set), dim);
                    }
                }
            }
        }
    }
    let _ = decode_remove(frame);
}

/// A candump log: every line parsed; the valid frames replayed on the
/// example model, its output written as a log.
pub fn trace(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let frames: Vec<TraceFrame> = text
        .lines()
        .filter_map(|l| TraceFrame::parse(l).ok().flatten())
        .collect();
    let ctl = Controller::new(Config::new(0x100, Bus::Fd), Ok(example_policy()), None);
    let mut replay = Replay::new(ctl);
    let mut out = String::new();
    for f in &frames {
        let _ = replay.feed(f, &mut out, "can0");
    }
    let _ = replay.finish(&mut out, "can0");
    // What the replay writes reads back.
    for line in out.lines() {
        TraceFrame::parse(line).expect("the replay's own output parses");
    }
}

/// A points CSV without and with an id column.
pub fn csv_points(data: &[u8]) {
    let _ = ncds_train::data::parse_points_csv(data, "fuzz.csv", None);
    let _ = ncds_train::data::parse_points_csv(data, "fuzz.csv", Some("start"));
}

/// A demonstrations CSV, given the warnings a read set gets and the noise
/// warning, smoothed and preprocessed as training does if it is valid.
pub fn csv_demos(data: &[u8]) {
    if let Ok(ds) = ncds_train::data::parse_demos_csv(data, "fuzz.csv") {
        let _ = ncds_train::data::load_warnings(&ds);
        let _ = ncds_train::data::noise_warning(&ds, 1, false);
        let smoothed = ncds_train::smooth::smooth(&ds, 0.05);
        let _ = ncds_train::data::noise_warning(&smoothed, 4, true);
        let _ = ncds_train::data::preprocess(&ds, 2);
    }
}

/// An obstacles CSV read for a 2-D, a 3-D and an up to 21-D model (from the
/// first byte); if it is valid, the modulated velocity at each obstacle's
/// centre (inside it) and at the origin, before and after the obstacles
/// move by their velocities.
pub fn csv_obstacles(data: &[u8]) {
    use ncds_embedded::obstacle::MAX_OBSTACLE_DIM;
    let any_dim = 1 + data
        .first()
        .map_or(0, |&b| b as usize % (MAX_OBSTACLE_DIM + 1));
    for dim in [2, 3, any_dim] {
        let Ok(mut set) = ncds_train::obstacles::parse_obstacles(data, "fuzz.csv", dim) else {
            continue;
        };
        let points: Vec<Vec<f32>> = set
            .iter()
            .map(|(_, o)| o.center().to_vec())
            .chain([vec![0.0; dim]])
            .collect();
        let f = vec![1.0f32; dim];
        let mut out = vec![0.0f32; dim];
        for round in 0..2 {
            for x in &points {
                set.modulate(x, &f, &mut out)
                    .expect("points of the obstacles' own dimension");
            }
            if round == 0 {
                set.advance(0.01);
            }
        }
    }
}

/// Most weights [`blob_fields`] builds a model of: larger headers are
/// validated but not evaluated, so an input costs at most a few
/// milliseconds.
pub const BLOB_FIELDS_MAX_WEIGHTS: usize = 1 << 16;

/// The flash image [`blob_fields`] makes of `data`, whether its header is
/// valid and whether its weights are all finite; `None` if `data` does not
/// start with a header or its header implies more than
/// [`BLOB_FIELDS_MAX_WEIGHTS`] weights. `data` is a
/// postcard [`Header`](ncds_embedded::blob::Header), one byte `mode`, then
/// the bytes the weights are read from, over and over: `mode % 4` 0 as
/// little-endian `f32`s, 1 as `i8 / 16`, 2 as `i8 · 10⁶`, 3 as `i8 /
/// 2²⁰`. The weights are as many as a valid header implies (at most 16
/// for an invalid one); the payload length and both CRCs are computed, so
/// what the image gets refused for, if anything, is the header's fields or
/// the weights themselves. A committed blob's header, a 0 and its payload
/// give that blob again, byte for byte.
pub fn blob_from_fields(data: &[u8]) -> Option<(Vec<u8>, bool, bool)> {
    use ncds_embedded::blob::Header;
    let (header, rest) = postcard::take_from_bytes::<Header>(data).ok()?;
    let (mode, bytes) = rest.split_first().map_or((0, &[][..]), |(m, b)| (*m, b));
    let valid = header.validate().is_ok();
    let n = if valid {
        header.expected_payload_len() / 4
    } else {
        16
    };
    if n > BLOB_FIELDS_MAX_WEIGHTS {
        return None;
    }
    let byte = |i: usize| bytes.get(i % bytes.len().max(1)).copied().unwrap_or(0);
    let weights: Vec<f32> = (0..n)
        .map(|i| match mode % 4 {
            0 => f32::from_le_bytes(core::array::from_fn(|b| byte(4 * i + b))),
            1 => f32::from(byte(i) as i8) / 16.0,
            2 => f32::from(byte(i) as i8) * 1e6,
            _ => f32::from(byte(i) as i8) / (1 << 20) as f32,
        })
        .collect();
    let finite = weights.iter().all(|w| w.is_finite());
    let image = ncds_embedded::blob::encode(header, &weights).ok()?;
    Some((image, valid, finite))
}

/// A flash image of any header and weights ([`blob_from_fields`]): the
/// CRCs and the payload length are right by construction, so each input
/// reaches the header's validation and, if it passes, the model. Checks
/// that `Blob::parse` accepts exactly a valid header with finite weights,
/// that `Model::from_blob` and the firmware's `ModelPolicy` accept every
/// blob it accepts, then evaluates `f(x)` in `f32` and `f64` at the
/// bounds' corners, centre and a point from the input, the Jacobian (up
/// to 8-D), `ψ` and `ψ⁻¹`, and a pose model's twist; a controller of the
/// model answers those states with finite velocities only: `f(x)` bit
/// for bit, or zeros where it is not finite.
pub fn blob_fields(data: &[u8]) {
    use ncds_embedded::blob::Blob;
    use ncds_embedded::JacobianDual;
    let Some((image, valid, finite)) = blob_from_fields(data) else {
        return;
    };
    let a = AlignedBytes::new(&image);
    let parsed = Blob::parse(a.as_bytes());
    assert_eq!(
        parsed.is_ok(),
        valid && finite,
        "header valid {valid}, weights finite {finite}: {parsed:?}"
    );
    let model = Model::from_blob(a.as_bytes());
    assert_eq!(model.is_ok(), parsed.is_ok(), "{:?}", model.as_ref().err());
    let Ok(m) = model else {
        return;
    };
    let d = m.dim();
    let (lo, hi) = m.bounds();
    let at = |t: &dyn Fn(usize) -> f32| -> Vec<f32> {
        (0..d).map(|k| lo[k] + t(k) * (hi[k] - lo[k])).collect()
    };
    let tail = &data[data.len().saturating_sub(d)..];
    let points = [
        at(&|_| 0.5),
        lo.to_vec(),
        hi.to_vec(),
        at(&|k| f32::from(tail.get(k).copied().unwrap_or(0)) / 255.0),
    ];
    let mut v = vec![0.0f32; d];
    let mut scratch = vec![0.0f32; m.scratch_len::<f32>()];
    let mut v64 = vec![0.0f64; d];
    let mut scratch64 = vec![0.0f64; m.scratch_len::<f64>()];
    // What the controller must answer at each point (a pose model's
    // answers are twists, not checked here): f(x), or zeros where it is
    // not finite.
    let mut expected = Vec::new();
    for x in &points {
        m.velocity(x, &mut v, &mut scratch)
            .expect("sizes from the model");
        let finite = v.iter().all(|c| c.is_finite());
        expected.push(if finite { v.clone() } else { vec![0.0; d] });
        let x64: Vec<f64> = x.iter().map(|&c| f64::from(c)).collect();
        m.velocity(&x64, &mut v64, &mut scratch64)
            .expect("sizes from the model");
        let mut z = vec![0.0f32; d];
        let mut back = vec![0.0f32; d];
        m.to_latent(x, &mut z, &mut scratch).expect("sizes");
        m.from_latent(&z, &mut back, &mut scratch).expect("sizes");
    }
    if d <= 8 {
        let mut j = vec![0.0f32; d * d];
        let mut js = vec![JacobianDual::constant(0.0); m.jacobian_scratch_len()];
        m.jacobian(&points[0], &mut j, &mut js).expect("sizes");
    }
    if let Some(p) = m.header().pose {
        for q in [p.target, half_turn(p.target)] {
            let _ = m.pose_twist(
                &[points[0][0], points[0][1], points[0][2]],
                &q,
                &mut scratch,
            );
        }
    }
    let policy = ModelPolicy::on_heap(m).expect("a heap scratch fits any valid model");
    let pose = policy.model().header().pose.map(|p| p.target);
    let states: Vec<Vec<f32>> = points
        .iter()
        .map(|x| match pose {
            Some(q) => [&x[..3], &q[..]].concat(),
            None => x.clone(),
        })
        .collect();
    let expected = pose.is_none().then_some(&expected[..]);
    check_answers(policy, &states, expected);
}

/// Sends `states` to a controller of `policy` over CAN FD and checks that
/// every VELOCITY it answers with is finite, whatever the model computes,
/// and, given `expected`, that each answer is that state's bit for bit.
fn check_answers(
    policy: ModelPolicy<'_, Vec<f32>>,
    states: &[Vec<f32>],
    expected: Option<&[Vec<f32>]>,
) {
    use firmware_sim::Policy;
    let base = 0x100;
    let (dim, out_dim) = (policy.dim(), policy.out_dim());
    let (state_layout, velocity_layout) = (
        Layout::new(dim, Bus::Fd).expect("a valid model's dimension"),
        Layout::new(out_dim, Bus::Fd).expect("a valid model's dimension"),
    );
    let mut ctl = Controller::new(Config::new(base, Bus::Fd), Ok(policy), None);
    let mut clock = ManualClock::default();
    let mut v = vec![0.0f32; out_dim];
    for (seq, x) in states.iter().enumerate() {
        for part in 0..state_layout.parts() {
            let mut buf = [0u8; 64];
            let data = state_layout
                .encode(seq as u8, part, x, &mut buf)
                .expect("a state of the layout's dimension");
            let _ = ctl.on_frame(
                &mut clock,
                RxFrame {
                    id: Message::State.id(base).into(),
                    extended: false,
                    remote: false,
                    data,
                },
            );
        }
        while ctl.answer_next(&mut clock) {}
        let mut parts = 0;
        while let Some(f) = ctl.pop_out() {
            if f.id == Message::Velocity.id(base) {
                assert_eq!(f.data()[0], seq as u8, "an answer to this state");
                let part = f.data()[1] as usize;
                velocity_layout.decode_components(part, f.data(), &mut v);
                parts += 1;
            }
        }
        if parts == 0 {
            continue; // refused (out of bounds), not answered
        }
        assert_eq!(parts, velocity_layout.parts(), "a whole answer");
        assert!(
            v.iter().all(|c| c.is_finite()),
            "a non-finite VELOCITY: {v:?}"
        );
        if let Some(want) = expected {
            let bits = |u: &[f32]| u.iter().map(|c| c.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&v), bits(&want[seq]), "the model's f(x), or zeros");
        }
    }
}
