"""Rerun recordings and PNG figures of a short learning run."""

import inspect
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from rompla.cli import main
from rompla.viz import NullLogger
from rompla.viz.logger import Logger, split_at_wraps
from rompla.viz.rerun_logger import RerunLogger


@pytest.fixture
def recorded_run(mountain_car_learned):
    return mountain_car_learned, mountain_car_learned / "run.rrd"


def _rerun_cli() -> str:
    found = Path(sys.executable).with_name("rerun")
    return str(found) if found.is_file() else shutil.which("rerun")


def test_rrd_verifies(recorded_run):
    _, rrd = recorded_run
    cli = _rerun_cli()
    assert cli, "the rerun CLI comes with rerun-sdk"
    subprocess.run([cli, "analytics", "disable"], capture_output=True, check=False)
    done = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_rrd_holds_the_papers_figures(recorded_run):
    out, rrd = recorded_run
    reader = RrdReader(rrd)
    assert reader.blueprints(), "the viewer should open with the rompla layout"
    rows: dict[str, int] = {}
    for chunk in reader.stream().to_chunks():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    iterations = json.loads((out / "phase1.json").read_text())["iterations"]
    episodes = json.loads((out / "phase2.json").read_text())["episodes"]
    # one tree, plan and execution per iteration, on the (position, velocity) projection
    for part in ("tree", "plan", "executed"):
        assert rows[f"/phase1/projection/position-velocity/{part}"] == iterations
    assert rows["/phase1/errors/final_error"] == iterations
    assert rows["/model/receptive_fields"] == iterations + episodes
    assert rows["/phase2/tracking_mse"] == episodes
    # the stop rule's count per episode, and the decision once, when learning stopped
    assert rows["/phase2/successes_in_a_row"] == episodes
    assert rows["/phase2/pending_steps"] == episodes
    held = json.loads((out / "phase2.json").read_text())["per_episode"]
    assert rows.get("/phase2/hold_spread", 0) == sum(e["hold_spread"] is not None for e in held)
    solved = json.loads((out / "phase2.json").read_text())["success"]
    assert rows.get("/phase2/stop", 0) == (1 if solved else 0)
    assert rows["/plant/state/position"] > 10 and rows["/plant/action/force"] > 10
    assert any(path.startswith("/reference/smoothed/") for path in rows)


def test_png_figures(recorded_run, tmp_path):
    out, _ = recorded_run
    assert main(["plot", str(out), "--out", str(tmp_path)]) == 0
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == [
        "phase1_errors.png",
        "phase2_errors.png",
        "states.png",
        "tree_position-velocity.png",
    ]
    from matplotlib.image import imread

    for name in pngs:
        image = imread(tmp_path / name)
        assert image.shape[0] > 200 and image.shape[1] > 300
        assert image[..., :3].std() > 0.05  # not a blank canvas


def test_split_at_wraps():
    points = np.array([[3.0, 0.0], [3.1, 1.0], [-3.1, 2.0], [-3.0, 3.0]])
    pieces = split_at_wraps(points, np.array([True, False]))
    assert [len(p) for p in pieces] == [2, 2]
    assert len(split_at_wraps(points, np.array([False, False]))) == 1


def test_a_replan_is_recorded_with_its_tree_and_reference(tmp_path, mountain_car):
    """A controller re-planning at a reset, its start logged as phase 2 logs it."""
    import rompla
    from rompla.phases.settings import derive_settings

    plant, task = mountain_car
    settings = derive_settings(plant, task)
    replan = rompla.ReplanConfig(planner=settings.kipla.planner, regulate_periods=0)
    controller = rompla.Controller.for_plant(None, plant, task, rng=0, replan=replan)
    controller.reset(task.start)
    choice = controller.last_start
    assert choice.kind == "plan"
    rrd = tmp_path / "replan.rrd"
    with RerunLogger("rompla-test", save_path=rrd) as logger:
        logger.log_replan(3, choice, controller.reference, task=task)
        # two re-plans ahead in episode 4 (the same tree twice serves to draw)
        logger.log_replan_ahead(4, [choice.plan, choice.plan], task=task)
    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream().to_chunks():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    for part in ("tree", "reference"):
        assert rows[f"/phase2/replan/projection/position-velocity/{part}"] == 1
    assert rows["/phase2/replan"] == 1
    for k in (0, 1):
        for part in ("tree", "path"):
            assert rows[f"/phase2/replan_ahead/{k}/projection/position-velocity/{part}"] == 1
    assert rows["/phase2/replan_ahead"] == 1


def _protocol_methods() -> dict:
    """The methods of the :class:`Logger` protocol, by name."""
    return {
        name: member
        for name, member in vars(Logger).items()
        if inspect.isfunction(member) and not name.startswith("_")
    }


def _arguments(signature: inspect.Signature) -> tuple[list, dict]:
    """Distinct placeholder arguments for every parameter (but ``self``) of a protocol method."""
    args, kwargs = [], {}
    for param in list(signature.parameters.values())[1:]:
        if param.kind is param.KEYWORD_ONLY:
            kwargs[param.name] = object()
        else:
            args.append(object())
    return args, kwargs


@pytest.mark.parametrize("logger_class", [NullLogger, RerunLogger])
def test_loggers_implement_the_protocol(logger_class):
    methods = _protocol_methods()
    assert set(methods) == {
        "log_run",
        "log_scene",
        "log_kipla_iteration",
        "log_reference",
        "log_phase2_episode",
        "log_replan",
        "log_replan_ahead",
        "close",
    }
    for name, method in methods.items():
        implementation = getattr(logger_class, name, None)
        assert callable(implementation), f"{logger_class.__name__} lacks {name}"
        args, kwargs = _arguments(inspect.signature(method))
        # raises TypeError if a call the protocol allows is refused
        inspect.signature(implementation).bind(None, *args, **kwargs)


def test_null_logger_accepts_everything_and_writes_nothing(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    logger = NullLogger()
    for name, method in _protocol_methods().items():
        args, kwargs = _arguments(inspect.signature(method))
        assert getattr(logger, name)(*args, **kwargs) is None, name
    assert list(tmp_path.iterdir()) == []
    assert capfd.readouterr() == ("", "")


def test_an_mjcf_models_animation_is_recorded_frame_by_frame(tmp_path):
    """Any MJCF model: a frame per time, rods (capsules) and boxes, posed as MuJoCo poses them."""
    import mujoco

    from rompla.plants.builder import cart_double_pole_mjcf
    from rompla.plants.mujoco_plant import MujocoPlant

    plant = MujocoPlant(mujoco.MjModel.from_xml_string(cart_double_pole_mjcf()))
    states, _ = plant.rollout(np.array([0, 0.3, 0, 0, 0, 0]), np.full((7, 1), 5.0))
    scene = plant.scene(states[0])
    assert scene.kinds.count("capsule") == 3 and scene.kinds.count("box") == 1  # rail, poles; cart
    rrd = tmp_path / "scene.rrd"
    with RerunLogger(save_path=rrd) as logger:
        logger.log_scene("plant/animation", plant.dt * np.arange(len(states[0])), scene)
    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream().to_chunks():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/plant/animation/rods"] == rows["/plant/animation/boxes"] == 8
