//! Obstacles set over CAN on the in-memory loopback bus: `OBSTACLE_SET`,
//! `OBSTACLE_MOVE` and `OBSTACLE_REMOVE` on both buses, the table in
//! STATUS page 5, every refusal with its result code, bad frames counted,
//! and answers bit for bit the core's modulation of the policy's velocity.

use embedded_can::{Frame, StandardId};
use firmware_sim::clock::ManualClock;
use firmware_sim::controller::{Request, RxFrame};
use firmware_sim::loopback::{LoopFrame, Loopback};
use firmware_sim::{run, Check, Config, Controller, Policy};
use ncds_embedded::can::obstacle::{
    encode_set, set_components, ObstacleLayouts, SetFields, REMOVE_ALL,
};
use ncds_embedded::can::status::ObstacleResult;
use ncds_embedded::can::vector::MAX_FRAME_LEN;
use ncds_embedded::can::{Bus, Layout, Message, StatusReport};
use ncds_embedded::obstacle::{Obstacle, ObstacleSet, MAX_OBSTACLES};

use crate::common;

const BASE: u16 = 0x200;

/// `v = −x` toward the origin (bounds ±100): the flow points straight at
/// an obstacle's centre on the line through it and the origin.
struct Attractor;

impl Policy for Attractor {
    fn dim(&self) -> usize {
        2
    }
    fn check(&self, x: &[f32]) -> Check {
        common::check_box(x, 100.0)
    }
    fn velocity(&mut self, x: &[f32], v: &mut [f32]) {
        v[0] = -x[0];
        v[1] = -x[1];
    }
    fn model_id(&self) -> u32 {
        7
    }
    fn bounds(&self) -> (&[f32], &[f32]) {
        (&[-100.0, -100.0], &[100.0, 100.0])
    }
    fn unit(&self) -> &str {
        "mm"
    }
}

struct Rig {
    ctl: Controller<Attractor>,
    clock: ManualClock,
    bus: Bus,
}

impl Rig {
    fn new(bus: Bus) -> Self {
        Rig {
            ctl: Controller::new(Config::new(BASE, bus), Ok(Attractor), None),
            clock: ManualClock::default(),
            bus,
        }
    }

    fn send(&mut self, message: Message, data: &[u8]) {
        let r = self.ctl.on_frame(
            &mut self.clock,
            RxFrame {
                id: message.id(BASE) as u32,
                extended: false,
                remote: false,
                data,
            },
        );
        assert_eq!(r, Request::Continue);
    }

    fn vector(&mut self, message: Message, layout: &Layout, id: u8, values: &[f32]) {
        let mut buf = [0u8; MAX_FRAME_LEN];
        for p in 0..layout.parts() {
            let data = layout.encode(id, p, values, &mut buf).unwrap().to_vec();
            self.send(message, &data);
        }
    }

    fn set(
        &mut self,
        id: u8,
        center: [f32; 2],
        r: [f32; 2],
        margin: f32,
        yaw_deg: f32,
        v: [f32; 2],
    ) {
        let l = ObstacleLayouts::new(2, self.bus).unwrap();
        let mut values = vec![0.0f32; set_components(2)];
        encode_set(
            &SetFields {
                center: &center,
                semi_axes: &r,
                margin,
                rotation: &[yaw_deg],
                velocity: &v,
            },
            &mut values,
        );
        self.vector(Message::ObstacleSet, &l.set, id, &values);
    }

    /// The STATUS the controller reports now (a burst queued and the
    /// outbox drained).
    fn status(&mut self) -> StatusReport {
        self.ctl.queue_status();
        let mut report = StatusReport::booting();
        while let Some(f) = self.ctl.pop_out() {
            if f.id == Message::Status.id(BASE) {
                report.decode_page(f.data()).unwrap();
            }
        }
        report
    }

    fn last(&mut self) -> (ObstacleResult, u8, u16) {
        let r = self.status();
        let result = ObstacleResult::ALL[r.obstacles.result as usize];
        (result, r.obstacles.result_id, r.obstacles.ids)
    }
}

#[test]
fn obstacles_are_set_moved_removed_and_listed_on_both_buses() {
    for bus in [Bus::Classic, Bus::Fd] {
        let mut rig = Rig::new(bus);
        assert_eq!(rig.last(), (ObstacleResult::None, 0, 0));
        rig.set(3, [10.0, 10.0], [4.0, 2.0], 1.0, 30.0, [0.0, 0.0]);
        assert_eq!(rig.last(), (ObstacleResult::Ok, 3, 1 << 3));
        let o = rig.ctl.obstacles().obstacles().get(3).unwrap();
        assert_eq!(o.center(), &[10.0, 10.0]);
        assert_eq!(o.axes_with_margin(), &[5.0, 3.0]);
        assert!((o.yaw() - 30f32.to_radians()).abs() < 1e-6);
        // Replacing keeps one entry.
        rig.set(3, [12.0, 10.0], [4.0, 4.0], 0.0, 0.0, [1.0, 0.0]);
        assert_eq!(rig.last(), (ObstacleResult::Ok, 3, 1 << 3));
        // Move with velocity.
        let l = ObstacleLayouts::new(2, bus).unwrap();
        rig.vector(Message::ObstacleMove, &l.moves, 3, &[20.0, -5.0, 0.5, 0.25]);
        assert_eq!(rig.last(), (ObstacleResult::Ok, 3, 1 << 3));
        let o = rig.ctl.obstacles().obstacles().get(3).unwrap();
        assert_eq!(
            (o.center(), o.velocity()),
            (&[20.0, -5.0][..], &[0.5, 0.25][..])
        );
        // Fill the table: ids 0..=7 but 3 is there: the ninth id is refused.
        for id in (0..=8u8).filter(|&i| i != 3) {
            rig.set(id, [50.0, 50.0], [1.0, 1.0], 0.0, 0.0, [0.0, 0.0]);
        }
        let (result, id, ids) = rig.last();
        assert_eq!((result, id), (ObstacleResult::Full, 8));
        assert_eq!(ids.count_ones() as usize, MAX_OBSTACLES);
        // Invalid descriptions are refused.
        rig.set(1, [0.0, 0.0], [-1.0, 1.0], 0.0, 0.0, [0.0, 0.0]);
        assert_eq!(rig.last().0, ObstacleResult::Invalid);
        rig.set(1, [f32::NAN, 0.0], [1.0, 1.0], 0.0, 0.0, [0.0, 0.0]);
        assert_eq!(rig.last().0, ObstacleResult::Invalid);
        rig.vector(Message::ObstacleMove, &l.moves, 9, &[0.0; 4]);
        assert_eq!(rig.last(), (ObstacleResult::UnknownId, 9, ids));
        rig.send(Message::ObstacleRemove, &[3]);
        assert_eq!(rig.last(), (ObstacleResult::Ok, 3, ids & !(1 << 3)));
        rig.send(Message::ObstacleRemove, &[3]);
        assert_eq!(rig.last().0, ObstacleResult::UnknownId);
        rig.send(Message::ObstacleRemove, &[REMOVE_ALL]);
        assert_eq!(rig.last(), (ObstacleResult::Ok, REMOVE_ALL, 0));
        // Bad frames: counted, nothing applied.
        rig.send(Message::ObstacleRemove, &[16]);
        rig.send(Message::ObstacleRemove, &[1, 2]);
        let mut buf = [0u8; MAX_FRAME_LEN];
        let mut f = l.set.encode(20, 0, &[0.0; 8], &mut buf).unwrap().to_vec();
        rig.send(Message::ObstacleSet, &f);
        f[0] = 1;
        f.pop();
        rig.send(Message::ObstacleSet, &f);
        let r = rig.status();
        assert_eq!(r.counters.bad_frames, 4);
        // Refused: Full, Invalid ×2, UnknownId ×2.
        assert_eq!(r.counters.obstacle_refused, 5);
        assert!(rig.ctl.obstacles().obstacles().is_empty());
    }
}

#[test]
fn an_abandoned_or_expired_message_is_refused_as_incomplete() {
    let mut rig = Rig::new(Bus::Classic);
    let l = ObstacleLayouts::new(2, Bus::Classic).unwrap();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let first = l.set.encode(2, 0, &[1.0; 8], &mut buf).unwrap().to_vec();
    rig.send(Message::ObstacleSet, &first);
    // A MOVE of another id abandons the pending SET of id 2.
    let mv = l.moves.encode(5, 0, &[0.0; 4], &mut buf).unwrap().to_vec();
    rig.send(Message::ObstacleMove, &mv);
    assert_eq!(rig.last().0, ObstacleResult::Incomplete);
    // The pending MOVE expires after 20 timeouts.
    rig.ctl.tick(21 * 50_000_000 + 1);
    let r = rig.status();
    assert_eq!(
        (r.obstacles.result, r.obstacles.result_id),
        (ObstacleResult::Incomplete as u8, 5)
    );
    assert_eq!(r.counters.obstacle_refused, 2);
    assert!(rig.ctl.obstacles().obstacles().is_empty());
}

#[test]
fn answers_are_the_cores_modulation_of_the_policys_velocity() {
    let mut bus = Loopback::default();
    let mut clock = ManualClock::default();
    let mut ctl = Controller::new(Config::new(BASE, Bus::Fd), Ok(Attractor), None);
    let l = ObstacleLayouts::new(2, Bus::Fd).unwrap();
    let state = Layout::new(2, Bus::Fd).unwrap();
    let frame =
        |m: Message, d: &[u8]| LoopFrame::new(StandardId::new(m.id(BASE)).unwrap(), d).unwrap();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let obstacles = [
        (
            [10.0f32, 10.0],
            [4.0f32, 2.0],
            1.0f32,
            30.0f32,
            [0.0f32, 0.0],
        ),
        ([-20.0, 5.0], [3.0, 3.0], 0.5, 0.0, [2.0, -1.0]),
    ];
    let mut want = ObstacleSet::new();
    for (id, (c, r, m, yaw, v)) in obstacles.iter().enumerate() {
        let mut values = vec![0.0f32; 8];
        encode_set(
            &SetFields {
                center: c,
                semi_axes: r,
                margin: *m,
                rotation: &[*yaw],
                velocity: v,
            },
            &mut values,
        );
        let d = l
            .set
            .encode(id as u8, 0, &values, &mut buf)
            .unwrap()
            .to_vec();
        bus.to_controller
            .push_back(frame(Message::ObstacleSet, &d))
            .unwrap();
        want.insert(
            id as u8,
            Obstacle::new(c, r, *m, v, yaw.to_radians()).unwrap(),
        )
        .unwrap();
    }
    // States on a grid around both obstacles, one of them straight behind
    // obstacle 0 from the origin (the saddle's line) and one inside it.
    let mut xs = Vec::new();
    for i in 0..6 {
        for j in 0..6 {
            xs.push([-30.0 + 10.0 * i as f32, -10.0 + 6.0 * j as f32]);
        }
    }
    xs.push([17.0, 17.0]);
    xs.push([10.5, 10.2]);
    for (seq, x) in xs.iter().enumerate() {
        let d = state.encode(seq as u8, 0, x, &mut buf).unwrap().to_vec();
        bus.to_controller
            .push_back(frame(Message::State, &d))
            .unwrap();
        // One state per loop period: all answered.
        let mut n = 0;
        run(&mut bus, &mut clock, &mut ctl, || {
            n += 1;
            n > 1
        });
    }
    let mut answers = Vec::new();
    while let Some(f) = bus.sent.pop_front() {
        let embedded_can::Id::Standard(id) = f.id() else {
            panic!()
        };
        if id.as_raw() == Message::Velocity.id(BASE) {
            let mut v = [0.0f32; 2];
            let (seq, part) = state.decode_header(Message::Velocity, f.data()).unwrap();
            state.decode_components(part as usize, f.data(), &mut v);
            answers.push((seq, v));
        }
    }
    assert_eq!(answers.len(), xs.len());
    let mut modulated = 0;
    for (seq, got) in answers {
        let x = xs[seq as usize];
        let f = [-x[0], -x[1]];
        let mut v = [0.0f32; 2];
        want.modulate(&x, &f, &mut v).unwrap();
        assert_eq!(got.map(f32::to_bits), v.map(f32::to_bits), "state {x:?}");
        modulated += (v != f) as usize;
    }
    assert!(
        modulated > 10,
        "the obstacles changed only {modulated} answers"
    );
}
