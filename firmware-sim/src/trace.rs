//! candump log lines (`(seconds.micros) iface ID#DATA`, as `candump -l/-L`
//! writes and python-can's `CanutilsLogReader` reads): classic frames
//! `ID#DATA`, remote `ID#R`, FD `ID##<flags>DATA`, with or without a
//! trailing `R`/`T` direction mark. Parsing and formatting share one frame
//! type so `firmware-sim --replay` and the MCU image write identical bytes.

use core::fmt::{self, Write};

/// One frame of a trace.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TraceFrame {
    /// Timestamp, microseconds.
    pub ts_us: u64,
    /// Raw id.
    pub id: u32,
    /// 29-bit id (written with 8 hex digits).
    pub extended: bool,
    /// Remote transmission request.
    pub remote: bool,
    /// CAN FD frame, with its flags nibble.
    pub fd: Option<u8>,
    len: u8,
    data: [u8; 64],
}

/// Why a trace line could not be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TraceError {
    /// No `(seconds.micros)` timestamp.
    Timestamp,
    /// No interface name or frame field.
    Fields,
    /// The id is not hex or too long.
    Id,
    /// The data is not an even number of hex digits, or more than 64 bytes.
    Data,
}

impl fmt::Display for TraceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TraceError::Timestamp => "expected a `(seconds.micros)` timestamp",
            TraceError::Fields => "expected `(timestamp) iface ID#DATA`",
            TraceError::Id => "the CAN id is not 3 or 8 hex digits",
            TraceError::Data => "the data is not hex bytes (at most 64)",
        })
    }
}

fn hex_digit(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

fn parse_hex_u32(s: &str) -> Option<u32> {
    if s.is_empty() || s.len() > 8 {
        return None;
    }
    s.bytes()
        .try_fold(0u32, |acc, c| Some(acc << 4 | hex_digit(c)? as u32))
}

fn parse_timestamp(s: &str) -> Option<u64> {
    let inner = s.strip_prefix('(')?.strip_suffix(')')?;
    let (secs, frac) = inner.split_once('.')?;
    if frac.is_empty() || frac.len() > 9 || !frac.bytes().all(|c| c.is_ascii_digit()) {
        return None;
    }
    let secs: u64 = secs.parse().ok()?;
    let mut micros = 0u64;
    for (i, c) in frac
        .bytes()
        .chain(core::iter::repeat(b'0'))
        .take(6)
        .enumerate()
    {
        let _ = i;
        micros = micros * 10 + (c - b'0') as u64;
    }
    secs.checked_mul(1_000_000)?.checked_add(micros)
}

impl TraceFrame {
    /// A data frame (`fd`: the FD flags nibble, or `None` for classic).
    pub fn new(ts_us: u64, id: u32, extended: bool, fd: Option<u8>, bytes: &[u8]) -> Option<Self> {
        if bytes.len() > 64 || (fd.is_none() && bytes.len() > 8) {
            return None;
        }
        let mut data = [0u8; 64];
        data[..bytes.len()].copy_from_slice(bytes);
        Some(TraceFrame {
            ts_us,
            id,
            extended,
            remote: false,
            fd,
            len: bytes.len() as u8,
            data,
        })
    }

    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// Parses one line; `Ok(None)` for a blank line or a `#` comment.
    pub fn parse(line: &str) -> Result<Option<TraceFrame>, TraceError> {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            return Ok(None);
        }
        let mut fields = line.split_ascii_whitespace();
        let ts = parse_timestamp(fields.next().ok_or(TraceError::Timestamp)?)
            .ok_or(TraceError::Timestamp)?;
        let _iface = fields.next().ok_or(TraceError::Fields)?;
        let frame = fields.next().ok_or(TraceError::Fields)?;
        match fields.next() {
            None | Some("R") | Some("T") => {}
            Some(_) => return Err(TraceError::Fields),
        }
        let (id_text, rest) = frame.split_once('#').ok_or(TraceError::Fields)?;
        let id = parse_hex_u32(id_text).ok_or(TraceError::Id)?;
        let extended = id_text.len() > 3;
        if (!extended && id > 0x7FF) || id > 0x1FFF_FFFF {
            return Err(TraceError::Id);
        }
        let (fd, hex) = if let Some(fd_rest) = rest.strip_prefix('#') {
            let flags = fd_rest
                .bytes()
                .next()
                .and_then(hex_digit)
                .ok_or(TraceError::Data)?;
            (Some(flags), &fd_rest[1..])
        } else if rest.starts_with('R') {
            let mut f = TraceFrame::new(ts, id, extended, None, &[]).ok_or(TraceError::Data)?;
            f.remote = true;
            return Ok(Some(f));
        } else {
            (None, rest)
        };
        let hb = hex.as_bytes();
        if hb.len() % 2 != 0 || hb.len() / 2 > 64 {
            return Err(TraceError::Data);
        }
        let mut bytes = [0u8; 64];
        for (i, pair) in hb.chunks(2).enumerate() {
            bytes[i] = hex_digit(pair[0]).ok_or(TraceError::Data)? << 4
                | hex_digit(pair[1]).ok_or(TraceError::Data)?;
        }
        TraceFrame::new(ts, id, extended, fd, &bytes[..hb.len() / 2])
            .map(Some)
            .ok_or(TraceError::Data)
    }

    /// Writes the frame as one candump `-L` line (with `\n`).
    pub fn write_line<W: Write>(&self, w: &mut W, iface: &str) -> fmt::Result {
        write!(
            w,
            "({}.{:06}) {iface} ",
            self.ts_us / 1_000_000,
            self.ts_us % 1_000_000
        )?;
        if self.extended {
            write!(w, "{:08X}", self.id)?;
        } else {
            write!(w, "{:03X}", self.id)?;
        }
        if self.remote {
            return w.write_str("#R\n");
        }
        match self.fd {
            Some(flags) => write!(w, "##{:X}", flags & 0xF)?,
            None => w.write_char('#')?,
        }
        for b in self.data() {
            write!(w, "{b:02X}")?;
        }
        w.write_char('\n')
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_what_candump_and_python_can_write() {
        let f = TraceFrame::parse("(1797302004.779137) vcan0 121#0300000080BF")
            .unwrap()
            .unwrap();
        assert_eq!(
            (f.ts_us, f.id, f.extended, f.fd),
            (1_797_302_004_779_137, 0x121, false, None)
        );
        assert_eq!(f.data(), &[3, 0, 0, 0, 0x80, 0xBF]);
        let r = TraceFrame::parse("(1.5) can0 1FFFFFFF#R T")
            .unwrap()
            .unwrap();
        assert!(r.remote && r.extended && r.ts_us == 1_500_000);
        let fd = TraceFrame::parse("(0.000001) vcan0 122##1")
            .unwrap()
            .unwrap();
        assert_eq!((fd.fd, fd.data().len()), (Some(1), 0));
        let fd = TraceFrame::parse("(2.000000) vcan0 122##40011 R")
            .unwrap()
            .unwrap();
        assert_eq!((fd.fd, fd.data()), (Some(4), &[0x00, 0x11][..]));
        assert_eq!(TraceFrame::parse("  ").unwrap(), None);
        assert_eq!(TraceFrame::parse("# comment").unwrap(), None);
    }

    #[test]
    fn rejects_malformed_lines() {
        for (line, err) in [
            ("vcan0 121#00", TraceError::Timestamp),
            ("(1.0) vcan0", TraceError::Fields),
            ("(1.0) vcan0 121#00 X", TraceError::Fields),
            ("(1.0) vcan0 G21#00", TraceError::Id),
            ("(1.0) vcan0 921#00", TraceError::Id),
            ("(1.0) vcan0 121#0", TraceError::Data),
            ("(1.0) vcan0 121#000102030405060708", TraceError::Data),
        ] {
            assert_eq!(TraceFrame::parse(line), Err(err), "{line}");
        }
    }

    #[test]
    fn write_then_parse_round_trips() {
        let frames = [
            TraceFrame::new(12_000_345, 0x101, false, None, &[1, 2, 3]).unwrap(),
            TraceFrame::new(0, 0x1234_5678, true, None, &[]).unwrap(),
            TraceFrame::new(99, 0x7FF, false, Some(5), &[0xAB; 64]).unwrap(),
        ];
        for f in frames {
            let mut s = std::string::String::new();
            f.write_line(&mut s, "vcan0").unwrap();
            assert_eq!(TraceFrame::parse(&s).unwrap(), Some(f), "{s}");
        }
    }
}
