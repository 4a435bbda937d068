"""terrafe from Python: load a trained model, adapt it to ice, roll it out, drive with it.
Usage: PYTHONPATH=build/python /usr/bin/python3 examples/python/quickstart.py MODEL ICE_LOG"""
import sys

import numpy as np

import terrafe

model = terrafe.load_model(sys.argv[1])  # a `terrafe train --out` folder
log = terrafe.read_transitions(sys.argv[2])[0]  # one segment: states, commands, dt, deltas
s, u, dt, dx = log["states"][:50], log["commands"][:50], log["dt"][:50], log["deltas"][:50]
alpha, diagnostics = model.fit_coefficients(s, u, dt, dx)  # 5 s of odometry identify the ice
print("alpha", alpha, "one-step MSE", np.mean((model.predict(s, u, dt, alpha) - dx) ** 2))

engine = terrafe.RolloutEngine(model, precision="fp32", max_samples=1000)
controls = np.random.default_rng(0).uniform([0, -1], [3, 1], (1000, 100, 2)).astype(np.float32)
states = engine.rollout(s[0], controls, 0.1, alpha)  # [1000, 101, 6]: 10 s ahead, 1000 samples
print("spread of the end points (m):", states[:, -1, :2].std(axis=0))

world = terrafe.forest_world(seed=1, terrain="ice")
sim, controller = terrafe.Simulator(world), terrafe.Controller(model, prior=alpha)
controller.set_scene(world)
sim.reset()
while sim.time < 10.0:
    controller.set_next_waypoint(sim.next_waypoint)
    step = controller.step(sim.state, sim.time, contact_side=sim.contact_side)
    sim.step(step["command"], controller.dt_s)
print(f"after 10 s at x = {sim.state[0]:.1f} m, {len(sim.collisions)} collisions; {step['brief']}")
