#!/bin/sh
# Paired rounds behind issue 24's ratios (2026-12-25): the build before this change and
# the build after, one after the other in each round, on the 2-core test box.
# Usage: measure.sh BEFORE AFTER OUT_DIR SCRATCH_DIR [ROUNDS] [SECONDS]
# Each binary's JSON goes to OUT_DIR/before and OUT_DIR/after, `uptime` before each run
# to OUT_DIR/load.txt; ratios.py OUT_DIR/<build> reads them.
set -eu
before=$1 after=$2 out=$3 scratch=$4 rounds=${5:-5} secs=${6:-30}
mkdir -p "$out/before" "$out/after" "$scratch"
load() { echo "$1: $(date -u +%H:%M:%S) $(uptime)" >> "$out/load.txt"; }
run=1
while [ "$run" -le "$rounds" ]; do
  for build in before after; do
    eval phalanx=\$$build
    load "$build scale-1khz-run$run"
    "$phalanx" bench scale --rate 1000 --counts 2,8,16,32 --duration "$secs" --json \
      --out "$scratch/$build-scale-$run" > "$out/$build/scale-1khz-run$run.json"
    for warm in 0 100; do
      load "$build run-50hz-warm$warm-run$run"
      "$phalanx" run --quiet --trace-seconds 0 --duration 10 --warm-us "$warm" \
        --out "$scratch/$build-run-$warm-$run" > /dev/null
      cp "$scratch/$build-run-$warm-$run/summary.json" "$out/$build/run-50hz-warm$warm-run$run-summary.json"
    done
    load "$build ipc-run$run"
    "$phalanx" bench ipc --json > "$out/$build/ipc-run$run.json"
  done
  run=$((run + 1))
done
load "end"
