//! The DBC describing every frame of the protocol for one model, generated
//! from the definitions in this module tree (ids, layout, value tables), so
//! it matches any base id, dimension and bus.

use core::fmt::{self, Write};

use super::command::{Command, COMMAND_LEN};
use super::obstacle::{rotation_components, ObstacleLayouts, REMOVE_LEN};
use super::status::{ControllerState, ObstacleResult, STATUS_LEN, STATUS_PAGES};
use super::vector::{Bus, Layout, HEADER_LEN};
use super::Message;
use crate::pose::{POSE_COMPONENTS, TWIST_COMPONENTS};

/// Node name of the controller in the DBC.
pub const CONTROLLER_NODE: &str = "NCDS";
/// Node name of the host (robot) in the DBC.
pub const HOST_NODE: &str = "HOST";
/// DBC `VFrameFormat` value of a standard-id CAN FD frame.
const FD_FRAME_FORMAT: u8 = 14;

/// What the DBC is generated for.
#[derive(Clone, Copy, Debug)]
pub struct DbcSpec<'a> {
    /// Base id of the controller's block.
    pub base: u16,
    /// Vector layout of `STATE` (dimension and bus).
    pub layout: Layout,
    /// Vector layout of `VELOCITY`: `layout` but for a pose model (7
    /// components in, 6 out).
    pub velocity_layout: Layout,
    /// A pose model: `STATE` is `x, y, z, qw, qx, qy, qz` and `VELOCITY`
    /// the twist `vx, vy, vz, wx, wy, wz` (rad/s); otherwise `x1…xD` and
    /// `v1…vD`.
    pub pose: bool,
    /// Unit of the state components (velocity is `unit/s`).
    pub unit: &'a str,
    /// Lower state bounds (the controller rejects states outside).
    pub lo: &'a [f32],
    /// Upper state bounds.
    pub hi: &'a [f32],
    /// The model's id (payload CRC), written into a comment.
    pub model_id: u32,
    /// The obstacle messages' layouts (the model's obstacle dimension:
    /// its state's, or 3 for a pose); `None` leaves them out (a dimension
    /// above [`super::obstacle::MAX_CAN_OBSTACLE_DIM`]).
    pub obstacles: Option<ObstacleLayouts>,
}

/// Range written for velocity components (informational).
const VELOCITY_RANGE: f32 = 1.0e6;

/// The signal name of component `k` of `message`'s vector.
fn component_name(spec: &DbcSpec, message: Message, k: usize) -> heapless::String<8> {
    let mut name = heapless::String::<8>::new();
    let _ = match (spec.pose, message) {
        (true, Message::State) => name.push_str(POSE_COMPONENTS[k]),
        (true, _) => name.push_str(TWIST_COMPONENTS[k]),
        (false, Message::State) => write!(name, "x{}", k + 1).map_err(|_| ()),
        (false, _) => write!(name, "v{}", k + 1).map_err(|_| ()),
    };
    name
}

/// The signal name and unit of component `k` of an obstacle message
/// (`set`: `x1..xD`, `r1..rD`, `margin`, the rotation — `yaw_deg` in 2-D,
/// `qw,qx,qy,qz` in 3-D — and `v1..vD`; move: `x1..xD`, `v1..vD`), for
/// obstacles of dimension `d`.
fn obstacle_component<'u>(
    set: bool,
    d: usize,
    k: usize,
    unit: &'u str,
    vunit: &'u str,
) -> (heapless::String<8>, &'u str) {
    let mut name = heapless::String::<8>::new();
    let rot = if set { rotation_components(d) } else { 0 };
    let first_v = if set { 2 * d + 1 + rot } else { d };
    let unit = if k < d {
        let _ = write!(name, "x{}", k + 1);
        unit
    } else if set && k < 2 * d {
        let _ = write!(name, "r{}", k - d + 1);
        unit
    } else if set && k == 2 * d {
        let _ = name.push_str("margin");
        unit
    } else if k < first_v && d == 2 {
        let _ = name.push_str("yaw_deg");
        "deg"
    } else if k < first_v {
        let _ = name.push_str(["qw", "qx", "qy", "qz"][k - 2 * d - 1]);
        ""
    } else {
        let _ = write!(name, "v{}", k - first_v + 1);
        vunit
    };
    (name, unit)
}

/// One `SG_` line.
struct Signal<'s> {
    name: &'s str,
    /// `""`, `" M"` (multiplexer) or `" m<k>"` (multiplexed by value k).
    mux: &'s str,
    start: usize,
    bits: usize,
    signed: bool,
    range: (f64, f64),
    unit: &'s str,
}

impl Signal<'_> {
    fn unsigned<'s>(name: &'s str, mux: &'s str, start: usize, bits: usize) -> Signal<'s> {
        Signal {
            name,
            mux,
            start,
            bits,
            signed: false,
            range: (0.0, ((1u64 << bits) - 1) as f64),
            unit: "",
        }
    }

    fn write<W: Write>(&self, w: &mut W, receiver: &str) -> fmt::Result {
        let sign = if self.signed { '-' } else { '+' };
        writeln!(
            w,
            " SG_ {}{} : {}|{}@1{sign} (1,0) [{}|{}] \"{}\" {receiver}",
            self.name, self.mux, self.start, self.bits, self.range.0, self.range.1, self.unit
        )
    }
}

fn vector_message<W: Write>(
    w: &mut W,
    spec: &DbcSpec,
    message: Message,
    unit: &str,
    sender: &str,
    receiver: &str,
) -> fmt::Result {
    let layout = match message {
        Message::State => &spec.layout,
        _ => &spec.velocity_layout,
    };
    writeln!(
        w,
        "BO_ {} {}: {} {sender}",
        message.id(spec.base),
        message.name(),
        layout.frame_len()
    )?;
    Signal::unsigned("seq", "", 0, 8).write(w, receiver)?;
    let part = Signal {
        range: (0.0, (layout.parts() - 1) as f64),
        ..Signal::unsigned("part", " M", 8, 8)
    };
    part.write(w, receiver)?;
    for part in 0..layout.parts() {
        for (slot, k) in layout.components(part).enumerate() {
            let range = match message {
                Message::State => (spec.lo[k] as f64, spec.hi[k] as f64),
                _ => (-VELOCITY_RANGE as f64, VELOCITY_RANGE as f64),
            };
            let name = component_name(spec, message, k);
            // A pose: quaternion components are unitless, the twist's
            // angular part rad/s.
            let unit = match (spec.pose, message, k) {
                (true, Message::State, 3..) => "",
                (true, Message::Velocity, 3..) => "rad/s",
                _ => unit,
            };
            let mut mux = heapless::String::<8>::new();
            write!(mux, " m{part}")?;
            let start = 8 * (HEADER_LEN + 4 * slot);
            let sig = Signal {
                name: &name,
                mux: &mux,
                start,
                bits: 32,
                signed: true,
                range,
                unit,
            };
            sig.write(w, receiver)?;
        }
    }
    writeln!(w)
}

fn obstacle_vector_message<W: Write>(
    w: &mut W,
    spec: &DbcSpec,
    layouts: &ObstacleLayouts,
    message: Message,
    vunit: &str,
) -> fmt::Result {
    let set = message == Message::ObstacleSet;
    let layout = if set { &layouts.set } else { &layouts.moves };
    let (c, h) = (CONTROLLER_NODE, HOST_NODE);
    writeln!(
        w,
        "BO_ {} {}: {} {h}",
        message.id(spec.base),
        message.name(),
        layout.frame_len()
    )?;
    Signal::unsigned("obstacle", "", 0, 8).write(w, c)?;
    let part = Signal {
        range: (0.0, (layout.parts() - 1) as f64),
        ..Signal::unsigned("part", " M", 8, 8)
    };
    part.write(w, c)?;
    for part in 0..layout.parts() {
        for (slot, k) in layout.components(part).enumerate() {
            let (name, unit) = obstacle_component(set, layouts.dim(), k, spec.unit, vunit);
            let mut mux = heapless::String::<8>::new();
            write!(mux, " m{part}")?;
            Signal {
                name: &name,
                mux: &mux,
                start: 8 * (HEADER_LEN + 4 * slot),
                bits: 32,
                signed: true,
                range: (-VELOCITY_RANGE as f64, VELOCITY_RANGE as f64),
                unit,
            }
            .write(w, c)?;
        }
    }
    writeln!(w)
}

/// Writes the DBC for `spec`.
pub fn write_dbc<W: Write>(w: &mut W, spec: &DbcSpec) -> fmt::Result {
    let (c, h) = (CONTROLLER_NODE, HOST_NODE);
    writeln!(w, "VERSION \"ncds-can-1\"\n\nNS_ :\n\tBA_\n\tBA_DEF_\n\tBA_DEF_DEF_\n\tCM_\n\tVAL_\n\tSIG_VALTYPE_\n\nBS_:\n\nBU_: {h} {c}\n")?;

    let command = Message::Command.id(spec.base);
    writeln!(w, "BO_ {command} COMMAND: {COMMAND_LEN} {h}")?;
    let command_sig = Signal {
        range: (1.0, Command::ALL.len() as f64),
        ..Signal::unsigned("command", "", 0, 8)
    };
    command_sig.write(w, c)?;
    writeln!(w)?;

    let mut vunit = heapless::String::<16>::new();
    write!(vunit, "{}/s", spec.unit)?;
    vector_message(w, spec, Message::State, spec.unit, h, c)?;
    vector_message(w, spec, Message::Velocity, &vunit, c, h)?;

    let status = Message::Status.id(spec.base);
    writeln!(w, "BO_ {status} STATUS: {STATUS_LEN} {c}")?;
    let page = Signal {
        range: (0.0, (STATUS_PAGES - 1) as f64),
        ..Signal::unsigned("page", " M", 0, 8)
    };
    page.write(w, h)?;
    let state = Signal {
        range: (0.0, (ControllerState::ALL.len() - 1) as f64),
        ..Signal::unsigned("state", " m0", 8, 8)
    };
    state.write(w, h)?;
    Signal::unsigned("detail", " m0", 16, 8).write(w, h)?;
    Signal::unsigned("heartbeat", " m0", 24, 8).write(w, h)?;
    Signal::unsigned("model_id", " m0", 32, 32).write(w, h)?;
    let pages: [(&str, &[&str]); 5] = [
        (
            " m1",
            &["bad_frames", "incomplete_vectors", "sequence_gaps"],
        ),
        (
            " m2",
            &["stale_input", "non_finite_input", "out_of_bounds_input"],
        ),
        (
            " m3",
            &["deadline_misses", "compute_us_last", "compute_us_max"],
        ),
        (" m4", &["overload_dropped", "tx_dropped", "rx_errors"]),
        (" m5", &["obstacle_ids", "obstacle_refused"]),
    ];
    Signal::unsigned("non_finite_output", " m2", 8, 8).write(w, h)?;
    Signal::unsigned("obstacle_count", " m5", 8, 8).write(w, h)?;
    Signal::unsigned("obstacle_result", " m5", 48, 8).write(w, h)?;
    Signal::unsigned("obstacle_result_id", " m5", 56, 8).write(w, h)?;
    for (mux, names) in pages {
        for (i, name) in names.iter().enumerate() {
            let unit = if name.starts_with("compute") {
                "us"
            } else {
                ""
            };
            let sig = Signal {
                unit,
                ..Signal::unsigned(name, mux, 16 + 16 * i, 16)
            };
            sig.write(w, h)?;
        }
    }
    writeln!(w)?;

    if let Some(layouts) = &spec.obstacles {
        obstacle_vector_message(w, spec, layouts, Message::ObstacleSet, &vunit)?;
        obstacle_vector_message(w, spec, layouts, Message::ObstacleMove, &vunit)?;
        let remove = Message::ObstacleRemove.id(spec.base);
        writeln!(w, "BO_ {remove} OBSTACLE_REMOVE: {REMOVE_LEN} {h}")?;
        Signal::unsigned("obstacle", "", 0, 8).write(w, c)?;
        writeln!(w)?;
    }

    writeln!(
        w,
        "CM_ \"NCDS controller at base id {:#x}, model id {:#010x}, dimension {}{}, {}.\";",
        spec.base,
        spec.model_id,
        spec.layout.dim(),
        if spec.pose {
            " (a pose: position and unit quaternion in, twist out)"
        } else {
            ""
        },
        if spec.layout.bus() == Bus::Fd {
            "CAN FD"
        } else {
            "classic CAN"
        }
    )?;
    writeln!(
        w,
        "CM_ BO_ {} \"VELOCITY.seq is the seq of the STATE it answers.\";",
        Message::Velocity.id(spec.base)
    )?;
    writeln!(w, "BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"StandardCAN_FD\",\"ExtendedCAN_FD\";")?;
    writeln!(w, "BA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN\";")?;
    if spec.obstacles.is_some() {
        writeln!(
            w,
            "CM_ BO_ {} \"Obstacle ids 0..15, at most 8 at a time; the rotation is yaw_deg in 2-D, the unit quaternion qw..qz in 3-D.\";",
            Message::ObstacleSet.id(spec.base)
        )?;
        writeln!(
            w,
            "CM_ BO_ {} \"obstacle 255 removes every obstacle.\";",
            Message::ObstacleRemove.id(spec.base)
        )?;
    }
    if spec.layout.bus() == Bus::Fd {
        let obstacle_fd = spec.obstacles.is_some();
        for m in [
            Message::State,
            Message::Velocity,
            Message::ObstacleSet,
            Message::ObstacleMove,
        ] {
            if !obstacle_fd && matches!(m, Message::ObstacleSet | Message::ObstacleMove) {
                continue;
            }
            writeln!(
                w,
                "BA_ \"VFrameFormat\" BO_ {} {FD_FRAME_FORMAT};",
                m.id(spec.base)
            )?;
        }
    }
    write!(w, "VAL_ {command} command")?;
    for cmd in Command::ALL {
        write!(w, " {} \"{}\"", cmd as u8, cmd.name())?;
    }
    writeln!(w, " ;")?;
    write!(w, "VAL_ {status} state")?;
    for s in ControllerState::ALL {
        write!(w, " {} \"{}\"", s as u8, s.name())?;
    }
    writeln!(w, " ;")?;
    write!(w, "VAL_ {status} obstacle_result")?;
    for r in ObstacleResult::ALL {
        write!(w, " {} \"{}\"", r as u8, r.name())?;
    }
    writeln!(w, " ;")?;
    for (m, layout) in [
        (Message::State, &spec.layout),
        (Message::Velocity, &spec.velocity_layout),
    ] {
        for k in 0..layout.dim() {
            let name = component_name(spec, m, k);
            writeln!(w, "SIG_VALTYPE_ {} {name} : 1;", m.id(spec.base))?;
        }
    }
    if let Some(l) = &spec.obstacles {
        for (m, layout) in [
            (Message::ObstacleSet, &l.set),
            (Message::ObstacleMove, &l.moves),
        ] {
            for k in 0..layout.dim() {
                let (name, _) = obstacle_component(m == Message::ObstacleSet, l.dim(), k, "", "");
                writeln!(w, "SIG_VALTYPE_ {} {name} : 1;", m.id(spec.base))?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dbc_names_every_component_once() {
        let layout = Layout::new(3, Bus::Classic).unwrap();
        let spec = DbcSpec {
            base: 0x120,
            layout,
            velocity_layout: layout,
            pose: false,
            unit: "mm",
            lo: &[-1.0, -2.0, -3.0],
            hi: &[1.0, 2.0, 3.0],
            model_id: 7,
            obstacles: ObstacleLayouts::new(3, Bus::Classic),
        };
        let mut s = std::string::String::new();
        write_dbc(&mut s, &spec).unwrap();
        assert!(s.contains("BO_ 289 STATE: 6 HOST"));
        assert!(s.contains("BO_ 292 OBSTACLE_SET: 6 HOST"), "{s}");
        assert!(s.contains(" SG_ margin m6 : 16|32@1-"), "{s}");
        assert!(
            s.contains(" SG_ qw m7 : 16|32@1- (1,0) [-1000000|1000000] \"\" NCDS"),
            "{s}"
        );
        assert!(s.contains(" SG_ qz m10 : 16|32@1-"), "{s}");
        assert!(s.contains(" SG_ v3 m13 : 16|32@1-"), "{s}");
        assert!(!s.contains(" SG_ yaw_deg"), "{s}");
        assert!(s.contains("BO_ 293 OBSTACLE_MOVE: 6 HOST"), "{s}");
        assert!(s.contains("BO_ 294 OBSTACLE_REMOVE: 1 HOST"), "{s}");
        assert!(s.contains(" SG_ obstacle_ids m5 : 16|16@1+"), "{s}");
        assert!(s.contains(" SG_ x3 m2 : 16|32@1- (1,0) [-3|3] \"mm\" NCDS"));
        assert!(s.contains(" SG_ v1 m0 : 16|32@1- (1,0) [-1000000|1000000] \"mm/s\" HOST"));
        assert!(s.contains("BO_ 288 COMMAND: 1 HOST"));
        assert_eq!(s.matches("\nSIG_VALTYPE_ ").count(), 6 + 14 + 6);
        assert!(!s.contains("BA_ \"VFrameFormat\""));
    }

    #[test]
    fn a_pose_dbc_names_the_pose_and_the_twist() {
        let spec = DbcSpec {
            base: 0x120,
            layout: Layout::new(7, Bus::Classic).unwrap(),
            velocity_layout: Layout::new(6, Bus::Classic).unwrap(),
            pose: true,
            unit: "mm",
            lo: &[-1.0, -2.0, -3.0, -1.0, -1.0, -1.0, -1.0],
            hi: &[1.0, 2.0, 3.0, 1.0, 1.0, 1.0, 1.0],
            model_id: 7,
            obstacles: None,
        };
        let mut s = std::string::String::new();
        write_dbc(&mut s, &spec).unwrap();
        assert!(
            s.contains(" SG_ z m2 : 16|32@1- (1,0) [-3|3] \"mm\" NCDS"),
            "{s}"
        );
        assert!(
            s.contains(" SG_ qw m3 : 16|32@1- (1,0) [-1|1] \"\" NCDS"),
            "{s}"
        );
        assert!(s.contains(" SG_ vx m0 : 16|32@1- (1,0) [-1000000|1000000] \"mm/s\" HOST"));
        assert!(s.contains(" SG_ wz m5 : 16|32@1- (1,0) [-1000000|1000000] \"rad/s\" HOST"));
        assert!(!s.contains(" SG_ v7"));
        assert_eq!(s.matches("\nSIG_VALTYPE_ ").count(), 13);
    }
}
