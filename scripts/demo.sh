#!/usr/bin/env bash
# The main job: set up, train the default (metric) kind on a LASA shape,
# export the blob, inspect and evaluate it. Usage: scripts/demo.sh [SHAPE]
set -euo pipefail
cd "$(dirname "$0")/.."
shape="${1:-Sshape}"
scripts/setup.sh
cargo build --release -p ncds-train
mkdir -p out
bin=target/release/ncds-train
"$bin" train --lasa "$shape" -o "out/$shape.ncds"
"$bin" inspect "out/$shape.ncds"
"$bin" eval "out/$shape.ncds" --lasa "$shape" --json "out/$shape-eval.json"
"$bin" rollout "out/$shape.ncds" --lasa "$shape" -o "out/$shape-rollout.csv"
"$bin" bench "out/$shape.ncds" --json "out/$shape-bench.json"
echo "wrote out/$shape.ncds, out/$shape-eval.json, out/$shape-rollout.csv, out/$shape-bench.json"
