import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np
import pytest
from filelock import FileLock

import rompla

# Under pytest-xdist (the suite runs on every core) each worker is a process of its own.
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))


def pytest_configure(config: pytest.Config) -> None:
    # A worker's share of the cores: numba's threads in two processes on two cores wait for
    # each other, a parallel kernel slowing many times over.
    if _WORKERS > 1:
        numba.set_num_threads(max(1, numba.config.NUMBA_NUM_THREADS // _WORKERS))


def _made_once(tmp_path_factory: pytest.TempPathFactory, name: str, make: Callable) -> Path:
    """The folder ``name`` of this test session, filled by ``make(folder)`` once: by the first
    of xdist's workers to ask, the others waiting for it (one process: by it)."""
    root = tmp_path_factory.getbasetemp()
    if _WORKERS > 1:
        root = root.parent  # the workers' base folders are siblings
    folder, done = root / name, root / f"{name}.done"
    with FileLock(root / f"{name}.lock"):
        if not done.is_file():
            shutil.rmtree(folder, ignore_errors=True)  # what a worker that failed left
            folder.mkdir()
            make(folder)
            done.touch()
    return folder


@pytest.fixture
def cartpole():
    """A fresh MJCF cart-pole plant and the swing-up task."""
    return rompla.make("cartpole-swingup")


@pytest.fixture
def mountain_car():
    return rompla.make("mountain-car")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def on_one_and_all_threads():
    """``run(fn)``: ``[fn() on one of numba's threads, fn() on all of them]`` (skips on a
    machine of one core)."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one core: one thread")

    def run(fn):
        before = numba.get_num_threads()
        out = []
        try:
            for threads in (1, numba.config.NUMBA_NUM_THREADS):
                numba.set_num_threads(threads)
                out.append(fn())
        finally:
            numba.set_num_threads(before)
        return out

    return run


@pytest.fixture(scope="session")
def mountain_car_learned(tmp_path_factory):
    """The folder of one whole ``rompla learn mountain-car`` run from scratch, recorded: shared
    by the tests of its outputs, its recording and its controller."""
    from rompla.cli import main

    def make(out: Path) -> None:
        args = ["learn", "mountain-car", "--seed", "0", "--out", str(out), "--quiet"]
        assert main([*args, "--record", str(out / "run.rrd")]) == 0

    return _made_once(tmp_path_factory, "mountain-car", make)


@pytest.fixture
def car_phase2(mountain_car_learned):
    """``(**config) -> ClosedLoopLearner``: phase 2 on the mountain car from the learned
    controller, in episodes long enough to reach the flag, stopped after one success unless
    ``config`` says otherwise."""
    from rompla.control.controller import load_controller
    from rompla.phases.closed_loop import ClosedLoopLearner, Phase2Config

    def make(**config):
        plant, task = rompla.make("mountain-car")
        options = {"episode_seconds": 200.0, "until_decided": True, "stable_episodes": 1}
        config = Phase2Config(**(options | config))
        controller = load_controller(mountain_car_learned)
        return ClosedLoopLearner(plant, task, controller, config=config, rng=0)

    return make
