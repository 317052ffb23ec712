#!/usr/bin/env python3
"""Cold against warmed (`--warm-us`), from the JSON files in DIR (warm/ of measure.sh's
output): bench loop at 1 kHz and the default run at 50 Hz. Usage: warm.py DIR"""
import glob, json, os, statistics, sys

d = sys.argv[1]
med = statistics.median
for w in (0, 100):
    v = json.load(open(os.path.join(d, f"loop-1khz-warm{w}.json")))
    for i, r in enumerate(v["runs"]):
        t = r["executor"]
        b = t["executor_cpu_breakdown_ns"]
        print(f"1 kHz, 2 agents, --warm-us {w}, run {i + 1}: executor {t['executor_cpu_ns_per_sample']:.0f} ns, "
              f"control {t['control_cpu_ns_per_sample']:.0f} ns, drain {b['drain']:.0f}, publish {b['publish']:.0f}, "
              f"misses {t['deadline_misses']} of {t['samples']}, p99 lateness {t['lateness_p99_ns'] / 1e3:.1f} us")
for w in (0, 100):
    rows = []
    for f in sorted(glob.glob(os.path.join(d, f"run-50hz-warm{w}-run*-summary.json"))):
        s = json.load(open(f))
        for a in s["agents"]:
            rows.append((a["executor_cpu_ns_per_sample"], a["cpu_per_sample"]["total"]["p50_us"] * 1e3,
                         a["metrics"]["lateness"]["p50_us"], a["metrics"]["lateness"]["p99_us"],
                         a.get("warm_ns_per_sample", 0), a["process_cpu_ns_per_sample"], a["deadline_misses"]))
    cols = list(zip(*rows))
    print(f"50 Hz default run, --warm-us {w}, {len(rows)} agent-runs (medians): executor {med(cols[0]):.0f} ns, "
          f"control {med(cols[1]):.0f} ns, executor/control {med([e / c for e, c in zip(cols[0], cols[1])]):.2f}, "
          f"lateness p50 {med(cols[2]):.1f} us, p99 {med(cols[3]):.1f} us, warm-up {med(cols[4]):.0f} ns, "
          f"process CPU {med(cols[5]):.0f} ns per sample, deadline misses {sum(cols[6])}")
