"""One 1000 x 100 rollout through the Python module, fp32 and bf16: median of 9 (issue 10)."""
import sys, time, numpy as np
# Usage: PYTHONPATH=build/python /usr/bin/python3 bench/python_rollout_overhead.py MODEL_DIR
# (compare with: terrafe bench rollout --model MODEL_DIR --repetitions 9 --threads 2)
import terrafe
model = terrafe.load_model(sys.argv[1])
rng = np.random.default_rng(1)
K, T = 1000, 100
controls = np.stack([rng.uniform(-0.5, 3.0, (K, T)), rng.uniform(-1.5, 1.5, (K, T))], axis=-1).astype(np.float32)
x0 = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
for precision in ("fp32", "bf16"):
    engine = terrafe.RolloutEngine(model, precision=precision, max_samples=K, num_threads=2)
    engine.rollout(x0, controls, 0.1)
    times = []
    for _ in range(9):
        t = time.perf_counter(); engine.rollout(x0, controls, 0.1); times.append(time.perf_counter() - t)
    print(f"python {precision} 1000x100: median {1e3*np.median(times):.1f} ms (min {1e3*min(times):.1f})")
