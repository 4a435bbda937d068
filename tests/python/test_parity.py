"""The module against the C++ API, bit for bit: tests/python/reference_outputs.cpp computes
the same predictions, fits, engine increments, rollouts and simulator steps from the same
inputs without any binding code, and every number must be identical."""

import subprocess

import numpy as np
import pytest

import terrafe
from conftest import random_controls, random_inputs

N, K, T, MAX_SAMPLES, DT = 64, 48, 20, 64, 0.1
# A small, single-threaded controller, so that both sides compute the same sums.
CONTROLLER_YAML = """controller: {batch_size: 48, time_steps: 15}
rollout: {num_threads: 1}
"""


def _read(path, dtype, shape):
    return np.fromfile(path, dtype=dtype).reshape(shape)


@pytest.fixture(scope="module", params=["fe", "node"])
def parity(request, tiny_dir, reference_program, tmp_path_factory):
    kind = request.param
    model = terrafe.load_model(str(tiny_dir / kind))
    io = tmp_path_factory.mktemp(f"parity-{kind}")
    s, u, dt = random_inputs(N, seed=11)
    rng = np.random.default_rng(5)
    alpha = rng.uniform(-0.5, 1.0, model.num_bases) if kind == "fe" else np.ones(1)
    targets = model.predict(s, u, dt, alpha) + rng.normal(0, 1e-3, (N, 6))
    x0 = np.array([1.0, -2.0, 0.3, 1.5, 0.1, -0.2])
    controls = random_controls(K, T, seed=6)
    (io / "dims.txt").write_text(f"{N} {K} {T} {MAX_SAMPLES} {DT!r}\n")
    if hasattr(terrafe, "Controller"):
        (io / "controller.yaml").write_text(CONTROLLER_YAML)
    for name, array in [("states.f64", s), ("commands.f64", u), ("dt.f64", dt), ("targets.f64", targets),
                        ("alpha.f64", alpha), ("x0.f64", x0), ("controls.f32", controls)]:
        np.ascontiguousarray(array).tofile(io / name)
    subprocess.run([str(reference_program), str(tiny_dir / kind), str(io)], check=True)
    return dict(model=model, io=io, s=s, u=u, dt=dt, alpha=alpha, targets=targets, x0=x0, controls=controls)


def test_predict_is_bit_identical(parity):
    p = parity
    ours = p["model"].predict(p["s"], p["u"], p["dt"], p["alpha"])
    np.testing.assert_array_equal(ours, _read(p["io"] / "predict.f64", np.float64, (N, 6)))


def test_coefficient_fits_are_bit_identical(parity):
    p = parity
    if p["model"].kind != "fe":
        pytest.skip("a NODE has no coefficients")
    alpha, _ = p["model"].fit_coefficients(p["s"], p["u"], p["dt"], p["targets"])
    np.testing.assert_array_equal(alpha, _read(p["io"] / "fit.f64", np.float64, (4,)))
    rls = terrafe.RecursiveLs(4, forgetting=0.98, ridge_lambda=1e-3)
    rls.update(p["model"].regressors(p["s"], p["u"], p["dt"]), p["targets"])
    np.testing.assert_array_equal(rls.coefficients, _read(p["io"] / "rls.f64", np.float64, (4,)))


def test_engine_increments_and_rollouts_are_bit_identical(parity):
    p = parity
    engine = terrafe.RolloutEngine(p["model"], "fp32", max_samples=MAX_SAMPLES, num_threads=1)
    dx = engine.predict_increments(p["s"].astype(np.float32), p["u"].astype(np.float32), DT, p["alpha"])
    np.testing.assert_array_equal(dx, _read(p["io"] / "engine_dx.f32", np.float32, (N, 6)))
    states = engine.rollout(p["x0"], p["controls"], DT, p["alpha"])
    assert states.shape == (K, T + 1, 6) and states.dtype == np.float32
    np.testing.assert_array_equal(states, _read(p["io"] / "rollout_fp32.f32", np.float32, (K, T + 1, 6)))
    reference = terrafe.rollout_reference(p["model"], p["x0"], p["controls"], DT, p["alpha"])
    np.testing.assert_array_equal(reference, _read(p["io"] / "rollout_reference.f32", np.float32, (K, T + 1, 6)))


def test_bf16_rollout_is_bit_identical(parity):
    p = parity
    path = p["io"] / "rollout_bf16.f32"
    if not path.exists():
        pytest.skip("no bf16 engine on this CPU")
    engine = terrafe.RolloutEngine(p["model"], "bf16", max_samples=MAX_SAMPLES, num_threads=1)
    states = engine.rollout(p["x0"], p["controls"], DT, p["alpha"])
    np.testing.assert_array_equal(states, _read(path, np.float32, (K, T + 1, 6)))


def test_simulator_is_bit_identical(parity):
    p = parity
    sim = terrafe.Simulator(terrain="scene1")
    sim.reset(p["x0"])
    ours = np.array([sim.step(p["controls"][0, t].astype(np.float64), DT) for t in range(T)])
    np.testing.assert_array_equal(ours, _read(p["io"] / "sim.f64", np.float64, (T, 6)))


def test_controller_closed_loop_is_bit_identical(parity):
    p = parity
    if not hasattr(terrafe, "Controller"):
        pytest.skip("no adaptive controller in this build")
    kind = p["model"].kind
    controller = terrafe.Controller(p["model"], config_yaml=CONTROLLER_YAML, prior=p["alpha"] if kind == "fe" else None)
    world = terrafe.forest_world(seed=3, terrain="scene1")
    controller.set_scene(world)
    sim = terrafe.Simulator(world)
    sim.reset()
    rows = []
    for _ in range(T):
        controller.set_next_waypoint(sim.next_waypoint)
        step = controller.step(sim.state, sim.time)
        alpha = step["coefficients"] if kind == "fe" else np.ones(1)
        rows.append(np.concatenate([step["command"], alpha]))
        sim.step(step["command"], controller.dt_s)
    expected = _read(p["io"] / "controller.f64", np.float64, (T, 2 + p["model"].num_bases))
    np.testing.assert_array_equal(np.array(rows), expected)
