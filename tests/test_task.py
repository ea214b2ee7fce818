"""Tasks: goal regions, wrapped metrics and the built-in definitions."""

import numpy as np
import pytest

import rompla
from rompla import Task


def test_swingup_matches_the_paper(cartpole):
    plant, task = cartpole
    np.testing.assert_array_equal(task.start, [-np.pi, 0.0, 0.0, 2.0])
    np.testing.assert_array_equal(task.goal, [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(task.tolerance, [0.2, 1.0, 0.5, 0.3])
    assert task.state_names == plant.state_names
    # the sampling box's rail is the plant's, read from the MJCF
    assert task.sample_high[3] == plant.state_high[3] == pytest.approx(2.4)


def test_goal_region_and_wrapped_distance(cartpole):
    _, task = cartpole
    assert task.is_goal([0.19, -0.9, 0.4, -0.29])
    assert not task.is_goal([0.21, 0.0, 0.0, 0.0])
    # angles wrap: -pi + 0.1 and pi - 0.1 are 0.2 rad apart, not 2 pi - 0.2
    a, b = np.array([np.pi - 0.1, 0, 0, 0]), np.array([-np.pi + 0.1, 0, 0, 0])
    assert task.distance(a, b) == pytest.approx(0.2 * task.weights[0])
    assert task.distance(task.start) == pytest.approx(
        np.hypot(np.pi * task.weights[0], 2.0 * task.weights[3])
    )
    batch = np.zeros((7, 3, 4))
    assert task.distance(batch).shape == (7, 3) and task.is_goal(batch).all()


def test_sampling_is_seeded_and_in_the_box(cartpole):
    _, task = cartpole
    a, b = task.sample(5, 1000), task.sample(5, 1000)
    np.testing.assert_array_equal(a, b)
    assert np.all((a >= task.sample_low) & (a <= task.sample_high))
    assert task.sample(6).shape == (4,)


def test_mountain_car_goal_is_the_flag(mountain_car):
    plant, task = mountain_car
    assert task.is_goal([0.45, 0.0]) and task.is_goal([0.6, -0.07])
    assert not task.is_goal([0.44, 0.0])
    np.testing.assert_array_equal(task.start, [-0.5, 0.0])
    assert plant.is_valid(task.start)


def test_bad_task_definitions():
    good = dict(
        name="t",
        state_names=("a", "b"),
        start=[0, 0],
        goal=[1, 1],
        tolerance=0.1,
        weights=1.0,
        sample_low=-1.0,
        sample_high=1.0,
    )
    Task(**good)
    with pytest.raises(ValueError, match="tolerance"):
        Task(**{**good, "tolerance": 0.0})
    with pytest.raises(ValueError, match="sample_low"):
        Task(**{**good, "sample_low": 2.0})
    with pytest.raises(ValueError, match="finite"):
        Task(**{**good, "goal": [np.nan, 0]})
    with pytest.raises(ValueError, match="broadcast"):
        Task(**{**good, "start": [0, 0, 0]})
    with pytest.raises(ValueError, match="periodic"):
        Task(**{**good, "periodic": [True]})


def test_registry_lists_both_tasks():
    assert {"cartpole-swingup", "mountain-car"} <= set(rompla.TASKS)
