//! The STATUS frame (controller → host): a heartbeat of six 8-byte pages,
//! multiplexed by the first byte, carrying the controller's state, the model
//! id (the blob's payload CRC-32), the error counters and the obstacle
//! table. Counters are `u16`
//! on the wire and wrap at 65 536, but for the `u8` count of non-finite
//! outputs, which saturates at 255.

use super::{FrameError, Message};

/// Data length of every STATUS page.
pub const STATUS_LEN: usize = 8;
/// Number of STATUS pages.
pub const STATUS_PAGES: u8 = 6;

/// The controller's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerState {
    /// Validating the flash image.
    Booting = 0,
    /// Answering states with `f(x)`.
    Running = 1,
    /// Answering with zero velocity (commanded) or waiting for fresh states.
    Holding = 2,
    /// No valid model: answers nothing, waits for `reload` or `stop`.
    Fault = 3,
}

impl ControllerState {
    /// All states, in code order.
    pub const ALL: [ControllerState; 4] = [
        ControllerState::Booting,
        ControllerState::Running,
        ControllerState::Holding,
        ControllerState::Fault,
    ];

    /// The state's name in the DBC's value table.
    pub fn name(self) -> &'static str {
        match self {
            ControllerState::Booting => "booting",
            ControllerState::Running => "running",
            ControllerState::Holding => "holding",
            ControllerState::Fault => "fault",
        }
    }
}

/// `detail` byte of page 0: why the controller is in its state. In `fault`
/// it is instead the image defect's [`BlobError::code`](crate::BlobError::code)
/// (or [`FaultCode::IMAGE_UNREADABLE`]).
pub struct FaultCode;

impl FaultCode {
    /// Nothing to report.
    pub const NONE: u8 = 0;
    /// Holding because the host commanded it.
    pub const HOLD_COMMANDED: u8 = 1;
    /// Holding because no fresh valid state arrived within the timeout.
    pub const HOLD_STALE: u8 = 2;
    /// Fault: the image could not be read at all (missing file, I/O error).
    pub const IMAGE_UNREADABLE: u8 = 100;
    /// Fault: the image is valid but has a dimension this build does not serve.
    pub const IMAGE_UNSUPPORTED_DIM: u8 = 101;
}

/// Error counters, each counting events since boot (wrapping, but for
/// `non_finite_output`, which saturates).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames in the block rejected by the codec (length, part, reserved id,
    /// remote/extended, unknown command, wrong direction).
    pub bad_frames: u16,
    /// STATE vectors abandoned with parts missing.
    pub incomplete_vectors: u16,
    /// `seq` values skipped between consecutive complete STATE vectors.
    pub sequence_gaps: u16,
    /// Answers whose computed velocity had a NaN or infinite component
    /// (the model's or the modulation's arithmetic overflowed, as a valid
    /// blob of extreme weights or scale can make it), sent as zeros
    /// instead. A `u8` in page 2's first byte that saturates at 255
    /// rather than wrap: any count says the model is not fit to run.
    pub non_finite_output: u8,
    /// Times the controller went to `holding` for lack of fresh states.
    pub stale_input: u16,
    /// Complete states rejected for a NaN or infinite component.
    pub non_finite_input: u16,
    /// Complete finite states rejected for leaving the model's bounds.
    pub out_of_bounds_input: u16,
    /// Loop periods whose work ended after the next period's start.
    pub deadline_misses: u16,
    /// Accepted states not computed because a newer one completed before
    /// the loop got to them (overload: the newest state wins).
    pub overload_dropped: u16,
    /// Obstacle messages refused (table full, invalid description, unknown
    /// id, abandoned incomplete, no model): see [`ObstacleResult`].
    pub obstacle_refused: u16,
    /// Frames the controller queued and the driver did not send: refused
    /// with an error (on SocketCAN the interface down, the queue full),
    /// or still refused at the end of the loop period (a bus that takes
    /// nothing: no other node acknowledging, bus-off).
    pub tx_dropped: u16,
    /// Errors the driver reported instead of a received frame: CAN error
    /// frames (bus-off, error-passive, a missing acknowledgement, …) and,
    /// on SocketCAN, socket errors such as the interface going down.
    pub rx_errors: u16,
}

/// What the controller did with the last obstacle message (STATUS page 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObstacleResult {
    /// No obstacle message since boot.
    None = 0,
    /// Applied.
    Ok = 1,
    /// Refused: the table holds [`crate::obstacle::MAX_OBSTACLES`] already.
    Full = 2,
    /// Refused: the description is invalid (NaN, a semi-axis ≤ 0, a
    /// negative margin, a quaternion whose norm is more than 0.01 from 1).
    Invalid = 3,
    /// Refused: a move or remove of an id the table does not hold.
    UnknownId = 4,
    /// Refused: a message abandoned with parts missing.
    Incomplete = 5,
    /// Refused: no valid model (or one whose obstacles the messages do not
    /// carry: an obstacle dimension above 20).
    NoModel = 6,
}

impl ObstacleResult {
    /// All results, in code order.
    pub const ALL: [ObstacleResult; 7] = [
        ObstacleResult::None,
        ObstacleResult::Ok,
        ObstacleResult::Full,
        ObstacleResult::Invalid,
        ObstacleResult::UnknownId,
        ObstacleResult::Incomplete,
        ObstacleResult::NoModel,
    ];

    /// The result's name in the DBC's value table.
    pub fn name(self) -> &'static str {
        match self {
            ObstacleResult::None => "none",
            ObstacleResult::Ok => "ok",
            ObstacleResult::Full => "full",
            ObstacleResult::Invalid => "invalid",
            ObstacleResult::UnknownId => "unknown_id",
            ObstacleResult::Incomplete => "incomplete",
            ObstacleResult::NoModel => "no_model",
        }
    }
}

/// The obstacle table as STATUS lists it (page 5).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ObstacleStatus {
    /// Bit `k` set: obstacle id `k` is in the table.
    pub ids: u16,
    /// The last obstacle message's result ([`ObstacleResult`] code).
    pub result: u8,
    /// The id that message named ([`crate::can::obstacle::REMOVE_ALL`] for
    /// remove-all).
    pub result_id: u8,
}

impl core::fmt::Display for Counters {
    /// `name=value` pairs in the DBC's signal names and page order.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "bad_frames={} incomplete_vectors={} sequence_gaps={} non_finite_output={} stale_input={} non_finite_input={} out_of_bounds_input={} deadline_misses={} overload_dropped={} obstacle_refused={} tx_dropped={} rx_errors={}",
            self.bad_frames,
            self.incomplete_vectors,
            self.sequence_gaps,
            self.non_finite_output,
            self.stale_input,
            self.non_finite_input,
            self.out_of_bounds_input,
            self.deadline_misses,
            self.overload_dropped,
            self.obstacle_refused,
            self.tx_dropped,
            self.rx_errors
        )
    }
}

/// Everything STATUS reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StatusReport {
    /// Controller state.
    pub state: ControllerState,
    /// Reason code, see [`FaultCode`].
    pub detail: u8,
    /// Increments with every status burst (wrapping).
    pub heartbeat: u8,
    /// CRC-32 of the model's payload; 0 without a valid model.
    pub model_id: u32,
    /// Error counters.
    pub counters: Counters,
    /// Compute time of the last answered state, µs (saturating).
    pub compute_us_last: u16,
    /// Largest compute time since boot, µs (saturating).
    pub compute_us_max: u16,
    /// The obstacle table.
    pub obstacles: ObstacleStatus,
}

impl StatusReport {
    /// A booting controller with zeroed counters.
    pub const fn booting() -> Self {
        StatusReport {
            state: ControllerState::Booting,
            detail: FaultCode::NONE,
            heartbeat: 0,
            model_id: 0,
            counters: Counters {
                bad_frames: 0,
                incomplete_vectors: 0,
                sequence_gaps: 0,
                non_finite_output: 0,
                stale_input: 0,
                non_finite_input: 0,
                out_of_bounds_input: 0,
                deadline_misses: 0,
                overload_dropped: 0,
                obstacle_refused: 0,
                tx_dropped: 0,
                rx_errors: 0,
            },
            compute_us_last: 0,
            compute_us_max: 0,
            obstacles: ObstacleStatus {
                ids: 0,
                result: 0,
                result_id: 0,
            },
        }
    }

    /// Page `page` (0 … `STATUS_PAGES − 1`) of the report.
    pub fn encode_page(&self, page: u8) -> [u8; STATUS_LEN] {
        let c = &self.counters;
        let words = |a: u16, b: u16, d: u16| {
            let mut out = [page, 0, 0, 0, 0, 0, 0, 0];
            out[2..4].copy_from_slice(&a.to_le_bytes());
            out[4..6].copy_from_slice(&b.to_le_bytes());
            out[6..8].copy_from_slice(&d.to_le_bytes());
            out
        };
        match page {
            0 => {
                let mut out = [0, self.state as u8, self.detail, self.heartbeat, 0, 0, 0, 0];
                out[4..8].copy_from_slice(&self.model_id.to_le_bytes());
                out
            }
            1 => words(c.bad_frames, c.incomplete_vectors, c.sequence_gaps),
            2 => {
                let mut out = words(c.stale_input, c.non_finite_input, c.out_of_bounds_input);
                out[1] = c.non_finite_output;
                out
            }
            3 => words(c.deadline_misses, self.compute_us_last, self.compute_us_max),
            4 => words(c.overload_dropped, c.tx_dropped, c.rx_errors),
            _ => {
                let o = &self.obstacles;
                let mut out = [
                    page,
                    o.ids.count_ones() as u8,
                    0,
                    0,
                    0,
                    0,
                    o.result,
                    o.result_id,
                ];
                out[2..4].copy_from_slice(&o.ids.to_le_bytes());
                out[4..6].copy_from_slice(&c.obstacle_refused.to_le_bytes());
                out
            }
        }
    }

    /// Applies a received page to `self` (host side); returns the page index.
    pub fn decode_page(&mut self, data: &[u8]) -> Result<u8, FrameError> {
        if data.len() != STATUS_LEN {
            return Err(FrameError::BadLength {
                message: Message::Status,
                found: data.len(),
                expected: STATUS_LEN,
            });
        }
        let w = |i: usize| u16::from_le_bytes([data[i], data[i + 1]]);
        let c = &mut self.counters;
        match data[0] {
            0 => {
                self.state =
                    *ControllerState::ALL
                        .get(data[1] as usize)
                        .ok_or(FrameError::BadPart {
                            part: data[1],
                            parts: 4,
                        })?;
                self.detail = data[2];
                self.heartbeat = data[3];
                self.model_id = u32::from_le_bytes([data[4], data[5], data[6], data[7]]);
            }
            1 => (c.bad_frames, c.incomplete_vectors, c.sequence_gaps) = (w(2), w(4), w(6)),
            2 => {
                c.non_finite_output = data[1];
                (c.stale_input, c.non_finite_input, c.out_of_bounds_input) = (w(2), w(4), w(6));
            }
            3 => {
                (c.deadline_misses, self.compute_us_last, self.compute_us_max) = (w(2), w(4), w(6))
            }
            4 => (c.overload_dropped, c.tx_dropped, c.rx_errors) = (w(2), w(4), w(6)),
            5 => {
                self.obstacles.ids = w(2);
                c.obstacle_refused = w(4);
                self.obstacles.result = data[6];
                self.obstacles.result_id = data[7];
            }
            p => {
                return Err(FrameError::BadPart {
                    part: p,
                    parts: STATUS_PAGES,
                })
            }
        }
        Ok(data[0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_pages_round_trip() {
        let report = StatusReport {
            state: ControllerState::Holding,
            detail: FaultCode::HOLD_STALE,
            heartbeat: 77,
            model_id: 0xDEAD_BEEF,
            counters: Counters {
                bad_frames: 1,
                incomplete_vectors: 2,
                sequence_gaps: 65535,
                non_finite_output: 255,
                stale_input: 4,
                non_finite_input: 5,
                out_of_bounds_input: 6,
                deadline_misses: 7,
                overload_dropped: 10,
                obstacle_refused: 11,
                tx_dropped: 13,
                rx_errors: 14,
            },
            compute_us_last: 8,
            compute_us_max: 9,
            obstacles: ObstacleStatus {
                ids: 0b1000_0000_0010_0101,
                result: ObstacleResult::Full as u8,
                result_id: 12,
            },
        };
        let mut got = StatusReport::booting();
        for p in 0..STATUS_PAGES {
            assert_eq!(got.decode_page(&report.encode_page(p)), Ok(p));
        }
        assert_eq!(got, report);
        assert_eq!(report.encode_page(5)[1], 4, "page 5 counts the obstacles");
        assert_eq!(report.encode_page(2)[1], 255, "page 2's first byte");
        assert!(got
            .decode_page(&[STATUS_PAGES, 0, 0, 0, 0, 0, 0, 0])
            .is_err());
        assert!(got.decode_page(&[0, 9, 0, 0, 0, 0, 0, 0]).is_err());
        assert!(got.decode_page(&[0; 7]).is_err());
    }
}
