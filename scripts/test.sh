#!/usr/bin/env bash
# Runs every check and test of the project (what .ci/run calls).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo fmt --all --check
cargo clippy --workspace --all-targets --release -- -D warnings
# The no_std core and the control loop must build for the Cortex-M4F; the
# MCU image is its own workspace (its thumbv7em [build] target stays there).
cargo build -p ncds-embedded --target thumbv7em-none-eabihf --release
cargo build -p firmware-sim --lib --no-default-features --target thumbv7em-none-eabihf --release
cargo fmt --manifest-path firmware-mcu/Cargo.toml --check
(cd firmware-mcu && cargo clippy --release -- -D warnings)
cargo test --workspace --release
# The SocketCAN suite: one VM boot with vcan0 for every python-can test.
tests/hil/run
# The same loop on an emulated Cortex-M4F, against firmware-sim --replay.
python3 -m pytest -p no:cacheprovider -q tests/mcu
