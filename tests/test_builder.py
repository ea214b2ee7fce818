"""MJCF from physical parameters, task files, and one's own model from the command line."""

import json

import mujoco
import numpy as np
import pytest

import rompla
from rompla.cli import main
from rompla.plants.builder import cart_double_pole_mjcf, cartpole_mjcf, pendulum_mjcf, two_link_mjcf
from rompla.plants.cartpole import CartPoleParams
from rompla.tasks.task_file import load_task


def _plant(text, **kwargs):
    return rompla.MujocoPlant(mujoco.MjModel.from_xml_string(text), **kwargs)


def test_the_built_in_cartpole_is_one_call_of_the_builder():
    built = _plant(cartpole_mjcf(), state=rompla.plants.cartpole.CARTPOLE_STATE)
    shipped = rompla.cartpole_plant()
    a, b = CartPoleParams.from_model(built.model), CartPoleParams.from_model(shipped.model)
    for field in vars(a):
        assert getattr(a, field) == pytest.approx(getattr(b, field), rel=1e-12), field
    assert built.dt == shipped.dt and built.state_names == shipped.state_names
    np.testing.assert_array_equal(built.state_high, shipped.state_high)
    np.testing.assert_array_equal(built.action_high, shipped.action_high)
    actions = np.random.default_rng(0).uniform(-10, 10, (100, 1))
    start = np.array([-np.pi, 0.0, 0.0, 2.0])
    x, _ = built.rollout(start, actions)
    y, _ = shipped.rollout(start, actions)
    np.testing.assert_allclose(x, y, atol=1e-9)


def test_builder_parameters_reach_the_model():
    plant = _plant(cartpole_mjcf(cart_mass=2.0, pole_mass=0.5, pole_length=0.6, force_limit=7.0))
    params = CartPoleParams.from_model(plant.model)
    assert params.cart_mass == pytest.approx(2.0) and params.pole_mass == pytest.approx(0.5)
    assert params.half_length == pytest.approx(0.3)
    np.testing.assert_array_equal(plant.action_high, [7.0])
    pendulum = _plant(pendulum_mjcf(mass=0.4, length=0.8, torque_limit=0.5))
    m = pendulum.model
    # about the hinge a uniform rod has m L^2 / 3
    inertia = m.body_inertia[1, 1] + m.body_mass[1] * m.body_ipos[1, 2] ** 2
    assert inertia == pytest.approx(0.4 * 0.8**2 / 3, rel=1e-12)
    assert pendulum.periodic.tolist() == [True, False]
    with pytest.raises(ValueError, match="pole_mass"):
        cartpole_mjcf(pole_mass=0.0)
    with pytest.raises(ValueError, match="damping"):
        pendulum_mjcf(damping=-1.0)


def test_two_link_chains_and_their_motors():
    arm = _plant(two_link_mjcf(masses=(1.0, 0.5), lengths=(0.6, 0.4), torque_limits=(5.0, 2.0)))
    assert arm.state_names == ("shoulder", "elbow", "shoulder_dot", "elbow_dot")
    assert arm.action_names == ("shoulder_motor", "elbow_motor")
    np.testing.assert_array_equal(arm.action_high, [5.0, 2.0])
    assert arm.periodic.tolist() == [True, True, False, False]
    pendubot = _plant(two_link_mjcf(torque_limits=(3.0, None)))
    acrobot = _plant(two_link_mjcf(torque_limits=(None, 3.0)))
    assert pendubot.action_names == ("shoulder_motor",) and acrobot.action_names == ("elbow_motor",)
    # upright and at rest is an equilibrium; tipped, gravity pulls the arm down
    x, _ = arm.rollout(np.zeros(4), np.zeros((10, 2)))
    np.testing.assert_allclose(x[0, -1], 0.0, atol=1e-12)
    x, _ = arm.rollout(np.array([0.1, 0.0, 0.0, 0.0]), np.zeros((10, 2)))
    assert x[0, -1, 0] > 0.1 and x[0, -1, 2] > 0
    cdp = _plant(cart_double_pole_mjcf(rail=3.0))
    assert cdp.state_names == (
        "slider", "hinge_1", "hinge_2", "slider_dot", "hinge_1_dot", "hinge_2_dot"
    )  # fmt: skip
    np.testing.assert_array_equal(cdp.state_high[:3], [3.0, np.pi, np.pi])
    with pytest.raises(ValueError, match="no motor"):
        two_link_mjcf(torque_limits=(None, None))
    with pytest.raises(ValueError, match=r"lengths\[1\]"):
        two_link_mjcf(lengths=(0.5, 0.0))
    with pytest.raises(ValueError, match="elbow torque limit"):
        two_link_mjcf(torque_limits=(1.0, -1.0))


def test_scene_poses_the_links_by_forward_kinematics():
    l1, l2 = 0.6, 0.4
    arm = _plant(two_link_mjcf(lengths=(l1, l2)))
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (5, 2))
    scene = arm.scene(np.concatenate([q, np.zeros((5, 2))], axis=1))
    assert scene.names == ("upper", "lower") and scene.kinds == ("capsule", "capsule")
    np.testing.assert_allclose(scene.sizes[:, 1], [l1 / 2, l2 / 2])
    # a hinge about y turns the link's +z into (sin q, 0, cos q)
    upper = l1 / 2 * np.stack([np.sin(q[:, 0]), 0 * q[:, 0], np.cos(q[:, 0])], axis=1)
    a = q[:, 0] + q[:, 1]
    lower = 2 * upper + l2 / 2 * np.stack([np.sin(a), 0 * a, np.cos(a)], axis=1)
    np.testing.assert_allclose(scene.positions[:, 0], upper, atol=1e-12)
    np.testing.assert_allclose(scene.positions[:, 1], lower, atol=1e-12)
    # the capsule's axis (either way along it) is the link's direction
    along = np.einsum(
        "ti,ti->t", scene.rotations[:, 1, [0, 2], 2], np.stack([np.sin(a), np.cos(a)], 1)
    )
    np.testing.assert_allclose(np.abs(along), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match="trailing dimension 4"):
        arm.scene(np.zeros((3, 2)))


TASK = """
name = "pendulum-swingup"
horizon = 6.0
start = {hinge = 3.14, hinge_dot = 0.0}
goal = [0.0, 0.0]
tolerance = {hinge = 0.2, hinge_dot = 1.0}
sample_low = {hinge = -3.14159, hinge_dot = -10.0}
sample_high = {hinge = 3.14159, hinge_dot = 10.0}
[hold]
names = ["hinge"]
seconds = 1.0
[settings]
kipla = {max_iterations = 60}
"""


def test_task_file_round_trip_and_errors(tmp_path):
    plant = _plant(pendulum_mjcf())
    path = tmp_path / "t.toml"
    path.write_text(TASK)
    task, settings = load_task(path, plant)
    assert task.name == "pendulum-swingup" and task.horizon == 6.0
    np.testing.assert_array_equal(task.start, [3.14, 0.0])
    np.testing.assert_allclose(task.weights, 2.0 / np.array([2 * 3.14159, 20.0]))
    assert task.hold == rompla.Hold(("hinge",), seconds=1.0) and task.periodic.tolist() == [
        True,
        False,
    ]
    assert settings == {"kipla": {"max_iterations": 60}}
    assert rompla.Task.from_dict(task.to_dict()).hold == task.hold
    for text, match in [
        (TASK.replace("horizon = 6.0\n", ""), r"missing field\(s\) \['horizon'\]"),
        (
            TASK.replace("start = {hinge = 3.14, hinge_dot = 0.0}", "start = {hinge = 3.14}"),
            "start must name every state",
        ),
        (TASK.replace("goal = [0.0, 0.0]", "goal = [0.0]"), "goal must have 2 values"),
        ("speed = 3\n" + TASK, r"unknown field\(s\) \['speed'\]"),
        (TASK.replace('names = ["hinge"]', 'names = ["elbow"]'), "not state names"),
        ("start = [", "not a TOML task file"),
    ]:
        path.write_text(text)
        with pytest.raises(ValueError, match=match):
            load_task(path, plant)
    with pytest.raises(FileNotFoundError):
        load_task(tmp_path / "none.toml", plant)


def test_own_pendulum_learned_from_the_command_line_with_the_defaults(tmp_path):
    """A small generated pendulum (torque 0.6 x m g L / 2: it must pump), learned end to end
    with the derived settings; then `rompla eval` and `rompla plot` on its folder."""
    mass, length = 0.5, 0.5
    mjcf = tmp_path / "pendulum.xml"
    mjcf.write_text(
        pendulum_mjcf(mass=mass, length=length, torque_limit=0.6 * mass * 9.8 * length / 2)
    )
    task = tmp_path / "task.toml"
    task.write_text(TASK.replace("[settings]\nkipla = {max_iterations = 60}\n", ""))
    out = tmp_path / "run"
    status = main(["learn", str(mjcf), "--task", str(task), "--out", str(out), "--quiet"])
    summary = json.loads((out / "summary.json").read_text())
    assert status == 0 and summary["success"], summary
    settings = json.loads((out / "settings.json").read_text())
    assert settings["kipla"]["planner"]["hold_steps"] == 3  # 6 s / 100 over 20 ms
    report = tmp_path / "eval.json"
    assert (
        main(
            [
                "eval",
                str(out),
                "--noise",
                "0.05",
                "--episodes",
                "5",
                "--seconds",
                "6",
                "--json",
                str(report),
            ]
        )
        == 0
    )
    assert json.loads(report.read_text())["success_rate"] >= 0.8
    assert main(["plot", str(out), "--out", str(tmp_path / "png")]) == 0
    assert any((tmp_path / "png").glob("*.png"))
    assert main(["learn", str(mjcf), "--out", str(out)]) == 2  # an MJCF needs its task file
