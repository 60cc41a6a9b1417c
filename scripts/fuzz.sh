#!/usr/bin/env bash
# scripts/fuzz.sh [SECONDS] [TARGET...]
#
# Runs each fuzz target of ncds-fuzz under libFuzzer (cargo-fuzz, nightly
# toolchain, AddressSanitizer) for SECONDS (default 60), starting from the
# committed corpus, and prints executions, coverage (libFuzzer's edge count
# `cov` and feature count `ft`) and the corpus size per target. New inputs
# go to target/fuzz-corpus/TARGET; a crash stops the run, leaves its input
# in ncds-fuzz/fuzz/artifacts/TARGET/ and exits non-zero (add it to
# ncds-fuzz/corpus/TARGET/ with the fix: the smoke test replays it).
# CI runs the same targets on stable as `cargo test -p ncds-fuzz`.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
secs="${1:-60}"
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(blob can_frames can_frames_pose can_bus can_codec trace csv_points csv_demos csv_obstacles blob_fields)
cargo +nightly --version >/dev/null
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
cd "$repo/ncds-fuzz"
summary=()
for t in "${targets[@]}"; do
  work="$repo/target/fuzz-corpus/$t"
  mkdir -p "$work"
  log="$repo/target/fuzz-corpus/$t.log"
  echo "==> $t: ${secs} s" >&2
  cargo +nightly fuzz run --release "$t" "$work" "corpus/$t" -- \
    -max_total_time="$secs" -print_final_stats=1 2> "$log" || {
      tail -40 "$log" >&2
      echo "scripts/fuzz.sh: $t failed; see $log and ncds-fuzz/fuzz/artifacts/$t/" >&2
      exit 1
    }
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  done_line=$(grep -E '#[0-9]+[[:space:]]+DONE' "$log" | tail -1 || true)
  cov=$(sed -n 's/.*cov: \([0-9]*\).*/\1/p' <<<"$done_line")
  ft=$(sed -n 's/.*ft: \([0-9]*\).*/\1/p' <<<"$done_line")
  corp=$(sed -n 's/.*corp: \([0-9]*\).*/\1/p' <<<"$done_line")
  summary+=("$(printf '%-11s %12s %8s %8s %8s' "$t" "$runs" "$cov" "$ft" "$corp")")
done
printf '%-11s %12s %8s %8s %8s\n' target executions cov ft corpus
printf '%s\n' "${summary[@]}"
