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
