#!/usr/bin/env python3
"""The 20-trial closed-loop table (trials 0-7 from cl-<p>, 8-19 from cl2-<p>) per precision."""
import csv, glob, statistics, sys
rows = {}
for p in ["fp32", "bf16", "int8"]:
    trials = []
    for d in [f"cl-{p}", f"cl2-{p}"]:
        for f in glob.glob(f"{d}/forest-scene1/*/trials.csv"):
            trials += list(csv.DictReader(open(f)))
    rows[p] = sorted(trials, key=lambda r: int(r["trial"]))
print("| precision | trials | completed | collision-free | waypoints | collisions (total) | mean time to finish (s) | mean time, all trials (s) | recoveries | mean MPPI step (ms, under load) |")
print("|---|---|---|---|---|---|---|---|---|---|")
for p, t in rows.items():
    if not t: continue
    n = len(t)
    comp = [r for r in t if r["completed"] == "1"]
    print(f"| {p} | {n} | {len(comp)} | {sum(int(r['collision_free']) for r in t)} | "
          f"{sum(int(r['waypoints_reached']) for r in t)}/{sum(int(r['num_waypoints']) for r in t)} | "
          f"{sum(int(r['collisions']) for r in t)} | "
          f"{statistics.mean(float(r['time_s']) for r in comp):.1f} | {statistics.mean(float(r['time_s']) for r in t):.1f} | "
          f"{sum(int(r['recoveries']) for r in t)} | {statistics.median(float(r['mean_step_ms']) for r in t):.1f} |")
print()
# Per-trial differences from fp32
if rows["fp32"]:
    f = {r["trial"]: r for r in rows["fp32"]}
    for p in ["bf16", "int8"]:
        d = [abs(float(r["time_s"]) - float(f[r["trial"]]["time_s"])) for r in rows[p] if r["trial"] in f]
        same = sum(1 for r in rows[p] if r["trial"] in f and r["completed"] == f[r["trial"]]["completed"] and r["collisions"] == f[r["trial"]]["collisions"])
        if d: print(f"{p} vs fp32 on {len(d)} common trials: same outcome (completed, collisions) in {same}; |time difference| median {statistics.median(d):.2f} s, max {max(d):.2f} s")
    print()
    print("| trial | " + " | ".join(f"{p}: waypoints, collisions, time (s)" for p in rows) + " |")
    print("|---|" + "---|" * len(rows))
    for r in rows["fp32"]:
        cells = []
        for p in rows:
            q = next((x for x in rows[p] if x["trial"] == r["trial"]), None)
            cells.append("—" if q is None else f"{q['waypoints_reached']}/{q['num_waypoints']}, {q['collisions']}, {float(q['time_s']):.1f}" + ("" if q["completed"] == "1" else " (" + q["end_reason"] + ")"))
        print(f"| {r['trial']} | " + " | ".join(cells) + " |")
