//! The systemd unit shipped beside the binary (`firmware-sim@.service`):
//! `systemd-analyze verify` accepts it without a warning once its
//! `ExecStart` names the built binary, and the binary takes the
//! `ExecStart` arguments (no usage error).

use std::path::PathBuf;
use std::process::Command;

const UNIT: &str = include_str!("../../firmware-sim@.service");
const INSTALLED: &str = "/usr/local/bin/firmware-sim";

fn exec_start() -> &'static str {
    UNIT.lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .expect("the unit has an ExecStart")
}

/// A scratch folder of this test's own.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ncds-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn systemd_analyze_verifies_the_unit_without_a_warning() {
    let bin = env!("CARGO_BIN_EXE_firmware-sim");
    assert!(exec_start().starts_with(INSTALLED), "{}", exec_start());
    let dir = scratch("unit");
    // An instance of the template, its binary the one just built.
    let unit = dir.join("firmware-sim@vcan0.service");
    std::fs::write(&unit, UNIT.replace(INSTALLED, bin)).unwrap();
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&unit)
        .output()
        .expect("systemd-analyze (package systemd; scripts/setup.sh installs it)");
    let _ = std::fs::remove_dir_all(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.trim().is_empty(), "warnings: {stderr}");
}

#[test]
fn the_binary_takes_the_units_arguments() {
    let bin = env!("CARGO_BIN_EXE_firmware-sim");
    let dir = scratch("unit-args");
    let image = dir.join("vcan0.ncds");
    let args: Vec<String> = exec_start()
        .split_whitespace()
        .skip(1)
        .map(|a| {
            a.replace("/var/lib/ncds/%i.ncds", image.to_str().unwrap())
                .replace("%i", "ncds-no-such-if")
        })
        .collect();
    let out = Command::new(bin).args(&args).output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // It gets as far as the scheduling (granted or refused with the
    // reason) or the interface, which does not exist here: not a usage error.
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(!stderr.contains("Usage:"), "{stderr}");
    assert!(
        stderr.contains("ncds-no-such-if: cannot open CAN socket")
            || stderr.contains("--rt-priority 80: SCHED_FIFO refused"),
        "{stderr}"
    );
}
