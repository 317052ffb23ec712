#!/usr/bin/env python3
"""Tabulates LABEL-e2e.txt (from measure.sh) and LABEL-core.txt: per run the wall time,
CPU, resident memory and agent-samples/s; the core's throughput per round."""
import re, sys
label = sys.argv[1]
samples = {400: 60003, 4000: 600003}  # 3 agents, D/T + 1 samples each (T = 20 ms)
e2e = open(f"{label}-e2e.txt").read().split("# round ")[1:]
print("round build D decimate load1 wall_s user_s sys_s maxrss_MB ksamples_per_s")
for block in e2e:
    m = re.match(r"(\d+) (?:build=(\w+) )?D=(\d+) decimate=(\d+) .*load average: ([\d.]+)", block)
    r, build, d, dec, load = m.groups()
    wall = re.search(r"Elapsed.*?: (?:(\d+):)?(\d+):([\d.]+)", block)
    h, mi, s = wall.groups()
    wall_s = (int(h or 0) * 3600) + int(mi) * 60 + float(s)
    user = float(re.search(r"User time \(seconds\): ([\d.]+)", block).group(1))
    sys_ = float(re.search(r"System time \(seconds\): ([\d.]+)", block).group(1))
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", block).group(1)) / 1024
    print(r, build or "-", d, dec, load, f"{wall_s:.2f}", user, sys_, f"{rss:.0f}", f"{samples[int(d)] / wall_s / 1e3:.0f}")
core = open(f"{label}-core.txt").read()
print("core (criterion, median of 10, agent-samples/s):")
for name, mid in re.findall(r"^(simulation core, D = 4000 s/[a-z ]+)\n\s+time:.*\n\s+thrpt:\s+\[\S+ \S+ (\S+ \S+)", core, re.M):
    print(" ", name, mid)
