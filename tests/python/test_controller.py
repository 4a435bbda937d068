"""terrafe.Controller: the adaptive controller's step, diagnostics dict, reset and errors."""

import numpy as np
import pytest

import terrafe

if not hasattr(terrafe, "Controller"):
    pytest.skip("no adaptive controller in this build", allow_module_level=True)

SMALL = "controller: {batch_size: 64, time_steps: 20}\nrollout: {num_threads: 1}\n"
PRIOR = np.array([0.4, 0.3, 0.2, 0.1])


@pytest.fixture()
def setup(fe_model):
    controller = terrafe.Controller(fe_model, config_yaml=SMALL, prior=PRIOR)
    world = terrafe.forest_world(seed=2, terrain="ice")
    controller.set_scene(world)
    sim = terrafe.Simulator(world)
    sim.reset()
    return controller, sim


def test_step_returns_a_bounded_command_and_diagnostics(setup):
    controller, sim = setup
    assert controller.adapts and controller.dt_s == pytest.approx(0.1)
    np.testing.assert_array_equal(controller.coefficients, PRIOR)
    steps = []
    for _ in range(30):
        controller.set_next_waypoint(sim.next_waypoint)
        step = controller.step(sim.state, sim.time, contact_side=sim.contact_side)
        steps.append(step)
        sim.step(step["command"], controller.dt_s)
    first, last = steps[0], steps[-1]
    assert first["mode"] == "mppi" and first["reason"] == "ok" and not first["adapted"]
    v, w = last["command"]
    config = controller.config
    assert np.isfinite([v, w]).all() and -1.0 <= v <= 3.0 and abs(w) <= 1.5  # the default control bounds
    assert 1.0 <= last["mppi"]["effective_sample_size"] <= 64
    assert last["mppi"]["num_finite"] == 64
    assert last["adapted"] and last["adaptation"]["samples_seen"] == 29
    assert last["coefficients"].shape == (4,)
    assert set(last["timings_ms"]) == {"adapt", "recovery", "plan", "total"}
    assert isinstance(config, dict) and "batch_size: 64" in controller.config_yaml
    controller.reset()
    np.testing.assert_array_equal(controller.coefficients, PRIOR)


def test_node_controller_does_not_adapt(node_model):
    controller = terrafe.Controller(node_model, config_yaml=SMALL)
    controller.set_goal(np.array([[10.0, 0.0, 1.0]]))
    step = controller.step(np.zeros(6), 0.0)
    assert not controller.adapts and step["adaptation"] is None and step["coefficients"].shape == (0,)


def test_controller_errors_carry_terrafe_messages(fe_model, tmp_path):
    with pytest.raises(terrafe.OptionsError, match="batchsize"):
        terrafe.Controller(fe_model, config_yaml="controller: {batchsize: 64}\n")
    with pytest.raises(terrafe.Error, match="missing.yaml"):
        terrafe.Controller(fe_model, config_file=str(tmp_path / "missing.yaml"))
    with pytest.raises(ValueError, match=r"coefficients: expected shape \[4\]"):
        terrafe.Controller(fe_model, config_yaml=SMALL, prior=[1.0, 2.0])
    controller = terrafe.Controller(fe_model, config_yaml=SMALL, prior=PRIOR)
    with pytest.raises(ValueError, match=r"state: expected shape \[6\]"):
        controller.step(np.zeros(5), 0.0)
    with pytest.raises(ValueError, match=r"waypoints: expected shape \[n, 3\]"):
        controller.set_goal(np.zeros((2, 2)))


def test_controller_refuses_no_model_no_goal_and_a_bad_contact_side(fe_model):
    # None used to reach the C++ constructor as a null model (a segfault).
    with pytest.raises(TypeError, match="Controller: model must be a terrafe.Model"):
        terrafe.Controller(None, config_yaml=SMALL)
    controller = terrafe.Controller(fe_model, config_yaml=SMALL, prior=PRIOR)
    # Without a route the controller used to drive at 0.05 m/s with status "ok".
    with pytest.raises(terrafe.Error, match="no goal"):
        controller.step(np.zeros(6), 0.0)
    with pytest.raises(ValueError, match="at least one waypoint"):
        controller.set_goal(np.zeros((0, 3)))
    controller.set_goal(np.array([[10.0, 0.0, 1.0]]))
    for side in (7, -2, 2):
        with pytest.raises(ValueError, match=f"contact_side = {side}"):
            controller.step(np.zeros(6), 0.0, contact_side=side)
    step = controller.step(np.zeros(6), 0.0, contact_side=0)
    assert step["mode"] == "mppi" and step["mppi"]["status"] == "ok"
    # A scene without waypoints clears the route again.
    controller.set_scene(trees=np.array([[5.0, 5.0, 0.3]]))
    with pytest.raises(terrafe.Error, match="no goal"):
        controller.step(np.zeros(6), 0.1)


def test_an_invalid_config_file_is_an_input_error_naming_file_and_line(fe_model, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller:\n  batchsize: 64\n")
    with pytest.raises(terrafe.InputError, match=rf"{bad}:2: unknown key 'controller.batchsize'"):
        terrafe.Controller(fe_model, config_file=str(bad))
    with pytest.raises(terrafe.InputError, match="/dev/zero: not a regular file"):
        terrafe.Controller(fe_model, config_file="/dev/zero")
