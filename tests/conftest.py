import numpy as np
import pytest

import rompla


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


@pytest.fixture(scope="session")
def mountain_car_learned(tmp_path_factory):
    """The folder of one whole ``rompla learn mountain-car`` run from scratch, recorded: shared
    by the tests of its outputs, its recording and its controller."""
    from rompla.cli import main

    out = tmp_path_factory.mktemp("mountain-car")
    args = ["learn", "mountain-car", "--seed", "0", "--out", str(out), "--quiet"]
    assert main([*args, "--record", str(out / "run.rrd")]) == 0
    return out
