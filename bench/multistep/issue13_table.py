#!/usr/bin/env python3
"""Issue 13's table from the outputs of issue13_table.sh (standard library only).

Usage: issue13_table.py OUT --labels L1 L2 ... [--sets sim jackal]  (markdown on stdout)

Reads OUT/kstep/<set>-<protocol>/<label>-n<N>/kstep_summary.csv (the largest N of a label),
OUT/eval/<set>.summary.csv (terrafe eval) and OUT/models/<set>/<label>-seed*/metrics.csv
(training wall time: wall_s of the last row).
"""
import argparse
import csv
import glob
import os
import re
import statistics

PROTOCOLS = ("preceding", "elsewhere")
TIMES = ("1", "5", "10")  # seconds, the times kstep reports (time_s is the mean dt x steps: 0.9999 on the Jackal)


def latest_kstep(out, set_name, protocol, label):
    best, best_n = None, -1
    for path in glob.glob(os.path.join(out, "kstep", f"{set_name}-{protocol}", f"{glob.escape(label)}-n*", "kstep_summary.csv")):
        m = re.search(r"-n(\d+)$", os.path.dirname(path))
        if m and int(m.group(1)) > best_n:
            best, best_n = path, int(m.group(1))
    return best, best_n


def read_kstep(out, set_name, labels):
    """rows[(scene, label_or_label+rollout, protocol)] = {time: row}, seeds[label] = N."""
    rows, seeds, scenes = {}, {}, []
    for protocol in PROTOCOLS:
        for label in labels:
            path, n = latest_kstep(out, set_name, protocol, label)
            if path is None:
                continue
            seeds[(label, protocol)] = n
            with open(path, newline="") as f:
                for r in csv.DictReader(f):
                    if r["scene"] not in scenes:
                        scenes.append(r["scene"])
                    rows.setdefault((r["scene"], r["label"], protocol), {})[str(round(float(r["time_s"])))] = r
    return rows, seeds, scenes


def band(r, key, fmt):
    return f"{fmt(float(r[key + '_median']))} [{fmt(float(r[key + '_p10']))}, {fmt(float(r[key + '_p90']))}]"


def f3(x):
    return f"{x:.3f}" if x < 100 else f"{x:.0f}"


def fa(x):
    return f"{x:.3g}"


def kstep_tables(out, set_name, labels, lines):
    rows, seeds, scenes = read_kstep(out, set_name, labels)
    if not rows:
        lines.append(f"_No k-step results for {set_name} yet._\n")
        return
    variants = []
    for label in labels:
        for name in (label, label + "+rollout"):
            if any(k[1] == name for k in rows):
                variants.append((label, name))
    # Summary: median A at 10 s (position at 10 s) per scene and protocol, best in bold.
    cols = [(s, p) for s in scenes for p in PROTOCOLS]
    lines.append(f"Median accumulated MSE at 10 s (median position error at 10 s, m); seeds per label in the last column.\n")
    lines.append("| model | " + " | ".join(f"{s} {p}" for s, p in cols) + " | seeds |")
    lines.append("|---|" + "---|" * len(cols) + "---|")
    best = {}
    for c in cols:
        vals = [float(rows[(c[0], name, c[1])]["10"]["accumulated_median"])
                for _, name in variants if (c[0], name, c[1]) in rows and "10" in rows[(c[0], name, c[1])]]
        best[c] = min(vals) if vals else None
    for label, name in variants:
        cells = []
        for c in cols:
            r = rows.get((c[0], name, c[1]), {}).get("10")
            if r is None:
                cells.append("–")
                continue
            a = float(r["accumulated_median"])
            text = f"{fa(a)} ({float(r['position_m_median']):.2f})"
            cells.append(f"**{text}**" if best[c] is not None and a == best[c] else text)
        n = "/".join(str(seeds.get((label, p), 0)) for p in PROTOCOLS)
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {n} |")
    lines.append("")
    # Full: per scene, position and heading at 1/5/10 s with bands, A at 10 s.
    for scene in scenes:
        lines.append(f"**{set_name} / {scene}** — median [10 %, 90 %] over the pooled rollouts of all seeds\n")
        lines.append("| model | coefficients from | position 1 s (m) | position 5 s (m) | position 10 s (m) | heading 1 s (rad) | heading 5 s (rad) | heading 10 s (rad) | A at 10 s |")
        lines.append("|---|---|---|---|---|---|---|---|---|")
        for protocol in PROTOCOLS:
            for label, name in variants:
                r = rows.get((scene, name, protocol))
                if not r or any(t not in r for t in TIMES):
                    continue
                cells = [band(r[t], "position_m", f3) for t in TIMES] + [band(r[t], "heading_rad", f3) for t in TIMES]
                cells.append(band(r["10"], "accumulated", fa))
                lines.append(f"| {name} | {protocol} | " + " | ".join(cells) + " |")
        lines.append("")


def one_step_table(out, set_name, labels, lines):
    path = os.path.join(out, "eval", f"{set_name}.summary.csv")
    single = os.path.join(out, "eval", f"{set_name}.csv")  # one model per label: no summary file
    if os.path.exists(path):
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    elif os.path.exists(single):
        with open(single, newline="") as f:
            rows = list(csv.DictReader(f))
        for r in rows:
            for k in [k for k in r if k.startswith("mse_")]:
                r["median_" + k[4:]] = r["min_" + k[4:]] = r["max_" + k[4:]] = r[k]
    else:
        lines.append(f"_No one-step results for {set_name} yet._\n")
        return
    present = [l for l in labels if f"median_{l}" in rows[0]]
    lines.append("One-step MSE (terrafe eval, 100 random examples, raw units): median [min, max] over seeds.\n")
    lines.append("| scene | role | " + " | ".join(present) + " |")
    lines.append("|---|---|" + "---|" * len(present))
    for r in rows:
        vals = [float(r[f"median_{l}"]) for l in present]
        cells = []
        for l, v in zip(present, vals):
            text = f"{v:.3g} [{float(r[f'min_{l}']):.3g}, {float(r[f'max_{l}']):.3g}]"
            cells.append(f"**{text}**" if v == min(vals) else text)
        lines.append(f"| {r['scene']} | {r['role']} | " + " | ".join(cells) + " |")
    lines.append("")


def train_time_table(out, set_name, labels, lines):
    lines.append("Training wall time (s; `--threads 1`, two trainings at once, shared machine: under load): median [min, max] over seeds.\n")
    lines.append("| model | seeds | time (s) | s per step |")
    lines.append("|---|---|---|---|")
    for label in labels:
        times, steps = [], []
        for d in sorted(glob.glob(os.path.join(out, "models", set_name, f"{glob.escape(label)}-seed*"))):
            seed = d.rsplit("-seed", 1)[1]
            if not os.path.exists(os.path.join(out, "jobs", f"train-{set_name}-{label}-seed{seed}.done")):
                continue
            with open(os.path.join(d, "metrics.csv"), newline="") as f:
                last = list(csv.DictReader(f))[-1]
            times.append(float(last["wall_s"]))
            steps.append(int(last["step"]))
        if times:
            per = statistics.median(t / s for t, s in zip(times, steps))
            lines.append(f"| {label} | {len(times)} | {statistics.median(times):.0f} [{min(times):.0f}, {max(times):.0f}] | {per:.2f} |")
    lines.append("")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--labels", nargs="+", required=True)
    ap.add_argument("--sets", nargs="+", default=["sim", "jackal"])
    a = ap.parse_args()
    lines = ["# Issue 13: k-step and one-step error", ""]
    cfg = os.path.join(a.out, "run_config.txt")
    if os.path.exists(cfg):
        lines += ["```", open(cfg).read().rstrip(), "```", ""]
    names = {"sim": "Simulator (trained on scene0/2/3/4/6/7)", "jackal": "Jackal (trained on grass, gravel, mulch)"}
    for s in a.sets:
        lines += [f"## {names.get(s, s)}", "", "### k-step", ""]
        kstep_tables(a.out, s, a.labels, lines)
        lines += ["### One step", ""]
        one_step_table(a.out, s, a.labels, lines)
        lines += ["### Training time", ""]
        train_time_table(a.out, s, a.labels, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
