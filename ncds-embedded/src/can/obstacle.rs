//! Obstacle messages (host → controller), set at run time
//! (`docs/can-protocol.md`, *Obstacles*):
//!
//! - `OBSTACLE_SET` adds an obstacle under an id, or replaces the one that
//!   has it: the components `x1..xD` (centre), `r1..rD` (semi-axes),
//!   `margin`, the rotation (2-D: `yaw_deg`; 3-D: `qw,qx,qy,qz`; none
//!   otherwise) and `v1..vD` (velocity), in parts as a `STATE` vector is,
//!   the header byte 0 being the obstacle id instead of `seq`.
//! - `OBSTACLE_MOVE` gives an obstacle a new centre and velocity:
//!   `x1..xD`, `v1..vD`, in parts likewise.
//! - `OBSTACLE_REMOVE` removes one obstacle (one byte: its id), or all of
//!   them ([`REMOVE_ALL`]).
//!
//! `D` is the model's obstacle dimension: its state dimension, or 3 (the
//! position) for a pose model. A `SET` of at most `3D + 5` components fits
//! the vector codec's 64 for `D ≤ MAX_CAN_OBSTACLE_DIM`.

use super::vector::{Assembler, Bus, Layout, PushOutcome, MAX_VECTOR_DIM};
use super::{FrameError, Message};
use crate::obstacle::Rotation;

/// Largest obstacle id (ids are 0…15; STATUS lists them as a bit mask).
pub const MAX_OBSTACLE_ID: u8 = 15;
/// `OBSTACLE_REMOVE` with this id removes every obstacle.
pub const REMOVE_ALL: u8 = 0xFF;
/// Data length of `OBSTACLE_REMOVE`.
pub const REMOVE_LEN: usize = 1;
/// Largest obstacle dimension the messages carry: the core's
/// [`crate::obstacle::MAX_OBSTACLE_DIM`].
pub const MAX_CAN_OBSTACLE_DIM: usize = crate::obstacle::MAX_OBSTACLE_DIM;
const _: () = assert!(set_components(MAX_CAN_OBSTACLE_DIM) <= MAX_VECTOR_DIM);

/// Rotation components of an `OBSTACLE_SET` message: `yaw_deg` in 2-D,
/// the quaternion `qw,qx,qy,qz` in 3-D, none otherwise.
pub const fn rotation_components(dim: usize) -> usize {
    match dim {
        2 => 1,
        3 => 4,
        _ => 0,
    }
}

/// Components of an `OBSTACLE_SET` message for obstacles of dimension `dim`.
pub const fn set_components(dim: usize) -> usize {
    3 * dim + 1 + rotation_components(dim)
}

/// Components of an `OBSTACLE_MOVE` message.
pub const fn move_components(dim: usize) -> usize {
    2 * dim
}

/// The vector layouts of `OBSTACLE_SET` and `OBSTACLE_MOVE` for one
/// obstacle dimension and bus.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObstacleLayouts {
    dim: usize,
    /// `OBSTACLE_SET`.
    pub set: Layout,
    /// `OBSTACLE_MOVE`.
    pub moves: Layout,
}

impl ObstacleLayouts {
    /// The layouts for obstacles of dimension `dim` (1 …
    /// [`MAX_CAN_OBSTACLE_DIM`]) on `bus`.
    pub fn new(dim: usize, bus: Bus) -> Option<Self> {
        if dim == 0 || dim > MAX_CAN_OBSTACLE_DIM {
            return None;
        }
        Some(Self {
            dim,
            set: Layout::new(set_components(dim), bus)?,
            moves: Layout::new(move_components(dim), bus)?,
        })
    }

    /// Obstacle dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The layout of `message` (`ObstacleSet` or `ObstacleMove`).
    pub fn of(&self, message: Message) -> Option<&Layout> {
        match message {
            Message::ObstacleSet => Some(&self.set),
            Message::ObstacleMove => Some(&self.moves),
            _ => None,
        }
    }
}

/// The parts of an `OBSTACLE_SET` message's components.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SetFields<'a> {
    /// Centre.
    pub center: &'a [f32],
    /// Semi-axes.
    pub semi_axes: &'a [f32],
    /// Margin.
    pub margin: f32,
    /// Rotation ([`rotation_components`] long): `[yaw_deg]` in 2-D,
    /// `[qw, qx, qy, qz]` in 3-D.
    pub rotation: &'a [f32],
    /// Velocity.
    pub velocity: &'a [f32],
}

impl SetFields<'_> {
    /// The rotation as the core takes it.
    pub fn rotation(&self) -> Rotation {
        match *self.rotation {
            [yaw_deg] => Rotation::Yaw(yaw_deg.to_radians()),
            [w, x, y, z] => Rotation::Quaternion([w, x, y, z]),
            _ => Rotation::None,
        }
    }
}

/// Splits a complete `OBSTACLE_SET` vector ([`set_components`] long).
pub fn set_fields(values: &[f32], dim: usize) -> SetFields<'_> {
    let r = 2 * dim + 1;
    let v = r + rotation_components(dim);
    SetFields {
        center: &values[..dim],
        semi_axes: &values[dim..2 * dim],
        margin: values[2 * dim],
        rotation: &values[r..v],
        velocity: &values[v..v + dim],
    }
}

/// Writes an `OBSTACLE_SET` vector from its fields (the host's side).
/// `out` must hold [`set_components`] components.
pub fn encode_set(f: &SetFields, out: &mut [f32]) {
    let d = f.center.len();
    let r = 2 * d + 1;
    let v = r + f.rotation.len();
    out[..d].copy_from_slice(f.center);
    out[d..2 * d].copy_from_slice(f.semi_axes);
    out[2 * d] = f.margin;
    out[r..v].copy_from_slice(f.rotation);
    out[v..v + d].copy_from_slice(f.velocity);
}

/// Parses `OBSTACLE_REMOVE`: the id, or [`REMOVE_ALL`].
pub fn decode_remove(data: &[u8]) -> Result<u8, FrameError> {
    if data.len() != REMOVE_LEN {
        return Err(FrameError::BadLength {
            message: Message::ObstacleRemove,
            found: data.len(),
            expected: REMOVE_LEN,
        });
    }
    let id = data[0];
    if id > MAX_OBSTACLE_ID && id != REMOVE_ALL {
        return Err(FrameError::ObstacleId { id });
    }
    Ok(id)
}

/// Reassembles one `OBSTACLE_SET` or `OBSTACLE_MOVE` message at a time
/// (the vector codec's [`Assembler`], keyed by message and obstacle id): a
/// message is complete when every part of one (message, id) has arrived,
/// in any order; a frame of another message or id abandons the pending
/// one.
#[derive(Clone, Debug, Default)]
pub struct ObstacleAssembler {
    inner: Assembler,
}

impl ObstacleAssembler {
    /// An empty assembler.
    pub const fn new() -> Self {
        Self {
            inner: Assembler::new(),
        }
    }

    /// Feeds one frame of `message` (set or move) with `layouts`; on
    /// completion, `complete` is the obstacle id and [`Self::values`] the
    /// message's components. Errors leave the pending message untouched.
    pub fn push(
        &mut self,
        layouts: &ObstacleLayouts,
        message: Message,
        data: &[u8],
    ) -> Result<PushOutcome, FrameError> {
        let Some(layout) = layouts.of(message) else {
            return Err(FrameError::WrongDirection { message });
        };
        let (id, _) = layout.decode_header(message, data)?;
        if id > MAX_OBSTACLE_ID {
            return Err(FrameError::ObstacleId { id });
        }
        self.inner.push_message(layout, message, data)
    }

    /// The message and obstacle id of the pending incomplete message.
    pub fn pending(&self) -> Option<(Message, u8)> {
        self.inner.pending()
    }

    /// The components of the last completed message of `layout`.
    pub fn values(&self, layout: &Layout) -> &[f32] {
        self.inner.values(layout)
    }

    /// Drops a pending incomplete message; whether there was one.
    pub fn abandon(&mut self) -> bool {
        self.inner.abandon()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::vector::MAX_FRAME_LEN;

    fn frames(layout: &Layout, id: u8, values: &[f32]) -> std::vec::Vec<std::vec::Vec<u8>> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        (0..layout.parts())
            .map(|p| layout.encode(id, p, values, &mut buf).unwrap().to_vec())
            .collect()
    }

    #[test]
    fn set_and_move_reassemble_in_any_order_on_both_buses() {
        for bus in [Bus::Classic, Bus::Fd] {
            for dim in [2, 3, 7, MAX_CAN_OBSTACLE_DIM] {
                let l = ObstacleLayouts::new(dim, bus).unwrap();
                let mut v = std::vec![0.0f32; set_components(dim)];
                let c: std::vec::Vec<f32> = (0..dim).map(|k| k as f32).collect();
                let r = std::vec![2.0f32; dim];
                let vel = std::vec![-1.5f32; dim];
                let rot: &[f32] = match dim {
                    2 => &[30.0],
                    3 => &[0.5, 0.5, 0.5, 0.5],
                    _ => &[],
                };
                let fields = SetFields {
                    center: &c,
                    semi_axes: &r,
                    margin: 0.5,
                    rotation: rot,
                    velocity: &vel,
                };
                encode_set(&fields, &mut v);
                let mut fs = frames(&l.set, 9, &v);
                fs.reverse();
                let mut a = ObstacleAssembler::new();
                let mut done = None;
                for f in &fs {
                    done = a.push(&l, Message::ObstacleSet, f).unwrap().complete;
                }
                assert_eq!(done, Some(9));
                assert_eq!(set_fields(a.values(&l.set), dim), fields);
                let mv: std::vec::Vec<f32> = (0..2 * dim).map(|k| k as f32 * 0.25).collect();
                for f in frames(&l.moves, 3, &mv) {
                    done = a.push(&l, Message::ObstacleMove, &f).unwrap().complete;
                }
                assert_eq!(done, Some(3));
                assert_eq!(a.values(&l.moves), &mv[..]);
            }
        }
        assert!(ObstacleLayouts::new(MAX_CAN_OBSTACLE_DIM + 1, Bus::Fd).is_none());
        assert!(ObstacleLayouts::new(0, Bus::Fd).is_none());
    }

    #[test]
    fn another_message_abandons_the_pending_one_and_bad_frames_are_errors() {
        let l = ObstacleLayouts::new(2, Bus::Classic).unwrap();
        let v = [1.0f32; 8];
        let set = frames(&l.set, 1, &v);
        let mut a = ObstacleAssembler::new();
        a.push(&l, Message::ObstacleSet, &set[0]).unwrap();
        // Another id: the pending SET of obstacle 1 is dropped.
        let other = frames(&l.set, 2, &v);
        assert!(
            a.push(&l, Message::ObstacleSet, &other[0])
                .unwrap()
                .abandoned
        );
        // A MOVE of the same id is another message, too.
        let mv = frames(&l.moves, 2, &[0.0; 4]);
        assert!(a.push(&l, Message::ObstacleMove, &mv[0]).unwrap().abandoned);
        assert!(a.abandon());
        let mut bad = set[0].clone();
        bad[0] = 16;
        assert_eq!(
            a.push(&l, Message::ObstacleSet, &bad),
            Err(FrameError::ObstacleId { id: 16 })
        );
        assert!(matches!(
            a.push(&l, Message::ObstacleSet, &set[0][..5]),
            Err(FrameError::BadLength { .. })
        ));
        let mut part = set[0].clone();
        part[1] = 8;
        assert!(matches!(
            a.push(&l, Message::ObstacleSet, &part),
            Err(FrameError::BadPart { .. })
        ));
        assert_eq!(decode_remove(&[3]), Ok(3));
        assert_eq!(decode_remove(&[REMOVE_ALL]), Ok(REMOVE_ALL));
        assert_eq!(decode_remove(&[16]), Err(FrameError::ObstacleId { id: 16 }));
        assert!(matches!(
            decode_remove(&[1, 2]),
            Err(FrameError::BadLength { .. })
        ));
    }
}
