"""Built-in tasks: ``rompla.make(name)`` returns a fresh plant and its task."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rompla.plants.base import Plant, ProcessNoise
from rompla.plants.cartpole import cartpole_plant
from rompla.plants.mountain_car import MountainCarPlant
from rompla.tasks.task import Task

__all__ = ["TASKS", "make", "register"]

_Factory = Callable[..., tuple[Plant, Task]]
TASKS: dict[str, _Factory] = {}


def register(name: str) -> Callable[[_Factory], _Factory]:
    """Decorator adding a ``(noise=, rng=) -> (plant, task)`` factory to :data:`TASKS`."""

    def add(factory: _Factory) -> _Factory:
        TASKS[name] = factory
        return factory

    return add


def _cartpole_task(
    name: str, *, goal_x: float, noise: ProcessNoise | None, rng: np.random.Generator | int | None
) -> tuple[Plant, Task]:
    plant = cartpole_plant(noise=noise, rng=rng)
    rail = plant.state_high[plant.index("x")]
    low = np.array([-np.pi, -10.0, -5.0, -rail])
    high = np.array([np.pi, 10.0, 5.0, rail])
    task = Task(
        name=name,
        state_names=plant.state_names,
        start=[-np.pi, 0.0, 0.0, 2.0],
        goal=[0.0, 0.0, 0.0, goal_x],
        tolerance=[0.2, 1.0, 0.5, 0.3],
        weights=2.0 / (high - low),
        sample_low=low,
        sample_high=high,
        periodic=plant.periodic,
        horizon=10.0,
    )
    return plant, task


@register("cartpole-swingup")
def _cartpole_swingup(
    *, noise: ProcessNoise | None = None, rng: np.random.Generator | int | None = None
) -> tuple[Plant, Task]:
    """The paper's task: from hanging at x = 2 m to upright at x = 0."""
    return _cartpole_task("cartpole-swingup", goal_x=0.0, noise=noise, rng=rng)


@register("cartpole-swingup-right")
def _cartpole_swingup_right(
    *, noise: ProcessNoise | None = None, rng: np.random.Generator | int | None = None
) -> tuple[Plant, Task]:
    """A new goal for a learned model: upright at x = +1 m, the same start."""
    return _cartpole_task("cartpole-swingup-right", goal_x=1.0, noise=noise, rng=rng)


@register("mountain-car")
def _mountain_car(
    *, noise: ProcessNoise | None = None, rng: np.random.Generator | int | None = None
) -> tuple[Plant, Task]:
    plant = MountainCarPlant(noise=noise, rng=rng)
    low, high = plant.state_low, plant.state_high
    # The flag stands at 0.45 and the road ends at 0.6: the goal box is everything in between.
    flag = 0.45
    task = Task(
        name="mountain-car",
        state_names=plant.state_names,
        start=[plant.params.start_position, 0.0],
        goal=[(flag + high[0]) / 2, 0.0],
        tolerance=[(high[0] - flag) / 2, high[1]],
        weights=2.0 / (high - low),
        sample_low=low,
        sample_high=high,
        periodic=plant.periodic,
        horizon=400.0,
    )
    return plant, task


def make(
    name: str,
    *,
    noise: ProcessNoise | None = None,
    rng: np.random.Generator | int | None = None,
) -> tuple[Plant, Task]:
    """A new plant and its task.

    Args:
        name: one of :data:`TASKS` (``"cartpole-swingup"``, ``"mountain-car"``), or a dm_control
            suite task ``"dmc:<domain>-<task>"`` whose goal rompla knows
            (:data:`rompla.plants.dmc.SUITE_GOALS`; others: :func:`rompla.plants.dmc.make_suite`).
        noise: process noise for the plant (off by default).
        rng: seed or generator of the plant's noise.

    Raises:
        ValueError: unknown task name.
    """
    if name.startswith("dmc:"):
        # dm_control is imported only when one of its tasks is asked for.
        from rompla.plants.dmc import make_suite

        return make_suite(name, noise=noise, rng=rng)
    try:
        factory = TASKS[name]
    except KeyError:
        raise ValueError(
            f"unknown task {name!r}; known tasks: {sorted(TASKS)} and dmc:<domain>-<task>"
        ) from None
    return factory(noise=noise, rng=rng)
