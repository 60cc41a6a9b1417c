//! The controller on a SocketCAN interface: boot from the flash image,
//! serve until stop/SIGTERM, reload on command.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use crate::service::ServiceManager;
use crate::socket::Driver;
use anyhow::{bail, Context, Result};
use firmware_sim::clock::SleepClock;
use firmware_sim::controller::{ComputeStats, Request, HISTOGRAM_BINS};
use firmware_sim::policy::BootSummary;
use firmware_sim::realtime::schedule_loop_thread;
use firmware_sim::replay::Replay;
use firmware_sim::trace::TraceFrame;
use firmware_sim::{
    announce_boot, run as run_loop, Clock, Config, Controller, Exit, ModelPolicy, Policy,
};
use ncds_embedded::blob::AlignedBytes;
use ncds_embedded::can::status::FaultCode;
use ncds_embedded::can::{Bus, StatusReport};
use ncds_embedded::Model;
use socketcan::{CanFdSocket, CanSocket};

/// [`SleepClock`]; each wait feeds the service manager's watchdog, if one
/// runs.
struct StdClock {
    clock: SleepClock,
    service: ServiceManager,
}

impl Clock for StdClock {
    fn now_ns(&mut self) -> u64 {
        self.clock.now_ns()
    }
    fn wait_until(&mut self, deadline_ns: u64) {
        self.service.loop_waits(Instant::now());
        self.clock.wait_until(deadline_ns);
    }
}

/// How the controller meets its bus: the options of the command line.
#[derive(Clone, Copy, Debug)]
pub struct BusSettings {
    /// Base id of the controller's 8-id block.
    pub base_id: u16,
    /// Loop rate, 1 to `MAX_RATE_HZ` (the command line's range).
    pub rate_hz: u32,
    /// No valid state for this long: hold with zero velocity; at least 1
    /// (the command line's range).
    pub timeout_ms: u32,
    /// Vectors as CAN FD frames.
    pub fd: bool,
    /// `SCHED_FIFO` priority of the loop, if one is asked for.
    pub rt_priority: Option<u8>,
}

impl BusSettings {
    fn bus(&self) -> Bus {
        if self.fd {
            Bus::Fd
        } else {
            Bus::Classic
        }
    }
}

/// Runs the controller on `iface` with the flash image `image` until
/// stop or SIGTERM; returns the exit code.
pub fn run(iface: &str, image: &Path, a: &BusSettings) -> Result<i32> {
    let scheduling = schedule_loop_thread(a.rt_priority)?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("cannot install signal handler")?;
    }
    let cfg = Config {
        period_ns: 1_000_000_000 / a.rate_hz as u64,
        timeout_ns: a.timeout_ms as u64 * 1_000_000,
        ..Config::new(a.base_id, a.bus())
    };
    let service = ServiceManager::from_env();
    eprintln!(
        "firmware-sim: {iface}, base id {:#x}, {} Hz, timeout {} ms, {}; {scheduling}{}",
        a.base_id,
        a.rate_hz,
        a.timeout_ms,
        if a.fd { "CAN FD" } else { "classic CAN" },
        match service.watchdog_timeout() {
            Some(t) => format!("; service watchdog {} ms", t.as_millis()),
            None => String::new(),
        }
    );
    if a.fd {
        let mut sock = Driver::<CanFdSocket>::open(iface, a.base_id)
            .with_context(|| format!("{iface}: cannot open CAN FD socket"))?;
        serve(&mut sock, image, cfg, service, &stop)
    } else {
        let mut sock = Driver::<CanSocket>::open(iface, a.base_id)
            .with_context(|| format!("{iface}: cannot open CAN socket"))?;
        serve(&mut sock, image, cfg, service, &stop)
    }
}

/// The policy the host binary runs: the blob's model on a scratch buffer
/// sized from it (the host's capacity is the format's maxima).
type HostPolicy<'m> = ModelPolicy<'m, Vec<f32>>;

/// What the firmware does once the flash image is judged: run the
/// controller with the model (`Ok`) or in `fault` with the defect's code
/// (`Err`).
trait Booted {
    type Out;
    fn start(&mut self, image: Result<HostPolicy<'_>, u8>) -> Self::Out;
}

/// Reads and validates the flash image like firmware at boot, says on
/// stderr what it found, and starts `next` with the model or the fault.
fn boot<B: Booted>(image: &Path, next: &mut B) -> B::Out {
    let shown = image.display();
    let raw = match std::fs::read(image) {
        Ok(raw) => raw,
        Err(e) => {
            eprintln!(
                "firmware-sim: flash image {shown}: cannot read: {e}; refusing to run, state fault"
            );
            return next.start(Err(FaultCode::IMAGE_UNREADABLE));
        }
    };
    let bytes = AlignedBytes::new(&raw);
    let loaded = Model::from_blob(bytes.as_bytes()).and_then(ModelPolicy::on_heap);
    match loaded {
        Ok(policy) => {
            eprintln!(
                "firmware-sim: flash image {shown}: valid, {}",
                BootSummary(policy.model())
            );
            next.start(Ok(policy))
        }
        Err(e) => {
            eprintln!(
                "firmware-sim: flash image {shown}: {e}; refusing it, state fault (detail {})",
                e.code()
            );
            next.start(Err(e.code()))
        }
    }
}

/// The controller on a bus until stop, signal or reload; counters carry
/// over a reload.
struct Serve<'a, C> {
    can: &'a mut C,
    clock: StdClock,
    cfg: Config,
    previous: Option<StatusReport>,
    stop: &'a AtomicBool,
}

impl<C: embedded_can::nb::Can> Booted for Serve<'_, C> {
    type Out = Exit;
    fn start(&mut self, image: Result<HostPolicy<'_>, u8>) -> Exit {
        let status = match &image {
            Ok(policy) => format!("serving, {}", BootSummary(policy.model())),
            Err(code) => format!("fault: the flash image is refused (detail {code})"),
        };
        self.clock.service.ready(&status);
        let mut ctl = Controller::new(self.cfg, image, self.previous.as_ref());
        let stop = self.stop;
        let exit = run_loop(self.can, &mut self.clock, &mut ctl, || {
            stop.load(Ordering::Relaxed)
        });
        self.previous = Some(*ctl.report());
        summary(ctl.report(), ctl.stats());
        exit
    }
}

fn serve<C: embedded_can::nb::Can>(
    can: &mut C,
    image: &Path,
    cfg: Config,
    service: ServiceManager,
    stop: &AtomicBool,
) -> Result<i32> {
    let mut s = Serve {
        can,
        clock: StdClock {
            clock: SleepClock::starting_at(Instant::now()),
            service,
        },
        cfg,
        previous: None,
        stop,
    };
    loop {
        announce_boot(s.can, cfg.base, s.previous.as_ref());
        let exit = boot(image, &mut s);
        match exit {
            Exit::Reload => {
                eprintln!("firmware-sim: reload commanded");
                s.clock.service.reloading();
            }
            Exit::Stop | Exit::Shutdown => {
                let why = if exit == Exit::Stop {
                    "stop commanded"
                } else {
                    "signal"
                };
                eprintln!("firmware-sim: {why}, exiting");
                s.clock.service.stopping(why);
                return Ok(0);
            }
        }
    }
}

/// A histogram quantile as text: `<= N us`, or `> N us` in the overflow bin.
fn quantile(s: &ComputeStats, q: f64) -> String {
    let us = s.quantile_us(q);
    if us as usize >= HISTOGRAM_BINS {
        format!("> {} us", HISTOGRAM_BINS - 1)
    } else {
        format!("<= {us} us")
    }
}

fn summary(r: &StatusReport, s: &ComputeStats) {
    let mean = if s.count > 0 {
        s.total_ns as f64 / s.count as f64 / 1000.0
    } else {
        0.0
    };
    eprintln!(
        "firmware-sim: answered {} states; compute mean {mean:.1} us, p50 {}, p99 {}, max {:.1} us",
        s.count,
        quantile(s, 0.5),
        quantile(s, 0.99),
        s.max_ns as f64 / 1000.0
    );
    eprintln!("firmware-sim: counters {}", r.counters);
}

/// Interface name written into replay output lines.
pub const REPLAY_IFACE: &str = "can0";

/// `--replay TRACE -o OUT`: the loop lock-step on a candump trace; the
/// frames it sends are written to `out` as a candump log.
pub fn replay(trace: &Path, out: &Path, image: &Path, a: &BusSettings) -> Result<i32> {
    ncds_output::check_writable(out)?;
    let text = std::fs::read_to_string(trace)
        .with_context(|| format!("{}: cannot read", trace.display()))?;
    let mut frames = Vec::new();
    for (i, line) in text.lines().enumerate() {
        match TraceFrame::parse(line) {
            Ok(Some(f)) => frames.push(f),
            Ok(None) => {}
            Err(e) => bail!("{}: line {}: {e}", trace.display(), i + 1),
        }
    }
    let cfg = Config {
        timeout_ns: a.timeout_ms as u64 * 1_000_000,
        ..Config::new(a.base_id, a.bus())
    };
    let mut session = ReplaySession {
        cfg,
        frames: &frames,
        output: String::new(),
    };
    let code = boot(image, &mut session)?;
    ncds_output::write_atomic(out, session.output.as_bytes())?;
    Ok(code)
}

/// The controller lock-step on a trace; exit code 0 with a model, 3 in fault.
struct ReplaySession<'a> {
    cfg: Config,
    frames: &'a [TraceFrame],
    output: String,
}

impl Booted for ReplaySession<'_> {
    type Out = Result<i32>;
    fn start(&mut self, image: Result<HostPolicy<'_>, u8>) -> Result<i32> {
        let code = if image.is_ok() { 0 } else { 3 };
        replay_frames(self.cfg, image, self.frames, &mut self.output)?;
        Ok(code)
    }
}

fn replay_frames<P: Policy>(
    cfg: Config,
    image: Result<P, u8>,
    frames: &[TraceFrame],
    out: &mut String,
) -> Result<()> {
    let mut r = Replay::new(Controller::new(cfg, image, None));
    for f in frames {
        if r.feed(f, out, REPLAY_IFACE)? == Request::Stop {
            break;
        }
    }
    r.finish(out, REPLAY_IFACE)?;
    summary(r.ctl.report(), r.ctl.stats());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replay_refuses_an_output_it_cannot_write_before_it_reads_anything() {
        let dir = std::env::temp_dir().join(format!("firmware-sim-replay-{}", std::process::id()));
        let out = dir.join("no-such-folder").join("out.log");
        let settings = BusSettings {
            base_id: 0x100,
            rate_hz: 1000,
            timeout_ms: 50,
            fd: false,
            rt_priority: None,
        };
        // Neither the trace nor the image exists: the output is named first.
        let e = replay(
            &dir.join("absent.log"),
            &out,
            &dir.join("absent.ncds"),
            &settings,
        )
        .unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.contains("no-such-folder/out.log: cannot create a temporary file beside it"),
            "{msg}"
        );
    }
}
