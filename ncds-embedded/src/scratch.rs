//! Working memory for one evaluation, owned by the caller.
//!
//! A model's evaluation needs scratch whose size depends on the blob (its
//! dimension, widths and layers), so it is not a type parameter: the caller
//! passes a slice at least [`crate::Model::scratch_len`] long: a `Vec` on
//! the host, a static buffer on a microcontroller (its length is that
//! build's capacity). Each step of the evaluation cuts what it needs off the
//! front with [`take`] and hands the rest on.

/// Every slice cut from scratch starts on a multiple of this many scalars
/// from the scratch's start, so a caller that aligns the start (the host
/// tools align it to 32 bytes) gets every 8-lane `f32` row aligned too.
pub const PAD: usize = 8;

/// Scalars [`take`] consumes for a slice of `n`: `n` rounded up to [`PAD`].
pub const fn padded(n: usize) -> usize {
    n.div_ceil(PAD) * PAD
}

/// Cuts the first [`padded`]`(n)` scalars off `rest` and returns the first
/// `n` of them.
///
/// Panics if `rest` is shorter than `n`: the model checks the whole
/// scratch against [`crate::Model::scratch_len`] before it starts, and the
/// tests run every kind with scratch of exactly that length.
#[inline(always)]
pub fn take<'s, T>(rest: &mut &'s mut [T], n: usize) -> &'s mut [T] {
    let (head, tail) = core::mem::take(rest).split_at_mut(padded(n));
    *rest = tail;
    &mut head[..n]
}

/// Bytes [`align_start`] aligns a scratch's start to: one AVX register.
pub const ALIGN_BYTES: usize = 32;

/// `buf` without the fewer than [`PAD`] leading scalars that put its start
/// off an [`ALIGN_BYTES`] boundary (`buf` itself when no such cut exists).
/// A caller that allocates [`PAD`] scalars more than it needs and passes
/// this on gets every 8-lane row of an evaluation on aligned addresses.
pub fn align_start<T>(buf: &mut [T]) -> &mut [T] {
    let off = buf.as_ptr().align_offset(ALIGN_BYTES);
    if off < PAD && off <= buf.len() {
        &mut buf[off..]
    } else {
        buf
    }
}
