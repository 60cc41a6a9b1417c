//! What the loop examples share: the loop on real time, and the CPU time
//! its thread takes.

use std::time::{Duration, Instant};

use firmware_sim::Clock;
use nix::time::{clock_gettime, ClockId};

/// `Instant` and `thread::sleep`, as `firmware-sim`'s loop waits.
pub struct Wall(pub Instant);

impl Clock for Wall {
    fn now_ns(&mut self) -> u64 {
        self.0.elapsed().as_nanos() as u64
    }
    fn wait_until(&mut self, deadline_ns: u64) {
        let now = self.now_ns();
        if deadline_ns > now {
            std::thread::sleep(Duration::from_nanos(deadline_ns - now));
        }
    }
}

/// CPU time the calling thread has taken.
pub fn thread_cpu() -> Duration {
    let t = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).expect("thread CPU clock");
    Duration::new(t.tv_sec() as u64, t.tv_nsec() as u32)
}
