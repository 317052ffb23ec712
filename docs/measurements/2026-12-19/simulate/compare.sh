#!/bin/sh
# Same-session comparison of two `phalanx` builds and the simulation core, alternating.
# Usage: compare.sh BASE_BIN NEW_BIN OUTDIR [ROUNDS] (CARGO_TARGET_DIR holds the agents bench).
set -u
base=$1; new=$2; here=$3; rounds=${4:-3}
t=${CARGO_TARGET_DIR:-target}
bench=$(ls -t "$t"/release/deps/agents-* | grep -v '\.d$' | head -1)
out=$(mktemp -d /tmp/phalanx-compare-XXXX)
for r in $(seq 1 "$rounds"); do
  { echo "# round $r $(date -u +%FT%TZ) $(uptime)"; } >> "$here/compare-load.txt"
  "$bench" --bench 'simulation core' --warm-up-time 1 --measurement-time 8 --noplot \
    >> "$here/compare-core.txt" 2>&1
  for d in 4000 400; do
    for dec in 1 100; do
      for which in base new; do
        eval bin=\$$which
        { echo "# round $r build=$which D=$d decimate=$dec $(uptime)";
          /usr/bin/time -v "$bin" simulate --duration $d --decimate $dec --out "$out/x" >/dev/null; } \
          >> "$here/compare-e2e.txt" 2>&1
        rm -rf "$out/x"
      done
    done
  done
done
rmdir "$out"
