//! A reader for the subset of MATLAB MAT v5 files the LASA data uses:
//! compressed elements, numeric arrays, cell arrays and structs.

use anyhow::{bail, Context, Result};
use std::io::Read;

/// A decoded MAT variable.
#[derive(Clone, Debug)]
pub enum MatValue {
    /// A numeric array (converted to `f64`), column-major.
    Numeric {
        /// Dimensions.
        dims: Vec<usize>,
        /// Real part, column-major.
        data: Vec<f64>,
    },
    /// A cell array, column-major.
    Cell(Vec<MatValue>),
    /// A struct array: field names and, per element, the field values.
    Struct {
        /// Field names.
        fields: Vec<String>,
        /// Elements (column-major), each with one value per field.
        elems: Vec<Vec<MatValue>>,
    },
    /// Anything else (char arrays, sparse, objects): kept only as a marker.
    Unsupported(u8),
}

impl MatValue {
    /// Field `name` of struct element `i`.
    pub fn field(&self, i: usize, name: &str) -> Option<&MatValue> {
        match self {
            MatValue::Struct { fields, elems } => {
                let k = fields.iter().position(|f| f == name)?;
                elems.get(i)?.get(k)
            }
            _ => None,
        }
    }
}

struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn u32(&mut self) -> Result<u32> {
        let s = self
            .b
            .get(self.at..self.at + 4)
            .context("unexpected end of MAT data")?;
        self.at += 4;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn bytes(&mut self, n: usize) -> Result<&'a [u8]> {
        let s = self
            .b
            .get(self.at..self.at + n)
            .context("unexpected end of MAT data")?;
        self.at += n;
        Ok(s)
    }
    /// One data element: `(type, payload)`, advancing past its padding.
    fn element(&mut self) -> Result<(u32, &'a [u8])> {
        let first = self.u32()?;
        if first >> 16 != 0 {
            // Small data element: type and size packed, payload in 4 bytes.
            let (ty, n) = (first & 0xffff, (first >> 16) as usize);
            let s = self.bytes(4)?;
            return Ok((ty, &s[..n.min(4)]));
        }
        let n = self.u32()? as usize;
        let data = self.bytes(n)?;
        if first != 15 {
            let pad = (8 - n % 8) % 8;
            self.at = (self.at + pad).min(self.b.len());
        }
        Ok((first, data))
    }
    /// A matrix nested in a cell or struct (`what` names it in errors); an
    /// empty one reads as an empty cell.
    fn nested_matrix(&mut self, what: &str) -> Result<MatValue> {
        let (ty, p) = self.element()?;
        if ty != 14 {
            bail!("{what} is not a matrix (type {ty})");
        }
        if p.is_empty() {
            Ok(MatValue::Cell(vec![]))
        } else {
            Ok(matrix(p)?.1)
        }
    }
}

fn numeric(ty: u32, d: &[u8]) -> Result<Vec<f64>> {
    macro_rules! conv {
        ($t:ty, $n:expr) => {
            d.chunks_exact($n)
                .map(|c| <$t>::from_le_bytes(c.try_into().expect("chunk")) as f64)
                .collect()
        };
    }
    Ok(match ty {
        1 => d.iter().map(|&x| x as i8 as f64).collect(),
        2 => d.iter().map(|&x| x as f64).collect(),
        3 => conv!(i16, 2),
        4 => conv!(u16, 2),
        5 => conv!(i32, 4),
        6 => conv!(u32, 4),
        7 => conv!(f32, 4),
        9 => conv!(f64, 8),
        12 => conv!(i64, 8),
        13 => conv!(u64, 8),
        _ => bail!("unsupported MAT numeric type {ty}"),
    })
}

fn matrix(payload: &[u8]) -> Result<(String, MatValue)> {
    let mut c = Cursor { b: payload, at: 0 };
    let (_, flags) = c.element()?;
    let class = *flags.first().context("missing array flags")?;
    let (_, dims_raw) = c.element()?;
    let dims: Vec<usize> = numeric(5, dims_raw)?
        .into_iter()
        .map(|x| x as usize)
        .collect();
    let (_, name) = c.element()?;
    let name = String::from_utf8_lossy(name).into_owned();
    let count: usize = dims.iter().product();
    let value = match class {
        1 => {
            let mut items = Vec::with_capacity(count);
            for _ in 0..count {
                items.push(c.nested_matrix("cell element")?);
            }
            MatValue::Cell(items)
        }
        2 => {
            let (_, len_raw) = c.element()?;
            let len = *numeric(5, len_raw)?
                .first()
                .context("missing field name length")? as usize;
            let (_, names) = c.element()?;
            let fields: Vec<String> = names
                .chunks(len.max(1))
                .map(|s| {
                    String::from_utf8_lossy(s)
                        .trim_end_matches('\0')
                        .to_string()
                })
                .filter(|s| !s.is_empty())
                .collect();
            let mut elems = Vec::with_capacity(count);
            for _ in 0..count {
                let mut vals = Vec::with_capacity(fields.len());
                for _ in 0..fields.len() {
                    vals.push(c.nested_matrix("struct field")?);
                }
                elems.push(vals);
            }
            MatValue::Struct { fields, elems }
        }
        6..=15 => {
            let (ty, re) = c.element()?;
            MatValue::Numeric {
                dims,
                data: numeric(ty, re)?,
            }
        }
        other => MatValue::Unsupported(other),
    };
    Ok((name, value))
}

/// Reads all top-level variables of a MAT v5 file's bytes.
pub fn read_mat(bytes: &[u8]) -> Result<Vec<(String, MatValue)>> {
    if bytes.len() < 128 || !bytes.starts_with(b"MATLAB 5.0 MAT-file") {
        bail!("not a MAT v5 file (missing the 128-byte 'MATLAB 5.0 MAT-file' header)");
    }
    if &bytes[126..128] != b"IM" {
        bail!("big-endian MAT files are not supported");
    }
    let mut c = Cursor { b: bytes, at: 128 };
    let mut out = Vec::new();
    while c.at + 8 <= bytes.len() {
        let (ty, payload) = c.element()?;
        let (ty, inner) = if ty == 15 {
            let mut z = flate2::read::ZlibDecoder::new(payload);
            let mut buf = Vec::new();
            z.read_to_end(&mut buf)
                .context("corrupt compressed MAT element")?;
            let mut ic = Cursor { b: &buf, at: 0 };
            let (t, p) = ic.element()?;
            (t, p.to_vec())
        } else {
            (ty, payload.to_vec())
        };
        if ty == 14 {
            out.push(matrix(&inner)?);
        }
    }
    Ok(out)
}
