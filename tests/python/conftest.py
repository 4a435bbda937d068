"""Shared fixtures of the Python tests: the tiny models of the ctest fixture
python.tiny_models (tests/python/make_tiny_models.sh) and the C++ reference program."""

import os
import pathlib

import numpy as np
import pytest

import terrafe


def _env_path(name):
    value = os.environ.get(name)
    if not value:
        pytest.skip(f"{name} is not set (run these tests through ctest)")
    return pathlib.Path(value)


@pytest.fixture(scope="session")
def tiny_dir():
    path = _env_path("TERRAFE_TINY_MODELS")
    if not (path / "fe").is_dir():
        pytest.fail(f"{path}/fe missing: the python.tiny_models fixture did not run")
    return path


@pytest.fixture(scope="session")
def fe_model(tiny_dir):
    return terrafe.load_model(str(tiny_dir / "fe"))


@pytest.fixture(scope="session")
def node_model(tiny_dir):
    return terrafe.load_model(str(tiny_dir / "node"))


@pytest.fixture(scope="session")
def reference_program():
    return _env_path("TERRAFE_PY_REFERENCE")


def random_inputs(n, seed=0, dt=0.1):
    """Model inputs in the ranges the robot drives in: states [n, 6], commands [n, 2], dt [n]."""
    rng = np.random.default_rng(seed)
    states = np.zeros((n, 6))
    states[:, 0:3] = rng.uniform(-10, 10, (n, 3))  # pose: ignored by the models
    states[:, 3] = rng.uniform(-1, 5, n)
    states[:, 4] = rng.uniform(-1, 1, n)
    states[:, 5] = rng.uniform(-1.5, 1.5, n)
    commands = np.stack([rng.uniform(0, 5, n), rng.uniform(-1.1, 1.1, n)], axis=1)
    return states, commands, dt * rng.uniform(0.8, 1.2, n)


def random_controls(num_samples, horizon, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0, 3, (num_samples, horizon))
    w = rng.uniform(-1, 1, (num_samples, horizon))
    return np.stack([v, w], axis=2).astype(np.float32)
