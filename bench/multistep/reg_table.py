#!/usr/bin/env python3
"""Issue 13 item 5 tables (standard library only).

  reg_table.py tune DIR          the tuning summary: per label and estimator weight, the median A at
                                 10 s per left-out training scene and their geometric mean (the
                                 criterion: the lowest geometric mean picks the weight)
  reg_table.py table OLD NEW     the held-out table: median A at 10 s (position error at 10 s, m) per
                                 cell for OLD's rows (issue13_table.sh's OUT/kstep: ls, rollout, NODE)
                                 and NEW's (reg_heldout.sh's OUT: map, prior-ridge)
"""
import csv
import math
import os
import sys


def last_rows(path):
    """label, scene -> the row of the largest step (10 s) of a kstep_summary.csv."""
    out = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            key = (row["label"], row["scene"])
            if key not in out or int(row["step"]) > int(out[key]["step"]):
                out[key] = row
    return out


def summaries(root):
    for dirpath, _, files in os.walk(root):
        if "kstep_summary.csv" in files:
            yield dirpath, last_rows(os.path.join(dirpath, "kstep_summary.csv"))


def tune(root):
    rows = {}
    for _, table in summaries(root):
        for (label, scene), row in table.items():
            rows.setdefault(label, {})[scene] = float(row["accumulated_median"])
    scenes = sorted({s for v in rows.values() for s in v})
    print("| label | " + " | ".join(scenes) + " | geometric mean |")
    print("|---|" + "---|" * (len(scenes) + 1))
    for label in sorted(rows):
        v = rows[label]
        if len(v) != len(scenes):
            continue
        g = math.exp(sum(math.log(v[s]) for s in scenes) / len(scenes))
        print(f"| {label} | " + " | ".join(f"{v[s]:.3g}" for s in scenes) + f" | **{g:.3g}** |")


def table(old, new):
    cells = [("sim", "scene5"), ("sim", "scene1"), ("sim", "wide_slip"), ("jackal", "ice5")]
    data = {}
    for root in (old, new):
        for dirpath, t in summaries(root):
            tag = os.path.basename(os.path.dirname(dirpath))  # <set>-<protocol>
            if "-" not in tag:
                continue
            s, protocol = tag.split("-", 1)
            for (label, scene), row in t.items():
                data[(label, s, scene, protocol)] = (float(row["accumulated_median"]), float(row["position_m_median"]))
    labels = []
    for key in data:
        if key[0] not in labels:
            labels.append(key[0])
    order = lambda l: (l.startswith("NODE"), "10step" in l, "+" in l, l)
    labels.sort(key=order)
    cols = [(s, sc, p) for s, sc in cells for p in ("preceding", "elsewhere")]
    print("| model | " + " | ".join(f"{sc} {p}" for _, sc, p in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for label in labels:
        cellv = []
        for s, sc, p in cols:
            v = data.get((label, s, sc, p))
            cellv.append("–" if v is None else f"{v[0]:.3g} ({v[1]:.2f})")
        print(f"| {label} | " + " | ".join(cellv) + " |")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "tune":
        tune(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "table":
        table(sys.argv[2], sys.argv[3])
    else:
        print(__doc__)
        sys.exit(2)
