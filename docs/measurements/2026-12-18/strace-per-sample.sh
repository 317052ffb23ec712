#!/bin/sh
# System calls per sample of each agent's loop thread, from `strace -ff -o DIR/tr` of a run:
# the loop thread is the one that sleeps on absolute time; only the calls between its
# first and its last sleep count (start-up and exit excluded).
# Usage: strace-per-sample.sh DIR
for f in "$1"/tr.*; do
  n=$(grep -c 'clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, .*NULL)' "$f")
  [ "$n" -gt 10 ] && grep -q CLOCK_THREAD_CPUTIME_ID "$f" || continue
  echo "== $f: $n sleeps"
  awk '/clock_nanosleep\(CLOCK_MONOTONIC, TIMER_ABSTIME, .*NULL\)/ { if (started) { for (c in pend) total[c] += pend[c]; delete pend }; started = 1 }
       started { split($0, a, "("); pend[a[1]]++ }
       END { for (c in total) print total[c], c }' "$f" | sort -rn |
  awk -v n="$n" '{ printf "  %-28s %8d  %8.3f per sample\n", $2, $1, $1 / (n - 1) }'
done
