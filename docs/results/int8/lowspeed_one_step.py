import sys, numpy as np
sys.path.insert(0, "/work/wt-int8/build/python")
import terrafe
model = terrafe.load_model(sys.argv[1])
rng = np.random.default_rng(0)
n = 1000
for label, vmax, umax in [("slow |v|<0.2, |u_v|<0.3", 0.2, 0.3), ("cruise v 1-2.5", None, None)]:
    s = np.zeros((n, 6), np.float32); u = np.zeros((n, 2), np.float32)
    if vmax:
        s[:, 3] = rng.uniform(-vmax, vmax, n); s[:, 4] = rng.uniform(-0.1, 0.1, n); s[:, 5] = rng.uniform(-0.3, 0.3, n)
        u[:, 0] = rng.uniform(-umax, umax, n); u[:, 1] = rng.uniform(-1.5, 1.5, n)
    else:
        s[:, 3] = rng.uniform(1, 2.5, n); s[:, 4] = rng.uniform(-0.3, 0.3, n); s[:, 5] = rng.uniform(-1, 1, n)
        u[:, 0] = rng.uniform(1, 3, n); u[:, 1] = rng.uniform(-1.5, 1.5, n)
    out = {}
    for p in ("fp32", "bf16", "int8"):
        e = terrafe.RolloutEngine(model, precision=p, max_samples=n, num_threads=1)
        out[p] = e.predict_increments(s, u, 0.1)
    for p in ("bf16", "int8"):
        d = out[p] - out["fp32"]
        rel = np.linalg.norm(d) / np.linalg.norm(out["fp32"])
        pos = np.hypot(d[:, 0], d[:, 1])
        print(f"{label}: {p} rel {rel:.4f}, |d pos| median {np.median(pos)*1e3:.3f} mm p99 {np.quantile(pos,.99)*1e3:.3f} mm, |d psi| p99 {np.quantile(abs(d[:,2]),.99)*1e3:.3f} mrad; mean d(dx_b) {d[:,0].mean()*1e3:+.3f} mm, fp32 |dx_b| median {np.median(abs(out['fp32'][:,0]))*1e3:.2f} mm")
