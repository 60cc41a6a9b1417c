#!/usr/bin/env bash
# Runs every check and test of the project (what .ci/run calls).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo fmt --all --check
cargo clippy --workspace --all-targets --release -- -D warnings
# The no_std core and the control loop must build for the Cortex-M4F.
cargo build -p ncds-embedded --target thumbv7em-none-eabihf --release
cargo build -p firmware-sim --lib --no-default-features --target thumbv7em-none-eabihf --release
cargo test --workspace --release
# The SocketCAN suite: one VM boot with vcan0 for every python-can test.
tests/hil/run
