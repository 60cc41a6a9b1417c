#!/usr/bin/env bash
# The main job: set up, train the default (metric) kind on a LASA shape,
# export the blob, inspect, evaluate, benchmark and plot it, then run the
# firmware on vcan (inside the rig's VM) against a Python robot that closes
# the loop over CAN, and plot the CAN-driven trajectories over the demos.
# Usage: scripts/demo.sh [SHAPE]      Outputs: out/
set -euo pipefail
cd "$(dirname "$0")/.."
shape="${1:-Sshape}"
scripts/setup.sh
cargo build --release -p ncds-train -p firmware-sim
mkdir -p out
bin=target/release/ncds-train
"$bin" train --lasa "$shape" -o "out/$shape.ncds"
"$bin" inspect "out/$shape.ncds"
"$bin" eval "out/$shape.ncds" --lasa "$shape" --json "out/$shape-eval.json"
"$bin" rollout "out/$shape.ncds" --lasa "$shape" -o "out/$shape-rollout.csv"
"$bin" bench "out/$shape.ncds" --json "out/$shape-bench.json"
# Closed loop over CAN: firmware-sim on vcan0, the robot in Python (python-can).
(cd out && ../tests/vcan/run python3 ../tests/hil/robot.py --image "$shape.ncds" \
    --reference "$shape-rollout.csv" -o "$shape-can.csv")
"$bin" plot "out/$shape.ncds" --lasa "$shape" --trajectories "out/$shape-can.csv" -o "out/$shape.png"
echo "wrote out/$shape.ncds, out/$shape-eval.json, out/$shape-rollout.csv, out/$shape-bench.json, out/$shape-can.csv, out/$shape.png"
