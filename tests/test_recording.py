"""Rerun recordings and PNG figures of a short learning run."""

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
from rompla.viz.logger import split_at_wraps


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    rrd = out / "run.rrd"
    code = main(
        ["learn", "mountain-car", "--seed", "0", "--out", str(out), "--record", str(rrd), "--quiet"]
    )
    assert code == 0
    return out, rrd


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


def test_null_logger_accepts_everything():
    logger = NullLogger()
    logger.log_run(
        "x", np.zeros(2), np.zeros((2, 1)), np.zeros((1, 1)), state_names=["a"], action_names=["u"]
    )
    logger.log_kipla_iteration(None, None, None, task=None, dt=1.0)
    logger.log_phase2_episode(None, None, task=None)
    logger.close()
