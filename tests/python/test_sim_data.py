"""terrafe.Simulator, World, collect, read_log and read_transitions."""

import numpy as np
import pytest

import terrafe


def test_simulator_drives_and_collides():
    world = terrafe.World("scene0", trees=[[6.0, 0.0, 0.4]], waypoints=[[3.0, 0.0, 1.0]])
    sim = terrafe.Simulator(world)
    sim.reset()
    for _ in range(60):
        state = sim.step([2.0, 0.0], 0.1)
    assert sim.next_waypoint == 1  # passed x = 3
    assert sim.in_contact and sim.collisions.shape == (1, 6) and sim.collisions[0, 5] == 0
    assert state[0] < 6.0 - 0.4  # stopped at the tree, not through it
    np.testing.assert_allclose(sim.time, 6.0)
    np.testing.assert_array_equal(world.trees, [[6.0, 0.0, 0.4]])


def test_ice_slides_more_than_pavement():
    ends = {}
    for terrain in ("scene0", "scene1"):
        sim = terrafe.Simulator(terrain=terrain)
        sim.reset([0, 0, 0, 3.0, 0, 0])
        ends[terrain] = np.array([sim.step([3.0, 1.0], 0.1) for _ in range(20)])
    # The same 2 s turn at 3 m/s: on pavement the tires hold (|vy| < 0.2 m/s), on ice the
    # robot slides sideways at more than 1 m/s.
    assert np.abs(ends["scene0"][:, 4]).max() < 0.2
    assert np.abs(ends["scene1"][:, 4]).max() > 1.0


def test_forest_world_is_seeded():
    a, b = terrafe.forest_world(seed=4), terrafe.forest_world(seed=4)
    np.testing.assert_array_equal(a.trees, b.trees)
    assert a.trees.shape[1] == 3 and len(a.trees) > 10
    assert not np.array_equal(a.trees, terrafe.forest_world(seed=5).trees)
    assert a.terrain_at(10, 0) == "scene1"


def test_collect_then_read(tmp_path):
    rows = terrafe.collect(str(tmp_path / "run"), scene="scene6", duration_s=20.0, seed=2)
    log = terrafe.read_log(str(tmp_path / "run"))
    assert log["odom"].shape == (rows, 8) and rows >= 20 * 50
    assert log["odom_columns"][2] == "xPos" and log["cmd_vel"].shape[1] == 7
    np.testing.assert_allclose(np.diff(log["odom"][:, 1]), 0.02, atol=1e-9)  # 50 Hz stamps
    sets = terrafe.read_transitions(str(tmp_path / "run"), scene="scene6")
    assert sets[0]["scene"] == "scene6"
    n = len(sets[0]["dt"])
    assert sets[0]["states"].shape == (n, 6) and sets[0]["deltas"].shape == (n, 6)
    np.testing.assert_allclose(sets[0]["dt"], 0.1, atol=0.011)


def test_bad_logs_raise_input_errors_naming_the_line(tmp_path):
    run = tmp_path / "bad"
    run.mkdir()
    (run / "odom.csv").write_text("Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel\n0,0,0,0,0,abc,0,0\n")
    (run / "cmd_vel.csv").write_text("Time,linear.x,linear.y,linear.z,angular.x,angular.y,angular.z\n0,0,0,0,0,0,0\n")
    with pytest.raises(terrafe.InputError, match=r"odom.csv:2: field 'xVel'"):
        terrafe.read_log(str(run))
    with pytest.raises(terrafe.Error):
        terrafe.read_log(str(tmp_path / "missing"))
    with pytest.raises(terrafe.Error, match="unknown terrain"):
        terrafe.Simulator(terrain="lava")
    with pytest.raises(terrafe.OptionsError, match="physics_dt_s"):
        terrafe.Simulator(physics_dt_s=0.1)


def test_contact_side_is_the_bumper():
    world = terrafe.World("scene0", trees=[[4.0, 0.0, 0.4]])
    sim = terrafe.Simulator(world)
    sim.reset()
    assert sim.contact_side == 0
    for _ in range(40):
        sim.step([2.0, 0.0], 0.1)
    assert sim.contact_side == 1  # the tree is ahead
    sim.reset([6.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    for _ in range(40):
        sim.step([-1.0, 0.0], 0.1)
    assert sim.in_contact and sim.contact_side == -1  # reversed into it
