//! Command line of `firmware-sim` (names and flags are a contract):
//! `--can IFACE --image MODEL [--base-id ID] [--rate-hz N] [--timeout-ms N] [--fd] [--rt-priority N]`,
//! `--replay TRACE -o OUT --image MODEL [...]` and `dbc --image MODEL [--base-id ID] [--fd] -o FILE`.

use std::path::PathBuf;

use crate::sim::{self, BusSettings};
use firmware_sim::policy::POSE_STATE_LEN;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use ncds_embedded::blob::{AlignedBytes, Blob};
use ncds_embedded::can::dbc::{write_dbc, DbcSpec};
use ncds_embedded::can::ids::{valid_base, MAX_BASE_ID};
use ncds_embedded::can::{Bus, Layout};

/// The fastest loop `--rate-hz` accepts. At 10 kHz the smallest step
/// `scripts/bus_load.py` lists (D = 2 over CAN FD, 1 / 5 Mbit/s) already
/// needs 130 % of the bus, and classic CAN at 1 Mbit/s 460 %: a faster loop
/// could only spin and count deadline misses.
pub const MAX_RATE_HZ: u32 = 10_000;

#[derive(Parser, Debug)]
#[command(
    name = "firmware-sim",
    version,
    about = "NCDS controller firmware on SocketCAN"
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Write the DBC describing every frame for MODEL.
    Dbc(DbcArgs),
}

fn parse_id(s: &str) -> Result<u16, String> {
    let v = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => u16::from_str_radix(hex, 16),
        None => s.parse::<u16>(),
    }
    .map_err(|e| format!("`{s}` is not an id: {e}"))?;
    if !valid_base(v) {
        return Err(format!(
            "base id {v:#x} leaves no room for the 8-id block (max {MAX_BASE_ID:#x})"
        ));
    }
    Ok(v)
}

/// Arguments of the controller.
#[derive(Args, Debug)]
struct RunArgs {
    /// SocketCAN interface (e.g. vcan0, can0).
    #[arg(long = "can", value_name = "IFACE")]
    iface: Option<String>,
    /// The flash image (weight blob).
    #[arg(long, value_name = "MODEL")]
    image: Option<PathBuf>,
    /// Base CAN id (decimal or 0x-hex) of the controller's 8-id block.
    #[arg(long = "base-id", value_parser = parse_id, default_value = "0x100")]
    base_id: u16,
    /// Loop rate, 1 to 10 000 Hz (above that no CAN bus carries one answer per period).
    #[arg(
        long = "rate-hz",
        default_value_t = 1000,
        value_parser = clap::value_parser!(u32).range(1..=MAX_RATE_HZ as i64)
    )]
    rate_hz: u32,
    /// No valid state for this long → hold with zero velocity (at least 1 ms).
    #[arg(
        long = "timeout-ms",
        default_value_t = 50,
        value_parser = clap::value_parser!(u32).range(1..)
    )]
    timeout_ms: u32,
    /// Vectors as CAN FD frames (the interface must be FD-capable).
    #[arg(long)]
    fd: bool,
    /// Run the loop under SCHED_FIFO at this priority (1 to 99) with its
    /// memory locked; needs root, CAP_SYS_NICE and CAP_IPC_LOCK, or the
    /// matching limits, and refuses to start without them.
    #[arg(
        long = "rt-priority",
        value_name = "N",
        value_parser = clap::value_parser!(u8).range(1..=99),
        conflicts_with = "replay"
    )]
    rt_priority: Option<u8>,
    /// Run the loop lock-step on a candump trace instead of a bus.
    #[arg(long, value_name = "TRACE", conflicts_with = "iface")]
    replay: Option<PathBuf>,
    /// Where --replay writes the frames the controller sends (candump log).
    #[arg(short = 'o', value_name = "OUT", requires = "replay")]
    out: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct DbcArgs {
    /// The flash image (weight blob).
    #[arg(long, value_name = "MODEL")]
    image: PathBuf,
    /// Base CAN id (decimal or 0x-hex).
    #[arg(long = "base-id", value_parser = parse_id, default_value = "0x100")]
    base_id: u16,
    /// Describe CAN FD vectors.
    #[arg(long)]
    fd: bool,
    /// Output DBC file.
    #[arg(short = 'o', value_name = "FILE")]
    out: PathBuf,
}

/// Parses the command line and runs it; returns the exit code.
pub fn main() -> i32 {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Cmd::Dbc(a)) => dbc(&a),
        None => controller(&cli.run),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("firmware-sim: {e:#}");
            2
        }
    }
}

/// The controller on a bus or, with `--replay`, on a trace.
fn controller(a: &RunArgs) -> Result<i32> {
    let Some(image) = a.image.as_deref() else {
        bail!("--image MODEL is required");
    };
    let settings = BusSettings {
        base_id: a.base_id,
        rate_hz: a.rate_hz,
        timeout_ms: a.timeout_ms,
        fd: a.fd,
        rt_priority: a.rt_priority,
    };
    match (&a.replay, &a.out, &a.iface) {
        (Some(trace), Some(out), _) => sim::replay(trace, out, image, &settings),
        (Some(_), None, _) => bail!("--replay TRACE needs -o OUT"),
        (None, _, Some(iface)) => sim::run(iface, image, &settings),
        (None, _, None) => bail!("--can IFACE is required (or use the `dbc` subcommand)"),
    }
}

fn dbc(a: &DbcArgs) -> Result<i32> {
    let raw =
        std::fs::read(&a.image).with_context(|| format!("{}: cannot read", a.image.display()))?;
    let bytes = AlignedBytes::new(&raw);
    // Full validation of the payload, like the firmware does at boot.
    let header = Blob::parse(bytes.as_bytes())
        .with_context(|| a.image.display().to_string())?
        .header;
    let dim = header.dim as usize;
    let bus = if a.fd { Bus::Fd } else { Bus::Classic };
    let pose = header.pose.is_some();
    // A pose model's STATE is the pose (position bounds from the blob,
    // [-1, 1] per quaternion component); its VELOCITY the 6-D twist.
    let state_dim = if pose { POSE_STATE_LEN } else { dim };
    let (Some(layout), Some(velocity_layout)) =
        (Layout::new(state_dim, bus), Layout::new(dim, bus))
    else {
        bail!(
            "{}: dimension {dim} is outside the protocol's 1..=64",
            a.image.display()
        );
    };
    let (mut lo, mut hi) = (header.bounds_lo.to_vec(), header.bounds_hi.to_vec());
    if pose {
        let (plo, phi) = ncds_embedded::pose::pose_bounds(&lo, &hi);
        (lo, hi) = (plo.to_vec(), phi.to_vec());
    }
    let mut text = String::new();
    write_dbc(
        &mut text,
        &DbcSpec {
            base: a.base_id,
            layout,
            velocity_layout,
            pose,
            unit: &header.unit,
            lo: &lo,
            hi: &hi,
            model_id: header.payload_crc,
            obstacles: ncds_embedded::can::obstacle::ObstacleLayouts::new(
                if pose { 3 } else { dim },
                bus,
            ),
        },
    )?;
    ncds_output::write_atomic(&a.out, text.as_bytes())?;
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::error::ErrorKind;

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(["firmware-sim"].iter().chain(args))
    }

    /// A replay's arguments, before the flag under test.
    const REPLAY: [&str; 6] = ["--replay", "t.log", "-o", "o.log", "--image", "m.bin"];

    #[test]
    fn rate_and_timeout_take_their_defaults() {
        let cli = parse(&["--can", "vcan0", "--image", "m.bin"]).unwrap();
        assert_eq!((cli.run.rate_hz, cli.run.timeout_ms), (1000, 50));
    }

    #[test]
    fn rate_is_refused_outside_1_to_10_khz() {
        for bad in ["0", "10001", "1000000000"] {
            let e = parse(&["--can", "vcan0", "--image", "m.bin", "--rate-hz", bad]).unwrap_err();
            assert_eq!(e.kind(), ErrorKind::ValueValidation, "{bad}");
            assert!(e.to_string().contains("--rate-hz"), "{e}");
        }
        for good in ["1", "10000"] {
            let cli = parse(&["--can", "vcan0", "--image", "m.bin", "--rate-hz", good]).unwrap();
            assert_eq!(cli.run.rate_hz.to_string(), good);
        }
    }

    #[test]
    fn rt_priority_is_1_to_99_and_not_for_a_replay() {
        let base = ["--can", "vcan0", "--image", "m.bin", "--rt-priority"];
        for bad in ["0", "100", "1000"] {
            let e = parse(&[&base[..], &[bad]].concat()).unwrap_err();
            assert!(e.to_string().contains("--rt-priority"), "{bad}: {e}");
        }
        let cli = parse(&[&base[..], &["99"]].concat()).unwrap();
        assert_eq!(cli.run.rt_priority, Some(99));
        assert_eq!(parse(&base[..4]).unwrap().run.rt_priority, None);
        let e = parse(&[&REPLAY[..], &["--rt-priority", "10"]].concat()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::ArgumentConflict);
    }

    #[test]
    fn a_zero_timeout_is_refused_on_a_bus_and_on_a_replay() {
        for args in [&["--can", "vcan0", "--image", "m.bin"][..], &REPLAY[..]] {
            let e = parse(&[args, &["--timeout-ms", "0"]].concat()).unwrap_err();
            assert_eq!(e.kind(), ErrorKind::ValueValidation);
            assert!(e.to_string().contains("--timeout-ms"), "{e}");
        }
    }
}
