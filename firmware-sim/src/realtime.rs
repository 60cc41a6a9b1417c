//! How the loop's thread is scheduled on Linux: the timer slack always, and
//! with `--rt-priority N` a real-time priority and locked memory.
//!
//! A normal thread's sleeps may end up to its timer slack late (50 µs by
//! default), 5 % of a 1 kHz period; the loop asks for 1 ns. `--rt-priority
//! N` puts the thread under `SCHED_FIFO` at priority N, so no normal task
//! delays its wake-up, and locks the process's memory (`mlockall`), so no
//! page fault does; both need privileges (root, or `CAP_SYS_NICE` and
//! `CAP_IPC_LOCK`, or systemd's `LimitRTPRIO=` and `LimitMEMLOCK=`), and a
//! refusal stops the start with the reason rather than run without them.

use anyhow::{anyhow, Result};
use nix::errno::Errno;
use nix::sys::mman::{mlockall, MlockAllFlags};
use nix::sys::prctl;
use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy, ThreadPriority,
    ThreadPriorityValue, ThreadSchedulePolicy,
};

/// The timer slack the loop asks for, in ns (the kernel's least).
pub const TIMER_SLACK_NS: u64 = 1;

/// How the calling thread ends up scheduled, for the start-up line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scheduling {
    /// `SCHED_FIFO` priority, if one was asked for and granted.
    pub fifo_priority: Option<u8>,
    /// The timer slack in ns, if the kernel took [`TIMER_SLACK_NS`].
    pub timer_slack_ns: Option<u64>,
}

impl core::fmt::Display for Scheduling {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.fifo_priority {
            Some(p) => write!(f, "SCHED_FIFO priority {p}, memory locked")?,
            None => write!(f, "normal scheduling")?,
        }
        match self.timer_slack_ns {
            Some(ns) => write!(f, ", timer slack {ns} ns"),
            None => write!(f, ", the default timer slack"),
        }
    }
}

/// Schedules the calling thread for the loop: timer slack
/// [`TIMER_SLACK_NS`] (best effort: a kernel that refuses it leaves the
/// default, and the returned [`Scheduling`] says so), and with
/// `rt_priority` `SCHED_FIFO` at that priority (1 to 99) and all memory
/// locked, or an error naming what was refused and why.
pub fn schedule_loop_thread(rt_priority: Option<u8>) -> Result<Scheduling> {
    let timer_slack_ns = prctl::set_timerslack(TIMER_SLACK_NS as _)
        .ok()
        .map(|()| TIMER_SLACK_NS);
    let Some(priority) = rt_priority else {
        return Ok(Scheduling {
            fifo_priority: None,
            timer_slack_ns,
        });
    };
    let value = ThreadPriorityValue::try_from(priority)
        .map_err(|e| anyhow!("--rt-priority {priority}: {e}"))?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| {
        anyhow!(
            "--rt-priority {priority}: SCHED_FIFO refused ({e:?}); it needs root, \
             CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {priority} (systemd: LimitRTPRIO={priority})"
        )
    })?;
    mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).map_err(|e: Errno| {
        anyhow!(
            "--rt-priority {priority}: cannot lock memory (mlockall: {e}); it needs root, \
             CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK (systemd: LimitMEMLOCK=infinity)"
        )
    })?;
    Ok(Scheduling {
        fifo_priority: Some(priority),
        timer_slack_ns,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_timer_slack_is_taken_and_read_back() {
        // On a thread of its own: the test harness's threads keep theirs.
        std::thread::spawn(|| {
            let s = schedule_loop_thread(None).unwrap();
            assert_eq!(s.fifo_priority, None);
            assert_eq!(s.timer_slack_ns, Some(TIMER_SLACK_NS));
            assert_eq!(prctl::get_timerslack().unwrap() as u64, TIMER_SLACK_NS);
            assert_eq!(s.to_string(), "normal scheduling, timer slack 1 ns");
        })
        .join()
        .unwrap();
    }

    #[test]
    fn a_priority_outside_1_to_99_is_refused_before_any_system_call() {
        std::thread::spawn(|| {
            let e = schedule_loop_thread(Some(100)).unwrap_err().to_string();
            assert!(e.starts_with("--rt-priority 100:"), "{e}");
        })
        .join()
        .unwrap();
    }
}
