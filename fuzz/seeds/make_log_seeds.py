#!/usr/bin/env python3
"""Writes the seed corpus of fuzz_log_preprocess (fuzz/corpus/log_preprocess/).

Usage: fuzz/seeds/make_log_seeds.py SIM_RUN_DIR SIM_CROSS_RUN_DIR OUT_DIR
  SIM_RUN_DIR        a run folder written by `terrafe collect` (odom.csv, cmd_vel.csv)
  SIM_CROSS_RUN_DIR  one written by `terrafe collect --cross ...` (with triggers.csv)
The simulated runs are cut to their first rows; the hand-made logs carry the defects of
the real logs (../shared/data/README.md) in a few rows each: re-published rows, duplicates,
non-increasing times, a stall while commanded to move, spikes and a pose reset, a gap,
commands before the odometry and out of order, trigger labels spelled "scene_1", CRLF + BOM.
A seed is odom.csv, a line "---", cmd_vel.csv and, optionally, "---" and triggers.csv.
"""
import os
import sys

ODOM = "Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel\n"
CMD = "Time,linear.x,linear.y,linear.z,angular.x,angular.y,angular.z\n"


def head(path, rows):
    with open(path) as f:
        lines = f.read().splitlines(keepends=True)
    return "".join(lines[: rows + 1])


def seed(odom, cmd, triggers=None):
    text = odom + "---\n" + cmd
    if triggers is not None:
        text += "---\n" + triggers
    return text


def odom_rows(rows):
    return ODOM + "".join(",".join(f"{v:g}" for v in r) + "\n" for r in rows)


def cmd_rows(rows):
    return CMD + "".join(f"{t:g},{v:g},0,0,0,0,{w:g}\n" for t, v, w in rows)


def straight(t0, n, dt=0.02, v=1.0, x0=0.0):
    return [(t0 + i * dt, t0 + i * dt, x0 + v * i * dt, 0, 0, v, 0, 0) for i in range(n)]


def main():
    sim, cross, out = sys.argv[1:4]
    os.makedirs(out, exist_ok=True)
    seeds = {}
    seeds["sim_ice"] = seed(head(f"{sim}/odom.csv", 40), head(f"{sim}/cmd_vel.csv", 6))
    seeds["sim_cross"] = seed(head(f"{cross}/odom.csv", 50), head(f"{cross}/cmd_vel.csv", 6),
                              head(f"{cross}/triggers.csv", 5))
    seeds["minimal"] = seed(odom_rows(straight(0, 3, dt=0.1)), cmd_rows([(0, 1, 0)]))

    # Jackal-style: 100 Hz rows updated at ~10 Hz (re-published), a duplicate, an older time.
    rows = []
    for i in range(30):
        t = i * 0.01
        x = (i // 10) * 0.1
        rows.append((t, t, x, 0, 0, 1.0, 0, 0))
    rows.insert(5, rows[4])
    rows.insert(12, (0.05, 0.05, 0.3, 0, 0, 1.0, 0, 0))
    seeds["republished"] = seed(odom_rows(rows), cmd_rows([(-0.5, 1, 0), (0, 1, 0), (0.2, 1, 0.1), (0.1, 1, 0)]))

    # A stall while moving, then a spike, then a pose reset that persists, then a gap.
    rows = straight(0, 15, dt=0.05)
    frozen = rows[-1]
    rows += [(frozen[0] + 0.05 * k, frozen[1] + 0.05 * k) + frozen[2:] for k in range(1, 10)]
    t = rows[-1][0]
    rows += [(t + 0.05, t + 0.05, 1.0, 0, 0, 1.0, 0, 0), (t + 0.1, t + 0.1, 50.0, 3.0, 1.0, 40.0, 0, 0),
             (t + 0.15, t + 0.15, 1.1, 0, 0, 1.0, 0, 0)]
    t = rows[-1][0]
    rows += [(t + 0.05 * k, t + 0.05 * k, 100.0 + 0.05 * k, 0, 0, 1.0, 0, 0) for k in range(1, 6)]
    t = rows[-1][0] + 1.0
    rows += [(t + 0.05 * k, t + 0.05 * k, 200.0 + 0.05 * k, 0, 3.1, 1.0, 0, 0.5) for k in range(6)]
    seeds["stall_spike_reset_gap"] = seed(odom_rows(rows), cmd_rows([(0, 1, 0), (1.0, 1, 0.2), (2.0, 0.5, 0.5)]))

    # Terrain switches with the real logs' spelling, yaw wrapping, the recording clock apart.
    rows = []
    for i in range(40):
        t = i * 0.05
        yaw = ((3.0 + 0.1 * i) + 3.141592653589793) % 6.283185307179586 - 3.141592653589793
        rows.append((t + 0.001, t, 0.05 * i, 0.01 * i, yaw, 1.0, 0.05, 2.0))
    seeds["triggers_yaw_wrap"] = seed(odom_rows(rows), cmd_rows([(0, 1, 2), (1.0, 1, 2)]),
                                      "Time,Scene\n0.5,scene_1\n1.0,scene_1\n1.5,Scene 0\n")

    # CRLF line ends, a byte-order mark, extra and reordered columns, trailing blank lines.
    odom = "\ufeffxPos,Time,time,yPos,yaw,xVel,yVel,zAngVel,extra\r\n" + "".join(
        f"{0.1 * i:g},{0.1 * i:g},{0.1 * i:g},0,0,1,0,0,x\r\n" for i in range(6)) + "\r\n\r\n"
    seeds["crlf_bom_columns"] = seed(odom, "Time,angular.z,linear.x,linear.y,linear.z,angular.x,angular.y\r\n"
                                     "0,0,1,0,0,0,0\r\n", "Time,Scene\r\n")

    for name, text in seeds.items():
        with open(os.path.join(out, name), "w", encoding="utf-8", newline="") as f:
            f.write(text)
        print(f"{name}: {len(text.encode())} bytes")


if __name__ == "__main__":
    main()
