//! Working memory for one evaluation, owned by the caller.
//!
//! A model's evaluation needs scratch whose size depends on the blob (its
//! dimension, widths and layers), so it is not a type parameter: the caller
//! passes a slice at least [`crate::Model::scratch_len`] long: a `Vec` on
//! the host, a static buffer on a microcontroller (its length is that
//! build's capacity). Each step of the evaluation cuts what it needs off the
//! front with [`take`] and hands the rest on.

/// Cuts the first `n` scalars off `rest` and returns them.
///
/// Panics if `rest` is shorter than `n`: the model checks the whole
/// scratch against [`crate::Model::scratch_len`] before it starts, and the
/// tests run every kind with scratch of exactly that length.
#[inline(always)]
pub fn take<'s, T>(rest: &mut &'s mut [T], n: usize) -> &'s mut [T] {
    let (head, tail) = core::mem::take(rest).split_at_mut(n);
    *rest = tail;
    head
}
