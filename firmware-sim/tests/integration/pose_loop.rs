//! A pose model behind the control loop on the in-memory loopback bus:
//! 7-component pose states in, 6-component twists out, bit for bit the
//! core's `Model::pose_twist`; bad quaternions counted and answered with a
//! zero twist, bad positions counted and not answered; the DBC of a pose
//! image names the pose and the twist.

use embedded_can::{Frame, StandardId};
use firmware_sim::clock::ManualClock;
use firmware_sim::loopback::{LoopFrame, Loopback};
use firmware_sim::policy::POSE_STATE_LEN;
use firmware_sim::{run, Config, Controller, ModelPolicy, Policy};
use ncds_embedded::blob::{
    encode, AlignedBytes, FieldKind, Header, ModelKind, PoseSpec, TrainMeta,
};
use ncds_embedded::can::{Bus, ControllerState, FaultCode, Layout, Message, StatusReport};
use ncds_embedded::{Activation, Model};

const BASE: u16 = 0x300;

/// A 6-D anchored pose model with seeded weights (any weights keep the
/// kind's guarantee), target orientation `q*` = (0.8, 0, 0.6, 0).
fn pose_blob() -> Vec<u8> {
    let h = Header {
        kind: ModelKind::Anchored,
        dim: 6,
        hidden: 8,
        activation: Activation::Tanh,
        field: FieldKind::Network,
        eps: 1.0,
        skew: false,
        unconstrained: false,
        quadrature: 2,
        flow: None,
        latent: None,
        pose: Some(PoseSpec {
            target: [0.8, 0.0, 0.6, 0.0],
            radius: 3.0,
            rot_scale: 40.0,
        }),
        scale: 50.0,
        shift: [5.0, -5.0, 2.0, 0.0, 0.0, 0.0].into_iter().collect(),
        bounds_lo: [-500.0; 6].into_iter().collect(),
        bounds_hi: [500.0; 6].into_iter().collect(),
        unit: heapless::String::try_from("mm").unwrap(),
        payload_len: 0,
        payload_crc: 0,
        meta: TrainMeta::default(),
        speed_limit: None,
    };
    let mut seed = 7u32;
    let w: Vec<f32> = (0..h.expected_payload_len() / 4)
        .map(|_| {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            0.6 * ((seed >> 8) as f32 / (1 << 24) as f32 - 0.5)
        })
        .collect();
    encode(h, &w).unwrap()
}

fn frame(id: u16, data: &[u8]) -> LoopFrame {
    LoopFrame::new(StandardId::new(id).unwrap(), data).unwrap()
}

#[test]
fn pose_states_are_answered_with_the_cores_twist_and_bad_quaternions_are_counted() {
    let bytes: &'static AlignedBytes = Box::leak(Box::new(AlignedBytes::new(&pose_blob())));
    let model = Model::from_blob(bytes.as_bytes()).unwrap();
    let policy = ModelPolicy::on_heap(model.clone()).unwrap();
    assert_eq!((policy.dim(), policy.out_dim()), (POSE_STATE_LEN, 6));
    let cfg = Config {
        timeout_ns: 20_000_000,
        ..Config::new(BASE, Bus::Classic)
    };
    let mut ctl = Controller::new(cfg, Ok(policy), None);
    let (mut bus, mut clock) = (Loopback::default(), ManualClock::default());
    let state = Layout::new(POSE_STATE_LEN, Bus::Classic).unwrap();
    let twist = Layout::new(6, Bus::Classic).unwrap();
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let poses: [(u8, [f32; 7]); 10] = [
        (0, [30.0, -10.0, 4.0, s, s, 0.0, 0.0]),
        (1, [5.0, -5.0, 2.0, 0.8, 0.0, 0.6, 0.0]),
        // q and −q: one rotation, one twist.
        (2, [30.0, -10.0, 4.0, -s, -s, 0.0, 0.0]),
        // Not rotations: counted, answered with a zero twist.
        (3, [0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0]),
        (4, [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 1.0]),
        (5, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        (6, [0.0, 0.0, 0.0, 0.0, f32::INFINITY, 0.0, 0.0]),
        // Bad positions: counted, not answered, as any bad state.
        (7, [f32::NAN, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        (8, [900.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        (9, [900.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    ];
    // One state per loop period, as a host in lock-step sends them.
    for (seq, x) in &poses {
        send_in_one_period(&mut bus, &mut clock, &mut ctl, &state, *seq, x);
    }
    let (report, answers) = drain(&mut bus, &twist);
    let seqs: Vec<u8> = answers.iter().map(|a| a.0).collect();
    assert_eq!(seqs, [0, 1, 2, 3, 4, 5, 6, 9]);
    for (seq, got) in &answers[3..] {
        assert!(got.iter().all(|c| c.to_bits() == 0), "seq {seq}: {got:?}");
    }
    let mut scratch = vec![0.0f32; model.scratch_len::<f32>()];
    for (seq, got) in &answers[..3] {
        let x = poses[*seq as usize].1;
        let (lin, ang) = model
            .pose_twist(&[x[0], x[1], x[2]], &[x[3], x[4], x[5], x[6]], &mut scratch)
            .unwrap();
        let want: Vec<u32> = lin.iter().chain(&ang).map(|c| c.to_bits()).collect();
        let got: Vec<u32> = got.iter().map(|c| c.to_bits()).collect();
        assert_eq!(got, want, "seq {seq}");
    }
    // At the target pose the twist is the field's at its target: zero.
    assert!(
        answers[1].1.iter().all(|c| c.abs() < 1e-6),
        "{:?}",
        answers[1].1
    );
    assert_eq!(answers[0].1, answers[2].1);
    let c = report.counters;
    assert_eq!((c.non_finite_input, c.out_of_bounds_input), (3, 4));
    assert_eq!(c.overload_dropped, 0);
}

/// Puts every part of the pose `x` on the bus and runs the loop for one
/// period.
fn send_in_one_period<P: Policy>(
    bus: &mut Loopback,
    clock: &mut ManualClock,
    ctl: &mut Controller<P>,
    state: &Layout,
    seq: u8,
    x: &[f32],
) {
    for p in 0..state.parts() {
        let mut buf = [0u8; 64];
        let data = state.encode(seq, p, x, &mut buf).unwrap();
        bus.to_controller
            .push_back(frame(Message::State.id(BASE), data))
            .unwrap();
    }
    let mut n = 0;
    run(bus, clock, ctl, || {
        n += 1;
        n > 1
    });
}

/// Takes what the controller sent: the last STATUS pages decoded, and
/// the twists with their `seq`, in order.
fn drain(bus: &mut Loopback, twist: &Layout) -> (StatusReport, Vec<(u8, Vec<f32>)>) {
    let mut report = StatusReport::booting();
    let mut answers: Vec<(u8, Vec<f32>)> = Vec::new();
    let (mut v, mut parts) = (vec![f32::NAN; 6], 0);
    while let Some(f) = bus.sent.pop_front() {
        let embedded_can::Id::Standard(id) = f.id() else {
            panic!("extended id");
        };
        if id.as_raw() == Message::Status.id(BASE) {
            report.decode_page(f.data()).unwrap();
            continue;
        }
        assert_eq!(id.as_raw(), Message::Velocity.id(BASE));
        let (seq, part) = twist.decode_header(Message::Velocity, f.data()).unwrap();
        twist.decode_components(part as usize, f.data(), &mut v);
        parts += 1;
        if parts == twist.parts() {
            answers.push((seq, v.clone()));
            parts = 0;
        }
    }
    (report, answers)
}

#[test]
fn bad_quaternions_answered_with_zeros_do_not_keep_the_loop_from_its_input_timeout() {
    let bytes: &'static AlignedBytes = Box::leak(Box::new(AlignedBytes::new(&pose_blob())));
    let policy = ModelPolicy::on_heap(Model::from_blob(bytes.as_bytes()).unwrap()).unwrap();
    let cfg = Config {
        timeout_ns: 20_000_000,
        ..Config::new(BASE, Bus::Fd)
    };
    let period_ms = cfg.period_ns / 1_000_000;
    let mut ctl = Controller::new(cfg, Ok(policy), None);
    let (mut bus, mut clock) = (Loopback::default(), ManualClock::default());
    let state = Layout::new(POSE_STATE_LEN, Bus::Fd).unwrap();
    let twist = Layout::new(6, Bus::Fd).unwrap();
    send_in_one_period(
        &mut bus,
        &mut clock,
        &mut ctl,
        &state,
        0,
        &[30.0, -10.0, 4.0, 1.0, 0.0, 0.0, 0.0],
    );
    // A host whose quaternions went bad: every one answered with zeros,
    // and the timeout still fires (no valid state arrives).
    let bad = (40 / period_ms.max(1)) as u8;
    for seq in 1..=bad {
        send_in_one_period(
            &mut bus,
            &mut clock,
            &mut ctl,
            &state,
            seq,
            &[30.0, -10.0, 4.0, 0.0, 0.0, 0.0, 0.0],
        );
    }
    let (report, answers) = drain(&mut bus, &twist);
    assert_eq!(report.state, ControllerState::Holding);
    assert_eq!(report.detail, FaultCode::HOLD_STALE);
    let c = report.counters;
    assert_eq!(
        (c.stale_input, c.out_of_bounds_input, c.non_finite_input),
        (1, bad as u16, 0)
    );
    assert!(answers[0].1.iter().any(|c| *c != 0.0), "{:?}", answers[0]);
    // Every bad pose answered with zeros, plus the stale hold's zeros.
    assert_eq!(answers.len(), 1 + bad as usize + 1);
    assert!(answers[1..]
        .iter()
        .all(|(_, v)| v.iter().all(|c| c.to_bits() == 0)));
    // In seq order; the hold's zeros repeat the last answered seq.
    let mut seqs: Vec<u8> = answers.iter().map(|a| a.0).collect();
    seqs.dedup();
    assert_eq!(seqs, (0..=bad).collect::<Vec<u8>>());
}

#[test]
fn the_dbc_of_a_pose_image_names_the_pose_and_the_twist() {
    let dir = std::env::temp_dir().join(format!("fw-pose-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (image, dbc) = (dir.join("pose.ncds"), dir.join("pose.dbc"));
    std::fs::write(&image, pose_blob()).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(["dbc", "--image"])
        .arg(&image)
        .args(["--base-id", "0x300", "-o"])
        .arg(&dbc)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&dbc).unwrap();
    // STATE: 7 parts, x … qz, the position within the blob's bounds.
    for (k, name) in ["x", "y", "z", "qw", "qx", "qy", "qz"].iter().enumerate() {
        assert!(
            text.contains(&format!(" SG_ {name} m{k} : 16|32@1- ")),
            "{name}: {text}"
        );
    }
    assert!(text.contains(" SG_ x m0 : 16|32@1- (1,0) [-500|500] \"mm\" NCDS"));
    assert!(text.contains(" SG_ qw m3 : 16|32@1- (1,0) [-1|1] \"\" NCDS"));
    // VELOCITY: the twist, 6 parts.
    assert!(text.contains(" SG_ wz m5 : 16|32@1- (1,0) [-1000000|1000000] \"rad/s\" HOST"));
    let velocity = text
        .split("\nBO_ ")
        .find(|b| b.contains(" VELOCITY: "))
        .unwrap();
    assert!(!text.contains(" SG_ x7 ") && !velocity.contains(" SG_ v1 "));
    // Obstacles of a pose model live in its position: 3-D.
    let set = text
        .split("\nBO_ ")
        .find(|b| b.contains(" OBSTACLE_SET: "))
        .unwrap();
    assert!(
        set.contains(" SG_ x3 ") && set.contains(" SG_ v3 ") && !set.contains(" SG_ x4 "),
        "{set}"
    );
}

#[test]
fn a_pose_model_avoids_obstacles_with_its_position_and_keeps_its_angular_velocity() {
    use firmware_sim::controller::RxFrame;
    use ncds_embedded::can::obstacle::{encode_set, ObstacleLayouts, SetFields};
    use ncds_embedded::obstacle::{Obstacle, ObstacleSet, Rotation};
    let bytes: &'static AlignedBytes = Box::leak(Box::new(AlignedBytes::new(&pose_blob())));
    let model = Model::from_blob(bytes.as_bytes()).unwrap();
    let policy = ModelPolicy::on_heap(model.clone()).unwrap();
    assert_eq!(policy.obstacle_dim(), 3);
    let mut ctl = Controller::new(Config::new(BASE, Bus::Fd), Ok(policy), None);
    let mut clock = ManualClock::default();
    let l = ObstacleLayouts::new(3, Bus::Fd).unwrap();
    // An ellipsoid turned by 45° about z, sent as its quaternion.
    let (c, r) = ([20.0f32, -8.0, 3.0], [6.0f32, 3.0, 2.0]);
    let (qc, qs) = (
        std::f32::consts::FRAC_PI_8.cos(),
        std::f32::consts::FRAC_PI_8.sin(),
    );
    let quaternion = [qc, 0.0, 0.0, qs];
    let mut values = vec![0.0f32; 14];
    encode_set(
        &SetFields {
            center: &c,
            semi_axes: &r,
            margin: 1.0,
            rotation: &quaternion,
            velocity: &[0.0; 3],
        },
        &mut values,
    );
    let mut buf = [0u8; 64];
    let data = l.set.encode(0, 0, &values, &mut buf).unwrap().to_vec();
    fn rx(data: &[u8], m: Message) -> RxFrame<'_> {
        RxFrame {
            id: m.id(BASE) as u32,
            extended: false,
            remote: false,
            data,
        }
    }
    ctl.on_frame(&mut clock, rx(&data, Message::ObstacleSet));
    assert_eq!(ctl.obstacles().obstacles().len(), 1);
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let x = [30.0f32, -10.0, 4.0, s, s, 0.0, 0.0];
    let state = Layout::new(POSE_STATE_LEN, Bus::Fd).unwrap();
    let d = state.encode(0, 0, &x, &mut buf).unwrap().to_vec();
    ctl.on_frame(&mut clock, rx(&d, Message::State));
    while ctl.pop_out().is_some() {}
    assert!(ctl.answer_next(&mut clock));
    let twist = Layout::new(6, Bus::Fd).unwrap();
    let mut got = [0.0f32; 6];
    while let Some(f) = ctl.pop_out() {
        if f.id == Message::Velocity.id(BASE) {
            let (_, part) = twist.decode_header(Message::Velocity, f.data()).unwrap();
            twist.decode_components(part as usize, f.data(), &mut got);
        }
    }
    let mut scratch = vec![0.0f32; model.scratch_len::<f32>()];
    let (lin, ang) = model
        .pose_twist(&[x[0], x[1], x[2]], &[x[3], x[4], x[5], x[6]], &mut scratch)
        .unwrap();
    let mut set = ObstacleSet::new();
    set.push(Obstacle::rotated(&c, &r, 1.0, &[0.0; 3], Rotation::Quaternion(quaternion)).unwrap())
        .unwrap();
    let turned = ctl.obstacles().obstacles().get(0).unwrap().rotation();
    assert!(
        (turned[0][0] - std::f32::consts::FRAC_1_SQRT_2).abs() < 1e-6,
        "{turned:?}"
    );
    let mut want = [0.0f32; 3];
    set.modulate(&x[..3], &lin, &mut want).unwrap();
    assert_eq!(got[..3], want, "the linear velocity is the modulated one");
    assert_ne!(want, lin, "the obstacle is near enough to change it");
    assert_eq!(got[3..], ang, "the angular velocity is the model's");
}
