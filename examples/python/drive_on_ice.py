#!/usr/bin/env python3
"""Drive the simulated robot through a forest on ice with terrafe's adaptive controller
and plot the path. Trains nothing: give it a trained model folder (`terrafe train --out`).

    PYTHONPATH=build/python /usr/bin/python3 examples/python/drive_on_ice.py MODEL [--plot path.png]
"""

import argparse

import numpy as np

import terrafe


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", help="trained model folder (terrafe train --out), checkpoint folder or manifest")
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated time limit, s")
    parser.add_argument("--seed", type=int, default=7, help="forest layout")
    parser.add_argument("--plot", help="PNG of the path (needs matplotlib)")
    args = parser.parse_args()

    model = terrafe.load_model(args.model)  # with its prior: the mean terrain coefficients
    controller = terrafe.Controller(model)  # the tuned defaults; config_file= for a YAML file
    world = terrafe.forest_world(seed=args.seed, terrain="ice")
    controller.set_scene(world)
    sim = terrafe.Simulator(world)
    sim.reset()
    dt = controller.dt_s
    path = [sim.state]
    while sim.time < args.seconds and sim.next_waypoint < len(world.waypoints):
        controller.set_next_waypoint(sim.next_waypoint)
        step = controller.step(sim.state, sim.time, contact_side=sim.contact_side)
        path.append(sim.step(step["command"], dt))
        if len(path) % 20 == 0:
            print(f"t {sim.time:4.1f} s  {step['brief']}")
    path = np.array(path)
    print(f"x {path[-1, 0]:.1f} m, y {path[-1, 1]:.1f} m after {sim.time:.1f} s: {sim.next_waypoint} of "
          f"{len(world.waypoints)} waypoints, {len(sim.collisions)} collisions; final coefficients {controller.coefficients}")

    if args.plot:
        try:
            import matplotlib
            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            print("matplotlib not installed: no plot")
            return
        fig, ax = plt.subplots(figsize=(8, 5))
        for x, y, r in world.trees:
            ax.add_patch(plt.Circle((x, y), r, color="forestgreen"))
        goal = world.waypoints[-1]
        ax.add_patch(plt.Circle(goal[:2], goal[2], fill=False, color="k", linestyle="--"))
        ax.plot(path[:, 0], path[:, 1], color="tab:blue", label="robot (ice)")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(loc="upper left")
        fig.savefig(args.plot, dpi=120, bbox_inches="tight")
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
