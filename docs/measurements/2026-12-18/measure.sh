#!/bin/sh
# The paired runs behind README's "Measured" section (2026-12-18), one after another on
# the 2-core test box. Usage: measure.sh PHALANX OUT_DIR SCRATCH_DIR
# Each run's JSON goes to OUT_DIR, and `uptime` before it to OUT_DIR/load.txt.
set -eu
phalanx=$1 out=$2 scratch=$3
mkdir -p "$out" "$scratch"
load() { echo "$1: $(uptime)" >> "$out/load.txt"; }
for run in 1 2 3; do
  load "scale-1khz-run$run"
  "$phalanx" bench scale --rate 1000 --counts 2,8,16,32 --duration 30 --json \
    --out "$scratch/scale-1khz-$run" > "$out/scale-1khz-run$run.json"
  load "scale-100hz-run$run"
  "$phalanx" bench scale --rate 100 --counts 2,8,16,32 --duration 10 --json \
    --out "$scratch/scale-100hz-$run" > "$out/scale-100hz-run$run.json"
  load "run-50hz-run$run"
  "$phalanx" run --quiet --trace-seconds 0 --out "$scratch/run-50hz-$run" > /dev/null
  cp "$scratch/run-50hz-$run/summary.json" "$out/run-50hz-run$run-summary.json"
  load "ipc-run$run"
  "$phalanx" bench ipc --json > "$out/ipc-run$run.json"
done
load "end"
