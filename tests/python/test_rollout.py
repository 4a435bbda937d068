"""terrafe.RolloutEngine and the other rollouts: shapes, physics-level agreement, errors."""

import threading

import numpy as np
import pytest

import terrafe
from conftest import random_controls

ALPHA = np.array([0.7, -0.2, 0.4, 0.1])
X0 = np.array([0.5, 0.5, 0.2, 1.0, 0.0, 0.1])


def test_rollout_starts_at_x0_and_matches_the_reference(fe_model):
    engine = terrafe.RolloutEngine(fe_model, max_samples=64, num_threads=1)
    controls = random_controls(64, 30, seed=1)
    states = engine.rollout(X0, controls, 0.1, ALPHA)
    assert states.shape == (64, 31, 6)
    np.testing.assert_array_equal(states[:, 0], np.broadcast_to(X0.astype(np.float32), (64, 6)))
    reference = terrafe.rollout_reference(fe_model, X0, controls, 0.1, ALPHA)
    # fp32 matmuls vs double composition: agree to float rounding over 30 steps.
    np.testing.assert_allclose(states, reference, rtol=0, atol=1e-3)


def test_one_rollout_step_applies_the_predicted_increment(fe_model):
    engine = terrafe.RolloutEngine(fe_model, max_samples=8, num_threads=1)
    controls = random_controls(8, 1, seed=2)
    states = engine.rollout(X0, controls, 0.1, ALPHA)
    dx = fe_model.predict(np.tile(X0, (8, 1)), controls[:, 0].astype(np.float64), 0.1, ALPHA)
    # Body-frame displacement rotated into the world frame by the start heading.
    c, s = np.cos(X0[2]), np.sin(X0[2])
    expected_xy = X0[:2] + np.stack([c * dx[:, 0] - s * dx[:, 1], s * dx[:, 0] + c * dx[:, 1]], axis=1)
    np.testing.assert_allclose(states[:, 1, :2], expected_xy, atol=1e-5)
    np.testing.assert_allclose(states[:, 1, 2], X0[2] + dx[:, 2], atol=1e-5)


def test_unicycle_follows_the_commanded_arc():
    controls = np.tile(np.array([2.0, 0.5], np.float32), (1, 10, 1))
    states = terrafe.rollout_unicycle(np.zeros(6), controls, 0.1)
    # After 1 s at v = 2, w = 0.5: heading 0.5 rad, on a circle of radius 4 m.
    np.testing.assert_allclose(states[0, -1, 2], 0.5, atol=1e-6)
    np.testing.assert_allclose(states[0, -1, :2], [4 * np.sin(0.5), 4 * (1 - np.cos(0.5))], atol=1e-5)


def test_concurrent_calls_on_one_engine_are_serialised(fe_model):
    engine = terrafe.RolloutEngine(fe_model, max_samples=256, num_threads=1)
    controls = random_controls(256, 40, seed=3)
    expected = engine.rollout(X0, controls, 0.1, ALPHA)
    results = [None] * 4

    def work(i):
        results[i] = engine.rollout(X0, controls, 0.1, ALPHA)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        np.testing.assert_array_equal(r, expected)


def test_rollout_errors(fe_model):
    engine = terrafe.RolloutEngine(fe_model, max_samples=16, num_threads=1)
    with pytest.raises(ValueError, match=r"controls: expected shape \[n, n, 2\]"):
        engine.rollout(X0, np.zeros((4, 5, 3), np.float32), 0.1, ALPHA)
    with pytest.raises(ValueError, match="x0"):
        engine.rollout(X0[:4], np.zeros((4, 5, 2), np.float32), 0.1, ALPHA)
    with pytest.raises(ValueError, match="16"):  # K above the engine's capacity names it
        engine.rollout(X0, np.zeros((17, 5, 2), np.float32), 0.1, ALPHA)
    with pytest.raises(ValueError):
        engine.rollout(X0, np.zeros((4, 5, 2), np.float32), 0.0, ALPHA)
    if fe_model.prior is None:
        with pytest.raises(ValueError, match="no prior"):
            engine.rollout(X0, np.zeros((4, 5, 2), np.float32), 0.1)
    with pytest.raises(ValueError, match="precision"):
        terrafe.RolloutEngine(fe_model, precision="fp8")


def test_no_model_and_non_finite_controls_are_refused(fe_model):
    # None used to reach the C++ constructors as a null model (a segfault).
    with pytest.raises(TypeError, match="RolloutEngine: model must be a terrafe.Model"):
        terrafe.RolloutEngine(None)
    with pytest.raises(TypeError, match="rollout_reference: model must be a terrafe.Model"):
        terrafe.rollout_reference(None, X0, np.zeros((1, 2, 2), np.float32), 0.1)
    engine = terrafe.RolloutEngine(fe_model, max_samples=4, num_threads=1)
    controls = random_controls(3, 5, seed=4)
    controls[1, 3, 0] = np.nan
    # The reference rollout used to read a NaN control as 0 and return finite states.
    with pytest.raises(ValueError, match=r"controls\[1, 3, 0\] is not finite"):
        terrafe.rollout_reference(fe_model, X0, controls, 0.1, ALPHA)
    with pytest.raises(ValueError, match=r"controls\[1, 3, 0\] is not finite"):
        engine.rollout(X0, controls, 0.1, ALPHA)
    controls[1, 3, 0] = 0.0
    controls[2, 4, 1] = np.inf
    with pytest.raises(ValueError, match=r"controls\[2, 4, 1\] is not finite"):
        terrafe.rollout_unicycle(X0, controls, 0.1)
    with pytest.raises(ValueError, match=r"x0\[3\] is not finite"):
        engine.rollout(np.array([0, 0, 0, np.nan, 0, 0]), random_controls(1, 2), 0.1, ALPHA)
