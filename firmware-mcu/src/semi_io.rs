//! Line-wise file I/O over semihosting: the trace in, the sent frames out.

use core::ffi::CStr;

use semihosting::fs::File;
use semihosting::io::{Read, Write};

fn c_path(path: &str) -> Option<heapless::Vec<u8, 256>> {
    let mut v: heapless::Vec<u8, 256> = heapless::Vec::from_slice(path.as_bytes()).ok()?;
    v.push(0).ok()?;
    Some(v)
}

/// Reads a host file line by line through a fixed buffer.
pub struct LineReader {
    file: File,
    buf: [u8; 1024],
    start: usize,
    end: usize,
    eof: bool,
}

impl LineReader {
    /// Opens `path` on the host.
    pub fn open(path: &str) -> Option<Self> {
        let p = c_path(path)?;
        let file = File::open(CStr::from_bytes_with_nul(&p).ok()?).ok()?;
        Some(LineReader {
            file,
            buf: [0; 1024],
            start: 0,
            end: 0,
            eof: false,
        })
    }

    /// The next line without its `\n` (`None` at the end, or on a read
    /// error, or for a line longer than the buffer).
    pub fn next_line(&mut self) -> Option<&str> {
        loop {
            if let Some(i) = self.buf[self.start..self.end]
                .iter()
                .position(|&b| b == b'\n')
            {
                let line = self.start..self.start + i;
                self.start += i + 1;
                return core::str::from_utf8(&self.buf[line]).ok();
            }
            if self.eof {
                if self.start == self.end {
                    return None;
                }
                let line = self.start..self.end;
                self.start = self.end;
                return core::str::from_utf8(&self.buf[line]).ok();
            }
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
            if self.end == self.buf.len() {
                return None;
            }
            match self.file.read(&mut self.buf[self.end..]) {
                Ok(0) => self.eof = true,
                Ok(n) => self.end += n,
                Err(_) => return None,
            }
        }
    }
}

/// Buffers text and writes it to a host file.
pub struct LineWriter {
    file: File,
    buf: heapless::Vec<u8, 2048>,
    ok: bool,
}

impl LineWriter {
    /// Creates (truncates) `path` on the host.
    pub fn create(path: &str) -> Option<Self> {
        let p = c_path(path)?;
        let file = File::create(CStr::from_bytes_with_nul(&p).ok()?).ok()?;
        Some(LineWriter {
            file,
            buf: heapless::Vec::new(),
            ok: true,
        })
    }

    /// Writes out the buffer; `false` if any write failed.
    pub fn flush(&mut self) -> bool {
        if !self.buf.is_empty() {
            self.ok &= self.file.write_all(&self.buf).is_ok();
            self.buf.clear();
        }
        self.ok
    }
}

impl core::fmt::Write for LineWriter {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        for chunk in s.as_bytes().chunks(512) {
            if self.buf.len() + chunk.len() > self.buf.capacity() {
                self.flush();
            }
            self.buf
                .extend_from_slice(chunk)
                .map_err(|_| core::fmt::Error)?;
        }
        if self.ok {
            Ok(())
        } else {
            Err(core::fmt::Error)
        }
    }
}
