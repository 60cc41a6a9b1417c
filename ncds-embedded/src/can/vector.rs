//! State and velocity vectors on the bus: one IEEE-754 `f32` per component,
//! little-endian, behind a 2-byte header (`seq`, `part`). Classic CAN carries
//! one component per frame (6 data bytes); CAN FD up to
//! [`FD_MAX_PER_FRAME`] per frame, split evenly over the parts, every frame of
//! a vector padded to the same valid FD length.

use core::ops::Range;

use super::{FrameError, Message};

/// Largest vector dimension the protocol carries.
pub const MAX_VECTOR_DIM: usize = 64;
/// Bytes before the first component: `seq` (u8), then `part` (u8).
pub const HEADER_LEN: usize = 2;
/// Components per CAN FD frame at most: `(64 − 2) / 4`.
pub const FD_MAX_PER_FRAME: usize = (64 - HEADER_LEN) / 4;
/// Largest frame payload (CAN FD).
pub const MAX_FRAME_LEN: usize = 64;

/// Which CAN flavour the vectors travel on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bus {
    /// Classic CAN: at most 8 data bytes.
    Classic,
    /// CAN FD: data lengths 0…8, 12, 16, 20, 24, 32, 48, 64.
    Fd,
}

/// The smallest valid CAN FD data length that holds `n` bytes.
pub fn fd_len(n: usize) -> Option<usize> {
    [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]
        .into_iter()
        .find(|&l| l >= n)
}

/// How a `dim`-vector is split into frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    dim: u8,
    bus: Bus,
    parts: u8,
    per_part: u8,
    frame_len: u8,
}

impl Layout {
    /// The layout of a `dim`-vector on `bus`; `None` unless `1 ≤ dim ≤ 64`.
    pub fn new(dim: usize, bus: Bus) -> Option<Self> {
        if dim == 0 || dim > MAX_VECTOR_DIM {
            return None;
        }
        let (parts, per_part, frame_len) = match bus {
            Bus::Classic => (dim, 1, HEADER_LEN + 4),
            Bus::Fd => {
                let parts = dim.div_ceil(FD_MAX_PER_FRAME);
                let per_part = dim.div_ceil(parts);
                (parts, per_part, fd_len(HEADER_LEN + 4 * per_part)?)
            }
        };
        Some(Layout {
            dim: dim as u8,
            bus,
            parts: parts as u8,
            per_part: per_part as u8,
            frame_len: frame_len as u8,
        })
    }

    /// Vector dimension.
    pub fn dim(&self) -> usize {
        self.dim as usize
    }
    /// The bus flavour.
    pub fn bus(&self) -> Bus {
        self.bus
    }
    /// Frames per vector.
    pub fn parts(&self) -> usize {
        self.parts as usize
    }
    /// Data length of every frame of a vector.
    pub fn frame_len(&self) -> usize {
        self.frame_len as usize
    }
    /// Components carried by `part` (0-based component indices).
    pub fn components(&self, part: usize) -> Range<usize> {
        let per = self.per_part as usize;
        let start = (part * per).min(self.dim());
        start..((part + 1) * per).min(self.dim())
    }

    /// Writes frame `part` of `values` with sequence number `seq` into `out`
    /// and returns its data. `values` must hold `dim` components and `part`
    /// be below [`parts`](Self::parts); anything else yields `None`.
    pub fn encode<'o>(
        &self,
        seq: u8,
        part: usize,
        values: &[f32],
        out: &'o mut [u8; MAX_FRAME_LEN],
    ) -> Option<&'o [u8]> {
        if part >= self.parts() || values.len() != self.dim() {
            return None;
        }
        let len = self.frame_len();
        out[..len].fill(0);
        out[0] = seq;
        out[1] = part as u8;
        for (slot, k) in self.components(part).enumerate() {
            let at = HEADER_LEN + 4 * slot;
            out[at..at + 4].copy_from_slice(&values[k].to_le_bytes());
        }
        Some(&out[..len])
    }

    /// Checks a received frame's length and part index; returns `(seq, part)`.
    pub fn decode_header(&self, message: Message, data: &[u8]) -> Result<(u8, u8), FrameError> {
        if data.len() != self.frame_len() {
            return Err(FrameError::BadLength {
                message,
                found: data.len(),
                expected: self.frame_len(),
            });
        }
        let (seq, part) = (data[0], data[1]);
        if part >= self.parts {
            return Err(FrameError::BadPart {
                part,
                parts: self.parts,
            });
        }
        Ok((seq, part))
    }

    /// Decodes the components of a frame (already checked by
    /// [`decode_header`](Self::decode_header)) into `values[components(part)]`.
    pub fn decode_components(&self, part: usize, data: &[u8], values: &mut [f32]) {
        for (slot, k) in self.components(part).enumerate() {
            let at = HEADER_LEN + 4 * slot;
            let mut b = [0u8; 4];
            b.copy_from_slice(&data[at..at + 4]);
            values[k] = f32::from_le_bytes(b);
        }
    }
}

/// What one received vector frame did to the assembly.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct PushOutcome {
    /// A vector of another `seq` was pending with parts missing and was
    /// dropped (one incomplete vector).
    pub abandoned: bool,
    /// This frame completed the vector with this `seq`.
    pub complete: Option<u8>,
}

/// Reassembles a vector from its parts: a vector is complete when every part
/// of one `seq` has arrived, in any order. A frame with another `seq` abandons
/// the pending vector. A repeated part of the pending `seq` overwrites.
#[derive(Clone, Debug)]
pub struct Assembler {
    /// The pending vector's `(message, seq)`: vectors of different
    /// messages are different vectors ([`Self::push_message`]).
    key: (Message, u8),
    have: u64,
    values: [f32; MAX_VECTOR_DIM],
}

impl Default for Assembler {
    fn default() -> Self {
        Self::new()
    }
}

impl Assembler {
    /// An empty assembler.
    pub const fn new() -> Self {
        Assembler {
            key: (Message::State, 0),
            have: 0,
            values: [0.0; MAX_VECTOR_DIM],
        }
    }

    /// Feeds one STATE frame. Errors leave the pending vector untouched.
    pub fn push(&mut self, layout: &Layout, data: &[u8]) -> Result<PushOutcome, FrameError> {
        self.push_message(layout, Message::State, data)
    }

    /// Feeds one frame of a vector of `message` laid out as `layout` (byte
    /// 0 its `seq`, or another key such as an obstacle id): a frame of
    /// another message or key abandons the pending vector. Errors leave it
    /// untouched.
    pub fn push_message(
        &mut self,
        layout: &Layout,
        message: Message,
        data: &[u8],
    ) -> Result<PushOutcome, FrameError> {
        let (seq, part) = layout.decode_header(message, data)?;
        let mut outcome = PushOutcome::default();
        if self.have != 0 && (message, seq) != self.key {
            outcome.abandoned = true;
            self.have = 0;
        }
        self.key = (message, seq);
        layout.decode_components(part as usize, data, &mut self.values);
        self.have |= 1u64 << part;
        let full = if layout.parts() == 64 {
            u64::MAX
        } else {
            (1u64 << layout.parts()) - 1
        };
        if self.have == full {
            self.have = 0;
            outcome.complete = Some(seq);
        }
        Ok(outcome)
    }

    /// The message and key (`seq`) of the pending incomplete vector.
    pub fn pending(&self) -> Option<(Message, u8)> {
        (self.have != 0).then_some(self.key)
    }

    /// Drops a pending vector; returns whether one was pending.
    pub fn abandon(&mut self) -> bool {
        let pending = self.have != 0;
        self.have = 0;
        pending
    }

    /// The last assembled components (valid right after a completion).
    pub fn values(&self, layout: &Layout) -> &[f32] {
        &self.values[..layout.dim()]
    }
}

/// Counts `seq` values skipped between consecutive complete vectors: a jump
/// from `p` to `s` adds `(s − p − 1) mod 256`; a repeat (`s = p`) adds
/// nothing. 256 or more vectors lost in a row are undercounted by multiples
/// of 256 (the counter is 8 bits on the wire).
#[derive(Clone, Copy, Debug, Default)]
pub struct SeqTracker {
    last: Option<u8>,
}

impl SeqTracker {
    /// Records a complete vector; returns how many `seq` values it skipped.
    pub fn observe(&mut self, seq: u8) -> u16 {
        let gaps = match self.last {
            Some(p) if p != seq => seq.wrapping_sub(p).wrapping_sub(1) as u16,
            _ => 0,
        };
        self.last = Some(seq);
        gaps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(layout: &Layout, seq: u8, v: &[f32]) -> heapless::Vec<[u8; 64], 64> {
        let mut out = heapless::Vec::new();
        for p in 0..layout.parts() {
            let mut buf = [0u8; 64];
            let len = layout.encode(seq, p, v, &mut buf).unwrap().len();
            assert_eq!(len, layout.frame_len());
            out.push(buf).unwrap();
        }
        out
    }

    #[test]
    fn layouts_match_the_spec_table() {
        let classic = Layout::new(7, Bus::Classic).unwrap();
        assert_eq!((classic.parts(), classic.frame_len()), (7, 6));
        for (dim, parts, len) in [(2, 1, 12), (3, 1, 16), (7, 1, 32), (8, 1, 48), (44, 3, 64)] {
            let l = Layout::new(dim, Bus::Fd).unwrap();
            assert_eq!((l.parts(), l.frame_len()), (parts, len), "dim {dim}");
            let covered: usize = (0..l.parts()).map(|p| l.components(p).len()).sum();
            assert_eq!(covered, dim);
        }
        assert!(Layout::new(0, Bus::Fd).is_none() && Layout::new(65, Bus::Classic).is_none());
        assert_eq!(Layout::new(64, Bus::Classic).unwrap().parts(), 64);
    }

    #[test]
    fn round_trip_in_any_part_order_is_bit_exact() {
        for bus in [Bus::Classic, Bus::Fd] {
            for dim in [1usize, 2, 3, 8, 16, 44, 64] {
                let layout = Layout::new(dim, bus).unwrap();
                let v: heapless::Vec<f32, 64> = (0..dim)
                    .map(|k| {
                        f32::from_bits(0x3f80_0001 + 977 * k as u32)
                            * if k % 2 == 0 { 1.0 } else { -1.0 }
                    })
                    .collect();
                let fr = frames(&layout, 200, &v);
                let mut asm = Assembler::new();
                for (i, p) in (0..layout.parts()).rev().enumerate() {
                    let out = asm.push(&layout, &fr[p][..layout.frame_len()]).unwrap();
                    assert!(!out.abandoned);
                    let last = i + 1 == layout.parts();
                    assert_eq!(out.complete, if last { Some(200) } else { None });
                }
                let got = asm.values(&layout);
                for k in 0..dim {
                    assert_eq!(got[k].to_bits(), v[k].to_bits());
                }
            }
        }
    }

    #[test]
    fn a_new_seq_abandons_the_incomplete_vector() {
        let layout = Layout::new(2, Bus::Classic).unwrap();
        let a = frames(&layout, 1, &[1.0, 2.0]);
        let b = frames(&layout, 2, &[3.0, 4.0]);
        let mut asm = Assembler::new();
        assert_eq!(
            asm.push(&layout, &a[0][..6]).unwrap(),
            PushOutcome::default()
        );
        let out = asm.push(&layout, &b[1][..6]).unwrap();
        assert!(out.abandoned && out.complete.is_none());
        let out = asm.push(&layout, &b[0][..6]).unwrap();
        assert_eq!(
            out,
            PushOutcome {
                abandoned: false,
                complete: Some(2)
            }
        );
        assert_eq!(asm.values(&layout), &[3.0, 4.0]);
        assert!(!asm.abandon());
    }

    #[test]
    fn bad_frames_are_errors_and_leave_assembly_alone() {
        let layout = Layout::new(2, Bus::Classic).unwrap();
        let a = frames(&layout, 9, &[1.0, 2.0]);
        let mut asm = Assembler::new();
        asm.push(&layout, &a[0][..6]).unwrap();
        assert_eq!(
            asm.push(&layout, &a[1][..5]),
            Err(FrameError::BadLength {
                message: Message::State,
                found: 5,
                expected: 6
            })
        );
        let mut bad = a[1];
        bad[1] = 2;
        assert_eq!(
            asm.push(&layout, &bad[..6]),
            Err(FrameError::BadPart { part: 2, parts: 2 })
        );
        assert_eq!(asm.push(&layout, &a[1][..6]).unwrap().complete, Some(9));
    }

    #[test]
    fn seq_gaps_are_counted_modulo_256() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(250), 0);
        assert_eq!(t.observe(251), 0);
        assert_eq!(t.observe(251), 0);
        assert_eq!(t.observe(253), 1);
        assert_eq!(t.observe(2), 4); // 254, 255, 0, 1
        assert_eq!(t.observe(1), 254);
    }

    #[test]
    fn fd_lengths() {
        assert_eq!(fd_len(9), Some(12));
        assert_eq!(fd_len(33), Some(48));
        assert_eq!(fd_len(64), Some(64));
        assert_eq!(fd_len(65), None);
    }
}
