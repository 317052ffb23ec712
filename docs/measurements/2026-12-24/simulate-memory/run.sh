#!/bin/bash
# usage: run.sh BINDIR OUTDIR
B=$1; O=$2; mkdir -p $O
cd "$(git rev-parse --show-toplevel)"
for D in ${DS:-10 60 300}; do
  for m in seed001 seed000 platoon; do
    case $m in
      seed001) cmd="$B/phalanx simulate --duration $D --out ${TMPDIR:-/tmp}/simulate-memory-$m-$D";;
      seed000) cmd="$B/phalanx simulate scenarios/ring3-velocity.toml --duration $D --out ${TMPDIR:-/tmp}/simulate-memory-$m-$D";;
      platoon) cmd="$B/platoon simulate --duration $D --out ${TMPDIR:-/tmp}/simulate-memory-$m-$D";;
    esac
    rm -rf ${TMPDIR:-/tmp}/simulate-memory-$m-$D
    echo "$cmd" > $O/$m-D$D.txt
    /usr/bin/time -v $cmd >> $O/$m-D$D.txt 2>&1
    rm -rf ${TMPDIR:-/tmp}/simulate-memory-$m-$D
  done
done
