//! What the loop examples share: their flags, a state as a host sends it,
//! and the CPU time the loop's thread takes.
// Each example compiles this module on its own and uses a part of it.
#![allow(dead_code)]

use std::time::Duration;

use embedded_can::{Frame, StandardId};
use firmware_sim::loopback::LoopFrame;
use firmware_sim::Policy;
use ncds_embedded::can::{Layout, Message};
use nix::time::{clock_gettime, ClockId};

/// The value after `name` among `args`, if it is given.
pub fn flag<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

/// The middle of `policy`'s bounds: a state inside them.
pub fn middle(policy: &impl Policy) -> Vec<f32> {
    let (lo, hi) = policy.bounds();
    lo.iter().zip(hi).map(|(a, b)| 0.5 * (a + b)).collect()
}

/// The `STATE` frames of `x` with sequence number `seq`, to the controller
/// at base id `base`.
pub fn state_frames<'a>(
    layout: &'a Layout,
    base: u16,
    seq: u8,
    x: &'a [f32],
) -> impl Iterator<Item = LoopFrame> + 'a {
    let id = StandardId::new(Message::State.id(base)).expect("id");
    (0..layout.parts()).map(move |p| {
        let mut buf = [0u8; 64];
        let data = layout.encode(seq, p, x, &mut buf).expect("part");
        LoopFrame::new(id, data).expect("frame")
    })
}

/// CPU time the calling thread has taken.
pub fn thread_cpu() -> Duration {
    let t = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).expect("thread CPU clock");
    Duration::new(t.tv_sec() as u64, t.tv_nsec() as u32)
}
