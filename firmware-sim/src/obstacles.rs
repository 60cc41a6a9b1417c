//! The controller's obstacle table, set at run time over CAN
//! (`OBSTACLE_SET`, `OBSTACLE_MOVE`, `OBSTACLE_REMOVE`), and the modulation
//! of every answer around it ([`ncds_embedded::obstacle`]).
//!
//! The table holds [`MAX_OBSTACLES`] obstacles under ids 0…15 in the
//! model's obstacle dimension (its state's, or the position for a pose
//! model). It starts empty at boot and at every reload. The controller does
//! not move obstacles itself: a moving obstacle's centre is what the host
//! last sent, and its velocity enters the modulation (`ẋ = G (f − ẋ_obs) +
//! ẋ_obs`).

use ncds_embedded::can::obstacle::{
    decode_remove, set_fields, ObstacleAssembler, ObstacleLayouts, REMOVE_ALL,
};
use ncds_embedded::can::status::{ObstacleResult, ObstacleStatus};
use ncds_embedded::can::{Bus, FrameError, Message};
use ncds_embedded::obstacle::{Obstacle, ObstacleError, ObstacleSet, MAX_OBSTACLES};

/// What one obstacle frame did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Outcome {
    /// The id of a pending message this frame abandoned (refused as
    /// [`ObstacleResult::Incomplete`]).
    pub abandoned: Option<u8>,
    /// The message this frame completed: its result and id.
    pub done: Option<(ObstacleResult, u8)>,
}

fn done(result: ObstacleResult, id: u8) -> Outcome {
    Outcome {
        abandoned: None,
        done: Some((result, id)),
    }
}

/// The obstacle table with its message assembly.
#[derive(Clone, Debug)]
pub struct ObstacleTable {
    set: ObstacleSet,
    layouts: Option<ObstacleLayouts>,
    assembler: ObstacleAssembler,
    /// Arrival of the first part of the pending message.
    pending_since_ns: Option<u64>,
}

impl ObstacleTable {
    /// An empty table for obstacles of dimension `dim` on `bus` (`None`:
    /// no model, or a dimension the messages cannot carry; every obstacle
    /// message is then refused with [`ObstacleResult::NoModel`]).
    /// Inlined like [`crate::Controller::new`], which it is built in.
    #[inline(always)]
    pub fn new(dim: Option<usize>, bus: Bus) -> Self {
        Self {
            set: ObstacleSet::new(),
            layouts: dim.and_then(|d| ObstacleLayouts::new(d, bus)),
            assembler: ObstacleAssembler::new(),
            pending_since_ns: None,
        }
    }

    /// The obstacles.
    pub fn obstacles(&self) -> &ObstacleSet {
        &self.set
    }

    /// The obstacle dimension, if obstacles can be set.
    pub fn dim(&self) -> Option<usize> {
        self.layouts.map(|l| l.dim())
    }

    /// The table as STATUS lists it, with the last result.
    pub fn status(&self, result: ObstacleResult, result_id: u8) -> ObstacleStatus {
        ObstacleStatus {
            ids: self.set.iter().fold(0u16, |m, (id, _)| m | 1 << id),
            result: result as u8,
            result_id,
        }
    }

    /// Handles one frame of an obstacle message received at `now_ns`.
    /// `Err`: a bad frame (length, part, id), counted by the caller.
    pub fn on_frame(
        &mut self,
        message: Message,
        data: &[u8],
        now_ns: u64,
    ) -> Result<Outcome, FrameError> {
        if message == Message::ObstacleRemove {
            let id = decode_remove(data)?;
            if self.layouts.is_none() {
                return Ok(done(ObstacleResult::NoModel, id));
            }
            if id == REMOVE_ALL {
                self.set.clear();
                return Ok(done(ObstacleResult::Ok, id));
            }
            let result = match self.set.remove(id) {
                Ok(()) => ObstacleResult::Ok,
                Err(_) => ObstacleResult::UnknownId,
            };
            return Ok(done(result, id));
        }
        let Some(layouts) = self.layouts else {
            return Ok(done(
                ObstacleResult::NoModel,
                data.first().copied().unwrap_or(0),
            ));
        };
        let before = self.assembler.pending();
        let pushed = self.assembler.push(&layouts, message, data)?;
        let mut outcome = Outcome {
            abandoned: pushed.abandoned.then(|| before.map_or(0, |(_, id)| id)),
            done: None,
        };
        if pushed.abandoned {
            self.pending_since_ns = None;
        }
        let Some(id) = pushed.complete else {
            self.pending_since_ns.get_or_insert(now_ns);
            return Ok(outcome);
        };
        self.pending_since_ns = None;
        let d = layouts.dim();
        let result = if message == Message::ObstacleSet {
            let f = set_fields(self.assembler.values(&layouts.set), d);
            match Obstacle::rotated(f.center, f.semi_axes, f.margin, f.velocity, f.rotation()) {
                Err(_) => ObstacleResult::Invalid,
                Ok(o) => match self.set.insert(id, o) {
                    Ok(()) => ObstacleResult::Ok,
                    Err(ObstacleError::Full) => ObstacleResult::Full,
                    Err(_) => ObstacleResult::Invalid,
                },
            }
        } else {
            let v = self.assembler.values(&layouts.moves);
            match self.set.set_motion(id, &v[..d], &v[d..]) {
                Ok(()) => ObstacleResult::Ok,
                Err(ObstacleError::Unknown) => ObstacleResult::UnknownId,
                Err(_) => ObstacleResult::Invalid,
            }
        };
        outcome.done = Some((result, id));
        Ok(outcome)
    }

    /// Drops a pending message whose first part arrived before
    /// `now_ns − expiry_ns`; the id it named, if it did.
    pub fn expire(&mut self, now_ns: u64, expiry_ns: u64) -> Option<u8> {
        if self
            .pending_since_ns
            .is_some_and(|t| now_ns.saturating_sub(t) > expiry_ns)
        {
            self.pending_since_ns = None;
            let id = self.assembler.pending().map(|(_, id)| id);
            self.assembler.abandon();
            return id;
        }
        None
    }

    /// Modulates `v` (the first obstacle-dimension components of an
    /// answer) at `x` around the obstacles; nothing without obstacles.
    pub fn modulate(&self, x: &[f32], v: &mut [f32]) {
        let Some(d) = self.dim() else { return };
        if self.set.is_empty() || x.len() < d || v.len() < d {
            return;
        }
        let mut out = [0.0f32; ncds_embedded::obstacle::MAX_OBSTACLE_DIM];
        if self.set.modulate(&x[..d], &v[..d], &mut out[..d]).is_ok() {
            v[..d].copy_from_slice(&out[..d]);
        }
    }
}

/// The table's capacity (the core's [`MAX_OBSTACLES`]).
pub const CAPACITY: usize = MAX_OBSTACLES;
