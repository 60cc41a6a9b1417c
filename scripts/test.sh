#!/usr/bin/env bash
# Runs every check and test of the project (what .ci/run calls).
# Each stage prints its wall time, and a summary of them ends the run.
set -euo pipefail
cd "$(dirname "$0")/.."
timings=()
stage() {
  local t0=$SECONDS
  echo "==> $*" >&2
  "$@"
  timings+=("$(printf '%5d s  %s' $((SECONDS - t0)) "$*")")
}
stage scripts/setup.sh
stage cargo fmt --all --check
stage cargo clippy --workspace --all-targets --release -- -D warnings
# The no_std core and the control loop must build for the Cortex-M4F; the
# MCU image is its own workspace (its thumbv7em [build] target stays there).
stage cargo build -p ncds-embedded --target thumbv7em-none-eabihf --release
stage cargo build -p firmware-sim --lib --no-default-features --target thumbv7em-none-eabihf --release
stage cargo fmt --manifest-path firmware-mcu/Cargo.toml --check
stage env -C firmware-mcu cargo clippy --release -- -D warnings
stage cargo test --workspace --release
# The SocketCAN suite: one VM boot with vcan0 for every python-can test.
stage tests/hil/run
# The same loop on an emulated Cortex-M4F, against firmware-sim --replay.
stage python3 -m pytest -p no:cacheprovider -q tests/mcu
echo "scripts/test.sh: every stage passed; wall time per stage:" >&2
printf '%s\n' "${timings[@]}" >&2
echo "$(printf '%5d s' "$SECONDS")  in all" >&2
