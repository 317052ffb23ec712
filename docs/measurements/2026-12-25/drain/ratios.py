#!/usr/bin/env python3
"""The ratios of issue 24's goals from measure.sh's JSON files in DIR: per run, then the
median and the range over the runs. With SCRATCH (measure.sh's scratch directory) and
BUILD, also each trial's drain per packet read against the receive floor, from every
agent's summary.json. Usage: ratios.py DIR [SCRATCH BUILD]"""
import glob, json, os, statistics, sys

d = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__))
scratch, build = (sys.argv[2], sys.argv[3]) if len(sys.argv) > 3 else (None, None)

def drain_per_packet(run, n):
    """Median over the trial's agents that read packets of drain / packets read per
    sample (packets delivered / samples: every link of the star is ideal), ns."""
    f = os.path.join(scratch, f"{build}-scale-{run}", f"executor-{n}", "summary.json")
    if not os.path.exists(f):
        return None
    per = []
    for a in json.load(open(f))["agents"]:
        c, b = a.get("counters", {}), a.get("executor_cpu_breakdown_ns")
        if b and c.get("packets_delivered", 0) > 0:
            per.append(b["drain"] / (c["packets_delivered"] / a["samples"]))
    return statistics.median(per) if per else None

def runs(pattern):
    # A file still being written (empty) is not a run yet.
    files = sorted(glob.glob(os.path.join(d, pattern)))
    return [json.load(open(f)) for f in files if os.path.getsize(f) > 0]

def spread(name, values, fmt="{:.2f}"):
    if not values:
        return
    v = sorted(values)
    print(f"  {name}: median {fmt.format(statistics.median(v))}, "
          f"range {fmt.format(v[0])}-{fmt.format(v[-1])} ({', '.join(fmt.format(x) for x in values)})")

def scale(pattern, rate):
    all_runs = runs(pattern)
    if not all_runs:
        return
    print(f"bench scale at {rate}, {len(all_runs)} runs")
    counts = [t["agents"] for t in all_runs[0]["trials"]]
    for i, n in enumerate(counts):
        ts = [r["trials"][i] for r in all_runs]
        bs = [r["baseline_trials"][i] for r in all_runs]
        print(f" {n} agents")
        spread("executor own CPU ns", [t["executor_cpu_ns_per_sample"] for t in ts], "{:.0f}")
        spread("control code ns", [t["control_cpu_ns_per_sample"] for t in ts], "{:.0f}")
        spread("executor / control", [t["executor_cpu_ns_per_sample"] / t["control_cpu_ns_per_sample"] for t in ts])
        spread("sum of floors ns", [t["floors_ns"]["sum"] for t in ts], "{:.0f}")
        spread("executor / sum of floors", [t["executor_cpu_ns_per_sample"] / t["floors_ns"]["sum"] for t in ts])
        spread("process CPU executor ns", [t["process_cpu_ns_per_sample"] for t in ts], "{:.0f}")
        spread("process CPU baseline ns", [b["process_cpu_ns_per_sample"] for b in bs], "{:.0f}")
        spread("process CPU executor - baseline ns",
               [t["process_cpu_ns_per_sample"] - b["process_cpu_ns_per_sample"] for t, b in zip(ts, bs)], "{:.0f}")
        spread("miss rate executor %", [100 * t["deadline_misses"] / t["samples"] for t in ts], "{:.3f}")
        spread("miss rate baseline %", [100 * b["deadline_misses"] / b["samples"] for b in bs], "{:.3f}")
        for part in ["wake", "drain", "publish", "plant", "records", "other"]:
            spread(f"breakdown {part} ns", [t["executor_cpu_breakdown_ns"][part] for t in ts], "{:.0f}")
        for part in ["thread_cpu", "receive", "publish", "monotonic", "histogram"]:
            spread(f"floor {part} ns", [t["floors_ns"][part] for t in ts], "{:.0f}")
        spread("publish / publish floor", [t["executor_cpu_breakdown_ns"]["publish"] / t["floors_ns"]["publish"] for t in ts])
        spread("records / histogram floor", [t["executor_cpu_breakdown_ns"]["records"] / t["floors_ns"]["histogram"] if t["floors_ns"]["histogram"] > 0 else float("nan") for t in ts])
        if scratch:
            per = [drain_per_packet(k + 1, n) for k in range(len(all_runs))]
            if all(p is not None for p in per):
                spread("drain per packet read ns", per, "{:.0f}")
                spread("drain per packet / receive floor", [p / t["floors_ns"]["receive"] for p, t in zip(per, ts)])
                if all(t["floors_ns"].get("receive_cross_core") for t in ts):
                    spread("drain per packet / cross-core receive floor", [p / t["floors_ns"]["receive_cross_core"] for p, t in zip(per, ts)])
        if all(t["floors_ns"].get("receive_cross_core") for t in ts):
            spread("floor receive across the cores ns", [t["floors_ns"]["receive_cross_core"] for t in ts], "{:.0f}")
            spread("floor publish across the cores ns", [t["floors_ns"]["publish_cross_core"] for t in ts], "{:.0f}")
            spread("publish / cross-core publish floor", [t["executor_cpu_breakdown_ns"]["publish"] / t["floors_ns"]["publish_cross_core"] for t in ts])
    def summed(r):
        em = sum(t["deadline_misses"] for t in r["trials"]) / sum(t["samples"] for t in r["trials"])
        bm = sum(b["deadline_misses"] for b in r["baseline_trials"]) / sum(b["samples"] for b in r["baseline_trials"])
        return em / bm if bm > 0 else float("nan")
    spread("miss rate executor / baseline, summed over the counts", [summed(r) for r in all_runs])

def default_run(pattern, name):
    all_runs = runs(pattern)
    if not all_runs:
        return
    print(f"default run (50 Hz, {name}), {len(all_runs)} runs; per agent executor share / control code (medians)")
    ratios, execs, controls = [], [], []
    for r in all_runs:
        for a in r["agents"]:
            e = a["executor_cpu_ns_per_sample"]
            c = a["cpu_per_sample"]["total"]["p50_us"] * 1e3
            execs.append(e); controls.append(c); ratios.append(e / c)
    spread("executor own CPU ns", execs, "{:.0f}")
    spread("control code ns", controls, "{:.0f}")
    spread("executor / control", ratios)
    spread("process CPU per sample ns", [a["process_cpu_ns_per_sample"] for r in all_runs for a in r["agents"]], "{:.0f}")

def ipc():
    all_runs = runs("ipc-run*.json")
    if not all_runs:
        return
    print(f"bench ipc, {len(all_runs)} runs")
    for key in ["iceoryx2_pingpong", "packet_pingpong"]:
        for stat in ["p50_ns", "mean_ns"]:
            spread(f"{key} {stat}", [r[key][stat] for r in all_runs], "{:.0f}")
    spread("packet / iceoryx2 p50", [r["packet_pingpong"]["p50_ns"] / r["iceoryx2_pingpong"]["p50_ns"] for r in all_runs])
    spread("packet / iceoryx2 mean", [r["packet_pingpong"]["mean_ns"] / r["iceoryx2_pingpong"]["mean_ns"] for r in all_runs])

scale("scale-1khz-run*.json", "1 kHz")
scale("scale-100hz-run*.json", "100 Hz")
default_run("run-50hz-run*-summary.json", "cold")
default_run("run-50hz-warm0-run*-summary.json", "cold")
default_run("run-50hz-warm100-run*-summary.json", "warmed 100 us")
ipc()
