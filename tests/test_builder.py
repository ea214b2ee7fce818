"""MJCF from physical parameters, task files, and one's own model from the command line."""

import json

import mujoco
import numpy as np
import pytest

import rompla
from rompla.cli import main
from rompla.plants.builder import cartpole_mjcf, pendulum_mjcf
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
