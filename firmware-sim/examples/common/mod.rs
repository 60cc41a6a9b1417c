//! What the loop examples share: the CPU time the loop's thread takes.

use std::time::Duration;

use nix::time::{clock_gettime, ClockId};

/// CPU time the calling thread has taken.
pub fn thread_cpu() -> Duration {
    let t = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).expect("thread CPU clock");
    Duration::new(t.tv_sec() as u64, t.tv_nsec() as u32)
}
