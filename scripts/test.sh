#!/usr/bin/env bash
# Runs every check and test of the project (what .ci/run calls).
# Each stage prints its wall time, and a summary of them ends the run.
set -euo pipefail
cd "$(dirname "$0")/.."
timings=()
# A failing stage returns its status (also where errexit does not apply, as
# inside host_checks below, which runs as a condition of `concurrently`).
stage() {
  local t0=$SECONDS rc=0
  echo "==> $*" >&2
  "$@" || rc=$?
  if [ "$rc" != 0 ]; then
    echo "==> failed ($rc): $*" >&2
    return "$rc"
  fi
  timings+=("$(printf '%5d s  %s' $((SECONDS - t0)) "$*")")
}
# concurrently A… -- B…: runs A in the background and B in the foreground,
# then shows A's output; fails if either fails. One line in the summary for
# the two (after the lines of B's own stages, if B is host_checks).
concurrently() {
  local a=() t0=$SECONDS log=target/test-concurrent.log
  while [ "$1" != "--" ]; do a+=("$1"); shift; done
  shift
  echo "==> ${a[*]} (output below when it ends), while: $*" >&2
  mkdir -p target
  "${a[@]}" >"$log" 2>&1 &
  local pid=$! rc_a=0 rc_b=0
  "$@" || rc_b=$?
  wait "$pid" || rc_a=$?
  echo "==> output of ${a[*]}:" >&2
  cat "$log" >&2
  if [ "$rc_a" != 0 ] || [ "$rc_b" != 0 ]; then
    echo "scripts/test.sh: ${a[*]} exited $rc_a, $* exited $rc_b" >&2
    exit 1
  fi
  timings+=("$(printf '%5d s  %s ∥ %s' $((SECONDS - t0)) "${a[*]}" "$*")")
}
# The binaries the SocketCAN and MCU suites run, built while the set-up
# installs what the tests need (it waits on the network and the disk, the
# build on the CPU; the host build needs nothing it installs), then the
# fixture models.
concurrently scripts/setup.sh -- stage cargo build --release -p ncds-train -p firmware-sim
stage cargo fmt --all --check
stage cargo fmt --manifest-path firmware-mcu/Cargo.toml --check
stage tests/fixture-models
export NCDS_BINARIES_BUILT=1
# Every check that builds or runs on the host: lints, the Cortex-M4F builds,
# the Rust tests, the emulated MCU and the data generators.
host_checks() {
  stage cargo clippy --workspace --all-targets --release -- -D warnings || return
  # Every doc comment's links resolve (rustdoc's lints, which clippy does
  # not run).
  stage env RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --release || return
  # The no_std core and the control loop must build for the Cortex-M4F: the
  # MCU image builds both for thumbv7em-none-eabihf (its own workspace, so
  # its [build] target stays there), and tests/mcu below runs it.
  stage env -C firmware-mcu cargo clippy --release -- -D warnings || return
  stage env -C firmware-mcu cargo build --release || return
  # --tests: the libraries', binaries' and integration tests, without
  # building the examples and the benchmarks (ncds-bench; clippy
  # --all-targets above checks that they compile); then the doctests.
  stage cargo test --workspace --exclude ncds-bench --release --tests || return
  stage cargo test --workspace --exclude ncds-bench --release --doc || return
  # The same loop on an emulated Cortex-M4F, against firmware-sim --replay.
  stage python3 -m pytest -p no:cacheprovider -q tests/mcu || return
  # The generators of the 7-DoF and 44-D demonstration sets.
  stage python3 -m pytest -p no:cacheprovider -q tests/data || return
}
# The SocketCAN suite (one VM boot with vcan0 for every python-can test)
# runs while the host checks build and run: the VM emulates the CPU and the
# rig is lock-step, asserting no timings, so sharing the host is safe (the
# wall time per stage below shows what each took beside the other).
concurrently tests/hil/run -- host_checks
echo "scripts/test.sh: every stage passed; wall time per stage:" >&2
printf '%s\n' "${timings[@]}" >&2
echo "$(printf '%5d s' "$SECONDS")  in all" >&2
