#!/bin/sh
# Same-session measurement of the simulation core and `phalanx simulate` end to end,
# alternating. Usage: measure.sh LABEL [ROUNDS]  (from the workspace root, release build in
# $CARGO_TARGET_DIR). Writes LABEL-*.txt next to this script.
set -u
label=$1; rounds=${2:-3}
here=$(dirname "$0")
t=${CARGO_TARGET_DIR:-target}
bench=$(ls -t "$t"/release/deps/agents-* | grep -v '\.d$' | head -1)
out=$(mktemp -d /tmp/phalanx-measure-XXXX)
for r in $(seq 1 "$rounds"); do
  { echo "# round $r $(date -u +%FT%TZ) $(uptime)"; } >> "$here/$label-load.txt"
  "$bench" --bench 'simulation core' --warm-up-time 1 --measurement-time 8 --noplot \
    >> "$here/$label-core.txt" 2>&1
  for d in 400 4000; do
    for dec in 1 100; do
      { echo "# round $r D=$d decimate=$dec $(uptime)";
        /usr/bin/time -v "$t/release/phalanx" simulate --duration $d --decimate $dec --out "$out/d$d-$dec" >/dev/null; } \
        >> "$here/$label-e2e.txt" 2>&1
      rm -rf "$out/d$d-$dec"
    done
  done
done
rmdir "$out"
