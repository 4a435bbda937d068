#!/usr/bin/env python3
"""Writes the seed corpora of fuzz_manifest, fuzz_terrain and fuzz_mppi_config.

Usage: fuzz/seeds/make_json_seeds.py MANIFEST_JSON FUZZ_DIR
  MANIFEST_JSON  a manifest.json written by `terrafe train` (any tiny run)
  FUZZ_DIR       fuzz/ (writes corpus/manifest, corpus/terrain, corpus/mppi_config)
The manifest seeds point at the weights file fuzz_manifest.cpp creates ("weights-0.pt"
holding "fuzz weights\\n") with its FNV-1a 64 hash, so that a seed is accepted and the
fuzzer explores past the hash check. The MPPI and critic seeds are the defaults that
`terrafe navigate` uses (control/mppi.h, CriticSet::DefaultConfig, DefaultNavigationMppi)
and variants of them; the terrain seeds follow sim/terrain.h.
"""
import copy
import json
import os
import sys


def fnv1a64(data):
    h = 0xcbf29ce484222325
    for b in data:
        h = ((h ^ b) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def write(folder, name, value):
    os.makedirs(folder, exist_ok=True)
    text = value if isinstance(value, str) else json.dumps(value, indent=2) + "\n"
    with open(os.path.join(folder, name), "w") as f:
        f.write(text)


def main():
    manifest_path, fuzz_dir = sys.argv[1:3]
    with open(manifest_path) as f:
        real = json.load(f)
    weights_hash = fnv1a64(b"fuzz weights\n")
    corpus = os.path.join(fuzz_dir, "corpus")

    fe = copy.deepcopy(real)
    fe["weights_file"] = "weights-0.pt"
    fe["weights_hash"] = weights_hash
    write(f"{corpus}/manifest", "fe_from_train", fe)
    node = copy.deepcopy(fe)
    node["model"] = {"kind": "node", "num_bases": 1, "hidden": [362, 362], "activation": "relu",
                     "integrator": "rk4", "ridge_lambda": 0.001}
    node["training"]["model"] = node["model"]
    write(f"{corpus}/manifest", "node", node)
    minimal = {"format": "terrafe-checkpoint", "format_version": 1, "model": {"kind": "fe"}, "step": 0,
               "weights_file": "weights-0.pt", "weights_hash": weights_hash}
    write(f"{corpus}/manifest", "minimal", json.dumps(minimal) + "\n")
    variant = copy.deepcopy(minimal)
    variant["model"] = {"kind": "function_encoder", "num_bases": 3, "hidden": [16, 8, 4], "activation": "silu",
                        "integrator": "euler", "ridge_lambda": 0}
    variant["resume"] = {"optimizer_file": "optimizer-0.pt"}
    write(f"{corpus}/manifest", "silu_euler", variant)

    terrains = {
        "grass": {"forward": {"extremum_slip": 0.3, "extremum_value": 0.8, "asymptote_slip": 0.7,
                              "asymptote_value": 0.5, "stiffness": 1},
                  "sideways": {"extremum_slip": 0.2, "extremum_value": 0.9, "asymptote_slip": 0.5,
                               "asymptote_value": 0.6, "stiffness": 0.9}},
        "slush": {"iciness": 0.6},
    }
    write(f"{corpus}/terrain", "grass_and_slush", terrains)
    write(f"{corpus}/terrain", "override_scene", {"scene_3": {"iciness": 0.1}, "pavement": {"iciness": 0}})
    write(f"{corpus}/terrain", "empty", "{}\n")

    mppi_defaults = {"num_samples": 1000, "horizon": 100, "dt_s": 0.1, "num_iterations": 1, "temperature": 0.3,
                     "control_cost_gamma": 0.015, "noise_std": [0.5, 0.5], "zero_mean_fraction": 0.02,
                     "savgol_window": 9, "savgol_order": 3, "v_min_mps": -1.0, "v_max_mps": 3.0,
                     "w_max_radps": 1.5, "v_rate_max_mps2": 2.5, "w_rate_max_radps2": 3.0, "seed": 0}
    write(f"{corpus}/mppi_config", "mppi_defaults", mppi_defaults)
    write(f"{corpus}/mppi_config", "mppi_navigate", {"num_samples": 256, "horizon": 60, "temperature": 1.0})
    small = dict(mppi_defaults, num_samples=48, horizon=20, num_iterations=2, savgol_window=5, savgol_order=2,
                 zero_mean_fraction=0.1, seed=7)
    write(f"{corpus}/mppi_config", "mppi_small", small)
    write(f"{corpus}/mppi_config", "mppi_no_smoothing", {"num_samples": 16, "horizon": 8, "savgol_window": 0})
    critics = {"critics": [
        {"name": "goal", "weight": 3.0},
        {"name": "waypoint_progress", "weight": 2.0},
        {"name": "tree_clearance", "weight": 20.0, "collision_cost": 10000.0, "margin_m": 0.6,
         "margin_per_speed_s": 0.5},
        {"name": "speed", "weight": 1.0, "target_speed_mps": 1.5},
        {"name": "limits", "weight": 20.0, "max_lateral_mps": 0.3, "max_yaw_rate_radps": 1.0},
        {"name": "smoothness", "weight": 0.2}]}
    write(f"{corpus}/mppi_config", "critics_default", critics)
    every_key = {"critics": [
        {"name": "goal", "weight": 1.0, "enabled": True, "geodesic": False},
        {"name": "waypoint_progress", "geodesic": True, "grid_resolution_m": 0.25, "inflation_m": 0.1,
         "obstacle_factor": 6},
        {"name": "tree_clearance", "resolution_m": 0.2, "margin_m": 0.3},
        {"name": "speed", "enabled": False},
        {"name": "smoothness", "weight": 0}]}
    write(f"{corpus}/mppi_config", "critics_every_key", every_key)
    print("weights hash", weights_hash)


if __name__ == "__main__":
    main()
