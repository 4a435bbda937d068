"""terrafe.load_model, Model.predict / regressors / fit_coefficients and the estimators."""

import json

import numpy as np
import pytest

import terrafe
from conftest import random_inputs

ALPHA = np.array([0.7, -0.2, 0.4, 0.1])


def test_load_reports_the_architecture(fe_model, node_model, tiny_dir):
    assert fe_model.kind == "fe" and fe_model.num_bases == 4 and fe_model.hidden == [16, 16]
    assert node_model.kind == "node" and node_model.num_bases == 1
    assert fe_model.manifest["model"]["num_bases"] == 4
    # The run folder, its checkpoint folder and the manifest all load the same model.
    manifest = "model.json" if (tiny_dir / "fe" / "checkpoint" / "model.json").exists() else "manifest.json"
    for path in (tiny_dir / "fe" / "checkpoint", tiny_dir / "fe" / "checkpoint" / manifest):
        other = terrafe.load_model(str(path))
        s, u, dt = random_inputs(5)
        np.testing.assert_array_equal(other.predict(s, u, dt, ALPHA), fe_model.predict(s, u, dt, ALPHA))


def test_predict_is_the_regressors_times_alpha(fe_model):
    s, u, dt = random_inputs(50, seed=1)
    dx = fe_model.predict(s, u, dt, ALPHA)
    g = fe_model.regressors(s, u, dt)
    assert dx.shape == (50, 6) and dx.dtype == np.float64 and g.shape == (50, 6, 4)
    np.testing.assert_allclose(dx, g @ ALPHA, rtol=1e-12, atol=1e-15)
    # Pose-invariant: the pose columns do not matter.
    moved = s.copy()
    moved[:, 0:3] += 5.0
    np.testing.assert_array_equal(fe_model.predict(moved, u, dt, ALPHA), dx)


def test_scalar_dt_equals_a_constant_array(fe_model):
    s, u, _ = random_inputs(8)
    np.testing.assert_array_equal(fe_model.predict(s, u, 0.1, ALPHA), fe_model.predict(s, u, np.full(8, 0.1), ALPHA))


def test_node_ignores_coefficients(node_model):
    s, u, dt = random_inputs(8)
    np.testing.assert_array_equal(node_model.predict(s, u, dt), node_model.predict(s, u, dt, [3.0]))


def test_fit_with_the_true_prior_returns_it(fe_model):
    # (Γ + λI) α = Γ α* + λ α*  has the solution α = α*, whatever λ and the excitation.
    s, u, dt = random_inputs(200, seed=2)
    targets = fe_model.predict(s, u, dt, ALPHA)
    alpha, diagnostics = fe_model.fit_coefficients(s, u, dt, targets, prior=ALPHA)
    np.testing.assert_allclose(alpha, ALPHA, rtol=0, atol=1e-9)
    assert diagnostics["effective_samples"] == 200
    assert diagnostics["max_eigenvalue"] >= diagnostics["min_eigenvalue"] >= 0


def test_batch_ridge_on_regressors_equals_fit_coefficients(fe_model):
    s, u, dt = random_inputs(100, seed=3)
    targets = fe_model.predict(s, u, dt, ALPHA) + np.random.default_rng(0).normal(0, 1e-3, (100, 6))
    alpha, _ = fe_model.fit_coefficients(s, u, dt, targets)
    alpha2, _ = terrafe.batch_ridge(fe_model.regressors(s, u, dt), targets, fe_model.ridge_lambda)
    np.testing.assert_array_equal(alpha, alpha2)


def test_recursive_ls_sample_by_sample_equals_batched_update(fe_model):
    s, u, dt = random_inputs(60, seed=4)
    g = fe_model.regressors(s, u, dt)
    y = g @ ALPHA
    one = terrafe.RecursiveLs(4, forgetting=0.95, ridge_lambda=1e-3)
    for i in range(60):
        one.update(g[i], y[i])
    batched = terrafe.RecursiveLs(4, forgetting=0.95, ridge_lambda=1e-3)
    batched.update(g, y)
    np.testing.assert_array_equal(one.coefficients, batched.coefficients)
    np.testing.assert_allclose(one.effective_samples, (1 - 0.95**60) / (1 - 0.95), rtol=1e-12)
    assert one.covariance.shape == (4, 4)
    # With the true prior the estimate never leaves it.
    anchored = terrafe.RecursiveLs(4, 0.95, 1e-3, prior=ALPHA)
    np.testing.assert_allclose(anchored.update(g, y), ALPHA, atol=1e-9)


def test_online_adapter_learns_from_odometry(fe_model, tiny_dir):
    sets = terrafe.read_transitions(str(tiny_dir / "logs" / "scene1"))
    t = sets[0]
    adapter = terrafe.OnlineAdapter(fe_model, prior=np.full(4, 0.25))
    np.testing.assert_array_equal(adapter.coefficients, np.full(4, 0.25))
    for i in range(30):
        x_next = sets[0]["states"][i + 1]
        summary = adapter.update(t["states"][i], t["commands"][i], t["dt"][i], x_next)
    assert summary["samples_seen"] == 30
    assert summary["status"] in ("ok", "low-excitation")
    assert np.all(np.isfinite(adapter.coefficients))
    adapter.reset()
    np.testing.assert_array_equal(adapter.coefficients, np.full(4, 0.25))


def test_mean_terrain_coefficients_and_with_prior(fe_model, tiny_dir):
    logs = [str(tiny_dir / "logs" / scene) for scene in ("scene0", "scene1")]
    prior = terrafe.mean_terrain_coefficients(fe_model, logs)
    assert prior.shape == (4,) and np.all(np.isfinite(prior))
    # The runtime model file carries the training scenes' prior (the same two scenes here).
    if fe_model.prior is not None:
        assert fe_model.prior.shape == (4,) and np.all(np.isfinite(fe_model.prior))
    with_prior = fe_model.with_prior(prior)
    np.testing.assert_array_equal(with_prior.prior, prior)
    s, u, dt = random_inputs(5)
    np.testing.assert_array_equal(with_prior.predict(s, u, dt), fe_model.predict(s, u, dt, prior))


def test_bad_arguments_raise_with_terrafe_messages(fe_model, tmp_path):
    s, u, dt = random_inputs(4)
    with pytest.raises(ValueError, match=r"states: expected shape \[n, 6\], got \[4, 5\]"):
        fe_model.predict(s[:, :5], u, dt, ALPHA)
    with pytest.raises(ValueError, match=r"commands: expected shape \[4, 2\], got \[3, 2\]"):
        fe_model.predict(s, u[:3], dt, ALPHA)
    with pytest.raises(ValueError, match="coefficients: expected shape"):
        fe_model.predict(s, u, dt, [1.0, 2.0])
    if fe_model.prior is None:
        with pytest.raises(ValueError, match="no prior"):
            fe_model.predict(s, u, dt)
    with pytest.raises(ValueError, match="dt"):
        fe_model.predict(s, u, -0.1, ALPHA)
    with pytest.raises(ValueError, match="not finite"):
        fe_model.predict(s, u, dt, [np.nan, 0, 0, 0])
    # Checkpoint or runtime-model errors, both naming the path.
    with pytest.raises(terrafe.Error, match=str(tmp_path)):
        terrafe.load_model(str(tmp_path))
    for name in ("manifest.json", "model.json"):
        (tmp_path / name).write_text(json.dumps({"format": "something else"}))
    with pytest.raises(terrafe.Error, match=str(tmp_path)):
        terrafe.load_model(str(tmp_path))
    with pytest.raises(terrafe.OptionsError):
        terrafe.OnlineAdapter(fe_model, forgetting=1.5)
    with pytest.raises(ValueError):
        terrafe.RecursiveLs(4, forgetting=2.0)
    # terrafe.Error is the common base, itself a RuntimeError.
    assert issubclass(terrafe.CheckpointError, terrafe.Error) and issubclass(terrafe.Error, RuntimeError)


def test_the_module_loads_no_libtorch():
    # The module binds the runtime only (models, adapt, control, sim, data): no LibTorch.
    maps = open("/proc/self/maps").read()
    assert "libtorch" not in maps and "libc10" not in maps


def test_estimators_refuse_non_finite_samples_and_keep_their_state(fe_model):
    s, u, dt = random_inputs(20, seed=5)
    g = fe_model.regressors(s, u, dt)
    y = g @ ALPHA
    for estimator in (terrafe.RecursiveLs(4, forgetting=0.95), terrafe.SlidingWindowLs(4, capacity=10)):
        before = estimator.update(g[:10], y[:10])
        bad_g, bad_y = g[10:].copy(), y[10:].copy()
        bad_y[3, 2] = np.nan
        # One NaN sample used to leave RecursiveLs's α NaN for ever.
        with pytest.raises(ValueError, match="y: sample 3 .*not finite"):
            estimator.update(bad_g, bad_y)
        bad_g[0, 1, 1] = np.inf
        with pytest.raises(ValueError, match="g: sample 0 .*not finite"):
            estimator.update(bad_g, y[10:])
        # Nothing of the refused batch was added.
        np.testing.assert_array_equal(estimator.coefficients, before)
        assert np.all(np.isfinite(estimator.update(g[10:], y[10:])))
    with pytest.raises(TypeError, match="OnlineAdapter: model must be a terrafe.Model"):
        terrafe.OnlineAdapter(None)
